"""Outputs for other tools (issue 13): VTK read back with meshio and pyvista, the USD stage with pxr.Usd,
surfaces closed and holding the body's volume, `rheompm export` and its bad input."""
import csv
import shutil
import textwrap

import numpy as np
import pytest

from rheompm.cli import main
from rheompm.errors import InputError

# A thermal cube on a hot plate under a descending lid: every array (temperature and phase too) and a
# moving collider; 2 frames, checkpoint at the last, so the files can be compared with the exact state.
SCENE = """
[domain]
size = [0.4, 0.4, 0.4]
cells = 8
[time]
end = 0.1
fps = 20
[thermal]
[[materials]]
name = "wax"
model = "newtonian"
mu = 0.5
density = 4.0
sound_speed = 20.0
conductivity = 0.01
heat_capacity = 1.0
melting_point = 0.1
solid_shear_modulus = 1000.0
[[bodies]]
shape = "box"
material = "wax"
center = [0.2, 0.1, 0.2]
size = [0.2, 0.2, 0.2]
temperature = 0.0
velocity = [0.3, 0.0, 0.0]
[[colliders]]
shape = "box"
center = [0.2, 0.35, 0.2]
size = [0.1, 0.04, 0.1]
keyframes = [{t = 0.0}, {t = 0.1, center = [0.2, 0.3, 0.2]}]
[boundaries]
y_min = { type = "separate", friction = 0.3, temperature = 1.0 }
[output]
attributes = ["x", "v", "pressure", "J", "material", "temperature", "phase", "sigma_l", "stress"]
formats = ["ply", "vtk", "usd"]
surface = true
preview = false
checkpoint_every = 1
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    (tmp / "scene.toml").write_text(textwrap.dedent(SCENE))
    assert main(["run", str(tmp / "scene.toml"), "--out", str(tmp / "out"), "--quiet", "--threads", "1"]) == 0
    return tmp / "out"


def final_state(run_dir):
    """The last checkpoint's arrays (the exact state of the last frame), in id order."""
    path = sorted((run_dir / "checkpoints").glob("checkpoint_*.npz"))[-1]
    with np.load(path) as data:
        state = {k: data[k] for k in data.files if k != "meta"}
    order = np.argsort(state["id"])
    return {k: v[order] for k, v in state.items()}


def by_id(arrays, ids):
    order = np.argsort(ids)
    return {k: np.asarray(v)[order] for k, v in arrays.items()}


def full(sym6):
    """(xx, yy, zz, xy, xz, yz) -> row-major 3x3, written out here independently of rheompm.io.frame."""
    xx, yy, zz, xy, xz, yz = sym6.T
    return np.stack([xx, xy, xz, xy, yy, yz, xz, yz, zz], axis=1)


def diagnostics_times(run_dir):
    with open(run_dir / "diagnostics.csv", newline="") as f:
        return [float(row["t"]) for row in csv.DictReader(f)]


def test_vtk_frames_read_back_with_meshio(run_dir):
    import meshio

    state = final_state(run_dir)
    mesh = meshio.read(run_dir / "frames" / "frame_00002.vtu")
    n = len(state["id"])
    assert mesh.points.shape == (n, 3) and mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == n
    data = by_id(dict(mesh.point_data, points=mesh.points), mesh.point_data["id"])
    shapes = {k: v.shape for k, v in data.items()}
    assert shapes == {"points": (n, 3), "velocity": (n, 3), "sigma_L": (n, 9), "sigma_NL": (n, 9),
                      "stress": (n, 9), "pressure": (n,), "J": (n,), "temperature": (n,), "phase": (n,),
                      "material": (n,), "id": (n,)}
    f32 = np.float32
    np.testing.assert_array_equal(data["points"], state["x"].astype(f32))
    np.testing.assert_array_equal(data["velocity"], state["v"].astype(f32))
    np.testing.assert_array_equal(data["sigma_L"], full(state["sigma_l"]).astype(f32))
    np.testing.assert_array_equal(data["sigma_NL"], full(state["sigma_nl"]).astype(f32))
    np.testing.assert_array_equal(data["stress"], full(state["sigma_l"] + state["sigma_nl"]).astype(f32))
    np.testing.assert_array_equal(data["pressure"], state["pressure"].astype(f32))
    np.testing.assert_array_equal(data["J"], state["J"].astype(f32))
    np.testing.assert_array_equal(data["temperature"], state["T"].astype(f32))
    np.testing.assert_array_equal(data["phase"], (state["T"] < 0.1).astype(np.int32))  # I_s: 1 below T_m
    np.testing.assert_array_equal(data["material"], state["material"])
    np.testing.assert_array_equal(data["id"], state["id"])
    assert np.any(data["sigma_L"] != 0) and np.any(data["velocity"][:, 0] != 0)  # not a file of zeros
    assert 0 < data["phase"].sum() < n  # the plate has melted some of the cube


