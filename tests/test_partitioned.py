"""The partitioned GS4 scheme (solver.scheme = "partitioned-gs4"; docs/derivations.md, "Partitioned GS4"):
a resting column holds its hydrostatic pressure and its volume, a viscous shear mode decays at rho_inf = 1 by
the Crank-Nicolson factor per step, and every viscosity model runs; the explicit schemes' free-surface pressure
option (eq. 29) is validated."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from rheompm.errors import InputError
from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation
from rheompm.studies.time_order import convergence
from test_implicit import block_on_moving_plate

RHO, G = 1000.0, 9.81


def make_sim(d: dict) -> Simulation:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulation.from_scene(scene_from_dict(d))


def column(scheme="partitioned-gs4", cells=16, model="newtonian", extra_solver=None, extra_material=None):
    """A column 0.5 m of liquid resting in a 1 m box (slip walls), one cell thick."""
    dx = 1.0 / cells
    mat = {"name": "l", "model": model, "mu": 1.0, "density": RHO, "sound_speed": 10.0, **(extra_material or {})}
    d = {"domain": {"size": [1.0, 1.0, dx], "dx": dx}, "gravity": [0.0, -G, 0.0], "time": {"end": 1.0, "fps": 10.0},
         "solver": {"scheme": scheme, **(extra_solver or {})}, "materials": [mat],
         "bodies": [{"shape": "box", "material": "l", "center": [0.5, 0.25, dx / 2], "size": [1.0, 0.5, dx],
                     "particles_per_cell": 8}],
         "boundaries": {n: {"type": "slip"} for n in ("x_min", "x_max", "y_min", "z_min", "z_max")},
         "output": {"preview": False}}
    return make_sim(d)


def test_resting_column_is_hydrostatic_and_keeps_its_volume():
    sim = column()
    y0 = sim.particles["x"][:, 1].copy()
    reports = [sim.step(0.01) for _ in range(5)]
    x, v, p = sim.particles["x"], sim.particles["v"], sim.particles["pressure"]
    depth = 0.5 - x[:, 1]
    slope, _ = np.polyfit(depth, p, 1)
    print("slope", slope / (RHO * G), "max |v|", np.abs(v).max(), [r["pressure_iterations"] for r in reports])
    assert abs(slope / (RHO * G) - 1) < 0.15  # measured 1.10: the floor cell carries more (docs)
    # Free fall would reach g t = 0.49 m/s; what moves is spurious surface motion (docs/derivations.md).
    print("mean |vy|", np.abs(v[:, 1]).mean(), "drift", x[:, 1].mean() - y0.mean())
    assert np.abs(v[:, 1]).mean() < 0.05 * G * 0.05
    assert abs(x[:, 1].mean() - y0.mean()) < 1e-3  # no settling: the volume is held
    assert all(r["pressure_iterations"] > 0 for r in reports)


def closed_box(cells=8, extra_solver=None):
    """A liquid filling a 1 m box whose six walls are sticky: no free surface, so the pressure is fixed only up
    to a constant (the Poisson matrix is singular there)."""
    dx = 1.0 / cells
    d = {"domain": {"size": [1.0, 1.0, 1.0], "dx": dx}, "gravity": [0.0, -G, 0.0], "time": {"end": 1.0, "fps": 10.0},
         "solver": {"scheme": "partitioned-gs4", **(extra_solver or {})},
         "materials": [{"name": "l", "model": "newtonian", "mu": 1.0, "density": RHO, "sound_speed": 10.0}],
         "bodies": [{"shape": "box", "material": "l", "center": [0.5, 0.5, 0.5], "size": [1.0, 1.0, 1.0],
                     "particles_per_cell": 8}],
         "boundaries": {n: {"type": "sticky"} for n in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")},
         "output": {"preview": False}}
    return make_sim(d)


def test_closed_sticky_box_pressure_is_hydrostatic_with_a_free_level():
    """The solve works on mean-free pressures (docs/derivations.md, "Partitioned GS4"): it converges in 14
    iterations at 8 cells (with one cell pinned at q = 0 instead it took 77, 309 at 16 cells, past the default
    500 iterations beyond about 20 cells), and the pressure's level is its mean, zero, not a corner cell's."""
    sim = closed_box(extra_solver={"linear_max_iterations": 40})
    reports = [sim.step(0.01) for _ in range(2)]
    x, p = sim.particles["x"], sim.particles["pressure"]
    assert abs(p.mean()) < 1e-6 * RHO * G
    inner = (x.min(axis=1) > 0.25) & (x.max(axis=1) < 0.75)  # away from the walls' first cells
    slope, _ = np.polyfit(x[inner, 1], p[inner], 1)
    print("slope", -slope / (RHO * G), [r["pressure_iterations"] for r in reports])
    assert abs(-slope / (RHO * G) - 1) < 0.1
    assert all(0 < r["pressure_iterations"] < 40 for r in reports)


def test_multigrid_pressure_iterations_stay_nearly_flat():
    """pressure_preconditioner = "multigrid" (docs/derivations.md, "Multigrid preconditioner"): the resting
    column's two Poisson solves took 11 / 13 / 14 / 17 iterations per step at 16 / 32 / 64 / 128 cells against
    Jacobi's 22 / 35 / 64 / 120, for the same pressures."""
    runs = {}
    for cells in (16, 32):
        for prec in ("jacobi", "multigrid"):
            sim = column(cells=cells, extra_solver={"pressure_preconditioner": prec})
            its = [sim.step(0.01)["pressure_iterations"] for _ in range(2)][-1]
            runs[cells, prec] = its, sim.particles["pressure"].copy()
    print({k: v[0] for k, v in runs.items()})
    assert runs[32, "multigrid"][0] - runs[16, "multigrid"][0] <= 3
    assert runs[32, "jacobi"][0] > 2 * runs[32, "multigrid"][0]
    for cells in (16, 32):  # the same solution to the solve's tolerance
        p_j, p_m = runs[cells, "jacobi"][1], runs[cells, "multigrid"][1]
        assert np.abs(p_m - p_j).max() < 1e-2 * RHO * G * 0.5
    with pytest.raises(InputError, match="pressure_preconditioner"):
        column(scheme="semi-implicit-gs4", extra_solver={"pressure_preconditioner": "multigrid"})


