"""mu(T) beyond the material's mu (issue 10): the implicit schemes take the viscosity law's value uncapped,
up to the law's own glassy bound; the explicit schemes cap it at the material's mu, which sets their step."""
import math
import textwrap
import warnings

import numpy as np
import pytest

from rheompm.errors import InputError
from rheompm.scene import load_scene
from rheompm.simulation import Simulation

# A melt resting on the floor, at one temperature (no conduction), with a Cross-WLF law that gives
# 1000 Pa s at and below T* = 0 and eta0(T) = 1000 exp(-10 T / (50 + T)) above; the material's mu is 1 Pa s.
# tau* is so large that the shear thinning is below 1e-7 at these rates.
WLF = dict(D1=1000.0, A1=10.0, A2=50.0, T_star=0.0, tau_star=1e12, one_minus_n=0.75)
MELT = """
[domain]
size = [0.4, 0.4, 0.4]
cells = 16

[time]
end = 0.2
fps = 20

[solver]
scheme = "{scheme}"

[thermal]

[[materials]]
name = "melt"
{viscosity}
density = 1000.0
sound_speed = 20.0
conductivity = 0.0
heat_capacity = 1.0
{law}

[[bodies]]
shape = "box"
material = "melt"
center = [0.2, 0.075, 0.2]
size = [0.15, 0.15, 0.15]
temperature = {T}
velocity = [0.5, -0.5, 0.0]

[output]
preview = false
"""
MODELS = {"newtonian": 'model = "newtonian"\nmu = {mu}',
          "xpp": 'model = "xpp"\nmu = {mu}\nfv = 0.3\nlambda_b = 0.05\nlambda_0s = 0.025\nalpha = 0.1\nq = 4.0'}


def eta0(T: float) -> float:
    dT = max(T - WLF["T_star"], 0.0)  # the documented glassy bound: eta0(T*) = D1 below T*
    return WLF["D1"] * math.exp(-WLF["A1"] * dT / (WLF["A2"] + dT))


def melt(tmp_path, scheme: str, model: str, mu: float, T: float, law: bool) -> Simulation:
    text = MELT.format(scheme=scheme, viscosity=MODELS[model].format(mu=mu), T=T,
                       law=('viscosity_law = "cross-wlf"\ncross_wlf = { '
                            + ", ".join(f"{k} = {v}" for k, v in WLF.items()) + " }") if law else "")
    path = tmp_path / f"{scheme}-{model}-{mu}-{T}-{law}.toml"
    path.write_text(textwrap.dedent(text))
    return Simulation.from_scene(load_scene(path))


def stresses_after(sim: Simulation, dt: float, steps: int = 3) -> dict:
    for _ in range(steps):
        sim.step(dt)
    return {k: sim.particles[k].copy() for k in ("sigma_l", "sigma_nl", "x")}


# Each scheme, model and temperature once (half of the full product: the default suite's time budget).
# T = 10: 189 Pa s above T*; T = -5: the glass bound D1 = 1000 Pa s below it.
@pytest.mark.parametrize("scheme, model, T", [
    ("semi-implicit-gs4", "newtonian", 10.0), ("semi-implicit-gs4", "xpp", -5.0),
    ("partitioned-gs4", "xpp", 10.0), ("partitioned-gs4", "newtonian", -5.0),
])
def test_implicit_melt_takes_the_law_viscosity_beyond_the_material_mu(tmp_path, scheme, model, T):
    # The law's melt (material mu = 1 Pa s) against a constant-viscosity melt of mu = eta0(T): with the
    # default G0 rule G0 = (1 - Fv) mu / lambda_b, the XPP's G0 and its stretch follow mu(T) as well.
    # With the cap of the explicit scheme the law's stresses were those of 1 Pa s, 189-1000x too small.
    dt = 2e-3  # 25x the explicit viscous limit rho dx^2 / (2 * 189 Pa s) of the 189 Pa s melt
    law = stresses_after(melt(tmp_path, scheme, model, 1.0, T, law=True), dt)
    ref = stresses_after(melt(tmp_path, scheme, model, eta0(T), T, law=False), dt)
    for key in ("sigma_l", "sigma_nl"):
        assert np.all(np.isfinite(law[key])), key
    scale = np.abs(ref["sigma_l"]).max()
    assert scale > 0
    assert np.abs(law["sigma_l"] - ref["sigma_l"]).max() <= 1e-5 * scale
    if model == "xpp":
        assert np.abs(ref["sigma_nl"]).max() > 0
        assert np.abs(law["sigma_nl"] - ref["sigma_nl"]).max() <= 1e-5 * np.abs(ref["sigma_nl"]).max()
    assert np.abs(law["x"] - ref["x"]).max() <= 1e-9


