"""The stepper's frame landing and the Python API."""
import numpy as np
import pytest

from rheompm.scene import scene_from_dict
from rheompm.simulation import Simulation


def tiny_scene(max_dt, fps):
    return scene_from_dict({
        "domain": {"size": [0.2, 0.2, 0.2], "cells": 8},
        "time": {"end": 1.0, "fps": fps},
        "solver": {"cfl": 1.0, "max_dt": max_dt},
        "materials": [{"name": "w", "model": "newtonian", "mu": 0.1, "sound_speed": 0.2}],
        "bodies": [{"shape": "box", "material": "w", "center": [0.1, 0.1, 0.1], "size": [0.1, 0.1, 0.1]}],
        "gravity": [0.0, 0.0, 0.0],
        "output": {"preview": False},
    })


@pytest.mark.parametrize("n", [3, 7, 10, 49])
def test_frame_of_n_fixed_steps_takes_exactly_n_steps(n):
    sim = Simulation.from_scene(tiny_scene(0.1 / n, 10.0))
    for frame in range(1, 4):
        stats = sim.advance_frame()
        assert stats.substeps == n
        assert stats.dt_min == pytest.approx(0.1 / n, rel=1e-9)
        assert sim.time == pytest.approx(0.1 * frame, rel=1e-12)


def test_particle_views_are_live_numpy_arrays():
    sim = Simulation.from_scene(tiny_scene(0.01, 10.0))
    x = sim.particles["x"]
    assert x.shape == (sim.num_particles, 3)
    x[0, 0] += 0.001  # writes reach the solver
    assert sim.particles["x"][0, 0] == x[0, 0]
    with pytest.raises(KeyError):
        sim.particles["no_such_array"]


def test_results_do_not_depend_on_the_thread_count():
    """Colour-ordered scatter and the stable parallel sort: every sum happens in the same order."""
    from rheompm.simulation import set_threads

    scene = scene_from_dict({
        "domain": {"size": [0.4, 0.4, 0.4], "cells": 16},
        "time": {"end": 1.0, "fps": 20},
        "materials": [{"name": "w", "preset": "xpp", "sound_speed": 10.0}],
        "bodies": [{"shape": "sphere", "material": "w", "center": [0.2, 0.15, 0.2], "radius": 0.1,
                    "velocity": [0.3, -1.0, 0.1]}],
        "output": {"preview": False},
    })
    default = set_threads(None)
    runs = []
    try:
        for threads in (1, 2, 3):
            set_threads(threads)
            sim = Simulation.from_scene(scene)
            for _ in range(4):
                sim.advance_frame()
            order = sim.particles["id"].argsort()
            run = {k: v[order].copy() for k, v in sim.particles.items()}
            run["volume"] = np.array(sim.diagnostics()["volume"])
            runs.append(run)
    finally:
        set_threads(default)
    for other in runs[1:]:
        for key in runs[0]:
            assert (runs[0][key] == other[key]).all(), key


def test_views_stay_valid_across_the_periodic_reorder():
    sim = Simulation.from_scene(tiny_scene(0.01, 10.0))
    x = sim.particles["x"]
    for _ in range(40):  # the arrays are reordered every 16 steps
        sim.step(0.002)
    np.testing.assert_array_equal(x, sim.particles["x"])
    assert np.shares_memory(x, sim.particles["x"])


def test_body_geometry_counts_the_cells_holding_particles():
    """occupied_volume: a box of 4^3 whole cells fills 64 cells; moving one particle to an empty cell adds one."""
    sim = Simulation.from_scene(tiny_scene(0.01, 10.0))  # a 0.1 m box on the 0.025 m cells
    dx = sim.model.dx
    assert sim.body_geometry()["occupied_volume"] == pytest.approx(64 * dx**3)
    sim.particles["x"][0] = [0.01, 0.19, 0.01]
    assert sim.body_geometry()["occupied_volume"] == pytest.approx(65 * dx**3)