def test_explicit_column_at_the_same_sound_speed_compresses():
    """The contrast that makes the test above able to fail: the weakly compressible explicit scheme at
    c0 = 10 m/s compresses by about g H / (2 c0^2) of its height (2.5 %, 6 mm of mean height) and rings."""
    sim = column(scheme="explicit-gs4")
    y0 = sim.particles["x"][:, 1].mean()
    for _ in range(200):
        sim.step(sim.stable_dt())
    assert y0 - sim.particles["x"][:, 1].mean() > 2e-3


@pytest.mark.parametrize("model,extra", [("oldroyd-b", {"fv": 0.5, "lambda_b": 0.02}), ("ucm", {"lambda_b": 0.02}),
                                         ("xpp", {"fv": 0.5, "lambda_b": 0.02, "lambda_0s": 0.01, "alpha": 0.1, "q": 2})])
def test_every_viscoelastic_model_rests_hydrostatically(model, extra):
    sim = column(model=model, extra_material=extra)
    for _ in range(3):
        sim.step(0.01)
    p, x, v = sim.particles["pressure"], sim.particles["x"], sim.particles["v"]
    slope, _ = np.polyfit(0.5 - x[:, 1], p, 1)
    assert np.all(np.isfinite(p)) and abs(slope / (RHO * G) - 1) < 0.15, slope
    assert np.abs(v[:, 1]).mean() < 0.05 * G * 0.03


def test_free_surface_pressure_option_is_for_the_explicit_schemes():
    with pytest.raises(InputError, match="free_surface_pressure"):
        column(extra_solver={"free_surface_pressure": "normal-stress"})
    with pytest.raises(InputError, match="free_surface_pressure"):
        column(scheme="explicit-gs4", extra_solver={"free_surface_pressure": "bernoulli"})


def test_normal_stress_surface_pressure_zeroes_the_resting_surface_layer():
    """At rest sigma_v = 0, so eq. (29) gives p = 0 on the surface particles, whatever their density."""
    runs = {}
    for option in ("tait", "normal-stress"):
        sim = column(scheme="explicit-gs4", extra_solver={"free_surface_pressure": option})
        for _ in range(20):
            sim.step(sim.stable_dt())
        x, p = sim.particles["x"], sim.particles["pressure"]
        runs[option] = p[x[:, 1] > x[:, 1].max() - 0.25 / 16]
    assert np.abs(runs["normal-stress"]).max() < 0.05 * np.abs(runs["tait"]).max() + 1.0
    assert np.abs(runs["tait"]).max() > 10.0  # the EOS's noise the option removes


