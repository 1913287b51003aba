"""Validation studies (`rheompm study NAME`): each reproduces one of the paper's sec. 7 figures or tables
and writes plots, raw CSV and summary.json (docs/validation.md). One module per study; common.py holds the
output writing and the scene helpers they share."""
from __future__ import annotations

import importlib

from ..errors import InputError

# study name -> module; each module provides run(out: StudyOutput, quick: bool, schemes: list | None) -> dict
STUDIES = {
    "droplet-width": "droplet_width",
    "volume": "volume",
    "time-order": "time_order",
    "efficiency": "efficiency",
    "rheology": "rheology",
}
SCHEMES = ("explicit-gs4", "symplectic-euler", "semi-implicit-be", "semi-implicit-gs4", "partitioned-gs4")


def study_module(name: str):
    if name not in STUDIES:
        raise InputError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    return importlib.import_module(f"rheompm.studies.{STUDIES[name]}")


def run_study(name: str, out_dir, quick: bool = False, schemes: list[str] | None = None,
              threads: int = 1, command: list[str] | None = None) -> dict:
    """Run study ``name`` into ``out_dir`` and return its summary (also written as summary.json).
    ``schemes`` None means the study's default; a study without a scheme axis rejects a list."""
    from ..simulation import set_threads
    from .common import StudyOutput

    module = study_module(name)
    if schemes is not None:
        if not module.USES_SCHEMES:
            raise InputError(f"study {name!r} has no time-integration scheme to choose (--scheme)")
        unknown = [s for s in schemes if s not in SCHEMES]
        if unknown or not schemes:
            raise InputError(f"--scheme must be among {', '.join(SCHEMES)}, got {', '.join(unknown) or 'nothing'}")
    threads = set_threads(threads)
    out = StudyOutput(out_dir, name, quick, threads, command or ["rheompm", "study", name])
    result = module.run(out, quick, list(schemes) if schemes else list(module.DEFAULT_SCHEMES))
    return out.write_summary(result)
