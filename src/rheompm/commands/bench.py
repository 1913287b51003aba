"""`rheompm bench`: particle-steps per second of the MPM step, overall and per phase."""
from __future__ import annotations

import json

from ..runtime.bench import BENCH_MATERIALS, run_bench
from ..runtime.cpus import choose_threads
from ..errors import InputError
from ..io.run_info import cpu_model
from ..studies import SCHEMES


def register(sub):
    p = sub.add_parser("bench", help="measure MPM throughput (particle-steps per second, per phase)",
                       description="A block of liquid at 8 particles per cell dropped in a box: K steps after a "
                                   "3-step warm-up. With --json the last line of stdout is one JSON object.")
    p.add_argument("--model", choices=sorted(BENCH_MATERIALS), default="newtonian")
    p.add_argument("--particles", type=int, default=500_000, help="approximate particle count (default 500000)")
    p.add_argument("--scheme", choices=SCHEMES, default="explicit-gs4",
                   help="time-stepping scheme (default explicit-gs4); each takes its own adaptive step")
    p.add_argument("--steps", type=int, default=20, help="timed steps (default 20)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: the usable CPUs other processes leave "
                                               "idle; capped at the usable CPUs)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args) -> int:
    if args.particles < 8 or args.steps < 1:
        raise InputError("--particles must be >= 8 and --steps >= 1")
    result = run_bench(args.model, args.particles, args.steps, choose_threads(args.threads), scheme=args.scheme)
    result["cpu"] = cpu_model()
    if not args.json:
        print(f"rheompm bench: {result['model']}, {result['scheme']}, {result['particles']} particles, {result['steps']} steps, "
              f"{result['threads']} threads on {result['cpu']}")
        print(f"  {result['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s "
              f"({result['seconds'] / result['steps'] * 1e3:.1f} ms per step), "
              f"peak RSS {result['peak_rss_bytes_per_particle']} bytes per particle (measured; grid included), "
              f"{result['grid_nodes']} grid nodes, dt = {result['dt']:.3g} s")
        if result["linear_iterations_per_step"]:
            print(f"  {result['linear_iterations_per_step']:.1f} CG iterations per step")
        for name, sec in result["phases"].items():
            print(f"  {name:12s} {sec * 1e3:8.2f} ms")
    else:
        print(json.dumps(result))
    return 0
