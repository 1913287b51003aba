"""Weighted least squares on log quantities, confidence intervals and identifiability.

Residuals: log(model) - log(data) for every measured value > 0, weighted by 1/sqrt(n) where n is the
number of values of that quantity in that file, so each measured quantity counts equally whatever its
sampling. The covariance of the fitted theta is the sandwich (J^T J)^-1 J^T diag(w^2 s_g^2) J (J^T J)^-1
with each quantity's own noise variance s_g^2 estimated from its residuals. The 95 % intervals are
profile-likelihood intervals scaled by it (Profile), or optionally the linearised (Wald) ones
(docs/rheometer.md, "Intervals and identifiability").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from .data import Dataset
from .model import LOG, RANGE, ModelFailure, ParameterSpace, Predictor

#: Singular values of the weighted Jacobian below this fraction of the largest make a direction
#: undetermined; a parameter taking part in it (|component| > 0.1) is not identifiable.
RCOND = 1e-6
#: A 95 % interval wider than this factor either way (log parameters), or wider than half the admissible
#: range (fv, alpha), says the data do not determine the parameter.
WIDE_FACTOR = 10.0
WIDE_LINEAR = 0.5
_FAILED = 1e3  # residual of each value where the model has no prediction
INTERVAL_METHODS = ("profile", "wald")


@dataclass
class Group:
    ds: Dataset
    column: str
    rows: np.ndarray  # rows used (value > 0)
    log_data: np.ndarray
    weight: float


@dataclass
class FitResult:
    space: ParameterSpace
    theta: np.ndarray
    values: dict[str, float]  # every parameter of the model at the best fit (fixed ones included)
    intervals: dict[str, tuple[float, float] | None]
    not_identifiable: dict[str, str]
    correlation: tuple[list[str], np.ndarray]
    cost: float
    groups: list[Group]
    predictions: dict[int, dict[str, np.ndarray]]  # id(dataset) -> column -> model values at every row
    rms: dict[tuple[str, str], float]  # (file, column) -> rms of log residuals
    excluded: dict[tuple[str, str], int]  # (file, column) -> values <= 0 left out of the log fit
    starts: list[dict] = field(default_factory=list)
    dof: int = 0
    interval_method: str = "profile"


def groups_of(datasets: list[Dataset]) -> tuple[list[Group], dict]:
    groups, excluded = [], {}
    for ds in datasets:
        for c in ds.measured():
            y = ds.columns[c]
            ok = np.isfinite(y) & (y > 0)
            left = int(np.sum(np.isfinite(y) & (y <= 0)))
            if left:
                excluded[(ds.name, c)] = left
            rows = np.flatnonzero(ok)
            if rows.size:
                groups.append(Group(ds, c, rows, np.log(y[rows]), 1.0 / math.sqrt(rows.size)))
    return groups, excluded


class Objective:
    def __init__(self, space: ParameterSpace, datasets: list[Dataset]):
        self.space = space
        self.groups, self.excluded = groups_of(datasets)
        self.predictors = {id(ds): Predictor(ds) for ds in datasets}
        self.m = sum(g.rows.size for g in self.groups)

    def predict(self, theta) -> dict[int, dict[str, np.ndarray]]:
        visc = self.space.viscosity(theta)
        return {k: p(visc) for k, p in self.predictors.items()}

    def raw(self, theta) -> np.ndarray:
        """Unweighted log residuals, group after group."""
        try:
            pred = self.predict(theta)
        except (ModelFailure, ValueError, OverflowError):
            return np.full(self.m, _FAILED)
        parts = []
        for g in self.groups:
            y = pred[id(g.ds)][g.column][g.rows]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.log(np.maximum(y, 1e-6 * np.exp(g.log_data))) - g.log_data
            parts.append(np.where(np.isfinite(r), r, _FAILED))
        return np.concatenate(parts)

    def weights(self) -> np.ndarray:
        return np.concatenate([np.full(g.rows.size, g.weight) for g in self.groups])

    def __call__(self, theta) -> np.ndarray:
        return self.weights() * self.raw(theta)


def initial_guess(space: ParameterSpace, datasets: list[Dataset]) -> dict[str, float]:
    """Rough values from the data: the low-rate viscosity and a relaxation time."""
    mu, lam = [], []
    for ds in datasets:
        c, kind = ds.columns, ds.type.name
        if kind == "steady-shear":
            i = int(np.argmin(c["rate"]))
            mu.append(c["eta"][i])
            if "psi1" in c and np.isfinite(c["psi1"][i]) and c["psi1"][i] > 0:
                lam.append(c["psi1"][i] / (2 * c["eta"][i]))
            else:
                lam.append(1.0 / np.median(c["rate"]))
        elif kind == "steady-extension":
            mu.append(c["eta_e"][int(np.argmin(c["rate"]))] / 3)
            lam.append(1.0 / np.median(c["rate"]))
        elif kind == "saos":
            i = int(np.argmin(c["omega"]))
            mu.append(c["G_loss"][i] / c["omega"][i])
            cross = np.flatnonzero(c["G_storage"] >= c["G_loss"])
            lam.append(1.0 / c["omega"][cross[0]] if cross.size else 1.0 / c["omega"].max())
        else:
            y = c["sigma_xy"] if kind == "startup-shear" else c["sigma_e"] / 3
            last = np.flatnonzero(c["t"] == c["t"].max())[0]
            mu.append(y[last] / c["rate"][last])
            lam.append(c["t"].max() / 5)
    guess = {"mu": float(np.exp(np.mean(np.log(mu)))), "lambda_b": float(np.exp(np.mean(np.log(lam)))),
             "fv": 0.1, "alpha": 0.3, "q": 4.0}
    guess["lambda_0s"] = 0.3 * guess["lambda_b"]
    return {**guess, **space.fixed}


def _starts(space: ParameterSpace, guess: dict[str, float], count: int, seed: int) -> list[np.ndarray]:
    """The data's guess, then points spread around it: log parameters within a decade either way,
    fv in [0.01, 0.5], alpha in [0.05, 0.9], q in [1, 20]."""
    rng = np.random.default_rng(seed)
    out = [space.to_theta(guess)]
    for _ in range(count - 1):
        v = dict(guess)
        for n in space.free:
            if n == "fv":
                v[n] = rng.uniform(0.01, 0.5)
            elif n == "alpha":
                v[n] = rng.uniform(0.05, 0.9)
            elif n == "q":
                v[n] = 10 ** rng.uniform(0, math.log10(20))
            else:
                v[n] = guess[n] * 10 ** rng.uniform(-1, 1)
        out.append(space.to_theta(v))
    lo, hi = space.bounds()
    return [np.clip(x, lo, hi) for x in out]


def fit(datasets: list[Dataset], space: ParameterSpace, starts: int = 6, seed: int = 0,
        interval_method: str = "profile") -> FitResult:
    """Best fit over ``starts`` starting points; 95 % intervals by ``interval_method``: "profile"
    (profile likelihood, the default) or "wald" (linearised at the optimum: quicker, too narrow where the
    model is far from linear in a parameter, docs/rheometer.md)."""
    if interval_method not in INTERVAL_METHODS:
        raise ValueError(f"interval_method must be one of {INTERVAL_METHODS}, got {interval_method!r}")
    obj = Objective(space, datasets)
    lo, hi = space.bounds()
    best, tried = None, []
    for x0 in _starts(space, initial_guess(space, datasets), starts, seed):
        res = optimize.least_squares(obj, x0, bounds=(lo, hi), method="trf", x_scale="jac", diff_step=1e-7,
                                     max_nfev=100 * (len(x0) + 1))
        tried.append({"start": space.values(x0), "end": space.values(res.x), "cost": float(res.cost)})
        if best is None or res.cost < best.cost:
            best = res
    theta = best.x
    J = _jacobian(obj, theta, lo, hi)
    raw = obj.raw(theta)
    n, m = len(theta), obj.m
    names = list(space.free)
    not_id: dict[str, str] = {}
    if m <= n:
        for name in names:
            not_id[name] = (f"{m} measured values for {n} free parameters: the data cannot determine them "
                            "(add rates, frequencies or test types, or --fix some parameters)")
    else:
        _, sv, vt = np.linalg.svd(J, full_matrices=False)
        column = np.linalg.norm(J, axis=0)
        for k in np.flatnonzero(sv < RCOND * sv.max()):
            part = np.flatnonzero(np.abs(vt[k]) > 0.1)
            for i in part:
                if column[i] < RCOND * sv.max():
                    why = "these data do not depend on it"
                else:
                    others = ", ".join(names[j] for j in part if j != i)
                    why = f"these data determine only a combination of it with {others}"
                not_id.setdefault(names[i], f"{why} (near-singular J^T J: singular value "
                                            f"{abs(sv[k]) / sv.max():.1e} of the largest)")
    keep = [i for i, name in enumerate(names) if name not in not_id]
    intervals: dict[str, tuple[float, float] | None] = {name: None for name in names}
    corr = np.zeros((0, 0))
    dof = m - len(keep)
    if keep and dof > 0:
        Jk = J[:, keep]
        a_inv = np.linalg.pinv(Jk.T @ Jk)
        cov = _covariance(Jk, a_inv, raw, obj)
        sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        tcrit = stats.t.ppf(0.975, dof)
        profile = Profile(obj, theta, keep, a_inv, cov, 2 * float(best.cost)) if interval_method == "profile" \
            else None
        for j, i in enumerate(keep):
            name = names[i]
            if profile is None:
                ends, why = _wald(name, theta[i], tcrit * sd[j])
            else:
                ends, why = profile.interval(j, tcrit)
            if why:
                not_id[name] = why
            else:
                ends = [math.exp(e) if name in LOG else e for e in ends]
                intervals[name] = (max(RANGE[name][0], ends[0]), min(RANGE[name][1], ends[1]))
        corr = cov / np.outer(sd, sd)
    for name in not_id:
        intervals[name] = None
    corr_names = [names[i] for i in keep]
    pred = obj.predict(theta)
    rms, start = {}, 0
    for g in obj.groups:
        r = raw[start:start + g.rows.size]
        rms[(g.ds.name, g.column)] = float(np.sqrt(np.mean(r**2)))
        start += g.rows.size
    return FitResult(space, theta, space.values(theta), intervals, not_id, (corr_names, corr), float(best.cost),
                     obj.groups, pred, rms, obj.excluded, tried, dof, interval_method)


def _jacobian(obj: Objective, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Forward differences of the weighted residuals at theta, each step pointing into the admissible box.
    Not least_squares' own ``jac``: scipy >= 1.17 returns zero columns for parameters on an active bound,
    which would read as "these data do not depend on it" for a parameter the fit merely pushed to a bound."""
    r0 = obj(theta)
    J = np.empty((r0.size, theta.size))
    for i in range(theta.size):
        h = 1e-7 * max(1.0, abs(theta[i]))
        if theta[i] + h > hi[i]:
            h = -h
        x = theta.copy()
        x[i] += h
        J[:, i] = (obj(x) - r0) / h
    return J


