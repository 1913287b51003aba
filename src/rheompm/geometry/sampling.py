"""Turning bodies (box, sphere, cylinder, mesh) into particles on a regular sub-lattice of the grid."""
from __future__ import annotations

import numpy as np


def lattice_per_axis(particles_per_cell: int) -> int:
    n = round(particles_per_cell ** (1.0 / 3.0))
    if n < 1 or n**3 != particles_per_cell:
        raise ValueError(f"particles_per_cell must be a cube (1, 8, 27, 64), got {particles_per_cell}")
    return n


def lattice_in_box(lo: np.ndarray, hi: np.ndarray, dx: float, per_axis: int, origin: np.ndarray) -> np.ndarray:
    """Sub-lattice points (spacing dx/per_axis, centred in sub-cells aligned with the grid) inside [lo, hi]."""
    h = dx / per_axis
    axes = []
    for a in range(3):
        first = np.ceil((lo[a] - origin[a]) / h - 0.5)
        last = np.floor((hi[a] - origin[a]) / h - 0.5)
        axes.append(origin[a] + (np.arange(first, last + 1) + 0.5) * h)
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def sample_body(shape: str, params: dict, dx: float, particles_per_cell: int, origin) -> tuple[np.ndarray, float]:
    """Positions (N, 3) of the particles of one body and the volume each particle represents."""
    per_axis = lattice_per_axis(particles_per_cell)
    origin = np.asarray(origin, dtype=float)
    center = np.asarray(params["center"], dtype=float)
    if shape == "box":
        half = 0.5 * np.asarray(params["size"], dtype=float)
        pts = lattice_in_box(center - half, center + half, dx, per_axis, origin)
    elif shape == "sphere":
        r = float(params["radius"])
        pts = lattice_in_box(center - r, center + r, dx, per_axis, origin)
        pts = pts[np.sum((pts - center) ** 2, axis=1) <= r * r]
    elif shape == "cylinder":
        r, h = float(params["radius"]), float(params["height"])
        axis = "xyz".index(params.get("axis", "y"))
        half = np.full(3, r)
        half[axis] = 0.5 * h
        pts = lattice_in_box(center - half, center + half, dx, per_axis, origin)
        radial = np.delete(pts - center, axis, axis=1)
        pts = pts[np.sum(radial**2, axis=1) <= r * r]
    elif shape == "mesh":
        from .mesh import inside, load_mesh, placed_vertices

        mesh = load_mesh(params["path"])
        vertices = placed_vertices(mesh, params["scale"], params["rotation"], center)
        pts = lattice_in_box(vertices.min(axis=0), vertices.max(axis=0), dx, per_axis, origin)
        pts = pts[inside(vertices, mesh.faces, pts)]
    else:
        raise ValueError(f"unknown body shape {shape!r}")
    return pts, (dx / per_axis) ** 3
