"""Measured rheology read from CSV files: one test type per file, recognised from its header row.

SI units. Lines starting with '#' are comments; columns other than the ones a type reads are ignored.
Every cell a type reads must be a finite number; rates, viscosities, moduli and frequencies must be > 0,
stresses >= 0, and time must increase within each rate's block of rows. Errors name the file and line.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class TestType:
    name: str
    required: tuple[str, ...]
    optional: tuple[str, ...]
    #: Columns compared with the model (the others are the test's conditions: t, rate, omega).
    measured: tuple[str, ...]
    description: str


#: In the order they are tried: the start-up types first (they also have a `rate` column).
TEST_TYPES = (
    TestType("startup-shear", ("t", "rate", "sigma_xy"), ("N1",), ("sigma_xy", "N1"),
             "start-up shear: t [s], rate [1/s], sigma_xy [Pa], optionally N1 [Pa]"),
    TestType("startup-extension", ("t", "rate", "sigma_e"), (), ("sigma_e",),
             "start-up uniaxial extension: t [s], rate [1/s], sigma_e = sigma_xx - sigma_yy [Pa]"),
    TestType("saos", ("omega", "G_storage", "G_loss"), (), ("G_storage", "G_loss"),
             "small-amplitude oscillatory shear: omega [rad/s], G_storage [Pa], G_loss [Pa]"),
    TestType("steady-extension", ("rate", "eta_e"), (), ("eta_e",),
             "steady uniaxial extension: rate [1/s], eta_e [Pa s]"),
    TestType("steady-shear", ("rate", "eta"), ("psi1",), ("eta", "psi1"),
             "steady shear: rate [1/s], eta [Pa s], optionally psi1 [Pa s^2]"),
)
BY_NAME = {t.name: t for t in TEST_TYPES}
#: Columns that must be > 0 (log quantities and test conditions); the stresses only >= 0.
POSITIVE = {"rate", "omega", "eta", "psi1", "eta_e", "G_storage", "G_loss"}
NON_NEGATIVE = {"t", "sigma_xy", "N1", "sigma_e"}


@dataclass
class Dataset:
    path: Path
    type: TestType
    columns: dict[str, np.ndarray]  # float arrays; an empty optional cell is NaN
    lines: np.ndarray  # file line number of each row (1-based)
    rates: np.ndarray = field(default_factory=lambda: np.zeros(0))  # start-up: the distinct rates, in file order

    @property
    def name(self) -> str:
        return self.path.name

    def measured(self) -> list[str]:
        """Measured columns present in the file with at least one value."""
        return [c for c in self.type.measured if c in self.columns and np.isfinite(self.columns[c]).any()]


def recognise(path: Path, header: list[str]) -> TestType:
    names = {h.strip().lower() for h in header}
    for kind in TEST_TYPES:
        if all(c.lower() in names for c in kind.required):
            return kind
    known = "\n  ".join(f"{k.name}: {', '.join(k.required)}  ({k.description})" for k in TEST_TYPES)
    raise InputError(f"{path}: line 1: header {','.join(h.strip() for h in header)!r} is not a known test type; "
                     f"a rheology CSV needs the columns of one of\n  {known}")


def read_dataset(path: str | Path) -> Dataset:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read: {err}") from None
    rows = [(n, row) for n, row in enumerate(csv.reader(text.splitlines()), start=1)
            if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row)]
    if not rows:
        raise InputError(f"{path}: empty file; expected a header row and data rows")
    header_line, header = rows[0]
    kind = recognise(path, header)
    index = {h.strip().lower(): k for k, h in enumerate(header)}
    wanted = [c for c in kind.required + kind.optional if c.lower() in index]
    data = {c: [] for c in wanted}
    lines = []
    for n, row in rows[1:]:
        for c in wanted:
            k = index[c.lower()]
            cell = row[k].strip() if k < len(row) else ""
            if cell == "" and c in kind.optional:
                data[c].append(math.nan)
                continue
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {n}: column {c!r} = {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise InputError(f"{path}: line {n}: column {c!r} = {cell!r} is not finite")
            if c in POSITIVE and not value > 0:
                raise InputError(f"{path}: line {n}: {c} = {value:g} must be > 0 ({_meaning(c)})")
            if c in NON_NEGATIVE and value < 0:
                raise InputError(f"{path}: line {n}: {c} = {value:g} must be >= 0 ({_meaning(c)})")
            data[c].append(value)
        lines.append(n)
    if not lines:
        raise InputError(f"{path}: no data rows after the header (line {header_line})")
    columns = {c: np.array(v) for c, v in data.items()}
    ds = Dataset(path, kind, columns, np.array(lines))
    if "t" in columns:
        ds.rates = _check_time(ds)
    return ds


def _meaning(column: str) -> str:
    return {"rate": "rates are positive; give the magnitude", "omega": "angular frequency",
            "G_storage": "storage modulus", "G_loss": "loss modulus", "eta": "viscosity", "psi1":
            "first normal-stress coefficient", "eta_e": "extensional viscosity", "t": "time since start-up",
            }.get(column, "stress in the direction of the flow")


def _check_time(ds: Dataset) -> np.ndarray:
    """Rows of one rate form one block; within a block time must increase strictly."""
    t, rate = ds.columns["t"], ds.columns["rate"]
    seen = []
    for i in range(len(t)):
        if i == 0 or rate[i] != rate[i - 1]:
            if rate[i] in seen:
                raise InputError(f"{ds.path}: line {ds.lines[i]}: rate {rate[i]:g} starts a second block of rows; "
                                 "keep the rows of each rate together")
            seen.append(rate[i])
        elif not t[i] > t[i - 1]:
            raise InputError(f"{ds.path}: line {ds.lines[i]}: time is not increasing (t = {t[i]:g} after "
                             f"t = {t[i - 1]:g} at rate {rate[i]:g}); sort the rows of each rate by time")
    return np.array(seen)
