"""Per-frame diagnostics as CSV (one row per output frame), rewritten atomically on every append so a
crash never leaves a half-written row; the file stays small (one row per frame)."""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import atomic_write

#: Columns every diagnostics file has, in this order. Units: t, dt_* and wall_s in s; mass in kg;
#: volume and occupied_volume in m^3; top_height in m; kinetic_energy in J; px, py, pz in kg m/s; max_speed in m/s.
COLUMNS = ("frame", "t", "substeps", "dt_min", "dt_max", "particles", "mass", "volume", "occupied_volume",
           "top_height", "kinetic_energy",
           "px", "py", "pz", "max_speed", "wall_s")


class DiagnosticsCSV:
    """``DiagnosticsCSV(path, extra_columns)`` starts a new file; ``DiagnosticsCSV.resume(path, ...)``
    reopens one. Rows must give every column."""

    def __init__(self, path: str | os.PathLike, extra_columns: tuple[str, ...] | list[str] = ()):
        self.path = Path(path)
        self.columns = COLUMNS + tuple(c for c in extra_columns if c not in COLUMNS)
        self.rows: list[dict] = []
        self._write()

    @classmethod
    def resume(cls, path: str | os.PathLike, after_frame: int,
               extra_columns: tuple[str, ...] | list[str] = ()) -> DiagnosticsCSV:
        """Reopen ``path`` for a run resumed from ``after_frame``: later rows are dropped (they will be
        recomputed). The file's header must match the columns this run writes."""
        self = cls.__new__(cls)
        self.path = Path(path)
        self.columns = COLUMNS + tuple(c for c in extra_columns if c not in COLUMNS)
        try:
            with open(self.path, newline="") as f:
                reader = csv.DictReader(f)
                header = tuple(reader.fieldnames or ())
                rows = list(reader)
        except FileNotFoundError:
            raise InputError(f"cannot resume: diagnostics file {path} not found") from None
        if header != self.columns:
            raise InputError(f"cannot resume: {path} has columns {', '.join(header)}; "
                             f"this run writes {', '.join(self.columns)}")
        self.rows = [row for row in rows if int(row["frame"]) <= after_frame]
        self._write()
        return self

    def append(self, row: dict) -> None:
        missing = [c for c in self.columns if c not in row]
        unknown = [c for c in row if c not in self.columns]
        if missing or unknown:
            raise ValueError(f"diagnostics row: missing columns {missing}, undeclared columns {unknown}")
        self.rows.append({c: row[c] for c in self.columns})
        self._write()

    def _write(self) -> None:
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=self.columns, lineterminator="\n")
        writer.writeheader()
        # repr keeps floats exact, so mass/energy drift can be read back without rounding.
        writer.writerows({c: repr(float(v)) if isinstance(v, (float, np.floating)) else v for c, v in r.items()}
                         for r in self.rows)
        atomic_write(self.path, text.getvalue())
