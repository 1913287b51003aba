"""Cost of one output frame per format, and the reconstructed surface's volume against the particles'
volume, for resting lattice blocks of several particle counts (8 particles per cell).

    python3 benchmarks/output_formats.py [--particles 8000 64000 216000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from rheompm.io import write_particles_ply
from rheompm.io.frame import ParticleFrame
from rheompm.io.run_info import cpu_model
from rheompm.io.usd import write_usd_frame
from rheompm.io.vtk import write_particles_vtu
from rheompm.geometry.sampling import sample_body
from rheompm.geometry.surface import SurfaceSettings, reconstruct_surface


def best_of(repeat: int, work) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = work()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main() -> None:
    import trimesh

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, nargs="+", default=[8000, 64000, 216000])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"# {cpu_model()} ({platform.machine()}), best of {args.repeat}")
    print("| particles | PLY s | VTK s | USD layer s | surface s | triangles | watertight | surface volume / particle volume |")
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in args.particles:
            side_cells = round((n / 8) ** (1 / 3))
            dx = 0.01
            size = side_cells * dx
            x, volume = sample_body("box", {"center": [size / 2] * 3, "size": [size] * 3}, dx, 8, [0, 0, 0])
            count = len(x)
            arrays = {"velocity": rng.normal(size=(count, 3)), "stress": rng.normal(size=(count, 9)),
                      "pressure": rng.normal(size=count), "J": np.ones(count), "material": np.zeros(count, np.int32),
                      "id": np.arange(count, dtype=np.int32)}
            frame = ParticleFrame(0, 0.0, x, arrays)
            ply, _ = best_of(args.repeat, lambda: write_particles_ply(tmp / "f.ply", x, arrays["velocity"],
                                                                      {"pressure": arrays["pressure"], "id": arrays["id"]}))
            vtk, _ = best_of(args.repeat, lambda: write_particles_vtu(tmp / "f.vtu", frame))
            usd, _ = best_of(args.repeat, lambda: write_usd_frame(tmp / "f.usdc", frame, 30.0, dx / 2))
            surf_s, surface = best_of(args.repeat, lambda: reconstruct_surface(x, SurfaceSettings(dx / 2)))
            mesh = trimesh.Trimesh(surface.vertices, surface.triangles, process=False)
            print(f"| {count} | {ply:.3f} | {vtk:.3f} | {usd:.3f} | {surf_s:.3f} | {len(surface.triangles)} | "
                  f"{mesh.is_watertight} | {mesh.volume / (count * volume):.4f} |", flush=True)


if __name__ == "__main__":
    main()
