"""Rules that relate several sections of a valid-looking scene: names and geometry."""
from __future__ import annotations

import warnings
from collections import Counter

import numpy as np

from ..errors import InputError
from ..physics.materials import viscosity
from .schema import THERMAL_ATTRIBUTES, WALL_NAMES, Scene

# Bodies may touch the domain walls; allow for round-off in sums like center + size/2.
_GEOMETRY_TOLERANCE = 1e-9


def cross_section_problems(scene: Scene) -> list[str]:
    problems = []
    names = [m.name for m in scene.materials]
    for name, count in Counter(names).items():
        if count > 1:
            where = ", ".join(f"materials[{i}]" for i, n in enumerate(names) if n == name)
            problems.append(f"materials: name {name!r} is used {count} times ({where}); names must be unique")

    for i, material in enumerate(scene.materials):
        try:
            with warnings.catch_warnings():  # warnings are reported once, when the model is built
                warnings.simplefilter("ignore")
                viscosity(**material.viscosity_fields())
        except InputError as err:
            problems.append(f"materials[{i}] ({material.name!r}): {err}")

    lo, hi = scene.domain.lo, scene.domain.hi
    tol = _GEOMETRY_TOLERANCE * max(scene.domain.size)
    for i, body in enumerate(scene.bodies):
        if body.material not in names:
            problems.append(
                f"bodies[{i}].material = {body.material!r}: no such material; defined: {', '.join(map(repr, names))}"
            )
        body_lo, body_hi = body.bounds()
        for axis, name in enumerate("xyz"):
            if body_lo[axis] < lo[axis] - tol or body_hi[axis] > hi[axis] + tol:
                problems.append(
                    f"bodies[{i}] ({body.shape}) spans {name} = [{body_lo[axis]:g}, {body_hi[axis]:g}] m, "
                    f"outside the domain {name} = [{lo[axis]:g}, {hi[axis]:g}] m"
                )

    ground = scene.boundaries.ground
    if ground is not None and not lo[1] <= ground.height <= hi[1]:
        problems.append(
            f"boundaries.ground.height = {ground.height:g}: must lie within the domain y = [{lo[1]:g}, {hi[1]:g}] m"
        )
    return problems + thermal_problems(scene) + emitter_problems(scene)


def emitter_problems(scene: Scene) -> list[str]:
    """Emitter materials exist, and the nozzle, with its disk, stays inside the domain wherever it emits."""
    from .to_model import emitter_knots

    problems = []
    names = [m.name for m in scene.materials]
    lo, hi = scene.domain.lo, scene.domain.hi
    tol = _GEOMETRY_TOLERANCE * max(scene.domain.size)
    for i, e in enumerate(scene.emitters):
        if e.material not in names:
            problems.append(
                f"emitters[{i}].material = {e.material!r}: no such material; defined: {', '.join(map(repr, names))}")
        path_t, path_x, volume_t, volume_v = (np.asarray(a, dtype=float) for a in emitter_knots(e, scene.time.end))
        if e.gcode is not None:  # the G-code's travel moves may leave the domain: only extrusion counts
            emitting = np.flatnonzero(np.diff(np.interp(path_t, volume_t, volume_v)) > 0)
            points, field = path_x[np.union1d(emitting, emitting + 1)], f"emitters[{i}].gcode"
        else:
            points, field = path_x, f"emitters[{i}].path"
        if len(points) == 0:
            problems.append(f"{field}: emits nothing between start = {e.start:g} s and the end of the emission")
            continue
        d = np.asarray(e.direction, dtype=float) / np.linalg.norm(e.direction)
        reach = (e.radius or 0.0) * np.sqrt(np.clip(1.0 - d**2, 0.0, 1.0))  # the disk's half extent per axis
        p_lo, p_hi = points.min(axis=0) - reach, points.max(axis=0) + reach
        for axis, name in enumerate("xyz"):
            if p_lo[axis] < lo[axis] - tol or p_hi[axis] > hi[axis] + tol:
                problems.append(
                    f"{field}: the nozzle spans {name} = [{p_lo[axis]:g}, {p_hi[axis]:g}] m where it emits, "
                    f"outside the domain {name} = [{lo[axis]:g}, {hi[axis]:g}] m")
    return problems


