"""Mesh bodies: the winding number, placement (scale, rotation, centre), holes, errors, a simulation."""
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rheompm.errors import InputError
from rheompm.geometry.mesh import load_mesh, placed_vertices, winding_numbers
from rheompm.geometry.sampling import sample_body
from rheompm.scene import load_scene, scene_from_dict
from rheompm.simulation import Simulation

BUNNY = Path(__file__).resolve().parents[1] / "scenes" / "meshes" / "stanford_bunny.obj"


def scene_data(body: dict, size=(1.0, 1.0, 1.0), cells=20) -> dict:
    return {"domain": {"size": list(size), "cells": cells}, "time": {"end": 0.01},
            "materials": [{"name": "m", "preset": "newtonian", "sound_speed": 10.0}],
            "bodies": [{"shape": "mesh", "material": "m", "center": [0.5, 0.5, 0.5], **body}]}


def sampled(body, dx, ppc=8):
    params = body.model_dump(exclude={"shape", "material", "particles_per_cell", "velocity"})
    return sample_body("mesh", params, dx, ppc, [0.0, 0.0, 0.0])


@pytest.fixture
def write(tmp_path):
    def _write(mesh: trimesh.Trimesh, name="part.stl") -> Path:
        path = tmp_path / name
        mesh.export(path)
        return path
    return _write


def test_winding_number_is_one_inside_zero_outside_and_fast_matches_exact():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    points = np.random.default_rng(0).uniform(-1.5, 1.5, (4000, 3))
    r = np.linalg.norm(points, axis=1)
    exact = winding_numbers(sphere.vertices, sphere.faces, points, beta=math.inf)
    assert np.allclose(exact[r < 0.95], 1.0, atol=1e-9) and np.allclose(exact[r > 1.05], 0.0, atol=1e-9)
    fast = winding_numbers(sphere.vertices, sphere.faces, points)  # BETA = 2: ~1e-2 typical error
    assert np.max(np.abs(fast - exact)) < 0.1 and np.mean(np.abs(fast - exact)) < 0.01
    assert np.count_nonzero((fast >= 0.5) != (exact >= 0.5)) <= 2
    # An inside-out mesh has w = -1 inside.
    flipped = winding_numbers(sphere.vertices, sphere.faces[:, ::-1], points[r < 0.95], beta=math.inf)
    assert np.allclose(flipped, -1.0, atol=1e-9)


def test_bunny_sampled_volume_matches_mesh_volume():
    scale = 4.0  # 0.155 m -> 0.62 m
    body = scene_from_dict(scene_data({"path": str(BUNNY), "scale": scale})).bodies[0]
    expected = trimesh.load(BUNNY, force="mesh").volume * scale**3
    pts, vol = sampled(body, dx=0.62 / 30)  # 30 cells, 60 particles across the bunny
    assert abs(len(pts) * vol / expected - 1) < 0.02


def test_scale_rotation_and_centre(write):
    path = write(trimesh.creation.box(extents=[0.4, 0.2, 0.1]))
    box = scene_from_dict(scene_data({"path": str(path), "center": [0.3, 0.6, 0.5]})).bodies[0]
    lo, hi = np.array(box.bounds())
    assert np.allclose(hi - lo, [0.4, 0.2, 0.1]) and np.allclose((lo + hi) / 2, [0.3, 0.6, 0.5])
    turned = scene_from_dict(scene_data({"path": str(path), "rotation": [0, 0, 90], "scale": [1, 2, 1]})).bodies[0]
    lo, hi = np.array(turned.bounds())
    assert np.allclose(hi - lo, [0.4, 0.4, 0.1])  # y scaled to 0.4 first, then x and y swapped
    pts, vol = sampled(turned, dx=0.05)
    assert len(pts) * vol == pytest.approx(0.4 * 0.4 * 0.1, rel=1e-9)
    assert np.allclose(pts.mean(axis=0), [0.5, 0.5, 0.5])
    # x first, then y: extents (0.4, 0.2, 0.1) -> (0.4, 0.1, 0.2) -> (0.2, 0.1, 0.4); y first would give (0.1, 0.4, 0.2).
    v = placed_vertices(load_mesh(path), 1.0, [90, 90, 0], [0, 0, 0])
    assert np.allclose(v.max(axis=0) - v.min(axis=0), [0.2, 0.1, 0.4])


