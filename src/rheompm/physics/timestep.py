"""Adaptive time step of the explicit MPM (docs/derivations.md, "Time step").

dt = min( cfl * dx / u,                                  advection (paper dt1)
          cfl * (k/2) / (2 nu / dx^2 + u / dx),          viscosity (paper dt2)
          cfl * (c/2) * dx / (c_wave + u),               sound and elastic waves
          cfl * r * lambda_eff,                          relaxation of sigma_NL
          cfl * c_a dx / (sqrt(12 eta) (c_wave + u)),    APIC: a particle's affine mode, eta its isolation
          cfl * k_a / (8 eta nu / dx^2 + u / dx),        (1 alone on its nodes; docs/derivations.md, "APIC")
          max_dt )
with c, k, r the explicit stability limits of the chosen scheme on omega dt, kappa dt and lambda dt,
measured relative to symplectic Euler (c = k = 2), so cfl = 0.5 gives the paper's 0.5 min{dt1, dt2};
c_a, k_a those of the affine mode, which carries no acceleration of its own. The affine terms bind only for
nearly isolated particles (GS4 rho_inf = 0.5: eta > 0.62).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import gs4


@dataclass(frozen=True)
class StepLimits:
    oscillation: float  # omega dt limit of the dynamics integrator
    damping: float  # kappa dt limit of the dynamics integrator
    relaxation: float  # lambda dt limit of the stress integrator
    affine_oscillation: float  # omega dt limit of an APIC affine mode (no acceleration state)
    affine_damping: float  # kappa dt limit of an APIC affine mode

    @classmethod
    def for_integrators(cls, dynamics: gs4.SecondOrderParams, stress: gs4.FirstOrderParams) -> "StepLimits":
        osc = gs4._first_unstable(
            lambda h: gs4.spectral_radius(gs4.amplification_second_order(dynamics, h, implicit=False))
        )
        affine = gs4._first_unstable(lambda h: gs4.spectral_radius(affine_mode_amplification(dynamics, stress, h)))
        return cls(osc, gs4.explicit_damping_limit(dynamics), gs4.explicit_relaxation_limit(stress), affine,
                   2.0 * dynamics.W1L6 / dynamics.l5)


def affine_mode_amplification(p: gs4.SecondOrderParams, s: gs4.FirstOrderParams, h: float) -> np.ndarray:
    """One explicit step of an APIC affine mode at omega dt = h: q = tr C_p and r its density, q' = omega r,
    r' = -omega q (docs/derivations.md, "APIC"). The mode has no acceleration of its own (P2G of m a_p is
    uniform), so a_n = 0 every step. The force takes r~ = r - W1L1 h q (the density at x~ by the grid's
    motion); the density takes its GS4-I step (r, r') with the rate at the step's velocity
    q + W2L5 h da (symplectic Euler: the new velocity q + l5 h da). State (r, r', q)."""
    symplectic = p.W1L4 == 0
    M = np.zeros((3, 3))
    for col, (r, rate, q) in enumerate(np.eye(3)):
        da = (r - p.W1L1 * h * q) / p.W1L6
        q_step = q + (p.l5 if symplectic else p.W2L5) * h * da
        d_rate = (-q_step - rate) / s.W1L6
        M[:, col] = (r + s.l4 * h * rate + s.l5 * h * d_rate, rate + d_rate, q + p.l5 * h * da)
    return M


@dataclass(frozen=True)
class MaterialRates:
    """Per-scene extremes of the material properties that bound the step."""

    nu_local: float  # max Fv mu / rho0 [m^2/s]
    elastic_speed: float  # max sqrt(G0 / rho0) [m/s]
    relaxation_time: float  # min 1 / (1/lambda_b + 2/lambda_0s) over non-Newtonian materials [s]; inf if none


def stable_dt(
    dx: float, max_speed: float, sound_speed: float, rates: MaterialRates, limits: StepLimits, cfl: float, max_dt: float,
    affine_isolation: float = 0.0,
) -> float:
    u = max(max_speed, 1e-12)
    candidates = [
        dx / u,
        0.5 * limits.damping / (2.0 * rates.nu_local / dx**2 + u / dx),
        0.5 * limits.oscillation * dx / (sound_speed + rates.elastic_speed + u),
    ]
    if affine_isolation > 0:
        eta = affine_isolation
        candidates.append(limits.affine_oscillation * dx / (math.sqrt(12.0 * eta) * (sound_speed + rates.elastic_speed + u)))
        candidates.append(limits.affine_damping / (8.0 * eta * rates.nu_local / dx**2 + u / dx))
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