def test_vtk_series_opens_in_pyvista_as_one_time_series(run_dir):
    import pyvista

    reader = pyvista.get_reader(str(run_dir / "particles.pvd"))
    times = diagnostics_times(run_dir)
    assert reader.time_values == pytest.approx(times)
    reader.set_active_time_value(times[-1])
    grid = reader.read()[0]
    state = final_state(run_dir)
    assert grid.n_points == len(state["id"])
    assert grid.point_data["velocity"].shape == (grid.n_points, 3)
    assert grid.point_data["stress"].shape == (grid.n_points, 9)
    data = by_id(dict(grid.point_data), grid.point_data["id"])
    np.testing.assert_array_equal(data["temperature"], state["T"].astype(np.float32))
    reader.set_active_time_value(times[0])
    first = by_id(dict(reader.read()[0].point_data), reader.read()[0].point_data["id"])
    assert not np.array_equal(first["temperature"], data["temperature"])  # a different frame


def test_usd_stage_has_time_sampled_points_colliders_and_surface(run_dir):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(run_dir / "run.usdc"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 20.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 2.0)
    assert stage.GetDefaultPrim().GetPath() == "/World"
    points = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert points.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    state = final_state(run_dir)
    ids = np.asarray(points.GetIdsAttr().Get(2.0))
    got = by_id({"x": np.asarray(points.GetPointsAttr().Get(2.0)), "v": np.asarray(points.GetVelocitiesAttr().Get(2.0)),
                 "T": np.asarray(UsdGeom.PrimvarsAPI(points).GetPrimvar("temperature").Get(2.0))}, ids)
    np.testing.assert_array_equal(np.sort(ids), state["id"])
    np.testing.assert_array_equal(got["x"], state["x"].astype(np.float32))
    np.testing.assert_array_equal(got["v"], state["v"].astype(np.float32))
    np.testing.assert_array_equal(got["T"], state["T"].astype(np.float32))
    primvars = UsdGeom.PrimvarsAPI(points)
    for name in ("temperature", "phase", "material", "pressure", "J"):
        primvar = primvars.GetPrimvar(name)
        assert primvar and primvar.GetInterpolation() == UsdGeom.Tokens.vertex
        assert len(primvar.Get(2.0)) == len(ids)
    widths = np.asarray(points.GetWidthsAttr().Get(0.0))
    assert widths == pytest.approx(0.05 / 2)  # the particle spacing: dx / 2 at 8 particles per cell
    lid = UsdGeom.Mesh(stage.GetPrimAtPath("/World/colliders/collider_0"))
    assert lid.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    lid_y = [np.asarray(lid.GetPointsAttr().Get(t))[:, 1].max() for t in (0.0, 2.0)]
    assert lid_y == pytest.approx([0.37, 0.32], abs=1e-6)  # top of the lid, descending by 5 cm
    surface = UsdGeom.Mesh(stage.GetPrimAtPath("/World/surface"))
    assert surface.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    counts = np.asarray(surface.GetFaceVertexCountsAttr().Get(2.0))
    assert len(counts) > 100 and np.all(counts == 3)


def test_run_surfaces_are_closed_and_follow_the_body(run_dir):
    import trimesh

    mesh = trimesh.load(run_dir / "surfaces" / "surface_00000.ply", process=False)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(0.2 ** 3, rel=0.05)
    state = final_state(run_dir)
    last = trimesh.load(run_dir / "surfaces" / "surface_00002.ply", process=False)
    assert last.is_watertight
    assert last.bounds[:, 0].mean() == pytest.approx(state["x"][:, 0].mean(), abs=0.02)  # moved with the body


