"""Liquid surfaces reconstructed from particles with splashsurf (pysplashsurf, a dependency):
an SPH colour field of the particles, contoured by marching cubes into a closed triangle mesh.

Parameters follow from the particle spacing s = dx / (particles per cell)^(1/3): a particle radius of s/2
(so (2r)^3 is a particle's volume), a smoothing length of 2 r and marching cubes of 0.75 r, with
splashsurf's iso-value 0.6. The enclosed volume of a resting lattice block comes out 1.5 % below the
particles' volume at 960 particles and 0.2-0.6 % below from 8 000 to 216 000 (tests/test_export.py,
benchmarks/output_formats.py); smoothing shrinks it further (10 passes with decimation: 4.4 % below at
960 particles), so it is off by default."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

SMOOTHING_LENGTH = 2.0  # in particle radii
CUBE_SIZE = 0.75  # in particle radii
ISO_VALUE = 0.6


@dataclass(frozen=True)
class SurfaceMesh:
    vertices: np.ndarray  # (V, 3) float
    triangles: np.ndarray  # (T, 3) int


@dataclass(frozen=True)
class SurfaceSettings:
    particle_spacing: float  # [m]
    smoothing_iterations: int = 0  # Laplacian smoothing passes on the mesh (0: the raw marching-cubes mesh)
    decimate: bool = False  # remove marching cubes' "barnacles" (and merge slivers) before smoothing

    @classmethod
    def for_scene(cls, scene, **options) -> SurfaceSettings:
        """The coarsest particle spacing of the scene's bodies and emitters, so no body gets holes."""
        from .sampling import lattice_per_axis

        per_cell = [b.particles_per_cell for b in scene.bodies] + [e.particles_per_cell for e in scene.emitters]
        return cls(scene.domain.cell_size / min(lattice_per_axis(n) for n in per_cell), **options)


def require_pysplashsurf():
    try:
        import pysplashsurf
    except ImportError:
        raise InputError("surfaces need pysplashsurf, a dependency of rheompm that is missing here: "
                         "pip install pysplashsurf (or reinstall rheompm)") from None
    return pysplashsurf


def reconstruct_surface(positions: np.ndarray, settings: SurfaceSettings) -> SurfaceMesh:
    """The particles' surface; an empty mesh for fewer than two particles."""
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(positions) < 2:
        return SurfaceMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    splashsurf = require_pysplashsurf()
    smoothing = settings.smoothing_iterations
    mesh, _ = splashsurf.reconstruction_pipeline(
        positions, particle_radius=settings.particle_spacing / 2, smoothing_length=SMOOTHING_LENGTH,
        cube_size=CUBE_SIZE, iso_surface_threshold=ISO_VALUE, mesh_cleanup=settings.decimate,
        decimate_barnacles=settings.decimate, mesh_smoothing_iters=smoothing or None,
        mesh_smoothing_weights=bool(smoothing))
    return SurfaceMesh(np.asarray(mesh.mesh.vertices), np.asarray(mesh.mesh.triangles, dtype=np.int64))


def write_surface(path, surface: SurfaceMesh) -> None:
    """PLY or OBJ by the path's extension, atomically."""
    import trimesh

    from ..io.atomic import atomic_write

    mesh = trimesh.Trimesh(surface.vertices, surface.triangles, process=False)
    kind = str(path).rsplit(".", 1)[-1].lower()
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary") if kind == "ply" else \
        trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False, include_texture=False)
    atomic_write(path, data)
