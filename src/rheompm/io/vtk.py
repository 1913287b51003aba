"""Particle frames as VTK XML UnstructuredGrid (``.vtu``, one vertex cell per particle, written by meshio,
zlib-compressed binary) and a ParaView ``.pvd`` collection listing them with their times, so ParaView,
VisIt and pyvista open a run as one time-varying dataset.

Point arrays keep the frame's names and shapes: ``velocity`` has 3 components, ``sigma_L``, ``sigma_NL``
and ``stress`` 9 (row-major xx xy xz yx yy yz zx zy zz, which ParaView treats as a tensor), scalars 1.
Floats are stored as float32, labels as int32."""
from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import atomic_path, atomic_write
from .finite import require_finite
from .frame import ParticleFrame


def _stored(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values)
    if values.dtype.kind in "biu":
        return values.astype(np.int32, copy=False)
    with np.errstate(over="ignore"):  # overflow becomes inf, which require_finite reports
        return values.astype(np.float32, copy=False)


def write_particles_vtu(path: str | os.PathLike, frame: ParticleFrame) -> None:
    """Write one frame atomically; SimulationError names the first non-finite value instead."""
    import meshio

    positions = _stored(frame.positions)
    require_finite("position", positions, where=f"refusing to write {path}")
    point_data = {}
    for name, values in frame.arrays.items():
        stored = _stored(values)
        require_finite(name, stored, where=f"refusing to write {path}")
        point_data[name] = stored
    count = len(positions)
    mesh = meshio.Mesh(positions, [("vertex", np.arange(count, dtype=np.int64).reshape(count, 1))],
                       point_data=point_data)
    with atomic_path(path, suffix=".vtu") as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


def write_pvd(path: str | os.PathLike, entries: list[tuple[float, str | os.PathLike]]) -> None:
    """The collection file: (time [s], file relative to the .pvd's folder) per frame, in time order."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for time, file in sorted(entries, key=lambda entry: entry[0]):
        lines.append(f'    <DataSet timestep="{float(time)!r}" group="" part="0" '
                     f'file={quoteattr(Path(file).as_posix())}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    atomic_write(path, "\n".join(lines))
