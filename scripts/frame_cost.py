"""Steps, CG iterations and CPU seconds per frame of a scene's first frames (docs/validation.md, "Melting
and coiling scenes with an implicit scheme"): how a scheme or density change moves a scene's cost.

    PYTHONPATH=src python3 scripts/frame_cost.py NAME [--set KEY=VALUE ...] [--frames N] [--threads 1]

KEY=VALUE as `rheompm run --set` (values parsed as TOML: --set solver.scheme='"semi-implicit-gs4"').
"""
from __future__ import annotations

import argparse
import time
import tomllib

import numpy as np

from rheompm.scene import load_scene
from rheompm.scene.library import resolve_scene
from rheompm.simulation import Simulation, set_threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    overrides = {}
    for item in args.set:
        key, value = item.split("=", 1)
        overrides[key] = tomllib.loads(f"v = {value}")["v"]
    set_threads(args.threads)
    sim = Simulation.from_scene(load_scene(resolve_scene(args.scene), overrides))
    print(f"{args.scene} {overrides}: {sim.num_particles} particles")
    print("frame  t[s]   steps  CG/step  CPU s  fluid  max|v|  mean|v|  min J  V_J/V0  V_rho/V0")
    for _ in range(args.frames):
        cpu = time.process_time()
        stats = sim.advance_frame()
        cpu = time.process_time() - cpu
        p, n = sim.particles, sim.num_particles
        fluid = float(np.mean(sim.phase() == 0)) if n else 1.0
        speeds = np.linalg.norm(p["v"], axis=1) if n else np.zeros(1)
        min_J = float(p["J"].min()) if n else 1.0
        volume = float(np.sum(p["volume0"] * p["J"]) / np.sum(p["volume0"])) if n else 1.0  # sum V0 J / V0
        volume_rho = float(np.sum(p["mass"] / p["density"]) / np.sum(p["volume0"])) if n else 1.0  # sum m / rho / V0
        print(f"{stats.frame:5d}  {stats.t:.3f}  {stats.substeps:5d}  {stats.linear_iterations / stats.substeps:7.1f}"
              f"  {cpu:5.2f}  {fluid:.2f}  {speeds.max():.3f}  {speeds.mean():.3f}  {min_J:.3f}  {volume:.3f}  {volume_rho:.3f}")


if __name__ == "__main__":
    main()
