"""MPM throughput study: particle-steps per second for both bench models at several particle counts
and thread counts, all in one process so the variants share the machine's state.

    python3 benchmarks/mpm_throughput.py [--particles 100000 500000] [--threads 1 2] [--steps 20] [--out bench.json]
"""
from __future__ import annotations

import argparse
import json
import platform

from rheompm.runtime.bench import run_bench
from rheompm.io.run_info import cpu_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, nargs="+", default=[100_000, 500_000])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--models", nargs="+", default=["newtonian", "xpp"])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--out", help="write all results as JSON here")
    args = parser.parse_args()
    results = []
    print(f"# {cpu_model()} ({platform.machine()})")
    print("| model | particles | threads | M particle-steps/s | ms/step | p2g | stress | g2p | other (ms) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for model in args.models:
        for n in args.particles:
            for t in args.threads:
                r = run_bench(model, n, args.steps, t)
                ph = r["phases"]
                other = sum(v for k, v in ph.items() if k not in ("p2g", "stress", "g2p"))
                print(f"| {model} | {r['particles']} | {t} | {r['particle_steps_per_s'] / 1e6:.2f} | "
                      f"{r['seconds'] / r['steps'] * 1e3:.1f} | {ph['p2g'] * 1e3:.1f} | {ph['stress'] * 1e3:.1f} | "
                      f"{ph['g2p'] * 1e3:.1f} | {other * 1e3:.1f} |", flush=True)
                results.append(r)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(cpu=cpu_model(), results=results), f, indent=1)


if __name__ == "__main__":
    main()