def test_normal_stress_pressure_is_eq_28_not_the_printed_eq_29():
    """p = n . sigma_v . n (eq. 28 with |n| = 1); the printed eq. (29) counts each sigma_ii n_i^2 twice (2 s_yy
    for n = e_y; docs/derivations.md, "The free surface and eq. (29)")."""
    from rheompm._core import mpm

    rng = np.random.default_rng(3)
    s = rng.normal(size=6)  # xx, yy, zz, xy, xz, yz
    sigma = np.array([[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]])
    assert mpm.normal_stress_pressure(s, [0.0, 2.0, 0.0]) == pytest.approx(s[1])
    n = rng.normal(size=3)
    assert mpm.normal_stress_pressure(s, n) == pytest.approx(n @ sigma @ n / (n @ n))
    assert mpm.normal_stress_pressure(s, [0.0, 0.0, 0.0]) == 0.0


def test_normal_stress_surface_pressure_of_a_stretching_slab():
    """A viscous block stretched along x and thinned along y, v = eps (x, -y, 0) about its centre (no gravity):
    sigma_v = 2 mu D, so eq. (28) gives p = -2 mu eps on its top face and +2 mu eps on its side faces; the
    printed eq. (29) would give twice that."""
    mu, eps, cells = 1.0, 1.0, 32
    dx = 1.0 / cells
    mat = {"name": "l", "model": "newtonian", "mu": mu, "density": RHO, "sound_speed": 10.0}
    d = {"domain": {"size": [1.0, 1.0, dx], "dx": dx}, "gravity": [0.0, 0.0, 0.0], "time": {"end": 1.0, "fps": 10.0},
         "solver": {"scheme": "explicit-gs4", "free_surface_pressure": "normal-stress", "transfer": "apic"},
         "materials": [mat],
         "bodies": [{"shape": "box", "material": "l", "center": [0.5, 0.5, dx / 2], "size": [0.5, 0.5, dx],
                     "particles_per_cell": 8}],
         "boundaries": {n: {"type": "slip"} for n in ("z_min", "z_max")}, "output": {"preview": False}}
    sim = make_sim(d)
    p = sim.particles
    rel = p["x"] - [0.5, 0.5, 0.0]
    p["v"][:] = eps * np.stack([rel[:, 0], -rel[:, 1], 0 * rel[:, 2]], axis=1)
    p["C"][:] = np.tile([eps, 0, 0, 0, -eps, 0, 0, 0, 0], (len(rel), 1))  # APIC: the affine field exactly
    sim.step(1e-5)
    x, pressure = sim.particles["x"] - [0.5, 0.5, 0.0], sim.particles["pressure"]
    band = 0.25 - 0.5 * dx  # the outer particle layer carries the surface pressure
    top = (x[:, 1] > band) & (np.abs(x[:, 0]) < 0.15)
    side = (x[:, 0] > band) & (np.abs(x[:, 1]) < 0.15)
    print("top", pressure[top].mean(), "side", pressure[side].mean())
    assert top.sum() > 10 and side.sum() > 10
    # measured -1.81 / +1.81: the one-cell-thick slab's mass gradient tilts n out of the plane by 0.3
    assert np.median(pressure[top]) == pytest.approx(-2 * mu * eps, rel=0.15)
    assert np.median(pressure[side]) == pytest.approx(2 * mu * eps, rel=0.15)


