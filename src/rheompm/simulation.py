"""A running simulation: the model (parameters), the state (particle arrays held by the C++ solver)
and the stepper (``step``, ``advance_frame``). Usable from a notebook::

    sim = Simulation.from_scene(load_scene("scenes/cube_impact_1.toml"))
    sim.advance_frame()
    positions = sim.particles["x"]          # numpy view, (N, 3)
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ._core import mpm as _mpm
from .errors import InputError, SimulationError
from .physics.model import DENSITY_CODES, SURFACE_PRESSURE_CODES, Model
from .geometry.sampling import sample_body
from .physics.timestep import implicit_dt, stable_dt

TRANSFER_CODES = {"apic": _mpm.TRANSFER_APIC, "pic-flip": _mpm.TRANSFER_PIC_FLIP}
PARTICLE_ARRAYS = (
    "x", "v", "a", "C", "F", "sigma_nl", "sigma_nl_rate", "sigma_l", "mass", "volume0", "J",
    "pressure", "density", "density_rate", "T", "T_rate", "q_nl", "q_nl_rate", "material", "id",
)


@dataclass
class FrameStats:
    frame: int
    t: float
    substeps: int
    dt_min: float
    dt_max: float
    clamped: int
    retries: int = 0  # failed steps retried at half the step size (transactional steps)
    linear_iterations: int = 0  # semi-implicit schemes: CG iterations summed over the frame's steps
    linear_residual_max: float = 0.0  # and the largest final relative residual among them


def set_threads(threads: int | None) -> int:
    """Set the OpenMP thread count (None keeps the default); returns the count in use."""
    if threads is not None:
        if threads < 1:
            raise InputError(f"--threads must be >= 1, got {threads}")
        _mpm.set_num_threads(int(threads))
    return int(_mpm.max_threads())


#: Rows per chunk of max_row_norm: its temporaries stay below 3 MB.
NORM_CHUNK = 65536


def max_row_norm(a: np.ndarray) -> float:
    """max_i |a_i| over the rows of an (N, 3) array (0 when empty), the bits of np.linalg.norm(a, axis=1).max(),
    in chunks: over the whole array its temporaries held 40 bytes per particle, the largest transient of
    a step (docs/performance.md, "The transient inside a step")."""
    return max((float(np.max(np.linalg.norm(a[s:s + NORM_CHUNK], axis=1))) for s in range(0, len(a), NORM_CHUNK)),
               default=0.0)


def warn_overlaps(model: Model, sampled: list[np.ndarray]) -> None:
    """Warn about bodies that overlap: each fills the shared volume, which then holds twice the mass.
    Overlap is measured on the coarsest sub-lattice of the bodies (cells of dx / its points per axis)."""
    if len(sampled) < 2:
        return
    h = model.dx / min(round(b.particles_per_cell ** (1 / 3)) for b in model.bodies)
    cells = [np.unique(np.floor((pts - np.asarray(model.origin)) / h).astype(np.int64) @ np.array([1 << 42, 1 << 21, 1]))
             for pts in sampled]
    for i in range(len(cells)):
        for j in range(i + 1, len(cells)):
            shared = len(np.intersect1d(cells[i], cells[j], assume_unique=True))
            if shared:
                a, b = model.bodies[i], model.bodies[j]
                smaller = min(len(cells[i]), len(cells[j]))
                warnings.warn(
                    f"bodies[{i}] ({a.shape}) and bodies[{j}] ({b.shape}) overlap in about {shared * h**3:.3g} m^3 "
                    f"({100 * shared / smaller:.0f}% of the smaller one): both fill it, so it holds twice the "
                    "mass; move or shrink one of them", stacklevel=4)


class Simulation:
    def __init__(self, model: Model):
        self.model = model
        dynamics, stress = model.integrators()
        self.solver = _mpm.Solver(
            list(model.origin), list(model.size), model.dx, dynamics, stress, model.flip, list(model.gravity),
            DENSITY_CODES[model.density_mode], [m.core_dict() for m in model.materials], model.wall_boundaries(),
            model.thermal_params(), model.implicit_params(), transfer=TRANSFER_CODES[model.transfer],
            smooth_pressure=model.smooth_pressure, wall_ghosts=model.wall_ghosts,
            free_surface_pressure=SURFACE_PRESSURE_CODES[model.free_surface_pressure],
        )
        for collider in model.colliders:
            self.solver.add_collider(collider.core)
        self.limits = model.step_limits()
        if not model.implicit and min(self.limits.oscillation, self.limits.damping) == 0.0:
            raise InputError(
                f"solver.rho_inf = {model.rho_inf}, solver.rho_inf_s = {model.rho_inf_s}: the explicit scheme is "
                "unstable at every step size there (docs/derivations.md, explicit limits); use rho_inf < 1 "
                "(default 0.5) or solver.scheme = \"semi-implicit-gs4\"")
        self.rates = model.material_rates()
        self.time = 0.0
        self.frame = 0
        # Speeds measured by the last step; they set the next step's size (saved in checkpoints).
        self.last_max_speed: float | None = None
        self.last_sound_speed: float | None = None
        self.last_max_accel = 0.0  # implicit schemes: the largest particle acceleration (their step rule)
        # APIC: the largest isolation of a particle's affine mode in the last step (timestep.py).
        self.last_affine_isolation = 0.0
        self.speed_limit = math.inf
        self.retries = 0  # failed steps retried with a smaller dt since the start (advance_frame)
        # How a failed step is undone (docs/mpm.md, "Steps are transactional"): "copy" (the core backs up
        # the arrays a step writes), "replay" (a snapshot in a spill file every REPLAY_INTERVAL steps, and
        # the steps since re-run), "auto" (replay from AUTO_REPLAY_PARTICLES particles on).
        self.undo = model.undo
        self.undo_dir = None  # replay's spill file: here (rheompm run: the run's directory), else the temp dir
        self._replay: _ReplayLog | None = None
        # Emitters: particles inserted so far by each, and the id the next inserted particle gets.
        self.emitted = [0] * len(model.emitters)
        self.next_id = 0

    #: advance_frame halves a failed step's dt this many times before it gives up.
    MAX_RETRIES = 4
    #: undo = "auto" replays from this many particles on: the backup of the arrays a step writes (about
    #: 200 B per particle) is then over 200 MB; below, copying it is cheaper than spilling a snapshot.
    AUTO_REPLAY_PARTICLES = 1_000_000
    #: undo = "replay": a snapshot every this many steps, so a failed step re-runs at most this many less one.
    REPLAY_INTERVAL = 16

    @property
    def speed_limit(self) -> float:
        """A speed no liquid here can reach: a step beyond it has blown up and fails (the core checks it
        before the step commits)."""
        return float(self.solver.speed_limit)

    @speed_limit.setter
    def speed_limit(self, value: float) -> None:
        self.solver.speed_limit = float(value)

    # ---- construction ----------------------------------------------------------------------------
    @classmethod
    def from_model(cls, model: Model) -> "Simulation":
        sim = cls(model)
        sim.seed_bodies()
        return sim

    @classmethod
    def from_scene(cls, scene) -> "Simulation":
        from .scene.to_model import model_from_scene

        return cls.from_model(model_from_scene(scene))

    def seed_bodies(self) -> None:
        """Fill the particle arrays from the model's bodies (at rest in F, stress-free)."""
        sampled = []
        for i, body in enumerate(self.model.bodies):
            pts, vol = sample_body(body.shape, body.params, self.model.dx, body.particles_per_cell, self.model.origin)
            if len(pts) == 0:
                what = f"{body.shape} {body.params['path']}" if body.shape == "mesh" else body.shape
                raise InputError(f"bodies[{i}] ({what}) holds no particle at dx = {self.model.dx:g} m: it is thinner "
                                 "than the particle spacing or encloses no volume; use a finer grid or a larger body")
            self._append_particles(pts, body.velocity, vol, body.material, body.temperature)
            sampled.append(pts)
        warn_overlaps(self.model, sampled)
        self._set_speed_limit()
        self.initialize_rates()

    def initialize_rates(self) -> None:
        """Acceleration and stress/density rates consistent with the current state (GS4 needs them)."""
        self.forget_replay()  # the state was set, not stepped to
        self._pose_colliders(self.time, self.time)
        report = self.solver.initialize_rates()
        if not report["ok"]:
            self._fail(report["quantity"], int(report["particle"]))

    def _set_speed_limit(self) -> None:
        """A speed no liquid here can reach: beyond it the run has blown up."""
        v = self.particles["v"]
        v0 = max([max_row_norm(v)]
                 + [e.max_speed for e in self.model.emitters])
        g = float(np.linalg.norm(self.model.gravity))
        fall = math.sqrt(2.0 * g * max(self.model.size))
        waves = max(m.sound_speed for m in self.model.materials) + self.rates.elastic_speed
        self.speed_limit = 10.0 * max(v0, fall, waves)

    # ---- state -----------------------------------------------------------------------------------
    @property
    def particles(self) -> dict[str, np.ndarray]:
        """Numpy views of the particle arrays, fresh on every access. A view keeps the solver alive; once
        particles are added (emitters) it no longer follows the simulation but still reads, safely, the
        values at the growth: read ``sim.particles`` again (docs/mpm.md, "Particle views")."""
        return {name: getattr(self.solver, name) for name in PARTICLE_ARRAYS}

    @property
    def carried_arrays(self) -> tuple[str, ...]:
        """The particle arrays this scene holds; the others (F unless a material can be solid, C without
        APIC, sigma_NL and its rate without a non-local material, T and T' without heat transfer, q_NL and its
        rate unless it has a history) are not allocated and read as read-only zeros (docs/outputs.md)."""
        absent = set(self.solver.absent_arrays)
        return tuple(name for name in PARTICLE_ARRAYS if name not in absent)

    def by_id(self, name: str) -> np.ndarray:
        """A copy of a particle array in particle-id order (memory order changes as particles are sorted)."""
        p = self.particles
        return p[name][np.argsort(p["id"])].copy()

    @property
    def num_particles(self) -> int:
        return int(self.solver.num_particles)

    # ---- stepping --------------------------------------------------------------------------------
    def _set_initial_maxima(self) -> None:
        """Before the first step: the fastest particle and the materials' sound speed stand for the last step's."""
        if self.last_max_speed is None:
            v = self.particles["v"]
            self.last_max_speed = max_row_norm(v)
            self.last_sound_speed = max(m.sound_speed for m in self.model.materials)

    def stable_dt(self) -> float:
        if self.model.fixed_dt > 0:
            return self.model.fixed_dt
        self._set_initial_maxima()
        max_dt = self.model.max_dt if self.model.max_dt > 0 else self.model.frame_dt
        speed, sound = self.last_max_speed, self.last_sound_speed
        # A moving collider pushes the liquid at its own speed from the step it touches it on.
        horizon = self.time + max_dt
        speed = max([speed] + [c.max_speed(self.time, horizon) for c in self.model.colliders])
        # A nozzle still emitting bounds the step by its exit speed, so that particles inserted after the
        # step have flown less than a cell (also while the domain is still empty).
        for e in self.model.emitters:
            if self.time < e.end:
                speed = max(speed, e.max_speed)
                sound = max(sound, self.model.materials[e.material].sound_speed)
        if self.model.implicit:
            solid = max(math.sqrt(m.solid_shear_modulus / m.density) for m in self.model.materials)
            accel = max(float(np.linalg.norm(self.model.gravity)), self.last_max_accel)
            return implicit_dt(self.model.dx, speed, accel, solid, self.model.cfl, max_dt)
        return stable_dt(self.model.dx, speed, sound, self.rates, self.limits, self.model.cfl, max_dt,
                         self.last_affine_isolation)

    def _pose_colliders(self, t0: float, t1: float) -> None:
        """Each collider's pose at t1 and the rigid velocity that brings it there from t0."""
        for i, collider in enumerate(self.model.colliders):
            self.solver.set_collider_pose(i, *collider.step_pose(t0, t1).core_args())

    def stability_limit(self, max_speed: float, sound_speed: float, affine_isolation: float) -> float:
        """The explicit schemes' stability limit on dt (the step rule at cfl = 1) for a state with these
        maxima; inf for the semi-implicit schemes, whose step rule bounds accuracy, not stability."""
        if self.model.implicit:
            return math.inf
        return stable_dt(self.model.dx, max_speed, sound_speed, self.rates, self.limits, 1.0, math.inf,
                         affine_isolation)

    def _beyond_stability_limit(self, dt: float, report: dict | None = None) -> dict | None:
        """A failed report if dt exceeds the stability limit of the current state and, given the report of
        the step just taken, of the state it reached (an explicit step beyond it is not a solution; APIC,
        which does not damp the growing modes, runs away within a few such steps)."""
        if self.model.implicit or self.num_particles == 0:
            return None
        self._set_initial_maxima()
        speed, sound = self.last_max_speed, self.last_sound_speed
        isolation = self.last_affine_isolation
        if report is not None:
            speed, sound = max(speed, report["max_speed"]), max(sound, report["max_sound_speed"])
            isolation = max(isolation, report["max_affine_isolation"])
        limit = self.stability_limit(speed, sound, isolation)
        if dt <= limit * (1.0 + 1e-6):
            return None
        failed = dict(report or {}, ok=False, particle=-1)
        failed["quantity"] = (f"a step of {dt:.3g} s beyond the explicit stability limit {limit:.3g} s "
                              f"(fastest particle {speed:.3g} m/s, sound speed {sound:.3g} m/s)")
        return failed

    def try_step(self, dt: float) -> dict:
        """One step of dt, committed only if it succeeds; returns the core's report. On failure
        (``report["ok"]`` False, with ``quantity`` and ``particle``) the state is exactly as before the
        call: particle arrays bit for bit, time, step count, rates; retry with a smaller dt. An explicit step
        longer than the stability limit of the state it starts or ends in fails too."""
        refused = self._beyond_stability_limit(dt)
        if refused is not None:
            return refused
        replay = self._replaying()
        if replay:
            self._replay.before_step(self)
        time = self.time
        self._pose_colliders(time, time + dt)
        report = self.solver.step(dt)
        if not report["ok"]:
            return self._replay.take_back(self, time, report) if replay else report
        refused = self._beyond_stability_limit(dt, report)
        if refused is not None:
            if replay:
                self._replay.take_back(self, time)
            else:
                self.solver.undo_step()
            return refused
        self._commit(dt, report)
        if replay:
            self._replay.record(time, dt)
        return report

    @property
    def undo_mode(self) -> str:
        """How a failed step is being undone now: "copy" or "replay" (undo = "auto" switches to replay
        once the run has AUTO_REPLAY_PARTICLES particles)."""
        return "copy" if self.solver.transactional else "replay"

    def _replaying(self) -> bool:
        if self.solver.transactional and (self.undo == "replay" or (
                self.undo == "auto" and self.num_particles >= self.AUTO_REPLAY_PARTICLES)):
            self.solver.transactional = False  # frees the core's backup
        if not self.solver.transactional and self._replay is None:
            self._replay = _ReplayLog(self.undo_dir)
        return not self.solver.transactional

    def forget_replay(self) -> None:
        """The state was set other than by steps (a checkpoint loaded, arrays edited): the next step takes a
        new snapshot, or a failed step would replay from the state before the change."""
        if self._replay is not None:
            self._replay.forget()

    def _commit(self, dt: float, report: dict) -> None:
        """What a successful core step changes besides the particles: time, the maxima, emitted particles."""
        self.time += dt
        self.last_max_speed = float(report["max_speed"])
        self.last_sound_speed = float(report["max_sound_speed"])
        self.last_affine_isolation = float(report["max_affine_isolation"])
        if self.model.implicit:
            self.last_max_accel = max_row_norm(self.particles["a"])
        self.emit()

    def step(self, dt: float) -> dict:
        """One step of dt; a step that fails raises SimulationError (naming the time, particle and quantity)
        and leaves the state unchanged (see try_step)."""
        report = self.try_step(dt)
        if not report["ok"]:
            self._fail(report["quantity"], int(report["particle"]), f"step dt = {dt:.3g} s")
        return report

    def emit(self) -> int:
        """Insert the particles the emitters released up to now (docs/printing.md); returns how many.

        New particles are stress-free with F = I, J = 1, rho = rho0, T = T_inj, and a = gravity (their free
        flight, the acceleration the GS4 predictor of the next step uses)."""
        added = 0
        for i, e in enumerate(self.model.emitters):
            first, last = self.emitted[i], e.count(self.time)
            if last <= first:
                continue
            x, v = e.new_particles(first, last, self.time, self.model.gravity)
            rows = self._append_particles(x, v, e.particle_volume, e.material, e.temperature)
            self.particles["a"][rows] = self.model.gravity
            self.emitted[i] = last
            added += last - first
            # The next step's size must allow for the new particles' speed and sound speed.
            self.last_max_speed = max(self.last_max_speed, float(np.max(np.linalg.norm(v, axis=1))))
            self.last_sound_speed = max(self.last_sound_speed, self.model.materials[e.material].sound_speed)
            if self.model.transfer == "apic":
                self.last_affine_isolation = 1.0  # a new particle may be alone on its nodes
        return added

    def _append_particles(self, x, v, volume, material: int, temperature: float) -> slice:
        """New stress-free particles (F = I, J = 1, rho = rho0, every rate zero) after the existing ones,
        with ids continuing from the last; returns their rows."""
        n0, k = self.num_particles, len(x)
        self.solver.resize(n0 + k)
        p = self.particles
        rows = slice(n0, n0 + k)
        density = self.model.materials[material].density
        carried = self.carried_arrays
        for name in carried:
            p[name][rows] = 0
        if "F" in carried:
            p["F"][rows, 0] = p["F"][rows, 4] = p["F"][rows, 8] = 1.0
        p["J"][rows] = 1.0
        p["x"][rows] = x
        p["v"][rows] = v
        p["volume0"][rows] = volume
        p["mass"][rows] = np.asarray(volume) * density
        p["density"][rows] = density
        p["material"][rows] = material
        if "T" in carried:
            p["T"][rows] = temperature
        p["id"][rows] = np.arange(self.next_id, self.next_id + k)
        self.next_id += k
        return rows

    def _fail(self, quantity: str, index: int, steps: str = "") -> None:
        where = f"particle {int(self.particles['id'][index])} has" if 0 <= index < self.num_particles else "the run has"
        raise SimulationError(
            f"unstable at frame {self.frame + 1}, t = {self.time:.6g} s: {where} {quantity}"
            f"{f' ({steps})' if steps else ''}. "
            "Lower solver.cfl or set solver.max_dt, or raise the resolution; the last checkpoint is kept."
        )

    def advance_frame(self) -> FrameStats:
        """Step until the next frame time, landing on it exactly."""
        target = (self.frame + 1) * self.model.frame_dt
        substeps, dt_min, dt_max, clamped, retries = 0, math.inf, 0.0, 0, 0
        iterations, residual = 0, 0.0
        while target - self.time > 1e-12 * max(1.0, target):
            dt = self.stable_dt()
            remaining = target - self.time
            if dt >= remaining * (1.0 - 1e-9):  # land on the frame; round-off must not add a step
                dt = remaining
            elif dt > 0.5 * remaining:
                dt = 0.5 * remaining  # two even steps rather than a sliver at the end
            if dt < 1e-14 * self.model.frame_dt:
                self._fail(f"a collapsing time step ({dt:.3g} s)", -1)
            report = self.try_step(dt)
            for _ in range(self.MAX_RETRIES):  # a failed step changed nothing: halve it and try again
                if report["ok"]:
                    break
                dt *= 0.5
                retries += 1
                self.retries += 1
                report = self.try_step(dt)
            if not report["ok"]:
                self._fail(report["quantity"], int(report["particle"]),
                           f"the step failed at dt = {dt * 2 ** self.MAX_RETRIES:.3g} s and at each of "
                           f"{self.MAX_RETRIES} halvings down to {dt:.3g} s")
            substeps += 1
            dt_min, dt_max = min(dt_min, dt), max(dt_max, dt)
            clamped += int(report["clamped"])
            iterations += int(report["linear_iterations"])
            residual = max(residual, float(report["linear_residual"]))
        self.time = target
        self.frame += 1
        return FrameStats(self.frame, self.time, substeps, dt_min, dt_max, clamped, retries, iterations, residual)

    # ---- measurements ----------------------------------------------------------------------------
    @property
    def thermal(self) -> bool:
        return self.model.thermal is not None

    def phase(self) -> np.ndarray:
        """I_s per particle: 1 solid (T < T_m of a material with a solid phase), 0 fluid."""
        p = self.particles
        tm = np.array([m.thermal["melting_point"] if m.thermal and m.thermal["has_solid"] else -np.inf
                       for m in self.model.materials])
        return (p["T"] < tm[p["material"]]).astype(np.int32)

    def total_heat(self) -> float:
        """sum m H(T) over the particles, H = c T + L phi(T) with the melt fraction phi of the
        material's latent heat (docs/derivations.md) [J when T is in K and c in J/(kg K)]."""
        p = self.particles
        heat = 0.0
        for index, m in enumerate(self.model.materials):
            if not m.thermal:
                continue
            mine = p["material"] == index
            T, th = p["T"][mine], m.thermal
            H = th["c"] * T
            if th["latent_heat"] > 0:
                s = np.clip((T - th["melting_point"]) / th["melting_range"] + 0.5, 0.0, 1.0)
                H = H + th["latent_heat"] * np.where(s <= 0.5, 2 * s**2, 1 - 2 * (1 - s)**2)
            heat += float(np.sum(p["mass"][mine] * H))
        return heat

    def body_geometry(self) -> dict:
        """Geometric measures of the bodies, independent of the density: the 99.5th percentile of the
        particles' y (top_height: the top surface, blind to a few drops flying above it) and the volume of
        the grid cells holding at least one particle (occupied_volume; exact for a body filling whole
        cells, one partly filled surface layer too much otherwise)."""
        x = self.particles["x"]
        if len(x) == 0:
            return dict(occupied_volume=0.0, top_height=0.0)
        dx = self.model.dx
        cells = np.floor((x - np.asarray(self.model.origin)) / dx).astype(np.int64)
        # One flag per cell of the particles' bounding box (at most the grid's cells, a byte each): np.unique
        # of the rows took 2.4 s per frame at 524K particles (docs/performance.md), this takes milliseconds.
        cells -= cells.min(axis=0)
        span = cells.max(axis=0) + 1
        filled = np.zeros(int(np.prod(span)), dtype=bool)
        filled[(cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]] = True
        occupied = int(np.count_nonzero(filled))
        return dict(occupied_volume=float(occupied * dx**3), top_height=float(np.percentile(x[:, 1], 99.5)))

    def diagnostics(self) -> dict:
        p = self.particles
        m, v = p["mass"], p["v"]
        momentum = (m[:, None] * v).sum(axis=0)
        speed = np.linalg.norm(v, axis=1)
        _, volume = self.solver.grid_mass_and_volume()
        return dict(
            particles=self.num_particles,
            mass=float(m.sum()),
            volume=volume,
            **self.body_geometry(),
            kinetic_energy=float(0.5 * np.sum(m * speed**2)),
            px=float(momentum[0]), py=float(momentum[1]), pz=float(momentum[2]),
            max_speed=float(speed.max()) if len(speed) else 0.0,
        )


