"""Times taichi's own bundled MLS-MPM example (`taichi/examples/simulation/mpm3d.py`) on the CPU backend,
the peer of issue 14's goal 1, so it can run in the same sitting as `rheompm bench`.

    python benchmarks/taichi_mpm3d.py [--grid 128] [--threads 2] [--steps 50] [--json]

Needs taichi 1.7 (`pip install ".[peer-bench]"`; not a dependency of rheompm itself). The example's
source is read from the installed package and run as shipped except for three settings: the CPU backend
with the given thread count, the grid size (the example's own 3D line, `n_particles = n_grid**3 / 4`:
524,288 particles at 128), and no GUI.
Its default type is float32; the step is one `substep()` kernel call, synchronised before timing.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import re
import tempfile
import time
from pathlib import Path


def example_source(grid: int, threads: int) -> str:
    try:
        import taichi
    except ImportError:
        raise SystemExit("benchmarks/taichi_mpm3d.py needs taichi 1.7, the peer it times: "
                         "pip install \".[peer-bench]\" (not a dependency of rheompm itself)") from None

    path = Path(taichi.__file__).parent / "examples" / "simulation" / "mpm3d.py"
    src = path.read_text()
    src, n_init = re.subn(r"ti\.init\([^)]*\)", f"ti.init(arch=ti.cpu, cpu_max_num_threads={threads})", src)
    src, n_grid = re.subn(r"^dim, n_grid, steps, dt = 3, 32, 25, 4e-4$",
                          f"dim, n_grid, steps, dt = 3, {grid}, 25, {8e-5 if grid >= 128 else 2e-4}",
                          src, flags=re.M)
    if n_init != 1 or n_grid != 1:
        raise SystemExit(f"{path}: not the mpm3d.py this script knows (taichi 1.7); edit the patterns")
    return src


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=128)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    # Taichi reads its kernels' source back from a file, so the patched example is written to one.
    with tempfile.TemporaryDirectory() as tmp:
        module_path = Path(tmp) / "mpm3d_bench.py"
        module_path.write_text(example_source(args.grid, args.threads))
        spec = importlib.util.spec_from_file_location("mpm3d_bench", module_path)
        example = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(example)
        result = time_steps(example, args.steps, args.warmup, args.threads, args.grid)
    print(json.dumps(result) if args.json else
          f"taichi mpm3d: {result['particles']} particles, {args.threads} threads: "
          f"{result['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s")


def time_steps(example, steps: int, warmup: int, threads: int, grid: int) -> dict:
    import taichi as ti

    example.init()
    for _ in range(warmup):
        example.substep()
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        example.substep()
    ti.sync()
    seconds = time.perf_counter() - t0
    n = example.n_particles
    return dict(peer="taichi mpm3d", taichi=".".join(map(str, ti.__version__)), particles=n, grid=grid,
                threads=threads, steps=steps, seconds=seconds, particle_steps_per_s=n * steps / seconds)


if __name__ == "__main__":
    main()
