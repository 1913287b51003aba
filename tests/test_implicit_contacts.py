"""A solid resting on a separate floor with a semi-implicit scheme (issue 10): the solve holds the contacts
its new velocity would enter (implicit_hold_contacts), so det F of the particles on the floor stays with
the density the solve integrated; deciding the contact on the sign of the prediction v~ alone let them lose
det F step by step (the bunny melting scenes: min J 0.15 in 0.3 s; docs/derivations.md, "Separate contacts
in the implicit solve")."""
import pytest

from rheompm.scene import load_scene
from rheompm.simulation import Simulation, set_threads

pytestmark = pytest.mark.filterwarnings("ignore:.*melting_point.*:UserWarning")  # cold: stays solid

# A neo-Hookean block (sag rho g L / G = 7 %) dropped 1 cm onto a separate floor, cold: it stays solid.
BLOCK = """
[domain]
size = [0.3, 0.3, 0.3]
cells = 16

[time]
end = 0.2
fps = 20

[solver]
scheme = "{scheme}"

[thermal]

[[materials]]
name = "chocolate"
model = "newtonian"
mu = 1.0
density = 1300.0
sound_speed = 30.0
conductivity = 0.0
heat_capacity = 1.0
melting_point = 0.5
solid_shear_modulus = 26000.0

[[bodies]]
shape = "box"
material = "chocolate"
center = [0.15, 0.085, 0.15]
size = [0.15, 0.15, 0.15]
temperature = 0.0

[boundaries]
y_min = {{ type = "separate", temperature = 0.0 }}

[output]
preview = false
"""


@pytest.mark.parametrize("scheme,min_J", [("semi-implicit-gs4", 0.95), ("partitioned-gs4", 0.985)])
def test_a_solid_landing_on_a_separate_floor_keeps_det_F_with_the_implicit_step(tmp_path, scheme, min_J):
    """Semi-implicit: its volume strain is bounded by the landing's acoustic strain v / c0 = 0.44 / 30 = 1.5 %
    (the static rho g h / K is 0.2 %); before the contacts were held, min J was 0.91 after 0.05 s and 0.81 after
    0.1 s. Partitioned (incompressible, the same hold after its viscous solve): min J 0.993 / 0.996 after 0.05 /
    0.1 s, against 0.973 / 0.974 when its viscous solve decided the contacts on the prediction alone."""
    set_threads(1)
    path = tmp_path / "block.toml"
    path.write_text(BLOCK.format(scheme=scheme))
    sim = Simulation.from_scene(load_scene(path))
    for _ in range(2):
        sim.advance_frame()
    assert sim.particles["J"].min() > min_J
