"""Study `droplet-width` (paper Fig. 9): width of a droplet hitting a no-slip plate vs time, Newtonian
(Re = 5, Fr = 2.26), XPP and Oldroyd-B, at several grid resolutions so that the reader sees the converged
curve, against the statements of issue 11's independent VOF solution (VOF below).

Width: the horizontal extent of the particles within one cell (dx) of the plate, i.e. the wetted
diameter, averaged over the x and z directions (the drop is axisymmetric), plus one particle spacing
(the particles are cell-interior samples, so their centres span the body minus one spacing: without it
the width would carry an O(dx) bias that looks like non-convergence). 0 before the drop touches.
Also the spread diameter: the same mean extent over all particles (the drop's widest section, which a
no-slip plate lets run ahead of the contact line; a VOF or experimental "width" is often this one).
"""
from __future__ import annotations

import sys

import numpy as np

from ..errors import SimulationError

USES_SCHEMES = True
DEFAULT_SCHEMES = ("explicit-gs4",)
# The Oldroyd-B drop of issue 11 item 10: the XPP scene's drop, its liquid Oldroyd-B with the same mu, Fv and
# lambda_b (Wi = 1), i.e. without XPP's shear thinning and finite extensibility.
OLDROYD_B = {"model": "oldroyd-b", "mu": 4.0, "fv": 1.0 / 9.0, "lambda_b": 0.02}
CASES = {"newtonian": ("droplet_newtonian.toml", None), "xpp": ("droplet_xpp.toml", None),
         "oldroyd-b": ("droplet_xpp.toml", OLDROYD_B)}
# Issue 11 item 10's independent VOF solution of the same drops at 64 cells, width / D at t U / D (it is not in
# the repository; these are its statements): the Newtonian drop spreads 6-7 % further than this study's wetted
# width did at c7035cd (1.210 / 1.293 / 1.372 D at t U / D = 1 / 3 / 5), taken as 1.065 x those; the Oldroyd-B
# drop reaches about 1.63 D at t U / D = 1 before recoiling. Which width the VOF measured (contact line or
# widest section) is not stated, so both of ours are compared.
VOF = {"newtonian": {1.0: 1.289, 3.0: 1.377, 5.0: 1.461}, "oldroyd-b": {1.0: 1.63}}
FULL = {"cells": (32, 64, 96), "end": 0.1}
QUICK = {"cells": (32, 48), "end": 0.04}
# Grids are compared from t U / D = 0.5 on: before that the band "within dx of the plate" is thicker on a
# coarse grid and already holds the bottom of the drop, which starts 1 mm (< dx) above the plate.
COMPARE_FROM = 0.5


def contact_width(x: np.ndarray, floor: float, dx: float, spacing: float) -> float:
    band = x[x[:, 1] < floor + dx]
    if len(band) == 0:
        return 0.0
    extent = np.ptp(band[:, 0]) + np.ptp(band[:, 2])
    return 0.5 * float(extent) + spacing


def spread_diameter(x: np.ndarray, spacing: float) -> float:
    return 0.5 * float(np.ptp(x[:, 0]) + np.ptp(x[:, 2])) + spacing


def against_vof(h: dict, vof: dict) -> dict:
    """At each VOF time t U / D (a frame time): the VOF width / D and ours (wetted, spread) over it."""
    tau = h["t"] * h["U"] / h["D"]
    out = {}
    for t, ref in vof.items():
        i = int(np.argmin(np.abs(tau - t)))
        if abs(tau[i] - t) < 1e-6:
            out[f"{t:g}"] = {"vof_over_D": ref, "width_over_vof": h["width"][i] / h["D"] / ref,
                            "diameter_over_vof": h["diameter"][i] / h["D"] / ref}
    return out


def width_history(case: str, scheme: str, cells: int, end: float, solver: dict | None = None) -> dict:
    """Width and spread diameter every frame of CASES[case]; ``solver`` overrides [solver] options."""
    from ..scene.schema import VISCOSITY_FIELDS
    from .common import load_scene_dict, make_simulation

    scene_file, liquid = CASES[case]
    overrides = {"domain.cells": cells, "time.end": end, "solver.scheme": scheme,
                 **{f"solver.{k}": v for k, v in (solver or {}).items()}}
    data = load_scene_dict(scene_file, overrides)
    for mat in data["materials"] if liquid else ():
        for field in ("preset", *VISCOSITY_FIELDS):
            mat.pop(field, None)
        mat.update(liquid)
    sim = make_simulation(data, scene_file)
    body = data["bodies"][0]
    D, U = 2.0 * body["radius"], abs(body["velocity"][1])
    floor, dx = data["domain"]["origin"][1], sim.model.dx
    spacing = float(np.cbrt(np.mean(sim.particles["volume0"])))
    t, w, steps = [0.0], [contact_width(sim.particles["x"], floor, dx, spacing)], 0
    diameter = [spread_diameter(sim.particles["x"], spacing)]
    for _ in range(sim.model.num_frames):
        steps += sim.advance_frame().substeps
        t.append(sim.time)
        w.append(contact_width(sim.particles["x"], floor, dx, spacing))
        diameter.append(spread_diameter(sim.particles["x"], spacing))
    return {"t": np.array(t), "width": np.array(w), "diameter": np.array(diameter), "D": D, "U": U, "dx": dx,
            "particles": sim.num_particles, "steps": steps}


