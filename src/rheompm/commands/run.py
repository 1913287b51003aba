"""`rheompm run [SCENE] --out DIR`: simulate a scene file (or the built-in demo) into DIR."""
from __future__ import annotations

import textwrap
from pathlib import Path

from ..runtime.cpus import PARTICLES_PER_THREAD, choose_threads
from ..errors import Interrupted, InputError
from ..io.run_lock import remove_stale_temporaries
from ..runtime.memory import OVERRIDE_ENV, format_bytes
from ..runtime.progress import FrameProgress
from ..runtime.runner import Run
from ..scene import grid_override
from ..scene.library import resolve_scene, shipped_scene, shipped_scenes
from ..io.tomlread import tomllib

DEMO_SCENE = "two_cubes"
DEMO_OUT = "rheompm-demo"


def register(sub):
    p = sub.add_parser(
        "run", help="simulate a scene file into an output directory",
        description="Simulate SCENE (a TOML scene file, docs/scene-format.md) and write frames, diagnostics, "
                    "previews and checkpoints into --out. Without SCENE, runs the built-in demo: a Newtonian and "
                    "a non-Newtonian cube dropped side by side.",
    )
    p.add_argument("scene", nargs="?",
                   help="scene file, or the name of a shipped scene such as cube_impact_1 (omit for the demo)")
    p.add_argument("--out", help=f"output directory (default: the scene's name, or ./{DEMO_OUT} for the demo)")
    p.add_argument("--frames", type=int, help="stop after this many frames in all, >= 1 (default: the scene's end "
                                              "time; more frames than time.end holds simulate past it, with a warning)")
    p.add_argument("--grid", type=int, metavar="N", help="cells along the longest axis (overrides domain.cells)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: the CPUs this process may use that other "
                                               f"processes leave idle, at most one per {PARTICLES_PER_THREAD} "
                                               "particles; capped at the CPUs it may use)")
    p.add_argument("--checkpoint-every", type=int, metavar="K", help="checkpoint every K frames (always at the first and the last frame; 0: only those)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scene value, e.g. --set solver.cfl=0.3 --set bodies.0.path='\"bunny.obj\"' "
                        "(VALUE is TOML; a bare word is taken as a string); repeatable")
    p.add_argument("--allow-large-memory", action="store_true",
                   help=f"run even when the memory estimate exceeds the available memory (or {OVERRIDE_ENV}=1)")
    p.add_argument("--list", action="store_true", help="list the shipped scenes and exit")
    p.set_defaults(func=main)


def parse_settings(settings: list[str]) -> dict:
    """--set PATH=VALUE pairs as dotted overrides; VALUE is read as a TOML value, else as a string."""
    overrides = {}
    for item in settings:
        path, sep, text = item.partition("=")
        if not sep or not path.strip():
            raise InputError(f"--set {item!r}: expected PATH=VALUE, e.g. --set solver.cfl=0.3")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        overrides[path.strip()] = value
    return overrides


def list_scenes() -> None:
    for name in shipped_scenes():
        text = scene_description(shipped_scene(name).read_text())
        print(textwrap.fill(text, width=110, initial_indent=f"{name:22s} ", subsequent_indent=" " * 23,
                            break_on_hyphens=False))


def scene_description(text: str) -> str:
    """A scene file's description: the first sentence of its header comment, whole (a full stop inside
    parentheses, as in "(paper Fig. 3)", does not end it)."""
    lines = []
    for line in text.splitlines():
        if not line.startswith("#") or not line.lstrip("# ").strip():
            break
        lines.append(line.lstrip("# ").strip())
    paragraph = " ".join(lines)
    depth = 0
    for i, char in enumerate(paragraph):
        depth += (char == "(") - (char == ")")
        if char == "." and depth == 0 and (i + 1 == len(paragraph) or paragraph[i + 1] == " "):
            return paragraph[:i + 1]
    return paragraph


def print_header(run, frames: int, out) -> None:
    estimate, available = run.memory
    free = f" of {format_bytes(available)} available" if available is not None else ""
    print(f"rheompm: {run.sim.num_particles} particles, grid {tuple(run.sim.solver.nodes)} nodes, "
          f"dx = {run.sim.model.dx:.4g} m, {frames} frames, {threads_text(run)}, memory "
          f"{format_bytes(estimate.bytes)} (estimate{free}) -> {out}/")


def threads_text(run) -> str:
    from ..simulation import set_threads

    used = set_threads(None)
    if run.thread_cap is not None and used < run.thread_cap:
        return f"{used} threads (of {run.thread_cap}: more from {PARTICLES_PER_THREAD * (used + 1)} particles)"
    return f"{used} threads"


def run_frames(run, frames: int | None, quiet: bool):
    """The frame loop; an interruption gets the resume command, and DIR's lock is released."""
    try:
        return run.run_to(frames, FrameProgress(quiet))
    except Interrupted as err:
        # A write cut short between creating its temporary file and the cleanup can leave one behind.
        remove_stale_temporaries(run.out)
        err.resume_hint = run.interrupted_hint(frames)
        raise
    finally:
        run.close()


def main(args) -> int:
    if args.list:
        list_scenes()
        return 0
    overrides = parse_settings(args.set)
    if args.grid is not None:
        overrides.update(grid_override(args.grid))
    if args.checkpoint_every is not None:
        overrides["output.checkpoint_every"] = args.checkpoint_every
    if args.scene is None:
        scene_path = shipped_scene(DEMO_SCENE)
        out = Path(args.out or DEMO_OUT)
    else:
        scene_path = resolve_scene(args.scene)
        out = Path(args.out or scene_path.stem)
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames {args.frames}: must be >= 1 (frames in all, not counting frame 0)")
    if args.threads is not None and args.threads < 1:
        choose_threads(args.threads)  # the same message as later, before the scene is read
    try:
        run = Run.start(scene_path, out, overrides, threads=lambda: choose_threads(args.threads),
                        allow_large_memory=args.allow_large_memory, frames=args.frames,
                        fit_threads=args.threads is None)
    except Interrupted as err:
        if (out / "diagnostics.csv").exists():
            err.resume_hint = f"no checkpoint was written yet: delete {out} and run again"
        raise
    print_header(run, args.frames or run.sim.model.num_frames, out)
    summary = run_frames(run, args.frames, args.quiet)
    print_summary(summary)
    return 0


def print_summary(summary) -> None:
    print(f"rheompm: {summary.frames} frames, t = {summary.sim_time:.4f} s simulated in {summary.wall_s:.1f} s "
          f"({summary.substeps} steps, {summary.particle_steps_per_s / 1e6:.2f} M particle-steps/s, "
          f"{summary.clamped} particle moves clamped at the domain walls, "
          f"{summary.retries} failed steps retried at half the step size)")
    if summary.linear_iterations:
        print(f"rheompm: implicit solves: {summary.linear_iterations / max(summary.substeps, 1):.1f} CG iterations "
              f"per step, largest final relative residual {summary.linear_residual_max:.2g}")
    files = (["frames/*.ply"] if "ply" in summary.formats else []) + \
        (["frames/*.vtu", "particles.pvd"] if "vtk" in summary.formats else []) + \
        (["run.usdc", "usd/"] if "usd" in summary.formats else []) + (["surfaces/"] if summary.surfaces else []) + \
        ["diagnostics.csv"] + (["preview/*.png", "preview.mp4"] if summary.previews else []) + \
        ["checkpoints/", "scene.resolved.toml", "run.json"]
    print(f"rheompm: files in {summary.out_dir}/ : {', '.join(files)}")
