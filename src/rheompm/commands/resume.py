"""`rheompm resume DIR`: continue a run from its last checkpoint, bit-identically."""
from __future__ import annotations

from ..runtime.cpus import choose_threads
from ..errors import InputError
from ..runtime.memory import OVERRIDE_ENV
from ..runtime.runner import Run
from .run import print_header, print_summary, run_frames


def register(sub):
    p = sub.add_parser("resume", help="continue a run from its last checkpoint",
                       description="Continue the run in DIR from its last checkpoint up to --frames frames in all "
                                   "(default: the scene's end). The result equals an uninterrupted run bit for bit.")
    p.add_argument("dir", help="output directory of an earlier `rheompm run`")
    p.add_argument("--frames", type=int, help="frames in all (default: the scene's end time)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: the count the run used, from run.json, "
                                               "capped at the CPUs this process may use)")
    p.add_argument("--allow-large-memory", action="store_true",
                   help=f"resume even when the memory estimate exceeds the available memory (or {OVERRIDE_ENV}=1)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=main)


def main(args) -> int:
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames {args.frames}: must be >= 1 (frames in all, not counting frame 0)")
    threads = choose_threads(args.threads) if args.threads is not None else None
    run = Run.resume(args.dir, threads=threads, allow_large_memory=args.allow_large_memory, frames=args.frames)
    print(f"rheompm: resuming {args.dir} at frame {run.sim.frame} (t = {run.sim.time:.4f} s)")
    print_header(run, args.frames or run.sim.model.num_frames, args.dir)
    summary = run_frames(run, args.frames, args.quiet)
    print_summary(summary)
    return 0
