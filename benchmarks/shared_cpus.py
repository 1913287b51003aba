"""Thread-count choices on a shared machine (issue 14, item 3): wall time of `rheompm run SCENE --frames
K` per choice, while a busy loop keeps one core occupied (and, for comparison, without it).

    PYTHONPATH=src python benchmarks/shared_cpus.py [--scene cube_impact_3] [--frames 3] [--repeat 3]

Choices: --threads 1; --threads N (all usable CPUs) with OpenMP's own waiting (GOMP_SPINCOUNT=300000,
libgomp's default when no policy is set: spin, then sleep) and with passive waiting (what rheompm sets
unless the user chose); the default (no --threads: the CPUs other processes leave idle, passive). With
--baseline DIR also --threads N and the default with the rheompm package in DIR (another build, e.g. the
parent commit's, to measure a change of the core under the same load)."""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from rheompm.runtime.cpus import usable_cpus


def wall(scene: str, frames: int, threads: int | None, env: dict) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "rheompm", "run", scene, "--out", f"{tmp}/o", "--frames", str(frames), "--quiet",
               "--set", "output.preview=false"] + ([] if threads is None else ["--threads", str(threads)])
        start = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scene", default="cube_impact_3")
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-idle", action="store_true", help="only the busy-core measurements")
    parser.add_argument("--no-spin", action="store_true", help="leave out OpenMP's default waiting (slow)")
    parser.add_argument("--baseline", metavar="DIR", help="also time the rheompm package in DIR (PYTHONPATH=DIR)")
    args = parser.parse_args()
    n = usable_cpus()
    base = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "OMP_NUM_THREADS")}
    choices = [("--threads 1", 1, base), (f"--threads {n}, OpenMP default waiting", n, dict(base, GOMP_SPINCOUNT="300000")),
               (f"--threads {n}, passive waiting", n, base), ("default (no --threads)", None, base)]
    if args.no_spin:
        choices = [c for c in choices if "OpenMP default" not in c[0]]
    if args.baseline:
        other = dict(base, PYTHONPATH=args.baseline)
        choices += [(f"--threads {n}, baseline build", n, other), ("default, baseline build", None, other)]
    for busy in ([True] if args.no_idle else [False, True]):
        loop = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            time.sleep(1.0)
            times = {label: [] for label, _, _ in choices}
            for _ in range(args.repeat):  # round robin, so that a change in the machine's load hits every choice
                for label, threads, env in choices:
                    times[label].append(wall(args.scene, args.frames, threads, env))
            for label, runs in times.items():
                print(f"{'one core busy' if busy else 'no busy loop':14s} {label:40s} median {statistics.median(runs):6.2f} s "
                      f"(runs: {', '.join(f'{t:.2f}' for t in runs)})", flush=True)
        finally:
            if loop is not None:
                loop.kill()
                loop.wait()


if __name__ == "__main__":
    main()
