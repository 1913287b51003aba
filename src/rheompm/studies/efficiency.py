"""Study `efficiency` (paper Table 3): seconds per step, particles and occupied grid nodes for each scene
of scenes/ at its default resolution, on this machine with the thread count given (default 1).

Each scene runs from its start for a fixed number of adaptive steps after one untimed warm-up step (the
first step allocates the grid); the cost per step grows once a body spreads over more cells, so the
number of steps is reported with the time. "Occupied" counts the grid nodes that received mass (the
paper's "occupied voxels" of its sparse grid).
"""
from __future__ import annotations

import time

import numpy as np

from ..scene.library import shipped_scenes
from .common import load_scene_dict, make_simulation

USES_SCHEMES = True
DEFAULT_SCHEMES = ("explicit-gs4",)
FULL = {"steps": 100}
QUICK = {"steps": 3}


def measure(scene_file: str, scheme: str, steps: int) -> dict:
    data = load_scene_dict(scene_file, {"solver.scheme": scheme})
    sim = make_simulation(data, scene_file)
    sim.step(sim.stable_dt())
    occupied, dts, wall = [], [], 0.0
    for _ in range(steps):
        dt = sim.stable_dt()
        t0 = time.perf_counter()
        sim.step(dt)
        wall += time.perf_counter() - t0
        dts.append(dt)
        occupied.append(sim.solver.occupied_nodes())
    return {"scene": scene_file, "scheme": scheme, "particles": sim.num_particles,
            "grid_nodes": int(np.prod(sim.solver.nodes)), "occupied_nodes_mean": float(np.mean(occupied)),
            "steps": steps, "seconds_per_step": wall / steps, "mean_dt_s": float(np.mean(dts)),
            "particle_steps_per_s": sim.num_particles * steps / wall}


def run(out, quick: bool, schemes: list[str]) -> dict:
    steps = (QUICK if quick else FULL)["steps"]
    scenes = [f"{name}.toml" for name in shipped_scenes()]
    rows = [measure(s, scheme, steps) for s in scenes for scheme in schemes]
    columns = list(rows[0])
    out.write_csv("efficiency.csv", columns, [[r[c] for c in columns] for r in rows])
    with out.figure("efficiency.png", width=7.5) as (fig, axes):
        ax = axes[0]
        labels = [f"{r['scene'].removesuffix('.toml')}\n{r['scheme']}" if len(schemes) > 1
                  else r["scene"].removesuffix(".toml") for r in rows]
        y = np.arange(len(rows))
        ax.barh(y, [r["seconds_per_step"] * 1e3 for r in rows], label=f"{out.threads} thread(s)")
        for yi, r in zip(y, rows):
            ax.text(r["seconds_per_step"] * 1e3, yi, f"  {r['particles']} particles, {r['occupied_nodes_mean']:.0f} nodes",
                    va="center", fontsize=7)
        ax.set_yticks(y, labels, fontsize=7)
        ax.set_xlabel("wall time per step (ms)")
        ax.set_ylabel("scene (default resolution)")
        ax.set_title(f"cost per explicit step, mean of {steps} steps from t = 0")
        ax.set_xlim(0, 1.6 * max(r["seconds_per_step"] for r in rows) * 1e3)
        ax.legend(fontsize=7)
    return {"steps_per_scene": steps, "threads": out.threads, "scenes": rows}
