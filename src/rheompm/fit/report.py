"""What `rheompm fit` writes: fit.json, material.toml (a [[materials]] block) and one plot per data file
(data and fitted model above, log residuals below)."""
from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np
import tomli_w

from ..io import atomic_path, atomic_write
from .model import FREE, PARAMETERS
from .solve import FitResult

#: fit.json's names of the interval methods (docs/rheometer.md, "Intervals and identifiability").
INTERVAL_NAMES = {"profile": "profile-likelihood", "wald": "wald"}

_UNITS = {"mu": "Pa s", "fv": "-", "lambda_b": "s", "lambda_0s": "s", "alpha": "-", "q": "-"}
_LABELS = {"sigma_xy": "sigma_xy [Pa]", "N1": "N1 [Pa]", "sigma_e": "sigma_e [Pa]", "eta": "eta [Pa s]",
           "psi1": "psi1 [Pa s^2]", "eta_e": "eta_E [Pa s]", "G_storage": "G' [Pa]", "G_loss": "G'' [Pa]"}


def fit_json(res: FitResult, files: list[str], datasets) -> dict:
    space = res.space
    used = [n for n in PARAMETERS if n in space.free or n in space.fixed]
    parameters = {n: (None if n in res.not_identifiable else res.values[n]) for n in used}
    names, corr = res.correlation
    visc = space.viscosity(res.theta)
    return {
        "model": space.model,
        "files": [{"path": f, "type": ds.type.name, "rows": int(len(ds.lines))} for f, ds in zip(files, datasets)],
        "parameters": parameters,
        "intervals": {n: (list(res.intervals[n]) if res.intervals.get(n) else None) for n in space.free},
        "confidence": 0.95,
        "interval_method": INTERVAL_NAMES[res.interval_method],
        "fixed": {n: space.fixed[n] for n in used if n in space.fixed},
        "not_identifiable": res.not_identifiable,
        "best_fit": {n: res.values[n] for n in space.free},
        "g0": visc.g0,
        "correlation": {"names": names, "matrix": np.asarray(corr).tolist()},
        "rms_log_residual": {f"{f}:{c}": v for (f, c), v in res.rms.items()},
        "excluded_values": {f"{f}:{c}": k for (f, c), k in res.excluded.items()},
        "degrees_of_freedom": res.dof,
        "cost": res.cost,
        "starts": res.starts,
        "units": {n: _UNITS[n] for n in used},
    }


def material_toml(res: FitResult, name: str, density: float, sound_speed: float, files: list[str]) -> str:
    space = res.space
    block = {"name": name, "model": space.model}
    for n in FREE[space.model]:  # newtonian and ucm imply their fv
        block[n] = float(res.values[n])
    block.update(density=float(density), sound_speed=float(sound_speed))
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [f"# Fitted by `rheompm fit --model {space.model}` to {', '.join(files)} ({when}).",
             f"# 95 % intervals ({INTERVAL_NAMES[res.interval_method]}, fit.json):"]
    for n in space.free:
        iv = res.intervals.get(n)
        lines.append(f"#   {n} = {res.values[n]:.6g} " + (f"[{iv[0]:.4g}, {iv[1]:.4g}]" if iv else "NOT IDENTIFIABLE"))
    for n, why in res.not_identifiable.items():
        lines.append(f"# {n} is not identifiable from these data ({why}); its value is the best fit of one start, "
                     "not a measurement: set it from other data.")
    for n in space.fixed:
        lines.append(f"#   {n} = {space.fixed[n]:g} (fixed)")
    lines.append("# density and sound_speed are not fitted: set them for the scene "
                 "(sound_speed ~10x the fastest flow speed, docs/scene-format.md).")
    return "\n".join(lines) + "\n\n" + tomli_w.dumps({"materials": [block]})


def write_outputs(out: Path, res: FitResult, datasets, files: list[str], name: str, density: float,
                  sound_speed: float) -> list[Path]:
    written = []
    path = out / "fit.json"
    atomic_write(path, json.dumps(fit_json(res, files, datasets), indent=2) + "\n")
    written.append(path)
    path = out / "material.toml"
    atomic_write(path, material_toml(res, name, density, sound_speed, files))
    written.append(path)
    for k, ds in enumerate(datasets):
        path = out / f"fit_{k}_{Path(ds.name).stem}.png"
        _plot(path, ds, res)
        written.append(path)
    return written


def _plot(path: Path, ds, res: FitResult) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pred = res.predictions[id(ds)]
    cols, kind = ds.columns, ds.type.name
    measured = ds.measured()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 5.6), dpi=100, sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1.3]})
    x_name = "t" if "t" in cols else ("omega" if kind == "saos" else "rate")
    x = cols[x_name]
    blocks = [(f"rate {r:g}/s", np.flatnonzero(cols["rate"] == r)) for r in ds.rates] if "t" in cols else \
        [("", np.arange(x.size))]
    k = 0
    for c in measured:
        for label, rows in blocks:
            colour = f"C{k % 10}"
            k += 1
            y, m = cols[c][rows], pred[c][rows]
            ok = np.isfinite(y) & (y > 0)
            text = _LABELS[c] + (f", {label}" if label else "")
            top.plot(x[rows][ok], y[ok], "o", ms=3, color=colour, label=f"{text} data")
            top.plot(x[rows][m > 0], m[m > 0], "-", lw=1.2, color=colour)  # log axis: no N1(0) = 0
            bottom.plot(x[rows][ok], np.log10(m[ok] / y[ok]), "o-", ms=3, lw=0.6, color=colour)
    if kind != "startup-shear" and kind != "startup-extension":
        top.set_xscale("log")
        bottom.set_xscale("log")
    top.set_yscale("log")
    top.set_ylabel("measured (points), fitted model (lines)")
    top.set_title(f"{ds.name}: {kind}, {res.space.model} fit", fontsize=10)
    top.legend(fontsize=7)
    bottom.axhline(0, color="k", lw=0.6)
    bottom.set_ylabel("log10(model / data)")
    bottom.set_xlabel({"t": "t [s]", "omega": "omega [rad/s]", "rate": "rate [1/s]"}[x_name])
    for ax in (top, bottom):
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
