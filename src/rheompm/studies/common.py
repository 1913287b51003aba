"""What every study shares: the output folder (CSV, PNG, summary.json, all written atomically) and
loading a scene file of scenes/ with overrides that may reach into its material list."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import atomic_path, atomic_write
from ..io.run_info import run_info
from ..scene import apply_overrides, scene_from_dict
from ..scene.library import scenes_dir, shipped_scene
from ..simulation import Simulation
from ..io.tomlread import tomllib


def load_scene_dict(name: str, overrides: dict | None = None, material: dict | None = None) -> dict:
    """A scene of scenes/ as plain data; ``material`` updates every material (materials are a list, which
    dotted overrides cannot address). Previews are off: the studies measure, they do not render."""
    with open(shipped_scene(name), "rb") as f:
        data = tomllib.load(f)
    data = apply_overrides(data, {**(overrides or {}), "output.preview": False})
    for mat in data["materials"]:
        mat.update(material or {})
    return data


def make_simulation(data: dict, source: str = "study") -> Simulation:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # preset warnings (e.g. alpha outside 0..1) are the scene's business
        # Study scenes are shipped scenes or generated ones without files: relative mesh paths are scenes/'s.
        return Simulation.from_scene(scene_from_dict(data, source, base_dir=scenes_dir()))


def finite(value):
    """JSON has no NaN/inf: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, np.generic):
        return finite(value.item())
    return value


class StudyOutput:
    """The folder one study writes: CSV tables, PNG plots and summary.json (measured numbers + machine)."""

    def __init__(self, out_dir, name: str, quick: bool, threads: int, command: list[str]):
        self.dir = Path(out_dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"cannot create output directory {self.dir}: {err.strerror}") from None
        self.name, self.quick, self.threads, self.command = name, quick, threads, command
        self.files: list[str] = []
        self.started = time.perf_counter()

    def write_csv(self, filename: str, columns: list[str], rows) -> None:
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([f"{v:.9g}" if isinstance(v, (float, np.floating)) else v for v in row])
        atomic_write(self.dir / filename, buf.getvalue())
        self.files.append(filename)

    @contextlib.contextmanager
    def figure(self, filename: str, ncols: int = 1, width: float = 5.5, height: float = 4.0, nrows: int = 1,
               legend_space: float = 0.0):
        """Yield (fig, axes): a row of axes, or with nrows > 1 their 2D array; ``legend_space``: the bottom
        fraction of the figure left free for a figure legend. The PNG is saved on exit at a resolution that
        keeps it small (< 200 KB)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows), squeeze=False)
        try:
            yield fig, axes[0] if nrows == 1 else axes
            fig.tight_layout(rect=(0.0, legend_space, 1.0, 1.0))
            with atomic_path(self.dir / filename, suffix=".png") as tmp:
                fig.savefig(tmp, dpi=90, format="png")
        finally:
            plt.close(fig)
        self.files.append(filename)

    def write_summary(self, result: dict) -> dict:
        summary = {
            "study": self.name,
            "quick": self.quick,
            "wall_s": round(time.perf_counter() - self.started, 2),
            "machine": run_info(self.command, self.threads),
            "files": self.files + ["summary.json"],
            **result,
        }
        atomic_write(self.dir / "summary.json", json.dumps(finite(summary), indent=2, default=str) + "\n")
        return summary
