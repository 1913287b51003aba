"""Scene sweeps (`rheompm sweep`, docs/sweep.md): the product of --vary values, each variant an ordinary run
directory, run on a Dask cluster. plan.py names and checks the variants, task.py runs one on a worker
(in a subprocess, resuming from its checkpoints), summary.py writes summary.csv and the contact sheet."""
from .plan import Variant, parse_vary, plan_variants

__all__ = ["Variant", "parse_vary", "plan_variants"]
