"""The fixed benchmark: a block of liquid at 8 particles per cell dropped in a box.
Throughput is particle-steps per second over K steps after a warm-up, with seconds per phase."""
from __future__ import annotations

import dataclasses
import os
import resource
import sys
import time

from .._core import triad_bytes_per_s
from ..physics.model import Model, box_walls
from ..scene.to_model import material_model
from ..simulation import Simulation, set_threads

BENCH_MATERIALS = {
    "newtonian": dict(model="newtonian", mu=1.0, fv=1.0),
    "xpp": dict(preset="xpp"),
}


class _MaterialFields:
    """Adapter giving rheompm.scene.to_model the fields of a scene material."""

    def __init__(self, name: str, fields: dict):
        self.name, self.fields = name, fields
        self.density, self.sound_speed, self.tait_gamma = 1000.0, 20.0, 7.0

    def viscosity_fields(self) -> dict:
        return dict(self.fields)


def bench_model(model_name: str, particles: int, scheme: str = "explicit-gs4", undo: str = "auto") -> Model:
    if model_name not in BENCH_MATERIALS:
        raise ValueError(f"--model must be one of {', '.join(BENCH_MATERIALS)}, got {model_name!r}")
    cells_per_side = max(2, round((particles / 8) ** (1 / 3)))
    dx = 1.0 / (2 * cells_per_side)  # block fills half of a unit box along each axis
    block = cells_per_side * dx
    from ..physics.model import BodyModel

    body = BodyModel("box", dict(center=[0.5, 0.25 + 0.05, 0.5], size=[block, block, block]), 0, 8, (0.0, 0.0, 0.0))
    walls = box_walls((0, 0, 0), (1, 1, 1), {f"{a}_{s}": ("separate", 0.0, None) for a in "xyz" for s in ("min", "max")})
    return Model(
        origin=(0.0, 0.0, 0.0), size=(1.0, 1.0, 1.0), dx=dx, gravity=(0.0, -9.81, 0.0), scheme=scheme,
        rho_inf=0.5, rho_inf_s=0.5, design="designed", flip=0.95, cfl=0.5, max_dt=0.0, density_mode="continuity",
        frame_dt=1.0, end_time=1.0, materials=(material_model(0, _MaterialFields(model_name, BENCH_MATERIALS[model_name])),),
        bodies=(body,), boundaries=tuple(walls), undo=undo,
    )


