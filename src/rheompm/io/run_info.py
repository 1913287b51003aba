"""run.json: what produced an output folder (version, source revision, machine, command line)."""
from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from .. import __version__
from .atomic import atomic_write

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(_PACKAGE_DIR), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_revision() -> dict | None:
    """HEAD of the checkout the package was imported from, and whether its package sources differ from
    HEAD (edits or new files); None for an installed package.

    The package directory must be tracked by that repository, so a site-packages that happens to sit
    inside some other git checkout does not report that checkout's revision."""
    if _git("ls-files", "--error-unmatch", "__init__.py") is None:
        return None
    head = _git("rev-parse", "HEAD")
    if head is None:
        return None
    status = _git("status", "--porcelain", ".")
    return {"commit": head, "dirty": bool(status)}


def cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "Model", "Hardware")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def run_info(command: list[str], threads: int, extra: dict | None = None) -> dict:
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "rheompm_version": __version__,
        "git": git_revision(),
        "command": list(command),
        "threads": threads,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_count_usable": usable,
        "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        **(extra or {}),
    }


def write_run_json(path: str | os.PathLike, command: list[str], threads: int, extra: dict | None = None) -> dict:
    """Write run.json atomically and return what was written. ``extra`` keys are added at top level."""
    info = run_info(command, threads, extra)
    atomic_write(path, json.dumps(info, indent=2, default=str) + "\n")
    return info