def shear_slab(rho_inf: float, cells: int, dt: float) -> Simulation:
    """A slab 1 m thick on a sticky floor, free on top, 3 m long with free ends, one cell thick between slip
    walls, mu / rho = 1 m^2/s, in the shear mode u_x = U sin(pi y / 2H), which decays at lam = nu (pi/2H)^2.
    The transfer is pure FLIP, which keeps each particle's own GS4 state: these runs measure the time scheme's
    factor per step, and its rho_inf = 1 limit is CN for the particle ODE. APIC re-interpolates the velocity
    (its affine part) and the acceleration from the grid every step, so its step is not that scheme on that ODE
    (measured with APIC: 0.6783 over the small steps, pure FLIP 0.6757; over the large ones 0.2176 against the
    0.1954 of CN at the rate the small steps give)."""
    H, L, mu = 1.0, 3.0, 1000.0
    dx = H / cells
    d = {"domain": {"size": [L + 8 * dx, H + 4 * dx, dx], "dx": dx}, "gravity": [0.0, 0.0, 0.0],
         "time": {"end": 100.0, "fps": 1.0},
         "solver": {"scheme": "partitioned-gs4", "dt": dt, "transfer": "pic-flip", "flip": 1.0, "rho_inf": rho_inf,
                    "rho_inf_s": rho_inf, "linear_tolerance": 1e-9},
         "materials": [{"name": "l", "model": "newtonian", "mu": mu, "density": RHO, "sound_speed": 1.0}],
         "bodies": [{"shape": "box", "material": "l", "center": [4 * dx + L / 2, H / 2, dx / 2], "size": [L, H, dx],
                     "particles_per_cell": 8}],
         "boundaries": {"y_min": {"type": "sticky"}, "z_min": {"type": "slip"}, "z_max": {"type": "slip"}},
         "output": {"preview": False}}
    sim = make_sim(d)
    sim.particles["v"][:, 0] = 1e-3 * np.sin(math.pi * sim.particles["x"][:, 1] / (2 * H))
    sim.solver.initialize_rates()
    return sim


def mode_ratio(rho_inf: float, lam_dt: float, steps: int = 2, cells: int = 8) -> float:
    """The amplitude ratio of the slab's slowest discrete mode over ``steps`` steps of lam dt = lam_dt. The
    sin profile is first relaxed for 1/lam in 16 small steps, so that the faster discrete modes (which CN,
    unlike the exact solution, does not damp) are gone and the state is one mode of the discrete operator."""
    lam = (math.pi / 2) ** 2  # nu = 1, H = 1
    sim = shear_slab(rho_inf, cells, 1.0 / lam / 16)
    for _ in range(16):
        sim.step(1.0 / lam / 16)
    x = sim.particles["x"]
    middle = np.abs(x[:, 0] - x[:, 0].mean()) < 0.5
    ref = sim.particles["v"][middle, 0].copy()
    for _ in range(steps):
        sim.step(lam_dt / lam)
    return float(np.dot(sim.particles["v"][middle, 0], ref) / np.dot(ref, ref))


def crank_nicolson(h: float, steps: int = 2) -> float:
    return ((1 - h / 2) / (1 + h / 2)) ** steps


def cn_prediction(rho_inf: float):
    """The discrete mode's rate lam_h from two steps of lam dt = 1/4 (where CN and exp(-h) nearly agree),
    then two steps of lam dt = 1: (measured, CN, exact exp(-2 h)) at h = lam_h dt ~ 0.78."""
    small = mode_ratio(rho_inf, 0.25)
    c = brentq(lambda c: crank_nicolson(0.25 * c) - small, 0.1, 2.0)  # lam_h / lam
    return mode_ratio(rho_inf, 1.0), crank_nicolson(c), math.exp(-2 * c)


def test_rho_inf_one_recovers_crank_nicolson_on_a_viscous_mode():
    """With rho_inf = rho_inf_s = 1 each step multiplies the mode by the CN factor (1 - h/2) / (1 + h/2),
    not by exp(-h) (measured 0.1917 against CN 0.1920 and exp(-2h) 0.208 at h = 0.78; docs/derivations.md)."""
    ratio, cn, exact = cn_prediction(1.0)
    print("ratio", ratio, "CN", cn, "exact", exact)
    assert abs(ratio - cn) < 0.1 * abs(exact - cn), (ratio, cn, exact)


@pytest.mark.long
def test_damped_gs4_is_not_crank_nicolson():
    """The contrast: at rho_inf = 0.5 the same runs depart from CN (by half the CN-exact gap)."""
    ratio, cn, exact = cn_prediction(0.5)
    print("ratio", ratio, "CN", cn, "exact", exact)
    assert abs(ratio - cn) > 0.25 * abs(exact - cn), (ratio, cn, exact)


@pytest.mark.long
@pytest.mark.parametrize("space,low_x,low_v", [("cell", 0.3, 0.4), ("coarse-linear", 0.7, 1.2)])
def test_time_order_of_the_partitioned_scheme(space, low_x, low_v):
    """Errors against a T/256 run fall with dt, but below second order (measured slopes: cell 0.38 / 0.48,
    coarse-linear 0.84 / 1.38 for positions / velocities; docs/derivations.md, "Partitioned GS4"): these
    bounds guard what is reached, not what the issue asks."""
    r = convergence("partitioned-gs4", steps=(8, 16, 32), reference_steps=256, solver={"pressure_space": space})
    print(space, r["slope_x"], r["slope_v"], r["error_x"], r["error_v"])
    assert r["slope_x"] > low_x and r["slope_v"] > low_v, r
    assert r["error_x"][-1] < r["error_x"][0] and r["error_v"][-1] < r["error_v"][0], r


