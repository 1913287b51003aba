"""End-to-end runs through the CLI: output files, resume bit-identical, bad input, blow-ups, bench."""
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rheompm.cli import main
from rheompm.io import read_particles_ply

SCENE = """
[domain]
size = [0.4, 0.4, 0.4]
cells = 12

[time]
end = 0.2
fps = 20

[[materials]]
name = "honey"
model = "newtonian"
mu = 2.0
fv = 1.0
sound_speed = 20.0

[[bodies]]
shape = "box"
material = "honey"
center = [0.2, 0.16, 0.2]
size = [0.12, 0.12, 0.12]
velocity = [0.0, -1.0, 0.0]

[output]
attributes = ["x", "v", "pressure", "stress_norm", "J", "material"]
preview_resolution = [160, 120]
checkpoint_every = 1
"""


def write_scene(tmp_path, text=SCENE, name="scene.toml", preview=False):
    """The scene file; without the preview images (a second per frame), which only
    test_run_writes_every_output checks."""
    if not preview:
        text = text.replace("preview_resolution = [160, 120]", "preview = false")
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_run_writes_every_output(tmp_path, capsys):
    scene = write_scene(tmp_path, preview=True)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    frames = sorted((out / "frames").glob("frame_*.ply"))
    assert [f.name for f in frames] == [f"frame_{i:05d}.ply" for i in range(5)]
    data = read_particles_ply(frames[-1])
    for name in ("x", "y", "z", "vx", "vy", "vz", "pressure", "stress_norm", "J", "material", "id"):
        assert name in data and np.all(np.isfinite(data[name]))
    rows = (out / "diagnostics.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 5
    assert len(list((out / "preview").glob("frame_*.png"))) == 5
    assert (out / "preview.mp4").stat().st_size > 0
    info = json.loads((out / "run.json").read_text())
    assert info["threads"] >= 1 and "python" in json.dumps(info)
    assert "[domain]" in (out / "scene.resolved.toml").read_text()
    # nothing half-written is left behind
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert "frames" in capsys.readouterr().out


def checkpoint_arrays(path):
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def test_resume_is_bit_identical(tmp_path):
    scene = write_scene(tmp_path)
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["run", str(scene), "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(scene), "--out", str(split), "--frames", "2", "--quiet"]) == 0
    assert main(["resume", str(split), "--quiet"]) == 0
    a = checkpoint_arrays(straight / "checkpoints" / "checkpoint_00004.npz")
    b = checkpoint_arrays(split / "checkpoints" / "checkpoint_00004.npz")
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    def drop_wall(text):  # every column but the wall time
        rows = [line.split(",") for line in text.splitlines()]
        wall = rows[0].index("wall_s")
        return [r[:wall] + r[wall + 1:] for r in rows]

    assert drop_wall((straight / "diagnostics.csv").read_text()) == drop_wall((split / "diagnostics.csv").read_text())


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda s: s.replace("cells = 12", "cells = 12\ncells = 13"), "line"),  # malformed TOML
        (lambda s: s.replace("fps = 20", "fsp = 20"), "fps"),  # typo: suggests the key
        (lambda s: s.replace("mu = 2.0", "mu = -2.0"), "materials[0]"),  # negative viscosity
        (lambda s: s.replace("center = [0.2, 0.16, 0.2]", "center = [0.39, 0.16, 0.2]"), "bodies[0]"),  # outside
        (lambda s: s.replace("end = 0.2", 'end = "soon"'), "time.end"),  # wrong type
    ],
    ids=["toml-syntax", "unknown-key", "negative-viscosity", "body-outside", "wrong-type"],
)
def test_bad_scene_is_a_clear_error_and_writes_nothing(tmp_path, capsys, edit, expected):
    scene = write_scene(tmp_path, edit(SCENE))
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert not out.exists()


def test_missing_scene_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_refuses_to_overwrite_a_run(tmp_path, capsys):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--frames", "1", "--quiet"]) == 0
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 2
    assert "resume" in capsys.readouterr().err


def test_blow_up_names_frame_and_particle_and_keeps_good_files(tmp_path, capsys):
    # The printed Table 4 row (alpha = 100) makes the XPP model ill-posed: it blows up at impact.
    text = SCENE.replace('model = "newtonian"\nmu = 2.0\nfv = 1.0', 'preset = "cube-impact-3"').replace(
        "velocity = [0.0, -1.0, 0.0]", "velocity = [0.0, -3.0, 0.0]").replace("end = 0.2", "end = 1.0")
    scene = write_scene(tmp_path, text)
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="alpha = 100 is outside"):
        assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "frame" in err and "particle" in err and "t =" in err
    frames = sorted((out / "frames").glob("*.ply"))
    assert frames and any((out / "checkpoints").glob("*.npz"))
    for f in frames:
        data = read_particles_ply(f)
        assert all(np.all(np.isfinite(v)) for v in data.values())


