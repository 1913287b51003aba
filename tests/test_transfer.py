"""Particle-grid transfer (APIC, the default, against the paper's PIC/FLIP blend) measured on flows with
known answers: Stokes' first problem (the viscosity the solver really applies), an elastic torsion
oscillation (spurious damping), a freely rotating ball (angular momentum) and the first particle layer on a
moving plate (no overshoot). docs/derivations.md, "APIC", records the numbers."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.special import erfc

from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation

H = 0.1          # slab depth (m)
NU = 0.01        # kinematic viscosity (m^2/s): mu = 10 Pa s, rho = 1000
U = 0.1          # plate speed (m/s)


def make_sim(d: dict) -> Simulation:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulation.from_scene(scene_from_dict(d))


def stokes_slab(solver: dict, cells_high: int = 20, length: float = 0.2) -> tuple[Simulation, float]:
    """Stokes' first problem in the plate's frame: a slab of depth H moving at -U over a sticky floor at rest
    (the plate), no gravity, free top, no side walls (the slab is long: its ends do not reach the middle)."""
    dx = H / cells_high
    d = {"domain": {"size": [length + 0.1, 0.12, 2 * dx], "dx": dx}, "gravity": [0.0, 0.0, 0.0],
         "time": {"end": 0.1, "fps": 20}, "solver": {"wall_ghosts": True, **solver},
         "materials": [{"name": "l", "model": "newtonian", "mu": NU * 1000.0, "density": 1000.0, "sound_speed": 10.0}],
         "bodies": [{"shape": "box", "material": "l", "center": [0.05 + length / 2, H / 2, dx], "size": [length, H, 2 * dx],
                     "velocity": [-U, 0.0, 0.0]}],
         "boundaries": {"y_min": {"type": "sticky"}, "z_min": {"type": "slip"}, "z_max": {"type": "slip"}},
         "output": {"preview": False}}
    return make_sim(d), dx


def stokes_profile(y: np.ndarray, t: float, nu: float) -> np.ndarray:
    """Velocity relative to the plate, U erfc(y / delta) summed over the images of the shear-free top y = H."""
    delta = 2.0 * math.sqrt(nu * t)
    w = np.zeros_like(y)
    for n in range(6):
        w += (-1) ** n * (erfc((2 * n * H + y) / delta) + erfc((2 * (n + 1) * H - y) / delta))
    return U * w


def fitted_viscosity(sim: Simulation, below: float = H) -> float:
    """nu fitted to the particles in the middle of the slab below y = ``below``."""
    p = sim.particles
    x, v = p["x"], p["v"]
    middle = (np.abs(x[:, 0] - x[:, 0].mean()) < 0.05) & (x[:, 1] < below)
    y, w = x[middle, 1], v[middle, 0] + U
    res = minimize_scalar(lambda nu: float(np.sum((w - stokes_profile(y, sim.time, nu)) ** 2)),
                          bounds=(0.2 * NU, 5 * NU), method="bounded", options={"xatol": 1e-7})
    return float(res.x)


def run_stokes(solver: dict, below: float = H) -> tuple[float, float]:
    """(fitted viscosity / nu, largest first-layer speed relative to the plate / U over the run)."""
    sim, dx = stokes_slab(solver)
    worst = 0.0
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        p = sim.particles
        first = p["x"][:, 1] < 0.5 * dx
        worst = max(worst, float(np.max(p["v"][first, 0] + U)) / U)
    return fitted_viscosity(sim, below) / NU, worst


@pytest.mark.long
def test_apic_viscosity_in_stokes_first_problem_is_exact_and_independent_of_cfl():
    """Fitted in the half of the slab next to the plate, where the free top's image terms are below 1e-3 U, so
    the solution is Stokes' first problem U erfc(y / 2 sqrt(nu t)): measured 0.998 / 1.013 nu at cfl 0.5 / 0.25.
    Over the whole depth the fit reads 0.970 / 0.980: the discrete free top is not
    shear-free (the top layers lag the image solution by up to 0.02 U; docs/derivations.md, "APIC")."""
    ratios = [run_stokes({"transfer": "apic", "cfl": cfl}, below=H / 2)[0] for cfl in (0.5, 0.25)]
    for r in ratios:
        assert r == pytest.approx(1.0, abs=0.02)
    assert abs(ratios[0] - ratios[1]) < 0.02


@pytest.mark.long
def test_pic_flip_blend_adds_a_cfl_dependent_viscosity():
    """The issue's finding, kept as a check that the measurement can see transfer dissipation."""
    r = [run_stokes({"transfer": "pic-flip", "flip": 0.95, "cfl": cfl})[0] for cfl in (0.5, 0.25)]
    assert r[1] - 1.0 > 0.03 and r[1] > r[0]


