"""Running a scene into an output directory: frames, diagnostics, previews, checkpoints, resume.

Layout of DIR (docs/outputs.md): frames/frame_NNNNN.ply, diagnostics.csv, scene.resolved.toml,
run.json, preview/frame_NNNNN.png, preview.mp4, checkpoints/checkpoint_NNNNN.npz; with output.formats
and output.surface also the files of export.py (VTK, USD, surfaces).
"""
from __future__ import annotations

import json
import math
import shlex
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.checkpoint import list_checkpoints, load_checkpoint, save_checkpoint
from ..geometry.colliders import preview_solids, surfaces_ply
from ..errors import InputError, OutputError
from ..io.export import plan_for_scene
from ..io import DiagnosticsCSV, atomic_write, write_particles_ply, write_run_json
from ..io.frame import SYM6_COMPONENTS, frame_from_simulation
from ..io.run_lock import RunLock, remove_stale_temporaries
from .cpus import threads_for_work, usable_cpus
from .memory import check_fits, estimate_scene
from ..scene import load_scene
from ..scene.to_model import model_from_scene
from ..simulation import FrameStats, Simulation, set_threads

EXTRA_COLUMNS = ("clamped", "retries")
#: Thermal scenes add the fluid (I_s = 0) fraction of the particles and sum m c T.
THERMAL_COLUMNS = ("fluid_fraction", "heat")
#: The semi-implicit schemes add the frame's CG iterations (summed over its steps) and the largest final residual.
IMPLICIT_COLUMNS = ("linear_iterations", "linear_residual_max")
COLOR_LABELS = {"speed": "speed [m/s]", "height": "height [m]", "pressure": "pressure [Pa]",
                "stress_norm": "|viscous stress| [Pa]", "J": "J = V/V0", "material": "material",
                "temperature": "temperature", "phase": "phase (1 solid, 0 fluid)"}


@dataclass
class RunSummary:
    out_dir: Path
    frames: int
    sim_time: float
    wall_s: float
    substeps: int
    particles: int
    clamped: int
    previews: bool
    retries: int = 0  # failed steps retried at half the step size
    formats: tuple[str, ...] = ("ply",)
    surfaces: bool = False
    linear_iterations: int = 0  # semi-implicit schemes: CG iterations over the run
    linear_residual_max: float = 0.0

    @property
    def particle_steps_per_s(self) -> float:
        return self.particles * self.substeps / self.wall_s if self.wall_s > 0 else 0.0


def frame_attributes(sim: Simulation, names) -> dict[str, np.ndarray]:
    """Scalar per-particle attributes for frame files and previews."""
    p = sim.particles
    out = {}
    for name in names:
        if name in ("x", "v"):
            continue
        if name == "pressure":
            out[name] = p["pressure"]
        elif name == "J":
            out[name] = p["J"]
        elif name == "material":
            out[name] = p["material"]
        elif name == "temperature":
            out[name] = p["T"]
        elif name == "phase":
            out[name] = sim.phase()
        elif name == "stress_norm":
            s = p["sigma_l"] + p["sigma_nl"]
            out[name] = np.sqrt(np.sum(s[:, :3] ** 2, axis=1) + 2.0 * np.sum(s[:, 3:] ** 2, axis=1))
        elif name in ("sigma_l", "sigma_nl", "stress"):  # six columns, name_xx ... name_yz
            s = p["sigma_l"] + p["sigma_nl"] if name == "stress" else p[name]
            out.update({f"{name}_{c}": s[:, k] for k, c in enumerate(SYM6_COMPONENTS)})
        else:
            raise InputError(f"output.attributes: unknown attribute {name!r}")
    out["id"] = p["id"]
    return out


def _refuse_existing_run(out: Path) -> None:
    if list_checkpoints(out / "checkpoints"):
        raise InputError(f"{out} already holds a run; use `rheompm resume {out}` or choose another --out")
    if (out / "diagnostics.csv").exists():
        raise InputError(f"{out} holds a run that stopped before its first checkpoint (nothing to resume); "
                         "delete it or choose another --out")


def check_frames(frames: int | None, scene_frames: int, frame_dt: float, start_frame: int = 0) -> None:
    """--frames counts frames in all: at least 1 and past the frame the run is at. Beyond the scene's
    end the run goes on past time.end (emitters stay off after their end): a warning says so."""
    if frames is None:
        return
    if frames < 1:
        raise InputError(f"--frames {frames}: must be >= 1 (frames in all, not counting frame 0)")
    if frames <= start_frame:
        raise InputError(f"--frames {frames}: the run is already at frame {start_frame}; give more frames")
    if frames > scene_frames:
        warnings.warn(f"--frames {frames} simulates to t = {frames * frame_dt:.4g} s, past the scene's end "
                      f"(time.end = {scene_frames * frame_dt:.4g} s, {scene_frames} frames); emitters stop at "
                      "their end as usual", stacklevel=3)


