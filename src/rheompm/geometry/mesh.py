"""Mesh bodies: reading OBJ/STL/PLY triangle meshes, placing them in the scene and telling inside from
outside by the generalized winding number (docs/geometry.md)."""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..io.input_file import file_version

#: Tree nodes farther than BETA times their radius count by their far-field expansion (Barill et al.
#: 2018 recommend 2). Measured on the Stanford bunny: |w - exact| < 0.05 everywhere, and no point
#: classified differently from the exact sum (docs/geometry.md).
BETA = 2.0
#: A mesh counts as a solid if |w| reaches _SOLID_W somewhere on a lattice of _PROBE_POINTS per axis over
#: its bounding box: inside a solid w is ~1, while an open sheet stays at |w| <= 1/2 (1/2 on the sheet).
_PROBE_POINTS = 32
_SOLID_W = 0.75


@dataclass(frozen=True)
class Mesh:
    vertices: np.ndarray  # (V, 3) float64, read-only
    faces: np.ndarray  # (F, 3) int64, read-only


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, beta: float = BETA) -> np.ndarray:
    """Generalized winding number of the mesh at each point: 1 inside, 0 outside a closed mesh."""
    from .._core import geometry

    return geometry.winding_numbers(np.ascontiguousarray(vertices, dtype=np.float64),
                                    np.ascontiguousarray(faces, dtype=np.int64),
                                    np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3), float(beta))


def inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Boolean mask of the points inside the mesh. |w| >= 1/2 so an inside-out mesh still counts, and the
    parts of a mesh made of overlapping closed pieces (w = 2 where they overlap) are united."""
    return np.abs(winding_numbers(vertices, faces, points)) >= 0.5


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh once per file version (the cache is keyed by path, size and mtime, so
    validation and seeding share one read but an edited file is read again)."""
    return _read(*file_version(path))


def _invalid_stl(path: str, size: int) -> str | None:
    """Why a file is no STL at all, or None: binary STL is 84 + 50 n bytes for the n triangles its
    header counts; ASCII STL is text starting with 'solid'. (trimesh would guess at an encoding and may
    fail on a missing optional module instead of saying the file is bad.)"""
    with open(path, "rb") as f:
        head = f.read(84)
    if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return None
    if head.lstrip()[:5].lower() == b"solid":
        return None
    return ("not a valid STL file: neither binary STL (84 + 50 bytes per triangle) nor ASCII STL text "
            "starting with 'solid'")


@functools.lru_cache(maxsize=16)
def _read(path: str, size: int, mtime_ns: int) -> Mesh:
    import trimesh

    kind = os.path.splitext(path)[1].lstrip(".").upper() or "mesh"
    if kind == "STL":
        why = _invalid_stl(path, size)
        if why:
            raise InputError(f"{path}: {why}")
    try:
        # process=False: trimesh's processing drops non-finite vertices, which must be reported instead
        loaded = trimesh.load(path, force="mesh", process=False)
    except ImportError:  # a reader's optional dependency: the file was not in a form trimesh reads directly
        raise InputError(f"{path}: not a valid {kind} file (it could not be parsed as a triangle mesh)") from None
    except Exception as err:  # trimesh raises many types for unknown formats and corrupt files
        raise InputError(f"{path}: cannot read a triangle mesh (OBJ, STL, PLY): {err}") from None
    faces = getattr(loaded, "faces", None)
    vertices = getattr(loaded, "vertices", None)
    if vertices is not None and len(vertices) and not np.all(np.isfinite(vertices)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(np.asarray(vertices, dtype=float)), axis=1))[0])
        raise InputError(f"{path}: non-finite vertex coordinates (NaN or inf), first at vertex {bad + 1} "
                         "(counting from 1 in file order); fix or re-export the mesh")
    if not isinstance(loaded, trimesh.Trimesh) or faces is None or len(faces) == 0:
        raise InputError(f"{path}: not a valid {kind} triangle mesh: no triangles could be read from it "
                         "(an OBJ, STL or PLY triangle mesh expected)")
    loaded.process()  # what trimesh.load does by default: merge duplicate vertices
    vertices = np.array(loaded.vertices, dtype=np.float64)
    faces = np.array(loaded.faces, dtype=np.int64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    extent = hi - lo
    if not np.all(np.isfinite(extent)) or np.any(extent <= 1e-9 * max(float(extent.max()), 1e-300)):
        flat = "xyz"[int(np.argmin(extent))] if np.all(np.isfinite(extent)) else "?"
        raise InputError(f"{path}: flat (no extent along {flat}); a mesh body must enclose a volume")
    axes = [np.linspace(lo[a], hi[a], _PROBE_POINTS) for a in range(3)]
    probe = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if np.abs(winding_numbers(vertices, faces, probe)).max() < _SOLID_W:
        raise InputError(f"{path}: encloses no volume (its winding number stays below {_SOLID_W}); "
                         "a mesh body must be a closed surface; small holes are allowed")
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return Mesh(vertices, faces)


def rotation_matrix(degrees) -> np.ndarray:
    """Rotation by degrees[0] about x, then degrees[1] about y, then degrees[2] about z (fixed axes)."""
    cx, cy, cz = (math.cos(math.radians(d)) for d in degrees)
    sx, sy, sz = (math.sin(math.radians(d)) for d in degrees)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def placed_vertices(mesh: Mesh, scale, rotation, center) -> np.ndarray:
    """The mesh scaled (per axis, in its own frame), rotated, then moved so that the centre of its
    axis-aligned bounding box lies at ``center``."""
    v = (mesh.vertices * np.asarray(scale, dtype=float)) @ rotation_matrix(rotation).T
    lo, hi = v.min(axis=0), v.max(axis=0)
    return v + (np.asarray(center, dtype=float) - 0.5 * (lo + hi))
