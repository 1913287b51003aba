"""The unified viscosity model: parameters, presets, the G0 rule and the non-local stress rate."""
import math
import warnings

import numpy as np
import pytest

from rheompm.physics import materials
from rheompm._core import viscosity as core
from rheompm.errors import InputError

TABLE4_NAMES = (
    "cube-impact-1 cube-impact-2 cube-impact-3 cube-impact-4 ball-impact bunny-impact coiling-1 coiling-2 "
    "coiling-3 buckling-1 buckling-2 hourglass-1 hourglass-2 bunny-piling stamping-bunny bunny-melting-1 "
    "bunny-melting-2 3d-printing"
).split()


def quiet(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return materials.viscosity(*args, **kw)


@pytest.mark.parametrize("name", ["newtonian", "oldroyd-b", "ucm", "xpp", *TABLE4_NAMES])
def test_every_preset_resolves(name):
    v = quiet(name)
    assert v.model in materials.MODELS
    assert isinstance(v.to_params(), core.Params)
    if v.fv == 1:
        assert v.model == "newtonian" and v.lambda_b is None and v.g0 is None


def test_table4_rows_are_all_presets():
    assert set(TABLE4_NAMES) <= set(materials.PRESETS)
    assert set(materials.TABLE4_PRINTED_G0) == set(TABLE4_NAMES)


def test_g0_rule_against_table4():
    """(1 - Fv) mu / lambda_b reproduces Table 4's G0 within rounding, except two rows."""
    mismatched = set()
    for name, printed in materials.TABLE4_PRINTED_G0.items():
        v = quiet(name)
        if printed is None:
            assert not v.has_nonlocal_stress
            continue
        assert math.isclose(v.g0, materials.g0_rule(v.mu, v.fv, v.lambda_b))
        if not math.isclose(v.g0, printed, rel_tol=1e-3):
            mismatched.add(name)
    assert mismatched == {"bunny-impact", "3d-printing"}
    # Bunny impact: the printed G0 is 10x the rule; lambda_b = 0.06125 (lambda_0s / lambda_b = 0.9 as in
    # the other rows) would reproduce it.
    assert math.isclose(quiet("bunny-impact", lambda_b=0.06125).g0, 4950.0, rel_tol=1e-3)


def test_given_g0_that_disagrees_warns():
    with pytest.warns(UserWarning, match="g0"):
        materials.viscosity("oldroyd-b", g0=5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        materials.viscosity("oldroyd-b", g0=0.9)  # equals the rule


def test_large_alpha_is_accepted_with_a_warning():
    with pytest.warns(UserWarning, match="alpha = 100"):
        v = materials.viscosity("cube-impact-2")
    assert v.alpha == 100


@pytest.mark.parametrize(
    "preset, field, value",
    [
        ("newtonian", "mu", -1.0),
        ("oldroyd-b", "fv", 1.5),
        ("oldroyd-b", "fv", -0.1),
        ("oldroyd-b", "lambda_b", 0.0),
        ("xpp", "lambda_b", -1.0),
        ("xpp", "lambda_0s", 0.0),
        ("xpp", "q", 0.5),
        ("xpp", "alpha", -0.1),
        ("xpp", "mu", float("nan")),
        ("newtonian", "fv", 0.5),
        ("ucm", "fv", 0.2),
    ],
)
def test_bad_parameters_name_the_field(preset, field, value):
    with pytest.raises(InputError, match=field):
        materials.viscosity(preset, **{field: value})


def test_unknown_preset_and_field():
    with pytest.raises(InputError, match="unknown preset"):
        materials.viscosity("honey")
    with pytest.raises(InputError, match="viscosty"):
        materials.viscosity("xpp", viscosty=1.0)


def test_overrides_and_frozen():
    v = quiet("coiling-3", mu=100.0)
    assert v.mu == 100.0 and v.lambda_b == 12.25
    assert math.isclose(v.g0, 0.98 * 100.0 / 12.25)
    with pytest.raises(AttributeError):
        v.mu = 1.0


def _sym(s):
    xx, yy, zz, xy, xz, yz = s
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _xpp_rate(v, S, L):
    """Verbeeten's XPP written independently with numpy matrices."""
    D = 0.5 * (L + L.T)
    G, lb = v.g0, v.lambda_b
    f, alpha = 1.0, 0.0
    if v.model == "xpp":
        lam = math.sqrt(1 + np.trace(S) / (3 * G))
        ls = v.lambda_0s * math.exp(-(2 / v.q) * (lam - 1))
        alpha = v.alpha
        f = 2 * lb / ls * (1 - 1 / lam) + (1 - alpha * np.trace(S @ S) / (3 * G * G)) / lam**2
    relax = (alpha / G) * S @ S + f * S + G * (f - 1) * np.eye(3)
    return L @ S + S @ L.T + 2 * G * D - relax / lb


@pytest.mark.parametrize("preset", ["oldroyd-b", "ucm", "xpp", "buckling-2"])
def test_nonlocal_stress_rate_matches_formula(preset):
    rng = np.random.default_rng(1)
    v = quiet(preset)
    s = 0.3 * v.g0 * rng.standard_normal(6)
    L = rng.standard_normal((3, 3))
    got = _sym(core.nonlocal_stress_rate(v.to_params(), s, L.tolist()))
    want = _xpp_rate(v, _sym(s), L)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_newtonian_stress_is_local():
    rng = np.random.default_rng(2)
    v = materials.viscosity("newtonian", mu=3.0)
    L = rng.standard_normal((3, 3))
    assert np.all(np.array(core.nonlocal_stress_rate(v.to_params(), [1.0] * 6, L.tolist())) == 0)
    got = _sym(core.local_viscous_stress(v.to_params(), L.tolist()))
    assert np.allclose(got, 3.0 * (L + L.T))


def test_invalid_stretch_is_a_clear_error():
    v = quiet("xpp")
    s = [-2 * v.g0, -2 * v.g0, 0, 0, 0, 0]  # tr(s) = -4 G0 < -3 G0
    with pytest.raises(ValueError, match="Lambda"):
        core.nonlocal_stress_rate(v.to_params(), s, np.zeros((3, 3)).tolist())


def test_switching_a_newtonian_preset_to_a_polymer_model_makes_it_viscoelastic():
    from rheompm.physics.materials import viscosity

    v = viscosity("cube-impact-1", model="xpp")
    assert v.has_nonlocal_stress and v.fv < 1 and v.g0 > 0
