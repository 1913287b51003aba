"""C-F heat transfer with q_NL carried by the particles (issue #5): the damped heat-wave mode of a
Cattaneo slab, the upper-convected transport of q_NL, heat conservation, resume and old checkpoints."""
import json
import textwrap

import numpy as np

from rheompm.io.checkpoint import load_checkpoint, save_checkpoint
from rheompm.cli import main
from rheompm.scene import load_scene
from rheompm.simulation import Simulation

from test_thermal import CUBE
from test_thermal import HALVES as FOURIER_HALVES

# A slab at rest (no gravity; the Tait pressure is zero at rho0), 1 x 1/8 x 1/8, D = k / (rho c) = 1.
SLAB = """
gravity = [0.0, 0.0, 0.0]

[domain]
size = [1.0, 0.125, 0.125]
cells = 32

[time]
end = 0.8
fps = 20

[thermal]

[[materials]]
name = "slab"
model = "newtonian"
mu = 0.001
density = 1.0
sound_speed = 2.0
conductivity = 1.0
heat_capacity = 1.0
F_T = {ft}
tau = {tau}

[[bodies]]
shape = "box"
material = "slab"
center = [0.5, 0.0625, 0.0625]
size = [1.0, 0.125, 0.125]
temperature = 0.0

[output]
attributes = ["x"]
preview = false
"""


def simulation(tmp_path, text, **fmt):
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(text.format(**fmt) if fmt else text))
    return Simulation.from_scene(load_scene(path))


def cosine_mode_history(sim, frames):
    """Amplitude of T = cos(pi x) (the slowest mode of the insulated slab) at t = 0 and each frame."""
    p = sim.particles
    mode = np.cos(np.pi * p["x"][:, 0])
    p["T"][:] = mode
    sim.initialize_rates()

    def amplitude():
        T, m = p["T"], p["mass"]
        return float(np.sum(m * (T - np.average(T, weights=m)) * mode) / np.sum(m * mode**2))
    t, a = [0.0], [amplitude()]
    for _ in range(frames):
        sim.advance_frame()
        t.append(sim.time)
        a.append(amplitude())
    return np.array(t), np.array(a)


def test_cattaneo_slab_follows_the_damped_heat_wave(tmp_path):
    # The slab is 4 cells thick, so most of its nodes are partly filled surface nodes: the faces'
    # fill fraction must make both the Fourier conduction and the q_NL flux per unit volume of
    # material (docs/derivations.md, "surface-node conduction"). Then the Fourier mode (F_T = 1)
    # decays at D pi^2 (without the fill: 3.02 D pi^2, measured) and the Cattaneo slab (F_T = 0)
    # follows tau s^2 + s + D pi^2 = 0: a wave decaying at 1/(2 tau) with
    # omega = sqrt(4 tau D pi^2 - 1) / (2 tau), from q_NL = 0, T' = 0. Without q_NL on the particles
    # (its history reset every step) the mode decays like Fourier's instead, without oscillating;
    # a 5% error in omega moves the curve by ~0.1.
    t, a = cosine_mode_history(simulation(tmp_path, SLAB.replace("fps = 20", "fps = 40"), ft=1.0, tau=0.0), 4)
    lam = -np.polyfit(t[1:], np.log(a[1:]), 1)[0]
    assert abs(lam / np.pi**2 - 1) < 0.03, lam / np.pi**2  # measured 0.996
    tau = 0.5
    t, a = cosine_mode_history(simulation(tmp_path, SLAB, ft=0.0, tau=tau), 16)
    gamma, omega = 1 / (2 * tau), np.sqrt(4 * tau * np.pi**2 - 1) / (2 * tau)
    expected = np.exp(-gamma * t) * (np.cos(omega * t) + gamma / omega * np.sin(omega * t))
    assert a.min() < -0.4  # it overshoots: a wave, not diffusion
    # Measured 0.0092 (of the initial amplitude 1): the O(h^2) of the grid and the GS4 time error.
    np.testing.assert_allclose(a, expected, atol=0.015)


ROTATING = """
gravity = [0.0, 0.0, 0.0]

[domain]
size = [0.4, 0.4, 0.4]
cells = 16

[time]
end = 0.3
fps = 10

[thermal]

[[materials]]
name = "m"
model = "newtonian"
mu = 0.001
density = 1.0
sound_speed = 5.0
conductivity = 0.0
heat_capacity = 1.0
F_T = 0.0
tau = 0.5

[[bodies]]
shape = "box"
material = "m"
center = [0.2, 0.2, 0.2]
size = [0.2, 0.2, 0.2]
temperature = 0.0

[output]
attributes = ["x"]
preview = false
"""