def thermal_problems(scene: Scene) -> list[str]:
    """Thermal fields are all-or-nothing: a thermal scene gives every material k and c and every body a
    temperature; a scene without heat transfer may not use them."""
    problems = []
    walls = [(f"boundaries.{n}", getattr(scene.boundaries, n)) for n in WALL_NAMES]
    if scene.boundaries.ground is not None:
        walls.append(("boundaries.ground", scene.boundaries.ground))
    if not scene.thermal_enabled:
        used = [f"bodies[{i}].temperature" for i, b in enumerate(scene.bodies) if b.temperature is not None]
        used += [f"emitters[{i}].temperature" for i, e in enumerate(scene.emitters) if e.temperature is not None]
        used += [f"{name}.temperature" for name, w in walls if w.temperature is not None]
        used += [f"{name}.{f}" for name, w in walls for f in ("h", "T_ambient") if getattr(w, f) is not None]
        for i, m in enumerate(scene.materials):
            used += [f"materials[{i}].{f}" for f in ("heat_capacity", "melting_point", "solid_shear_modulus",
                                                      "melting_range", "viscosity_table", "cross_wlf")
                     if getattr(m, f) is not None]
            if m.latent_heat:
                used.append(f"materials[{i}].latent_heat")
            if m.viscosity_law != "constant":
                used.append(f"materials[{i}].viscosity_law")
        used += [f"output.attributes {a!r}" for a in THERMAL_ATTRIBUTES if a in scene.output.attributes]
        if scene.output.preview_color in THERMAL_ATTRIBUTES:
            used.append(f"output.preview_color {scene.output.preview_color!r}")
        if used:
            problems.append(f"{', '.join(used)}: need heat transfer; add a [thermal] section and give every "
                            "material a conductivity and heat_capacity")
        return problems
    for name, w in walls:
        if w.h is not None and w.temperature is not None:
            problems.append(f"{name}.h: a wall with a fixed temperature has no convective flux; give h or temperature")
        if w.T_ambient is not None and w.h is None:
            problems.append(f"{name}.T_ambient: given without h (the wall's heat-transfer coefficient)")
    for i, m in enumerate(scene.materials):
        where = f"materials[{i}] ({m.name!r})"
        for name in ("conductivity", "heat_capacity"):
            if getattr(m, name) is None:
                problems.append(f"{where}.{name}: required in a thermal scene")
        if m.solid_shear_modulus is not None and m.melting_point is None:
            problems.append(f"{where}.melting_point: required when solid_shear_modulus asks for a solid phase")
        if m.melting_point is not None and m.solid_shear_modulus is None:
            problems.append(f"{where}.solid_shear_modulus: required when melting_point asks for a solid phase")
        if m.latent_heat > 0 and m.melting_point is None:
            problems.append(f"{where}.latent_heat: needs a melting_point (and solid_shear_modulus) to melt at")
        if m.latent_heat > 0 and m.melting_range is None:
            problems.append(f"{where}.melting_range: required when latent_heat > 0 (the width in T over "
                            "which the latent heat is absorbed)")
        if m.melting_range is not None and not m.latent_heat > 0:
            problems.append(f"{where}.melting_range: given without latent_heat > 0")
        if m.viscosity_law == "table":
            if m.viscosity_table is None:
                problems.append(f"{where}.viscosity_table: required by viscosity_law = \"table\" ([[T, mu], ...])")
            else:
                temps = [t for t, _ in m.viscosity_table]
                if any(b <= a for a, b in zip(temps, temps[1:])):
                    problems.append(f"{where}.viscosity_table: temperatures must increase, got {temps}")
                if any(not mu > 0 for _, mu in m.viscosity_table):
                    problems.append(f"{where}.viscosity_table: viscosities must be > 0")
        elif m.viscosity_table is not None:
            problems.append(f"{where}.viscosity_table: given, but viscosity_law = {m.viscosity_law!r}")
        if m.cross_wlf is not None and m.viscosity_law != "cross-wlf":
            problems.append(f"{where}.cross_wlf: given, but viscosity_law = {m.viscosity_law!r}")
    for i, b in enumerate(scene.bodies):
        if b.temperature is None:
            problems.append(f"bodies[{i}].temperature: required in a thermal scene (initial temperature)")
    for i, e in enumerate(scene.emitters):
        if e.temperature is None:
            problems.append(f"emitters[{i}].temperature: required in a thermal scene (T_inj of the new material)")
    return problems
