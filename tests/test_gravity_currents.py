"""Liquid spreading under gravity against published solutions: a viscous gravity current on a no-slip plate
(Huppert 1982, the planar thin-film similarity solution) and a dam break within the shallow-water front
bound (Ritter: the front of an inviscid dam break on a frictionless bed moves at 2 sqrt(g h0)).

Both are planar: a slab two cells thick between slip walls in z (the axisymmetric current would cost ~10x
the particles for the same film resolution)."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.special import gamma

from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation

G = 9.81


def make_sim(d: dict) -> Simulation:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulation.from_scene(scene_from_dict(d))


def slab_scene(width, height, length, top, dx, mu, c0, end, fps, floor, solver=None):
    """A block [0, width] x [0, height] in a slab of thickness 2 dx: symmetry (slip) wall at x = 0."""
    slip = {"type": "slip"}
    return {"domain": {"size": [length, top, 2 * dx], "dx": dx}, "time": {"end": end, "fps": fps},
            "solver": dict(solver or {}),
            "materials": [{"name": "l", "model": "newtonian", "mu": mu, "density": 1000.0, "sound_speed": c0}],
            "bodies": [{"shape": "box", "material": "l", "center": [width / 2, height / 2, dx],
                        "size": [width, height, 2 * dx]}],
            "boundaries": {"x_min": slip, "y_min": floor, "z_min": slip, "z_max": slip},
            "output": {"preview": False}}


def front(sim: Simulation) -> float:
    """The liquid's reach: the farthest particle centre plus half a particle spacing."""
    spacing = float(np.cbrt(np.mean(sim.particles["volume0"])))
    return float(sim.particles["x"][:, 0].max()) + 0.5 * spacing


# ---- Huppert (1982): viscous gravity current --------------------------------------------------------

def huppert_eta_n() -> float:
    """Front constant of the planar constant-volume current, x_N = eta_N (g q^3 t / (3 nu))^(1/5).
    From h_t = g/(3 nu) (h^3 h_x)_x: H = (3/10)^(1/3) (eta_N^2 - eta^2)^(1/3) with unit area, so
    eta_N^(5/3) (3/10)^(1/3) int_0^1 (1 - s^2)^(1/3) ds = 1 (Huppert's 1.411)."""
    integral = 0.5 * math.sqrt(math.pi) * gamma(4 / 3) / gamma(11 / 6)
    return ((10 / 3) ** (1 / 3) / integral) ** 0.6


A0, H0, MU, END = 0.05, 0.05, 0.85, 1.0  # block (m), viscosity (Pa s), time (s); nu = 8.5e-4 m^2/s
LATE = 0.5  # s: from here x_N >= 3.5 A0 and the film is thin (h / x_N < 0.1) at Reynolds number ~1


def huppert_front(t: float) -> float:
    q, nu = A0 * H0, MU / 1000.0
    return huppert_eta_n() * (G * q**3 * t / (3 * nu)) ** 0.2


def gravity_current_errors(dx: float) -> np.ndarray:
    """Relative front error against Huppert over the late frames (t >= LATE)."""
    sim = make_sim(slab_scene(A0, H0, 0.32, 0.06, dx, MU, 5.0, END, 4, {"type": "sticky"},
                              {"transfer": "apic", "wall_ghosts": True}))
    errors = []
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        if sim.time >= LATE - 1e-9:
            errors.append(front(sim) / huppert_front(sim.time) - 1.0)
    return np.array(errors)


def test_huppert_front_constant():
    assert huppert_eta_n() == pytest.approx(1.411, abs=5e-4)


@pytest.mark.long
@pytest.mark.xfail(strict=True, reason=(
    "not yet in the thin-film regime: the block collapses inertially first (Re ~ 40 at sqrt(g h0)) and at "
    "t = 0.5-1 s the front is still 9-10 % (dx = 10 mm) and 15-17 % (dx = 5 mm) ahead of Huppert's, the finer "
    "grid further (docs/validation.md); a start from the similarity profile or a longer run is needed"))
def test_viscous_gravity_current_converges_to_huppert():
    coarse, fine = gravity_current_errors(0.01), gravity_current_errors(0.005)
    assert np.max(np.abs(fine)) < np.max(np.abs(coarse))
    assert np.max(np.abs(fine)) < 0.05


# ---- dam break ----------------------------------------------------------------------------------------

def test_dam_break_front_within_shallow_water_bound():
    a, h0, dx = 0.05, 0.1, 0.005
    sim = make_sim(slab_scene(a, h0, 0.4, 0.12, dx, 1e-3, 15.0, 0.15, 40, {"type": "slip"}))
    c = math.sqrt(G * h0)
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        assert front(sim) <= a + 2.0 * sim.time * c
    # And it does collapse rather than sag: past a + t sqrt(g h0) / 2 (a sanity bound; measured 0.91 t sqrt(g h0)
    # with PIC/FLIP and wall ghosts at t = 0.15 s, still in the column's initial acceleration).
    assert front(sim) >= a + 0.5 * sim.time * c