@pytest.mark.long
def test_first_layer_on_the_plate_never_outruns_it():
    """The plate moves at U relative to the liquid: the first particle layer's speed relative to the liquid
    far away stays within [0, U] (the PIC/FLIP blend overshoots to 1.17 U at dx = 2 mm)."""
    _, worst = run_stokes({"transfer": "apic"})
    assert worst <= 1.0 + 1e-9


# ---- elastic torsion -------------------------------------------------------------------------------

def torsion_amplitudes(solver: dict, periods: float = 3.0, dx: float = 0.01):
    """UCM cylinder (lambda = 10 s) on a sticky floor, twisted in its fundamental torsion mode
    u = A r sin(pi y / 2 L) e_theta, with C_p = grad u (C = 0 would make the first step a PIC step: it lost 5 %
    of the amplitude); returns (times, mode amplitudes, omega)."""
    R, L, G, rho = 0.05, 0.1, 4000.0, 1000.0
    cs = math.sqrt(G / rho)
    omega = math.pi * cs / (2 * L)
    d = {"domain": {"size": [0.14, 0.12, 0.14], "origin": [-0.07, 0.0, -0.07], "dx": dx}, "gravity": [0.0, 0.0, 0.0],
         "time": {"end": periods * 2 * math.pi / omega, "fps": 40 * omega / (2 * math.pi)},
         "solver": {"wall_ghosts": True, **solver},
         "materials": [{"name": "e", "model": "ucm", "mu": G * 10.0, "lambda_b": 10.0, "density": rho,
                        "sound_speed": 5.0}],
         "bodies": [{"shape": "cylinder", "material": "e", "center": [0.0, L / 2, 0.0], "radius": R, "height": L}],
         "boundaries": {"y_min": {"type": "sticky"}}, "output": {"preview": False}}
    sim = make_sim(d)
    A = 0.02 / R  # 2 cm/s at the rim at the top
    x = sim.particles["x"]
    k = math.pi / (2 * L)
    phi, dphi = np.sin(k * x[:, 1]), k * np.cos(k * x[:, 1])
    sim.particles["v"][:, 0] = -A * x[:, 2] * phi
    sim.particles["v"][:, 2] = A * x[:, 0] * phi
    sim.particles["v"][:, 1] = 0.0
    C = np.zeros((len(phi), 3, 3))
    C[:, 0, 1], C[:, 0, 2] = -A * dphi * x[:, 2], -A * phi
    C[:, 2, 0], C[:, 2, 1] = A * phi, A * dphi * x[:, 0]
    sim.particles["C"][...] = C.reshape(-1, 9)
    sim.last_max_speed = None
    sim.initialize_rates()
    t, amp = [0.0], [1.0]
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
        p = sim.particles
        x, v, m = p["x"], p["v"], p["mass"]
        shape = np.sin(math.pi * np.clip(x[:, 1], 0, L) / (2 * L))
        vtheta = (x[:, 0] * v[:, 2] - x[:, 2] * v[:, 0])  # r u_theta
        r2 = x[:, 0] ** 2 + x[:, 2] ** 2
        amp.append(float(np.sum(m * vtheta * shape) / np.sum(m * r2 * shape**2)) / A)
        t.append(sim.time)
    return np.array(t), np.array(amp), omega


def decay_rate(t: np.ndarray, amp: np.ndarray) -> float:
    """Slope of log |amplitude| through the velocity extrema (one per half period)."""
    a = np.abs(amp)
    peaks = [k for k in range(1, len(a) - 1) if a[k] >= a[k - 1] and a[k] >= a[k + 1] and a[k] > 0.2]
    peaks = [0] + peaks
    slope, _ = np.polyfit(t[peaks], np.log(a[peaks]), 1)
    return -float(slope)


