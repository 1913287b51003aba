"""Checkpoints: every particle array and the stepper's own state, enough to continue a run
bit-identically. One compressed .npz per checkpoint, written atomically and fsync'ed."""
from __future__ import annotations

import json
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .. import __version__, _core
from ..errors import InputError
from . import atomic_open
from ..simulation import Simulation

# 2 added T and T_rate: format 1 files (no heat transfer) load with T = T' = 0. 3 added q_nl and
# q_nl_rate: format 2 files load with q_NL = 0, which is their state (format 2 scenes could not have
# F_T < 1 with tau > 0, so q_NL was zero or algebraic and had no history). 4 added the emitters' state
# (particles inserted by each, next particle id): older files had no emitters, and next id = max id + 1.
# 5 records the core's scalar type and the code version, and a file that does not match is refused
# (older files were written by double cores: the single-precision option never passed the tests).
# 6 added C, the APIC affine velocity: older files load with C = 0 (their runs used PIC/FLIP).
FORMAT = 6
ADDED_IN = {"T": 2, "T_rate": 2, "q_nl": 3, "q_nl_rate": 3, "C": 6}
_NAME = re.compile(r"checkpoint_(\d{5,})\.npz$")


def checkpoint_path(directory: Path, frame: int) -> Path:
    return Path(directory) / f"checkpoint_{frame:05d}.npz"


def save_checkpoint(sim: Simulation, directory: Path, keep: int = 2) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    meta = dict(
        format=FORMAT, frame=sim.frame, time=sim.time, steps=int(sim.solver.steps),
        last_max_speed=sim.last_max_speed, last_sound_speed=sim.last_sound_speed, speed_limit=sim.speed_limit,
        emitted=list(sim.emitted), next_id=sim.next_id, last_max_accel=sim.last_max_accel,
        last_affine_isolation=sim.last_affine_isolation,
        scalar=scalar_type(sim), code_version=__version__,
    )
    # The views themselves, not copies: numpy serializes one array at a time (arrays the scene does not
    # carry are zero-strided views of one zero, streamed in chunks), so a checkpoint costs about one
    # array's copy of memory instead of every array's.
    arrays = sim.particles
    path = checkpoint_path(directory, sim.frame)
    with atomic_open(path, "wb", fsync=True) as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    for old in list_checkpoints(directory)[:-keep]:
        old.unlink()
    return path


def scalar_type(sim: Simulation) -> str:
    """The core's floating-point type, as numpy names it (float64)."""
    return str(_core.scalar)


def check_build(path: Path, meta: dict, sim: Simulation) -> None:
    """A checkpoint continues a run bit-identically only with the scalar type and code that wrote it."""
    scalar = meta.get("scalar", "float64")
    if scalar != scalar_type(sim):
        raise InputError(f"{path}: the checkpoint holds {scalar} particle arrays and this rheompm core computes in "
                         f"{scalar_type(sim)}; resume it with the build that wrote it, or start the run again")
    version = meta.get("code_version")
    if version is not None and version != __version__:
        raise InputError(f"{path}: the checkpoint was written by rheompm {version} and this is rheompm {__version__}; "
                         f"a resume is bit-identical only with the same code: install rheompm {version} to "
                         "resume, or start the run again")


def list_checkpoints(directory: Path) -> list[Path]:
    found = [p for p in Path(directory).glob("checkpoint_*.npz") if _NAME.search(p.name)]
    return sorted(found, key=lambda p: int(_NAME.search(p.name).group(1)))


def load_checkpoint(sim: Simulation, path: Path) -> None:
    """Restore a checkpoint into a simulation built from the same model."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") not in range(1, FORMAT + 1):
                raise InputError(f"{path}: checkpoint format {meta.get('format')} is not 1 to {FORMAT}")
            check_build(path, meta, sim)
            if meta["format"] == 1 and sim.thermal:
                raise InputError(f"{path}: a format-1 checkpoint holds no temperatures, and this scene is thermal")
            n = len(data["mass"])
            sim.solver.resize(n)
            views = sim.particles
            for name in sim.carried_arrays:  # the others read as zeros (Simulation.carried_arrays)
                views[name][...] = 0 if meta["format"] < ADDED_IN.get(name, 1) else data[name]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise InputError(f"cannot read checkpoint {path}: damaged or truncated ({err})") from None
    sim.frame = int(meta["frame"])
    sim.time = float(meta["time"])
    sim.solver.steps = int(meta["steps"])
    sim.last_max_speed = meta["last_max_speed"]
    sim.last_sound_speed = meta["last_sound_speed"]
    sim.last_max_accel = float(meta.get("last_max_accel", 0.0))
    sim.last_affine_isolation = float(meta.get("last_affine_isolation", 0.0))
    sim.speed_limit = float(meta["speed_limit"])
    emitted = meta.get("emitted", [])
    if len(emitted) != len(sim.emitted):
        raise InputError(f"{path}: the checkpoint has {len(emitted)} emitter(s), the scene {len(sim.emitted)}")
    sim.emitted = [int(k) for k in emitted]
    sim.forget_replay()
    sim.next_id = int(meta["next_id"]) if "next_id" in meta else (int(views["id"].max()) + 1 if n else 0)
