"""Run a scene end to end without writing frames and print what the paper's figures show: per material the
height (top above the floor), the width (x extent) and the grid volume relative to the start.

    python scenes/probe.py scenes/cube_impact_1.toml [--grid 64] [--set solver.cfl=0.3] [--every 5]

(`rheompm run` is still in progress; this is the measurement tool the paper-scene headers quote.)
Height and width use the 0.5 / 99.5 percentiles of the particle positions so that a few stray particles
do not dominate; --exact uses min/max.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from rheompm.scene import grid_override, load_scene
from rheompm.simulation import Simulation


def parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def extents(x: np.ndarray, floor: float, exact: bool) -> tuple[float, float, float]:
    lo, hi = (0.0, 100.0) if exact else (0.5, 99.5)
    height = float(np.percentile(x[:, 1], hi)) - floor
    width_x = float(np.percentile(x[:, 0], hi) - np.percentile(x[:, 0], lo))
    width_z = float(np.percentile(x[:, 2], hi) - np.percentile(x[:, 2], lo))
    return height, width_x, width_z


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--grid", type=int, help="cells along the longest axis (domain.cells override)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="dotted override, JSON value")
    ap.add_argument("--every", type=int, default=1, help="print every n-th frame")
    ap.add_argument("--exact", action="store_true", help="min/max instead of percentiles")
    ap.add_argument("--end", type=float, help="override time.end")
    args = ap.parse_args(argv)

    overrides = {}
    if args.grid:
        overrides.update(grid_override(args.grid))
    if args.end:
        overrides["time.end"] = args.end
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = parse_value(value)
    scene = load_scene(args.scene, overrides)
    t0 = time.perf_counter()
    sim = Simulation.from_scene(scene)
    floor = scene.domain.origin[1]
    if scene.boundaries.ground is not None:
        floor = scene.boundaries.ground.height
    names = [m.name for m in scene.materials]
    v0 = sim.diagnostics()["volume"]
    nframes = int(round(scene.time.end * scene.time.fps))
    print(f"# {args.scene}: {sim.num_particles} particles, dx = {scene.domain.cell_size:.4g} m, "
          f"{nframes} frames, initial grid volume {v0:.5g} m^3")
    header = "frame     t  steps   dt_min    vol/V0  " + "  ".join(f"{n[:12]:>12}: h     wx     wz" for n in names)
    print(header)
    mats = sim.particles["material"].copy()
    vmin, vmax = 1.0, 1.0
    stats = None
    for f in range(nframes):
        stats = sim.advance_frame()
        d = sim.diagnostics()
        ratio = d["volume"] / v0
        vmin, vmax = min(vmin, ratio), max(vmax, ratio)
        if (f + 1) % args.every == 0 or f + 1 == nframes:
            x = sim.particles["x"]
            cols = []
            for k, _ in enumerate(names):
                h, wx, wz = extents(x[mats == k], floor, args.exact)
                cols.append(f"{h:8.4f} {wx:7.4f} {wz:7.4f}")
            print(f"{stats.frame:5d} {stats.t:6.3f} {stats.substeps:5d} {stats.dt_min:8.2e} {ratio:8.4f}    "
                  + "   ".join(cols), flush=True)
    wall = time.perf_counter() - t0
    print(f"# volume/V0 range [{vmin:.4f}, {vmax:.4f}]; wall {wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
