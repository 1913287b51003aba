"""Coverage of `rheompm fit`'s 95 % intervals, profile likelihood against the linearised (Wald) ones: N
replicates of synthetic data of the XPP material of examples/rheology/truth.json (2 % log-normal noise drawn anew
for each replicate), each fitted with one start and both interval methods. Data: the example's SAOS + steady shear
+ steady extension rates, all six parameters free; with --startup the example's start-up shear and extension too;
with --small only 4 shear rates (eta, psi1) and 4 extension rates, mu, fv, lambda_b fixed at the truth (the case
of tests/test_fit.py, where the model is far from linear in alpha and q). Prints every replicate's fit and the
parameters whose interval missed the truth, then how many intervals hold the truth (docs/rheometer.md).

    python3 scripts/fit_coverage.py N [--startup | --small] [--first SEED]
"""
from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from rheompm.physics import materials, rheometer
from rheompm.fit import ParameterSpace, fit, read_dataset

TRUTH = dict(mu=4.9, fv=0.02, lambda_b=0.098, lambda_0s=0.03, alpha=0.3, q=8.0)
METHODS = ("wald", "profile")


def clean_data(visc, startup: bool, small: bool = False) -> dict:
    """Noise-free tables: file name -> (header, condition columns, measured columns)."""
    if small:
        shear_rates, ext_rates = np.logspace(0, 3, 4), np.logspace(0, 2.5, 4)
        shear = rheometer.steady_curve(visc, "shear", shear_rates, tol=1e-10)
        ext = rheometer.steady_curve(visc, "extension", ext_rates, tol=1e-10)
        return {"shear.csv": ("rate,eta,psi1", [shear_rates], [shear["eta"], shear["psi1"]]),
                "ext.csv": ("rate,eta_e", [ext_rates], [ext["eta_e"]])}
    omega, shear_rates, ext_rates = np.logspace(-1, 3, 17), np.logspace(-1, 3, 13), np.logspace(-1, 2.5, 11)
    saos = rheometer.saos_linear(visc, omega)
    shear = rheometer.steady_curve(visc, "shear", shear_rates, tol=1e-10)
    ext = rheometer.steady_curve(visc, "extension", ext_rates, tol=1e-10)
    tables = {"saos.csv": ("omega,G_storage,G_loss", [omega], [saos["G_storage"], saos["G_loss"]]),
              "shear.csv": ("rate,eta,psi1", [shear_rates], [shear["eta"], shear["psi1"]]),
              "ext.csv": ("rate,eta_e", [ext_rates], [ext["eta_e"]])}
    if startup:  # as scripts/make_rheology_examples.py
        for name, flow, rates in (("startup_shear.csv", "shear", (10.0, 100.0)),
                                  ("startup_ext.csv", "extension", (3.0, 20.0))):
            blocks = []
            for rate in rates:
                r = rheometer.startup(visc, flow, rate, 0.5, 1e-4)
                k = np.arange(0, r["t"].size, 200)
                blocks.append([r["t"][k], np.full(k.size, rate)] + ([r["sxy"][k], r["N1"][k]] if flow == "shear"
                                                                      else [r["N1"][k]]))
            cols = [np.concatenate(c) for c in zip(*blocks)]
            tables[name] = ("t,rate,sigma_xy,N1" if flow == "shear" else "t,rate,sigma_e", cols[:2], cols[2:])
    return tables


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("replicates", type=int)
    ap.add_argument("--startup", action="store_true", help="add the example's start-up shear and extension data")
    ap.add_argument("--small", action="store_true", help="12 steady values, mu, fv, lambda_b fixed")
    ap.add_argument("--first", type=int, default=0, help="seed of the first replicate")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    if args.startup and args.small:
        ap.error("--startup and --small exclude each other")
    tables = clean_data(materials.viscosity("xpp", **TRUTH), args.startup, args.small)
    space = ParameterSpace("xpp", {n: TRUTH[n] for n in ("mu", "fv", "lambda_b")} if args.small else {})
    free = {k: TRUTH[k] for k in space.free}
    work = Path(tempfile.mkdtemp())
    hits = {m: {k: 0 for k in free} for m in METHODS}
    seconds = {m: 0.0 for m in METHODS}
    for seed in range(args.first, args.first + args.replicates):
        rng = np.random.default_rng(seed)
        for name, (header, conditions, measured) in tables.items():
            noisy = [y * np.exp(0.02 * rng.standard_normal(np.shape(y))) for y in measured]
            np.savetxt(work / name, np.column_stack(conditions + noisy), delimiter=",", header=header, comments="")
        datasets = [read_dataset(work / name) for name in tables]
        line = [str(seed)]
        for method in METHODS:
            t0 = time.perf_counter()
            res = fit(datasets, space, starts=1, interval_method=method)
            seconds[method] += time.perf_counter() - t0
            missed = []
            for k, true in free.items():
                lo, hi = res.intervals[k] or (np.nan, np.nan)
                hits[method][k] += bool(lo <= true <= hi)
                if not lo <= true <= hi:
                    missed.append(f"{k} [{lo:.4g}, {hi:.4g}]")
            line.append(f"{method} misses: {', '.join(missed) or '-'}")
        print(" | ".join(line), "| fit:", {k: round(res.values[k], 4) for k in free}, flush=True)
    n = args.replicates
    data = "small" if args.small else "with start-up" if args.startup else "SAOS + steady"
    print(f"\nintervals holding the truth, of {n} replicates (seeds {args.first}-{args.first + n - 1}, {data}):")
    print("| method | " + " | ".join(f"`{k}`" for k in free) + " | seconds per fit |")
    print("|---|" + "---|" * (len(free) + 1))
    for m in METHODS:
        print(f"| {m} | " + " | ".join(str(hits[m][k]) for k in free) + f" | {seconds[m] / n:.1f} |")


if __name__ == "__main__":
    main()