def test_explicit_scheme_caps_the_law_at_the_material_mu_and_steps_by_it(tmp_path):
    # Explicit GS4: mu(T) = 189 Pa s is capped at the material's mu = 2 Pa s, which the step rule uses:
    # the law's melt steps and stresses exactly as a constant 2 Pa s melt.
    with pytest.warns(UserWarning, match="caps it"):
        law = melt(tmp_path, "explicit-gs4", "newtonian", 2.0, 10.0, law=True)
    ref = melt(tmp_path, "explicit-gs4", "newtonian", 2.0, 10.0, law=False)
    assert law.stable_dt() == ref.stable_dt()
    dt = law.stable_dt()
    a, b = stresses_after(law, dt), stresses_after(ref, dt)
    assert np.abs(b["sigma_l"]).max() > 0
    assert np.array_equal(a["sigma_l"], b["sigma_l"]) and np.array_equal(a["x"], b["x"])
    assert not np.array_equal(a["sigma_l"], stresses_after(melt(tmp_path, "semi-implicit-gs4", "newtonian", 2.0, 10.0,
                                                                 law=True), dt)["sigma_l"])


def test_explicit_scheme_warns_where_the_law_rises_above_mu(tmp_path):
    with pytest.warns(UserWarning, match=rf"viscosity_law: mu\(T\) reaches {eta0(10.0):.4g} Pa s at T = 10\b.*caps it"):
        melt(tmp_path, "explicit-gs4", "newtonian", 2.0, 10.0, law=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no cap binds: mu = 1000 Pa s is the law's glass bound D1
        melt(tmp_path, "explicit-gs4", "newtonian", 1000.0, -5.0, law=True)
        melt(tmp_path, "semi-implicit-gs4", "newtonian", 2.0, 10.0, law=True)


def test_a_viscosity_law_without_a_viscosity_names_the_field(tmp_path):
    with pytest.raises(InputError, match=r"materials\[0\] \('melt'\)\.viscosity_law: 'cross-wlf' scales .* mu = 0"):
        melt(tmp_path, "semi-implicit-gs4", "newtonian", 0.0, 10.0, law=True)


def test_implicit_solve_holds_a_cold_melt_next_to_a_hot_one(tmp_path):
    # The paper's Cross-WLF constants: a box at T = 400 (eta0 = 110 Pa s, slumping in mu / (rho g H) ~ 0.08 s)
    # beside one at T = 150 (1.6e5 Pa s, ~100 s): a contrast of 1.5e3 in one implicit solve. The multigrid
    # PCG still converges in a few dozen iterations (docs/validation.md), and the cold box
    # stands while the hot one slumps.
    boxes = "\n".join(f"""
[[bodies]]
shape = "box"
material = "melt"
center = [{x}, 0.075, 0.16]
size = [0.15, 0.15, 0.15]
temperature = {T}
""" for x, T in ((0.165, 400.0), (0.315, 150.0)))
    text = textwrap.dedent(MELT).replace("size = [0.4, 0.4, 0.4]", "size = [0.48, 0.32, 0.32]").format(
        scheme="semi-implicit-gs4", viscosity=MODELS["newtonian"].format(mu=1.0), T=0.0, law='viscosity_law = "cross-wlf"')
    text = text[:text.index("[[bodies]]")] + boxes + "\n[output]\npreview = false\n"
    path = tmp_path / "contrast.toml"
    path.write_text(text)
    sim = Simulation.from_scene(load_scene(path))
    hot = sim.particles["x"][:, 0] < 0.24
    top0 = [sim.particles["x"][box, 1].max() for box in (hot, ~hot)]
    iterations = [sim.step(5e-3)["linear_iterations"] for _ in range(20)]
    drop_hot, drop_cold = (t0 - sim.particles["x"][box, 1].max() for t0, box in zip(top0, (hot, ~hot)))
    # Both passes when the solve re-solves with held floor contacts (implicit_hold_contacts): 42-48 measured
    # for one pass (uniform 110 Pa s: about 10), 107-178 for two.
    assert max(iterations) <= 200, iterations
    assert drop_hot > 0.01  # the hot box's top slumps by over a centimetre in 0.1 s
    assert drop_cold < 0.1 * drop_hot  # the cold one's settles by its Tait compression only
