"""Convective walls (-k dT/dn = h (T - T_ambient) through the heat grid's Robin faces): a hot block on
a convective floor loses heat at h A (T - T_ambient), and, at a small Biot number, cools like a lumped
capacitance; input errors name the field."""
import textwrap

import numpy as np
import pytest

from rheompm.errors import InputError
from rheompm.scene import load_scene
from rheompm.simulation import Simulation

# A block 0.2 x 0.1 x 0.2 at rest on the floor (no gravity), rho c = 1, k = 1: contact area A = 0.04,
# volume V = 0.004; h = 0.1 gives a Biot number h (V / A) / k = 0.001.
BLOCK = """
gravity = [0.0, 0.0, 0.0]

[domain]
size = [0.4, 0.4, 0.4]
cells = 16

[time]
end = 0.2
fps = 200

[thermal]
ambient_temperature = 0.25

[[materials]]
name = "m"
model = "newtonian"
mu = 0.001
density = 1.0
sound_speed = 2.0
conductivity = 1.0
heat_capacity = 1.0

[[bodies]]
shape = "box"
material = "m"
center = [0.2, 0.05, 0.2]
size = [0.2, 0.1, 0.2]
temperature = 1.0

[boundaries]
y_min = { h = 0.1, T_ambient = 0.0 }

[output]
attributes = ["x"]
preview = false
"""
H, AREA, VOLUME = 0.1, 0.04, 0.004


def load(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text))
    return load_scene(path)


def test_hot_block_cools_through_a_convective_floor(tmp_path):
    sim = Simulation.from_scene(load(tmp_path, BLOCK))
    heat0 = sim.total_heat()
    sim.advance_frame()
    # Over the first 5 ms the loss rate is h A (T0 - T_ambient) (the wall's own T_ambient = 0, not the
    # [thermal] default 0.25), less the cooling of the contact layer meanwhile: h dt / (rho c
    # sqrt(pi D t)) ~ 0.4 % (measured 0.44 % low). A wrong contact area is off by (7/8)^2 or
    # (11/8)^2 at least (one node row).
    rate = (heat0 - sim.total_heat()) / sim.time
    assert rate == pytest.approx(H * AREA * 1.0, rel=0.01)
    while sim.time < 0.2 - 1e-9:
        sim.advance_frame()
    # Lumped capacitance (Biot 0.001: T stays uniform to 0.5 %): H = H0 exp(-h A t / (rho c V)).
    # Measured 0.04 % above it.
    assert sim.total_heat() / heat0 == pytest.approx(np.exp(-H * AREA * sim.time / VOLUME), rel=0.003)
    assert np.ptp(sim.particles["T"]) < 0.01


def test_convective_wall_defaults_to_the_ambient_temperature(tmp_path):
    # T_ambient omitted: [thermal] ambient_temperature = 0.25, so the start rate is h A (1 - 0.25).
    sim = Simulation.from_scene(load(tmp_path, BLOCK.replace(", T_ambient = 0.0", "")))
    heat0 = sim.total_heat()
    sim.advance_frame()
    assert (heat0 - sim.total_heat()) / sim.time == pytest.approx(H * AREA * 0.75, rel=0.01)


@pytest.mark.parametrize("edit, expected", [
    (lambda s: s.replace("h = 0.1, T_ambient = 0.0", "h = 0.1, temperature = 1.0"),
     "boundaries.y_min.h: a wall with a fixed temperature"),
    (lambda s: s.replace("h = 0.1, T_ambient = 0.0", "T_ambient = 0.0"), "boundaries.y_min.T_ambient: given without h"),
    (lambda s: s.replace("h = 0.1", "h = -1.0"), "h"),
    (lambda s: s.replace("[thermal]\nambient_temperature = 0.25\n", "").replace("conductivity = 1.0\n", "")
     .replace("heat_capacity = 1.0\n", "").replace("temperature = 1.0\n", ""), "boundaries.y_min.h"),
], ids=["h-and-temperature", "ambient-without-h", "negative-h", "not-thermal"])
def test_bad_convective_wall_names_the_field(tmp_path, edit, expected):
    with pytest.raises(InputError, match=expected.replace("[", r"\[").replace("]", r"\]")):
        load(tmp_path, edit(textwrap.dedent(BLOCK)))
