"""The model: every parameter of a simulation, resolved from a scene, and nothing that changes
while it runs (that is the state, held by the solver)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import gs4
from .._core import mpm as _mpm
from .timestep import MaterialRates, StepLimits

MODEL_CODES = {"newtonian": 0, "oldroyd-b": 1, "ucm": 2, "xpp": 3}
WALL_CODES = {"sticky": _mpm.STICKY, "slip": _mpm.SLIP, "separate": _mpm.SEPARATE}
DENSITY_CODES = {"J": _mpm.DENSITY_FROM_J, "continuity": _mpm.DENSITY_CONTINUITY}
IMPLICIT_SCHEMES = ("semi-implicit-be", "semi-implicit-gs4", "partitioned-gs4")
PRECONDITIONER_CODES = {"jacobi": _mpm.PRECOND_JACOBI, "block-jacobi": _mpm.PRECOND_BLOCK_JACOBI,
                        "multigrid": _mpm.PRECOND_MULTIGRID}
PRESSURE_SPACE_CODES = {"cell": _mpm.PRESSURE_CELL, "coarse-linear": _mpm.PRESSURE_COARSE_LINEAR}
SURFACE_PRESSURE_CODES = {"tait": _mpm.SURFACE_PRESSURE_TAIT, "normal-stress": _mpm.SURFACE_PRESSURE_NORMAL_STRESS}


@dataclass(frozen=True)
class MaterialModel:
    name: str
    model: str
    mu: float
    fv: float
    lambda_b: float
    lambda_0s: float
    alpha: float
    q: float
    g0: float
    density: float
    sound_speed: float
    gamma: float = 7.0
    thermal: dict | None = None  # the core's thermal material (k, c, ft, tau, phase, mu(T)); None: no heat

    @property
    def solid_shear_modulus(self) -> float:
        return self.thermal["shear_modulus"] if self.thermal and self.thermal["has_solid"] else 0.0

    @property
    def nonlocal_(self) -> bool:
        return self.model != "newtonian" and self.fv < 1.0

    def core_dict(self) -> dict:
        return dict(
            model=MODEL_CODES[self.model], mu=self.mu, fv=self.fv, lambda_b=self.lambda_b,
            lambda_0s=self.lambda_0s, alpha=self.alpha, q=self.q, g0=self.g0,
            rho0=self.density, c0=self.sound_speed, gamma=self.gamma,
            **({"thermal": self.thermal} if self.thermal else {}),
        )


@dataclass(frozen=True)
class BodyModel:
    shape: str
    params: dict
    material: int
    particles_per_cell: int
    velocity: tuple
    temperature: float = 0.0


@dataclass(frozen=True)
class Model:
    origin: tuple
    size: tuple
    dx: float
    gravity: tuple
    scheme: str
    rho_inf: float
    rho_inf_s: float
    design: str
    flip: float
    cfl: float
    max_dt: float
    density_mode: str
    frame_dt: float
    end_time: float
    materials: tuple
    bodies: tuple
    boundaries: tuple = field(default_factory=tuple)  # dicts for the core
    thermal: dict | None = None  # surface_h, ambient_T, tol, max_iter; None: no heat transfer
    colliders: tuple = field(default_factory=tuple)  # rheompm.geometry.colliders.ColliderModel
    emitters: tuple = ()  # rheompm.sources.emitter.EmitterModel
    fixed_dt: float = 0.0  # > 0: every step this long (solver.dt), else the adaptive rule
    linear: dict = field(default_factory=lambda: dict(tol=1e-4, max_iter=500, preconditioner="multigrid",
                                                      pressure_space="cell", pressure_preconditioner="jacobi"))

    @property
    def implicit(self) -> bool:
        """An implicit scheme: semi-implicit (viscous stresses and pressure in one linear solve per step) or
        partitioned (a viscous solve, then a pressure Poisson solve)."""
        return self.scheme in IMPLICIT_SCHEMES
    transfer: str = "apic"  # or "pic-flip" (the blend set by flip)
    smooth_pressure: bool = False
    wall_ghosts: bool = False
    free_surface_pressure: str = "tait"  # explicit schemes: or "normal-stress" (eq. 29 on surface particles)
    undo: str = "auto"  # how a failed step is undone: "copy", "replay" or "auto" (Simulation.undo)

    @property
    def num_frames(self) -> int:
        return max(1, math.ceil(self.end_time / self.frame_dt - 1e-9))

    def integrators(self) -> tuple[gs4.SecondOrderParams, gs4.FirstOrderParams]:
        if self.scheme == "symplectic-euler":
            return gs4.symplectic_euler(), gs4.forward_euler_first()
        if self.scheme == "semi-implicit-be":
            return gs4.backward_euler_second(), gs4.backward_euler_first()
        # One algorithmic time t_{n+W1} for motion, stress, density and heat (docs/derivations.md).
        return (gs4.second_order(self.rho_inf, self.rho_inf_s, self.design),
                gs4.first_order_paired(self.rho_inf, self.rho_inf_s, self.design))

    def step_limits(self) -> StepLimits:
        return StepLimits.for_integrators(*self.integrators())

    def material_rates(self) -> MaterialRates:
        nu = max(m.fv * m.mu / m.density for m in self.materials)
        elastic = max((math.sqrt(max(m.g0, 0.0) / m.density) for m in self.materials if m.nonlocal_), default=0.0)
        # The solid phase's shear waves (its pressure waves are the EOS's, in the sound speed).
        elastic = max([elastic] + [math.sqrt(m.solid_shear_modulus / m.density) for m in self.materials])
        relax = min(
            (1.0 / (1.0 / m.lambda_b + 2.0 / m.lambda_0s if m.model == "xpp" else 1.0 / m.lambda_b)
             for m in self.materials if m.nonlocal_),
            default=math.inf,
        )
        return MaterialRates(nu, elastic, relax)

    def implicit_params(self) -> dict | None:
        """The core's semi-implicit solve settings; None for the explicit schemes."""
        if not self.implicit:
            return None
        return dict(tol=float(self.linear["tol"]), max_iter=int(self.linear["max_iter"]),
                    preconditioner=PRECONDITIONER_CODES[self.linear["preconditioner"]],
                    partitioned=self.scheme == "partitioned-gs4",
                    pressure_space=PRESSURE_SPACE_CODES[self.linear.get("pressure_space", "cell")],
                    pressure_preconditioner=PRECONDITIONER_CODES[self.linear.get("pressure_preconditioner", "jacobi")])

    def wall_boundaries(self) -> list[dict]:
        return list(self.boundaries)

    def thermal_params(self) -> dict | None:
        """The core's thermal settings: GS4-I of the semi-implicit heat solve (the scene's rho_inf), the
        convective free surface and the solver tolerance."""
        if self.thermal is None:
            return None
        # The symplectic-Euler baseline's forward Euler is explicit; its heat solve keeps eq. (46).
        heat = (gs4.first_order(self.rho_inf, self.rho_inf_s) if self.scheme == "symplectic-euler"
                else self.integrators()[1])
        return dict(heat=heat, **self.thermal)


def box_walls(origin, size, walls: dict) -> list[dict]:
    """Core boundary dicts for the six domain walls; walls maps 'x_min' etc. to (type, friction,
    thermal), thermal None or a dict of the core's thermal wall keys (temperature; h and T_ambient)."""
    out = []
    for a, axis in enumerate("xyz"):
        for side in ("min", "max"):
            kind, friction, thermal = walls[f"{axis}_{side}"]
            point = list(origin)
            normal = [0.0, 0.0, 0.0]
            if side == "min":
                normal[a] = 1.0
            else:
                point[a] = origin[a] + size[a]
                normal[a] = -1.0
            out.append(dict(point=point, normal=normal, type=WALL_CODES[kind], friction=float(friction),
                            **(thermal or {})))
    return out


def ground_plane(height: float, kind: str, friction: float, thermal: dict | None = None) -> dict:
    return dict(point=[0.0, height, 0.0], normal=[0.0, 1.0, 0.0], type=WALL_CODES[kind], friction=float(friction),
                **(thermal or {}))


def as_vec3(v) -> tuple:
    arr = np.asarray(v, dtype=float).reshape(3)
    return tuple(float(x) for x in arr)
