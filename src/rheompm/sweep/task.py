"""One variant on a Dask worker: `rheompm run` (or `resume` where checkpoints exist) in a subprocess
(`python -m rheompm.sweep.child`, the rheompm command line), so a crash or a kill ends only that
subprocess; a variant killed by a signal is resumed from its last checkpoint (bit-identically, docs/outputs.md).

DIR/NAME/variant.json records the variant's overrides, its frame target and whether it is complete;
DIR/NAME/sweep.log collects the subprocesses' output. An exclusive lock on DIR/NAME/.sweep.lock, held by
the subprocess itself, keeps two writers out of one run directory (a task the scheduler restarted elsewhere
waits for a subprocess that outlived its worker). On Linux the subprocess also dies with its worker (child.py).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ..io.checkpoint import list_checkpoints
from ..io import atomic_write

#: Exit codes of `rheompm run` that mean the variant itself is bad (input, blow-up): not retried.
FINAL_CODES = (1, 2, 3)


def read_state(run_dir: Path) -> dict | None:
    try:
        return json.loads((Path(run_dir) / "variant.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


IDENTITY = ("scene", "overrides", "grid")


def is_complete(spec: dict) -> bool:
    """The variant's directory holds a finished run of this scene, overrides, grid and frame target."""
    state = read_state(Path(spec["dir"]))
    return bool(state and state.get("complete") and state.get("frames") == spec["frames"]
                and all(state.get(k) == spec[k] for k in IDENTITY))


def _state(spec: dict, **fields) -> str:
    return json.dumps({"name": spec["name"], **{k: spec[k] for k in IDENTITY}, "frames": spec["frames"], **fields},
                      indent=2) + "\n"


def worker_threads() -> int:
    """Cores of this machine per task slot of this Dask worker (1 outside a worker)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        from distributed import get_worker

        worker = get_worker()
        slots = getattr(getattr(worker, "state", worker), "nthreads", 1)
    except (ImportError, ValueError):
        slots = 1
    return max(1, cores // max(1, slots))


def run_variant(spec: dict) -> dict:
    """spec: name, dir, scene, overrides, set_args, grid, frames, threads, retries. Returns the outcome:
    name, status (complete, skipped, failed), attempts, resumed (bool), seconds, error."""
    run_dir, frames = Path(spec["dir"]), spec["frames"]
    if is_complete(spec):
        return {"name": spec["name"], "status": "skipped", "attempts": 0, "resumed": False, "seconds": 0.0,
                "error": ""}
    threads = spec["threads"] or worker_threads()
    run_dir.mkdir(parents=True, exist_ok=True)
    lock = open(run_dir / ".sweep.lock", "a+")
    t0, attempts, resumed, error = time.perf_counter(), 0, False, ""
    try:
        import fcntl

        fcntl.flock(lock, fcntl.LOCK_EX)  # waits for a subprocess of a dead worker, if one still runs
    except ImportError:
        fcntl = None
    try:
        if is_complete(spec):
            return {"name": spec["name"], "status": "skipped", "attempts": 0, "resumed": False, "seconds": 0.0,
                    "error": ""}
        state = read_state(run_dir)
        if state is not None and any(state.get(k) != spec[k] for k in IDENTITY):
            raise RuntimeError(f"{run_dir} holds a run of other settings "
                               f"({', '.join(f'{k} = {state.get(k)}' for k in IDENTITY)}); choose another --out")
        status = "failed"
        for attempt in range(1 + spec["retries"]):
            attempts += 1
            have = bool(list_checkpoints(run_dir / "checkpoints"))
            if not have:
                _clear(run_dir)  # started but not to its first checkpoint: start again
            atomic_write(run_dir / "variant.json", _state(spec, complete=False, attempts=attempts))
            command = [sys.executable, "-m", "rheompm.sweep.child", str(os.getpid())]
            if have:
                resumed = True
                command += ["resume", str(run_dir)]
            else:
                command += ["run", spec["scene"], "--out", str(run_dir), *spec["set_args"]]
                if spec["grid"] is not None:
                    command += ["--grid", str(spec["grid"])]
            command += ["--quiet", "--threads", str(threads)]
            if frames is not None:
                command += ["--frames", str(frames)]
            env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
            with open(run_dir / "sweep.log", "a") as log:
                log.write(f"$ {' '.join(command)}\n")
                log.flush()
                child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env,
                                         pass_fds=(lock.fileno(),))
                atomic_write(run_dir / ".sweep.pid", json.dumps({"worker_pid": os.getpid(), "pid": child.pid}))
                code = child.wait()
            if code == 0:
                status = "complete"
                break
            error = _tail(run_dir / "sweep.log")
            if code in FINAL_CODES:
                break
            error = f"killed by signal {-code}" if code < 0 else f"exit code {code}: {error}"
        atomic_write(run_dir / "variant.json", _state(spec, complete=status == "complete", attempts=attempts,
                                                     error="" if status == "complete" else error))
        return {"name": spec["name"], "status": status, "attempts": attempts, "resumed": resumed,
                "seconds": time.perf_counter() - t0, "error": "" if status == "complete" else error}
    finally:
        if fcntl is not None:
            fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()


def _clear(run_dir: Path) -> None:
    for entry in run_dir.iterdir():
        if entry.name in (".sweep.lock", "sweep.log"):
            continue
        shutil.rmtree(entry) if entry.is_dir() else entry.unlink()


def _tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text().strip().splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:])
