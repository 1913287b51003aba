"""Coverage of `rheompm fit`'s 95 % intervals: N replicates of SAOS + steady shear + steady extension data
(the rates of examples/rheology/, 2 % log-normal noise drawn anew for each replicate) of the XPP material of
examples/rheology/truth.json, each fitted with one start. Prints every fit, how many intervals hold the truth,
and the spread of (fit - truth) / (interval half-width / 1.97), which is 1 for well calibrated intervals.

    python3 scripts/fit_coverage.py N
"""
from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from rheompm.physics import materials, rheometer
from rheompm.fit import ParameterSpace, fit, read_dataset

TRUTH = dict(mu=4.9, fv=0.02, lambda_b=0.098, lambda_0s=0.03, alpha=0.3, q=8.0)


def main(replicates: int) -> None:
    warnings.simplefilter("ignore")
    visc = materials.viscosity("xpp", **TRUTH)
    omega, shear_rates, ext_rates = np.logspace(-1, 3, 17), np.logspace(-1, 3, 13), np.logspace(-1, 2.5, 11)
    saos = rheometer.saos_linear(visc, omega)
    shear = rheometer.steady_curve(visc, "shear", shear_rates, tol=1e-10)
    ext = rheometer.steady_curve(visc, "extension", ext_rates, tol=1e-10)
    work = Path(tempfile.mkdtemp())
    hits, z = {k: 0 for k in TRUTH}, {k: [] for k in TRUTH}
    for seed in range(replicates):
        rng = np.random.default_rng(seed)
        noisy = lambda y: y * np.exp(0.02 * rng.standard_normal(np.shape(y)))  # noqa: E731
        tables = {"saos.csv": ("omega,G_storage,G_loss", omega, noisy(saos["G_storage"]), noisy(saos["G_loss"])),
                  "shear.csv": ("rate,eta,psi1", shear_rates, noisy(shear["eta"]), noisy(shear["psi1"])),
                  "ext.csv": ("rate,eta_e", ext_rates, noisy(ext["eta_e"]))}
        for name, (header, *cols) in tables.items():
            np.savetxt(work / name, np.column_stack(cols), delimiter=",", header=header, comments="")
        res = fit([read_dataset(work / name) for name in tables], ParameterSpace("xpp", {}), starts=1)
        for k, true in TRUTH.items():
            lo, hi = res.intervals[k] or (np.nan, np.nan)
            hits[k] += bool(lo <= true <= hi)
            z[k].append((res.values[k] - true) / ((hi - lo) / 2 / 1.97))
        print(seed, {k: round(res.values[k], 4) for k in TRUTH}, flush=True)
    print("intervals holding the truth:", hits, f"of {replicates}")
    print("spread of the standardised error:", {k: round(float(np.nanstd(v)), 2) for k, v in z.items()})


if __name__ == "__main__":
    main(int(sys.argv[1]))