@pytest.mark.long
def test_apic_keeps_the_elastic_torsion_mode():
    """The spurious decay is APIC's loss at the free surfaces, a loss per step that falls like dx^2 at a fixed
    cfl (docs/derivations.md, "APIC"): measured 0.32 1/s above relaxation at 10 cells across, 0.07 at 20 (two
    periods here). Symplectic Euler shows the same loss (its forward-Euler stress update grows the mode by
    about as much at cfl 0.5), the pure FLIP transfer does not (0.07 at 10 cells)."""
    relaxation = 1.0 / (2 * 10.0)  # UCM amplitude decay 1/(2 lambda) at omega lambda >> 1
    spurious = [decay_rate(*torsion_amplitudes({"transfer": "apic"}, periods=2.0, dx=dx)[:2]) - relaxation
                for dx in (0.01, 0.005)]
    assert spurious[1] < 0.1
    assert spurious[0] > 3 * spurious[1]  # it converges away with the grid


# ---- angular momentum ----------------------------------------------------------------------------

def angular_momentum(sim: Simulation) -> np.ndarray:
    """Particle angular momentum about the origin, with APIC's affine part m (C D)^T : eps, D = dx^2/4 I."""
    p = sim.particles
    m, x, v = p["mass"], p["x"], p["v"]
    L = np.sum(m[:, None] * np.cross(x, v), axis=0)
    C = p["C"].reshape(-1, 3, 3)
    D = sim.model.dx**2 / 4
    spin = np.stack([C[:, 2, 1] - C[:, 1, 2], C[:, 0, 2] - C[:, 2, 0], C[:, 1, 0] - C[:, 0, 1]], axis=1)
    return L + D * np.sum(m[:, None] * spin, axis=0)


def rotating_ball(solver: dict) -> float:
    """Relative change of the angular momentum of a ball spinning freely (no gravity, no walls touched)."""
    omega = np.array([0.0, 0.0, 20.0])
    d = {"domain": {"size": [0.4, 0.4, 0.4], "origin": [-0.2, -0.2, -0.2], "cells": 20}, "gravity": [0.0, 0.0, 0.0],
         "time": {"end": 0.05, "fps": 100}, "solver": solver,
         "materials": [{"name": "l", "model": "newtonian", "mu": 1.0, "density": 1000.0, "sound_speed": 10.0}],
         "bodies": [{"shape": "sphere", "material": "l", "center": [0.01, 0.0, 0.0], "radius": 0.08}],
         "output": {"preview": False}}
    sim = make_sim(d)
    x = sim.particles["x"]
    sim.particles["v"][...] = np.cross(omega, x)
    if solver.get("transfer") == "apic":
        C = np.zeros((3, 3))
        C[0, 1], C[1, 0] = -omega[2], omega[2]
        sim.particles["C"][...] = C.ravel()
    sim.last_max_speed = None
    sim.initialize_rates()
    L0 = angular_momentum(sim)
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
    return float(np.linalg.norm(angular_momentum(sim) - L0) / np.linalg.norm(L0))


def test_apic_transfers_conserve_angular_momentum_to_round_off():
    """With symplectic Euler the step is Jiang et al.'s APIC exactly (P2G at x^n, x^{n+1} = x^n + dt v_p^{n+1})."""
    assert rotating_ball({"transfer": "apic", "scheme": "symplectic-euler"}) < 1e-12


def test_gs4_apic_keeps_angular_momentum_far_better_than_the_blend():
    """Measured 4.4e-5 over one radian at cfl = 0.5 (3.6e-4 before the particles were carried from x~ and C's
    rotation part taken from the moved offsets; docs/derivations.md, "APIC") against 0.23 for the PIC/FLIP
    blend, whose PIC part damps rotation."""
    apic, blend = rotating_ball({"transfer": "apic"}), rotating_ball({"transfer": "pic-flip"})
    assert apic < 1e-4 and apic < blend / 1000


def orbit_angular_momentum_change(p, omega_dt: float) -> float:
    """Relative change of x × v over one radian of a point on a circular orbit, x'' = -x (the rigid rotation
    of the ball seen by one particle), integrated by explicit GS4-II with parameters p."""
    x, v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    a, h = -x, omega_dt
    for _ in range(int(round(1.0 / h))):
        abar = -(x + p.W1L1 * h * v + p.W2L2 * h * h * a)  # the force at the prediction x~
        da = (abar - a) / p.W1L6
        x, v, a = x + p.l1 * h * v + h * h * (p.l2 * a + p.l3 * da), v + h * (p.l4 * a + p.l5 * da), a + da
    return float(np.cross(x, v)[2]) - 1.0


