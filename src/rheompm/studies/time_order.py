"""Study `time-order` (paper Fig. 11): L2 error of particle displacement and velocity vs dt at a fixed
grid, against a reference run at a much smaller dt, for the first-order baseline (symplectic Euler MPM)
and the schemes asked for (explicit GS4 by default).

The problem is a liquid ball in zero gravity with a smooth velocity field, far from every wall, rather
than the paper's falling droplet: wall contact switches boundary conditions on and off at dt-dependent
times, which caps any scheme at first order and would measure the contact treatment, not the integrator.
"""
from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ..physics.model import IMPLICIT_SCHEMES

USES_SCHEMES = True
DEFAULT_SCHEMES = ("explicit-gs4",)
BASELINE = "symplectic-euler"
T_END = 0.08
# T/4 = 0.02 s is above the stable step (0.019 s): the explicit schemes are conditionally stable.
FULL = {"steps": (8, 16, 32, 64, 128), "reference_steps": 2048}
QUICK = {"steps": (8, 16, 32), "reference_steps": 512}


NEWTONIAN = {"name": "blob", "model": "newtonian", "mu": 2.0, "density": 1000.0, "sound_speed": 2.0}
# The implicit schemes also run two variants (results["SCHEME/VARIANT"]): an XPP liquid whose polymer
# stress relaxes within the run (lambda_b = T / 4) and whose flow differs from the Newtonian one by a few %
# (tests/test_implicit.py), and GS4 parameters with rho_inf != rho_inf_s (second order must not depend on
# the pair; backward Euler has no such parameters, so it runs only the XPP variant).
XPP = {"mu": 30.0, "model": "xpp", "fv": 0.3, "lambda_b": 0.02, "lambda_0s": 0.01, "alpha": 0.1, "q": 2.0}
VARIANTS = {"xpp": {"material": XPP}, "rho_inf=0.8,rho_inf_s=0.3": {"solver": {"rho_inf": 0.8, "rho_inf_s": 0.3}}}


# Every scheme also runs with the default transfer, APIC (results["SCHEME/apic"]): its G2P replaces the
# particle velocity by the grid's affine interpolant every step, a filter applied once per step, so the error
# against the fine reference measures how often the filter ran, not the integrator (docs/validation.md).
TRANSFER_VARIANTS = {"apic": {"solver": {"transfer": "apic"}}}


def variants_of(scheme: str) -> dict:
    if scheme not in IMPLICIT_SCHEMES:
        return dict(TRANSFER_VARIANTS)
    return {**{k: v for k, v in VARIANTS.items() if not (scheme == "semi-implicit-be" and "solver" in v)},
            **TRANSFER_VARIANTS}


def blob_scene(scheme: str, dt: float, T: float, density: str = "continuity", solver: dict | None = None,
               material: dict | None = None, thermal: bool | dict = False) -> dict:
    """transfer = "pic-flip" with flip = 1 (pure FLIP) unless ``solver`` sets another transfer: any PIC
    fraction replaces part of v_p by the grid interpolant every step, a filter whose strength per unit time
    grows like (1 - flip) / dt; the solution then depends on dt at O(1) and no step size converges to a
    dt -> 0 limit at order 2. APIC interpolates v from the grid every step too (a filter of the velocity's
    non-affine part, like PIC but weaker), with the same consequence. cfl = 1 and max_dt = dt make every
    step exactly dt (the CFL candidates are far above dt here), and fps = 1/T makes T one whole frame.
    ``solver`` adds solver settings (rho_inf, rho_inf_s), ``material`` replaces the Newtonian material's
    fields; ``thermal`` adds heat conduction with a temperature-dependent viscosity (a table law), a linear
    temperature profile across the blob and viscous heating, so that motion and heat are coupled both ways
    (a dict: those plus its [thermal] settings)."""
    solver = dict(solver or {})
    transfer = {} if solver.get("transfer", "pic-flip") != "pic-flip" else {"transfer": "pic-flip", "flip": 1.0}
    mat = {**NEWTONIAN, **(material or {})}
    body = {"shape": "sphere", "material": "blob", "center": [0.5, 0.5, 0.5], "radius": 0.22}
    extra = {}
    if thermal:
        mat.update(conductivity=20.0, heat_capacity=1.0, viscosity_law="table",
                   viscosity_table=[[0.0, 4.0], [1.0, 1.0]], mu=4.0)
        body["temperature"] = 0.5
        extra["thermal"] = {"viscous_heating": True, **(thermal if isinstance(thermal, dict) else {})}
    return {**extra,
        "domain": {"size": [1.0, 1.0, 1.0], "cells": 16},
        "gravity": [0.0, 0.0, 0.0],
        "time": {"end": T, "fps": 1.0 / T},
        "solver": {"scheme": scheme, "cfl": 1.0, "max_dt": dt, "density": density, **transfer, **solver},
        "materials": [mat],
        "bodies": [body],
        "boundaries": {},
        "output": {"preview": False},
    }


