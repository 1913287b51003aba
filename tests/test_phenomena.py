"""The phenomenon measurements (rheompm.studies.phenomena) on synthetic particle data with known answers."""
import numpy as np
import pytest

from rheompm.studies.phenomena import (coiling_frequency, coiling_scales, contact_oscillation, jet_radius,
                                       lowest_rope_segment, rebound, rope_scales, swell_ratio)

RNG = np.random.default_rng(7)


def disk(n, radius, y, centre=(0.0, 0.0)):
    """n points filling a disk of the radius at height y (uniform in area)."""
    r = radius * np.sqrt(RNG.random(n))
    phi = 2 * np.pi * RNG.random(n)
    return np.column_stack([centre[0] + r * np.cos(phi), np.full(n, y), centre[1] + r * np.sin(phi)])


def rope_frame(t, omega, coil_radius, axis=(0.01, -0.02), speed=2.0, sway=0.0, drift=0.0):
    """A rope falling at ``speed`` whose contact point circles the axis at ``omega`` (or, with sway > 0,
    swings back and forth along x without turning), landing on a resting pile; the centre of that motion
    moves along z at ``drift`` m/s."""
    if sway:
        cx, cz = axis[0] + sway * np.sin(omega * t), axis[1]
    else:
        cx, cz = axis[0] + coil_radius * np.cos(omega * t), axis[1] + coil_radius * np.sin(omega * t)
    cz += drift * t
    rope = np.vstack([disk(20, 0.004, y, (cx + 0.2 * (y - 0.05) * (axis[0] - cx), cz)) for y in
                      np.linspace(0.05, 0.5, 20)])
    pile = np.vstack([disk(200, 0.05, y) for y in np.linspace(0.0, 0.045, 5)])
    x = np.vstack([rope, pile])
    v = np.vstack([np.tile([0.0, -speed, 0.0], (len(rope), 1)), np.zeros((len(pile), 3))])
    return x, v


@pytest.mark.parametrize("omega", [12.0, -30.0])
def test_coiling_frequency_of_a_circling_rope(omega):
    times = np.arange(0, 1.5, 1 / 100)
    samples = [lowest_rope_segment(t, *rope_frame(t, omega, 0.01), axis_xz=(0.01, -0.02), falling_speed=1.0)
               for t in times]
    m = coiling_frequency(samples)
    assert m.frequency == pytest.approx(omega, rel=0.02)
    assert m.turns == pytest.approx(omega * times[-1] / (2 * np.pi), rel=0.03)
    assert m.offset == pytest.approx(0.01, rel=0.2)
    assert m.contact_speed == pytest.approx(2.0)
    assert m.coils(rope_radius=0.004)
    scales, fall = rope_scales(samples, 3.77e-4, 0.6, 0.06)
    assert fall == pytest.approx(0.6 - np.median([s.height for s in samples]))
    assert scales == coiling_scales(3.77e-4, 2.0, fall, 0.06)


def test_a_rope_folding_back_and_forth_does_not_coil():
    times = np.arange(0, 1.0, 1 / 100)
    samples = [lowest_rope_segment(t, *rope_frame(t, 20.0, 0.0, sway=0.01), axis_xz=(0.01, -0.02),
                                   falling_speed=1.0) for t in times]
    m = coiling_frequency(samples)
    assert abs(m.turns) < 1.0
    assert not m.coils(rope_radius=0.004)


@pytest.mark.parametrize("omega", [40.0, -90.0])
def test_contact_oscillation_of_a_coil_on_a_drifting_pile(omega):
    times = np.arange(0, 1.2, 1 / 300)
    samples = [lowest_rope_segment(t, *rope_frame(t, omega, 0.01, drift=0.03), axis_xz=(0.01, -0.02),
                                   falling_speed=1.0) for t in times]
    m = contact_oscillation(samples)
    assert m.frequency == pytest.approx(abs(omega), rel=0.05)
    assert m.polarization == pytest.approx(np.sign(omega), abs=0.1)
    assert m.amplitude == pytest.approx(0.01, rel=0.25)
    assert m.kind(rope_radius=0.004) == "coiling"


def test_contact_oscillation_of_a_fold_and_of_a_still_rope():
    times = np.arange(0, 1.2, 1 / 300)
    fold = [lowest_rope_segment(t, *rope_frame(t, 60.0, 0.0, sway=0.01), axis_xz=(0.01, -0.02),
                                falling_speed=1.0) for t in times]
    m = contact_oscillation(fold)
    assert m.frequency == pytest.approx(60.0, rel=0.05)
    assert abs(m.polarization) < 0.2
    assert m.kind(rope_radius=0.004) == "folding"
    still = [lowest_rope_segment(t, *rope_frame(t, 60.0, 0.0005), axis_xz=(0.01, -0.02), falling_speed=1.0)
             for t in times]
    assert contact_oscillation(still).kind(rope_radius=0.004) == "none"
    with pytest.raises(ValueError, match="at least 16 frames"):
        contact_oscillation(still[:5])


def test_no_falling_rope_means_no_sample():
    x, v = rope_frame(0.0, 10.0, 0.01)
    assert lowest_rope_segment(0.0, x, 0 * v, (0, 0), falling_speed=0.5) is None
    with pytest.raises(ValueError, match="at least 3 frames"):
        coiling_frequency([])


