"""The memory estimate and the thread-count choice (rheompm/runtime/memory.py, rheompm/runtime/cpus.py)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings

import pytest

from rheompm.runtime import cpus, memory
from rheompm.errors import InputError
from rheompm.scene import load_scene
from rheompm.scene.library import shipped_scene
from rheompm.simulation import Simulation


@pytest.mark.parametrize("name", ["cube_impact_1", "ball_impact_1", "bunny_impact", "melting_cube"])
def test_the_estimate_counts_the_particles_and_nodes_the_solver_gets(name):
    scene = load_scene(shipped_scene(name))
    estimate = memory.estimate_scene(scene)
    sim = Simulation.from_scene(scene)
    assert estimate.nodes == math.prod(sim.solver.nodes)
    # boxes are exact; spheres and meshes are sampled on a lattice, so their count differs a little
    assert estimate.particles == pytest.approx(sim.num_particles, rel=0.05)
    assert estimate.thermal == sim.thermal


def test_the_estimate_includes_what_emitters_insert():
    scene = load_scene(shipped_scene("3d_printing"))
    estimate = memory.estimate_scene(scene)
    sim = Simulation.from_scene(scene)
    inserted = sum(e.count(math.inf) for e in sim.model.emitters)
    assert sim.num_particles == 0 and estimate.particles == pytest.approx(inserted, rel=0.01)


# The bench block's carried optional arrays per model (APIC; xpp adds sigma_NL and its rate).
BENCH_CARRIED = {"newtonian": frozenset({"C"}), "xpp": frozenset({"C", "sigma_nl"})}


@pytest.mark.parametrize("model", ["newtonian", "xpp"])
def test_the_estimate_is_within_30_percent_of_the_measured_peak(model):
    # The solver's part of the estimate (no interpreter base, no frames or checkpoints) against the peak RSS
    # growth `rheompm bench` measures (VmHWM) in a fresh process: the per-particle arrays, their backup and
    # the occupied nodes' share are each a quarter or more of it, so a wrong term shows.
    parent = os.path.dirname(os.path.dirname(os.path.abspath(memory.__file__)))
    done = subprocess.run([sys.executable, "-m", "rheompm", "bench", "--particles", "64000", "--model", model,
                           "--steps", "1", "--warmup", "0", "--threads", "1", "--json"], capture_output=True,
                          text=True, check=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                              [parent, os.environ.get("PYTHONPATH", "")])))
    measured = json.loads(done.stdout[done.stdout.index("{"):done.stdout.rindex("}") + 1])
    estimate = memory.MemoryEstimate(
        measured["particles"], measured["grid_nodes"], False,
        memory.particle_bytes(BENCH_CARRIED[model], copy_undo=True, run=False))
    assert estimate.bytes - memory.BASE_BYTES == pytest.approx(measured["peak_rss_bytes"], rel=0.3)


def test_a_run_beyond_the_available_memory_is_refused_unless_overridden(monkeypatch):
    estimate = memory.MemoryEstimate(particles=10**7, nodes=10**7, thermal=False)
    monkeypatch.setattr(memory, "available_bytes", lambda: 2 * 2**30)
    with pytest.raises(InputError, match=r"needs about 6\.9 GB .* more than the 2\.0 GB of memory available"):
        memory.check_fits(estimate)
    assert memory.check_fits(estimate, allow_large=True) == 2 * 2**30
    monkeypatch.setenv(memory.OVERRIDE_ENV, "1")
    assert memory.check_fits(estimate) == 2 * 2**30
    monkeypatch.setattr(memory, "available_bytes", lambda: 20 * 2**30)
    monkeypatch.delenv(memory.OVERRIDE_ENV)
    assert memory.check_fits(estimate) == 20 * 2**30


def test_available_memory_is_read_from_the_machine():
    available = memory.available_bytes()
    assert available is not None and 0 < available <= os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def test_threads_are_capped_at_the_usable_cpus_and_must_be_positive():
    usable = cpus.usable_cpus()
    assert 1 <= usable <= os.cpu_count()
    with pytest.warns(UserWarning, match=f"--threads {usable + 5}: this process may use {usable} CPU"):
        assert cpus.choose_threads(usable + 5) == usable
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cpus.choose_threads(1) == 1
    with pytest.raises(InputError, match="--threads must be >= 1"):
        cpus.choose_threads(0)


def test_cgroup_cpu_quota_v1_and_v2_the_tightest_ancestor(tmp_path, monkeypatch):
    def tree(files: dict, membership: str):
        root = tmp_path / f"t{len(list(tmp_path.iterdir()))}"
        root.mkdir()
        for rel, text in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text)
        (root / "self_cgroup").write_text(membership)
        return cpus.cgroup_cpu_quota(str(root), str(root / "self_cgroup"))

    # v2: the parent's 1.5 CPUs bind although the process's own cgroup is unlimited
    assert tree({"a/b/cpu.max": "max 100000\n", "a/cpu.max": "150000 100000\n"}, "0::/a/b\n") == 1.5
    # v2 inside a container: its cgroup is the visible root
    assert tree({"cpu.max": "200000 100000\n"}, "0::/\n") == 2.0
    # v1 (cpu,cpuacct hierarchy): 2.5 CPUs; -1 above it is no limit
    assert tree({"cpu,cpuacct/docker/x/cpu.cfs_quota_us": "250000\n", "cpu,cpuacct/docker/x/cpu.cfs_period_us": "100000\n",
                 "cpu,cpuacct/cpu.cfs_quota_us": "-1\n", "cpu,cpuacct/cpu.cfs_period_us": "100000\n"},
                "12:pids:/docker/x\n4:cpu,cpuacct:/docker/x\n0::/\n") == 2.5
    assert tree({"cpu/cpu.cfs_quota_us": "-1\n", "cpu/cpu.cfs_period_us": "100000\n"}, "1:cpu:/\n") is None
    assert tree({}, "0::/\n") is None
    monkeypatch.setattr(cpus, "cgroup_cpu_quota", lambda: 1.5)
    assert cpus.usable_cpus() == 1


def test_the_default_leaves_out_the_cpus_other_processes_keep_busy(monkeypatch):
    assert 0.0 <= cpus.busy_elsewhere(0.05) <= len(os.sched_getaffinity(0)) + 0.01
    monkeypatch.setattr(cpus, "usable_cpus", lambda: 4)
    for busy, expected in [(0.0, 4), (0.4, 4), (1.0, 3), (2.6, 1), (3.9, 1), (7.0, 1)]:
        monkeypatch.setattr(cpus, "busy_elsewhere", lambda interval=0.1, b=busy: b)
        assert cpus.default_threads() == expected, busy


@pytest.mark.parametrize("env, expected", [({}, "PASSIVE"), ({"OMP_WAIT_POLICY": "ACTIVE"}, "ACTIVE"),
                                           ({"GOMP_SPINCOUNT": "1000"}, None)])
def test_openmp_waits_passively_unless_the_user_chose(env, expected):
    clean = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME")}
    done = subprocess.run([sys.executable, "-c", "import os, rheompm; print(os.environ.get('OMP_WAIT_POLICY'))"],
                          env={**clean, **env}, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == str(expected)
