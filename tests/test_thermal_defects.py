"""Thermal defects of issue 11 item 4: Cross-WLF defaults, latent heat with one particle per cell,
thread-count independent heat solves."""
import textwrap

import numpy as np
import pytest

from rheompm.scene import load_scene
from rheompm.scene.schema import CrossWLF
from rheompm.scene.to_model import model_from_scene
from rheompm.simulation import PARTICLE_ARRAYS, Simulation, set_threads

from test_thermal import CUBE, HALVES
from test_thermal_latent import LATENT


def simulation(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text))
    return Simulation.from_scene(load_scene(path))


# An XPP drop at T = 150 (above T* = 100 of the default Cross-WLF constants) on a warm floor.
WLF = CUBE.replace('model = "newtonian"\nmu = 0.5',
                   'model = "xpp"\nmu = 0.5\nfv = 0.3\nlambda_b = 0.1\nlambda_0s = 0.05\nalpha = 0.1\nq = 4.0\n'
                   'viscosity_law = "cross-wlf"').replace(
    "temperature = 0.0", "temperature = 150.0\nvelocity = [0.0, -1.0, 0.0]").replace(
    "temperature = 1.0", "temperature = 150.0").replace("melting_point = 0.1\n", "").replace(
    "solid_shear_modulus = 1000.0\n", "")


def test_cross_wlf_without_a_table_uses_the_documented_defaults(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(WLF))
    with pytest.warns(UserWarning, match="caps it"):  # explicit: mu(150) = 1.6e5 Pa s is capped at mu = 0.5
        model = model_from_scene(load_scene(path))
    thermal = model.materials[0].thermal
    for key, value in CrossWLF().model_dump().items():
        assert thermal[key] == value, key
    sim = Simulation.from_model(model)
    for _ in range(10):
        sim.step(sim.stable_dt())
    p = sim.particles
    # mu(T) > 0 and G0(T) > 0: the stresses are finite and the elastic stress builds up (with D1 = 0, as
    # before, mu = G0 = 0 and the XPP stretch became NaN).
    assert np.all(np.isfinite(p["sigma_nl"])) and np.all(np.isfinite(p["x"]))
    assert np.abs(p["sigma_nl"]).max() > 0 and np.abs(p["sigma_l"]).max() > 0


def test_latent_heat_with_one_particle_per_cell_stays_finite_and_conserves_enthalpy(tmp_path):
    # One particle per cell sits on the cell centre, where the stencil's outer weights are exactly 0:
    # G2P must not divide by the (zero) mass of the empty nodes there (it gave NaN temperatures).
    text = HALVES.replace("melting_point = 0.1\n", LATENT).replace(
        'material = "wax"\n', 'material = "wax"\nparticles_per_cell = 1\n')
    sim = simulation(tmp_path, text)
    H0 = sim.total_heat()
    sim.advance_frame()
    T = sim.particles["T"]
    assert np.all(np.isfinite(T)) and np.all(np.isfinite(sim.particles["T_rate"]))
    assert abs(sim.total_heat() - H0) <= 1e-12 * abs(H0)
    assert T.min() >= -1e-9 and T.max() <= 1 + 1e-9


def run_threads(tmp_path, threads, text):
    previous = set_threads(None)
    try:
        set_threads(threads)
        sim = simulation(tmp_path, text)
        for _ in range(12):
            sim.step(sim.stable_dt())
        return {name: np.array(sim.particles[name]) for name in PARTICLE_ARRAYS}
    finally:
        set_threads(previous)


@pytest.mark.parametrize("text", [CUBE, HALVES.replace("melting_point = 0.1\n", LATENT)], ids=["hot-floor", "latent"])
def test_thermal_steps_are_bit_identical_on_one_and_two_threads(tmp_path, text):
    one, two = run_threads(tmp_path, 1, text), run_threads(tmp_path, 2, text)
    for name in PARTICLE_ARRAYS:
        np.testing.assert_array_equal(one[name], two[name], err_msg=name)
