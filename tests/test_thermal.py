"""MPM heat transfer and phase change (issue #5, MPM side): melting from a hot pan, a solid that
bounces and keeps its shape, heat conserved by the transfers, resume bit-identical, input errors."""
import csv
import textwrap

import numpy as np
import pytest

from rheompm.cli import main
from rheompm.errors import InputError
from rheompm.scene import load_scene
from rheompm.simulation import Simulation

# A small solid cube (T_m = 0.1, neo-Hookean G) in nondimensional temperatures, as in the paper.
CUBE = """
[domain]
size = [0.4, 0.4, 0.4]
cells = 16

[time]
end = 0.2
fps = 20

[thermal]

[[materials]]
name = "wax"
model = "newtonian"
mu = 0.5
density = 4.0
sound_speed = 20.0
conductivity = 0.01
heat_capacity = 1.0
melting_point = 0.1
solid_shear_modulus = 1000.0

[[bodies]]
shape = "box"
material = "wax"
center = [0.2, 0.075, 0.2]
size = [0.15, 0.15, 0.15]
temperature = 0.0

[boundaries]
y_min = { type = "separate", friction = 0.3, temperature = 1.0 }

[output]
attributes = ["x", "v", "temperature", "phase"]
preview = false
checkpoint_every = 1
"""


def scene(tmp_path, text=CUBE, overrides=None):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text))
    return load_scene(path, overrides)


def test_cube_on_hot_plate_melts_from_the_bottom(tmp_path):
    sim = Simulation.from_scene(scene(tmp_path))
    fractions, heats = [], []
    for _ in range(4):
        sim.advance_frame()
        phase, y = sim.phase(), sim.particles["x"][:, 1]
        fractions.append(1.0 - phase.mean())
        heats.append(sim.total_heat())
        # The melt is below the solid: most of the bottom quarter is fluid, the top quarter solid.
        assert y[phase == 0].mean() < y[phase == 1].mean()
        assert (phase[y < 0.0375] == 0).mean() > 0.5 and (phase[y > 0.1125] == 1).mean() > 0.9
    assert np.all(np.diff(fractions) > 0) and 0.0 < fractions[0] and fractions[-1] < 1.0, fractions
    assert np.all(np.diff(heats) > 0), heats  # heat flows in from the pan only
    T = sim.particles["T"]
    assert T.min() >= -1e-9 and T.max() <= 1.0 + 1e-9  # maximum principle: between the cube and the pan


def test_solid_cube_bounces_and_keeps_its_shape(tmp_path):
    # Cold (solid throughout), insulated floor, dropped at 1 m/s from 5 cm.
    text = CUBE.replace('friction = 0.3, temperature = 1.0', 'friction = 0.0').replace(
        "center = [0.2, 0.075, 0.2]", "center = [0.2, 0.125, 0.2]\nvelocity = [0.0, -1.0, 0.0]")
    sim = Simulation.from_scene(scene(tmp_path, text, overrides={"time": {"end": 0.3, "fps": 100}}))
    x0 = sim.particles["x"].copy()
    extent0 = x0.max(axis=0) - x0.min(axis=0)
    vy, bottoms = [], []
    for _ in range(30):
        sim.advance_frame()
        p = sim.particles
        vy.append(float(np.average(p["v"][:, 1], weights=p["mass"])))
        bottoms.append(float(p["x"][:, 1].min()))
        assert sim.phase().all()  # stays solid
    assert min(vy) < -0.9 and max(vy[vy.index(min(vy)):]) > 0.3, vy  # falls, then moves up again
    x = sim.particles["x"]
    extent = x.max(axis=0) - x.min(axis=0)
    np.testing.assert_allclose(extent, extent0, rtol=0.05)  # a solid: no spreading
    assert max(bottoms[vy.index(max(vy)):]) > min(bottoms) + 0.002  # it leaves the floor


# The cube as two halves, cold and hot, on an insulated floor (no fixed-temperature wall).
HALVES = CUBE.replace(', temperature = 1.0', '').replace("""[[bodies]]
shape = "box"
material = "wax"
center = [0.2, 0.075, 0.2]
size = [0.15, 0.15, 0.15]
temperature = 0.0""", """[[bodies]]
shape = "box"
material = "wax"
center = [0.1625, 0.075, 0.2]
size = [0.075, 0.15, 0.15]
temperature = 0.0

[[bodies]]
shape = "box"
material = "wax"
center = [0.2375, 0.075, 0.2]
size = [0.075, 0.15, 0.15]
temperature = 1.0""")