def _wald(name: str, t: float, half: float):
    """theta +- half (the linearised interval); not identifiable when wider than WIDE_FACTOR / WIDE_LINEAR."""
    if name in LOG and half > math.log(WIDE_FACTOR):
        return None, (f"its 95 % interval [{math.exp(t - half):.3g}, {math.exp(t + half):.3g}] spans more than "
                      f"a factor {WIDE_FACTOR:g} either way")
    if name not in LOG:
        a, b = RANGE[name]
        if half > WIDE_LINEAR * (b - a):
            return None, (f"its 95 % interval {t:.3g} +- {half:.3g} covers most of the admissible range "
                          f"[{a:g}, {b:g}]")
    return (t - half, t + half), None


class Profile:
    """Profile-likelihood intervals in theta. The profile S(psi) of one kept parameter is the weighted SSR
    minimised over the other kept ones with it held at psi (parameters found not identifiable stay at the
    best fit). Its signed root tau(psi) = sign(psi - psi_hat) sqrt((S(psi) - S_hat) / s_j^2) reaches
    +-t(0.975, m - n) at the interval's ends. s_j^2 = V_jj / (J^T J)^-1_jj, with V the sandwich covariance:
    for a model linear in theta tau is then (psi - psi_hat) / sd_j, the Wald statistic, so the profile keeps
    the sandwich's per-quantity noise levels and adds the model's nonlinearity; with one noise level and
    equal weights s_j^2 is the residual variance S_hat / (m - n) (the F-based profile interval)."""

    MAX_EVALS = 10
    TAU_TOL = 0.01  # relative: an end within about 1 % of the half-width

    def __init__(self, obj: Objective, theta: np.ndarray, keep: list[int], a_inv: np.ndarray, cov: np.ndarray,
                 ssr: float):
        self.obj, self.theta, self.keep = obj, theta, keep
        self.a_inv, self.cov, self.ssr = a_inv, cov, ssr
        self.lo, self.hi = obj.space.bounds()

    def interval(self, j: int, tcrit: float):
        """(low, high) in theta of keep[j], or (None, why) where the profile does not close."""
        ends = []
        for d in (-1, 1):
            end, why = self._side(j, d, tcrit)
            if why:
                return None, why
            ends.append(end)
        return tuple(ends), None

    def _side(self, j: int, d: int, tcrit: float):
        """The end on side d (-1 low, +1 high): the root of tau = d tcrit by secant steps from the Wald end,
        searched as far as the identifiability limit (WIDE_FACTOR, WIDE_LINEAR) or the admissible bound if that
        comes first; a profile still below the level at the bound ends the interval there."""
        i = self.keep[j]
        name, psi_hat = self.obj.space.free[i], self.theta[i]
        others = [k for k in range(len(self.keep)) if k != j]
        # The others' linear response to psi: exact for a linear model, a warm start otherwise.
        trace = self.a_inv[others, j] / self.a_inv[j, j]
        scale = self.cov[j, j] / self.a_inv[j, j]
        reach = math.log(WIDE_FACTOR) if name in LOG else WIDE_LINEAR * (RANGE[name][1] - RANGE[name][0])
        bound = self.lo[i] if d < 0 else self.hi[i]
        at_bound = d * (bound - psi_hat) <= reach
        limit = bound if at_bound else psi_hat + d * reach
        if d * (limit - psi_hat) <= 0:  # the best fit is on the bound
            return float(limit), None
        below = prev = (psi_hat, 0.0, self.theta[[self.keep[k] for k in others]])
        above = None
        wald = tcrit * math.sqrt(self.cov[j, j])
        psi = psi_hat + d * wald if wald < abs(limit - psi_hat) else limit
        for _ in range(self.MAX_EVALS):
            base = below if above is None or abs(psi - below[0]) <= abs(psi - above[0]) else above
            ssr, x = self._minimise(j, others, psi, base[2] + trace * (psi - base[0]))
            tau = math.sqrt(max(ssr - self.ssr, 0.0) / scale)
            if abs(tau - tcrit) <= self.TAU_TOL * tcrit:
                return float(psi), None
            if tau > tcrit:
                above = (psi, tau, x)
            else:
                below, prev = (psi, tau, x), below
            if above is not None:  # bracketed: interpolate
                psi = below[0] + (above[0] - below[0]) * (tcrit - below[1]) / (above[1] - below[1])
                continue
            if below[0] == limit:
                break
            slope = (below[1] - prev[1]) / abs(below[0] - prev[0])
            far = abs(below[0] - psi_hat)
            step = (tcrit - below[1]) / slope if slope > 0 else 2 * far
            psi = below[0] + d * min(step, 2 * far)
            psi = min(psi, limit) if d > 0 else max(psi, limit)
        if above is not None:
            return float(psi), None
        if at_bound and below[0] == limit:
            return float(limit), None
        value = math.exp(psi_hat) if name in LOG else psi_hat
        side = "below" if d < 0 else "above"
        if name in LOG:
            return None, (f"its profile likelihood does not reach the 95 % level within a factor {WIDE_FACTOR:g} "
                          f"{side} the best fit {value:.3g}")
        a, b = RANGE[name]
        return None, (f"its profile likelihood does not reach the 95 % level within {reach:g} {side} the best fit "
                      f"{value:.3g} (half the admissible range [{a:g}, {b:g}])")

    def _minimise(self, j: int, others: list[int], psi: float, start: np.ndarray):
        """S(psi) and the others' values there (indices into keep)."""
        theta = self.theta.copy()
        theta[self.keep[j]] = psi
        idx = [self.keep[k] for k in others]
        if not idx:
            return float(np.sum(self.obj(theta) ** 2)), start

        def residuals(x):
            theta[idx] = x
            return self.obj(theta)

        lo, hi = self.lo[idx], self.hi[idx]
        # S needs only a small fraction of the level's rise t^2 s_psi^2 (a few % of S): ftol 1e-6 is ample.
        res = optimize.least_squares(residuals, np.clip(start, lo, hi), bounds=(lo, hi), method="trf",
                                     x_scale="jac", diff_step=1e-7, ftol=1e-6, xtol=1e-6,
                                     max_nfev=50 * (len(idx) + 1))
        return 2 * float(res.cost), res.x


def _covariance(J: np.ndarray, a_inv: np.ndarray, raw: np.ndarray, obj: Objective) -> np.ndarray:
    """Sandwich covariance with each quantity's noise variance from its own residuals."""
    w = obj.weights()
    var = np.empty_like(raw)
    start, m, n = 0, obj.m, J.shape[1]
    for g in obj.groups:
        r = raw[start:start + g.rows.size]
        # Each group's share of the n degrees of freedom the fit used.
        var[start:start + g.rows.size] = np.sum(r**2) / max(g.rows.size * (1 - n / m), 1e-12)
        start += g.rows.size
    return a_inv @ (J.T * (w**2 * var)) @ J @ a_inv
