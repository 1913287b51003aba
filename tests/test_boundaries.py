"""Wall conditions on a stiff liquid block sliding along the floor at 1 m/s."""
import numpy as np
import pytest

from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation

G = 9.81


def sliding_velocity(floor: dict) -> np.ndarray:
    """Mean x-velocity of the block at the end of 8 frames of 0.05 s."""
    d = {"domain": {"size": [1.0, 0.25, 0.25], "cells": 32}, "time": {"end": 0.5, "fps": 20},
         "materials": [{"name": "w", "model": "newtonian", "mu": 200.0, "density": 1000.0, "sound_speed": 20.0}],
         "bodies": [{"shape": "box", "material": "w", "center": [0.3, 0.05, 0.125], "size": [0.2, 0.1, 0.125],
                     "velocity": [1.0, 0.0, 0.0]}],
         "boundaries": {"y_min": floor}, "output": {"preview": False}}
    sim = Simulation.from_scene(scene_from_dict(d))
    mass = sim.particles["mass"].sum()
    velocity = []
    for _ in range(8):
        sim.advance_frame()
        velocity.append(sim.diagnostics()["px"] / mass)
    return np.array(velocity)


@pytest.mark.parametrize("floor", [{"type": "slip"}, {"type": "separate", "friction": 0.0}])
def test_frictionless_floor_keeps_horizontal_momentum(floor):
    np.testing.assert_allclose(sliding_velocity(floor), 1.0, rtol=1e-9)


def test_sticky_floor_stops_the_block():
    assert sliding_velocity({"type": "sticky"})[-1] < 0.02


def test_coulomb_friction_decelerates_at_mu_g():
    mu = 0.3
    v = sliding_velocity({"type": "separate", "friction": mu})
    deceleration = (v[0] - v[3]) / (3 * 0.05)  # while sliding (it stops at about 0.35 s)
    assert deceleration == pytest.approx(mu * G, rel=0.05)
    assert v[-1] < 0.05
