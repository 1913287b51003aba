"""From a validated scene (rheompm.scene.Scene) to the model the simulation runs: the only place
that reads the scene schema on the simulation side."""
from __future__ import annotations

import dataclasses
import warnings

from ..geometry.colliders import collider_model
from .._core import mpm as _mpm
from ..errors import InputError
from ..physics.materials import viscosity
from .schema import CrossWLF, Thermal
from ..sources.emitter import EmitterModel, clip_volume, gcode_knots
from ..sources.gcode import ignored_summary, read_gcode
from ..physics.model import IMPLICIT_SCHEMES, BodyModel, MaterialModel, Model, as_vec3, box_walls, ground_plane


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


VISCOSITY_LAWS = {"constant": 0, "table": 1, "cross-wlf": 2}


def thermal_material(material) -> dict:
    """The core's thermal material. The law's mu(T) scales the material's viscosity by mu(T) / mu; the
    explicit schemes cap it at the material's mu (check_viscosity_laws)."""
    # Without a cross_wlf table the law takes the documented defaults (the paper's sec. 6.1 constants).
    wlf = (material.cross_wlf if material.cross_wlf is not None else CrossWLF()).model_dump()
    table = material.viscosity_table or []
    solid = material.melting_point is not None
    return dict(
        k=float(material.conductivity), c=float(material.heat_capacity), ft=float(material.F_T),
        tau=float(material.tau), has_solid=solid, melting_point=float(material.melting_point) if solid else 0.0,
        shear_modulus=float(material.solid_shear_modulus) if solid else 0.0,
        latent_heat=float(material.latent_heat),
        melting_range=float(material.melting_range) if material.melting_range is not None else 0.0,
        law=VISCOSITY_LAWS[material.viscosity_law], table_T=[float(t) for t, _ in table],
        table_mu=[float(mu) for _, mu in table], **{k: float(v) for k, v in wlf.items()},
    )


def model_from_scene(scene) -> Model:
    thermal = scene.thermal_enabled
    materials = tuple(material_model(i, m) for i, m in enumerate(scene.materials))
    if thermal:
        materials = tuple(dataclasses.replace(mm, thermal=thermal_material(m)) for mm, m in zip(materials, scene.materials))
    index = {m.name: i for i, m in enumerate(scene.materials)}
    bodies = []
    for b in scene.bodies:
        params = b.model_dump(exclude={"shape", "material", "particles_per_cell", "velocity"})
        params = {k: v for k, v in params.items() if k != "temperature"}
        bodies.append(BodyModel(b.shape, params, index[b.material], b.particles_per_cell, as_vec3(b.velocity),
                                float(b.temperature) if thermal else 0.0))
    ambient = (scene.thermal or Thermal()).ambient_temperature
    if thermal:
        warn_unreached_melting_points(scene)
        check_viscosity_laws(scene, materials)

    def wall_thermal(w) -> dict:
        out = {} if w.temperature is None else {"temperature": float(w.temperature)}
        if w.h is not None:
            out.update(h=float(w.h), T_ambient=float(ambient if w.T_ambient is None else w.T_ambient))
        return out
    walls = {name: (w.type, w.friction, wall_thermal(w)) for name in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
             for w in [getattr(scene.boundaries, name)]}
    boundaries = box_walls(scene.domain.origin, scene.domain.size, walls)
    if scene.boundaries.ground is not None:
        g = scene.boundaries.ground
        boundaries.insert(0, ground_plane(g.height, g.type, g.friction, wall_thermal(g)))
    s = scene.solver
    return Model(
        origin=as_vec3(scene.domain.origin), size=as_vec3(scene.domain.size), dx=float(scene.domain.cell_size),
        gravity=as_vec3(scene.gravity), scheme=s.scheme, rho_inf=s.rho_inf, rho_inf_s=s.rho_inf_s,
        design=s.gs4_design, flip=s.flip, cfl=s.cfl, max_dt=s.max_dt or 0.0, density_mode=s.density,
        fixed_dt=s.dt or 0.0, linear=dict(tol=float(s.linear_tolerance), max_iter=int(s.linear_max_iterations),
                                          preconditioner=s.linear_preconditioner, pressure_space=s.pressure_space,
                                          pressure_preconditioner=s.pressure_preconditioner),
        frame_dt=1.0 / scene.time.fps, end_time=scene.time.end, materials=materials, bodies=tuple(bodies),
        boundaries=tuple(boundaries),
        thermal=thermal_settings(scene.thermal or Thermal()) if thermal else None,
        colliders=tuple(collider_model(i, c, float(scene.domain.cell_size), c.temperature if thermal else None)
                        for i, c in enumerate(scene.colliders)),
        emitters=emitter_models(scene),
        transfer=s.transfer, smooth_pressure=s.smooth_pressure, wall_ghosts=s.wall_ghosts,
        free_surface_pressure=s.free_surface_pressure, undo=s.undo,
    )


