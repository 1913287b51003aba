"""Running a scene into an output directory: frames, diagnostics, previews, checkpoints, resume.

Layout of DIR (docs/outputs.md): frames/frame_NNNNN.ply, diagnostics.csv, scene.resolved.toml,
run.json, preview/frame_NNNNN.png, preview.mp4, checkpoints/checkpoint_NNNNN.npz.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checkpoint import list_checkpoints, load_checkpoint, save_checkpoint
from .colliders import preview_solids, surfaces_ply
from .errors import InputError
from .io import DiagnosticsCSV, atomic_write, write_particles_ply, write_run_json
from .scene import load_scene
from .scene_model import model_from_scene
from .simulation import FrameStats, Simulation, set_threads

EXTRA_COLUMNS = ("clamped",)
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
        else:
            raise InputError(f"output.attributes: unknown attribute {name!r}")
    out["id"] = p["id"]
    return out


class Run:
    """One output directory and the simulation writing into it."""

    def __init__(self, scene, out_dir: Path, sim: Simulation, scene_toml: str):
        self.scene = scene
        self.out = Path(out_dir)
        self.sim = sim
        self.scene_toml = scene_toml
        self.frames_dir = self.out / "frames"
        self.preview_dir = self.out / "preview"
        self.checkpoint_dir = self.out / "checkpoints"
        self.diagnostics: DiagnosticsCSV | None = None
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
    def start(cls, scene_path, out_dir, overrides=None, command=None, threads=None) -> "Run":
        scene = load_scene(scene_path, overrides)
        out = Path(out_dir)
        if list_checkpoints(out / "checkpoints") or (out / "diagnostics.csv").exists():
            raise InputError(f"{out} already holds a run; use `rheompm resume {out}` or choose another --out")
        used = set_threads(threads)
        sim = Simulation.from_model(model_from_scene(scene))
        run = cls(scene, out, sim, scene.resolved_toml())
        try:
            for d in (run.frames_dir, run.checkpoint_dir) + ((run.preview_dir,) if scene.output.preview else ()):
                d.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"cannot create the output directory {out}: {err.strerror}; choose another --out") from None
        atomic_write(out / "scene.resolved.toml", run.scene_toml)
        write_run_json(out / "run.json", command or sys.argv, used,
                       extra=dict(particles=sim.num_particles, nodes=list(sim.solver.nodes), dx=sim.model.dx))
        run.diagnostics = DiagnosticsCSV(out / "diagnostics.csv", run.extra_columns)
        run._write_frame(FrameStats(0, 0.0, 0, 0.0, 0.0, 0), 0.0)
        save_checkpoint(sim, run.checkpoint_dir)
        return run

    @classmethod
    def resume(cls, out_dir, threads=None) -> "Run":
        out = Path(out_dir)
        scene_file = out / "scene.resolved.toml"
        if not scene_file.exists():
            raise InputError(f"{out} has no scene.resolved.toml: not a rheompm run directory")
        checkpoints = list_checkpoints(out / "checkpoints")
        if not checkpoints:
            raise InputError(f"{out}/checkpoints holds no checkpoint to resume from")
        set_threads(threads)
        scene = load_scene(scene_file)
        sim = Simulation(model_from_scene(scene))
        for i, path in enumerate(reversed(checkpoints)):  # a damaged newest file falls back to the one before
            try:
                load_checkpoint(sim, path)
                break
            except InputError as err:
                if i == len(checkpoints) - 1:
                    raise
                print(f"rheompm: warning: {err}; trying the previous checkpoint", file=sys.stderr)
        run = cls(scene, out, sim, scene_file.read_text())
        run.diagnostics = DiagnosticsCSV.resume(out / "diagnostics.csv", sim.frame, run.extra_columns)
        return run

    # ---- the frame loop ----------------------------------------------------------------------------
    def run_to(self, last_frame: int | None = None, progress=None) -> RunSummary:
        total = self.sim.model.num_frames if last_frame is None else int(last_frame)
        every = self.scene.output.checkpoint_every
        wall0, substeps, clamped, first = time.perf_counter(), 0, 0, self.sim.frame
        iterations, residual = 0, 0.0
        while self.sim.frame < total:
            t0 = time.perf_counter()
            stats = self.sim.advance_frame()
            substeps += stats.substeps
            clamped += stats.clamped
            iterations += stats.linear_iterations
            residual = max(residual, stats.linear_residual_max)
            self._write_frame(stats, time.perf_counter() - t0)
            if (every and self.sim.frame % every == 0) or self.sim.frame == total:
                save_checkpoint(self.sim, self.checkpoint_dir)
            if progress is not None:
                progress(self, stats, first, total, time.perf_counter() - wall0)
        if self.scene.output.preview:
            self.write_video()
        return RunSummary(self.out, self.sim.frame - first, self.sim.time, time.perf_counter() - wall0, substeps,
                          self.sim.num_particles, clamped, self.scene.output.preview, iterations, residual)

    def _write_frame(self, stats: FrameStats, wall_s: float) -> None:
        sim, output = self.sim, self.scene.output
        diag = sim.diagnostics()
        row = dict(frame=stats.frame, t=stats.t, substeps=stats.substeps,
                   dt_min=stats.dt_min if stats.substeps else 0.0, dt_max=stats.dt_max, wall_s=wall_s,
                   clamped=stats.clamped, **diag)
        if sim.model.implicit:
            row.update(linear_iterations=stats.linear_iterations, linear_residual_max=stats.linear_residual_max)
        if sim.thermal:
            phase = sim.phase()  # empty before an emitter's first particle: count that as no fluid
            row.update(fluid_fraction=1.0 - float(phase.mean()) if len(phase) else 0.0, heat=sim.total_heat())
        self.diagnostics.append(row)
        if stats.frame % output.frame_stride != 0:
            return
        p = sim.particles
        scalars = frame_attributes(sim, output.attributes)
        write_particles_ply(self.frames_dir / f"frame_{stats.frame:05d}.ply", p["x"],
                            p["v"] if "v" in output.attributes else None, scalars)
        colliders = sim.model.colliders
        if colliders and (stats.frame == 0 or any(c.motion.moves for c in colliders)):
            atomic_write(self.frames_dir / f"colliders_{stats.frame:05d}.ply", surfaces_ply(colliders, sim.time))
        if output.preview:
            self.write_preview(stats.frame)

    def write_preview(self, frame: int) -> Path:
        from .render import render_particles

        sim, output = self.sim, self.scene.output
        p = sim.particles
        color = output.preview_color
        vmin = vmax = None
        if color == "speed":
            values, vmin, vmax = np.linalg.norm(p["v"], axis=1), 0.0, self._speed_scale
        elif color == "height":
            values = p["x"][:, 1]
        else:
            values = frame_attributes(sim, [color])[color]
            if color == "material":
                vmin, vmax = 0.0, max(1.0, len(sim.model.materials) - 1.0)
            elif color == "phase":
                vmin, vmax = 0.0, 1.0
            elif color == "temperature":  # fixed scale: the scene's initial and wall temperatures
                vmin, vmax = self._temperature_scale
        lo = np.asarray(sim.model.origin)
        path = self.preview_dir / f"frame_{frame:05d}.png"
        solids = preview_solids(sim.model.colliders, sim.time, 0.5 * sim.model.dx) if sim.model.colliders else None
        render_particles(path, p["x"], values, lo, lo + np.asarray(sim.model.size), vmin=vmin, vmax=vmax,
                         size=tuple(output.preview_resolution), title=f"t = {sim.time:.3f} s   frame {frame}",
                         label=COLOR_LABELS.get(color, color), solids=solids)
        return path

    def write_video(self) -> Path | None:
        from .render import write_mp4

        pngs = sorted(self.preview_dir.glob("frame_*.png"))
        if len(pngs) < 2:
            return None
        fps = min(self.scene.time.fps / self.scene.output.frame_stride, 60.0)
        path = self.out / "preview.mp4"
        write_mp4(pngs, path, fps)
        return path