def test_gs4_itself_does_not_conserve_angular_momentum():
    """Why the round-off goal below is out of GS4's reach: its principal roots lie inside the unit circle
    at every omega dt > 0 (the algorithmic damping), so a circular orbit, a rotation seen in fixed axes, spirals
    in and no quadratic quantity of (x, v, a) can be invariant. The loss is second order in dt (2.5e-5 per radian
    at omega dt = 0.02); symplectic Euler, a kick at x then a drift with the new velocity, keeps x × v exactly."""
    from rheompm.physics import gs4
    p = gs4.second_order(0.5, 0.5)
    coarse, fine = (-orbit_angular_momentum_change(p, h) for h in (0.02, 0.01))
    assert 1e-6 < coarse < 1e-4
    assert coarse / fine == pytest.approx(4.0, rel=0.15)
    assert abs(orbit_angular_momentum_change(gs4.symplectic_euler(), 0.02)) < 1e-13


@pytest.mark.long
@pytest.mark.xfail(strict=True, reason=(
    "issue 11's goal (angular momentum of a freely rotating body to round-off) is reached by symplectic Euler "
    "only, and GS4 with rho_inf < 1 cannot reach it (test_gs4_itself_does_not_conserve_angular_momentum): "
    "4.4e-5 at cfl 0.5, 2.3e-5 at cfl 0.25 (docs/derivations.md, \"APIC\")"))
def test_gs4_apic_conserves_angular_momentum_to_round_off():
    assert rotating_ball({"transfer": "apic"}) < 1e-12


# ---- stability of APIC's affine mode -----------------------------------------------------------

DX_DROP = 0.025


def lone_particle(solver: dict, gravity: float = -9.81) -> Simulation:
    """One particle (dx/2 cube of liquid, c0 = 20 m/s) released from a point nozzle at the top of a box, alone on
    its nodes: the drop of tests/test_emitter.py."""
    vp = (DX_DROP / 2) ** 3
    rate = vp / (3 * DX_DROP)
    d = {"domain": {"size": [0.4, 0.4, 0.4], "dx": DX_DROP}, "gravity": [0.0, gravity, 0.0],
         "time": {"end": 1.0, "fps": 20}, "solver": solver,
         "materials": [{"name": "m", "model": "newtonian", "mu": 0.01, "density": 1000.0, "sound_speed": 20.0}],
         "emitters": [{"material": "m", "rate": rate, "velocity": 1.0, "end": 1.5 * vp / rate,
                       "path": [{"t": 0.0, "position": [0.2, 0.38, 0.2]}]}],
         "output": {"preview": False}}
    sim = make_sim(d)
    while sim.num_particles == 0:
        sim.step(sim.stable_dt())
    return sim


@pytest.mark.parametrize("scheme", ["explicit-gs4", "symplectic-euler"])
def test_a_lone_apic_particle_falls_freely_at_cfl_one_half(scheme):
    """Before the continuity was coupled to the step's motion (docs/derivations.md, "Continuity with the
    motion") tr C_p of this particle grew from 1e-12 to 1e4 1/s and the step failed at t = 0.12 s, with either
    scheme, at cfl 0.5 and 0.25."""
    sim = lone_particle({"transfer": "apic", "scheme": scheme, "cfl": 0.5})
    t0, y0, v0 = sim.time, float(sim.particles["x"][0, 1]), float(sim.particles["v"][0, 1])
    largest_dt = 0.0
    while sim.time < 0.2:
        largest_dt = max(largest_dt, sim.stable_dt())
        sim.step(sim.stable_dt())
        assert abs(np.trace(sim.particles["C"][0].reshape(3, 3))) < 1e-9
    t = sim.time - t0
    # GS4 integrates a constant acceleration exactly; symplectic Euler lags by at most g t dt / 2
    tol = 1e-9 if scheme == "explicit-gs4" else 0.5 * 9.81 * t * largest_dt
    assert float(sim.particles["x"][0, 1]) == pytest.approx(y0 + v0 * t - 0.5 * 9.81 * t * t, abs=tol)
    assert float(sim.particles["density"][0]) == pytest.approx(1000.0, rel=1e-12)