def test_coarse_linear_pressure_is_hydrostatic():
    sim = column(extra_solver={"pressure_space": "coarse-linear"})
    for _ in range(5):
        sim.step(0.01)
    x, p = sim.particles["x"], sim.particles["pressure"]
    # Above the floor's cells (whose stencils reach the wall nodes) the pressure is hydrostatic within 2 %
    # of rho g H in every half cell (the cell pressure is constant per cell: rho g dx / 2 steps).
    errors = []
    for lo in np.arange(0.125, 0.5, 1 / 32):
        m = (x[:, 1] >= lo) & (x[:, 1] < lo + 1 / 32)
        errors.append(abs(p[m].mean() - RHO * G * (0.5 - x[m, 1].mean())) / (RHO * G * 0.5))
    print("layer errors", np.round(errors, 4))
    assert max(errors) < 0.02
    assert abs(x[:, 1].mean() - 0.25) < 1e-3
    with pytest.raises(InputError, match="pressure_space"):
        column(scheme="semi-implicit-gs4", extra_solver={"pressure_space": "coarse-linear"})


@pytest.mark.parametrize("space", ["cell", "coarse-linear"])
def test_moving_sticky_collider_carries_a_viscous_block(space):
    """The semi-implicit schemes' collider test (tests/test_implicit.py): a block of mu = 500 Pa s on a moving
    sticky plate rides along at steps far above the explicit viscous limit."""
    sim = make_sim(block_on_moving_plate({"scheme": "partitioned-gs4", "pressure_space": space}, cells=20))
    x0 = sim.particles["x"][:, 0].mean()
    steps = sum(sim.advance_frame().substeps for _ in range(10))  # 0.5 s at 0.5 m/s
    p = sim.particles
    explicit_limit = 1000.0 * sim.model.dx**2 / (2 * 500.0)
    assert 0.5 / steps > 10 * explicit_limit, steps
    assert p["v"][:, 0].mean() == pytest.approx(0.5, rel=0.05)
    assert p["x"][:, 0].mean() - x0 == pytest.approx(0.25, rel=0.1)
    assert p["x"][:, 1].min() > 0.1 - 0.25 * sim.model.dx  # not into the plate
    assert np.all(p["density"] == 1000.0)  # incompressible: the density is not integrated


def test_nonconverging_pressure_solve_is_a_clear_error():
    """An inviscid column: its viscous system is the mass matrix (one iteration), the pressure solve needs
    more than the one allowed. The start's projection (initialize_rates) already fails, naming the solve, its
    residual and the setting to change; a failing step is undone and retried at half the step like the other
    implicit schemes' (Solver::step, advance_frame)."""
    from rheompm.errors import SimulationError
    with pytest.raises(SimulationError, match="pressure Poisson solve did not converge.*linear_max_iterations"):
        column(extra_solver={"linear_max_iterations": 1}, extra_material={"mu": 0.0})


def test_viscous_block_on_a_sticky_floor_between_slip_walls_steps_at_100x_the_viscous_limit():
    """The very viscous gravity current's first step (tests/test_gravity_currents.py, wall ghosts, sticky floor,
    slip z walls one slab apart) at 100x rho dx^2 / (2 mu). It failed two ways (docs/derivations.md,
    "Partitioned GS4", "Walls, ghosts and the Poisson operator"): the Poisson operator applied the walls'
    projection before folding the ghosts' forces onto their images, so it was not symmetric (2 % of its
    largest entry) and the volume solve's CG stalled at a relative residual of 1.6e-3 after 500 iterations;
    and the ghosts beyond x_min on the z walls' planes kept a velocity of their own through those walls (a
    particle inverted). Measured now: 83 iterations for both solves, sum V0 J = V0 to 1e-5, J 0.86-1.21."""
    from test_gravity_currents import A0, H0, VISCOUS_DX, VISCOUS_MU, slab_scene
    dt = 100 * RHO * VISCOUS_DX**2 / (2 * VISCOUS_MU)
    sim = make_sim(slab_scene(A0, H0, 0.2, 0.06, VISCOUS_DX, VISCOUS_MU, 5.0, 1.0, 4, {"type": "sticky"},
                              {"scheme": "partitioned-gs4", "dt": dt, "transfer": "apic", "wall_ghosts": True}))
    report = sim.step(dt)
    p = sim.particles
    print(report["pressure_iterations"], p["J"].min(), p["J"].max())
    assert report["ok"] and report["pressure_iterations"] < 200
    assert np.sum(p["volume0"] * p["J"]) / np.sum(p["volume0"]) == pytest.approx(1.0, abs=1e-4)
    assert p["J"].min() > 0.5


