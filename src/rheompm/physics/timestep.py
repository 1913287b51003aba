"""Adaptive time step of the explicit MPM (docs/derivations.md, "Time step").

dt = min( cfl * dx / u,                                  advection (paper dt1)
          cfl * (k/2) / (2 nu / dx^2 + u / dx),          viscosity (paper dt2)
          cfl * (c/2) * dx / (c_wave + u),               sound and elastic waves
          cfl * r * lambda_eff,                          relaxation of sigma_NL
          max_dt )
with c, k, r the explicit stability limits of the chosen scheme on omega dt, kappa dt and lambda dt,
measured relative to symplectic Euler (c = k = 2), so cfl = 0.5 gives the paper's 0.5 min{dt1, dt2}.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import gs4


@dataclass(frozen=True)
class StepLimits:
    oscillation: float  # omega dt limit of the dynamics integrator
    damping: float  # kappa dt limit of the dynamics integrator
    relaxation: float  # lambda dt limit of the stress integrator

    @classmethod
    def for_integrators(cls, dynamics: gs4.SecondOrderParams, stress: gs4.FirstOrderParams) -> "StepLimits":
        osc = gs4._first_unstable(
            lambda h: gs4.spectral_radius(gs4.amplification_second_order(dynamics, h, implicit=False))
        )
        return cls(osc, gs4.explicit_damping_limit(dynamics), gs4.explicit_relaxation_limit(stress))


@dataclass(frozen=True)
class MaterialRates:
    """Per-scene extremes of the material properties that bound the step."""

    nu_local: float  # max Fv mu / rho0 [m^2/s]
    elastic_speed: float  # max sqrt(G0 / rho0) [m/s]
    relaxation_time: float  # min 1 / (1/lambda_b + 2/lambda_0s) over non-Newtonian materials [s]; inf if none


def stable_dt(
    dx: float, max_speed: float, sound_speed: float, rates: MaterialRates, limits: StepLimits, cfl: float, max_dt: float
) -> float:
    u = max(max_speed, 1e-12)
    candidates = [
        dx / u,
        0.5 * limits.damping / (2.0 * rates.nu_local / dx**2 + u / dx),
        0.5 * limits.oscillation * dx / (sound_speed + rates.elastic_speed + u),
    ]
    if math.isfinite(rates.relaxation_time):
        candidates.append(limits.relaxation * rates.relaxation_time)
    return float(min(cfl * min(candidates), max_dt))


def implicit_dt(dx: float, max_speed: float, max_accel: float, solid_wave_speed: float, cfl: float,
                max_dt: float) -> float:
    """Step of the semi-implicit schemes (docs/scene-format.md, "Time step of the implicit schemes").

    Viscosity, the polymer stress and the Tait pressure are implicit, so neither the viscous, the
    acoustic nor the elastic limit applies. What remains:
      cfl * dx / u               advection: no particle crosses more than cfl cells (the grid moves with x~)
      cfl * sqrt(2 dx / a)       accuracy: the largest particle acceleration of the last step (at least g)
                                 moves a particle at most cfl dx in a step (a body starting from rest,
                                 an impact)
      cfl * dx / (c_solid + u)   the solid phase's shear waves, whose neo-Hookean stress stays explicit
    and max_dt.
    """
    u = max(max_speed, 1e-12)
    candidates = [dx / u]
    if max_accel > 0:
        candidates.append(math.sqrt(2.0 * dx / max_accel))
    if solid_wave_speed > 0:
        candidates.append(0.5 * dx / (solid_wave_speed + u))
    return float(min(cfl * min(candidates), max_dt))