def test_small_holes_do_not_change_the_volume(write):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    holey = sphere.copy()
    holey.update_faces(np.setdiff1d(np.arange(len(sphere.faces)), [0, 100, 2000, 4000]))
    assert not holey.is_watertight
    closed = scene_from_dict(scene_data({"path": str(write(sphere, "closed.ply"))})).bodies[0]
    open_ = scene_from_dict(scene_data({"path": str(write(holey, "holey.ply"))})).bodies[0]
    pts, vol = sampled(closed, 0.03)
    assert len(pts) * vol == pytest.approx(sphere.volume, rel=0.02)
    assert abs(len(sampled(open_, 0.03)[0]) / len(pts) - 1) < 0.01
    # A ray-parity test, shot from the centre through a missing face, crosses no wall and calls the
    # centre outside; the winding number stays above 1/2 all along that ray inside the sphere.
    ray = np.linspace(0, 0.95, 50)[:, None] * sphere.triangles_center[100]
    assert np.all(winding_numbers(holey.vertices, holey.faces, ray) > 0.5)


def test_relative_paths_resolve_against_the_scene_file(tmp_path, write):
    write(trimesh.creation.box(extents=[0.2, 0.2, 0.2]), "cube.obj")
    scene = tmp_path / "s.toml"
    scene.write_text('[domain]\nsize = [1, 1, 1]\ncells = 10\n[time]\nend = 0.1\n'
                     '[[materials]]\nname = "m"\npreset = "newtonian"\nsound_speed = 10.0\n'
                     '[[bodies]]\nshape = "mesh"\nmaterial = "m"\npath = "cube.obj"\ncenter = [0.5, 0.5, 0.5]\n')
    body = load_scene(scene).bodies[0]
    assert Path(body.path) == tmp_path / "cube.obj"
    # resolved_toml() records the absolute path, so a resumed run finds the mesh from anywhere.
    assert f'path = "{tmp_path / "cube.obj"}"' in load_scene(scene).resolved_toml()


def _text(d: Path) -> Path:
    (d / "notes.obj").write_text("hello\nworld\n")
    return d / "notes.obj"


def _unknown_format(d: Path) -> Path:
    (d / "notes.txt").write_text("1 2 3\n")
    return d / "notes.txt"


def _flat(d: Path) -> Path:
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]]).export(d / "flat.stl")
    return d / "flat.stl"


def _sheet(d: Path) -> Path:  # one tilted triangle: extent on every axis, but no inside
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0.5], [0, 1, 1]], [[0, 1, 2]]).export(d / "sheet.ply")
    return d / "sheet.ply"


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "missing.obj", "no such file"),
    (_text, "not a valid OBJ triangle mesh: no triangles could be read"),
    (_unknown_format, "cannot read a triangle mesh"),
    (_flat, "flat (no extent along z)"),
    (_sheet, "encloses no volume"),
])
def test_bad_meshes_are_input_errors_naming_the_path(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(InputError) as err:
        scene_from_dict(scene_data({"path": str(path)}))
    assert f"bodies[0].path: {path}: {message}" in str(err.value)


def test_an_open_box_counts_as_filled(write):
    """A big hole is still bridged: the winding number fills an open-topped box to ~its full volume."""
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    box.update_faces(np.flatnonzero(box.face_normals[:, 1] < 0.5))  # drop the top (+y) face
    body = scene_from_dict(scene_data({"path": str(write(box, "open_box.stl"))})).bodies[0]
    pts, vol = sampled(body, 0.05)
    assert 0.5 * 0.4**3 < len(pts) * vol <= 0.4**3


def test_mesh_is_read_once_for_validation_and_seeding(write, monkeypatch):
    import rheompm.geometry.mesh

    path = write(trimesh.creation.box(extents=[0.2, 0.2, 0.2]), "cached.obj")
    reads = []
    original = trimesh.load
    monkeypatch.setattr(trimesh, "load", lambda *a, **k: reads.append(a) or original(*a, **k))
    rheompm.geometry.mesh._read.cache_clear()
    sim = Simulation.from_scene(scene_from_dict(scene_data({"path": str(path), "velocity": [0, -1, 0]})))
    assert len(reads) == 1
    sim.advance_frame()
    assert sim.num_particles == 8 * 4**3 and np.all(np.isfinite(sim.particles["x"]))
    assert np.mean(sim.particles["x"][:, 1]) < 0.5


def test_shipped_bunny_scene_validates():
    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "bunny_impact.toml")
    assert scene.bodies[0].shape == "mesh" and Path(scene.bodies[0].path).is_file()
