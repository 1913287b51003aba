"""Undo by replay (solver.undo = "replay"): the core keeps no backup; a failed step restores a snapshot
spilled to a file and re-runs the steps since. It must leave the state bit for bit as undo by copy does."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import rheompm
from rheompm.io.spill import SpillFile
from rheompm.scene import scene_from_dict
from rheompm.simulation import PARTICLE_ARRAYS, Simulation

from test_transactional_steps import snapshot, xpp_drop

STEPPER_STATE = ("time", "last_max_speed", "last_sound_speed", "last_affine_isolation", "last_max_accel", "next_id")


def state(sim):
    return dict(snapshot(sim), steps=int(sim.solver.steps), **{k: getattr(sim, k) for k in STEPPER_STATE})


def assert_same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def core_checks_only(sim):
    """Let a too-large step reach the core (try_step refuses one beyond the limit of the state it starts in)."""
    check = sim._beyond_stability_limit
    sim._beyond_stability_limit = lambda dt, report=None: None if report is None else check(dt, report)


@pytest.mark.parametrize("before_steps", [15, 21])  # 15: the failing step reorders; 21: 5 steps after a snapshot
def test_replay_undoes_failed_steps_bit_identically_to_copy(before_steps):
    runs = {}
    for undo in ("copy", "replay"):
        sim = Simulation.from_scene(scene_from_dict(xpp_drop(undo=undo)))
        assert sim.undo_mode == "copy"  # small: auto would copy, and nothing is decided before a step
        for _ in range(before_steps):
            sim.step(sim.stable_dt())
        assert sim.undo_mode == undo and sim.solver.transactional == (undo == "copy")
        before = state(sim)
        # The core detects the failure (inverted particles) and, in replay mode, leaves its writes.
        core_checks_only(sim)
        report = sim.try_step(500 * sim.stable_dt())
        assert not report["ok"] and "stability limit" not in report["quantity"]
        assert 0 <= report["particle"] < sim.num_particles
        assert_same(state(sim), before)
        # A step the core accepts but whose end state is beyond its stability limit: taken back.
        report = sim.try_step(3 * sim.stable_dt())
        assert not report["ok"] and "stability limit" in report["quantity"]
        assert_same(state(sim), before)
        del sim._beyond_stability_limit
        for _ in range(3):
            sim.step(sim.stable_dt())
        runs[undo] = (state(sim), report)
    assert_same(runs["replay"][0], runs["copy"][0])
    assert runs["replay"][1] == runs["copy"][1]
    # ... and both continue as a run that never failed.
    clean = Simulation.from_scene(scene_from_dict(xpp_drop()))
    for _ in range(before_steps + 3):
        clean.step(clean.stable_dt())
    assert_same(state(clean), runs["copy"][0])


def test_replay_retries_a_frame_as_copy_does():
    # advance_frame halves a failed step and retries; the run goes on bit-identically in both modes.
    results = {}
    for undo in ("copy", "replay"):
        sim = Simulation.from_scene(scene_from_dict(xpp_drop(undo=undo)))
        stable = sim.stable_dt
        sim.stable_dt = lambda: 3 * stable()  # every step fails first (beyond the limit), then is halved
        core_checks_only(sim)
        stats = sim.advance_frame()
        assert stats.retries > 0
        results[undo] = (state(sim), stats)
    assert_same(results["replay"][0], results["copy"][0])
    assert results["replay"][1] == results["copy"][1]


def test_a_solver_without_backup_cannot_undo_and_leaves_a_failed_step_to_the_caller():
    sim = Simulation.from_scene(scene_from_dict(xpp_drop()))
    sim.step(sim.stable_dt())
    sim.solver.transactional = False
    assert sim.solver.step(sim.stable_dt())["ok"]
    with pytest.raises(Exception, match="not transactional"):
        sim.solver.undo_step()
    steps = int(sim.solver.steps)
    assert not sim.solver.step(500 * sim.stable_dt())["ok"]
    assert int(sim.solver.steps) == steps + 1  # not restored: Simulation.try_step replays


def test_spill_file_round_trip_of_every_element_type(tmp_path):
    rng = np.random.default_rng(1)
    arrays = [rng.random((1000, 3)), rng.random(7).astype(np.float32), np.arange(5, dtype=np.int64),
              np.arange(9, dtype=np.int32).reshape(3, 3), np.zeros((0, 3))]
    spill = SpillFile(tmp_path)
    assert spill.save(arrays) == sum(a.nbytes for a in arrays)
    assert os.listdir(tmp_path) == []  # unnamed: nothing to clean up after a crash
    saved = [a.copy() for a in arrays]
    for a in arrays:
        a[...] = 0
    spill.load(arrays)
    for a, b in zip(arrays, saved):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="shape or type"):
        spill.load(arrays[:2])
    spill.close()


# The child imports the package this test imported (an installed one in CI, src/ in a checkout).
PACKAGE_PARENT = os.path.dirname(os.path.dirname(os.path.abspath(rheompm.__file__)))


def test_bench_reports_the_undo_mode_and_no_backup_traffic_with_replay():
    from rheompm.runtime.bench import run_bench

    copy, replay = (run_bench(particles=4096, steps=1, warmup=1, threads=1, undo=u) for u in ("copy", "replay"))
    assert (copy["undo"], replay["undo"]) == ("copy", "replay")
    assert copy["bandwidth"]["phases"]["backup"]["bytes_per_particle"] > 150
    assert replay["bandwidth"]["phases"]["backup"]["bytes_per_particle"] == 0 and replay["phases"]["backup"] == 0


def bench_peak(undo: str, particles: int) -> dict:
    out = subprocess.run([sys.executable, "-m", "rheompm", "bench", "--particles", str(particles), "--steps", "1",
                          "--warmup", "1", "--threads", "1", "--undo", undo, "--json"],
                         capture_output=True, text=True, check=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join([PACKAGE_PARENT, os.environ.get("PYTHONPATH", "")])))
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_bench_reports_replay_and_its_smaller_peak_memory():
    # The copy backs up x, v, a, J, rho, rho', sigma_L, p and C (APIC): 196 B per particle, and keeps the
    # reorder's permutation (4 B); replay takes neither and permutes in the predicted positions' buffer. A
    # transient of about 40 B inside the step was hidden under the backup (docs/performance.md): measured
    # 157-159 B saved here, the allocator's history moving it by a few. Fresh processes: peak RSS is per process
    # (VmHWM: getrusage's peak would carry this test process's size at the fork into the child).
    copy, replay = bench_peak("copy", 64_000), bench_peak("replay", 64_000)
    assert (copy["undo"], replay["undo"]) == ("copy", "replay")
    saved = copy["peak_rss_bytes_per_particle"] - replay["peak_rss_bytes_per_particle"]
    assert 100 < saved < 250, saved


def test_replay_follows_an_emitter_through_the_undone_steps():
    # The nozzle inserts particles every step: a replay must re-insert the same ones (count, ids, state).
    from test_emitter import scene

    runs = {}
    for undo in ("copy", "replay"):
        data = scene(dict(rate=3e-3, start=0.0, end=0.2, path=[dict(t=0.0, position=[0.2, 0.3, 0.2])]),
                     solver=dict(undo=undo))
        sim = Simulation.from_scene(scene_from_dict(data))
        core_checks_only(sim)
        counts = []
        for k in range(24):
            if k % 5 == 4 and sim.num_particles:
                before = state(sim)
                assert not sim.try_step(500 * sim.stable_dt())["ok"]
                assert_same(state(sim), before)
            sim.step(sim.stable_dt())
            counts.append(sim.num_particles)
        assert counts[-1] > counts[len(counts) // 2] > 0  # emitted between the failures
        runs[undo] = state(sim)
    assert_same(runs["replay"], runs["copy"])