def scene_temperatures(scene) -> list[float]:
    """Every temperature a thermal scene sets: bodies, emitters, walls, colliders, the ambient air."""
    temps = [b.temperature for b in scene.bodies] + [e.temperature for e in scene.emitters]
    walls = [getattr(scene.boundaries, n) for n in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")]
    if scene.boundaries.ground is not None:
        walls.append(scene.boundaries.ground)
    t = scene.thermal or Thermal()
    for w in walls:
        temps.append(w.temperature)
        if w.h is not None:
            temps.append(t.ambient_temperature if w.T_ambient is None else w.T_ambient)
    temps += [getattr(c, "temperature", None) for c in scene.colliders]
    if t.surface_h > 0:
        temps.append(t.ambient_temperature)
    return [float(x) for x in temps if x is not None]


def warn_unreached_melting_points(scene) -> None:
    """A melting point below or above every temperature in the scene: that material never changes phase."""
    temps = scene_temperatures(scene)
    if not temps:
        return
    lo, hi = min(temps), max(temps)
    for i, m in enumerate(scene.materials):
        if m.melting_point is None or lo <= m.melting_point <= hi:
            continue
        stays = "fluid (it never solidifies)" if m.melting_point < lo else "solid (it never melts)"
        warnings.warn(f"materials[{i}] ({m.name!r}).melting_point = {m.melting_point:g} lies outside every "
                      f"temperature in the scene ({lo:g} to {hi:g}: bodies, emitters, walls, colliders, ambient): "
                      f"the material stays {stays}", stacklevel=3)


def check_viscosity_laws(scene, materials) -> None:
    """A viscosity law scales the material's viscosity by mu(T) / mu, so it needs mu > 0. The explicit
    schemes cap mu(T) at mu, the viscosity their step rule is set with (docs/scene-format.md, "Thermal"):
    warn where the law rises above it at the scene's temperatures."""
    temps = scene_temperatures(scene)
    explicit = scene.solver.scheme not in IMPLICIT_SCHEMES
    for i, (m, mm) in enumerate(zip(scene.materials, materials)):
        if m.viscosity_law == "constant":
            continue
        where = f"materials[{i}] ({m.name!r}).viscosity_law"
        if not mm.mu > 0:
            raise InputError(f"{where}: {m.viscosity_law!r} scales the material's viscosity, which is mu = "
                             f"{mm.mu:g}: give mu > 0 (the viscosity mu(T) is measured against) or use "
                             'viscosity_law = "constant"')
        if not explicit or not temps:
            continue
        lo, hi = min(temps), max(temps)
        # The largest zero-shear mu(T) over [lo, hi]: the Cross-WLF falls with T; the table's log mu is
        # piecewise linear in T, so its maximum lies on a knot or an end.
        knots = [t for t, _ in m.viscosity_table or [] if lo < t < hi]
        T_peak, mu_peak = max(((T, _mpm.law_viscosity(mm.thermal, mm.mu, T, 0.0)) for T in [lo, hi, *knots]),
                              key=lambda pair: pair[1])
        if mu_peak > mm.mu * (1 + 1e-12):
            warnings.warn(f"{where}: mu(T) reaches {mu_peak:.4g} Pa s at T = {T_peak:g}, above the material's "
                          f"mu = {mm.mu:.4g} Pa s; scheme {scene.solver.scheme!r} caps it there (its time step "
                          "is set with mu): use an implicit solver.scheme (semi-implicit-gs4) for the law's "
                          "viscosity, or raise mu (the explicit step shrinks as 1 / mu)", stacklevel=3)


def thermal_settings(t) -> dict:
    return dict(surface_h=float(t.surface_h), ambient_T=float(t.ambient_temperature), flip=float(t.flip),
                tol=float(t.tol), max_iter=int(t.max_iter), viscous_heating=bool(t.viscous_heating),
                transfer_corrections=int(t.transfer_corrections))


def emitter_knots(emitter, end_time: float) -> tuple:
    """(path_t, path_x, volume_t, volume_v) of an emitter: its nozzle path and cumulative volume, emission
    ending at `end` (default: the scene's time.end)."""
    end = emitter.end if emitter.end is not None else end_time
    if emitter.gcode is not None:
        t, x, v = gcode_knots(emitter.gcode, emitter.start)
        vt, vv = clip_volume(t, v, end)
        return t, x, vt, vv
    path_t = [k.t for k in emitter.path]
    path_x = [k.position for k in emitter.path]
    duration = max(end - emitter.start, 0.0)
    return path_t, path_x, [emitter.start, emitter.start + duration], [0.0, emitter.rate * duration]


def emitter_models(scene) -> tuple:
    index = {m.name: i for i, m in enumerate(scene.materials)}
    out = []
    for i, e in enumerate(scene.emitters):
        if e.gcode is not None:
            note = ignored_summary(read_gcode(e.gcode.file))
            if note:
                warnings.warn(f"emitters[{i}].gcode: {note}", stacklevel=3)
        out.append(EmitterModel.build(
            index[e.material], float(e.temperature) if scene.thermal_enabled else 0.0, e.shape, e.radius,
            e.direction, e.velocity, *emitter_knots(e, scene.time.end), scene.domain.cell_size, e.particles_per_cell))
    return tuple(out)
