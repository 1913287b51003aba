"""Virtual rheometer: the homogeneous viscosity model (one material point, constant velocity gradient).

The integration runs in C++ (cpp/src/rheometer.cpp) with the GS4-I stress step the MPM uses
(cpp/include/rheompm/stress_step.hpp). Usage: docs/rheometer.md.
"""
from __future__ import annotations

import math

import numpy as np

from . import gs4
from .._core import viscosity as _core
from ..errors import InputError, SimulationError
from .materials import Viscosity

FLOWS = ("shear", "extension")
#: Flows of the CLI's --flow: the start-up/steady flows and small-amplitude oscillatory shear.
CLI_FLOWS = FLOWS + ("saos",)
SCHEMES = ("gs4", "gs4-explicit", "backward-euler")
STARTUP_COLUMNS = ("t", "sxx", "syy", "szz", "sxy", "sxz", "syz", "N1", "N2", "eta_plus")
STEADY_COLUMNS = {"shear": ("rate", "eta", "psi1", "psi2"), "extension": ("rate", "eta_e")}
SAOS_COLUMNS = ("omega", "G_storage", "G_loss")


def velocity_gradient(flow: str, rate: float) -> list[list[float]]:
    """L_ij = du_i/dx_j: simple shear u = (rate y, 0, 0) or uniaxial extension along x."""
    if flow == "shear":
        return [[0.0, rate, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    if flow == "extension":
        return [[rate, 0.0, 0.0], [0.0, -rate / 2, 0.0], [0.0, 0.0, -rate / 2]]
    raise InputError(f"flow must be one of {', '.join(FLOWS)}, got {flow!r}")


def _scheme(scheme: str, rho_inf: float, rho_inf_s: float | None):
    if scheme not in SCHEMES:
        raise InputError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
    if scheme == "backward-euler":
        return gs4.backward_euler_first(), True
    rho_inf_s = rho_inf if rho_inf_s is None else rho_inf_s
    if not (0.0 <= rho_inf_s <= rho_inf <= 1.0):
        raise InputError(f"GS4 needs 0 <= rho_inf_s <= rho_inf <= 1, got rho_inf={rho_inf}, rho_inf_s={rho_inf_s}")
    return gs4.first_order(rho_inf, rho_inf_s), scheme == "gs4"


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} = {value!r} is out of range, need a finite {name} > 0")


def _check_rate(rate: float) -> None:
    if not (math.isfinite(rate) and rate != 0):
        raise InputError(f"rate = {rate!r} is out of range, need a finite nonzero rate")


def startup(
    visc: Viscosity,
    flow: str = "shear",
    rate: float = 1.0,
    t_end: float = 5.0,
    dt: float = 0.01,
    rho_inf: float = 0.5,
    rho_inf_s: float | None = None,
    scheme: str = "gs4",
) -> dict[str, np.ndarray]:
    """Start-up flow from rest: columns STARTUP_COLUMNS of the total viscous stress, one row per step,
    the last at t_end exactly. ``scheme``: implicit GS4-I (Newton), its explicit form, or backward Euler."""
    _check_rate(rate)
    _check_positive("t_end", t_end)
    _check_positive("dt", dt)
    params, implicit = _scheme(scheme, rho_inf, rho_inf_s)
    try:
        rows = _core.startup(visc.to_params(), params, velocity_gradient(flow, rate), t_end, dt, implicit)
    except _core.RheometerError as err:
        raise SimulationError(f"rheometer ({flow}, rate {rate:g}): {err}") from None
    out = {name: rows[:, k].copy() for k, name in enumerate(STARTUP_COLUMNS[:7])}
    out["N1"] = out["sxx"] - out["syy"]
    out["N2"] = out["syy"] - out["szz"]
    out["eta_plus"] = (out["sxy"] if flow == "shear" else out["N1"]) / rate
    return out


def steady_curve(
    visc: Viscosity,
    flow: str = "shear",
    rates=np.logspace(-1, 3, 25),
    tol: float = 1e-6,
    t_max: float | None = None,
    rho_inf: float = 0.5,
    rho_inf_s: float | None = None,
) -> dict[str, np.ndarray]:
    """Steady material functions (STEADY_COLUMNS[flow]) over ``rates``, plus ``t_steady`` (time at which
    the relative change of sigma_NL per relaxation time lambda_b fell below ``tol``), ``converged`` and
    ``note`` (why a rate did not converge). Unconverged rates give NaN material functions.
    t_max defaults to 1000 lambda_b."""
    params, _ = _scheme("gs4", rho_inf, rho_inf_s)
    _check_positive("tol", tol)
    lam = visc.relaxation_time or 1.0
    t_max = 1000.0 * lam if t_max is None else t_max
    _check_positive("t_max", t_max)
    rates = np.asarray(rates, dtype=float)
    cols = {name: np.full(rates.size, np.nan) for name in STEADY_COLUMNS[flow]}
    cols["rate"] = rates.copy()
    t_steady = np.zeros(rates.size)
    converged = np.zeros(rates.size, dtype=bool)
    note = [""] * rates.size
    cp = visc.to_params()
    for i, rate in enumerate(rates):
        _check_rate(rate)
        try:
            s, t, residual, ok = _core.steady(cp, params, velocity_gradient(flow, rate), lam, tol, t_max)
        except _core.RheometerError as err:
            note[i] = str(err)
            continue
        t_steady[i], converged[i] = t, ok
        if not ok:
            note[i] = f"not steady at t_max = {t_max:g} (relative change per lambda_b {residual:.3g})"
            continue
        sxx, syy, szz, sxy = s[:4]
        if flow == "shear":
            cols["eta"][i] = sxy / rate
            cols["psi1"][i] = (sxx - syy) / rate**2
            cols["psi2"][i] = (syy - szz) / rate**2
        else:
            cols["eta_e"][i] = (sxx - syy) / rate
    return {**cols, "t_steady": t_steady, "converged": converged, "note": np.array(note, dtype=object)}


def parse_rates(text: str, option: str = "--rates") -> np.ndarray:
    """'start:stop:count' -> count log-spaced rates from start to stop (both included)."""
    parts = text.split(":")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise InputError(f"{option} must be start:stop:count (e.g. 0.1:1000:25), got {text!r}") from None
    if not (start > 0 and stop > 0 and count >= 1 and math.isfinite(start) and math.isfinite(stop)):
        raise InputError(f"{option} needs start > 0, stop > 0 and count >= 1, got {text!r}")
    return np.logspace(math.log10(start), math.log10(stop), count)


def saos_linear(visc: Viscosity, omegas) -> dict[str, np.ndarray]:
    """Linear-viscoelastic moduli of the model: a Maxwell mode (G0, lambda_b) plus the local viscosity
    Fv mu in G''. Exact for UCM and Oldroyd-B and the small-amplitude limit of the XPP, whose lambda_0s,
    alpha and q act only at second order in the strain (docs/derivations.md, "SAOS")."""
    w = np.asarray(omegas, dtype=float)
    g_storage, g_loss = np.zeros_like(w), visc.fv * visc.mu * w
    if visc.has_nonlocal_stress:
        wl = w * visc.lambda_b
        g_storage = visc.g0 * wl**2 / (1 + wl**2)
        g_loss = g_loss + visc.g0 * wl / (1 + wl**2)
    return {"omega": w.copy(), "G_storage": g_storage, "G_loss": g_loss}


def saos(
    visc: Viscosity,
    omegas=np.logspace(-2, 2, 17),
    gamma0: float = 1e-3,
    steps_per_cycle: int = 256,
    tol: float = 1e-7,
    max_cycles: int = 5000,
    rho_inf: float = 0.5,
    rho_inf_s: float | None = None,
) -> dict[str, np.ndarray]:
    """Small-amplitude oscillatory shear gamma = gamma0 sin(omega t), integrated from rest with implicit
    GS4-I to periodic steady state: G' and G'' are the first harmonic of sigma_xy / gamma0 over the last
    cycle, in phase with the strain and with the rate. Also ``cycles``, ``periodic`` and ``note``."""
    _check_positive("gamma0", gamma0)
    _check_positive("tol", tol)
    if steps_per_cycle < 8:
        raise InputError(f"steps_per_cycle = {steps_per_cycle} is out of range, need at least 8")
    params, _ = _scheme("gs4", rho_inf, rho_inf_s)
    w = np.asarray(omegas, dtype=float)
    out = {"omega": w.copy(), "G_storage": np.full(w.size, np.nan), "G_loss": np.full(w.size, np.nan)}
    cycles, periodic, note = np.zeros(w.size, dtype=int), np.zeros(w.size, dtype=bool), [""] * w.size
    cp = visc.to_params()
    for i, omega in enumerate(w):
        _check_positive("omega", float(omega))
        try:
            gp, gpp, n, change, ok = _core.oscillatory(cp, params, gamma0, float(omega), steps_per_cycle, tol,
                                                       max_cycles)
        except _core.RheometerError as err:
            note[i] = str(err)
            continue
        cycles[i], periodic[i] = n, ok
        out["G_storage"][i], out["G_loss"][i] = gp, gpp
        if not ok:
            note[i] = f"not periodic after {n} cycles (relative change {change:.3g} per cycle)"
    return {**out, "cycles": cycles, "periodic": periodic, "note": np.array(note, dtype=object)}

