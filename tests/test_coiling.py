"""The coiling_1 honey rope buckles where it lands, on the scale of Ribe's (2004) gravitational regime.

The first version of the scene (a 2 cm nozzle 0.5 m up, 4x the flow) never buckled at any grid up to 166
cells: its contact stayed within 2 mm of the axis (docs/validation.md, "Rope coiling"), which fails the
amplitude bound below. Run at 64 cells to t = 0.7 s (about 30 s of CPU)."""
import warnings

import pytest

from rheompm.physics.materials import viscosity
from rheompm.scene import load_scene
from rheompm.scene.library import resolve_scene
from rheompm.scene.loader import grid_override
from rheompm.simulation import Simulation
from rheompm.studies.phenomena import contact_oscillation, lowest_rope_segment, rope_scales

FALLING = 0.5  # m/s: the rope just above the pile (it lands at about 0.6 m/s)


@pytest.mark.long
def test_honey_rope_buckles_at_the_gravitational_frequency():
    scene = load_scene(resolve_scene("coiling_1"), {**grid_override(64), "time.fps": 300, "time.end": 0.7})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation.from_scene(scene)
    emitter = scene.emitters[0]
    axis = (emitter.path[0].position[0], emitter.path[0].position[2])
    samples = []
    while sim.frame < sim.model.num_frames:
        sim.advance_frame()
        if sim.time >= 0.35:  # the rope has landed (about 0.3 s)
            s = lowest_rope_segment(sim.time, sim.particles["x"], sim.particles["v"], axis, FALLING)
            if s is not None:
                samples.append(s)
    assert len(samples) >= 0.9 * 0.35 * 300
    wave = contact_oscillation(samples)
    material = scene.materials[0]
    nu = viscosity(**material.viscosity_fields()).mu / material.density
    scales, _ = rope_scales(samples, emitter.rate, emitter.path[0].position[1], nu)
    print(wave, scales)
    # It buckles: the contact swings sideways by more than the rope's radius (the old scene: it stayed within 0.2 a1 of the axis) ...
    assert wave.amplitude > scales.rope_radius, (wave.amplitude, scales.rope_radius)
    # ... at a frequency of the gravitational scale (g Q^3 / (nu a1^8))^(1/4), far from the viscous U1 / H
    # and the inertial scale (measured: 0.54 Omega_G at 64 cells, 0.78 at 100, 0.76 at 140).
    assert 0.3 * scales.gravitational < wave.frequency < 1.5 * scales.gravitational, (wave, scales)
    assert wave.frequency > 3 * scales.viscous and wave.frequency < scales.inertial
