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
from scipy.integrate import solve_ivp
from scipy.sparse import diags_array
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


def huppert_front(t: float, mu: float = MU) -> float:
    q, nu = A0 * H0, mu / 1000.0
    return huppert_eta_n() * (G * q**3 * t / (3 * nu)) ** 0.2


def thin_film_fronts(taus: np.ndarray, cells: int = 400) -> np.ndarray:
    """Front of the thin-film equation h_tau = (h^3 h_x)_x (tau = g t / (3 nu)) from the block h = H0 on
    [0, A0] (no flux at x = 0), at the times ``taus``: finite volumes on [0, 8 A0], a precursor film of
    1e-4 H0, stiff (BDF) time integration; the front is where h falls through 2 % of H0."""
    dx = 8 * A0 / cells
    x = (np.arange(cells) + 0.5) * dx
    h0 = np.where(x < A0, H0, 1e-4 * H0)

    def rate(_, h):
        flux = (0.5 * (h[1:] + h[:-1])) ** 3 * (h[1:] - h[:-1]) / dx**2
        return np.concatenate([flux, [0.0]]) - np.concatenate([[0.0], flux])

    sol = solve_ivp(rate, (0.0, taus[-1]), h0, method="BDF", t_eval=taus, rtol=1e-6, atol=1e-9 * H0,
                    jac_sparsity=diags_array([1.0, 1.0, 1.0], offsets=[-1, 0, 1], shape=(cells, cells)))
    threshold, fronts = 0.02 * H0, []
    for h in sol.y.T:
        i = np.nonzero(h > threshold)[0][-1]
        fronts.append(x[i] + dx * (h[i] - threshold) / (h[i] - h[i + 1]))
    return np.array(fronts)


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


def test_thin_film_from_the_block_approaches_huppert():
    """The reference of the implicit test below: the thin-film solution from the same block start tends to
    Huppert's similarity front (measured: +1.1 % at tau = 100, +0.5 % at 316, +0.03 % at 1000; 3 s of CPU)."""
    taus = np.array([100.0, 316.0, 1000.0])
    ratio = thin_film_fronts(taus) / (huppert_eta_n() * ((A0 * H0) ** 3 * taus) ** 0.2)
    assert np.all(np.diff(np.abs(ratio - 1)) < 0) and abs(ratio[-1] - 1) < 0.003, ratio


# The sticky plate's effective slip length, from a film on it driven by a tangential body force g_x (the
# plate tilted; c0, mu and the solver settings of the currents here). Steady, with slip length lam:
# u(y) = (g_x / nu) (lam h + h y - y^2 / 2), so the mean velocity is (g_x / nu) h (lam + h / 3)
# (docs/derivations.md, "Slip length of a sticky plate"). The film's middle is uniform: its ends are 5 h away.
def film_slip_length(dx: float, wall_ghosts: bool = True, scheme: str = "explicit-gs4") -> float:
    h, length, gx, mu = 0.02, 0.15, 0.1, 4.0
    slip = {"type": "slip"}
    solver = {"scheme": scheme, "transfer": "apic", "wall_ghosts": wall_ghosts}
    sim = make_sim({"domain": {"size": [length + 0.1, 0.04, 2 * dx], "dx": dx}, "time": {"end": 0.4, "fps": 5},
                    "gravity": [gx, -G, 0.0], "solver": solver,
                    "materials": [{"name": "l", "model": "newtonian", "mu": mu, "density": 1000.0, "sound_speed": 5.0}],
                    "bodies": [{"shape": "box", "material": "l", "center": [0.05 + length / 2, h / 2, dx],
                                "size": [length, h, 2 * dx]}],
                    "boundaries": {"x_min": slip, "x_max": slip, "y_min": {"type": "sticky"}, "z_min": slip,
                                   "z_max": slip},
                    "output": {"preview": False}})
    for _ in range(sim.model.num_frames):  # 0.4 s = 10 h^2 / nu: the start-up has decayed by e^-10
        sim.advance_frame()
    p = sim.particles
    x, m = p["x"], p["mass"]
    middle = np.abs(x[:, 0] - np.sum(m * x[:, 0]) / np.sum(m)) < 0.025
    film = np.sum(p["volume0"][middle] * p["J"][middle]) / (0.05 * 2 * dx)
    mean_u = np.sum(m[middle] * p["v"][middle, 0]) / np.sum(m[middle])
    return mean_u * (mu / 1000.0) / (gx * film) - film / 3


