"""The unified model's predictions of each measured test type, as functions of the fitted parameters.

Parameters are fitted in a transformed space theta: the natural log of mu, lambda_b, lambda_0s and q (they
are positive and act multiplicatively), fv and alpha as they are. The bounds are the model's admissibility:
mu, lambda_b, lambda_0s > 0, 0 <= fv <= 1, q >= 1 and 0 <= alpha <= 1 (Verbeeten et al. 2001: the XPP is
well posed there; larger alpha loses the conformation tensor's positive definiteness, docs/derivations.md).
"""
from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.interpolate import CubicSpline

from ..physics import gs4, materials, rheometer
from .._core import viscosity as _core
from ..errors import InputError, SimulationError
from .data import Dataset

PARAMETERS = ("mu", "fv", "lambda_b", "lambda_0s", "alpha", "q")
MODELS = ("xpp", "oldroyd-b", "ucm", "newtonian")
#: Free parameters of each model; the model fixes fv for newtonian (1) and ucm (0).
FREE = {"newtonian": ("mu",), "ucm": ("mu", "lambda_b"), "oldroyd-b": ("mu", "fv", "lambda_b"),
        "xpp": PARAMETERS}
MODEL_FIXED = {"newtonian": {"fv": 1.0}, "ucm": {"fv": 0.0}}
LOG = frozenset(("mu", "lambda_b", "lambda_0s", "q"))
LOG_LIMIT = 50.0
#: Admissible range of each parameter (natural units).
RANGE = {"mu": (0.0, math.inf), "fv": (0.0, 1.0), "lambda_b": (0.0, math.inf), "lambda_0s": (0.0, math.inf),
         "alpha": (0.0, 1.0), "q": (1.0, math.inf)}
_GS4 = gs4.first_order(0.5)


class ModelFailure(Exception):
    """The model has no prediction at these parameters (no steady state, loss of positive definiteness)."""


class ParameterSpace:
    """Free parameters (after the model's and the user's fixes) and their theta transform."""

    def __init__(self, model: str, fixed: dict[str, float]):
        if model not in MODELS:
            raise InputError(f"--model must be one of {', '.join(MODELS)}, got {model!r}")
        self.model = model
        for name, value in fixed.items():
            if name not in PARAMETERS:
                raise InputError(f"--fix {name}: unknown parameter; the parameters are {', '.join(PARAMETERS)}")
            if name not in FREE[model]:
                why = f"the {model} model fixes {name} = {MODEL_FIXED[model][name]:g}" if name in MODEL_FIXED.get(
                    model, {}) else f"the {model} model has no {name}"
                raise InputError(f"--fix {name}: {why}; its parameters are {', '.join(FREE[model])}")
            lo, hi = RANGE[name]
            ok = lo <= value <= hi and (value > 0 if name in ("mu", "lambda_b", "lambda_0s") else True)
            if not (math.isfinite(value) and ok):
                raise InputError(f"--fix {name}={value:g} is outside the admissible range "
                                 f"{'(' if lo == 0 and name in LOG else '['}{lo:g}, {hi:g}]")
        self.fixed = {**MODEL_FIXED.get(model, {}), **fixed}
        self.free = tuple(n for n in FREE[model] if n not in fixed)
        if not self.free:
            raise InputError(f"--fix fixes every parameter of the {model} model: nothing left to fit")

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """theta bounds; the log parameters' open ends are cut at e^-+LOG_LIMIT to keep exp finite."""
        lo = [(math.log(RANGE[n][0]) if RANGE[n][0] > 0 else -LOG_LIMIT) if n in LOG else RANGE[n][0]
              for n in self.free]
        hi = [LOG_LIMIT if n in LOG else RANGE[n][1] for n in self.free]
        return np.array(lo), np.array(hi)

    def to_theta(self, values: dict[str, float]) -> np.ndarray:
        return np.array([math.log(values[n]) if n in LOG else values[n] for n in self.free])

    def values(self, theta) -> dict[str, float]:
        out = {n: float(math.exp(t) if n in LOG else t) for n, t in zip(self.free, theta)}
        return {**self.fixed, **out}

    def viscosity(self, theta) -> materials.Viscosity:
        v = self.values(theta)
        uses = set(FREE[self.model]) | {"mu", "fv"}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return materials.Viscosity(model=self.model, **{n: v[n] for n in uses})