def plot_histories(out, runs: dict, schemes: list[str], cells: list[int]) -> None:
    """Wetted width (top row) and spread diameter (bottom row) of each case (columns) against t U / D:
    colour by scheme, finer grids drawn darker and thicker, the VOF statements as black crosses."""
    from matplotlib.lines import Line2D

    colours = {s: f"C{i}" for i, s in enumerate(schemes)}
    shade = {c: (0.3 + 0.7 * k / max(1, len(cells) - 1), 0.7 + 1.1 * k / max(1, len(cells) - 1))
             for k, c in enumerate(cells)}  # (alpha, line width)
    with out.figure("droplet_width.png", ncols=len(CASES), nrows=2, height=3.3, legend_space=0.06) as (fig, axes):
        for col, case in enumerate(CASES):
            for row, (key, what) in enumerate((("width", "wetted width (particles within dx of the plate)"),
                                               ("diameter", "spread diameter (whole drop)"))):
                ax = axes[row][col]
                for (c, scheme, n), h in runs.items():
                    if c == case:
                        alpha, lw = shade[n]
                        ax.plot(h["t"] * h["U"] / h["D"], h[key] / h["D"], color=colours[scheme], alpha=alpha, lw=lw)
                vof = VOF.get(case, {})
                if vof:
                    ax.plot(list(vof), list(vof.values()), ls="none", marker="X", ms=8, color="k")
                ax.set_xlabel("dimensionless time t U / D")
                ax.set_ylabel(f"{key} / D")
                ax.set_title(f"{case} droplet, Re = 5, Fr = 2.26{'' if case == 'newtonian' else ', Wi = 1'}: "
                             f"{what}", fontsize=8)
                ax.grid(alpha=0.3)
        handles = [Line2D([], [], color=colours[s], lw=1.8, label=s) for s in schemes]
        handles += [Line2D([], [], color="0.3", alpha=shade[n][0], lw=shade[n][1], label=f"{n} cells") for n in cells]
        handles.append(Line2D([], [], ls="none", marker="X", ms=8, color="k",
                              label="independent VOF, 64 cells (issue 11)"))
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)


def run(out, quick: bool, schemes: list[str]) -> dict:
    cfg = QUICK if quick else FULL
    runs: dict = {}
    failed = []  # runs that stopped with a SimulationError: reported, the others still plotted and compared
    rows = []
    for case in CASES:
        for scheme in schemes:
            for cells in cfg["cells"]:
                try:
                    h = width_history(case, scheme, cells, cfg["end"])
                except SimulationError as e:
                    failed.append({"case": case, "scheme": scheme, "cells": cells, "error": str(e)})
                    print(f"droplet-width: {case} / {scheme} / {cells} cells failed: {e}", file=sys.stderr)
                    continue
                runs[(case, scheme, cells)] = h
                rows += [(case, scheme, cells, h["dx"], ti, wi, ti * h["U"] / h["D"], wi / h["D"], di / h["D"])
                         for ti, wi, di in zip(h["t"], h["width"], h["diameter"])]
    out.write_csv("droplet_width.csv", ["case", "scheme", "cells", "dx_m", "t_s", "width_m", "t_U_over_D",
                                        "width_over_D", "diameter_over_D"], rows)

    plot_histories(out, runs, schemes, cfg["cells"])

    summary = {"end_s": cfg["end"], "cells": list(cfg["cells"]), "schemes": schemes,
               "width_definition": "mean x/z extent of particles with y < floor + dx, plus one particle spacing",
               "grids_compared_from_t_U_over_D": COMPARE_FROM,
               "vof_width_over_D_at_t_U_over_D": {case: {f"{t:g}": w for t, w in v.items()} for case, v in VOF.items()},
               "failed": failed, "cases": {}}
    for case in CASES:
        for scheme in schemes:
            done = [cells for cells in cfg["cells"] if (case, scheme, cells) in runs]
            if not done:
                continue
            finest = done[-1]  # the finest grid that finished
            ref = runs[(case, scheme, finest)]
            late = ref["t"] * ref["U"] / ref["D"] >= COMPARE_FROM
            per = {}
            for cells in done:
                h = runs[(case, scheme, cells)]
                per[str(cells)] = {
                    "D_over_dx": h["D"] / h["dx"], "particles": h["particles"], "steps": h["steps"],
                    "final_width_over_D": h["width"][-1] / h["D"],
                    "max_width_over_D": float(h["width"].max() / h["D"]),
                    "final_diameter_over_D": h["diameter"][-1] / h["D"],
                    "max_diameter_over_D": float(h["diameter"].max() / h["D"]),
                    # Same frame times at every resolution: compare frame by frame.
                    "max_diff_to_finest_over_D": float(np.max(np.abs(h["width"] - ref["width"])[late]) / h["D"]),
                    "mean_diff_to_finest_over_D": float(np.mean(np.abs(h["width"] - ref["width"])[late]) / h["D"]),
                    "against_vof": against_vof(h, VOF.get(case, {})),
                }
            summary["cases"][f"{case}/{scheme}"] = per
    return summary
