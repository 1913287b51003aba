"""C-F (Cattaneo-Fourier) heat transfer on a Cartesian node grid: the grid-side solver of issue #5.

One ``step(dt)`` is the GS4-I semi-implicit step of docs/derivations.md, "Non-Fourier (C-F) heat
transfer": the prediction, one elliptic solve for the temperature-rate increment by conjugate gradients
preconditioned with a geometric multigrid V-cycle, then the q_NL update. The fields are numpy views of
the C++ arrays (``cpp/src/heat_grid.hpp``): write into them, then step. Usage: docs/heat.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import gs4
from .._core import heat as _heat
from ..errors import InputError, SimulationError

#: Grid walls a convective (Robin) boundary can be put on: axis and side.
WALLS = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclass(frozen=True)
class StepInfo:
    iterations: int
    residual: float  # ||b - A x|| / ||b|| of the solve


class HeatSolver:
    """C-F heat transfer on an (nx, ny, nz) node grid of spacing h.

    Material fields (per node): ``rho_c`` (> 0), ``k`` (>= 0), ``ft`` (F_T in [0, 1]: 1 is Fourier,
    0 Cattaneo), ``tau`` (>= 0), ``fill`` (> 0, default 1: the filled share of the node's cell; a face
    passes the harmonic mean of its nodes' fills times the material's fluxes). State: ``T``, ``T_rate`` (nodes) and ``q``, ``q_rate`` (q_NL; component
    d of a node is the flux through its face towards +d). ``active`` marks nodes with material (others
    are outside: their faces are insulated), ``fixed`` the Dirichlet nodes (T held), ``source`` a heat
    source per unit volume, ``h_conv`` / ``T_amb`` the convective boundary (see ``mark_convective``).
    """

    def __init__(
        self,
        shape: tuple[int, int, int],
        h: float,
        *,
        params: gs4.FirstOrderParams | None = None,
        tol: float = 1e-10,
        max_iter: int = 200,
    ) -> None:
        if len(shape) != 3 or any(int(n) < 1 for n in shape):
            raise InputError(f"shape must be three sizes >= 1, got {shape}")
        if not h > 0:
            raise InputError(f"h must be > 0, got {h}")
        self._g = _heat.HeatGrid(*(int(n) for n in shape), float(h))
        self.params = gs4.first_order(0.5) if params is None else params
        self.tol = tol
        self.max_iter = max_iter

    # ---- settings --------------------------------------------------------------------------------
    @property
    def params(self) -> gs4.FirstOrderParams:
        return self._g.params

    @params.setter
    def params(self, p: gs4.FirstOrderParams) -> None:
        if not (p.W1L6 > 0 and p.W2L5 > 0):
            raise InputError(f"params must be implicit GS4-I parameters (W1L6 > 0, W2L5 > 0), got {p}")
        self._g.params = p

    @property
    def tol(self) -> float:
        return self._g.tol

    @tol.setter
    def tol(self, value: float) -> None:
        if not 0 < value < 1:
            raise InputError(f"tol must lie in (0, 1), got {value}")
        self._g.tol = float(value)

    @property
    def max_iter(self) -> int:
        return self._g.max_iter

    @max_iter.setter
    def max_iter(self, value: int) -> None:
        if int(value) < 1:
            raise InputError(f"max_iter must be >= 1, got {value}")
        self._g.max_iter = int(value)

    # ---- fields (numpy views) --------------------------------------------------------------------
    shape = property(lambda self: self._g.shape)
    h = property(lambda self: self._g.h)
    T = property(lambda self: self._g.T)
    T_rate = property(lambda self: self._g.T_rate)
    q = property(lambda self: self._g.q)
    q_rate = property(lambda self: self._g.q_rate)
    rho_c = property(lambda self: self._g.rho_c)
    k = property(lambda self: self._g.k)
    ft = property(lambda self: self._g.ft)
    tau = property(lambda self: self._g.tau)
    fill = property(lambda self: self._g.fill)
    source = property(lambda self: self._g.source)
    h_conv = property(lambda self: self._g.h_conv)
    T_amb = property(lambda self: self._g.T_amb)
    active = property(lambda self: self._g.active)
    fixed = property(lambda self: self._g.fixed)
    num_levels = property(lambda self: self._g.num_levels)
    residual_history = property(lambda self: np.asarray(self._g.residual_history))

    def set_material(self, *, rho_c=None, k=None, ft=None, tau=None, fill=None) -> None:
        """Set material fields from scalars or arrays of the grid's shape, validated."""
        checks = {
            "rho_c": (rho_c, lambda v: v > 0, "> 0"),
            "k": (k, lambda v: v >= 0, ">= 0"),
            "ft": (ft, lambda v: (v >= 0) & (v <= 1), "in [0, 1] (F_T)"),
            "tau": (tau, lambda v: v >= 0, ">= 0"),
            "fill": (fill, lambda v: v > 0, "> 0"),
        }
        for name, (value, ok, what) in checks.items():
            if value is None:
                continue
            arr = np.broadcast_to(np.asarray(value, dtype=float), self.shape)
            bad = ~(np.isfinite(arr) & ok(arr))
            if bad.any():
                raise InputError(f"{name} must be {what}, got {arr[bad].flat[0]}")
            getattr(self, name)[...] = arr

    def mark_convective(self, h_conv: float, T_amb: float, *, walls=(), free_surface: bool = False) -> None:
        """Convective (Robin) boundary -k dT/dn = h_conv (T - T_amb) on the faces of active nodes that lie
        on the named grid ``walls`` (see WALLS) and, with ``free_surface``, on faces towards inactive nodes.
        Replaces earlier marks."""
        if not h_conv >= 0:
            raise InputError(f"h_conv must be >= 0, got {h_conv}")
        unknown = set(walls) - set(WALLS)
        if unknown:
            raise InputError(f"walls must be among {WALLS}, got {sorted(unknown)}")
        act = self.active.astype(bool)
        faces = np.zeros(self.shape)
        for axis in range(3):
            for side, sl_self, sl_nb in (("-", slice(1, None), slice(None, -1)), ("+", slice(None, -1), slice(1, None))):
                idx_self = [slice(None)] * 3
                idx_nb = [slice(None)] * 3
                idx_self[axis], idx_nb[axis] = sl_self, sl_nb
                if free_surface:  # neighbour inside the grid but without material
                    faces[tuple(idx_self)] += act[tuple(idx_self)] & ~act[tuple(idx_nb)]
                if "xyz"[axis] + side in walls:
                    wall = [slice(None)] * 3
                    wall[axis] = 0 if side == "-" else -1
                    faces[tuple(wall)] += act[tuple(wall)]
        self.h_conv[...] = h_conv * faces
        self.T_amb[...] = T_amb

    # ---- stepping --------------------------------------------------------------------------------
    def init_rates(self) -> None:
        """Consistent starting rates from the current T and q (call after setting the initial state)."""
        self._g.init_rates()

    def step(self, dt: float) -> StepInfo:
        """Advance by dt. Raises SimulationError if the solve does not reach ``tol`` in ``max_iter``."""
        try:
            iterations, residual, converged = self._g.step(float(dt))
        except ValueError as e:
            raise InputError(str(e)) from None
        if not converged:
            raise SimulationError(
                f"heat solve did not converge: relative residual {residual:.3e} after {iterations} "
                f"iterations (tol {self.tol:.1e}, max_iter {self.max_iter})"
            )
        return StepInfo(iterations, residual)

    def total_heat(self) -> float:
        """Sum of rho c T h^3 over the active nodes."""
        return self._g.total_heat()

    # ---- access to the elliptic system (tests, diagnostics) ---------------------------------------
    def prepare(self, dt: float) -> None:
        """Build the step's elliptic system A dT' = b at the current state without stepping."""
        try:
            self._g.prepare(float(dt))
        except ValueError as e:
            raise InputError(str(e)) from None

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self._g.apply(np.ascontiguousarray(x, dtype=float).ravel())

    def rhs(self) -> np.ndarray:
        return self._g.last_rhs()

    def solve(self, b: np.ndarray) -> tuple[np.ndarray, int, float, bool]:
        """MG-PCG solve of the prepared system; (x, iterations, relative residual, converged)."""
        return self._g.solve(np.ascontiguousarray(b, dtype=float).ravel())