def test_total_heat_is_conserved_with_insulated_walls(tmp_path):
    # Hot and cold halves, no fixed-temperature wall, insulated free surface: the transfers conserve
    # sum m c T exactly (m c weights) and the grid solve to round-off, so only round-off may change it.
    sim = Simulation.from_scene(scene(tmp_path, HALVES))
    heat0 = sim.total_heat()
    cold = sim.particles["T"] < 0.5
    sim.advance_frame()  # 0.05 s, 225 steps: the round-off bound holds step by step
    assert abs(sim.total_heat() - heat0) <= 1e-11 * heat0
    # Heat did flow between the halves: measured 0.31 (1D contact estimate sqrt(D t / pi) / L = 0.08;
    # the rest is the O(dx) interface layer of halves 3 cells wide).
    assert sim.particles["T"][cold].mean() > 0.1
    assert 0.1 < (1.0 - sim.phase().mean()) < 0.9  # the hot half is melt, the cold half solid


def test_resume_is_bit_identical_with_heat(tmp_path):
    # Three frames of 0.01 s (135 steps), split after the first: any state the checkpoint missed
    # (T_rate, the GS4 rates, the phase) changes the next step, and equality is bit for bit.
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(CUBE).replace("end = 0.2\nfps = 20", "end = 0.03\nfps = 100"))
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["run", str(path), "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(path), "--out", str(split), "--frames", "1", "--quiet"]) == 0
    assert main(["resume", str(split), "--quiet"]) == 0
    with np.load(straight / "checkpoints" / "checkpoint_00003.npz") as a, \
            np.load(split / "checkpoints" / "checkpoint_00003.npz") as b:
        assert "T" in a.files and "T_rate" in a.files
        for key in a.files:
            if key != "meta":
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)

    def rows(d):
        with open(d / "diagnostics.csv") as f:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]
    assert rows(straight) == rows(split)
    assert float(rows(straight)[-1]["fluid_fraction"]) > 0


def test_non_thermal_scene_has_no_heat_phase_cost(tmp_path):
    text = CUBE.replace("[thermal]\n", "")
    for field in ("conductivity = 0.01\n", "heat_capacity = 1.0\n", "melting_point = 0.1\n",
                  "solid_shear_modulus = 1000.0\n", "temperature = 0.0\n", ', temperature = 1.0'):
        text = text.replace(field, "")
    text = text.replace('attributes = ["x", "v", "temperature", "phase"]', 'attributes = ["x", "v"]')
    sim = Simulation.from_scene(scene(tmp_path, text))
    assert not sim.thermal
    sim.advance_frame()
    assert sim.solver.phase_seconds()["heat_solve"] == 0.0


@pytest.mark.parametrize("edit, expected", [
    (lambda s: s.replace("conductivity = 0.01", "conductivity = -0.01"), "conductivity"),
    (lambda s: s.replace("heat_capacity = 1.0", "heat_capacity = 0.0"), "heat_capacity"),
    (lambda s: s.replace("melting_point = 0.1\n", ""), "melting_point: required when solid_shear_modulus"),
    (lambda s: s.replace("solid_shear_modulus = 1000.0\n", ""), "solid_shear_modulus: required"),
    (lambda s: s.replace("heat_capacity = 1.0\n", ""), "heat_capacity: required in a thermal scene"),
    (lambda s: s.replace("temperature = 0.0\n", ""), "bodies[0].temperature: required"),
    (lambda s: s.replace("conductivity = 0.01", 'conductivity = 0.01\nviscosity_law = "table"'), "viscosity_table"),
    (lambda s: s.replace("conductivity = 0.01", 'conductivity = 0.01\nviscosity_law = "table"\n'
                         'viscosity_table = [[1.0, 2.0], [0.5, 1.0]]'), "must increase"),
    (lambda s: s.replace("[thermal]\n", "").replace("conductivity = 0.01\n", ""), "need heat transfer"),
], ids=["negative-k", "zero-c", "no-Tm", "no-G", "no-c", "no-body-T", "no-table", "table-order",
        "not-thermal"])
def test_bad_thermal_input_names_the_field(tmp_path, edit, expected):
    path = tmp_path / "scene.toml"
    path.write_text(edit(textwrap.dedent(CUBE)))
    with pytest.raises(InputError, match=expected.replace("[", r"\[").replace("]", r"\]")):
        load_scene(path)


def test_viscosity_laws_reach_the_stress(tmp_path):
    # A hot melt with a table law 0.5 -> 0.005 Pa s: the local stress follows mu(T).
    text = CUBE.replace("conductivity = 0.01", 'conductivity = 0.0\nviscosity_law = "table"\n'
                        "viscosity_table = [[0.0, 0.5], [1.0, 0.005]]").replace("temperature = 0.0\n",
                                                                                  "temperature = 1.0\n")
    sim = Simulation.from_scene(scene(tmp_path, text.replace(', temperature = 1.0', '')))
    ref = Simulation.from_scene(scene(tmp_path, text.replace(', temperature = 1.0', '').replace(
        "[[0.0, 0.5], [1.0, 0.005]]", "[[0.0, 0.5], [1.0, 0.5]]")))
    for s in (sim, ref):
        s.step(1e-4)
    norm = lambda s: np.abs(s.particles["sigma_l"]).max()  # noqa: E731
    assert norm(sim) == pytest.approx(0.01 * norm(ref), rel=1e-6)
