"""From a validated scene (rheompm.scene.Scene) to the model the simulation runs: the only place
that reads the scene schema on the simulation side."""
from __future__ import annotations

import warnings

from .errors import InputError
from .materials import viscosity
from .model import BodyModel, MaterialModel, Model, as_vec3, box_walls, ground_plane


def material_model(index: int, material) -> MaterialModel:
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            visc = viscosity(**material.viscosity_fields())
    except InputError as err:
        raise InputError(f"materials[{index}] ({material.name!r}): {err}") from None
    for w in caught:
        warnings.warn(f"materials[{index}] ({material.name!r}): {w.message}", stacklevel=3)

    def value(name: str) -> float:
        v = getattr(visc, name)
        return 0.0 if v is None else float(v)

    return MaterialModel(
        name=material.name, model=visc.model, mu=float(visc.mu), fv=float(visc.fv),
        lambda_b=value("lambda_b"), lambda_0s=value("lambda_0s"), alpha=value("alpha"), q=value("q"),
        g0=value("g0"), density=float(material.density), sound_speed=float(material.sound_speed),
        gamma=float(material.tait_gamma),
    )


def model_from_scene(scene) -> Model:
    materials = tuple(material_model(i, m) for i, m in enumerate(scene.materials))
    index = {m.name: i for i, m in enumerate(scene.materials)}
    bodies = []
    for b in scene.bodies:
        params = b.model_dump(exclude={"shape", "material", "particles_per_cell", "velocity"})
        bodies.append(BodyModel(b.shape, params, index[b.material], b.particles_per_cell, as_vec3(b.velocity)))
    walls = {name: (getattr(scene.boundaries, name).type, getattr(scene.boundaries, name).friction)
             for name in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")}
    boundaries = box_walls(scene.domain.origin, scene.domain.size, walls)
    if scene.boundaries.ground is not None:
        g = scene.boundaries.ground
        boundaries.insert(0, ground_plane(g.height, g.type, g.friction))
    s = scene.solver
    return Model(
        origin=as_vec3(scene.domain.origin), size=as_vec3(scene.domain.size), dx=float(scene.domain.cell_size),
        gravity=as_vec3(scene.gravity), scheme=s.scheme, rho_inf=s.rho_inf, rho_inf_s=s.rho_inf_s,
        design=s.gs4_design, flip=s.flip, cfl=s.cfl, max_dt=s.max_dt or 0.0, density_mode=s.density,
        frame_dt=1.0 / scene.time.fps, end_time=scene.time.end, materials=materials, bodies=tuple(bodies),
        boundaries=tuple(boundaries),
    )
