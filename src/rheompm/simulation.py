"""A running simulation: the model (parameters), the state (particle arrays held by the C++ solver)
and the stepper (``step``, ``advance_frame``). Usable from a notebook::

    sim = Simulation.from_scene(load_scene("scenes/cube_impact_1.toml"))
    sim.advance_frame()
    positions = sim.particles["x"]          # numpy view, (N, 3)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._core import mpm as _mpm
from .errors import InputError, SimulationError
from .model import DENSITY_CODES, Model
from .sampling import sample_body
from .timestep import stable_dt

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


def set_threads(threads: int | None) -> int:
    """Set the OpenMP thread count (None keeps the default); returns the count in use."""
    if threads is not None:
        if threads < 1:
            raise InputError(f"--threads must be >= 1, got {threads}")
        _mpm.set_num_threads(int(threads))
    return int(_mpm.max_threads())


class Simulation:
    def __init__(self, model: Model):
        self.model = model
        dynamics, stress = model.integrators()
        self.solver = _mpm.Solver(
            list(model.origin), list(model.size), model.dx, dynamics, stress, model.flip, list(model.gravity),
            DENSITY_CODES[model.density_mode], [m.core_dict() for m in model.materials], model.wall_boundaries(),
            model.thermal_params(), transfer=TRANSFER_CODES[model.transfer], smooth_pressure=model.smooth_pressure,
            wall_ghosts=model.wall_ghosts,
        )
        for collider in model.colliders:
            self.solver.add_collider(collider.core)
        self.limits = model.step_limits()
        if min(self.limits.oscillation, self.limits.damping) == 0.0:
            raise InputError(
                f"solver.rho_inf = {model.rho_inf}, solver.rho_inf_s = {model.rho_inf_s}: the explicit scheme is "
                "unstable at every step size there (docs/derivations.md, explicit limits); use rho_inf < 1 "
                "(default 0.5)")
        self.rates = model.material_rates()
        self.time = 0.0
        self.frame = 0
        # Speeds measured by the last step; they set the next step's size (saved in checkpoints).
        self.last_max_speed: float | None = None
        self.last_sound_speed: float | None = None
        self.speed_limit = math.inf
        # Emitters: particles inserted so far by each, and the id the next inserted particle gets.
        self.emitted = [0] * len(model.emitters)
        self.next_id = 0

    # ---- construction ----------------------------------------------------------------------------
    @classmethod
    def from_model(cls, model: Model) -> "Simulation":
        sim = cls(model)
        sim.seed_bodies()
        return sim

    @classmethod
    def from_scene(cls, scene) -> "Simulation":
        from .scene_model import model_from_scene

        return cls.from_model(model_from_scene(scene))

    def seed_bodies(self) -> None:
        """Fill the particle arrays from the model's bodies (at rest in F, stress-free)."""
        for body in self.model.bodies:
            pts, vol = sample_body(body.shape, body.params, self.model.dx, body.particles_per_cell, self.model.origin)
            self._append_particles(pts, body.velocity, vol, body.material, body.temperature)
        self._set_speed_limit()
        self.initialize_rates()

    def initialize_rates(self) -> None:
        """Acceleration and stress/density rates consistent with the current state (GS4 needs them)."""
        self._pose_colliders(self.time, self.time)
        report = self.solver.initialize_rates()
        if not report["ok"]:
            self._fail(report["quantity"], int(report["particle"]))

    def _set_speed_limit(self) -> None:
        """A speed no liquid here can reach: beyond it the run has blown up."""
        v = self.particles["v"]
        v0 = max([float(np.max(np.linalg.norm(v, axis=1))) if len(v) else 0.0]
                 + [e.max_speed for e in self.model.emitters])
        g = float(np.linalg.norm(self.model.gravity))
        fall = math.sqrt(2.0 * g * max(self.model.size))
        waves = max(m.sound_speed for m in self.model.materials) + self.rates.elastic_speed
        self.speed_limit = 10.0 * max(v0, fall, waves)

    # ---- state -----------------------------------------------------------------------------------
    @property
    def particles(self) -> dict[str, np.ndarray]:
        """Numpy views of the particle arrays (valid until the particle count changes)."""
        return {name: getattr(self.solver, name) for name in PARTICLE_ARRAYS}

    def by_id(self, name: str) -> np.ndarray:
        """A copy of a particle array in particle-id order (memory order changes as particles are sorted)."""
        p = self.particles
        return p[name][np.argsort(p["id"])].copy()

    @property
    def num_particles(self) -> int:
        return int(self.solver.num_particles)

    # ---- stepping --------------------------------------------------------------------------------
    def stable_dt(self) -> float:
        if self.last_max_speed is None:
            v = self.particles["v"]
            self.last_max_speed = float(np.max(np.linalg.norm(v, axis=1))) if len(v) else 0.0
            self.last_sound_speed = max(m.sound_speed for m in self.model.materials)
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
        return stable_dt(self.model.dx, speed, sound, self.rates, self.limits, self.model.cfl, max_dt)

    def _pose_colliders(self, t0: float, t1: float) -> None:
        """Each collider's pose at t1 and the rigid velocity that brings it there from t0."""
        for i, collider in enumerate(self.model.colliders):
            self.solver.set_collider_pose(i, *collider.step_pose(t0, t1).core_args())

    def step(self, dt: float) -> dict:
        self._pose_colliders(self.time, self.time + dt)
        report = self.solver.step(dt)
        if not report["ok"]:
            self._fail(report["quantity"], int(report["particle"]))
        self.time += dt
        self.last_max_speed = float(report["max_speed"])
        self.last_sound_speed = float(report["max_sound_speed"])
        if self.last_max_speed > self.speed_limit:
            speeds = np.linalg.norm(self.particles["v"], axis=1)
            self._fail(f"speed {self.last_max_speed:.4g} m/s above the runaway limit {self.speed_limit:.4g} m/s",
                       int(np.argmax(speeds)))
        self.emit()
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
        return added

    def _append_particles(self, x, v, volume, material: int, temperature: float) -> slice:
        """New stress-free particles (F = I, J = 1, rho = rho0, every rate zero) after the existing ones,
        with ids continuing from the last; returns their rows."""
        n0, k = self.num_particles, len(x)
        self.solver.resize(n0 + k)
        p = self.particles
        rows = slice(n0, n0 + k)
        density = self.model.materials[material].density
        for name in PARTICLE_ARRAYS:
            p[name][rows] = 0
        p["F"][rows, 0] = p["F"][rows, 4] = p["F"][rows, 8] = 1.0
        p["J"][rows] = 1.0
        p["x"][rows] = x
        p["v"][rows] = v
        p["volume0"][rows] = volume
        p["mass"][rows] = np.asarray(volume) * density
        p["density"][rows] = density
        p["material"][rows] = material
        p["T"][rows] = temperature
        p["id"][rows] = np.arange(self.next_id, self.next_id + k)
        self.next_id += k
        return rows

    def _fail(self, quantity: str, index: int) -> None:
        where = f"particle {int(self.particles['id'][index])} has" if 0 <= index < self.num_particles else "the run has"
        raise SimulationError(
            f"unstable at frame {self.frame + 1}, t = {self.time:.6g} s: {where} {quantity}. "
            "Lower solver.cfl or set solver.max_dt, or raise the resolution; the last checkpoint is kept."
        )

    def advance_frame(self) -> FrameStats:
        """Step until the next frame time, landing on it exactly."""
        target = (self.frame + 1) * self.model.frame_dt
        substeps, dt_min, dt_max, clamped = 0, math.inf, 0.0, 0
        while target - self.time > 1e-12 * max(1.0, target):
            dt = self.stable_dt()
            remaining = target - self.time
            if dt >= remaining * (1.0 - 1e-9):  # land on the frame; round-off must not add a step
                dt = remaining
            elif dt > 0.5 * remaining:
                dt = 0.5 * remaining  # two even steps rather than a sliver at the end
            if dt < 1e-14 * self.model.frame_dt:
                self._fail(f"a collapsing time step ({dt:.3g} s)", -1)
            report = self.step(dt)
            substeps += 1
            dt_min, dt_max = min(dt_min, dt), max(dt_max, dt)
            clamped += int(report["clamped"])
        self.time = target
        self.frame += 1
        return FrameStats(self.frame, self.time, substeps, dt_min, dt_max, clamped)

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
        occupied = len(np.unique(cells, axis=0))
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
