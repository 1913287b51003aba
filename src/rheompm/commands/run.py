"""`rheompm run [SCENE] --out DIR`: simulate a scene file (or the built-in demo) into DIR."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..progress import FrameProgress
from ..runner import Run
from ..scene import grid_override
from ..scene_library import resolve_scene, shipped_scene, shipped_scenes
from ..tomlread import tomllib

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
    p.add_argument("--frames", type=int, help="stop after this many frames in all (default: the scene's end time)")
    p.add_argument("--grid", type=int, metavar="N", help="cells along the longest axis (overrides domain.cells)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: all cores)")
    p.add_argument("--checkpoint-every", type=int, metavar="K", help="checkpoint every K frames (always at the first and the last frame; 0: only those)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scene value, e.g. --set solver.cfl=0.3 --set bodies.0.path='\"bunny.obj\"' "
                        "(VALUE is TOML; a bare word is taken as a string); repeatable")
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
        first = shipped_scene(name).read_text().splitlines()[0].lstrip("# ").strip()
        print(f"{name:22s} {first}")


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
    run = Run.start(scene_path, out, overrides, threads=args.threads)
    print(f"rheompm: {run.sim.num_particles} particles, grid {tuple(run.sim.solver.nodes)} nodes, "
          f"dx = {run.sim.model.dx:.4g} m, {run.sim.model.num_frames} frames -> {out}/")
    summary = run.run_to(args.frames, FrameProgress(args.quiet))
    print_summary(summary)
    return 0


def print_summary(summary) -> None:
    print(f"rheompm: {summary.frames} frames, t = {summary.sim_time:.4f} s simulated in {summary.wall_s:.1f} s "
          f"({summary.substeps} steps, {summary.particle_steps_per_s / 1e6:.2f} M particle-steps/s, "
          f"{summary.clamped} particle moves clamped at the domain walls)")
    if summary.linear_iterations:
        print(f"rheompm: implicit solves: {summary.linear_iterations / max(summary.substeps, 1):.1f} CG iterations "
              f"per step, largest final relative residual {summary.linear_residual_max:.2g}")
    previews = "preview/*.png, preview.mp4, " if summary.previews else ""
    print(f"rheompm: files in {summary.out_dir}/ : frames/*.ply, diagnostics.csv, {previews}"
          "checkpoints/, scene.resolved.toml, run.json")
