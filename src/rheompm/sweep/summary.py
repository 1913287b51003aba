"""DIR/summary.csv (one row per variant, metrics from its diagnostics.csv and final checkpoint) and
DIR/contact_sheet.png (the variants' previews at chosen times, one row per variant)."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..io.checkpoint import list_checkpoints
from ..io import atomic_path, atomic_write
from .plan import Variant, toml_value
from .task import read_state

#: Metrics per variant. Heights and spreads in m from the particle positions of the final checkpoint:
#: final_height = highest particle above the domain's floor (origin y), final_spread = largest horizontal
#: extent (x or z) of the particles; volume_change = V_final / V_0 - 1 from diagnostics; max_speed [m/s] the
#: largest over all frames; wall_s and steps summed over frames (resumed frames count once).
METRICS = ("frames", "t", "particles", "final_height", "final_spread", "volume_change", "max_speed", "wall_s",
           "steps")


def variant_metrics(run_dir: Path, origin_y: float) -> dict:
    out = {k: math.nan for k in METRICS}
    try:
        with open(run_dir / "diagnostics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        return out
    if not rows:
        return out
    col = lambda name: np.array([float(r[name]) for r in rows])  # noqa: E731
    volume = col("volume")
    out.update(frames=int(col("frame")[-1]), t=float(col("t")[-1]), particles=int(col("particles")[-1]),
               volume_change=float(volume[-1] / volume[0] - 1) if volume[0] > 0 else math.nan,
               max_speed=float(col("max_speed").max()), wall_s=float(col("wall_s").sum()),
               steps=int(col("substeps").sum()))
    checkpoints = list_checkpoints(run_dir / "checkpoints")
    if checkpoints:
        with np.load(checkpoints[-1]) as data:
            x = data["x"]
        if len(x):
            out["final_height"] = float(x[:, 1].max() - origin_y)
            out["final_spread"] = float(max(np.ptp(x[:, 0]), np.ptp(x[:, 2])))
    return out


def write_summary(path: Path, variants: list[Variant], out_dir: Path, origin_y: dict, outcomes: dict) -> list[dict]:
    paths = list(variants[0].varied) if variants else []
    rows = []
    for v in variants:
        state = read_state(out_dir / v.name) or {}
        outcome = outcomes.get(v.name, {})
        status = outcome.get("status") or ("complete" if state.get("complete") else "incomplete")
        row = {"variant": v.name, **{p: toml_value(v.varied[p]) for p in paths}, "status": status,
               **variant_metrics(out_dir / v.name, origin_y[v.name]),
               "error": outcome.get("error", state.get("error", ""))}
        rows.append(row)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=["variant", *paths, "status", *METRICS, "error"], lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: repr(v) if isinstance(v, float) else v for k, v in r.items()} for r in rows)
    atomic_write(path, text.getvalue())
    return rows


def contact_sheet(path: Path, variants: list[Variant], out_dir: Path, fps: dict, times: list[float] | None
                  ) -> Path | None:
    """Previews nearest to ``times`` (s; default: the first, middle and last preview), one row per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.image import imread

    if not variants:
        return None
    previews = {v.name: {int(p.stem.split("_")[1]): p for p in (out_dir / v.name / "preview").glob("frame_*.png")}
                for v in variants}
    columns = len(times) if times else 3
    fig, axes = plt.subplots(len(variants), columns, figsize=(2.6 * columns, 2.1 * len(variants)),
                             dpi=100, squeeze=False)
    shown = 0
    for i, v in enumerate(variants):
        have = previews[v.name]
        last = max(have, default=0)
        wanted = [round(t * fps[v.name]) for t in times] if times else [0, last // 2, last]
        for j, frame in enumerate(wanted):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if have:
                near = min(have, key=lambda k: abs(k - frame))
                ax.imshow(imread(have[near]))
                shown += 1
                ax.set_title(f"t = {near / fps[v.name]:.3g} s", fontsize=7)
            else:
                ax.text(0.5, 0.5, "no preview", ha="center", va="center", transform=ax.transAxes, fontsize=8)
            if j == 0:
                ax.set_ylabel(v.name, fontsize=7)
    if not shown:
        plt.close(fig)
        return None
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