def test_coiling_scales_follow_their_exponents():
    base = coiling_scales(3.77e-4, 3.0, 0.5, 0.06)
    assert base.rope_radius == pytest.approx(np.sqrt(3.77e-4 / (np.pi * 3.0)))
    assert base.viscous == pytest.approx(3.0 / 0.5)
    # Omega_G ~ g^(1/4) nu^(-1/4); Omega_I ~ nu^(-1/3) and independent of g.
    assert coiling_scales(3.77e-4, 3.0, 0.5, 0.06, g=2 * 9.81).gravitational == pytest.approx(
        base.gravitational * 2 ** 0.25)
    assert coiling_scales(3.77e-4, 3.0, 0.5, 0.48).inertial == pytest.approx(base.inertial / 2)
    # Units: a 1 m rope moving at 1 m/s (Q = pi) with nu = 1 m^2/s, g = 1 m/s^2: (pi^3)^(1/4), (pi^4)^(1/3).
    unit = coiling_scales(np.pi, 1.0, 1.0, 1.0, g=1.0)
    assert (unit.gravitational, unit.inertial) == pytest.approx((np.pi ** 0.75, np.pi ** (4 / 3)))
    assert unit.coil_radius == pytest.approx(1.0)
    assert coiling_scales(3.77e-4, 3.0, 0.5, 16 * 0.06).coil_radius == pytest.approx(2 * base.coil_radius)


def test_die_swell_ratio_of_a_jet_wider_than_its_orifice():
    frames = []
    for _ in range(4):
        throat = np.vstack([disk(400, 0.02, y) for y in np.linspace(0.36, 0.38, 5)])
        jet = np.vstack([disk(400, 0.026, y, (0.003, 0.0)) for y in np.linspace(0.26, 0.34, 9)])
        frames.append(np.vstack([throat, jet]))
    s = swell_ratio(frames, orifice_y=0.37, slab=0.02, below=0.06)
    assert s["ratio"] == pytest.approx(1.3, rel=0.05)
    assert s["orifice_radius"] == pytest.approx(0.02, rel=0.05)
    assert jet_radius(frames[0], 0.0, 0.1) != jet_radius(frames[0], 0.0, 0.1)  # nan: nothing there
    with pytest.raises(ValueError, match="no frame"):
        swell_ratio([frames[0][:100]], orifice_y=0.0, slab=0.01, below=0.05)


def test_rebound_of_a_bouncing_and_of_a_settling_body():
    t = np.linspace(0, 1, 401)
    # Falls from 1.0 to 0.2 by t = 0.2, rebounds to 0.6 at t = 0.4, then settles to 0.1.
    bounce = np.where(t < 0.2, 1.0 - 20 * t ** 2, np.where(t < 0.6, 0.6 - 10 * (t - 0.4) ** 2,
                                                           0.2 - 0.1 * (1 - np.exp(-(t - 0.6) * 10))))
    r = rebound(t, bounce)
    assert (r["t_first"], r["t_low"], r["low"]) == pytest.approx((0.0, 0.2, 0.2), abs=0.005)
    assert (r["t_peak"], r["peak"], r["rise"]) == pytest.approx((0.4, 0.6, 0.4), abs=0.005)
    assert r["fraction"] == pytest.approx(0.5, abs=0.01)
    settle = 0.2 + 0.8 * np.exp(-5 * t)
    assert rebound(t, settle)["rise"] == 0.0


def test_paper_grid_gives_table3_particle_counts():
    from rheompm.runtime.memory import estimate_scene
    from rheompm.scene import load_scene
    from rheompm.scene.library import resolve_scene
    from rheompm.scene.loader import grid_override
    from rheompm.studies.paper_scale import TABLE3, paper_grid

    for name in ("ball_impact_1", "coiling_1"):
        target = TABLE3[name][1]
        cells = paper_grid(name, target)
        count = estimate_scene(load_scene(resolve_scene(name), grid_override(cells))).particles
        assert count == pytest.approx(target, rel=3.5 / cells)  # one cell more or less changes it by ~3/cells


@pytest.mark.parametrize("name", ["coiling_1", "buckling_1", "3d_printing"])
def test_stand_in_holds_what_the_emitters_pour(name):
    """The stand-in end state has as many particles as the full run would end with."""
    import tomllib

    from rheompm.runtime.memory import estimate_scene
    from rheompm.scene.library import resolve_scene
    from rheompm.scene.loader import scene_from_dict
    from rheompm.scene.to_model import model_from_scene
    from rheompm.simulation import Simulation
    from rheompm.studies.paper_scale import stand_in

    path = resolve_scene(name)
    data = tomllib.loads(path.read_text())
    scene = scene_from_dict(data, name, path.parent)
    standing = scene_from_dict(stand_in(data, scene), name, path.parent)
    sim = Simulation.from_model(model_from_scene(standing))
    assert sim.num_particles == pytest.approx(estimate_scene(scene).particles, rel=0.15)
    x = sim.particles["x"]
    lo, hi = np.array(scene.domain.origin), np.array(scene.domain.origin) + np.array(scene.domain.size)
    assert (x >= lo).all() and (x <= hi).all()
