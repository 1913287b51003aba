"""`[solver] free_surface_pressure = "tait" | "normal-stress"` (paper sec. 5.4, eq. 29) in the explicit GS4
scheme: pressure scatter at and below the free surface, and the grid volume (sum m_i / rho_i), for a resting
column and the Newtonian droplet (docs/validation.md, "Free-surface pressure").

    PYTHONPATH=src python benchmarks/free_surface_pressure.py [--cells 32] [--end 0.05]

Column: 0.5 m of liquid in a 1 m box of slip walls, 16 cells, one cell thick, mu = 1 Pa s, c0 = 10 m/s,
released uncompressed, 0.3 s. Droplet: scenes/droplet_newtonian.toml at --cells, to --end; its surface
particles are those with fewer than 70 % of the median number of neighbours within one particle spacing."""
from __future__ import annotations

import argparse
import os
import sys
import warnings

import numpy as np
from scipy.spatial import cKDTree

from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation
from rheompm.studies.common import load_scene_dict

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from test_partitioned import column  # noqa: E402  (the tests' resting column)


def surface_mask(x: np.ndarray, spacing: float) -> np.ndarray:
    counts = np.array([len(c) for c in cKDTree(x).query_ball_point(x, 1.01 * spacing)])
    return counts < 0.7 * np.median(counts)


def run_column(option: str) -> dict:
    sim = column(scheme="explicit-gs4", extra_solver={"free_surface_pressure": option})
    v0 = sim.solver.grid_mass_and_volume()[1]
    while sim.time < 0.3:
        sim.step(sim.stable_dt())
    x, p = sim.particles["x"], sim.particles["pressure"]
    top = x[:, 1].max()
    surface = x[:, 1] > top - 0.5 / 16
    below = (x[:, 1] <= top - 0.5 / 16) & (x[:, 1] > top - 1.5 / 16)
    return {"surface p std [Pa]": float(p[surface].std()), "next layer p std [Pa]": float(p[below].std()),
            "V/V0 - 1": float(sim.solver.grid_mass_and_volume()[1] / v0 - 1)}


def run_droplet(option: str, cells: int, end: float) -> list[tuple]:
    d = load_scene_dict("droplet_newtonian.toml", {"domain.cells": cells, "time.end": end,
                                                   "solver.free_surface_pressure": option})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation.from_scene(scene_from_dict(d))
    v0 = sim.solver.grid_mass_and_volume()[1]
    rows = []
    while sim.time < end - 1e-12:
        sim.advance_frame()
        x, p = sim.particles["x"], sim.particles["pressure"]
        m = surface_mask(x, sim.model.dx / 2)
        rows.append((round(sim.time, 4), round(float(p[m].std())), round(float(p[~m].std())),
                     round(float(sim.solver.grid_mass_and_volume()[1] / v0 - 1), 5)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=32)
    ap.add_argument("--end", type=float, default=0.05)
    args = ap.parse_args()
    for option in ("tait", "normal-stress"):
        print("column", option, run_column(option), flush=True)
    for option in ("tait", "normal-stress"):
        print("droplet", option, "(t, surface p std, interior p std, V/V0 - 1):",
              run_droplet(option, args.cells, args.end)[1::2], flush=True)


if __name__ == "__main__":
    main()
