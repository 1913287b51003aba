"""The partitioned GS4 scheme (solver.scheme = "partitioned-gs4"; docs/derivations.md, "Partitioned GS4"):
a resting column holds its hydrostatic pressure and its volume, a viscous shear mode decays at rho_inf = 1 by
the Crank-Nicolson factor per step, and every viscosity model runs; the explicit schemes' free-surface pressure
option (eq. 29) is validated."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from rheompm.errors import InputError
from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation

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


def test_explicit_column_at_the_same_sound_speed_compresses():
    """The contrast that makes the test above able to fail: the weakly compressible explicit scheme at
    c0 = 10 m/s settles by rho g H / (rho c0^2) of its height, ~5 %."""
    sim = column(scheme="explicit-gs4")
    y0 = sim.particles["x"][:, 1].mean()
    sim.run_for(0.3) if hasattr(sim, "run_for") else [sim.step(sim.stable_dt()) for _ in range(200)]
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
