"""Memory (issue 14, goal 4): arrays a scene does not use are not allocated, and a large domain's grid
costs memory only where the particles and walls are (docs/performance.md, "Memory per particle")."""
import numpy as np

from rheompm.io.checkpoint import load_checkpoint, save_checkpoint
from rheompm.scene import scene_from_dict
from rheompm.scene.to_model import model_from_scene
from rheompm.simulation import NORM_CHUNK, PARTICLE_ARRAYS, Simulation, max_row_norm


def newtonian_cube(size=0.4, cells=12, transfer="pic-flip") -> dict:
    return dict(domain=dict(size=[size, size, size], cells=cells), time=dict(end=0.2, fps=20),
                solver=dict(transfer=transfer),
                materials=[dict(name="oil", model="newtonian", mu=1.0, density=100.0, sound_speed=10.0)],
                bodies=[dict(shape="box", material="oil", center=[0.2, 0.1, 0.2], size=[0.1, 0.1, 0.1])],
                boundaries=dict(y_min=dict(type="sticky")), output=dict(preview=False))


def test_unused_arrays_read_as_zeros_and_checkpoint_round_trip(tmp_path):
    sim = Simulation.from_scene(scene_from_dict(newtonian_cube()))
    absent = {"F", "C", "sigma_nl", "sigma_nl_rate", "T", "T_rate", "q_nl", "q_nl_rate"}
    assert set(PARTICLE_ARRAYS) - set(sim.carried_arrays) == absent
    for _ in range(3):
        sim.step(sim.stable_dt())
    p = sim.particles
    n = sim.num_particles
    assert p["C"].shape == (n, 9) and p["sigma_nl"].shape == (n, 6) and p["T"].shape == (n,)
    for name in absent:
        assert not p[name].any() and not p[name].flags.writeable, name
    assert np.abs(p["sigma_l"]).max() > 0  # the carried outputs do change
    saved = save_checkpoint(sim, tmp_path / "ck")
    with np.load(saved) as data:
        assert set(PARTICLE_ARRAYS) <= set(data.files) and not data["sigma_nl"].any()
    other = Simulation.from_scene(scene_from_dict(newtonian_cube()))
    load_checkpoint(other, saved)
    for name in PARTICLE_ARRAYS:
        np.testing.assert_array_equal(other.particles[name], p[name], err_msg=name)
    # Continues as the original does, bit for bit.
    for s in (sim, other):
        s.step(1e-3)
    np.testing.assert_array_equal(other.particles["x"], sim.particles["x"])


def resident_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def test_large_empty_domain_costs_memory_only_where_the_material_is():
    # 253^3 = 16 M nodes around a 12-cell box of liquid: a dense grid would hold 128 bytes per node for the
    # nodes and 3 for the wall flags (2 GB; the flags alone 49 MB); the blocks the particles and the walls
    # reach are a few percent of it. Measured 1.5 bytes per node, particles included (15,625 of them, about
    # 9 MB). Current RSS (not the peak, which an earlier test in this process may have set); the model is
    # built first, since building it imports libraries.
    model = model_from_scene(scene_from_dict(newtonian_cube(size=2.0, cells=248, transfer="apic")))
    before = resident_bytes()
    sim = Simulation.from_model(model)
    sim.step(sim.stable_dt())
    grown = resident_bytes() - before
    nodes = int(np.prod(sim.solver.nodes))
    assert nodes > 15_000_000
    assert 10_000 < sim.num_particles < 20_000
    assert grown < 2.5 * nodes, f"{grown / nodes:.2f} bytes per node"


def test_the_chunked_max_speed_has_the_bits_of_the_whole_array_norm():
    # The step rule reads the fastest particle from it: chunking must not change a bit (a different sum
    # order would change dt, and with it every later state).
    rng = np.random.default_rng(3)
    v = rng.standard_normal((2 * NORM_CHUNK + 17, 3)) * np.array([1.0, 1e-3, 1e3])
    v[NORM_CHUNK + 5] = [1e3, 2e3, -3e3]  # the maximum in the second chunk
    assert max_row_norm(v) == float(np.max(np.linalg.norm(v, axis=1)))
    assert max_row_norm(v[:0]) == 0.0
