"""The corpus of bad inputs (tests/bad_inputs/, one file per class) and faults: each run of the CLI must
exit with its documented code (rheompm.errors, docs/outputs.md), print one clear message naming the
field or file, never a traceback, and write nothing into the output directory.

Every case runs in a process of its own: tests/bad_inputs/run_cases.py forks one child per case from
a process that imported rheompm once (what `python -m rheompm ARGS` runs, without paying the imports
each time), and the signal, file-size and lock cases start `python -m rheompm` itself."""
from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest

import rheompm
from rheompm.errors import EXIT_INPUT, EXIT_INTERRUPTED, EXIT_IO

CORPUS = Path(__file__).parent / "bad_inputs"
TINY = str(CORPUS / "tiny.toml")
# The subprocesses import the rheompm these tests import: the source tree (with a dev build) or the
# installed package (a fresh clone's src/ holds no compiled core).
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(
    [str(Path(rheompm.__file__).resolve().parents[1])] + os.environ.get("PYTHONPATH", "").split(os.pathsep)))

# (id, command line after `rheompm` with {out} for the output directory, exit code, text the message
# must contain). Each file in bad_inputs/ is one class of bad input.
SCENE_CASES = [
    ("malformed_toml", ["run", "malformed_toml.toml"], EXIT_INPUT, ["malformed_toml.toml", "TOML syntax error", "line"]),
    ("negative_viscosity", ["run", "negative_viscosity.toml"], EXIT_INPUT, ["negative_viscosity.toml", "mu"]),
    ("nan_viscosity", ["run", "nan_viscosity.toml"], EXIT_INPUT, ["nan_viscosity.toml", "mu"]),
    ("unknown_field", ["run", "unknown_field.toml"], EXIT_INPUT, ["sound_sped"]),
    ("unknown_material", ["run", "unknown_material.toml"], EXIT_INPUT, ["bodies[0].material", "water"]),
    ("body_outside_domain", ["run", "body_outside_domain.toml"], EXIT_INPUT, ["bodies[0]", "outside the domain"]),
    ("open_mesh", ["run", "open_mesh.toml"], EXIT_INPUT, ["bodies[0]", "open_sheet.obj", "no volume"]),
    ("garbage_stl", ["run", "garbage_stl.toml"], EXIT_INPUT, ["garbage.stl", "not a valid STL"]),
    ("nan_vertices", ["run", "nan_vertices.toml"], EXIT_INPUT, ["nan_vertices.obj", "non-finite vertex"]),
    ("missing_mesh", ["run", "missing_mesh.toml"], EXIT_INPUT, ["no_such_mesh.obj"]),
    ("bad_gcode", ["run", "bad_gcode.toml"], EXIT_INPUT, ["bad_feed.gcode:4", "feed rate"]),
    ("huge_cells", ["run", "huge_cells.toml"], EXIT_INPUT, ["memory", "available", "--allow-large-memory", "coarser grid"]),
    ("tiny_dx", ["run", "tiny_dx.toml"], EXIT_INPUT, ["memory", "available", "--allow-large-memory"]),
    ("grid_1024", ["run", "cube_impact_1", "--grid", "1024"], EXIT_INPUT, ["memory", "134,217,728 particles"]),
    ("missing_scene", ["run", "no_such_scene.toml"], EXIT_INPUT, ["no_such_scene.toml"]),
    ("frames_negative", ["run", TINY, "--frames", "-1"], EXIT_INPUT, ["--frames -1", ">= 1"]),
    ("frames_zero", ["run", TINY, "--frames", "0"], EXIT_INPUT, ["--frames 0"]),
    ("threads_zero", ["run", TINY, "--threads", "0"], EXIT_INPUT, ["--threads", ">= 1"]),
    ("bad_set", ["run", TINY, "--set", "solver.cfl"], EXIT_INPUT, ["--set", "PATH=VALUE"]),
    ("bad_override_index", ["run", TINY, "--set", "bodies.5.radius=1"], EXIT_INPUT, ["bodies.5.radius"]),
    ("resume_not_a_run", ["resume", str(CORPUS)], EXIT_INPUT, ["scene.resolved.toml", "not a rheompm run"]),
    ("unwritable_out", ["run", TINY, "--out", "/proc/rheompm-test/out"], EXIT_IO, ["/proc/rheompm-test/out"]),
    ("full_disk", ["run", TINY], EXIT_IO, ["No space left on device", "scene.resolved.toml"]),
]


