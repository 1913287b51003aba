"""Frames in the formats other tools open (VTK, USD, surface meshes), for a running simulation
(runner.py, `[output] formats` and `surface`) and for a finished run directory (`rheompm export`).

Layout inside a run directory (docs/outputs.md):
  frames/frame_NNNNN.vtu + particles.pvd      VTK (ParaView)
  usd/frame_NNNNN.usdc -> run.usdc            USD (Houdini, Blender, Omniverse)
  surfaces/surface_NNNNN.ply (.obj)           reconstructed surfaces"""
from __future__ import annotations

import csv
import multiprocessing
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .frame import ParticleFrame, frame_from_ply
from .ply import read_particles_ply
from .vtk import write_particles_vtu, write_pvd
from ..geometry.surface import SurfaceSettings, reconstruct_surface, write_surface

#: Every format a run or `rheompm export` can write; "ply" (particle frames) is the run's own.
FORMATS = ("ply", "vtk", "usd", "obj")
#: Houdini's bgeo: the only maintained writer we found (splashsurf) stores positions only (docs/outputs.md).
BGEO_REFUSAL = ("bgeo is not written: the only maintained bgeo writer (splashsurf) stores particle positions "
                "only, without velocity or any attribute; Houdini opens the USD stage instead (format \"usd\": "
                "points with every attribute, colliders and surfaces), see docs/outputs.md")
_FRAME_FILE = re.compile(r"frame_(\d+)\.ply\Z")


@dataclass(frozen=True)
class ExportPlan:
    """What to write, picklable so worker processes can write frames in parallel."""
    out: Path
    formats: tuple[str, ...]
    fps: float
    particle_width: float  # [m], the USD points' widths
    surface: SurfaceSettings | None = None

    @property
    def surfaces(self) -> bool:
        return self.surface is not None

    def vtu_path(self, frame: int) -> Path:
        return self.out / "frames" / f"frame_{frame:05d}.vtu"

    def usd_layer_path(self, frame: int) -> Path:
        return self.out / "usd" / f"frame_{frame:05d}.usdc"

    def surface_path(self, frame: int, kind: str) -> Path:
        return self.out / "surfaces" / f"surface_{frame:05d}.{kind}"

    def check_libraries(self) -> None:
        """InputError naming what to install, before anything is written."""
        if "usd" in self.formats:
            from .usd import require_pxr
            require_pxr()
        if self.surfaces:
            from ..geometry.surface import require_pysplashsurf
            require_pysplashsurf()

    def prepare(self) -> None:
        """Check the libraries and create the folders."""
        self.check_libraries()
        folders = [self.out / "frames"] + ([self.out / "usd"] if "usd" in self.formats else []) + \
            ([self.out / "surfaces"] if self.surfaces else [])
        for folder in folders:
            folder.mkdir(parents=True, exist_ok=True)

    def write_frame(self, frame: ParticleFrame, colliders=()):
        """Every per-frame file of ``frame``; returns the surface (or None) for previews."""
        surface = reconstruct_surface(frame.positions, self.surface) if self.surfaces else None
        if surface is not None:
            write_surface(self.surface_path(frame.frame, "ply"), surface)
            if "obj" in self.formats:
                write_surface(self.surface_path(frame.frame, "obj"), surface)
        if "vtk" in self.formats:
            write_particles_vtu(self.vtu_path(frame.frame), frame)
        if "usd" in self.formats:
            from .usd import write_usd_frame
            write_usd_frame(self.usd_layer_path(frame.frame), frame, self.fps, self.particle_width, colliders, surface)
        return surface

    def finish(self, times: dict[int, float], stitch_usd: bool = True) -> None:
        """The files that list every frame: particles.pvd (frames with a .vtu and a time) and run.usdc
        (stitched from the frame layers, with ``stitch_usd``)."""
        if "vtk" in self.formats:
            listed = sorted(f for f in times if self.vtu_path(f).exists())
            write_pvd(self.out / "particles.pvd", [(times[f], self.vtu_path(f).relative_to(self.out)) for f in listed])
        if "usd" in self.formats and stitch_usd:
            from .usd import stitch_stage
            layers = sorted(f for f in times if self.usd_layer_path(f).exists())
            if layers:
                stitch_stage(self.out / "run.usdc", [self.usd_layer_path(f) for f in layers], self.fps)


def check_formats(formats, where: str) -> tuple[str, ...]:
    formats = tuple(formats)
    for name in formats:
        if name == "bgeo":
            raise InputError(f"{where}: {BGEO_REFUSAL}")
        if name not in FORMATS:
            choices = FORMATS[1:] if where == "--format" else FORMATS
            raise InputError(f"{where}: unknown format {name!r}; choose from {', '.join(choices)}")
    return formats


def plan_for_scene(scene, out: Path, formats, surface: bool, smoothing_iterations: int = 0,
                   decimate: bool = False) -> ExportPlan:
    settings = SurfaceSettings.for_scene(scene, smoothing_iterations=smoothing_iterations, decimate=decimate) \
        if surface else None
    spacing = SurfaceSettings.for_scene(scene).particle_spacing
    return ExportPlan(Path(out), check_formats(formats, "formats"), float(scene.time.fps), spacing, settings)


