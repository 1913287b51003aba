"""Weighted least squares on log quantities, confidence intervals and identifiability.

Residuals: log(model) - log(data) for every measured value > 0, weighted by 1/sqrt(n) where n is the
number of values of that quantity in that file, so each measured quantity counts equally whatever its
sampling. The covariance of the fitted theta is the sandwich (J^T J)^-1 J^T diag(w^2 s_g^2) J (J^T J)^-1
with each quantity's own noise variance s_g^2 estimated from its residuals (docs/rheometer.md, "Fitting").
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


def fit(datasets: list[Dataset], space: ParameterSpace, starts: int = 6, seed: int = 0) -> FitResult:
    obj = Objective(space, datasets)
    lo, hi = space.bounds()
    best, tried = None, []
    for x0 in _starts(space, initial_guess(space, datasets), starts, seed):
        res = optimize.least_squares(obj, x0, bounds=(lo, hi), method="trf", x_scale="jac", diff_step=1e-7,
                                     max_nfev=100 * (len(x0) + 1))
        tried.append({"start": space.values(x0), "end": space.values(res.x), "cost": float(res.cost)})
        if best is None or res.cost < best.cost:
            best = res
    theta, J = best.x, best.jac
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
        cov = _covariance(J[:, keep], raw, obj, len(keep))
        half = stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(cov), 0))
        for j, i in enumerate(keep):
            name, t = names[i], theta[i]
            if name in LOG:
                if half[j] > math.log(WIDE_FACTOR):
                    not_id[name] = (f"its 95 % interval [{math.exp(t - half[j]):.3g}, {math.exp(t + half[j]):.3g}] "
                                    f"spans more than a factor {WIDE_FACTOR:g} either way")
                intervals[name] = (max(RANGE[name][0], math.exp(t - half[j])), math.exp(t + half[j]))
            else:
                a, b = RANGE[name]
                if half[j] > WIDE_LINEAR * (b - a):
                    not_id[name] = (f"its 95 % interval {t:.3g} +- {half[j]:.3g} covers most of the admissible "
                                    f"range [{a:g}, {b:g}]")
                intervals[name] = (max(a, float(t - half[j])), min(b, float(t + half[j])))
        sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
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
                     obj.groups, pred, rms, obj.excluded, tried, dof)


def _covariance(J: np.ndarray, raw: np.ndarray, obj: Objective, n: int) -> np.ndarray:
    """Sandwich covariance with each quantity's noise variance from its own residuals."""
    w = obj.weights()
    var = np.empty_like(raw)
    start, m = 0, obj.m
    for g in obj.groups:
        r = raw[start:start + g.rows.size]
        # Each group's share of the n degrees of freedom the fit used.
        var[start:start + g.rows.size] = np.sum(r**2) / max(g.rows.size * (1 - n / m), 1e-12)
        start += g.rows.size
    a_inv = np.linalg.pinv(J.T @ J)
    return a_inv @ (J.T * (w**2 * var)) @ J @ a_inv