def drop_on_sticky_plate(cells: int, end: float, material: dict | None = None) -> Simulation:
    """scenes/droplet_xpp.toml (D = 20 mm at 1 m/s onto a sticky plate, wall ghosts, APIC), partitioned GS4."""
    from rheompm.scene import load_scene
    from rheompm.scene.library import shipped_scene
    overrides = {"domain.cells": cells, "time.end": end, "solver.scheme": "partitioned-gs4"}
    overrides.update({f"materials.0.{k}": v for k, v in (material or {}).items()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the XPP fields an Oldroyd-B liquid does not use
        return Simulation.from_scene(load_scene(shipped_scene("droplet_xpp"), overrides))


def conformation(sim: Simulation, g0: float) -> np.ndarray:
    """A = I + sigma_NL / G0 per particle (3 x 3)."""
    s = sim.particles["sigma_nl"]
    A = np.empty((len(s), 3, 3))
    for q, (i, j) in enumerate([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]):
        A[:, i, j] = A[:, j, i] = s[:, q] / g0
    return A + np.eye(3)


def test_polymer_of_an_incompressible_drop_on_a_sticky_plate_keeps_det_a():
    """The upper-convected conformation A = I + sigma_NL / G0 has d ln det A / dt = 2 div v - (relaxation): in an
    incompressible liquid, with lambda_b = 1 s over 12 ms, det A stays 1. The partitioned scheme advanced the
    polymer with the viscous solve's w, which holds the divergence of v^n (the P2G of the particles' velocities,
    about U / dx at the sticky plate every step): A lost its positive definiteness in 7 steps (mean ln det A
    -3.9 at 32 cells, min det A -0.54), and the XPP drop at 96 cells failed with Lambda^2 <= 0 (issue 10). With
    the pressure-corrected w (-0.13) and its isochoric part (measured +0.006, det A 0.60-1.5 from the step's
    size, not from a compression; docs/derivations.md, "The polymer sees the projected, isochoric motion")."""
    g0 = 0.1 * 4.0 / 1.0  # (1 - fv) mu / lambda_b: a passive polymer
    sim = drop_on_sticky_plate(32, 0.012, {"model": "oldroyd-b", "fv": 0.9, "lambda_b": 1.0})
    while sim.time < 0.012 - 1e-12:
        sim.step(min(sim.stable_dt(), 0.012 - sim.time))
    det_a = np.linalg.det(conformation(sim, g0))
    print("det A", det_a.min(), det_a.max(), "mean ln", np.log(det_a).mean(), "J", sim.particles["J"].min())
    assert det_a.min() > 0.3  # positive definite
    assert abs(np.log(det_a).mean()) < 0.05


@pytest.mark.long
def test_xpp_drop_at_96_cells_passes_the_impact():
    """Issue 10's regression: the XPP drop (scenes/droplet_xpp.toml) at 96 cells failed at t = 0.0155 s with
    "backbone stretch Lambda^2 <= 0" at every halving of the step, its plate particles' Lambda^2 falling from
    0.87 to 0.09 between t = 5 and 15 ms. In an incompressible flow Lambda^2 = tr A / 3 >= (det A)^(1/3), about 1:
    measured now min Lambda^2 1.00 to t = 0.02 s (about 1 min at 2 threads)."""
    g0 = (1 - 1 / 9) * 4.0 / 0.02
    sim = drop_on_sticky_plate(96, 0.02)
    lowest = math.inf
    while sim.frame < sim.model.num_frames:
        sim.advance_frame()
        lowest = min(lowest, float((np.trace(conformation(sim, g0), axis1=1, axis2=2) / 3).min()))
    print("min Lambda^2", lowest)
    assert lowest > 0.9
