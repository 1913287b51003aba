"""Particle frames as binary little-endian PLY (readable by Houdini, Blender, MeshLab, ParaView, plyfile).

One ``element vertex`` with float32 x, y, z, then vx, vy, vz when velocities are given, then each scalar
attribute in the given order: float32, or int32 for integer/boolean arrays (e.g. material ids)."""
from __future__ import annotations

import os
import re

import numpy as np

from ..errors import InputError
from .atomic import atomic_open
from .finite import require_finite

_VECTOR_NAMES = ("x", "y", "z", "vx", "vy", "vz")
_PLY_TYPES = {np.dtype("<f4"): "float", np.dtype("<i4"): "int"}
_FROM_PLY = {"float": "<f4", "float32": "<f4", "int": "<i4", "int32": "<i4", "double": "<f8", "float64": "<f8",
             "uchar": "u1", "uint8": "u1", "char": "i1", "int8": "i1", "short": "<i2", "int16": "<i2",
             "ushort": "<u2", "uint16": "<u2", "uint": "<u4", "uint32": "<u4"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _as_column(name: str, values: np.ndarray, count: int) -> np.ndarray:
    values = np.asarray(values)
    if values.shape != (count,):
        raise ValueError(f"scalar {name!r} has shape {values.shape}, expected ({count},)")
    if values.dtype.kind in "biu":
        if values.size and (values.min() < np.iinfo(np.int32).min or values.max() > np.iinfo(np.int32).max):
            raise ValueError(f"scalar {name!r} does not fit in int32")
        return values.astype("<i4", copy=False)
    if values.dtype.kind != "f":
        raise ValueError(f"scalar {name!r} has dtype {values.dtype}; PLY frames hold numbers only")
    with np.errstate(over="ignore"):  # overflow becomes inf, which require_finite then reports
        return values.astype("<f4", copy=False)


def write_particles_ply(
    path: str | os.PathLike,
    positions: np.ndarray,
    velocities: np.ndarray | None = None,
    scalars: dict[str, np.ndarray] | None = None,
) -> None:
    """Write one particle frame atomically. Raises SimulationError if any value is NaN/inf (after the
    cast to float32, so float64 values beyond float32 range are caught too)."""
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {positions.shape}")
    count = len(positions)
    columns: dict[str, np.ndarray] = {}
    vectors = [("x", positions)] if velocities is None else [("x", positions), ("v", np.asarray(velocities))]
    for prefix, vector in vectors:
        if vector.shape != (count, 3):
            raise ValueError(f"velocities must have shape ({count}, 3), got {vector.shape}")
        with np.errstate(over="ignore"):
            vector = vector.astype("<f4", copy=False)
        for axis, axis_name in enumerate("xyz"):
            columns[axis_name if prefix == "x" else f"v{axis_name}"] = vector[:, axis]
    for name, values in (scalars or {}).items():
        if not _NAME.match(name) or name in _VECTOR_NAMES:
            raise ValueError(f"scalar name {name!r} must be an identifier other than {', '.join(_VECTOR_NAMES)}")
        columns[name] = _as_column(name, values, count)

    for name, column in columns.items():
        require_finite(name, column, where=f"refusing to write {path}")

    record = np.dtype([(name, column.dtype) for name, column in columns.items()])
    table = np.empty(count, dtype=record)
    for name, column in columns.items():
        table[name] = column
    header = ["ply", "format binary_little_endian 1.0", "comment written by rheompm", f"element vertex {count}"]
    header += [f"property {_PLY_TYPES[column.dtype]} {name}" for name, column in columns.items()]
    header.append("end_header\n")
    with atomic_open(path, "wb") as f:
        f.write("\n".join(header).encode("ascii"))
        f.write(table.data)


def read_particles_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read the vertex properties of a binary little-endian PLY file, by name."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise InputError(f"{path}: not a PLY file")
        fields, count, element, vertex_first = [], None, None, None
        while (raw := f.readline()):
            words = raw.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format" and words[1] != "binary_little_endian":
                raise InputError(f"{path}: format {words[1]} not supported; rheompm reads binary_little_endian")
            if words[0] == "element":
                element = words[1]
                vertex_first = element == "vertex" if vertex_first is None else vertex_first
                count = int(words[2]) if element == "vertex" else count
            elif words[0] == "property" and element == "vertex":
                if words[1] == "list" or words[1] not in _FROM_PLY:
                    raise InputError(f"{path}: vertex property type {' '.join(words[1:-1])} not supported")
                fields.append((words[2], _FROM_PLY[words[1]]))
        else:
            raise InputError(f"{path}: header has no end_header")
        if count is None or not vertex_first:
            raise InputError(f"{path}: the vertex element must come first")
        table = np.fromfile(f, dtype=np.dtype(fields), count=count)
    if len(table) != count:
        raise InputError(f"{path}: truncated, {len(table)} of {count} vertices")
    return {name: table[name] for name, _ in fields}
