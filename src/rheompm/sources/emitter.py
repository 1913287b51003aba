"""Emitters (printer nozzles): the volume source Q delta(x - x_s(t)) of the paper's eq. 13 as particle
insertion (docs/printing.md, docs/derivations.md "Volume source").

An emitter is a nozzle path x_s(t) and a cumulative emitted volume V(t) = integral of Q, both linear
in time between knots. Particle k (k = 0, 1, ...) carries the volume between k Vp and (k + 1) Vp; it is
inserted after the step during which V passed (k + 1) Vp, at the place where it has flown to since its
centre of volume left the nozzle, at the time t_k when V(t_k) = (k + 1/2) Vp. The only state is the count
of inserted particles, so a resumed run inserts exactly the same particles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gcode import read_gcode
from ..geometry.sampling import lattice_per_axis

#: Printer frame (X, Y, Z up) to scene frame (y up): x = X, y = Z, z = -Y. The printer's front (-Y)
#: faces +z, the preview camera.
PRINTER_TO_SCENE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def gcode_knots(gcode, start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times [s], nozzle positions [m], cumulative volume [m^3]) of a G-code program in the scene;
    ``gcode`` has the fields of rheompm.scene.schema.GCodeProgram."""
    toolpath = read_gcode(gcode.file)
    times = start + gcode.time_scale * toolpath.times
    positions = np.asarray(gcode.offset, dtype=float) + gcode.scale * toolpath.positions @ PRINTER_TO_SCENE.T
    # The print is scaled as a whole: a bead keeps its cross-section relative to the part.
    volume = gcode.scale**3 * math.pi * gcode.filament_diameter**2 / 4 * toolpath.filament
    return times, positions, volume


def clip_volume(times: np.ndarray, volume: np.ndarray, end: float) -> tuple[np.ndarray, np.ndarray]:
    """The volume knots with nothing emitted after ``end``."""
    if end >= times[-1]:
        return times, volume
    keep = times < end
    return np.append(times[keep], end), np.append(volume[keep], np.interp(end, times, volume))


def disk_slots(direction: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """Offsets (m, 3) of a square lattice of the given spacing in the nozzle's disk, centre included."""
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    e1 = np.cross(direction, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(direction, e1)
    n = int(math.floor(radius / spacing))
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    inside = (i * i + j * j) * spacing**2 <= radius**2 * (1 + 1e-12)
    return spacing * (i[inside, None] * e1 + j[inside, None] * e2)


@dataclass(frozen=True, eq=False)
class EmitterModel:
    material: int
    temperature: float
    path_t: np.ndarray  # knots of the nozzle position x_s(t)
    path_x: np.ndarray
    volume_t: np.ndarray  # knots of the cumulative volume V(t), V = 0 at the first
    volume_v: np.ndarray
    direction: np.ndarray  # unit
    slots: np.ndarray  # offsets of the particles across the nozzle
    particle_volume: float
    area: float  # nozzle cross-section: pi r^2, or spacing^2 for a point (one particle column)
    exit_speed: float | None  # None: Q(t) / area

    @classmethod
    def build(cls, material: int, temperature: float, shape: str, radius: float | None, direction, velocity,
              path_t, path_x, volume_t, volume_v, dx: float, particles_per_cell: int) -> "EmitterModel":
        spacing = dx / lattice_per_axis(particles_per_cell)
        d = np.asarray(direction, dtype=float)
        d /= np.linalg.norm(d)
        slots = disk_slots(d, radius, spacing) if shape == "disk" else np.zeros((1, 3))
        area = math.pi * radius**2 if shape == "disk" else spacing**2
        return cls(material, float(temperature), np.asarray(path_t, float), np.asarray(path_x, float).reshape(-1, 3),
                   np.asarray(volume_t, float), np.asarray(volume_v, float), d, slots, spacing**3, area,
                   None if velocity is None else float(velocity))

    # ---- the schedule -------------------------------------------------------------------------------
    def volume(self, t: float) -> float:
        return float(np.interp(t, self.volume_t, self.volume_v))

    def count(self, t: float) -> int:
        """Particles whose whole volume has left the nozzle by time t."""
        return int(math.floor(self.volume(t) / self.particle_volume))

    @property
    def end(self) -> float:
        """When the last volume leaves the nozzle."""
        return float(self.volume_t[np.searchsorted(self.volume_v, self.volume_v[-1])])

    def time_of_volume(self, v: np.ndarray) -> np.ndarray:
        """First time at which V(t) = v, for 0 < v <= V(end)."""
        i = np.clip(np.searchsorted(self.volume_v, v, side="left"), 1, len(self.volume_v) - 1)
        v0, v1 = self.volume_v[i - 1], self.volume_v[i]
        t0, t1 = self.volume_t[i - 1], self.volume_t[i]
        return t0 + (v - v0) / (v1 - v0) * (t1 - t0)

    def _segment_slope(self, knots_t: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
        """d values / dt on the knot interval holding t (the later one at a knot)."""
        if len(knots_t) < 2:
            return np.zeros((len(t),) + values.shape[1:])
        i = np.clip(np.searchsorted(knots_t, t, side="right"), 1, len(knots_t) - 1)
        dt = (knots_t[i] - knots_t[i - 1]).reshape((-1,) + (1,) * (values.ndim - 1))
        return np.where(dt > 0, (values[i] - values[i - 1]) / np.where(dt > 0, dt, 1.0), 0.0)

    def position(self, t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, self.path_t, self.path_x[:, a]) for a in range(3)], axis=-1)

    def nozzle_velocity(self, t: np.ndarray) -> np.ndarray:
        return self._segment_slope(self.path_t, self.path_x, t)

    def exit_velocity(self, t: np.ndarray) -> np.ndarray:
        """Lab-frame velocity of material leaving the nozzle at t: the nozzle's own velocity plus the exit
        speed along its axis."""
        if self.exit_speed is not None:
            speed = np.full(len(t), self.exit_speed)
        else:
            speed = self._segment_slope(self.volume_t, self.volume_v, t) / self.area
        return self.nozzle_velocity(t) + speed[:, None] * self.direction

    @property
    def max_speed(self) -> float:
        """A bound on the exit velocity over the run (enters the time step while the nozzle emits)."""
        rates = np.diff(self.volume_v) / np.maximum(np.diff(self.volume_t), 1e-300)
        exit_ = self.exit_speed if self.exit_speed is not None else float(rates.max(initial=0.0)) / self.area
        nozzle = float(np.linalg.norm(np.diff(self.path_x, axis=0) / np.maximum(np.diff(self.path_t), 1e-300)[:, None],
                                      axis=1).max(initial=0.0))
        return exit_ + nozzle

    # ---- insertion ----------------------------------------------------------------------------------
    def new_particles(self, first: int, last: int, t_now: float, gravity) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at t_now of particles first .. last-1: each has flown freely (under
        gravity) since its centre of volume left the nozzle."""
        k = np.arange(first, last)
        t_k = self.time_of_volume((k + 0.5) * self.particle_volume)
        age = (t_now - t_k)[:, None]
        g = np.asarray(gravity, dtype=float)
        v0 = self.exit_velocity(t_k)
        x = self.position(t_k) + self.slots[k % len(self.slots)] + v0 * age + 0.5 * g * age**2
        return x, v0 + g * age
