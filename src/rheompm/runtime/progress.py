"""Live progress for long runs: one updating line (rich) with frame, sim time, substeps, dt,
particles and ETA; plain lines when the output is not a terminal."""
from __future__ import annotations

import sys

from rich.console import Console


class FrameProgress:
    def __init__(self, quiet: bool = False):
        self.console = Console(stderr=True)
        self.quiet = quiet
        self.live = self.console.is_terminal

    def __call__(self, run, stats, first: int, total: int, wall: float) -> None:
        if self.quiet:
            return
        done = stats.frame - first
        eta = wall / done * (total - stats.frame) if done else float("nan")
        line = (f"frame {stats.frame}/{total}  t = {stats.t:.4f} s  substeps {stats.substeps}  "
                f"dt {stats.dt_min:.3g}..{stats.dt_max:.3g} s  particles {run.sim.num_particles}  "
                f"elapsed {wall:.1f} s  ETA {eta:.1f} s")
        if self.live:
            end = "\n" if stats.frame == total else ""
            sys.stderr.write("\r\x1b[2K" + line + end)
            sys.stderr.flush()
        else:
            print(line, file=sys.stderr, flush=True)