def test_bench_json(capsys):
    assert main(["bench", "--particles", "4000", "--steps", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("particles", "steps", "seconds", "particle_steps_per_s", "phases", "peak_rss_bytes_per_particle"):
        assert key in result
    assert result["steps"] == 3 and result["particles"] >= 3000
    assert math.isclose(result["particle_steps_per_s"], result["particles"] * 3 / result["seconds"])
    assert set(result["phases"]) >= {"p2g", "stress", "g2p", "grid_update"}
    model = result["bandwidth"]
    assert 1e8 < model["triad_bytes_per_s"] < 1e13  # 0.1 GB/s .. 10 TB/s: a measured rate, not a placeholder
    assert set(model["phases"]) <= set(result["phases"]) and "heat_solve" not in model["phases"]
    for ph in model["phases"].values():
        moved = ph["bytes_per_particle"] * result["particles"] + ph["bytes_per_node"] * result["active_block_nodes"]
        assert math.isclose(ph["bytes"], moved, rel_tol=1e-3)
        assert math.isclose(ph["limit_s"], ph["bytes"] / model["triad_bytes_per_s"])


def test_bench_scene(tmp_path, capsys):
    """`bench --scene` steps the scene as `run` does: its particles, its grid at --grid, --set applied; the
    phases and the time outside them add up to the measured time per step."""
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    assert main(["bench", "--scene", str(scene), "--grid", "8", "--steps", "2", "--warmup", "1", "--threads", "1",
                 "--set", "solver.cfl=0.25", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    from rheompm.scene import load_scene
    from rheompm.simulation import Simulation

    sim = Simulation.from_scene(load_scene(scene, {"domain.cells": 8, "solver.cfl": 0.25}))
    assert result["particles"] == sim.num_particles and result["grid_nodes"] == (8 + 5) ** 3
    assert math.isclose(result["dt"], sim.stable_dt(), rel_tol=0.2)  # cfl 0.25 at speeds near the initial 1 m/s
    per_step = result["seconds"] / result["steps"]
    assert math.isclose(sum(result["phases"].values()) + result["outside_core"], per_step, rel_tol=1e-6)
    assert 0 < result["occupied_nodes"] <= result["active_block_nodes"] <= result["grid_nodes"]
    assert main(["bench", "--grid", "8"]) == 2
    assert "--scene only" in capsys.readouterr().err


def test_demo_runs_from_the_packaged_scene(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--frames", "2", "--quiet"]) == 0
    out = tmp_path / "rheompm-demo"
    assert len(list((out / "frames").glob("*.ply"))) == 3 and (out / "preview.mp4").exists()
    assert "rheompm-demo" in capsys.readouterr().out


def test_shipped_scene_by_name(tmp_path, capsys):
    from rheompm.scene import load_scene
    from rheompm.scene.library import resolve_scene, shipped_scenes

    names = shipped_scenes()
    assert {"cube_impact_1", "ball_impact_2", "droplet_xpp"} <= set(names)
    for name in names:  # every shipped scene validates
        load_scene(resolve_scene(name))
    assert main(["run", "not_a_scene", "--out", str(tmp_path / "o")]) == 2
    assert "cube_impact_1" in capsys.readouterr().err  # the message lists what exists


def test_run_list_names_every_shipped_scene(capsys):
    from rheompm.scene.library import shipped_scenes

    assert main(["run", "--list"]) == 0
    out = capsys.readouterr().out
    listed = [line.split()[0] for line in out.strip().splitlines() if not line.startswith(" ")]
    assert listed == shipped_scenes()
    # whole first sentences (wrapped lines are indented), no internal labels
    entries = out.replace("\n" + " " * 23, " ").strip().splitlines()
    assert all(entry.endswith(".") or entry.endswith(").") for entry in entries), entries
    assert "issue #" not in out


def test_diagnostics_are_plain_numbers(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    import csv

    rows = list(csv.DictReader(open(out / "diagnostics.csv")))
    for row in rows:
        for key, value in row.items():
            float(value)  # numpy reprs such as np.float64(...) would fail here
    assert float(rows[-1]["dt_max"]) > 0


def test_checkpoint_every_zero_still_checkpoints_the_last_frame(tmp_path):
    scene = write_scene(tmp_path, SCENE.replace("checkpoint_every = 1", "checkpoint_every = 0"))
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--frames", "3", "--quiet"]) == 0
    names = sorted(p.name for p in (out / "checkpoints").glob("*.npz"))
    assert names == ["checkpoint_00000.npz", "checkpoint_00003.npz"]


def test_resume_falls_back_when_the_newest_checkpoint_is_damaged(tmp_path, capsys):
    scene = write_scene(tmp_path)
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["run", str(scene), "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(scene), "--out", str(split), "--frames", "3", "--quiet"]) == 0
    (split / "checkpoints" / "checkpoint_00003.npz").write_bytes(b"truncated")
    assert main(["resume", str(split), "--quiet"]) == 0
    assert "previous checkpoint" in capsys.readouterr().err
    a = checkpoint_arrays(straight / "checkpoints" / "checkpoint_00004.npz")
    b = checkpoint_arrays(split / "checkpoints" / "checkpoint_00004.npz")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize(
    "args, expected, code",
    [(["--threads", "0"], "--threads", 2), (["--out", "FILE"], "cannot create the output directory", 4)],
    ids=["zero-threads", "out-is-a-file"],
)
def test_bad_run_arguments_are_clear_errors(tmp_path, capsys, args, expected, code):
    scene = write_scene(tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    args = [str(blocker / "sub") if a == "FILE" else a for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "o")]
    assert main(["run", str(scene), *args, "--quiet"]) == code
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_explicit_scheme_rejects_the_undamped_trapezoidal_limit(tmp_path, capsys):
    scene = write_scene(tmp_path, SCENE + "\n[solver]\nrho_inf = 1.0\nrho_inf_s = 1.0\n")
    assert main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "solver.rho_inf" in capsys.readouterr().err


def test_end_shorter_than_a_frame_still_runs_one_frame(tmp_path):
    scene = write_scene(tmp_path, SCENE.replace("end = 0.2", "end = 0.01"))
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    assert (out / "frames" / "frame_00001.ply").exists()


def test_set_overrides_scene_values_including_list_items(tmp_path):
    scene = write_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--frames", "1", "--quiet",
                 "--set", "solver.cfl=0.25", "--set", "bodies.0.velocity=[0.0, -2.0, 0.0]",
                 "--set", "materials.0.name=syrup", "--set", "bodies.0.material=syrup"]) == 0
    resolved = (out / "scene.resolved.toml").read_text()
    assert "cfl = 0.25" in resolved and "-2.0" in resolved and '"syrup"' in resolved


@pytest.mark.parametrize("setting, expected", [("solver.cfl", "PATH=VALUE"), ("bodies.5.radius=1", "index"),
                                               ("solver.cfl=2.0", "solver.cfl")])
def test_bad_set_is_a_clear_error(tmp_path, capsys, setting, expected):
    scene = write_scene(tmp_path)
    assert main(["run", str(scene), "--out", str(tmp_path / "o"), "--set", setting]) == 2
    assert expected in capsys.readouterr().err


def test_the_header_counts_the_frames_asked_for_and_frames_past_the_end_warn(tmp_path, capsys):
    tiny = Path(__file__).parent / "bad_inputs" / "tiny.toml"  # 5 frames: end 0.005 s at 1000 fps
    assert main(["run", str(tiny), "--out", str(tmp_path / "a"), "--frames", "3", "--quiet"]) == 0
    assert ", 3 frames, " in capsys.readouterr().out
    with pytest.warns(UserWarning, match=r"--frames 7 simulates to t = 0\.007 s, past the scene's end "
                                         r"\(time\.end = 0\.005 s, 5 frames\)"):
        assert main(["run", str(tiny), "--out", str(tmp_path / "b"), "--frames", "7", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert ", 7 frames, " in out and "rheompm: 7 frames, t = 0.0070 s" in out


def test_resume_uses_the_thread_count_the_run_recorded(tmp_path, capsys):
    from rheompm.simulation import set_threads

    tiny = Path(__file__).parent / "bad_inputs" / "tiny.toml"
    default = set_threads(None)
    try:
        assert main(["run", str(tiny), "--out", str(tmp_path / "r"), "--frames", "2", "--threads", "1", "--quiet"]) == 0
        assert json.loads((tmp_path / "r" / "run.json").read_text())["threads"] == 1
        set_threads(2)
        capsys.readouterr()
        assert main(["resume", str(tmp_path / "r"), "--frames", "3", "--quiet"]) == 0
        assert ", 1 threads, " in capsys.readouterr().out
    finally:
        set_threads(default)


def test_without_threads_the_count_follows_the_particles_and_resume_keeps_that(tmp_path):
    """A run without --threads treats the chosen count as a cap: a few particles run on one thread
    (barrier wake-ups would cost more than a second thread gains); an explicit count is kept."""
    from rheompm.runtime.cpus import PARTICLES_PER_THREAD, threads_for_work, usable_cpus
    from rheompm.runtime.runner import Run
    from rheompm.simulation import set_threads

    assert threads_for_work(PARTICLES_PER_THREAD - 1, 2) == 1 and threads_for_work(2 * PARTICLES_PER_THREAD, 2) == 2
    assert threads_for_work(10 ** 7, 3) == 3 and threads_for_work(0, 4) == 1
    tiny = Path(__file__).parent / "bad_inputs" / "tiny.toml"
    default = set_threads(None)
    try:
        run = Run.start(tiny, tmp_path / "fit", threads=2, fit_threads=True)
        assert run.sim.num_particles < PARTICLES_PER_THREAD and set_threads(None) == 1
        run.run_to(2)
        run.close()
        info = json.loads((tmp_path / "fit" / "run.json").read_text())
        assert info["threads"] == 2 and info["threads_fit_to_work"] is True
        set_threads(2)
        resumed = Run.resume(tmp_path / "fit")
        assert resumed.thread_cap == min(2, usable_cpus()) and set_threads(None) == 1
        resumed.close()
        fixed = Run.start(tiny, tmp_path / "fixed", threads=2)
        fixed.run_to(1)
        fixed.close()
        assert fixed.thread_cap is None and set_threads(None) == 2
        assert json.loads((tmp_path / "fixed" / "run.json").read_text())["threads_fit_to_work"] is False
    finally:
        set_threads(default)
