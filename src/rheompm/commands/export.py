"""`rheompm export RUN_DIR --format vtk|usd|obj`: a finished run's PLY frames in other formats."""
from __future__ import annotations

import sys
import time

from ..io.export import FORMATS, export_run


def register(sub):
    p = sub.add_parser(
        "export", help="write a run's frames as VTK, USD or surface meshes",
        description="Read the particle frames (frames/frame_NNNNN.ply) of the run in RUN_DIR and write them, in "
                    "parallel over frames, as VTK (frames/*.vtu + particles.pvd, for ParaView), USD (run.usdc, "
                    "for Houdini, Blender, Omniverse) and/or reconstructed surfaces (surfaces/*.ply, .obj). "
                    "The frames hold the attributes the run wrote (output.attributes). docs/outputs.md.")
    p.add_argument("dir", metavar="RUN_DIR", help="output directory of a `rheompm run`")
    p.add_argument("--format", action="append", required=True, metavar="FORMAT",
                   help=f"one of {', '.join(f for f in FORMATS if f != 'ply')} (obj: surfaces as OBJ, implies "
                        "--surface); repeatable or comma-separated")
    p.add_argument("--surface", action="store_true", help="reconstruct the liquid surface per frame (splashsurf)")
    p.add_argument("--smooth", type=int, default=0, metavar="N",
                   help="Laplacian smoothing passes on each surface (default 0)")
    p.add_argument("--decimate", action="store_true", help="remove marching-cubes artefacts from each surface")
    p.add_argument("--frames", metavar="A:B", help="frames A to B, both included (A: or :B for open ends; default all)")
    p.add_argument("--jobs", type=int, metavar="N", help="frames written at a time (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..errors import InputError

    formats = [name.strip() for item in args.format for name in item.split(",") if name.strip()]
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: give 1 or more")
    if args.smooth < 0:
        raise InputError(f"--smooth {args.smooth}: give 0 or more passes")
    start = time.perf_counter()
    live = sys.stderr.isatty()

    def progress(done: int, total: int, frame: int) -> None:
        if args.quiet:
            return
        line = f"exported {done}/{total} frames (frame {frame})  {time.perf_counter() - start:.1f} s"
        sys.stderr.write(("\r\x1b[2K" + line + ("\n" if done == total else "")) if live else line + "\n")
        sys.stderr.flush()

    plan = export_run(args.dir, formats, surface=args.surface, frames=args.frames, jobs=args.jobs,
                      smoothing_iterations=args.smooth, decimate=args.decimate, progress=progress)
    written = (["frames/*.vtu", "particles.pvd"] if "vtk" in plan.formats else []) + \
        (["run.usdc", "usd/"] if "usd" in plan.formats else []) + (["surfaces/"] if plan.surfaces else [])
    print(f"rheompm: wrote {', '.join(written)} in {args.dir}/ ({time.perf_counter() - start:.1f} s)")
    return 0
