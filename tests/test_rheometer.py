"""The virtual rheometer: analytic start-up solutions, low-rate limits, convergence order and the CLI."""
import math
import warnings

import numpy as np
import pytest

from rheompm.physics import materials, rheometer
from rheompm.cli import main
from rheompm.errors import SimulationError


def quiet(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return materials.viscosity(*args, **kw)


def rel_err(got, want):
    return np.abs(got - want).max() / np.abs(want).max()


@pytest.mark.parametrize("preset, fv", [("ucm", 0.0), ("oldroyd-b", 0.3)])
def test_startup_shear_matches_analytic(preset, fv):
    v = quiet(preset, mu=2.0, fv=fv, lambda_b=0.5)
    rate, lam, eta_p = 3.0, 0.5, (1 - fv) * 2.0
    r = rheometer.startup(v, "shear", rate, t_end=6 * lam, dt=1e-3)
    t = r["t"]
    tau_xy = eta_p * rate * (1 - np.exp(-t / lam))
    n1 = 2 * eta_p * lam * rate**2 * (1 - np.exp(-t / lam) * (1 + t / lam))
    assert rel_err(r["sxy"] - fv * 2.0 * rate, tau_xy) < 1e-6
    assert rel_err(r["N1"], n1) < 1e-6
    assert np.abs(r["N2"]).max() < 1e-12 * np.abs(n1).max()


@pytest.mark.parametrize("flow", ["shear", "extension"])
def test_newtonian_stress_is_2_mu_D(flow):
    mu, rate = 1.7, 4.0
    r = rheometer.startup(materials.viscosity("newtonian", mu=mu), flow, rate, 1.0, 0.1)
    L = np.array(rheometer.velocity_gradient(flow, rate))
    D = 0.5 * (L + L.T)
    for name, (i, j) in zip(("sxx", "syy", "szz", "sxy", "sxz", "syz"), [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]):
        assert np.allclose(r[name], 2 * mu * D[i, j], rtol=1e-15, atol=0)


def test_xpp_low_rate_limits():
    v = quiet("xpp", mu=2.0, fv=0.1, lambda_b=0.7, lambda_0s=0.2, alpha=0.3, q=4)
    eta_p = (1 - v.fv) * v.mu
    s = rheometer.steady_curve(v, "shear", [1e-3])
    assert s["converged"].all()
    assert math.isclose(s["eta"][0], v.mu, rel_tol=1e-4)
    assert math.isclose(s["psi1"][0], 2 * eta_p * v.lambda_b, rel_tol=1e-3)
    assert math.isclose(s["psi2"][0], -v.alpha / 2 * 2 * eta_p * v.lambda_b, rel_tol=1e-3)
    e = rheometer.steady_curve(v, "extension", [1e-4])
    assert math.isclose(e["eta_e"][0], 3 * v.mu, rel_tol=1e-3)


def test_xpp_shear_thins():
    v = quiet("xpp")
    s = rheometer.steady_curve(v, "shear", np.logspace(-1, 2, 7))
    assert s["converged"].all()
    assert np.all(np.diff(s["eta"]) < 0)
    assert s["eta"][-1] < 0.1 * v.mu


def test_oldroyd_b_steady_extension_and_its_singularity():
    v = quiet("oldroyd-b", mu=1.0, fv=0.1, lambda_b=1.0)
    rates = np.array([0.1, 0.3, 0.45, 0.6])
    e = rheometer.steady_curve(v, "extension", rates)
    wi = rates * v.lambda_b
    want = 3 * v.fv * v.mu + 3 * (1 - v.fv) * v.mu / ((1 - 2 * wi) * (1 + wi))
    assert np.allclose(e["eta_e"][:3], want[:3], rtol=1e-5)
    assert not e["converged"][3] and math.isnan(e["eta_e"][3])  # unbounded for rate > 1 / (2 lambda)


def _order(scheme, flow, rate):
    v = quiet("xpp")
    final = lambda r: np.array([r[k][-1] for k in ("sxx", "syy", "szz", "sxy")])  # noqa: E731
    ref = final(rheometer.startup(v, flow, rate, 1.0, 2e-5, scheme=scheme))
    errs = [np.abs(final(rheometer.startup(v, flow, rate, 1.0, dt, scheme=scheme)) - ref).max() for dt in (0.02, 0.01)]
    return math.log2(errs[0] / errs[1])


@pytest.mark.parametrize("flow, rate", [("shear", 5.0), ("extension", 2.0)])
def test_gs4_is_second_order_on_xpp(flow, rate):
    assert _order("gs4", flow, rate) >= 1.95
    assert _order("gs4-explicit", flow, rate) >= 1.95


def test_backward_euler_is_first_order():
    assert 0.9 <= _order("backward-euler", "shear", 5.0) <= 1.1


def test_large_steps_at_high_rate():
    v = quiet("xpp", fv=0.0, lambda_0s=0.01)
    big = rheometer.startup(v, "shear", 1000.0, 1.0, 0.1)
    small = rheometer.startup(v, "shear", 1000.0, 1.0, 1e-3)
    assert rel_err(np.array([big["sxx"][-1], big["sxy"][-1]]), np.array([small["sxx"][-1], small["sxy"][-1]])) < 1e-3


def test_unbounded_solution_is_a_clear_error():
    with pytest.raises(SimulationError, match=r"positive definite.*t = 0\.2"):
        rheometer.startup(quiet("cube-impact-2"), "shear", 1.0, 1.0, 0.01)  # alpha = 100


def _read(path):
    lines = path.read_text().splitlines()
    return lines[0], np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_cli_csv_and_plot(tmp_path, capsys):
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    rc = main(["rheometer", "--model", "oldroyd-b", "--t-end", "1", "--dt", "0.3", "--out", str(out), "--plot", str(png)])
    assert rc == 0
    header, data = _read(out)
    assert header == "t,sxx,syy,szz,sxy,sxz,syz,N1,N2,eta_plus"
    assert data[0, 0] == 0 and data[-1, 0] == 1.0 and len(data) == 5
    assert np.allclose(data[:, 7], data[:, 1] - data[:, 2]) and np.allclose(data[:, 9], data[:, 4])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.png"]  # no temporary files left


@pytest.mark.parametrize("flow, header", [("shear", "rate,eta,psi1,psi2"), ("extension", "rate,eta_e")])
def test_cli_steady(tmp_path, flow, header):
    out, png = tmp_path / "s.csv", tmp_path / "s.png"
    rc = main(["rheometer", "--steady", "--flow", flow, "--rates", "0.1:10:4", "--out", str(out), "--plot", str(png)])
    assert rc == 0
    got, data = _read(out)
    assert got == header and data.shape[0] == 4
    assert np.allclose(data[:, 0], [0.1, 10 ** (-1 / 3), 10 ** (1 / 3), 10])
    assert png.exists()


@pytest.mark.parametrize(
    "args, word",
    [
        (["--mu", "-1"], "mu"),
        (["--fv", "2"], "fv"),
        (["--lambda-b", "0"], "lambda_b"),
        (["--q", "0.5"], "q"),
        (["--preset", "honey"], "honey"),
        (["--rate", "0"], "rate"),
        (["--dt", "-1"], "dt"),
        (["--rho-inf", "0.5", "--rho-inf-s", "0.9"], "rho_inf_s"),
        (["--steady", "--rates", "1:10"], "--rates"),
        (["--flow", "saos", "--omegas", "1:10"], "--omegas"),
        (["--flow", "saos", "--gamma0", "0"], "gamma0"),
        (["--flow", "saos", "--steps-per-cycle", "4"], "steps_per_cycle"),
    ],
)
def test_cli_bad_parameters(tmp_path, capsys, args, word):
    rc = main(["rheometer", "--out", str(tmp_path / "x.csv"), *args])
    assert rc == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err
    assert not (tmp_path / "x.csv").exists()


def maxwell_moduli(omega, g, lam, eta_s):
    """Closed-form linear moduli of a Maxwell mode (modulus g, time lam) in parallel with a viscosity eta_s."""
    wl = omega * lam
    return g * wl**2 / (1 + wl**2), g * wl / (1 + wl**2) + eta_s * omega


@pytest.mark.parametrize(
    "preset, kw",
    [
        ("ucm", dict(mu=2.0, lambda_b=0.5)),
        ("oldroyd-b", dict(mu=2.0, fv=0.3, lambda_b=0.5)),
        ("xpp", dict(mu=2.0, fv=0.1, lambda_b=0.7, lambda_0s=0.2, alpha=0.3, q=4)),  # linear limit: Oldroyd-B
    ],
)
def test_saos_matches_closed_forms(preset, kw):
    v = quiet(preset, **kw)
    omega = np.logspace(-2, 2, 5) / v.lambda_b
    r = rheometer.saos(v, omega, gamma0=1e-3, steps_per_cycle=256)
    assert r["periodic"].all()
    g_storage, g_loss = maxwell_moduli(omega, (1 - v.fv) * v.mu / v.lambda_b, v.lambda_b, v.fv * v.mu)
    scale = np.hypot(g_storage, g_loss)
    assert np.all(np.abs(r["G_storage"] - g_storage) / scale < 1e-4)
    assert np.all(np.abs(r["G_loss"] - g_loss) / scale < 1e-4)
    lin = rheometer.saos_linear(v, omega)
    assert np.allclose(lin["G_storage"], g_storage, rtol=1e-13) and np.allclose(lin["G_loss"], g_loss, rtol=1e-13)


def test_saos_is_second_order_in_steps_per_cycle():
    v = quiet("oldroyd-b", mu=1.0, fv=0.2, lambda_b=1.0)
    g_storage, g_loss = maxwell_moduli(1.0, 0.8, 1.0, 0.2)
    errs = [abs(rheometer.saos(v, [1.0], steps_per_cycle=n)["G_storage"][0] - g_storage) for n in (32, 64)]
    assert 3.8 < errs[0] / errs[1] < 4.2


def test_saos_xpp_large_amplitude_is_nonlinear():
    v = quiet("xpp", mu=1.0, fv=0.01, lambda_b=1.0, lambda_0s=0.3, alpha=0.1, q=8)
    small, large = (rheometer.saos(v, [1.0], gamma0=g, steps_per_cycle=64)["G_storage"][0] for g in (1e-3, 3.0))
    assert abs(large - small) > 0.05 * small  # the nonlinear terms matter at large strain: the XPP is integrated


def test_cli_saos(tmp_path):
    out, png = tmp_path / "o.csv", tmp_path / "o.png"
    rc = main(["rheometer", "--flow", "saos", "--model", "ucm", "--omegas", "0.1:10:3", "--out", str(out),
               "--plot", str(png)])
    assert rc == 0
    header, data = _read(out)
    assert header == "omega,G_storage,G_loss" and data.shape == (3, 3)
    g_storage, g_loss = maxwell_moduli(data[:, 0], 1.0, 1.0, 0.0)
    assert np.allclose(data[:, 1], g_storage, rtol=1e-3) and np.allclose(data[:, 2], g_loss, rtol=1e-3)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("alpha, stretches", [(0.1, False), (1.0, True)])
def test_xpp_compressed_direction_stretches_only_beyond_the_anisotropys_range(alpha, stretches):
    """Biaxial extension in y, z (uniaxial compression along x at 40 /s, as at a spreading stream's tip):
    a molecule's orientation along the compressed x can only shrink, c_xx = 1 + sigma_NL,xx / G0 <= 1.
    With hourglass_2's lambda_b / lambda_0s and q the XPP model keeps that for alpha <= 0.1 and breaks it
    for alpha >= 0.2 (its f turns negative: the exact ODE does it too, docs/derivations.md, "XPP: the
    anisotropy's admissible range"); hourglass_2 takes alpha = 0.1 instead of Table 4's 1 for this."""
    v = materials.viscosity("hourglass-2", alpha=alpha)
    r = rheometer.startup(v, "extension", -40.0, t_end=0.3, dt=1e-4)
    local_xx = 2 * v.fv * v.mu * -40.0
    c_xx = 1 + (r["sxx"] - local_xx) / v.g0
    assert np.all(np.isfinite(c_xx))
    if stretches:
        assert c_xx.max() > 10
    else:
        assert c_xx.max() <= 1 + 1e-9 and c_xx.min() >= -1e-9
