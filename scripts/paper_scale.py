"""The paper's scenes near Table 3's particle counts: seconds per step timed at paper scale, and pictures
and phenomenon measurements (rope coiling, die swell, rebound) from runs at the resolution this machine
affords. Results go to docs/gallery/paper_scale.json; every command then writes docs/gallery/paper_scale.md
from them and rewrites docs/gallery.md (scripts/make_gallery.py's index, which closes with that section).

    python3 scripts/paper_scale.py bench [--only NAME ...] [--threads 2] [--steps 3]
    python3 scripts/paper_scale.py runs  [--only NAME ...] [--threads 1] [--grid N] [--end SECONDS]
    python3 scripts/paper_scale.py write

`bench` builds each scene at the grid whose particle count matches Table 3 (the count grows as cells^3)
and times a few steps after a warm-up. Scenes fed by emitters (coiling, buckling, 3D printing) start
empty, so they are timed on a stand-in of their end state: the emitted volume as a pile on the floor plus
the falling ropes (or the printed part as a slab), at the grid where the full run would end with Table 3's
count. `runs` steps each listed scene from t = 0 with --threads 1, measuring as it goes.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from rheompm.geometry.surface import SurfaceSettings, reconstruct_surface
from rheompm.physics.materials import viscosity
from rheompm.runtime.bench import time_steps
from rheompm.runtime.memory import check_fits, estimate_scene
from rheompm.runtime.runner import Run
from rheompm.scene.library import resolve_scene
from rheompm.scene.loader import apply_overrides, grid_override, scene_from_dict
from rheompm.scene.to_model import model_from_scene
from rheompm.simulation import Simulation, set_threads
from rheompm.studies import phenomena
from rheompm.studies.paper_scale import PAPER_CORES, TABLE3, paper_grid, stand_in

ROOT = Path(__file__).resolve().parents[1]
PICTURES = ROOT / "docs" / "gallery" / "paper"
RESULTS = ROOT / "docs" / "gallery" / "paper_scale.json"
SECTION = ROOT / "docs" / "gallery" / "paper_scale.md"

#: Runs stepped from t = 0 (picture at the end, measurements on the way): grid, end [s], fps, measure.
RUNS = {
    "cube_impact_1": dict(grid=48, end=1.0, fps=60, measure="rebound"),
    "cube_impact_2": dict(grid=48, end=1.0, fps=60, measure="rebound"),
    "cube_impact_3": dict(grid=48, end=1.0, fps=60, measure="rebound"),
    "cube_impact_4": dict(grid=48, end=1.0, fps=60, measure="rebound"),
    "hourglass_1": dict(grid=48, end=1.5, fps=30, measure="swell"),
    "hourglass_2": dict(grid=48, end=1.5, fps=30, measure="swell"),
    "coiling_1": dict(grid=64, end=2.5, fps=300, measure="coiling"),
    "coiling_2": dict(grid=64, end=2.5, fps=300, measure="coiling"),
    "coiling_3": dict(grid=64, end=2.5, fps=300, measure="coiling"),
    "ball_impact_1": dict(grid=64, end=0.3, fps=30, measure=None),
    "ball_impact_2": dict(grid=64, end=0.3, fps=30, measure=None),
    "bunny_impact": dict(grid=48, end=0.3, fps=30, measure=None),
    "bunny_melting_1": dict(grid=32, end=1.0, fps=30, measure=None),
    "3d_printing": dict(grid=24, end=3.5, fps=30, measure=None),
}
#: The hourglass throat (scenes/hourglass_*.toml): the collider's centre plus the profile's narrowest point.
THROAT_Y = 0.37


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def scene_data(name: str) -> tuple[dict, Path]:
    path = resolve_scene(name)
    with open(path, "rb") as f:
        return tomllib.load(f), path


# ---- timing at paper scale -------------------------------------------------------------------------------
def bench_one(name: str, threads: int, steps: int, warmup: int) -> dict:
    # Every scene at Table 3's count (buckling, 2.4-2.8M particles, was capped at 1M until 2026-12-25:
    # about 7 GB before the grid followed the material, 1.6 GB since).
    target = TABLE3[name][1]
    cells = paper_grid(name, target)
    data, path = scene_data(name)
    data = apply_overrides(data, grid_override(cells))
    scene = scene_from_dict(data, str(path), path.parent)
    stand = bool(scene.emitters)
    if stand:
        scene = scene_from_dict(stand_in(data, scene), str(path), path.parent)
    check_fits(estimate_scene(scene))
    used = set_threads(threads)
    load_before = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), cpu_seconds()
    sim = Simulation.from_model(model_from_scene(scene))
    build_s, build_cpu = time.perf_counter() - t0, cpu_seconds() - c0
    result = time_steps(sim, steps, warmup)
    particles = result["particles"]
    return dict(cells=cells, threads=used, stand_in=stand, particles=particles, steps=steps, warmup=warmup,
                s_per_step=result["seconds"] / steps, cpu_s_per_step=result["cpu_seconds"] / steps,
                cpu_s_per_particle_step=result["cpu_seconds"] / (steps * particles),
                dt=result["dt"], occupied_nodes=result["occupied_nodes"], build_s=build_s, build_cpu_s=build_cpu,
                load_1min=[load_before, os.getloadavg()[0]], date=time.strftime("%Y-%m-%d", time.gmtime()))


# ---- runs from t = 0 ----------------------------------------------------------------------------------
def run_one(name: str, threads: int, work: Path, grid: int | None = None, end: float | None = None) -> dict:
    spec = dict(RUNS[name], **({"grid": grid} if grid else {}), **({"end": end} if end else {}))
    path = resolve_scene(name)
    overrides = {**grid_override(spec["grid"]), "time.end": spec["end"], "time.fps": spec["fps"],
                 "output.preview_resolution": [640, 480], "output.checkpoint_every": 0, "output.preview": False,
                 "output.frame_stride": 10 ** 6}
    t0, c0 = time.perf_counter(), cpu_seconds()
    run = Run.start(path, work / name, overrides=overrides, threads=threads)
    sim, scene = run.sim, run.scene
    measure = MEASURES.get(spec["measure"])
    state = measure.start(scene) if measure else None
    if measure:
        measure.sample(state, sim)  # t = 0: the rebound's drop counts from the release
    last, substeps = round(spec["end"] * spec["fps"]), 0
    while sim.frame < last:
        substeps += sim.advance_frame().substeps
        if measure:
            measure.sample(state, sim)
        if sim.frame % max(1, last // 20) == 0:
            print(f"  {name}: t = {sim.time:.3f} s, {sim.num_particles:,} particles, {substeps:,} steps, "
                  f"{time.perf_counter() - t0:.0f} s wall", flush=True)
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
    run.preview_dir.mkdir(parents=True, exist_ok=True)
    PICTURES.mkdir(parents=True, exist_ok=True)
    surface = reconstruct_surface(sim.particles["x"], SurfaceSettings.for_scene(scene))
    shutil.copyfile(run.write_preview(sim.frame, surface), PICTURES / f"{name}.png")
    result = dict(cells=spec["grid"], dx=scene.domain.cell_size, t=sim.time, particles=sim.num_particles,
                  steps=substeps, wall_s=wall, cpu_s=cpu, threads=threads, load_1min=os.getloadavg()[0],
                  date=time.strftime("%Y-%m-%d", time.gmtime()))
    if measure:
        result["measured"] = measure.finish(state, scene, name)
    run.close()
    return result


class Rebound:
    @staticmethod
    def start(scene):
        return dict(t=[], centroid=[], top=[])

    @staticmethod
    def sample(state, sim):
        y = sim.particles["x"][:, 1]
        state["t"].append(sim.time)
        state["centroid"].append(float(y.mean()))
        state["top"].append(float(np.percentile(y, 99.5)))

    @staticmethod
    def finish(state, scene, name):
        return dict(centroid=phenomena.rebound(state["t"], state["centroid"]),
                    top=phenomena.rebound(state["t"], state["top"]))


class Swell:
    SINCE = 0.6  # s: the stream runs steadily through the throat

    @staticmethod
    def start(scene):
        return dict(frames=[])

    @staticmethod
    def sample(state, sim):
        if sim.time >= Swell.SINCE:
            state["frames"].append(sim.particles["x"].copy())

    @staticmethod
    def finish(state, scene, name):
        slab = max(0.02, 1.5 * scene.domain.cell_size)
        return {f"{below:.2f} m below": phenomena.swell_ratio(state["frames"], THROAT_Y, slab, below)
                for below in (0.04, 0.08)} | dict(slab=slab)


class Coiling:
    SINCE = 0.7  # s: the rope has landed (at about 0.3 s) and the nozzle's jolt (0.5-0.6 s) has passed
    FALLING = 0.5  # m/s: the rope just above the pile (it lands at about 0.6 m/s); the pile is slower

    @staticmethod
    def start(scene):
        e = scene.emitters[0]
        return dict(samples=[], axis=(e.path[0].position[0], e.path[0].position[2]), nozzle=e.path[0].position[1],
                    rate=e.rate)

    @staticmethod
    def sample(state, sim):
        if sim.time < Coiling.SINCE:
            return
        p = sim.particles
        s = phenomena.lowest_rope_segment(sim.time, p["x"], p["v"], state["axis"], Coiling.FALLING)
        if s is not None:
            state["samples"].append(s)

    @staticmethod
    def finish(state, scene, name):
        m = phenomena.coiling_frequency(state["samples"])
        wave = phenomena.contact_oscillation(state["samples"])
        material = scene.materials[0]
        nu = viscosity(**material.viscosity_fields()).mu / material.density  # the zero-shear viscosity
        scales, fall = phenomena.rope_scales(state["samples"], state["rate"], state["nozzle"], nu)
        return dict(frequency=m.frequency, turns=m.turns, offset=m.offset, contact_speed=m.contact_speed,
                    samples=m.samples, duration=m.duration, contact_height=state["nozzle"] - fall, fall_height=fall,
                    nu=nu, rope_radius=scales.rope_radius, coils=m.coils(scales.rope_radius),
                    omega_viscous=scales.viscous, omega_gravitational=scales.gravitational,
                    omega_inertial=scales.inertial, oscillation=wave.frequency, polarization=wave.polarization,
                    amplitude=wave.amplitude, kind=wave.kind(scales.rope_radius))


MEASURES = {"rebound": Rebound, "swell": Swell, "coiling": Coiling}


# ---- results ------------------------------------------------------------------------------------------
def load_results() -> dict:
    return json.loads(RESULTS.read_text()) if RESULTS.exists() else {"bench": {}, "runs": {}}


def save_results(results: dict) -> None:
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["bench", "runs", "write"])
    parser.add_argument("--only", nargs="*", default=None)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--grid", type=int, default=None,
                        help="runs: cells along the longest axis for every scene run (default: each scene's in RUNS)")
    parser.add_argument("--end", type=float, default=None,
                        help="runs: simulated seconds (default: each scene's in RUNS)")
    args = parser.parse_args()
    results = load_results()
    if args.what == "bench":
        for name in args.only or TABLE3:
            results["bench"][name] = r = bench_one(name, args.threads or 2, args.steps, args.warmup)
            save_results(results)
            print(f"{name}: {r['particles']:,} particles at {r['cells']} cells, {r['s_per_step']:.3f} s/step, "
                  f"{r['cpu_s_per_particle_step'] * 1e6:.2f} CPU-us per particle-step, load {r['load_1min']}",
                  flush=True)
    elif args.what == "runs":
        with tempfile.TemporaryDirectory() as tmp:
            for name in args.only or RUNS:
                results["runs"][name] = r = run_one(name, args.threads or 1, Path(tmp), args.grid, args.end)
                save_results(results)
                print(f"{name}: {json.dumps(r)}", flush=True)
    write_section(results)
    import make_gallery  # next to this script: docs/gallery.md closes with the section

    make_gallery.write_index()


def write_section(results: dict) -> None:
    """docs/gallery/paper_scale.md from the results: the timing table, the pictures, the measurements."""
    lines = ["## The paper's scenes at paper scale", "",
             "Written by `python3 scripts/paper_scale.py bench|runs|write` from docs/gallery/paper_scale.json. "
             "Two scales: **timings** at Table 3's particle counts (a few steps; scenes fed by emitters on a "
             "stand-in of their end state, marked \\*), **pictures and measurements** from runs stepped from "
             "t = 0 at the resolution this machine affords (stated with each). Table 3's times are from the "
             "paper's Machine 2, a 4-core Xeon E5-1620 v4 at 3.5 GHz; ours from 2 threads on a 2-core machine "
             "(the 1-minute load is given: above 2, other jobs shared the cores, and the CPU time per "
             "particle-step is the steadier figure). docs/validation.md, \"The paper's phenomena\", defines "
             "the measurements.", ""]
    bench = results.get("bench", {})
    if bench:
        lines += ["| scene | particles: Table 3 / here | grid: Table 3 / occupied nodes here | s/step: Table 3 / "
                  "here (load) | wall us per particle-step: Table 3 / here (ratio) | CPU us per particle-step "
                  "here / Table 3's core-us (ratio) |",
                  "|---|---|---|---|---|---|"]
        for name, r in sorted(bench.items()):
            paper_s, paper_n, paper_grid_size = TABLE3[name]
            ours, paper = r["s_per_step"] / r["particles"], paper_s / paper_n
            cpu, paper_core = r["cpu_s_per_particle_step"], PAPER_CORES * paper
            star = " \\*" if r["stand_in"] else ""
            lines.append(f"| {name}{star} | {paper_n:,} / {r['particles']:,} ({r['cells']} cells) | "
                         f"{paper_grid_size} / {r['occupied_nodes'] / 1e6:.2g}M | "
                         f"{paper_s:g} / {r['s_per_step']:.3g} ({max(r['load_1min']):.1f}) | "
                         f"{paper * 1e6:.2f} / {ours * 1e6:.2f} ({ours / paper:.2f}) | "
                         f"{cpu * 1e6:.2f} / {paper_core * 1e6:.2f} ({cpu / paper_core:.2f}) |")
        dates = sorted({r["date"] for r in bench.values() if "date" in r})
        when = f" (measured {', '.join(dates)})" if dates else ""
        lines += ["", f"Wall per particle-step: seconds per step / particles, ours on 2 threads of a "
                  f"2-core machine{when} (the load says how much of them we got), Table 3's on the paper's "
                  f"{PAPER_CORES} cores. CPU per particle-step: ours measured (both threads' CPU time); the "
                  f"paper's is at most {PAPER_CORES} x its wall time (all cores busy), so the last ratio is a "
                  "lower bound of how our CPU cost compares with its. \\* timed on a stand-in of the end state "
                  "(the emitted volume as a pile plus the falling ropes, or the print as a slab) at the grid "
                  "where the full run ends with Table 3's count.", ""]
    runs = results.get("runs", {})
    missing = sorted(set(TABLE3) - set(runs))
    if missing:
        spent = sum(r["cpu_s"] for r in runs.values()) / 60
        lines += ["Not run here (pictured above at their default resolution only; the runs below took "
                  f"{spent:.0f} CPU-minutes in all, spent on the scenes whose phenomena are measured): "
                  + ", ".join(missing) + ".", ""]
    bounces = {n: r["measured"] for n, r in sorted(runs.items()) if "centroid" in r.get("measured", {})}
    if bounces:
        lines += ["Rebound of the cubes (run from t = 0 at the stated grid; the drop counts from the first "
                  "sample, at t_first):", "",
                  "| scene | t_first | centroid: lowest at t | rise after it (of the drop) | top: rise (of the "
                  "drop), peak at t |",
                  "|---|---|---|---|---|"]
        for name, m in bounces.items():
            c, top = m["centroid"], m["top"]
            first = c.get("t_first", 1 / RUNS[name]["fps"])  # results from before the t = 0 sample start at frame 1
            lines.append(f"| {name} ({runs[name]['cells']} cells) | {first:.3f} s | "
                         f"{c['low']:.3f} m at {c['t_low']:.2f} s | "
                         f"{c['rise'] * 100:.1f} cm ({c['fraction']:.2f}) | {top['rise'] * 100:.1f} cm "
                         f"({top['fraction']:.2f}), {top['t_peak']:.2f} s |")
        lines.append("")
    for name, r in runs.items():
        lines += [f"### {name} at {r['cells']} cells", "",
                  f"*dx = {r['dx'] * 100:.3g} cm, {r['particles']:,} particles at t = {r['t']:.2f} s, "
                  f"{r['steps']:,} steps from t = 0, {r['cpu_s']:.0f} CPU-s ({r['wall_s']:.0f} s wall, "
                  f"{r['threads']} thread{'s' if r['threads'] > 1 else ''}, load {r['load_1min']:.1f}"
                  + (f", {r['date']}" if "date" in r else "") + ").*", "",
                  f"![{name}](gallery/paper/{name}.png)", ""]
        m = r.get("measured")
        if m is None:
            continue
        if "centroid" in m:
            c, top = m["centroid"], m["top"]
            lines += [f"Rebound: the centroid falls to {c['low']:.3f} m at t = {c['t_low']:.2f} s and rises "
                      f"{c['rise'] * 100:.1f} cm after it; the top (99.5th percentile) rises "
                      f"{top['rise'] * 100:.1f} cm (the table above has the fractions).", ""]
        elif "slab" in m:
            for key, s in m.items():
                if key == "slab":
                    continue
                lines.append(f"Die swell {key} the throat: jet radius {s['jet_radius'] * 100:.2f} cm / radius "
                             f"in the throat {s['orifice_radius'] * 100:.2f} cm = **{s['ratio']:.2f}** "
                             f"(median of {s['frames']} frames).")
            lines.append("")
        else:
            a1, u1 = m["rope_radius"], m["contact_speed"]
            m = dict(m, coil_radius=phenomena.coiling_scales(math.pi * a1 * a1 * u1, u1, m["fall_height"],
                                                             m["nu"]).coil_radius)
            lines += [f"Coiling: the lowest rope segment turned {m['turns']:.2f} times about the nozzle's axis in "
                      f"{m['duration']:.2f} s (Omega = {m['frequency']:.2f} rad/s), {m['offset'] * 100:.2f} cm "
                      f"from it; it lands at U1 = {m['contact_speed']:.2f} m/s, so a1 = sqrt(Q / (pi U1)) = "
                      f"{m['rope_radius'] * 100:.2f} cm (dx = {r['dx'] * 100:.3g} cm). Ribe 2004's scales "
                      f"for this a1, U1, H = {m['fall_height']:.2f} m, nu = {m['nu']:.3g} m^2/s: Omega_V = "
                      f"{m['omega_viscous']:.3g}, Omega_G = {m['omega_gravitational']:.3g}, Omega_I = "
                      f"{m['omega_inertial']:.3g} rad/s; gravitational coil radius (nu a1^2 U1 / g)^(1/4) = "
                      f"{m['coil_radius'] * 100:.2f} cm. "
                      + ("**Coiling.**" if m["coils"] else "**No steady coiling about the axis** (fewer than 2 "
                                                          "net turns, or the contact within a1 of it).")]
            if "oscillation" in m:
                sense = {"coiling": "one sense dominates: coils", "folding": "both senses alike: folds",
                         "none": "less than a1 / 2: the rope stands"}[m["kind"]]
                lines += ["", f"The contact's sideways motion about its own running centre (0.25 s mean): "
                          f"dominant omega = {m['oscillation']:.3g} rad/s ({m['oscillation'] / m['omega_gravitational']:.2f} "
                          f"Omega_G), polarization {m['polarization']:+.2f} (+-1 a coil, 0 a fold), rms amplitude "
                          f"{m['amplitude'] * 100:.2f} cm ({sense}: **{m['kind']}**)."]
            lines.append("")
    SECTION.write_text("\n".join(lines))


if __name__ == "__main__":
    main()
