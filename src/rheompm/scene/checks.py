"""Rules that relate several sections of a valid-looking scene: names and geometry."""
from __future__ import annotations

import warnings
from collections import Counter

from ..errors import InputError
from ..materials import viscosity
from .schema import Scene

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
    return problems
