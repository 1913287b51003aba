"""Study `rheology`: what each Table 4 material does in the virtual rheometer (docs/rheometer.md): steady
shear viscosity eta and first normal-stress coefficient psi1 vs shear rate, and start-up shear at
Weissenberg number lambda_b * rate = 10. Table 4's alpha = 100 rows have no steady state (the conformation
tensor loses positive definiteness, docs/derivations.md); they are shown as used in scenes/, alpha = 1.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..physics import materials, rheometer

USES_SCHEMES = False
DEFAULT_SCHEMES = ()
# Table 4 rows with distinct viscosity parameters (ball-impact = cube-impact-4; the Newtonian rows differ
# only in mu, so two of them stand for all).
PRESETS = ("cube-impact-1", "coiling-1", "cube-impact-2", "cube-impact-3", "cube-impact-4", "bunny-impact",
           "coiling-2", "coiling-3", "buckling-2", "hourglass-2", "3d-printing")
FULL = {"rates_per_decade": 5, "startup_points": 400}
QUICK = {"rates_per_decade": 1, "startup_points": 100}
STARTUP_WI = 10.0


def material(preset: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the alpha = 100 warning: replaced just below, and said in the docs
        visc = materials.viscosity(preset)
    if visc.alpha is not None and visc.alpha > 1.0:
        return visc.replace(alpha=1.0), f"{preset} (alpha = 1)"
    return visc, preset


def behaviour(eta: np.ndarray, psi1: np.ndarray) -> str:
    """Shear thinning/thickening from the steady viscosity at the ends of the rate range (10 % margin),
    non-monotone if it both falls and rises by more than that between neighbouring extremes."""
    ok = np.isfinite(eta)
    e = eta[ok]
    rel = e / e[0]
    falls, rises = rel.min() < 0.9, (e / np.minimum.accumulate(e)).max() > 1.1
    kind = "non-monotone" if falls and rises else "shear thinning" if falls else \
        "shear thickening" if rel.max() > 1.1 else "constant viscosity"
    return kind + (", positive N1" if np.nanmax(psi1) > 0 else ", no normal stress")


def run(out, quick: bool, schemes: list[str]) -> dict:
    cfg = QUICK if quick else FULL
    steady_rows, startup_rows, results, curves = [], [], {}, {}
    for preset in PRESETS:
        visc, label = material(preset)
        lam = visc.relaxation_time or 1.0
        # Six decades around the relaxation rate 1/lambda_b (Newtonian: around 1/s).
        rates = np.logspace(-3, 3, 6 * cfg["rates_per_decade"] + 1) / lam
        steady = rheometer.steady_curve(visc, "shear", rates=rates)
        rate = STARTUP_WI / lam
        start = rheometer.startup(visc, "shear", rate=rate, t_end=5.0 * lam, dt=5.0 * lam / cfg["startup_points"])
        curves[label] = (lam, steady, start)
        steady_rows += [(label, r, e, p1, p2) for r, e, p1, p2 in
                        zip(steady["rate"], steady["eta"], steady["psi1"], steady["psi2"])]
        startup_rows += [(label, rate, t, e, n1) for t, e, n1 in zip(start["t"], start["eta_plus"], start["N1"])]
        results[label] = {
            "mu_Pa_s": visc.mu, "fv": visc.fv, "lambda_b_s": visc.lambda_b, "alpha": visc.alpha,
            "behaviour": behaviour(steady["eta"], steady["psi1"]),
            "eta_low_rate_over_mu": float(steady["eta"][0] / visc.mu),
            "eta_min_over_mu": float(np.nanmin(steady["eta"]) / visc.mu),
            "eta_max_over_mu": float(np.nanmax(steady["eta"]) / visc.mu),
            "eta_high_rate_over_mu": float(steady["eta"][-1] / visc.mu),
            "psi1_low_rate_Pa_s2": float(steady["psi1"][0]),
            "unconverged_rates": int(np.sum(~steady["converged"])),
            "startup_overshoot": float(start["eta_plus"].max() / start["eta_plus"][-1]),
        }
    out.write_csv("rheology_steady.csv", ["material", "rate_1_per_s", "eta_Pa_s", "psi1_Pa_s2", "psi2_Pa_s2"],
                  steady_rows)
    out.write_csv("rheology_startup.csv", ["material", "rate_1_per_s", "t_s", "eta_plus_Pa_s", "N1_Pa"], startup_rows)
    with out.figure("rheology.png", ncols=3, width=5.0, height=4.5) as (fig, axes):
        import matplotlib

        # Rows with the same dimensionless parameters coincide; alternating dashes keep both visible.
        colours = matplotlib.colormaps["tab20"].colors[::2] + matplotlib.colormaps["tab20"].colors[1::2]
        for i, (label, (lam, steady, start)) in enumerate(curves.items()):
            mu = results[label]["mu_Pa_s"]
            style = {"color": colours[i], "ls": "-" if i % 2 == 0 else "--"}
            axes[0].loglog(steady["rate"] * lam, steady["eta"] / mu, marker=".", label=label, **style)
            axes[1].loglog(steady["rate"] * lam, steady["psi1"] / (mu * lam), marker=".", **style)
            axes[2].plot(start["t"] / lam, start["eta_plus"] / mu, **style)
        axes[0].set(xlabel="Weissenberg number lambda_b * shear rate (-)", ylabel="steady viscosity eta / mu (-)",
                    title="steady shear (Newtonian: lambda_b = 1 s)")
        axes[1].set(xlabel="Weissenberg number lambda_b * shear rate (-)",
                    ylabel="first normal-stress coefficient psi1 / (mu lambda_b) (-)", title="normal stresses")
        axes[2].set(xlabel="time t / lambda_b (-)", ylabel="start-up viscosity eta+ / mu (-)",
                    title=f"start-up shear at lambda_b * rate = {STARTUP_WI:g}")
        for ax in axes:
            ax.grid(alpha=0.3, which="both")
        axes[0].legend(fontsize=6)
    return {"startup_weissenberg": STARTUP_WI, "materials": results}