def blob_state(scheme: str, dt: float, T: float = T_END, density: str = "continuity", **options):
    """Positions, velocities and temperatures (id order; T None unless thermal) of the blob after T / dt
    steps of exactly dt, and the initial positions (``options``: those of blob_scene)."""
    from .common import make_simulation

    sim = make_simulation(blob_scene(scheme, dt, T, density, **options), "time-order blob")
    x = sim.particles["x"]
    c = x - 0.5
    # Smooth, divergent and rotational: compresses the blob (pressure waves) and shears it (viscosity).
    sim.particles["v"][:] = 0.2 * np.stack([np.sin(2 * c[:, 1]) + c[:, 0],
                                            np.cos(3 * c[:, 2]) - 1.0 - c[:, 1],
                                            np.sin(2.5 * c[:, 0]) + 0.5 * c[:, 2]], axis=1)
    if sim.thermal:  # a linear profile, hot at x = 0.72: heat flows while the blob moves
        sim.particles["T"][:] = 0.5 + 2.0 * c[:, 0]
    sim.initialize_rates()  # the acceleration consistent with the new velocity field
    x0 = sim.by_id("x")
    # Step by hand, so that every step is exactly dt. The adaptive step must not be below dt
    # (cfl = 1, max_dt = dt), or the runs would not use the dt they are labelled with:
    if not np.isclose(sim.stable_dt(), dt, rtol=1e-12):
        raise SimulationError(f"blob: stable dt {sim.stable_dt():.3g} s is below the requested {dt:.3g} s")
    for _ in range(int(round(T / dt))):
        sim.step(dt)
    return sim.by_id("x"), sim.by_id("v"), x0, (sim.by_id("T") if sim.thermal else None)


def convergence(scheme: str, steps=QUICK["steps"], reference_steps: int = QUICK["reference_steps"],
                T: float = T_END, density: str = "continuity", **options) -> dict:
    """Errors against the reference run and least-squares slopes of log(error) vs log(dt). The
    displacement error equals the position error (same initial positions); it is reported relative to
    the reference displacement, the velocity error relative to the reference RMS speed. ``options``:
    those of blob_scene (solver settings, material, thermal)."""
    xr, vr, x0, Tr = blob_state(scheme, T / reference_steps, T, density, **options)
    disp_scale = np.sqrt(np.mean(np.sum((xr - x0) ** 2, axis=1)))
    speed_scale = np.sqrt(np.mean(np.sum(vr ** 2, axis=1)))
    dts, ex, ev, eT = [], [], [], []
    for n in steps:
        x, v, _, temp = blob_state(scheme, T / n, T, density, **options)
        dts.append(T / n)
        ex.append(float(np.sqrt(np.mean(np.sum((x - xr) ** 2, axis=1)))))
        ev.append(float(np.sqrt(np.mean(np.sum((v - vr) ** 2, axis=1)))))
        if Tr is not None:
            eT.append(float(np.sqrt(np.mean((temp - Tr) ** 2))))
    logdt = np.log(dts)
    thermal = {"error_T": eT, "slope_T": float(np.polyfit(logdt, np.log(eT), 1)[0])} if eT else {}
    return {"dt": dts, "error_x": ex, "error_v": ev, **thermal,
            "slope_x": float(np.polyfit(logdt, np.log(ex), 1)[0]),
            "slope_v": float(np.polyfit(logdt, np.log(ev), 1)[0]),
            "reference_dt": T / reference_steps,
            "reference_rms_displacement": float(disp_scale), "reference_rms_speed": float(speed_scale)}


def run(out, quick: bool, schemes: list[str]) -> dict:
    cfg = QUICK if quick else FULL
    results = {}
    for s in dict.fromkeys([BASELINE, *schemes]):
        results[s] = convergence(s, cfg["steps"], cfg["reference_steps"])
        for name, options in variants_of(s).items():
            results[f"{s}/{name}"] = convergence(s, cfg["steps"], cfg["reference_steps"], **options)
    out.write_csv("time_order.csv", ["scheme", "dt_s", "steps", "L2_error_displacement_m", "L2_error_velocity_m_per_s"],
                  [(s, dt, int(round(T_END / dt)), e1, e2) for s, r in results.items()
                   for dt, e1, e2 in zip(r["dt"], r["error_x"], r["error_v"])])
    with out.figure("time_order.png", ncols=2, height=5.5) as (fig, axes):
        for ax, key, label in zip(axes, ("error_x", "error_v"), ("displacement (m)", "velocity (m/s)")):
            for s, r in results.items():
                # APIC rows dashed: their errors are the transfer's, and they lie on top of each other
                ax.loglog(r["dt"], r[key], marker="o", ls="--" if s.endswith("/apic") else "-", ms=4,
                          label=f"{s} (slope {r['slope' + key[-2:]]:.2f})")
            dt = np.array(results[BASELINE]["dt"])
            anchor = results[BASELINE][key][-1]
            for order, style in ((1, "k-"), (2, "k:")):
                ax.loglog(dt, anchor * (dt / dt[-1]) ** order, style, lw=1, label=f"order {order} guide")
            ax.set_xlabel("time step dt (s)")
            ax.set_ylabel(f"L2 error of particle {label}")
            ax.set_title(f"blob, 16 cells, T = {T_END} s, reference dt = {T_END / cfg['reference_steps']:.2g} s")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    return {"T_s": T_END, "cells": 16, "schemes": list(results), "results": results}
