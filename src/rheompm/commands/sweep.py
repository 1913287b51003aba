"""`rheompm sweep SCENE --vary PATH=V1,V2,... --out DIR`: the product of scene variants on Dask."""
from __future__ import annotations

import logging
import os
from pathlib import Path

from ..errors import InputError, RheompmError
from ..io import atomic_write
from ..scene import grid_override, load_scene
from ..scene.library import resolve_scene
from ..sweep import parse_vary, plan_variants
from ..sweep.summary import contact_sheet, write_summary
from ..sweep.task import is_complete, run_variant
from .run import parse_settings


def register(sub):
    p = sub.add_parser(
        "sweep", help="run the product of scene variants on a Dask cluster, resumably",
        description="Run every combination of the --vary values of SCENE (dotted paths as in `rheompm run "
                    "--set`) on Dask distributed: a local cluster of this machine's cores, or --scheduler "
                    "ADDRESS. Each variant is an ordinary run directory DIR/NAME; finished variants are skipped "
                    "and interrupted ones resumed from their checkpoints. Writes DIR/summary.csv and "
                    "DIR/contact_sheet.png. See docs/sweep.md.",
    )
    p.add_argument("scene", help="scene file, or the name of a shipped scene")
    p.add_argument("--vary", action="append", required=True, metavar="PATH=V1,V2,...",
                   help="values of one scene path (a TOML list without brackets), e.g. --vary materials.0.mu=1,2,4; "
                        "repeatable: the variants are the product")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scene value in every variant (as `rheompm run --set`); repeatable")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep directory (one run directory per variant)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler (tcp://host:8786); "
                                                          "default: a local cluster")
    p.add_argument("--workers", type=int, help="local cluster: worker processes (default: the usable cores)")
    p.add_argument("--threads-per-variant", type=int, metavar="T",
                   help="OpenMP threads of each variant (default: a worker machine's cores / its task slots)")
    p.add_argument("--frames", type=int, help="frames per variant (default: the scene's end time)")
    p.add_argument("--grid", type=int, metavar="N", help="cells along the longest axis, as `rheompm run --grid`")
    p.add_argument("--retries", type=int, default=2,
                   help="resumes of a variant whose subprocess was killed (default: 2)")
    p.add_argument("--sheet-times", metavar="T1,T2,...",
                   help="contact sheet times [s] (default: the first, middle and last frame)")
    p.set_defaults(func=main)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def main(args) -> int:
    for name in ("workers", "threads_per_variant", "frames", "grid"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise InputError(f"--{name.replace('_', '-')} {value}: must be >= 1")
    if args.retries < 0:
        raise InputError(f"--retries {args.retries}: must be >= 0")
    if args.scheduler and args.workers:
        raise InputError("--workers sizes the local cluster; with --scheduler the cluster has its own workers")
    times = _times(args.sheet_times)
    scene_path = resolve_scene(args.scene).resolve()
    settings = parse_settings(args.set)
    variants = plan_variants([parse_vary(item) for item in args.vary], settings)
    scenes = {}
    for v in variants:  # every variant is validated before anything runs
        overrides = {**v.overrides, **(grid_override(args.grid) if args.grid else {})}
        try:
            scenes[v.name] = load_scene(scene_path, overrides)
        except InputError as err:
            raise InputError(f"variant {v.name}: {err}") from None
    out = Path(args.out).resolve()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the sweep directory {out}: {err.strerror}") from None
    workers = None if args.scheduler else (args.workers or _cores())
    threads = args.threads_per_variant or (max(1, _cores() // workers) if workers else None)
    specs = [dict(name=v.name, dir=str(out / v.name), scene=str(scene_path), overrides=v.overrides,
                  set_args=v.set_arguments(), grid=args.grid, frames=args.frames, threads=threads,
                  retries=args.retries) for v in variants]
    atomic_write(out / "sweep.json", _plan_json(scene_path, args, specs))
    pending = [s for s in specs if not is_complete(s)]
    print(f"rheompm sweep: {len(variants)} variants, {len(variants) - len(pending)} already complete -> {out}/")
    outcomes = _run(pending, args.scheduler, workers) if pending else {}
    origin_y = {v.name: scenes[v.name].domain.origin[1] for v in variants}
    rows = write_summary(out / "summary.csv", variants, out, origin_y, outcomes)
    fps = {v.name: scenes[v.name].time.fps for v in variants}
    sheet = contact_sheet(out / "contact_sheet.png", variants, out, fps, times)
    failed = [r for r in rows if r["status"] not in ("complete", "skipped")]
    for r in rows:
        print(f"  {r['variant']}: {r['status']}" + (f" ({r['error']})" if r["error"] else ""))
    print(f"rheompm sweep: wrote {out / 'summary.csv'}" + (f", {sheet}" if sheet else ""))
    if failed:
        raise RheompmError(f"{len(failed)} of {len(rows)} variants did not complete: "
                           f"{', '.join(r['variant'] for r in failed)} (see DIR/NAME/sweep.log)")
    return 0


def _times(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        times = [float(t) for t in text.split(",")]
    except ValueError:
        raise InputError(f"--sheet-times {text!r}: expected seconds separated by commas, e.g. 0,0.5,1") from None
    if any(not t >= 0 for t in times):
        raise InputError(f"--sheet-times {text!r}: times must be >= 0")
    return times


def _plan_json(scene_path, args, specs) -> str:
    import json

    return json.dumps({"scene": str(scene_path), "vary": args.vary, "set": args.set, "grid": args.grid,
                       "frames": args.frames, "variants": [{"name": s["name"], "overrides": s["overrides"]}
                                                           for s in specs]}, indent=2) + "\n"


def _run(specs: list[dict], scheduler: str | None, workers: int | None) -> dict:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("rheompm sweep needs dask.distributed: pip install 'dask[distributed]'") from None
    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="30s")
            except (OSError, TimeoutError) as err:
                raise InputError(f"--scheduler {scheduler}: cannot connect ({err})") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
        print(f"rheompm sweep: {len(specs)} to run on {len(client.scheduler_info()['workers'])} Dask workers")
        futures = {client.submit(run_variant, s, key=f"rheompm-sweep-{s['name']}", pure=False): s["name"]
                   for s in specs}
        outcomes = {}
        for future in as_completed(futures):
            name = futures[future]
            try:
                outcome = future.result()
            except Exception as err:  # noqa: BLE001 - a task's failure (or its workers' deaths) ends that variant only
                outcome = {"name": name, "status": "failed", "error": f"{type(err).__name__}: {err}"}
            outcomes[name] = outcome
            print(f"  {name}: {outcome['status']}" + (" (resumed)" if outcome.get("resumed") else "")
                  + (f" in {outcome['seconds']:.1f} s" if outcome.get("seconds") else ""), flush=True)
        client.close()
        return outcomes
    finally:
        if cluster is not None:
            cluster.close()