def test_a_resting_block_surface_is_closed_and_matches_the_particle_volume():
    """A lattice block as the scene samples it (8 particles per cell): the enclosed volume within 5 %
    of the particles' volume, and closed (every edge shared by two triangles)."""
    import trimesh

    from rheompm.geometry.sampling import sample_body
    from rheompm.geometry.surface import SurfaceSettings, reconstruct_surface

    dx = 0.02
    positions, volume = sample_body("box", {"center": [0.1, 0.1, 0.1], "size": [0.12, 0.08, 0.1]}, dx, 8, [0, 0, 0])
    surface = reconstruct_surface(positions, SurfaceSettings(dx / 2))
    mesh = trimesh.Trimesh(surface.vertices, surface.triangles, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    particle_volume = len(positions) * volume
    assert particle_volume == pytest.approx(0.12 * 0.08 * 0.1)
    assert mesh.volume == pytest.approx(particle_volume, rel=0.05)
    smoothed = reconstruct_surface(positions, SurfaceSettings(dx / 2, smoothing_iterations=10, decimate=True))
    smooth_mesh = trimesh.Trimesh(smoothed.vertices, smoothed.triangles, process=False)
    assert smooth_mesh.is_watertight and smooth_mesh.volume == pytest.approx(particle_volume, rel=0.05)


def test_export_rewrites_a_finished_run(run_dir, tmp_path, capsys):
    import meshio
    import trimesh

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns("*.vtu", "*.pvd", "*.usdc", "surfaces", "usd"))
    assert main(["export", str(copy), "--format", "vtk,usd", "--format", "obj", "--jobs", "2", "--quiet"]) == 0
    assert "particles.pvd" in capsys.readouterr().out
    exported = meshio.read(copy / "frames" / "frame_00002.vtu")
    original = meshio.read(run_dir / "frames" / "frame_00002.vtu")
    # The PLY frames hold what output.attributes lists: sigma_L and the total stress, not sigma_NL.
    assert set(exported.point_data) == set(original.point_data) - {"sigma_NL"}
    for name, values in exported.point_data.items():
        np.testing.assert_array_equal(by_id({name: values}, exported.point_data["id"])[name],
                                      by_id({name: original.point_data[name]}, original.point_data["id"])[name])
    assert (copy / "particles.pvd").read_text() == (run_dir / "particles.pvd").read_text()
    for frame in range(3):
        obj = trimesh.load(copy / "surfaces" / f"surface_{frame:05d}.obj", process=False)
        assert obj.is_watertight
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(copy / "run.usdc"))
    lid = UsdGeom.Mesh(stage.GetPrimAtPath("/World/colliders/collider_0"))
    original_stage = Usd.Stage.Open(str(run_dir / "run.usdc"))
    original_lid = UsdGeom.Mesh(original_stage.GetPrimAtPath("/World/colliders/collider_0"))
    np.testing.assert_allclose(np.asarray(lid.GetPointsAttr().Get(2.0)),
                               np.asarray(original_lid.GetPointsAttr().Get(2.0)), atol=1e-6)


@pytest.mark.parametrize("args, message", [
    (["--format", "bgeo"], "bgeo is not written"),
    (["--format", "stl"], "unknown format 'stl'; choose from vtk, usd, obj"),
    (["--format", "ply"], "PLY already"),
    (["--format", "vtk", "--frames", "2:1"], "first frame 2 is after the last 1"),
    (["--format", "vtk", "--frames", "5:9"], "no frame in 5..9"),
    (["--format", "vtk", "--frames", "x"], "expected A:B"),
    (["--format", "vtk", "--frames=-1:"], "frame numbers are 0 or more"),
    (["--format", "vtk", "--jobs", "0"], "--jobs 0"),
])
def test_export_refuses_bad_input(run_dir, tmp_path, capsys, args, message):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    before = sorted(p.relative_to(copy) for p in copy.rglob("*"))
    assert main(["export", str(copy), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before


def test_export_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "vtk"]) == 2
    assert "not a rheompm run directory" in capsys.readouterr().err


def test_missing_export_extra_names_it(run_dir, tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)  # as if usd-core were not installed
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    assert main(["export", str(copy), "--format", "usd"]) == 2
    assert 'pip install "rheompm[export]"' in capsys.readouterr().err


@pytest.mark.parametrize("output, message", [
    ('formats = ["ply", "bgeo"]', "bgeo is not written"),
    ('formats = ["obj"]', "set surface = true"),
    ('formats = ["vtk", "vtk"]', "formats listed more than once"),
    ('formats = ["vtp"]', "formats"),
])
def test_scene_output_formats_are_validated(tmp_path, output, message):
    from rheompm.scene import load_scene

    text = textwrap.dedent(SCENE).replace('formats = ["ply", "vtk", "usd"]', output).replace("surface = true\n", "")
    (tmp_path / "scene.toml").write_text(text)
    with pytest.raises(InputError, match=message):
        load_scene(tmp_path / "scene.toml")


def test_a_run_asking_for_usd_without_usd_core_stops_before_writing(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "pxr", None)
    (tmp_path / "scene.toml").write_text(textwrap.dedent(SCENE))
    assert main(["run", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert 'pip install "rheompm[export]"' in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_resumed_run_lists_every_frame_in_the_series_and_the_stage(tmp_path):
    from pxr import Usd, UsdGeom

    text = textwrap.dedent(SCENE).replace("surface = true\n", "")
    (tmp_path / "scene.toml").write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--frames", "1", "--quiet"]) == 0
    assert (out / "particles.pvd").read_text().count("<DataSet") == 2
    assert main(["resume", str(out), "--quiet"]) == 0
    assert (out / "particles.pvd").read_text().count("<DataSet") == 3
    stage = Usd.Stage.Open(str(out / "run.usdc"))
    points = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert points.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 2.0)