# ---- a finished run directory ------------------------------------------------------------------------
def run_frames(run_dir: Path) -> dict[int, Path]:
    """The particle frames (PLY) of a run directory by frame number."""
    return {int(m.group(1)): path for path in (run_dir / "frames").glob("frame_*.ply")
            if (m := _FRAME_FILE.match(path.name))}


def frame_times(run_dir: Path, fps: float) -> dict[int, float]:
    """Frame -> simulated time, from diagnostics.csv (frame / fps where it has no row)."""
    times = {}
    try:
        with open(run_dir / "diagnostics.csv", newline="") as f:
            for row in csv.DictReader(f):
                times[int(row["frame"])] = float(row["t"])
    except (OSError, KeyError, ValueError):
        pass
    return {frame: times.get(frame, frame / fps) for frame in run_frames(run_dir)}


def collider_meshes(run_dir: Path, frame: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(vertices, triangles) per collider at ``frame``: the newest colliders_NNNNN.ply at or before it."""
    import trimesh

    files = sorted((int(p.stem.split("_")[1]), p) for p in (run_dir / "frames").glob("colliders_*.ply")
                   if p.stem.split("_")[1].isdigit())
    earlier = [p for f, p in files if f <= frame]
    if not earlier:
        return []
    columns = read_particles_ply(earlier[-1])  # the vertex element, with its collider index
    vertices = np.stack([columns[axis] for axis in "xyz"], axis=1)
    index = columns["collider"]
    faces = np.asarray(trimesh.load(earlier[-1], file_type="ply", process=False).faces)
    meshes = []
    for k in np.unique(index):
        keep = index == k
        renumber = np.cumsum(keep) - 1
        meshes.append((vertices[keep], renumber[faces[keep[faces].all(axis=1)]]))
    return meshes


def parse_frame_range(text: str | None, available: list[int]) -> list[int]:
    """``A:B`` (both inclusive, either may be left out) or ``A``: the run's frames in that range."""
    if not available:
        raise InputError("the run directory holds no particle frames (frames/frame_NNNNN.ply)")
    if text is None:
        return available
    parts = text.split(":")
    try:
        if len(parts) > 2:
            raise ValueError
        bounds = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise InputError(f"--frames {text!r}: expected A:B, A: , :B or A with whole frame numbers, e.g. 0:20") from None
    first = bounds[0] if bounds[0] is not None else available[0]
    last = bounds[-1] if bounds[-1] is not None else available[-1]
    if first < 0 or last < 0:
        raise InputError(f"--frames {text!r}: frame numbers are 0 or more")
    if first > last:
        raise InputError(f"--frames {text!r}: the first frame {first} is after the last {last}")
    chosen = [f for f in available if first <= f <= last]
    if not chosen:
        raise InputError(f"--frames {text!r}: the run has no frame in {first}..{last} "
                         f"(it has {available[0]}..{available[-1]})")
    return chosen


def _export_one(plan: ExportPlan, run_dir: Path, frame: int, time: float) -> int:
    particles = frame_from_ply(run_dir / "frames" / f"frame_{frame:05d}.ply", frame, time)
    colliders = collider_meshes(run_dir, frame) if "usd" in plan.formats else []
    plan.write_frame(particles, colliders)
    return frame


def _single_threaded_worker() -> None:
    # Each worker process takes one frame; splashsurf's own threads would only compete with the others.
    os.environ["RAYON_NUM_THREADS"] = "1"


def export_run(run_dir, formats, surface: bool = False, frames: str | None = None, jobs: int | None = None,
               smoothing_iterations: int = 0, decimate: bool = False, progress=None) -> ExportPlan:
    """Write ``formats`` for the frames of a finished (or running) run directory, ``jobs`` frames at a time."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from ..scene import load_scene

    run_dir = Path(run_dir)
    scene_file = run_dir / "scene.resolved.toml"
    if not scene_file.is_file():
        raise InputError(f"{run_dir} has no scene.resolved.toml: not a rheompm run directory")
    formats = check_formats(formats, "--format")
    if "ply" in formats:
        raise InputError("--format ply: the run's particle frames are PLY already; surfaces as PLY: --surface")
    surface = surface or "obj" in formats
    scene = load_scene(scene_file)
    plan = plan_for_scene(scene, run_dir, formats, surface, smoothing_iterations, decimate)
    available = run_frames(run_dir)
    chosen = parse_frame_range(frames, sorted(available))
    plan.prepare()
    times = frame_times(run_dir, plan.fps)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(chosen)))
    if jobs == 1:
        for done, frame in enumerate(chosen, 1):
            _export_one(plan, run_dir, frame, times[frame])
            if progress:
                progress(done, len(chosen), frame)
    else:
        # spawn: forking a process whose splashsurf or OpenMP threads are running can deadlock the child.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=context, initializer=_single_threaded_worker) as pool:
            futures = [pool.submit(_export_one, plan, run_dir, f, times[f]) for f in chosen]
            for done, future in enumerate(as_completed(futures), 1):
                frame = future.result()
                if progress:
                    progress(done, len(chosen), frame)
    plan.finish({f: times[f] for f in available if f in times})
    return plan
