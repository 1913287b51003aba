"""Study `volume` (paper Fig. 10): total grid volume V = sum_i m_i / rho_i of the falling droplet vs time
for Tait sound speeds c0 = 0.1, 0.5, 1 and 10 m/s (the Newtonian droplet scene, impact at U = 1 m/s, so
Mach 10 ... 0.1). The density change of a weakly compressible liquid scales as (U / c0)^2 and g D / c0^2,
so the volume error should fall monotonically with c0 and be small (< a few %) only at Mach 0.1.
"""
from __future__ import annotations

import numpy as np

USES_SCHEMES = True
DEFAULT_SCHEMES = ("explicit-gs4",)
SCENE = "droplet_newtonian.toml"
SOUND_SPEEDS = (0.1, 0.5, 1.0, 10.0)
FULL = {"cells": 64, "end": 0.1}
QUICK = {"cells": 32, "end": 0.05}


def volume_history(scheme: str, c0: float, cells: int, end: float) -> tuple[np.ndarray, np.ndarray]:
    from .common import load_scene_dict, make_simulation

    data = load_scene_dict(SCENE, {"domain.cells": cells, "time.end": end, "solver.scheme": scheme},
                           material={"sound_speed": c0})
    sim = make_simulation(data, SCENE)
    t, v = [0.0], [sim.diagnostics()["volume"]]
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        t.append(sim.time)
        v.append(sim.diagnostics()["volume"])
    return np.array(t), np.array(v)


def run(out, quick: bool, schemes: list[str]) -> dict:
    cfg = QUICK if quick else FULL
    rows, curves, cases = [], {}, {}
    for scheme in schemes:
        for c0 in SOUND_SPEEDS:
            t, v = volume_history(scheme, c0, cfg["cells"], cfg["end"])
            ratio = v / v[0]
            curves[(scheme, c0)] = (t, ratio)
            rows += [(scheme, c0, ti, vi, ri) for ti, vi, ri in zip(t, v, ratio)]
            cases[f"{scheme}/c0={c0:g}"] = {
                "scheme": scheme, "c0": c0, "V0_m3": v[0],
                "mean_V_over_V0": float(ratio[1:].mean()),
                "max_abs_deviation": float(np.max(np.abs(ratio - 1.0))),
                "min_V_over_V0": float(ratio.min()), "final_V_over_V0": float(ratio[-1]),
            }
    out.write_csv("volume.csv", ["scheme", "c0_m_per_s", "t_s", "volume_m3", "V_over_V0"], rows)
    with out.figure("volume.png", ncols=2) as (fig, axes):
        for ax, zoom in zip(axes, (False, True)):
            ax.axhline(1.0, color="k", lw=1, label="ideal (V = V0)")
            for (scheme, c0), (t, ratio) in curves.items():
                sel = t >= 0.8 * cfg["end"] if zoom else slice(None)
                ax.plot(t[sel], ratio[sel], marker="o", ms=2, label=f"{scheme}, c0 = {c0:g} m/s")
            ax.set_xlabel("time t (s)")
            ax.set_ylabel("grid volume V / V0 (V = sum m_i / rho_i)")
            ax.set_title("zoom on the last 20 % of the run" if zoom else
                         f"falling droplet, {cfg['cells']} cells, U = 1 m/s")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    return {"cells": cfg["cells"], "end_s": cfg["end"], "schemes": schemes, "cases": cases}
