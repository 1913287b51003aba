"""GS4 time-integration parameters, amplification matrices and the explicit stability limit.

The parameters come from the C++ core (``cpp/include/rheompm/gs4.hpp``), so the numbers here are the
ones the MPM and the rheometer use. See docs/derivations.md, section "GS4".
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .._core import gs4 as _gs4

FirstOrderParams = _gs4.FirstOrderParams
SecondOrderParams = _gs4.SecondOrderParams
integrate_first_order = _gs4.integrate_first_order
integrate_second_order = _gs4.integrate_second_order

#: Second-order parameter designs: ``designed`` places all three high-frequency roots (principal pair at
#: -rho_inf, spurious at -rho_inf_s); ``paper`` is eq. (46) applied to (x, v, a) with lambda3 = lambda5/2.
SECOND_ORDER_DESIGNS = ("designed", "paper")


def _check_rho(rho_inf: float, rho_inf_s: float) -> None:
    if not (0.0 <= rho_inf_s <= rho_inf <= 1.0):
        raise ValueError(
            f"GS4 needs 0 <= rho_inf_s <= rho_inf <= 1, got rho_inf={rho_inf}, rho_inf_s={rho_inf_s}"
        )


def first_order(rho_inf: float = 0.5, rho_inf_s: float | None = None) -> FirstOrderParams:
    """GS4-I parameters (value and rate) for spectral radii rho_inf (principal) and rho_inf_s (spurious)."""
    rho_inf_s = rho_inf if rho_inf_s is None else rho_inf_s
    _check_rho(rho_inf, rho_inf_s)
    return _gs4._first_order(rho_inf, rho_inf_s)


def second_order(rho_inf: float = 0.5, rho_inf_s: float | None = None, design: str = "designed") -> SecondOrderParams:
    """GS4-II parameters (x, v, a). ``design`` is one of SECOND_ORDER_DESIGNS."""
    rho_inf_s = rho_inf if rho_inf_s is None else rho_inf_s
    _check_rho(rho_inf, rho_inf_s)
    if design == "designed":
        return _gs4._second_order(rho_inf, rho_inf_s)
    if design == "paper":
        return _gs4._second_order_paper(rho_inf, rho_inf_s)
    raise ValueError(f"design must be one of {SECOND_ORDER_DESIGNS}, got {design!r}")


def first_order_paired(rho_inf: float = 0.5, rho_inf_s: float | None = None,
                       design: str = "designed") -> FirstOrderParams:
    """The GS4-I parameters that go with ``second_order(rho_inf, rho_inf_s, design)`` in one coupled step:
    the same algorithmic time W1 (stress, density and heat are evaluated with the motion at t_{n+W1}),
    second order, high-frequency roots {-rho_inf, -rho_inf_s} (docs/derivations.md, "Pairing GS4-I with
    GS4-II"). The designed GS4-II has W1 = 1/(1 + rho_inf_s): that is eq. (46) with the roots' roles
    exchanged (value root -rho_inf_s, rate root -rho_inf); the "paper" design shares eq. (46)'s W1."""
    rho_inf_s = rho_inf if rho_inf_s is None else rho_inf_s
    _check_rho(rho_inf, rho_inf_s)
    if design == "designed":
        return _gs4._first_order(rho_inf_s, rho_inf)
    if design == "paper":
        return _gs4._first_order(rho_inf, rho_inf_s)
    raise ValueError(f"design must be one of {SECOND_ORDER_DESIGNS}, got {design!r}")


def backward_euler_first() -> FirstOrderParams:
    """Backward Euler for first-order systems, in GS4-I variables."""
    return _gs4._backward_euler_first()


def forward_euler_first() -> FirstOrderParams:
    """Forward Euler for first-order systems (the stress update of the symplectic-Euler baseline)."""
    return _gs4._forward_euler_first()


def backward_euler_second() -> SecondOrderParams:
    """Backward Euler for second-order systems, in GS4-II variables."""
    return _gs4._backward_euler_second()


def symplectic_euler() -> SecondOrderParams:
    """The usual first-order MPM update (symplectic Euler) as an explicit GS4-II parameter set."""
    return _gs4._symplectic_euler_second()


def amplification_first_order(p: FirstOrderParams, lam_dt: float, implicit: bool = True) -> np.ndarray:
    """2x2 amplification matrix of (u, dt u') for u' = -lam u, one step of size dt."""
    A = np.zeros((2, 2))
    for j, (u, r) in enumerate(np.eye(2)):
        pred = u + p.W1L4 * r
        if implicit:
            d = -(r + lam_dt * pred) / (p.W1L6 + lam_dt * p.W2L5)
        else:
            d = (-lam_dt * pred - r) / p.W1L6
        A[:, j] = (u + p.l4 * r + p.l5 * d, r + d)
    return A


def amplification_second_order(
    p: SecondOrderParams, omega_dt: float, zeta: float = 0.0, implicit: bool = True
) -> np.ndarray:
    """3x3 amplification matrix of (x, dt v, dt^2 a) for x'' + 2 zeta omega x' + omega^2 x = 0."""
    k, c = omega_dt**2, 2.0 * zeta * omega_dt
    A = np.zeros((3, 3))
    for j, (x, v, a) in enumerate(np.eye(3)):
        residual = a + c * (v + p.W1L4 * a) + k * (x + p.W1L1 * v + p.W2L2 * a)
        denom = p.W1L6 + (c * p.W2L5 + k * p.W3L3 if implicit else 0.0)
        d = -residual / denom
        A[:, j] = (x + p.l1 * v + p.l2 * a + p.l3 * d, v + p.l4 * a + p.l5 * d, a + d)
    return A


def spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


@lru_cache(maxsize=256)
def explicit_stability_limit(rho_inf: float, rho_inf_s: float | None = None, design: str = "designed") -> float:
    """Largest omega dt for which the explicit GS4-II form is stable on an undamped oscillator.

    Returns 0.0 where the explicit form is unstable at every step size (rho_inf = rho_inf_s = 1).
    Found by scanning the spectral radius of the amplification matrix and bisecting the first crossing.
    """
    p = second_order(rho_inf, rho_inf_s, design)
    return _first_unstable(lambda h: spectral_radius(amplification_second_order(p, h, implicit=False)))


def symplectic_euler_stability_limit() -> float:
    """omega dt limit of the symplectic Euler update (2 in theory)."""
    p = symplectic_euler()
    return _first_unstable(lambda h: spectral_radius(amplification_second_order(p, h, implicit=False)))


def explicit_damping_limit(p: SecondOrderParams) -> float:
    """Largest kappa dt for which the explicit form is stable on pure damping x'' = -kappa x' (viscosity)."""
    tiny = 1e-6  # omega dt -> 0 with 2 zeta omega dt = kappa dt held
    return _first_unstable(
        lambda k: spectral_radius(amplification_second_order(p, tiny, zeta=k / (2 * tiny), implicit=False)), h_max=6.0
    )


def explicit_relaxation_limit(p: FirstOrderParams) -> float:
    """Largest lambda dt for which the explicit GS4-I form is stable on u' = -lambda u (stress relaxation)."""
    return _first_unstable(lambda k: spectral_radius(amplification_first_order(p, k, implicit=False)), h_max=6.0)


def _first_unstable(radius, h_max: float = 4.0, tol: float = 1e-9) -> float:
    grid = np.linspace(0.0, h_max, 801)[1:]
    unstable = [h for h in grid if radius(h) > 1.0 + 1e-10]
    if not unstable:
        return h_max
    hi = unstable[0]
    if hi == grid[0]:  # unstable from the smallest step on
        return 0.0
    lo = hi - (grid[1] - grid[0])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if radius(mid) > 1.0 + 1e-10:
            hi = mid
        else:
            lo = mid
    return float(lo)