class _ReplayLog:
    """Undo by replay: a snapshot of the state (particle arrays in a spill file, the stepper's scalars)
    and the steps committed since; a failed step restores the snapshot and re-runs them. Exact because a
    step depends on nothing else (collider poses, emitters and the block reorder follow the time and the
    step count: the property that makes a resumed run bit-identical)."""

    SCALARS = ("last_max_speed", "last_sound_speed", "last_max_accel", "last_affine_isolation", "next_id")

    def __init__(self, directory):
        from .io.spill import SpillFile

        self.spill = SpillFile(directory)
        self.steps: list[tuple[float, float]] = []  # (time at its start, dt) of each step since the snapshot
        self.state: dict | None = None

    def forget(self) -> None:
        self.state = None

    def before_step(self, sim: Simulation) -> None:
        """A new snapshot unless the current one is fresh and still the start of the recorded steps."""
        if (self.state is None or len(self.steps) >= sim.REPLAY_INTERVAL
                or int(sim.solver.steps) != self.state["steps"] + len(self.steps)):
            self._snapshot(sim)

    def _snapshot(self, sim: Simulation) -> None:
        self.spill.save(np.asarray(view) for view in self._views(sim))
        self.state = dict({k: getattr(sim, k) for k in self.SCALARS}, steps=int(sim.solver.steps),
                          particles=sim.num_particles, emitted=list(sim.emitted))
        self.steps = []

    def record(self, time: float, dt: float) -> None:
        self.steps.append((time, dt))

    def take_back(self, sim: Simulation, time: float, report: dict | None = None) -> dict | None:
        """The state from before the step that began at ``time``: the snapshot, then the steps since. A
        failed core report's particle index is mapped to the restored memory order."""
        failed_id = -1
        if report is not None and 0 <= int(report["particle"]) < sim.num_particles:
            failed_id = int(sim.particles["id"][int(report["particle"])])
        st = self.state
        sim.solver.resize(st["particles"])
        self.spill.load(np.asarray(view) for view in self._views(sim))
        sim.solver.steps = st["steps"]
        for k in self.SCALARS:
            setattr(sim, k, st[k])
        sim.emitted = list(st["emitted"])
        for t, dt in self.steps:
            sim.time = t
            sim._pose_colliders(t, t + dt)
            replayed = sim.solver.step(dt)
            if not replayed["ok"]:
                raise SimulationError(f"replaying the step at t = {t:.6g} s (dt = {dt:.3g} s) failed where it had "
                                      f"succeeded ({replayed['quantity']}): the run is not reproducible; use "
                                      'solver.undo = "copy"')
            sim._commit(dt, replayed)
        sim.time = time
        if self.steps:  # a retry from here (advance_frame halves dt) then re-runs nothing
            self._snapshot(sim)
        if report is None:
            return None
        report = dict(report)
        if failed_id >= 0:
            report["particle"] = int(np.flatnonzero(sim.particles["id"] == failed_id)[0])
        return report

    @staticmethod
    def _views(sim: Simulation):
        views = sim.particles
        return [views[name] for name in sim.carried_arrays]