def test_sticky_plate_has_no_slip_length():
    """Measured (explicit GS4, APIC, ghost nodes; docs/validation.md): lam = -0.06 dx at dx = 10 mm, -0.09 dx
    at 5 mm (the film's measured thickness scatters by about 0.05 dx); without ghost nodes -0.24 dx at both
    (first order: the wall's zero sits a quarter cell inside). A slip of +0.35 dx, which would explain the
    explicit Huppert current's lead below, is ruled out. 7 s of CPU."""
    coarse, fine = film_slip_length(0.01) / 0.01, film_slip_length(0.005) / 0.005
    assert abs(coarse) < 0.15 and abs(fine) < 0.15, (coarse, fine)


# The same current made very viscous (nu = 0.015 m^2/s, Re ~ 0.01 while it spreads) and run with an implicit
# scheme at 100x the explicit viscous step rho dx^2 / (2 mu) (issue 10): 12 steps per 0.25 s frame at dx =
# 2.5 mm (the film is 7 cells thick at t = 3 s). Measured with semi-implicit GS4 (docs/validation.md): front
# -0.7 % ... +2.2 % of Huppert's over t = 1 ... 4.5 s; at dx = 5 mm (2.5 cells across the film, 3 steps per
# frame) 21-24 % behind; partitioned GS4 collapsed instead of spreading (its volume loss); with its volume
# correction and the ghost fixes it is 15 % behind at t = 1 s and inverts a particle at 1.15 s
# (docs/derivations.md, "Partitioned GS4", "The very viscous gravity current").
VISCOUS_MU, VISCOUS_DX, VISCOUS_END, VISCOUS_FROM = 15.0, 0.0025, 3.0, 1.0  # Pa s, m, s, s (tau = 218 ... 654)


def viscous_current_errors(scheme: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(dt / explicit viscous limit, front / thin-film front - 1, front / Huppert - 1) at t >= VISCOUS_FROM."""
    dt_viscous = 1000.0 * VISCOUS_DX**2 / (2.0 * VISCOUS_MU)
    frame = 0.25
    dt = frame / max(1, math.floor(frame / (100.0 * dt_viscous) * (1 + 1e-12)))
    sim = make_sim(slab_scene(A0, H0, 0.2, 0.06, VISCOUS_DX, VISCOUS_MU, 5.0, VISCOUS_END, 1 / frame,
                              {"type": "sticky"}, {"scheme": scheme, "dt": dt, "transfer": "apic", "wall_ghosts": True}))
    times, fronts = [], []
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        if sim.time >= VISCOUS_FROM - 1e-9:
            times.append(sim.time)
            fronts.append(front(sim))
    times, fronts = np.array(times), np.array(fronts)
    thin_film = thin_film_fronts(G * times / (3 * VISCOUS_MU / 1000.0))
    return dt / dt_viscous, fronts / thin_film - 1, fronts / huppert_front(times, VISCOUS_MU) - 1


@pytest.mark.long
def test_very_viscous_current_at_100x_the_viscous_step_follows_huppert():
    ratio, thin_film, huppert = viscous_current_errors("semi-implicit-gs4")
    print(ratio, thin_film, huppert)
    assert ratio >= 100.0 * (1 - 1e-9)
    assert np.max(np.abs(thin_film)) < 0.04, thin_film
    assert np.max(np.abs(huppert)) < 0.04, huppert


@pytest.mark.long
@pytest.mark.xfail(strict=True, reason=(
    "not yet in the thin-film regime: the block collapses inertially first (Re ~ 40 at sqrt(g h0)) and at "
    "t = 0.5-1 s the front is still 9-10 % (dx = 10 mm) and 15-17 % (dx = 5 mm) ahead of Huppert's, the finer "
    "grid further. At mu = 4 the lead is 6-9 % at 5 and 2.5 mm alike, from a blunt nose 1.5-2 cells high (the "
    "volume centroid is within 3 % at 5 and 2.5 mm; the plate does not slip, test above): docs/validation.md"))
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
