"""`rheompm resume DIR`: continue a run from its last checkpoint, bit-identically."""
from __future__ import annotations

from ..progress import FrameProgress
from ..runner import Run
from .run import print_summary


def register(sub):
    p = sub.add_parser("resume", help="continue a run from its last checkpoint",
                       description="Continue the run in DIR from its last checkpoint up to --frames frames in all "
                                   "(default: the scene's end). The result equals an uninterrupted run bit for bit.")
    p.add_argument("dir", help="output directory of an earlier `rheompm run`")
    p.add_argument("--frames", type=int, help="frames in all (default: the scene's end time)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=main)


def main(args) -> int:
    run = Run.resume(args.dir, threads=args.threads)
    print(f"rheompm: resuming {args.dir} at frame {run.sim.frame} (t = {run.sim.time:.4f} s)")
    summary = run.run_to(args.frames, FrameProgress(args.quiet))
    print_summary(summary)
    return 0
