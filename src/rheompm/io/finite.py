"""The guard that keeps NaN and inf out of output files."""
from __future__ import annotations

import numpy as np

from ..errors import SimulationError


def require_finite(name: str, values: np.ndarray, where: str) -> None:
    """Raise SimulationError naming ``name`` and the first particle (row) of ``values`` that is not finite."""
    if values.dtype.kind not in "fc":
        return
    finite = np.isfinite(values)
    if finite.all():
        return
    rows = finite.reshape(len(values), -1).all(axis=1)
    index = int(np.flatnonzero(~rows)[0])
    raise SimulationError(
        f"{where}: attribute {name!r} is not finite at particle {index} "
        f"(value {values[index]!r}; {int((~rows).sum())} particles affected)"
    )