def run_cases(cases: list[dict]) -> list[dict]:
    done = subprocess.run([sys.executable, str(CORPUS / "run_cases.py")], input=json.dumps(cases),
                          capture_output=True, text=True, env=ENV, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def scene_results(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    cases = []
    for name, argv, _, _ in SCENE_CASES:
        out = root / name
        argv = [a.format(out=out) for a in argv]
        if argv[0] == "run" and "--out" not in argv:
            argv += ["--out", str(out)]
        cases.append(dict(argv=argv, cwd=str(CORPUS), fault="enospc" if name == "full_disk" else None))
    # in the same batch: a warning case and the run the run-directory tests copy
    cases.append(dict(argv=["bench", "--particles", "8", "--steps", "1", "--threads", "10000", "--json"]))
    cases.append(dict(argv=["run", TINY, "--out", str(root / "finished"), "--frames", "2", "--checkpoint-every", "1",
                            "--quiet"]))
    results = run_cases(cases)
    named = {name: (result, root / name) for (name, *_), result in zip(SCENE_CASES, results)}
    named["threads_10000"] = (results[-2], None)
    named["finished"] = (results[-1], root / "finished")
    return named


@pytest.mark.parametrize("name,expected_code,texts", [(c[0], c[2], c[3]) for c in SCENE_CASES],
                         ids=[c[0] for c in SCENE_CASES])
def test_bad_input_gives_one_clear_message(scene_results, name, expected_code, texts):
    result, out = scene_results[name]
    err = result["stderr"]
    assert result["code"] == expected_code, err
    assert "Traceback" not in err and "Traceback" not in result["stdout"]
    for text in texts:
        assert text in err, f"{text!r} not in {err!r}"
    assert err.count(": error: ") == 1, err
    if name != "full_disk":  # a full disk fails at the first write, after the directory was made
        assert not out.exists(), f"{name}: wrote {sorted(p.name for p in out.rglob('*'))}"
    else:
        assert not list(out.rglob("*.tmp")) and not (out / ".rheompm.lock").exists()


# ---- warnings: the run goes on, the user is told ---------------------------------------------------
def test_overlapping_bodies_are_named_with_the_overlap_volume():
    from rheompm.geometry.sampling import sample_body
    from rheompm.scene import load_scene
    from rheompm.simulation import Simulation

    with pytest.warns(UserWarning, match=r"bodies\[0\] \(box\) and bodies\[1\] \(sphere\) overlap in about") as w:
        Simulation.from_scene(load_scene(CORPUS / "overlapping_bodies.toml"))
    volume = float(str(w[0].message).split("about ")[1].split(" m^3")[0])
    # the sphere lies wholly inside the box, on the same particle lattice: the overlap is the sphere
    pts, particle_volume = sample_body("sphere", dict(center=[0.1, 0.06, 0.1], radius=0.04), 0.05, 8, [0, 0, 0])
    assert volume == pytest.approx(len(pts) * particle_volume, rel=3e-3)  # the message rounds to 3 digits
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Simulation.from_scene(load_scene(TINY))  # one body: nothing to say


def test_a_melting_point_outside_every_temperature_warns():
    from rheompm.scene import load_scene
    from rheompm.scene.library import shipped_scene
    from rheompm.scene.to_model import model_from_scene

    scene = load_scene(shipped_scene("melting_cube"), {"materials.0.melting_point": 5.0})
    with pytest.warns(UserWarning, match=r"materials\[0\] \('wax'\)\.melting_point = 5 lies outside every temperature.*"
                                         r"stays solid"):
        model_from_scene(scene)
    scene = load_scene(shipped_scene("melting_cube"), {"materials.0.melting_point": -1.0})
    with pytest.warns(UserWarning, match="stays fluid"):
        model_from_scene(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model_from_scene(load_scene(shipped_scene("melting_cube")))  # T_m = 0.1 between 0 and 1


def test_threads_beyond_the_cpus_are_capped_with_a_warning(scene_results):
    from rheompm.runtime.cpus import usable_cpus

    result, _ = scene_results["threads_10000"]
    assert result["code"] == 0, result["stderr"]
    assert f"--threads 10000: this process may use {usable_cpus()} CPU(s)" in result["stderr"]
    assert json.loads(result["stdout"].splitlines()[-1])["threads"] == usable_cpus()


# ---- a run directory: damaged checkpoints, leftovers, locks, signals ---------------------------------
@pytest.fixture()
def run_dir(scene_results, tmp_path):
    """A copy of a finished two-frame run of the tiny scene with checkpoints at frames 1 and 2."""
    result, finished = scene_results["finished"]
    assert result["code"] == 0, result["stderr"]
    return Path(shutil.copytree(finished, tmp_path / "run"))


def flip_bits(path: Path) -> None:
    data = bytearray(path.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 64):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


def test_damaged_checkpoints_fall_back_or_fail_clearly(run_dir):
    newest, older = run_dir / "checkpoints/checkpoint_00002.npz", run_dir / "checkpoints/checkpoint_00001.npz"
    flip_bits(newest)
    stale = [run_dir / ".diagnostics.csv.abcd_123.tmp", run_dir / "checkpoints/.checkpoint_00003.npz.x1y2z3w4.tmp"]
    for path in stale:
        path.write_text("left by a killed write")
    [fallback] = run_cases([dict(argv=["resume", str(run_dir), "--frames", "2", "--quiet"])])
    assert fallback["code"] == 0, fallback["stderr"]
    assert "checkpoint_00002.npz: damaged" in fallback["stderr"] and "trying the previous" in fallback["stderr"]
    assert "resuming" in fallback["stdout"] and "at frame 1" in fallback["stdout"]
    assert not any(p.exists() for p in stale)  # leftovers of killed atomic writes are removed on resume
    assert (run_dir / "checkpoints/checkpoint_00002.npz.damaged").exists()
    # every checkpoint damaged: a clear input error, no traceback
    flip_bits(run_dir / "checkpoints/checkpoint_00002.npz")
    flip_bits(older)
    [failed] = run_cases([dict(argv=["resume", str(run_dir), "--quiet"])])
    assert failed["code"] == EXIT_INPUT and "Traceback" not in failed["stderr"], failed["stderr"]
    assert "checkpoint_00001.npz" in failed["stderr"] and "cannot be resumed" in failed["stderr"]


def test_a_second_writer_is_refused_and_a_stale_lock_taken_over(run_dir):
    from rheompm.io.run_lock import LOCK_NAME, RunLock

    lock = RunLock.acquire(run_dir)  # this test process is the other writer
    try:
        done = subprocess.run([sys.executable, "-m", "rheompm", "resume", str(run_dir), "--frames", "3", "--quiet"],
                              capture_output=True, text=True, env=ENV, timeout=120)
    finally:
        lock.release()
    assert done.returncode == EXIT_INPUT and "Traceback" not in done.stderr, done.stderr
    assert f"in use by another rheompm run (process {os.getpid()} on" in done.stderr
    assert not (run_dir / LOCK_NAME).exists()
    # a lock file left by a killed run (no process holds it) is taken over
    (run_dir / LOCK_NAME).write_text(json.dumps(dict(pid=999999999, host="gone", started_utc="then")))
    [result] = run_cases([dict(argv=["resume", str(run_dir), "--frames", "3", "--quiet"])])
    assert result["code"] == 0, result["stderr"]
    assert "taking over the stale lock" in result["stderr"] and "999999999" in result["stderr"]
    assert not (run_dir / LOCK_NAME).exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_cleanly_and_prints_the_resume_command(tmp_path, signum):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "rheompm", "run", TINY, "--out", str(out), "--frames", "100000",
                             "--set", "time.end=1000.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV)
    deadline = time.monotonic() + 120
    while not list((out / "checkpoints").glob("checkpoint_*.npz")) or not list((out / "frames").glob("frame_00002.ply")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr
    assert f"interrupted by {signal.Signals(signum).name}" in stderr
    assert f"continue with: rheompm resume {out} --frames 100000" in stderr
    assert not list(out.rglob(".*.tmp")) and not (out / ".rheompm.lock").exists()
    from rheompm.runtime.runner import Run

    newest = int(stderr.split("the checkpoint of frame ")[1].split()[0])
    run = Run.resume(out)  # loads the checkpoint the message named: it is complete
    assert run.sim.frame == newest
    run.close()


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals reach the main thread")
def test_a_signal_during_a_write_waits_until_the_file_is_complete(tmp_path):
    # CI once caught SIGINT inside np.savez_compressed: zipfile's cleanup then raised a ValueError of its
    # own, and the clean stop became a traceback. The stop must wait until the checkpoint is in place.
    import numpy as np

    from rheompm.errors import Interrupted
    from rheompm.io import atomic_open
    from rheompm.runtime.interrupts import deferred_interrupts, install_signal_handlers, restore_signal_handlers

    target = tmp_path / "checkpoint.npz"
    previous = install_signal_handlers()
    try:
        with pytest.raises(Interrupted, match="SIGINT"):
            with atomic_open(target, "wb") as f:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)  # the handler has run by now: the stop is pending, not raised
                np.savez_compressed(f, x=np.arange(100_000))
        assert np.load(target)["x"].sum() == np.arange(100_000).sum()
        assert not list(tmp_path.glob(".*"))
        # outside a write the stop is immediate; a failed write's own error wins over a pending stop
        install_signal_handlers()
        with pytest.raises(Interrupted, match="SIGTERM"):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        install_signal_handlers()
        with pytest.raises(OSError):
            with deferred_interrupts():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)
                raise OSError("disk full")
        with pytest.raises(Interrupted, match="SIGTERM"):
            with deferred_interrupts():
                pass
    finally:
        restore_signal_handlers(previous)


def test_a_file_size_limit_is_an_io_error_naming_the_file(tmp_path):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))

    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "rheompm", "run", TINY, "--out", str(out)], capture_output=True,
                          text=True, env=ENV, preexec_fn=limit, timeout=120)
    assert done.returncode == EXIT_IO and "Traceback" not in done.stderr, done.stderr
    assert "File too large" in done.stderr and str(out) in done.stderr and "ulimit -f" in done.stderr
    assert not list(out.rglob(".*.tmp"))
