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


def resting_column(end: float, c0: float = 20.0, cells: int = 10):
    """A water column 0.1 m wide and 0.2 m high filling the width of a closed box of slip walls, released
    at rest under gravity. Returns the ratios (top surface, mean height) end / start and the fraction of
    particles on a domain face."""
    W, Hc = 0.1, 0.2
    dx = W / cells
    slip = {"type": "slip"}
    d = {"domain": {"size": [W, 0.25, 2 * dx], "dx": dx}, "time": {"end": end, "fps": 10},
         "solver": {"transfer": "apic", "wall_ghosts": True},
         "materials": [{"name": "w", "model": "newtonian", "mu": 1e-3, "density": 1000.0, "sound_speed": c0}],
         "bodies": [{"shape": "box", "material": "w", "center": [W / 2, Hc / 2, dx], "size": [W, Hc, 2 * dx]}],
         "boundaries": {k: slip for k in ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")},
         "output": {"preview": False}}
    sim = Simulation.from_scene(scene_from_dict(d))
    top0, mean0 = np.percentile(sim.particles["x"][:, 1], 99.5), sim.particles["x"][:, 1].mean()
    for _ in range(sim.model.num_frames):
        sim.advance_frame()
    x = sim.particles["x"]
    lo, hi = np.zeros(3), np.array([W, 0.25, 2 * dx])
    on_face = np.any((np.abs(x - lo) < 1e-12) | (np.abs(x - hi) < 1e-12), axis=1)
    return np.percentile(x[:, 1], 99.5) / top0, x[:, 1].mean() / mean0, float(on_face.mean())


def test_resting_column_keeps_its_particles_off_the_walls():
    """Every wall meeting at an edge or corner node acts there (slip: the normal of each is removed), and
    (wall_ghosts, with APIC) the nodes beyond a wall mirror the velocity inside. With only the first wall acting the column sank
    into its walls (measured at 1 s: top -7.3 %, 13.4 % of the particles on a domain face)."""
    top, _, on_face = resting_column(0.3)
    assert on_face == 0.0
    assert abs(top - 1.0) < 0.005


@pytest.mark.long
def test_resting_column_keeps_its_height_for_a_second():
    # The column rings (it is released uncompressed and water barely damps sound): its surface rises and
    # falls by a few tenths of a percent (measured +0.57 % at 1 s), its mean height with its compression
    # (-0.6 % at 0.3 s); sinking into the walls lowered the surface by 7.3 %.
    top, _, on_face = resting_column(1.0)
    assert on_face == 0.0
    assert top > 0.995
