"""`rheompm bench`: particle-steps per second of the MPM step, overall and per phase, for the fixed
benchmark scene or (--scene) any scene."""
from __future__ import annotations

import json

from ..runtime.bench import BENCH_MATERIALS, run_bench, run_scene_bench
from ..runtime.cpus import choose_threads
from ..errors import InputError
from ..io.run_info import cpu_model
from ..scene import grid_override
from ..scene.library import resolve_scene
from ..studies import SCHEMES


def register(sub):
    p = sub.add_parser("bench", help="measure MPM throughput (particle-steps per second, per phase)",
                       description="A block of liquid at 8 particles per cell dropped in a box, or with --scene any "
                                   "scene from its start: K steps after a 3-step warm-up. With --json the last line "
                                   "of stdout is one JSON object.")
    p.add_argument("--scene", metavar="SCENE",
                   help="time this scene (a scene file or a shipped scene's name, e.g. ball_impact_1) instead of "
                        "the fixed block; --model, --particles and --scheme then do not apply")
    p.add_argument("--grid", type=int, metavar="N", help="with --scene: cells along the longest axis")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="with --scene: override a scene value, as in `rheompm run` (repeatable)")
    p.add_argument("--model", choices=sorted(BENCH_MATERIALS), default="newtonian")
    p.add_argument("--particles", type=int, default=500_000, help="approximate particle count (default 500000)")
    p.add_argument("--scheme", choices=SCHEMES, default="explicit-gs4",
                   help="time-stepping scheme (default explicit-gs4); each takes its own adaptive step")
    p.add_argument("--steps", type=int, default=20, help="timed steps (default 20)")
    p.add_argument("--warmup", type=int, default=3, help="steps before the timed ones (default 3)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: the usable CPUs other processes leave "
                                               "idle; capped at the usable CPUs)")
    p.add_argument("--undo", choices=("copy", "replay", "auto"),
                   help="how a failed step is undone (solver.undo; default: the scene's, auto for the fixed block): "
                        "a backup copy per step, or a snapshot spilled to a temporary file and the steps since replayed")
    p.add_argument("--allow-large-memory", action="store_true",
                   help="with --scene: run even when the memory estimate exceeds the available memory")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=main)


def main(args) -> int:
    if args.particles < 8 or args.steps < 1 or args.warmup < 0:
        raise InputError("--particles must be >= 8, --steps >= 1 and --warmup >= 0")
    if args.scene is None and (args.grid is not None or args.set):
        raise InputError("--grid and --set apply to --scene only (the fixed block takes --particles)")
    if args.grid is not None and args.grid < 1:
        raise InputError(f"--grid {args.grid}: must be >= 1 cell along the longest axis")
    if args.scene is not None:
        from .run import parse_settings

        overrides = parse_settings(args.set)
        if args.grid is not None:
            overrides.update(grid_override(args.grid))
        path = resolve_scene(args.scene)
        result = run_scene_bench(path, overrides, args.steps, choose_threads(args.threads), warmup=args.warmup,
                                 allow_large_memory=args.allow_large_memory, undo=args.undo)
        title = f"{path.stem}, {result['scheme']}"
    else:
        result = run_bench(args.model, args.particles, args.steps, choose_threads(args.threads), warmup=args.warmup,
                           scheme=args.scheme, undo=args.undo or "auto")
        title = f"{result['model']}, {result['scheme']}"
    result["cpu"] = cpu_model()
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"rheompm bench: {title}, {result['particles']} particles, {result['steps']} steps, "
          f"{result['threads']} threads on {result['cpu']}")
    print(f"  {result['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s "
          f"({result['seconds'] / result['steps'] * 1e3:.1f} ms per step), "
          f"peak RSS {result['peak_rss_bytes_per_particle']} bytes per particle (measured; grid included; "
          f"undo by {result['undo']}), "
          f"dt = {result['dt']:.3g} s")
    print(f"  grid: {result['grid_nodes']} nodes, {result['active_block_nodes']} in the blocks the step visits, "
          f"{result['occupied_nodes']} with mass")
    if result["linear_iterations_per_step"]:
        print(f"  {result['linear_iterations_per_step']:.1f} CG iterations per step")
    model = result["bandwidth"]
    print(f"  memory bandwidth: {model['triad_bytes_per_s'] / 1e9:.1f} GB/s ({model['triad']}); per phase, "
          "measured time and the time its memory traffic takes at that rate:")
    for name, sec in result["phases"].items():
        line = f"  {name:12s} {sec * 1e3:8.2f} ms"
        if name in model["phases"]:
            ph = model["phases"][name]
            ratio = f"{sec / ph['limit_s']:6.1f}x" if ph["limit_s"] > 0 else ""
            line += (f"   limit {ph['limit_s'] * 1e3:7.2f} ms {ratio}  ({ph['bytes_per_particle']:.0f} B/particle + "
                     f"{ph['bytes_per_node']:.0f} B/node)")
        print(line)
    print(f"  {'outside':12s} {result['outside_core'] * 1e3:8.2f} ms   (Python between steps)")
    limit = sum(ph["limit_s"] for ph in model["phases"].values())
    print(f"  the step: {result['seconds'] / result['steps'] * 1e3:.1f} ms, its memory traffic at "
          f"{model['triad_bytes_per_s'] / 1e9:.1f} GB/s: {limit * 1e3:.1f} ms")
    return 0
