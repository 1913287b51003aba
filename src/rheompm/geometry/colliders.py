"""Rigid colliders: the core's signed distance description of each shape (cpp/include/rheompm/collider.hpp),
the sampled field of mesh colliders, and a triangle surface of every collider for previews and output.
docs/colliders.md describes the model."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .._core import mpm as _mpm
from .kinematics import Motion, StepPose
from .mesh import load_mesh, winding_numbers

SHAPE_CODES = {"box": 0, "sphere": 1, "cylinder": 2, "revolve": 3, "mesh": 4}
CONTACT_CODES = {"sticky": _mpm.STICKY, "slip": _mpm.SLIP, "separate": _mpm.SEPARATE}
#: A mesh collider's field is sampled at this fraction of the grid spacing (trilinear in between) ...
LATTICE_SPACING_PER_DX = 0.5
#: ... unless that needs more points than this per axis; then the spacing grows.
MAX_LATTICE_POINTS = 160
# Cylinder colliders are built about local y; other axes rotate y onto them first.
_AXIS_ROTATIONS = {"x": np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]), "y": np.eye(3),
                   "z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])}


@dataclass(frozen=True)
class ColliderModel:
    """One collider: the core's dict (geometry in its own frame), its motion, and the fixed rotation
    from the shape's frame to the collider's (cylinder axes)."""

    name: str
    core: dict
    motion: Motion
    shape_rotation: np.ndarray
    surface_vertices: np.ndarray  # (V, 3) in the shape's frame
    surface_faces: np.ndarray  # (F, 3)

    def step_pose(self, t0: float, t1: float):
        pose = self.motion.step_pose(t0, t1)
        return StepPose(pose.R @ self.shape_rotation, pose.center, pose.velocity, pose.omega)

    def max_speed(self, t0: float, t1: float, samples: int = 8) -> float:
        """The speed of the solid's fastest point over [t0, t1] (from the mean velocities of `samples`
        sub-intervals), for the time-step controller."""
        if not self.motion.moves or t1 <= t0:
            return 0.0
        reach = self.core["bound_radius"] if math.isfinite(self.core["bound_radius"]) else 0.0
        times = np.linspace(t0, t1, samples + 1)
        poses = [self.motion.step_pose(a, b) for a, b in zip(times, times[1:])]
        return float(max(np.linalg.norm(p.velocity) + np.linalg.norm(p.omega) * reach for p in poses))

    def world_surface(self, t: float) -> np.ndarray:
        R, c = self.motion.pose(t)
        return self.surface_vertices @ (R @ self.shape_rotation).T + c


def collider_model(index: int, c, dx: float, temperature: float | None) -> ColliderModel:
    """The model of scene collider c (a validated schema object) on a grid of spacing dx."""
    import trimesh

    if 0 < c.thickness < 2 * dx * (1 - 1e-9):
        warnings.warn(f"colliders[{index}].thickness = {c.thickness:g} m is under 2 dx = {2 * dx:g} m: liquid can "
                      "pass through the shell where no grid node lies inside it; thicken it or refine the grid",
                      stacklevel=3)
    core = dict(shape=SHAPE_CODES[c.shape], type=CONTACT_CODES[c.type], friction=float(c.friction),
                thickness=float(c.thickness), invert=bool(c.invert))
    if temperature is not None:
        core["temperature"] = float(temperature)
    shape_rotation = np.eye(3)
    if c.shape == "box":
        core["half"] = [s / 2 for s in c.size]
        reach = math.hypot(*core["half"])
        surface = trimesh.creation.box(extents=c.size)
    elif c.shape == "sphere":
        core["radius"] = float(c.radius)
        reach = c.radius
        surface = trimesh.creation.icosphere(subdivisions=3, radius=c.radius)
    elif c.shape == "cylinder":
        core.update(radius=float(c.radius), half_height=c.height / 2)
        reach = math.hypot(c.radius, c.height / 2)
        shape_rotation = _AXIS_ROTATIONS[c.axis]
        surface = trimesh.creation.cylinder(radius=c.radius, height=c.height, sections=48)
        surface.vertices = surface.vertices[:, [0, 2, 1]] * [1, 1, -1]  # its z axis onto y
    elif c.shape == "revolve":
        profile = np.asarray(c.profile, dtype=float)
        core.update(profile=profile.reshape(-1).tolist(), closed=bool(c.closed))
        reach = float(np.max(np.linalg.norm(profile, axis=1)))
        surface = _revolved_surface(profile, c.closed)
    else:
        vertices, faces, lattice = _mesh_field(c, dx)
        core.update(lattice)
        reach = float(np.max(np.linalg.norm(vertices, axis=1)))
        surface = trimesh.Trimesh(vertices, faces, process=False)
    core["bound_radius"] = math.inf if c.invert else reach + c.thickness / 2
    keys = c.keyframes or []
    if keys:
        motion = Motion([k.t for k in keys], [k.center if k.center is not None else c.center for k in keys],
                        [k.rotation if k.rotation is not None else c.rotation for k in keys], c.interpolation)
    else:
        motion = Motion.static(c.center, c.rotation)
    return ColliderModel(f"colliders[{index}] ({c.shape})", core, motion, shape_rotation,
                         np.asarray(surface.vertices, dtype=float), np.asarray(surface.faces, dtype=np.int64))


def _revolved_surface(profile: np.ndarray, closed: bool, sections: int = 48):
    """Triangles of the profile swept about y (for pictures; the core uses the exact polyline)."""
    import trimesh

    loop = np.vstack([profile, profile[:1]]) if closed else profile
    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = np.stack([np.stack([loop[:, 0] * np.cos(a), loop[:, 1], loop[:, 0] * np.sin(a)], axis=1)
                      for a in angles])  # (sections, points, 3)
    n = loop.shape[0]
    vertices = rings.reshape(-1, 3)
    faces = []
    for s in range(sections):
        t = (s + 1) % sections
        for k in range(n - 1):
            a, b, c, d = s * n + k, s * n + k + 1, t * n + k, t * n + k + 1
            faces += [(a, c, b), (b, c, d)]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def _mesh_field(c, dx: float):
    """The mesh in its own frame (scaled, its bounding-box centre at the origin) and its signed distance
    sampled on a lattice that covers it with a margin: distance to the nearest triangle, negative where
    the winding number says inside."""
    from .._core import geometry

    mesh = load_mesh(c.path)
    v = mesh.vertices * np.asarray(c.scale, dtype=float)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    margin = 3 * dx + c.thickness
    lo, hi = v.min(axis=0) - margin, v.max(axis=0) + margin
    spacing = max(LATTICE_SPACING_PER_DX * dx, float(np.max(hi - lo)) / (MAX_LATTICE_POINTS - 1))
    dims = [int(math.ceil((hi[a] - lo[a]) / spacing)) + 1 for a in range(3)]
    axes = [lo[a] + spacing * np.arange(dims[a]) for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    faces = np.ascontiguousarray(mesh.faces)
    distance = geometry.distances(np.ascontiguousarray(v), faces, points)
    inside = np.abs(winding_numbers(v, faces, points)) >= 0.5
    phi = np.where(inside, -distance, distance)
    return v, faces, dict(lattice=np.ascontiguousarray(phi), dims=dims, lattice_origin=lo.tolist(), spacing=spacing)


def preview_solids(models, t: float, spacing: float) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """(surface points at time t, about one per spacing^2; cut-away centre or None) per collider, for
    render_particles. Hollow colliders (inverted, shells) are cut away on the camera's side."""
    import trimesh

    out = []
    for model in models:
        surface = trimesh.Trimesh(model.world_surface(t), model.surface_faces, process=False)
        count = int(min(200_000, max(200, surface.area / spacing ** 2)))
        points, _ = trimesh.sample.sample_surface(surface, count, seed=0)
        hollow = model.core["invert"] or model.core["thickness"] > 0
        out.append((np.asarray(points), model.motion.pose(t)[1] if hollow else None))
    return out


def surfaces_ply(models, t: float) -> bytes:
    """Every collider's triangle surface at time t as one binary PLY, a `collider` index per vertex."""
    import trimesh

    parts = [trimesh.Trimesh(m.world_surface(t), m.surface_faces, process=False) for m in models]
    mesh = trimesh.util.concatenate(parts)
    mesh.vertex_attributes["collider"] = np.concatenate(
        [np.full(len(p.vertices), i, dtype=np.int32) for i, p in enumerate(parts)])
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary", include_attributes=True)
