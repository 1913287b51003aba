"""Coulomb friction of a separate floor with the semi-implicit schemes (issue 10): a liquid slab sliding on the
floor loses horizontal momentum at friction times the floor's normal impulse, dP_x = -mu J_n (each floor node's
tangential velocity drops by mu times the normal velocity the contact takes out, summed over the nodes'
masses, while every node slides). The solve prescribes the normal velocity of the contacts it holds, so
apply_boundaries found nothing to take out and the schemes had no friction at all (dP_x = 0; the melting bunny's
melt ran about twice as fast as explicitly); the friction now comes from the contacts' reactions
(docs/derivations.md, "Friction of the contacts the solve prescribes")."""
import numpy as np
import pytest

from rheompm.scene import load_scene
from rheompm.simulation import Simulation, set_threads

# A 15 x 5 x 10 cm slab of a viscous liquid resting on the floor, sliding at 0.5 m/s: the floor's friction
# budget per step (mu g dt <= 0.07 m/s at the implicit step of 25 ms) never stops a node, so the law is exact.
SLAB = """
[domain]
size = [0.4, 0.2, 0.2]
cells = 16

[time]
end = 0.1
fps = 10

[solver]
scheme = "{scheme}"

[[materials]]
name = "syrup"
model = "newtonian"
mu = 50.0
density = 1000.0
sound_speed = 20.0

[[bodies]]
shape = "box"
material = "syrup"
center = [0.12, {height}, 0.1]
size = [0.15, 0.05, 0.1]
velocity = [0.5, 0.0, 0.0]

{floor}

[output]
preview = false
"""
# The floor: the domain's y_min wall, or a box collider's top face 5 cm up.
FLOORS = {
    "wall": (0.025, """[boundaries]
y_min = {{ type = "separate", friction = {friction} }}"""),
    "collider": (0.075, """[[colliders]]
shape = "box"
size = [0.4, 0.1, 0.2]
center = [0.2, 0.0, 0.1]
type = "separate"
friction = {friction}"""),
}


def _momentum_change(tmp_path, scheme, friction, floor):
    set_threads(1)
    path = tmp_path / "slab.toml"
    height, text = FLOORS[floor]
    path.write_text(SLAB.format(scheme=scheme, height=height, floor=text.format(friction=friction)))
    sim = Simulation.from_scene(load_scene(path))
    m = sim.particles["mass"]
    p0 = m @ sim.particles["v"]
    t = sim.advance_frame().t
    dp = m @ sim.particles["v"] - p0
    normal_impulse = dp[1] + m.sum() * 9.81 * t  # the floor's: gravity's impulse plus the vertical momentum gained
    return dp[0], normal_impulse, m.sum() * 9.81 * t


@pytest.mark.parametrize("scheme,floor,share", [("explicit-gs4", "wall", 1), ("semi-implicit-gs4", "wall", 1),
                                                ("semi-implicit-be", "wall", 1), ("semi-implicit-gs4", "collider", 1),
                                                ("partitioned-gs4", "wall", 0.83), ("partitioned-gs4", "collider", 0.83)])
def test_a_sliding_slab_loses_momentum_at_friction_times_the_floors_normal_impulse(tmp_path, scheme, floor, share):
    """Measured dP_x / (-mu J_n) at t = 0.1 s: explicit 0.996, semi-implicit GS4 0.976 (on the collider too), BE
    0.967, partitioned GS4 0.833 (before: 0 for every implicit scheme). J_n is 0.95-0.97 of M g t (the slab's
    settling). The partitioned share is its viscous solve's part of the floor's reaction: the pressure solve's
    part gives no friction (docs/derivations.md, "Friction of the contacts the solve prescribes")."""
    friction = 0.3
    dpx, impulse, weight = _momentum_change(tmp_path, scheme, friction, floor)
    assert 0.9 * weight < impulse < 1.1 * weight
    assert dpx / (-friction * impulse) == pytest.approx(share, abs=0.05)
    dpx_free, _, _ = _momentum_change(tmp_path, scheme, 0.0, floor)  # and without friction none is lost
    assert abs(dpx_free) < 1e-3 * friction * weight