def resident_bytes() -> int:
    """This process's resident memory now (Linux /proc/self/statm; else its peak so far)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return peak_resident_bytes()


def peak_resident_bytes() -> int:
    """Peak resident memory of this process: Linux /proc/self/status VmHWM (getrusage's ru_maxrss keeps the
    parent's resident size at the fork across exec, so a bench started from a large process read that);
    else getrusage (kB on Linux, bytes on macOS)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def run_bench(model_name: str = "newtonian", particles: int = 500_000, steps: int = 20, threads: int | None = None,
              warmup: int = 3, scheme: str = "explicit-gs4", undo: str = "auto") -> dict:
    used = set_threads(threads)
    before = resident_bytes()
    sim = Simulation.from_model(bench_model(model_name, particles, scheme, undo))
    # The implicit schemes' adaptive step follows the flow (their first step, from rest, is far above the
    # impact's), so they take it every step; the explicit schemes' stays at the stable limit.
    result = time_steps(sim, steps, warmup, fixed_dt=None if sim.model.implicit else sim.stable_dt())
    memory = _memory(sim, before)  # before the triad's arrays raise the peak
    return dict(model=model_name, scheme=scheme, threads=used, undo=sim.undo_mode, **result, **memory,
                bandwidth=bandwidth_model(sim, result))


def run_scene_bench(scene_path, overrides: dict | None = None, steps: int = 20, threads: int | None = None,
                    warmup: int = 3, allow_large_memory: bool = False, undo: str | None = None) -> dict:
    """Time a scene as `rheompm run` steps it (the stable step of each step, emitters, colliders; no
    output files): ``warmup`` steps from its start, then ``steps`` timed ones. ``undo``: replaces the
    scene's solver.undo."""
    from .memory import check_fits, estimate_scene
    from ..scene import load_scene
    from ..scene.to_model import model_from_scene

    scene = load_scene(scene_path, overrides)
    check_fits(estimate_scene(scene), allow_large_memory)
    used = set_threads(threads)
    before = resident_bytes()
    model = model_from_scene(scene)
    sim = Simulation.from_model(dataclasses.replace(model, undo=undo) if undo else model)
    result = time_steps(sim, steps, warmup)
    memory = _memory(sim, before)  # before the triad's arrays raise the peak
    return dict(scene=str(scene_path), scheme=scene.solver.scheme, threads=used, undo=sim.undo_mode, **result, **memory,
                bandwidth=bandwidth_model(sim, result))


def time_steps(sim: Simulation, steps: int, warmup: int, fixed_dt: float | None = None) -> dict:
    """Step ``warmup`` times, then time ``steps`` steps (of ``fixed_dt``, else each its stable step).
    ``outside_core`` is the time per step spent outside the core's phases: Python between steps (the
    step size, colliders' poses, emitters, the step report)."""
    for _ in range(warmup):
        sim.step(fixed_dt or sim.stable_dt())
    sim.solver.reset_timers()
    n0 = sim.num_particles
    iterations, dt_sum = 0, 0.0
    t0, cpu0 = time.perf_counter(), _cpu_seconds()
    for _ in range(steps):
        dt = fixed_dt or sim.stable_dt()
        iterations += int(sim.step(dt)["linear_iterations"])
        dt_sum += dt
    seconds, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
    n = sim.num_particles
    phases = {k: v / steps for k, v in sim.solver.phase_seconds().items()}
    nodes = sim.solver.nodes
    return dict(
        particles=n, steps=steps, seconds=seconds, linear_iterations_per_step=iterations / steps,
        # Emitters add particles while it runs: the mean count over the timed steps.
        particle_steps_per_s=0.5 * (n0 + n) * steps / seconds,
        # CPU time of all threads: on a loaded machine it varies less than the wall time (threads that wait
        # sleep: OMP_WAIT_POLICY=PASSIVE, rheompm.runtime.cpus).
        cpu_seconds=cpu,
        phases=phases, outside_core=max(0.0, seconds / steps - sum(phases.values())),
        grid_nodes=int(nodes[0] * nodes[1] * nodes[2]), occupied_nodes=int(sim.solver.occupied_nodes()),
        active_block_nodes=64 * int(sim.solver.active_blocks()),
        dt=dt_sum / steps,
    )


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _memory(sim: Simulation, before: int) -> dict:
    # Measured, not counted: what building the model and stepping it added to the process's peak RSS
    # (particles, the grid, scratch), per particle. Meaningful in a fresh process, as `rheompm bench` is.
    grown = max(0, peak_resident_bytes() - before)
    return dict(peak_rss_bytes=grown, peak_rss_bytes_per_particle=round(grown / max(sim.num_particles, 1)))


#: The triad's arrays: 3 x 64 MiB, far beyond any cache of the machines this runs on.
TRIAD_DOUBLES = 1 << 23
LINE = 64  # a grid node is two cache lines: m, v, a, p_m; then f and v~ (later abar)


def phase_traffic(sim: Simulation) -> dict[str, tuple[float, float]]:
    """The memory traffic of each phase of the explicit step, as (bytes per particle, bytes per node of the
    blocks the step visits): every array element a phase reads and every one it writes counted once, as the
    triad counts its arrays (cpp/src/transfers.cpp and explicit_step.cpp have the loops). It is the traffic of a phase that
    streams its data once; with data beyond the caches a phase can only be slower (caches missed more than
    once, or arithmetic). Not modelled: the heat solve, the semi-implicit solves, colliders' fields, the
    wall nodes' own work."""
    m = sim.model
    n = max(sim.num_particles, 1)
    views = sim.particles
    state = sum(views[name].nbytes for name in sim.carried_arrays) / n  # every array the scene carries
    r = 8  # bytes of a Real
    out = 4  # bytes of an output value (sigma_L, p: single precision)
    nonlocal_stress = any(mm.model != "newtonian" and mm.fv < 1 for mm in m.materials)
    apic = m.transfer == "apic"
    from_j = m.density_mode == "J"
    smooth = 2 * r if m.smooth_pressure else 0
    order, x_pred, vec, mat, sym = 4, 3 * r, 3 * r, 9 * r, 6 * r
    density = r if from_j else 4 * r  # J read; or rho, rho' read and written
    # After every 16th step the arrays are permuted: gathered to scratch, copied back.
    reorder = (4 * state + order) / sim.solver.REORDER_INTERVAL
    # The backup copies the arrays a step can write (Solver::for_each_step_array): x, v, a, J, rho, rho',
    # and the outputs p, sigma_L; F, sigma_NL and its rate, C, T and T', q_NL and its rate only where some
    # phase writes them.
    thermal = m.thermal is not None
    solid = "F" in sim.carried_arrays  # F is carried only where a material can be solid
    carries_q = thermal and any(mm.thermal and mm.thermal.get("tau", 0) > 0 and mm.thermal.get("ft", 1) < 1
                                for mm in m.materials)
    written = 7 * out + r * (12 + (9 if solid else 0) + (12 if nonlocal_stress else 0) + (9 if apic else 0)
                             + (2 if thermal else 0) + (6 if carries_q else 0))
    traffic = {
        # read and copied; undo by replay takes no backup (its snapshots, every 16 steps, are outside the core)
        "backup": (2 * written if sim.solver.transactional else 0, 0),
        "predict": (3 * vec + x_pred + 4 + smooth, 0),  # x, v, a -> x~, block index
        "sort": (3 * order + reorder, 0),  # counting sort; every 16 steps the arrays are permuted
        "p2g": (order + x_pred + r + 2 * vec + (mat if apic else 0) + smooth / 2, 2 * LINE + 2 * LINE),  # clear, then sum
        "normalize": (0, 2 * LINE + LINE),  # line 1 read and written, v~ written
        "stress": (order + x_pred + 4 + r + density + 7 * out + (4 * sym if nonlocal_stress else 0),
                   2 * LINE + (LINE if from_j else 0)),  # v~ read, f summed
        "grid_update": (0, 3 * LINE + 4 * LINE),  # abar = f/m + g; then the G2P values
        "boundaries": (0, 2 + 4 + (1 if m.colliders else 0)),  # wall set, ghost and collider flags
        "g2p": (x_pred + 2 * 3 * vec + (2 * mat if solid else 0) + 2 * r + 4 + (mat if apic else 0), 2 * LINE),
        "collide": (2 * vec + vec + (vec if m.colliders else 0), 0),  # clamp: x read and written, v read
    }
    if m.implicit:  # the semi-implicit solves replace these phases' work (their traffic is not modelled)
        del traffic["stress"], traffic["grid_update"]
    return traffic


def bandwidth_model(sim: Simulation, result: dict) -> dict:
    """Each modelled phase's traffic (phase_traffic) over the triad rate measured now with the bench's
    threads: the time the phase would take at the memory bandwidth, next to the measured time."""
    triad = triad_bytes_per_s(TRIAD_DOUBLES, 5)
    nodes = result["active_block_nodes"]
    phases = {}
    for name, (per_particle, per_node) in phase_traffic(sim).items():
        moved = per_particle * result["particles"] + per_node * nodes
        phases[name] = dict(bytes_per_particle=round(per_particle, 1), bytes_per_node=per_node,
                            bytes=moved, limit_s=moved / triad)
    return dict(triad_bytes_per_s=triad, triad=f"core OpenMP triad, 3 x {TRIAD_DOUBLES * 8 >> 20} MiB, best of 5",
                phases=phases)