def recorded_threads(out: Path) -> tuple[int | None, bool]:
    """The thread count run.json recorded, capped at the CPUs usable now (None if unknown), and whether
    the run fitted it to its particle count (the user chose no --threads)."""
    try:
        info = json.loads((out / "run.json").read_text())
        threads = info["threads"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, False
    fit = info.get("threads_fit_to_work") is True
    return (min(int(threads), usable_cpus()) if isinstance(threads, int) and threads >= 1 else None), fit


class Run:
    """One output directory and the simulation writing into it."""

    def __init__(self, scene, out_dir: Path, sim: Simulation, scene_toml: str):
        self.scene = scene
        self.out = Path(out_dir)
        self.sim = sim
        sim.undo_dir = self.out  # undo by replay spills its snapshot next to the run's files
        self.scene_toml = scene_toml
        self.frames_dir = self.out / "frames"
        self.preview_dir = self.out / "preview"
        self.checkpoint_dir = self.out / "checkpoints"
        self.diagnostics: DiagnosticsCSV | None = None
        output = scene.output
        extra_formats = [f for f in output.formats if f != "ply"]
        # Formats beyond PLY and surfaces go through export.py, like `rheompm export`.
        self.export = plan_for_scene(scene, self.out, extra_formats, output.surface, output.surface_smoothing) \
            if extra_formats or output.surface else None
        self._lock = None
        self.thread_cap: int | None = None  # set: fit the thread count to the work each frame
        self.memory = None  # (MemoryEstimate, available bytes or None), set by start and resume
        self.extra_columns = (EXTRA_COLUMNS + (THERMAL_COLUMNS if sim.thermal else ())
                              + (IMPLICIT_COLUMNS if sim.model.implicit else ()))
        # Fixed colour scale for speed previews: the fastest initial body or a fall across the domain.
        g = float(np.linalg.norm(sim.model.gravity))
        v0 = max([float(np.linalg.norm(b.velocity)) for b in sim.model.bodies]
                 + [e.max_speed for e in sim.model.emitters], default=0.0)
        self._speed_scale = max(v0, math.sqrt(2.0 * g * max(sim.model.size)), 1e-6)
        temps = [b.temperature for b in sim.model.bodies] + [e.temperature for e in sim.model.emitters]
        temps += [w["temperature"] for w in sim.model.boundaries if "temperature" in w]
        if sim.thermal and sim.model.thermal["surface_h"] > 0:
            temps.append(sim.model.thermal["ambient_T"])
        lo_t, hi_t = min(temps), max(temps)
        self._temperature_scale = (lo_t, hi_t if hi_t > lo_t else lo_t + 1.0)

    # ---- creation ----------------------------------------------------------------------------------
    @classmethod
    def start(cls, scene_path, out_dir, overrides=None, command=None, threads=None,
              allow_large_memory: bool = False, frames: int | None = None, fit_threads: bool = False) -> "Run":
        """Validate everything (``frames``: the --frames the run will go to), then lock DIR and write
        frame 0 and the first checkpoint. Nothing is written to DIR before the scene, the memory
        estimate and the particles are known to be good. ``threads`` may be a callable choosing the
        count (rheompm.runtime.cpus.choose_threads), called once the scene is known to be valid.
        ``fit_threads``: ``threads`` is a cap (the user chose none); each frame uses as many of them as
        its particle count is worth (rheompm.runtime.cpus.threads_for_work)."""
        scene = load_scene(scene_path, overrides)
        out = Path(out_dir)
        _refuse_existing_run(out)
        check_frames(frames, max(1, math.ceil(scene.time.end * scene.time.fps - 1e-9)), 1.0 / scene.time.fps)
        estimate = estimate_scene(scene)
        available = check_fits(estimate, allow_large_memory)
        used = set_threads(threads() if callable(threads) else threads)
        sim = Simulation.from_model(model_from_scene(scene))
        run = cls(scene, out, sim, scene.resolved_toml())
        run.thread_cap = used if fit_threads else None
        run.fit_threads_to_work()
        if run.export:
            run.export.check_libraries()
        run.memory = (estimate, available)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"cannot create the output directory {out}: {err.strerror}; choose another --out") from None
        run._lock = RunLock.acquire(out)
        _refuse_existing_run(out)  # again under the lock: another run may have started meanwhile
        remove_stale_temporaries(out)
        try:
            for d in (run.frames_dir, run.checkpoint_dir) + ((run.preview_dir,) if scene.output.preview else ()):
                d.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"cannot create the output directory {out}: {err.strerror}; choose another --out") from None
        if run.export:
            run.export.prepare()
        atomic_write(out / "scene.resolved.toml", run.scene_toml)
        write_run_json(out / "run.json", command or sys.argv, used,
                       extra=dict(threads_fit_to_work=fit_threads, particles=sim.num_particles,
                                  nodes=list(sim.solver.nodes), dx=sim.model.dx,
                                  memory_estimate_bytes=estimate.bytes))
        run.diagnostics = DiagnosticsCSV(out / "diagnostics.csv", run.extra_columns)
        run._write_frame(FrameStats(0, 0.0, 0, 0.0, 0.0, 0), 0.0)
        save_checkpoint(sim, run.checkpoint_dir)
        return run

    @classmethod
    def resume(cls, out_dir, threads=None, allow_large_memory: bool = False, frames: int | None = None) -> "Run":
        """Lock DIR, remove what killed writes left, and continue from the newest valid checkpoint.
        ``threads`` None: the thread count the run recorded in run.json (else OpenMP's default)."""
        out = Path(out_dir)
        scene_file = out / "scene.resolved.toml"
        if not scene_file.exists():
            raise InputError(f"{out} has no scene.resolved.toml: not a rheompm run directory")
        checkpoints = list_checkpoints(out / "checkpoints")
        if not checkpoints:
            raise InputError(f"{out}/checkpoints holds no checkpoint to resume from")
        scene = load_scene(scene_file)
        estimate = estimate_scene(scene)
        available = check_fits(estimate, allow_large_memory)
        lock = RunLock.acquire(out)
        remove_stale_temporaries(out)
        recorded, fit = recorded_threads(out)
        used = set_threads(threads if threads is not None else recorded)
        sim = Simulation(model_from_scene(scene))
        checkpoints = list_checkpoints(out / "checkpoints")  # as the lock found them
        damaged = []
        for i, path in enumerate(reversed(checkpoints)):  # a damaged newest file falls back to the one before
            try:
                load_checkpoint(sim, path)
                break
            except InputError as err:
                if i == len(checkpoints) - 1:
                    raise InputError(f"{err}; no older checkpoint in {out}/checkpoints is readable either, so the "
                                     "run cannot be resumed: run it again into another --out") from None
                print(f"rheompm: warning: {err}; trying the previous checkpoint", file=sys.stderr)
                damaged.append(path)
        check_frames(frames, sim.model.num_frames, sim.model.frame_dt, sim.frame)
        for path in damaged:  # out of the way of the checkpoints this run writes, kept for inspection
            path.rename(path.with_name(path.name + ".damaged"))
        run = cls(scene, out, sim, scene_file.read_text())
        run.thread_cap = used if threads is None and fit else None
        run.fit_threads_to_work()
        if run.export:
            run.export.prepare()
        run._lock = lock
        run.memory = (estimate, available)
        run.diagnostics = DiagnosticsCSV.resume(out / "diagnostics.csv", sim.frame, run.extra_columns)
        return run

    def close(self) -> None:
        """Release DIR's lock (also done when the Run is garbage-collected or the process ends)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def interrupted_hint(self, frames: int | None = None) -> str:
        """How to go on after an interruption: the exact resume command, or why there is none."""
        checkpoints = list_checkpoints(self.checkpoint_dir)
        if not checkpoints:
            return f"no checkpoint was written yet: delete {self.out} and run again"
        newest = int(checkpoints[-1].stem.split("_")[-1])
        frames_arg = f" --frames {frames}" if frames is not None else ""
        return (f"the checkpoint of frame {newest} is complete; continue with: "
                f"rheompm resume {shlex.quote(str(self.out))}{frames_arg}")

    # ---- the frame loop ----------------------------------------------------------------------------
    def run_to(self, last_frame: int | None = None, progress=None) -> RunSummary:
        total = self.sim.model.num_frames if last_frame is None else int(last_frame)
        every = self.scene.output.checkpoint_every
        wall0, substeps, clamped, retries, first = time.perf_counter(), 0, 0, 0, self.sim.frame
        iterations, residual = 0, 0.0
        while self.sim.frame < total:
            t0 = time.perf_counter()
            self.fit_threads_to_work()  # emitters add particles
            stats = self.sim.advance_frame()
            substeps += stats.substeps
            clamped += stats.clamped
            retries += stats.retries
            iterations += stats.linear_iterations
            residual = max(residual, stats.linear_residual_max)
            self._write_frame(stats, time.perf_counter() - t0)
            if (every and self.sim.frame % every == 0) or self.sim.frame == total:
                save_checkpoint(self.sim, self.checkpoint_dir)
            if progress is not None:
                progress(self, stats, first, total, time.perf_counter() - wall0)
        if self.scene.output.preview:
            self.write_video()
        if self.export:
            self.export.finish(self._written_times(), stitch_usd=True)
        return RunSummary(self.out, self.sim.frame - first, self.sim.time, time.perf_counter() - wall0, substeps,
                          self.sim.num_particles, clamped, self.scene.output.preview, retries,
                          tuple(self.scene.output.formats), self.scene.output.surface, iterations, residual)

    def fit_threads_to_work(self) -> None:
        """With a thread cap (no --threads given), use as many threads as the particle count is worth."""
        if self.thread_cap is not None:
            set_threads(threads_for_work(self.sim.num_particles, self.thread_cap))

    def _write_frame(self, stats: FrameStats, wall_s: float) -> None:
        sim, output = self.sim, self.scene.output
        diag = sim.diagnostics()
        row = dict(frame=stats.frame, t=stats.t, substeps=stats.substeps,
                   dt_min=stats.dt_min if stats.substeps else 0.0, dt_max=stats.dt_max, wall_s=wall_s,
                   clamped=stats.clamped, retries=stats.retries, **diag)
        if sim.model.implicit:
            row.update(linear_iterations=stats.linear_iterations, linear_residual_max=stats.linear_residual_max)
        if sim.thermal:
            phase = sim.phase()  # empty before an emitter's first particle: count that as no fluid
            row.update(fluid_fraction=1.0 - float(phase.mean()) if len(phase) else 0.0, heat=sim.total_heat())
        self.diagnostics.append(row)
        if stats.frame % output.frame_stride != 0:
            return
        p = sim.particles
        if "ply" in output.formats:
            scalars = frame_attributes(sim, output.attributes)
            write_particles_ply(self.frames_dir / f"frame_{stats.frame:05d}.ply", p["x"],
                                p["v"] if "v" in output.attributes else None, scalars)
        colliders = sim.model.colliders
        if colliders and (stats.frame == 0 or any(c.motion.moves for c in colliders)):
            atomic_write(self.frames_dir / f"colliders_{stats.frame:05d}.ply", surfaces_ply(colliders, sim.time))
        surface = None
        if self.export:
            meshes = [(c.world_surface(sim.time), c.surface_faces) for c in colliders]
            surface = self.export.write_frame(frame_from_simulation(sim), meshes)
            self.export.finish(self._written_times(), stitch_usd=False)  # the .pvd lists every frame so far
        if output.preview:
            self.write_preview(stats.frame, surface)

    def _written_times(self) -> dict[int, float]:
        """Frame -> time of the frames this run has written (diagnostics rows kept after a resume)."""
        return {int(row["frame"]): float(row["t"]) for row in self.diagnostics.rows}

    def write_preview(self, frame: int, surface=None) -> Path:
        """The frame's picture: the reconstructed surface when there is one, else the particles as splats."""
        from ..render import render_particles

        sim, output = self.sim, self.scene.output
        p = sim.particles
        color = output.preview_color
        vmin = vmax = categories = None
        if color == "speed":
            values, vmin, vmax = np.linalg.norm(p["v"], axis=1), 0.0, self._speed_scale
        elif color == "height":
            values = p["x"][:, 1]
        else:
            values = frame_attributes(sim, [color])[color]
            if color == "material":
                vmin, vmax = 0.0, max(1.0, len(sim.model.materials) - 1.0)
                categories = {k: m.name for k, m in enumerate(sim.model.materials)}
            elif color == "phase":
                vmin, vmax = 0.0, 1.0
                categories = {0: "fluid", 1: "solid"}
            elif color == "temperature":  # fixed scale: the scene's initial and wall temperatures
                vmin, vmax = self._temperature_scale
        lo = np.asarray(sim.model.origin)
        path = self.preview_dir / f"frame_{frame:05d}.png"
        solids = preview_solids(sim.model.colliders, sim.time, 0.5 * sim.model.dx) if sim.model.colliders else None
        render_particles(path, p["x"], values, lo, lo + np.asarray(sim.model.size), vmin=vmin, vmax=vmax,
                         size=tuple(output.preview_resolution), title=f"t = {sim.time:.3f} s   frame {frame}",
                         label=COLOR_LABELS.get(color, color), solids=solids,
                         surface=None if surface is None else (surface.vertices, surface.triangles),
                         categories=categories)
        return path

    def write_video(self) -> Path | None:
        from ..render import write_mp4

        pngs = sorted(self.preview_dir.glob("frame_*.png"))
        if len(pngs) < 2:
            return None
        fps = min(self.scene.time.fps / self.scene.output.frame_stride, 60.0)
        path = self.out / "preview.mp4"
        write_mp4(pngs, path, fps)
        return path
