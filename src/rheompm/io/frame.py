"""One output frame's particles as named arrays, the common input of every frame writer (PLY, VTK, USD,
surfaces), built from a running simulation or read back from a run's PLY frame.

Arrays: ``velocity`` (N, 3); the stress tensors ``sigma_L``, ``sigma_NL`` and their sum ``stress``
(N, 9), row-major xx xy xz yx yy yz zx zy zz; scalars ``pressure``, ``J``, ``stress_norm``,
``temperature`` (float) and ``phase``, ``material``, ``id`` (int32)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .ply import read_particles_ply

#: Symmetric tensors are stored as (xx, yy, zz, xy, xz, yz) (cpp/include/rheompm/mat3.hpp); this maps each
#: of the nine row-major components to its index there.
_SYM6_OF_FULL9 = np.array([0, 3, 4, 3, 1, 5, 4, 5, 2])
SYM6_COMPONENTS = ("xx", "yy", "zz", "xy", "xz", "yz")
FULL9_COMPONENTS = ("xx", "xy", "xz", "yx", "yy", "yz", "zx", "zy", "zz")
#: Tensor attribute (output.attributes, PLY column prefix) -> array name in a frame.
TENSOR_ATTRIBUTES = {"sigma_l": "sigma_L", "sigma_nl": "sigma_NL", "stress": "stress"}
#: Categorical arrays: integer labels, not measurements.
CATEGORICAL = ("phase", "material", "id")


def full_tensor(sym6: np.ndarray) -> np.ndarray:
    """(N, 6) symmetric tensors in storage order -> (N, 9) row-major."""
    return np.asarray(sym6)[:, _SYM6_OF_FULL9]


@dataclass
class ParticleFrame:
    frame: int
    time: float
    positions: np.ndarray
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.positions)


def frame_from_simulation(sim) -> ParticleFrame:
    """Everything a frame can hold, from the simulation's current state (temperature and phase only
    in thermal scenes)."""
    p = sim.particles
    sigma_l, sigma_nl = p["sigma_l"], p["sigma_nl"]
    arrays = {"velocity": p["v"], "sigma_L": full_tensor(sigma_l), "sigma_NL": full_tensor(sigma_nl),
              "stress": full_tensor(sigma_l + sigma_nl), "pressure": p["pressure"], "J": p["J"]}
    if sim.thermal:
        arrays.update(temperature=p["T"], phase=sim.phase())
    arrays.update(material=p["material"].astype(np.int32), id=p["id"].astype(np.int32))
    return ParticleFrame(sim.frame, sim.time, p["x"], arrays)


def frame_from_ply(path: str | os.PathLike, frame: int, time: float) -> ParticleFrame:
    """A frame file written by a run: velocity from vx, vy, vz; tensors from their six columns
    (``sigma_l_xx`` ...); every other column as it is."""
    columns = read_particles_ply(path)
    if not all(axis in columns for axis in "xyz"):
        raise InputError(f"{path}: no x, y, z vertex properties; not a particle frame")
    positions = np.stack([columns.pop(axis) for axis in "xyz"], axis=1)
    arrays = {}
    if all(f"v{axis}" in columns for axis in "xyz"):
        arrays["velocity"] = np.stack([columns.pop(f"v{axis}") for axis in "xyz"], axis=1)
    for prefix, name in TENSOR_ATTRIBUTES.items():
        names = [f"{prefix}_{c}" for c in SYM6_COMPONENTS]
        if all(n in columns for n in names):
            arrays[name] = full_tensor(np.stack([columns.pop(n) for n in names], axis=1))
    arrays.update(columns)
    return ParticleFrame(frame, time, positions, arrays)