@pytest.mark.parametrize("scheme, growth", [("explicit-gs4", 0.01), ("symplectic-euler", 1.5)])
def test_the_affine_mode_of_a_lone_particle_stays_bounded(scheme, growth):
    """An expansion C_p = 1/s I given to a lone particle is an oscillation of tr C with the density at
    sqrt(12) c0 / dx (3.5 times the grid's fastest sound mode per dx). GS4 (rho_inf = 0.5) damps it
    (amplification 0.93 a step at the affine step limit), symplectic Euler keeps its amplitude
    (amplification 1): over 300 steps |tr C| ends below growth * 3/s."""
    sim = lone_particle({"transfer": "apic", "scheme": scheme, "cfl": 0.5}, gravity=0.0)
    sim.particles["C"][0] = np.eye(3).ravel()
    largest = 0.0
    for _ in range(300):
        sim.step(sim.stable_dt())
        largest = max(largest, abs(float(np.trace(sim.particles["C"][0].reshape(3, 3)))))
    assert largest < 3.0 * max(growth, 1.0)
    assert abs(float(np.trace(sim.particles["C"][0].reshape(3, 3)))) < 3.0 * growth


def test_inviscid_apic_liquid_at_rest_stays_at_rest():
    """A block of inviscid liquid with 1 mm/s velocity noise: the noise must not grow. With the GS4-I continuity
    taken at the explicit velocity its kinetic energy grew 100-fold in 200 steps (APIC, GS4, cfl 0.5)."""
    d = {"domain": {"size": [0.4, 0.4, 0.4], "dx": DX_DROP}, "gravity": [0.0, 0.0, 0.0],
         "time": {"end": 10.0, "fps": 20}, "solver": {"transfer": "apic", "cfl": 0.5},
         "materials": [{"name": "m", "model": "newtonian", "mu": 0.0, "density": 1000.0, "sound_speed": 20.0}],
         "bodies": [{"shape": "box", "material": "m", "center": [0.2, 0.2, 0.2], "size": [0.1, 0.1, 0.1]}],
         "output": {"preview": False}}
    sim = make_sim(d)
    sim.particles["v"][...] = 1e-3 * np.random.default_rng(1).standard_normal(sim.particles["v"].shape)
    sim.last_max_speed = None
    sim.initialize_rates()

    def energy():
        p = sim.particles
        return float(np.sum(p["mass"] * np.sum(p["v"] ** 2, axis=1)))

    e0 = energy()
    for _ in range(250):
        sim.step(sim.stable_dt())
    assert energy() < e0


def test_affine_step_limit_is_where_the_affine_mode_turns_unstable():
    """The affine candidate of the step rule (timestep.py) uses the omega dt at which the affine mode's
    amplification first exceeds 1, and it binds only for nearly isolated particles (GS4 rho_inf = 0.5:
    eta > 0.62)."""
    from rheompm.physics import gs4
    from rheompm.physics.timestep import MaterialRates, StepLimits, affine_mode_amplification, stable_dt

    d, s = gs4.second_order(0.5, 0.5), gs4.first_order_paired(0.5, 0.5)
    limits = StepLimits.for_integrators(d, s)
    radius = lambda h: max(abs(np.linalg.eigvals(affine_mode_amplification(d, s, h))))  # noqa: E731
    assert radius(0.999 * limits.affine_oscillation) <= 1.0 + 1e-9 < radius(1.001 * limits.affine_oscillation)
    assert limits.affine_oscillation > limits.oscillation  # no acceleration state: more stable than a grid mode
    rates = MaterialRates(nu_local=0.0, elastic_speed=0.0, relaxation_time=math.inf)
    base = stable_dt(0.025, 0.0, 20.0, rates, limits, 0.5, 1.0)
    assert stable_dt(0.025, 0.0, 20.0, rates, limits, 0.5, 1.0, affine_isolation=0.6) == base
    lone = stable_dt(0.025, 0.0, 20.0, rates, limits, 0.5, 1.0, affine_isolation=1.0)
    assert lone == pytest.approx(0.5 * limits.affine_oscillation * 0.025 / (math.sqrt(12.0) * 20.0), rel=1e-12)
    assert lone < base
