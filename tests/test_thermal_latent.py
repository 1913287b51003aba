"""Latent heat (issue #5 item 4): apparent heat capacity on the grid, specific enthalpy carried by the
particles. Enthalpy sum m (c T + L phi(T)) conserved in an insulated box where material melts and
freezes, the one-phase Stefan (Neumann) melt front, input errors."""
import textwrap

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import erf

from rheompm.errors import InputError
from rheompm.scene import load_scene
from rheompm.simulation import Simulation

from test_thermal import CUBE, HALVES

LATENT = "melting_point = 0.1\nlatent_heat = 0.3\nmelting_range = 0.05\n"


def simulation(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text))
    return Simulation.from_scene(load_scene(path))


def melt_fraction(T, T_m, w):
    """phi(T): the integral of the hat of width w about T_m (independent of the C++ formula)."""
    s = np.clip((T - T_m) / w + 0.5, 0.0, 1.0)
    return np.where(s <= 0.5, 2 * s**2, 1 - 2 * (1 - s) ** 2)


def test_enthalpy_is_conserved_in_an_insulated_box_while_material_melts(tmp_path):
    # Hot (liquid) and cold (solid) halves, L = 0.3 = 30 % of c times the temperature gap, insulated
    # walls: the grid conserves sum rho_c T to round-off and the particles take exactly the nodes' heat
    # as specific enthalpy, so sum m H(T) may change by round-off only (measured 3e-15 after 0.15 s).
    # With T' P2G'd like T instead of as the heat power m c_eff T', sum rho_c T' != 0 and the GS4
    # update lost 3e-3 of it over 0.2 s (measured).
    sim = simulation(tmp_path, HALVES.replace("melting_point = 0.1\n", LATENT))
    p = sim.particles
    H = lambda: float(np.sum(p["mass"] * (p["T"] + 0.3 * melt_fraction(p["T"], 0.1, 0.05))))  # noqa: E731
    H0, sensible0 = H(), float(np.sum(p["mass"] * p["T"]))
    assert sim.total_heat() == pytest.approx(H0, rel=1e-14)
    for _ in range(3):
        sim.advance_frame()
    assert abs(H() - H0) <= 1e-12 * H0
    assert sim.total_heat() == pytest.approx(H(), rel=1e-14)
    # Not trivially: the sensible heat alone changed by 1.9 % (latent heat went into the cold half's
    # melting layer), and that layer is in the melting range (a quarter of the particles).
    assert abs(float(np.sum(p["mass"] * p["T"])) - sensible0) > 0.01 * sensible0
    mushy = (p["T"] > 0.075) & (p["T"] < 0.125)
    assert mushy.mean() > 0.1


# A slab filling the domain, at rest (no gravity), solid at the bottom of the melting range, the
# x_min wall's nodes held at T = 1: the one-phase Stefan problem with D = 1, St = c (1 - T_m) / L.
STEFAN = """
gravity = [0.0, 0.0, 0.0]

[domain]
size = [1.0, 0.125, 0.125]
cells = 32

[time]
end = 0.3
fps = 40

[thermal]

[[materials]]
name = "slab"
model = "newtonian"
mu = 0.001
density = 1.0
sound_speed = 2.0
conductivity = 1.0
heat_capacity = 1.0
melting_point = 0.0
solid_shear_modulus = 1.0
latent_heat = {L}
melting_range = 0.05

[[bodies]]
shape = "box"
material = "slab"
center = [0.5, 0.0625, 0.0625]
size = [1.0, 0.125, 0.125]
temperature = -0.025

[boundaries]
x_min = {{ type = "slip", temperature = 1.0 }}

[output]
attributes = ["x"]
preview = false
"""


@pytest.mark.parametrize("stefan", [1.0, 0.25])
def test_melt_front_follows_the_neumann_solution(tmp_path, stefan):
    # Neumann: s(t) = 2 lambda sqrt(D t), lambda exp(lambda^2) erf(lambda) = St / sqrt(pi)
    # (lambda = 0.620 for St = 1, 0.340 for St = 0.25). The front is the melted volume per unit
    # cross-section, sum m phi / (rho A). Fitting s = A sqrt(t) + s0 over t = 0.025 ... 0.3 s
    # (s0 absorbs the O(dx) offset of the wall's Dirichlet nodes): A / (2 lambda) measured 0.998
    # and 0.994; s(0.3) / (2 lambda sqrt(0.3)) 0.983 and 0.972 (64 cells: 0.988 for St = 0.25).
    # Without latent heat the T_m isotherm would be at 3.18 sqrt(D t) (the slab starts at T_m - 0.025);
    # a 10 % error in L moves lambda by 4 %.
    L = 1.0 / stefan
    sim = simulation(tmp_path, STEFAN.format(L=L))
    p = sim.particles
    t, s = [], []
    for _ in range(12):
        sim.advance_frame()
        t.append(sim.time)
        s.append(float(np.sum(p["mass"] * melt_fraction(p["T"], 0.0, 0.05))) / 0.125**2)
    lam = brentq(lambda x: x * np.exp(x * x) * erf(x) - stefan / np.sqrt(np.pi), 1e-6, 5.0)
    slope, _ = np.polyfit(np.sqrt(t), s, 1)
    assert slope / (2 * lam) == pytest.approx(1.0, abs=0.02)
    assert s[-1] / (2 * lam * np.sqrt(t[-1])) == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("edit, expected", [
    (lambda s: s.replace("melting_point = 0.1\n", "melting_point = 0.1\nlatent_heat = -1.0\n"
                         "melting_range = 0.05\n"), "latent_heat"),
    (lambda s: s.replace("melting_point = 0.1\n", "latent_heat = 1.0\nmelting_range = 0.05\n").replace(
        "solid_shear_modulus = 1000.0\n", ""), "latent_heat: needs a melting_point"),
    (lambda s: s.replace("melting_point = 0.1\n", "melting_point = 0.1\nlatent_heat = 1.0\n"),
     "melting_range: required when latent_heat > 0"),
    (lambda s: s.replace("melting_point = 0.1\n", "melting_point = 0.1\nmelting_range = 0.05\n"),
     "melting_range: given without latent_heat"),
    (lambda s: s.replace("melting_point = 0.1\n", LATENT.replace("0.05", "0.0")), "melting_range"),
], ids=["negative-L", "L-without-Tm", "L-without-range", "range-without-L", "zero-range"])
def test_bad_latent_heat_input_names_the_field(tmp_path, edit, expected):
    path = tmp_path / "scene.toml"
    path.write_text(edit(textwrap.dedent(CUBE)))
    with pytest.raises(InputError, match=expected):
        load_scene(path)
