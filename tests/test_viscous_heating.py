"""Viscous heating ([thermal] viscous_heating): in an insulated box with slip walls the heat the liquid
gains is the mechanical energy its viscosity dissipates."""
import textwrap

import numpy as np
import pytest

from rheompm.scene import load_scene
from rheompm.simulation import Simulation

# A Taylor-Green cell filling a slip-walled box (the flow is tangential at every wall), nu = 0.01,
# Mach 0.2, k = 0 (the heat stays where it is made), FLIP = 1 (PIC would dissipate by itself).
BOX = """
gravity = [0.0, 0.0, 0.0]

[domain]
size = [0.2, 0.2, 0.2]
cells = {cells}

[time]
end = 0.05
fps = 20

[solver]
transfer = "pic-flip"  # pure FLIP: no transfer dissipation (APIC filters the non-affine velocity: heat / loss 0.80)
flip = 1.0

[thermal]
viscous_heating = {heating}

[[materials]]
name = "m"
model = "newtonian"
mu = 0.01
density = 1.0
sound_speed = 5.0
conductivity = 0.0
heat_capacity = 1.0

[[bodies]]
shape = "box"
material = "m"
center = [0.1, 0.1, 0.1]
size = [0.2, 0.2, 0.2]
temperature = 0.0

[boundaries]
x_min = {{ type = "slip" }}
x_max = {{ type = "slip" }}
y_min = {{ type = "slip" }}
y_max = {{ type = "slip" }}
z_min = {{ type = "slip" }}
z_max = {{ type = "slip" }}

[output]
attributes = ["x"]
preview = false
"""


def heat_and_energy_lost(tmp_path, cells, heating="true"):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(BOX.format(cells=cells, heating=heating)))
    sim = Simulation.from_scene(load_scene(path))
    p = sim.particles
    x, y = np.pi * p["x"][:, 0] / 0.2, np.pi * p["x"][:, 1] / 0.2
    p["v"][:, 0], p["v"][:, 1] = np.sin(x) * np.cos(y), -np.cos(x) * np.sin(y)
    sim.initialize_rates()

    def kinetic():
        return 0.5 * float(np.sum(p["mass"] * np.sum(p["v"] ** 2, axis=1)))
    e0, h0 = kinetic(), sim.total_heat()
    sim.advance_frame()
    return sim.total_heat() - h0, e0 - kinetic(), kinetic() / e0


def test_viscous_heat_equals_the_dissipated_energy(tmp_path):
    # The part of the energy loss the heat misses is the MPM's own numerical dissipation (grid
    # transfers; the stress sees the B-spline-smoothed velocity gradient), which shrinks with dx:
    # measured heat / loss = 0.87 at 12 cells, 0.91 at 16, 0.95 at 24. Upper bound: the computed viscous power
    # cannot exceed the energy actually lost.
    heat, lost, _ = heat_and_energy_lost(tmp_path, 16)
    assert 0.88 < heat / lost <= 1.0, heat / lost
    coarse_heat, coarse_lost, _ = heat_and_energy_lost(tmp_path, 12)
    assert 1 - heat / lost < 0.85 * (1 - coarse_heat / coarse_lost), (coarse_heat / coarse_lost, heat / lost)


@pytest.mark.long
def test_taylor_green_decays_at_the_viscous_rate(tmp_path):
    # KE ~ exp(-4 nu (pi/L)^2 t) = 0.610 at t = 0.05, approached from above as dx shrinks. Measured with every
    # wall acting at the box's edges (issue 11): 0.632 at 16 cells, 0.624 at 24 (heat / loss 0.928, 0.958). With
    # only the first wall acting at an edge it was 0.622 / 0.617, closer because the lost edge constraint
    # dissipated spuriously (heat / loss 0.910 / 0.945); so the decay is checked at 24 cells (about a minute).
    _, _, kept = heat_and_energy_lost(tmp_path, 24)
    assert kept == pytest.approx(np.exp(-4 * 0.01 * (np.pi / 0.2) ** 2 * 0.05), rel=0.03)


def test_no_viscous_heat_unless_asked(tmp_path):
    heat, lost, _ = heat_and_energy_lost(tmp_path, 12, heating="false")
    assert lost > 0 and abs(heat) < 1e-15