def test_q_nl_is_upper_convected_with_the_flow(tmp_path):
    # k = 0: tau (Dq/Dt - L q) + q = 0, whose solution is q = exp(-t/tau) F q_0 (q is carried like a
    # material line element). A spinning block (omega = 1) turns q_0 = e_x with it; interior particles
    # (away from the surface faces, which carry no q_NL) are compared with their F, fitted to their
    # neighbours' motion (a liquid's F is not carried: docs/outputs.md). At t = 0.3 (rotation 0.26 rad)
    # within 1%; dropping the L q term would be off by ~26%.
    sim = simulation(tmp_path, ROTATING)
    p = sim.particles
    r = p["x"] - 0.2
    p["v"][:, 0], p["v"][:, 1] = -r[:, 1], r[:, 0]
    p["q_nl"][:, 0] = 1.0
    sim.initialize_rates()
    x0 = sim.by_id("x")
    for _ in range(3):
        sim.advance_frame()
    x1, q = sim.by_id("x"), sim.by_id("q_nl")
    inner = np.flatnonzero(np.all(np.abs(x1 - 0.2) < 0.05, axis=1))
    expected = np.exp(-sim.time / 0.5) * np.array([local_F(x0, x1, i, 1.5 * sim.model.dx)[:, 0] for i in inner])
    angle = np.arctan2(expected[:, 1], expected[:, 0])
    assert angle.min() > 0.2, angle.min()
    np.testing.assert_allclose(q[inner], expected, atol=0.01 * np.exp(-sim.time / 0.5))


def local_F(x0, x1, i, radius):
    """The deformation gradient at particle i, fitted to its neighbours' motion (least squares of
    x1_j - x1_i = F (x0_j - x0_i) over the particles within radius of it at the start)."""
    d0 = x0 - x0[i]
    near = np.einsum("ij,ij->i", d0, d0) < radius**2
    return np.linalg.lstsq(d0[near], x1[near] - x1[i], rcond=None)[0].T


HALVES = FOURIER_HALVES.replace("conductivity = 0.01", "conductivity = 0.01\nF_T = 0.3\ntau = 0.05")


def test_heat_is_conserved_with_q_nl_on_the_particles(tmp_path):
    # q_NL only moves heat between nodes (the grid's flux form telescopes), so with insulated walls
    # sum m c T changes by round-off alone, while q_NL is carried and nonzero.
    sim = simulation(tmp_path, HALVES)
    heat0 = sim.total_heat()
    sim.advance_frame()  # 0.05 s, 225 steps
    assert abs(sim.total_heat() - heat0) <= 1e-11 * heat0
    assert sim.particles["q_nl"][:, 0].min() < -0.05  # the hot half is at +x: q_NL points to -x
    assert np.abs(sim.particles["q_nl_rate"]).max() > 0


def test_resume_is_bit_identical_with_q_nl(tmp_path):
    # Three frames of 0.01 s, split after the first (q_NL is nonzero from the first step on).
    path = tmp_path / "scene.toml"
    path.write_text(textwrap.dedent(HALVES).replace("end = 0.2\nfps = 20", "end = 0.03\nfps = 100"))
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["run", str(path), "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(path), "--out", str(split), "--frames", "1", "--quiet"]) == 0
    assert main(["resume", str(split), "--quiet"]) == 0
    with np.load(straight / "checkpoints" / "checkpoint_00003.npz") as a, \
            np.load(split / "checkpoints" / "checkpoint_00003.npz") as b:
        assert np.abs(a["q_nl"]).max() > 0
        for key in a.files:
            if key != "meta":
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_format_2_checkpoint_loads_with_zero_q_nl(tmp_path):
    # A scene whose q_NL has a history (tau > 0, F_T < 1): only then is it carried and loaded.
    carrying = CUBE.replace("conductivity = 0.01", "conductivity = 0.01\nF_T = 0.3\ntau = 0.05")
    sim = simulation(tmp_path, carrying)
    sim.advance_frame()
    saved = save_checkpoint(sim, tmp_path / "ck")
    with np.load(saved) as data:
        arrays = {k: data[k] for k in data.files if k not in ("q_nl", "q_nl_rate")}
    meta = json.loads(str(arrays.pop("meta")))
    meta["format"] = 2
    old = tmp_path / "old.npz"
    np.savez_compressed(old, meta=np.array(json.dumps(meta)), **arrays)
    other = simulation(tmp_path, carrying)
    other.particles["q_nl"][:] = 1.0
    load_checkpoint(other, old)
    np.testing.assert_array_equal(other.particles["T"], sim.particles["T"])
    assert not other.particles["q_nl"].any() and not other.particles["q_nl_rate"].any()
