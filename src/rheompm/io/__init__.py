"""Output writers: particle frames (ply.py; frame.py the arrays every format shares, vtk.py, usd.py), diagnostics CSV, run.json; all writes are atomic (atomic.py)."""
from .atomic import atomic_open, atomic_path, atomic_write
from .diagnostics import COLUMNS as DIAGNOSTICS_COLUMNS
from .diagnostics import DiagnosticsCSV
from .ply import read_particles_ply, write_particles_ply
from .run_info import write_run_json

__all__ = ["DIAGNOSTICS_COLUMNS", "DiagnosticsCSV", "atomic_open", "atomic_path", "atomic_write",
           "read_particles_ply", "write_particles_ply", "write_run_json"]