def steady_stress(visc: materials.Viscosity, flow: str, rate: float, guess=None) -> np.ndarray:
    """Total steady stress (xx, yy, zz, xy, xz, yz) at ``rate``: the steady equation D sigma_NL/Dt = 0
    solved by Newton from ``guess`` (a previous solution) or from the rheometer's integrated steady state,
    to round-off, so that finite-difference Jacobians of the fit see a smooth function."""
    cp = visc.to_params()
    L = rheometer.velocity_gradient(flow, rate)
    local = np.array(_core.local_viscous_stress(cp, L))
    if not visc.has_nonlocal_stress:
        return local
    lam = visc.lambda_b
    s = None
    if guess is not None:
        s = _newton(cp, L, np.asarray(guess) - local, visc.g0)
    if s is None:
        try:
            total, _, _, ok = _core.steady(cp, _GS4, L, lam, 1e-9, 1000.0 * lam)
        except _core.RheometerError as err:
            raise ModelFailure(str(err)) from None
        if not ok:
            raise ModelFailure(f"no steady {flow} at rate {rate:g}")
        s = _newton(cp, L, np.array(total) - local, visc.g0)
        if s is None:
            raise ModelFailure(f"steady {flow} at rate {rate:g}: Newton polish failed")
    return s + local


def _newton(cp, L, s, g0, iters: int = 30):
    """Newton on the 6 components of rate(s) = 0 with a central-difference Jacobian; None if it does not
    converge or leaves the model's domain (positive-definite conformation I + s/G0)."""
    def rate(x):
        try:
            return np.array(_core.nonlocal_stress_rate(cp, tuple(x), L))
        except ValueError:
            return None
    for _ in range(iters):
        r = rate(s)
        if r is None:
            return None
        h = 1e-6 * max(np.abs(s).max(), g0)
        J = np.empty((6, 6))
        for k in range(6):
            e = np.zeros(6)
            e[k] = h
            rp, rm = rate(s + e), rate(s - e)
            if rp is None or rm is None:
                return None
            J[:, k] = (rp - rm) / (2 * h)
        try:
            step = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return None
        s = s - step
        if not np.all(np.isfinite(s)):
            return None
        if np.abs(step).max() <= 1e-13 * max(np.abs(s).max(), g0):
            c = np.eye(3) + _matrix(s) / g0
            return s if np.linalg.eigvalsh(c).min() > 0 else None
    return None


def _matrix(s) -> np.ndarray:
    xx, yy, zz, xy, xz, yz = s
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


class Predictor:
    """Model values at the rows of one dataset, for each of its measured columns."""

    def __init__(self, ds: Dataset):
        self.ds = ds
        self._guess: dict[int, np.ndarray] = {}
        if "t" in ds.columns:
            t = ds.columns["t"]
            # A step fixed by the data (not by the parameters), so the prediction is smooth in them.
            self._blocks = []
            for rate in ds.rates:
                rows = np.flatnonzero(ds.columns["rate"] == rate)
                ts = t[rows]
                gaps = np.diff(np.concatenate(([0.0], ts)))
                gaps = gaps[gaps > 0]
                steps = int(np.clip(math.ceil(4 * ts[-1] / gaps.min()), 400, 4000)) if gaps.size else 400
                self._blocks.append((rate, rows, ts, ts[-1] / steps))

    def __call__(self, visc: materials.Viscosity) -> dict[str, np.ndarray]:
        kind, cols = self.ds.type.name, self.ds.columns
        if kind == "saos":
            lin = rheometer.saos_linear(visc, cols["omega"])
            return {"G_storage": lin["G_storage"], "G_loss": lin["G_loss"]}
        if kind.startswith("steady"):
            flow = "shear" if kind == "steady-shear" else "extension"
            rates = cols["rate"]
            out = {c: np.empty(rates.size) for c in self.ds.type.measured}
            for i, rate in enumerate(rates):
                s = steady_stress(visc, flow, float(rate), self._guess.get(i))
                self._guess[i] = s
                n1 = s[0] - s[1]
                if flow == "shear":
                    out["eta"][i], out["psi1"][i] = s[3] / rate, n1 / rate**2
                else:
                    out["eta_e"][i] = n1 / rate
            return out
        flow = "shear" if kind == "startup-shear" else "extension"
        out = {c: np.empty(cols["t"].size) for c in self.ds.type.measured}
        for rate, rows, ts, dt in self._blocks:
            try:
                r = rheometer.startup(visc, flow, float(rate), float(ts[-1]), dt)
            except SimulationError as err:  # the model has no bounded solution here
                raise ModelFailure(str(err)) from None
            n1 = CubicSpline(r["t"], r["N1"])(ts)
            if flow == "shear":
                out["sigma_xy"][rows] = CubicSpline(r["t"], r["sxy"])(ts)
                out["N1"][rows] = n1
            else:
                out["sigma_e"][rows] = n1
        return out
