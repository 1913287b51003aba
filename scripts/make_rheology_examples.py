"""Writes examples/rheology/: synthetic rheometer data of a known XPP material with 2 % log-normal noise,
one CSV per test type `rheompm fit` reads (docs/rheometer.md, "Fitting"), and truth.json with the
parameters they come from. Deterministic (fixed seed).

    python3 scripts/make_rheology_examples.py
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rheompm.physics import materials, rheometer

OUT = Path(__file__).resolve().parents[1] / "examples" / "rheology"
#: A light viscoelastic liquid like scenes/cube_impact_3.toml (mu = 4.9 Pa s, lambda_b = 0.098 s).
TRUTH = dict(mu=4.9, fv=0.02, lambda_b=0.098, lambda_0s=0.03, alpha=0.3, q=8.0)
NOISE = 0.02


def main() -> None:
    rng = np.random.default_rng(2021)
    noisy = lambda y: np.asarray(y) * np.exp(NOISE * rng.standard_normal(np.shape(y)))  # noqa: E731
    visc = materials.viscosity("xpp", **TRUTH)
    OUT.mkdir(parents=True, exist_ok=True)
    note = (f"# Synthetic data: XPP {', '.join(f'{k} = {v:g}' for k, v in TRUTH.items())}, {NOISE:.0%} log-normal "
            "noise (scripts/make_rheology_examples.py). SI units.\n")

    def write(name, header, *columns):
        table = np.column_stack(columns)
        body = "\n".join(",".join(f"{x:.6g}" for x in row) for row in table)
        (OUT / name).write_text(note + header + "\n" + body + "\n")

    omega = np.logspace(-1, 3, 17)
    s = rheometer.saos(visc, omega, gamma0=1e-3)
    write("saos.csv", "omega,G_storage,G_loss", omega, noisy(s["G_storage"]), noisy(s["G_loss"]))
    rates = np.logspace(-1, 3, 13)
    sh = rheometer.steady_curve(visc, "shear", rates, tol=1e-10)
    write("steady_shear.csv", "rate,eta,psi1", rates, noisy(sh["eta"]), noisy(sh["psi1"]))
    rates = np.logspace(-1, 2.5, 11)
    ex = rheometer.steady_curve(visc, "extension", rates, tol=1e-10)
    write("steady_extension.csv", "rate,eta_e", rates, noisy(ex["eta_e"]))
    rows = []
    for rate in (10.0, 100.0):
        r = rheometer.startup(visc, "shear", rate, 0.5, 1e-4)
        k = np.arange(0, r["t"].size, 200)
        rows.append(np.column_stack([r["t"][k], np.full(k.size, rate), noisy(r["sxy"][k]), noisy(r["N1"][k])]))
    write("startup_shear.csv", "t,rate,sigma_xy,N1", *np.vstack(rows).T)
    rows = []
    for rate in (3.0, 20.0):
        r = rheometer.startup(visc, "extension", rate, 0.5, 1e-4)
        k = np.arange(0, r["t"].size, 200)
        rows.append(np.column_stack([r["t"][k], np.full(k.size, rate), noisy(r["N1"][k])]))
    write("startup_extension.csv", "t,rate,sigma_e", *np.vstack(rows).T)
    (OUT / "truth.json").write_text(json.dumps({"model": "xpp", **TRUTH, "noise": NOISE}, indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
