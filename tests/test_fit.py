"""`rheompm fit`: recovery of known parameters from noisy synthetic data within the reported intervals,
interval coverage, identifiability statements, material.toml in a scene, and bad-data errors."""
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from rheompm.physics import materials, rheometer
from rheompm.cli import main
from rheompm.errors import InputError
from rheompm.fit import ParameterSpace, fit, read_dataset
from rheompm.scene import load_scene

XPP = dict(mu=2.0, fv=0.05, lambda_b=0.7, lambda_0s=0.2, alpha=0.3, q=4.0)


def viscosity(model, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return materials.viscosity(model, **kw)


def noisy(rng, y, level=0.02):
    return np.asarray(y) * np.exp(level * rng.standard_normal(np.shape(y)))


def write(path, header, *columns):
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=header, comments="", fmt="%.12g")
    return path


def saos_file(path, visc, rng, omega=np.logspace(-2, 2, 13)):
    s = rheometer.saos_linear(visc, omega)
    return write(path, "omega,G_storage,G_loss", omega, noisy(rng, s["G_storage"]), noisy(rng, s["G_loss"]))


def test_xpp_fit_recovers_known_parameters_within_intervals(tmp_path):
    rng = np.random.default_rng(1)
    v = viscosity("xpp", **XPP)
    shear_rates, ext_rates = np.logspace(-2, 2, 11), np.logspace(-2, 1.5, 8)
    sh = rheometer.steady_curve(v, "shear", shear_rates, tol=1e-10)
    ex = rheometer.steady_curve(v, "extension", ext_rates, tol=1e-10)
    files = [saos_file(tmp_path / "saos.csv", v, rng),
             write(tmp_path / "shear.csv", "rate,eta,psi1", shear_rates, noisy(rng, sh["eta"]), noisy(rng, sh["psi1"])),
             write(tmp_path / "ext.csv", "rate,eta_e", ext_rates, noisy(rng, ex["eta_e"]))]
    res = fit([read_dataset(f) for f in files], ParameterSpace("xpp", {}), starts=2)
    assert not res.not_identifiable
    for name, true in XPP.items():
        lo, hi = res.intervals[name]
        assert lo <= true <= hi, (name, true, lo, hi)
        assert lo < res.values[name] < hi
    # 2 % noise on 50 values pins the linear parameters to about a percent
    for name in ("mu", "lambda_b"):
        lo, hi = res.intervals[name]
        assert hi / lo < 1.05
    assert all(0.01 < rms < 0.03 for rms in res.rms.values())  # residuals at the noise level


def test_intervals_cover_the_truth_95_percent_of_the_time(tmp_path):
    v = viscosity("oldroyd-b", mu=3.0, fv=0.2, lambda_b=0.5)
    space = ParameterSpace("oldroyd-b", {})
    hits, trials = {n: 0 for n in space.free}, 40
    for seed in range(trials):
        res = fit([read_dataset(saos_file(tmp_path / "s.csv", v, np.random.default_rng(100 + seed), np.logspace(-1, 2, 8)))],
                  space, starts=1)
        for n in space.free:
            lo, hi = res.intervals[n]
            hits[n] += lo <= getattr(v, n) <= hi
    for n, k in hits.items():
        assert 0.85 <= k / trials <= 1.0, (n, k)  # binomial(40, 0.95): 0.85 is 3 standard deviations below


def steady_xpp_files(tmp_path, seed):
    """4 shear rates (eta, psi1) and 4 extension rates of the XPP of examples/rheology/, 2 % noise."""
    v = viscosity("xpp", **EXAMPLE)
    rng = np.random.default_rng(seed)
    shear_rates, ext_rates = np.logspace(0, 3, 4), np.logspace(0, 2.5, 4)
    sh = rheometer.steady_curve(v, "shear", shear_rates, tol=1e-10)
    ex = rheometer.steady_curve(v, "extension", ext_rates, tol=1e-10)
    return [write(tmp_path / "shear.csv", "rate,eta,psi1", shear_rates, noisy(rng, sh["eta"]), noisy(rng, sh["psi1"])),
            write(tmp_path / "ext.csv", "rate,eta_e", ext_rates, noisy(rng, ex["eta_e"]))]


EXAMPLE = dict(mu=4.9, fv=0.02, lambda_b=0.098, lambda_0s=0.03, alpha=0.3, q=8.0)


@pytest.mark.parametrize("seed", [35, 3])
def test_profile_intervals_hold_the_truth_where_the_linearised_ones_miss(tmp_path, seed):
    """The XPP's nonlinear parameters from 12 steady values (mu, fv, lambda_b fixed): the profile of alpha is
    far from the parabola of the linearised model (seed 3: from 0.04 to 0.33 about 0.30). Seed 35 is one where
    the Wald interval of alpha misses the truth (docs/rheometer.md)."""
    datasets = [read_dataset(f) for f in steady_xpp_files(tmp_path, seed)]
    space = ParameterSpace("xpp", {n: EXAMPLE[n] for n in ("mu", "fv", "lambda_b")})
    res = fit(datasets, space, starts=1)
    assert res.interval_method == "profile" and not res.not_identifiable
    for name in space.free:
        lo, hi = res.intervals[name]
        assert lo <= EXAMPLE[name] <= hi and lo < res.values[name] < hi, (name, lo, hi)
    if seed == 35:
        lo, hi = fit(datasets, space, starts=1, interval_method="wald").intervals["alpha"]
        assert not lo <= EXAMPLE["alpha"] <= hi
    if seed == 3:
        lo, hi = res.intervals["alpha"]
        assert hi - res.values["alpha"] < 0.2 * (res.values["alpha"] - lo)  # strongly one-sided


def test_profile_interval_of_a_model_linear_in_theta_is_the_wald_interval(tmp_path):
    """Newtonian: log eta = theta, so the profile's signed root is exactly the Wald statistic."""
    rates = np.logspace(-1, 2, 6)
    path = write(tmp_path / "eta.csv", "rate,eta", rates, noisy(np.random.default_rng(11), np.full(rates.size, 3.0)))
    space = ParameterSpace("newtonian", {})
    profile = fit([read_dataset(path)], space, starts=1).intervals["mu"]
    wald = fit([read_dataset(path)], space, starts=1, interval_method="wald").intervals["mu"]
    half = np.log(wald[1] / wald[0]) / 2
    assert abs(np.log(profile[0] / wald[0])) < 0.02 * half and abs(np.log(profile[1] / wald[1])) < 0.02 * half


def test_profile_at_a_bound_is_one_sided_and_one_that_does_not_close_is_not_identifiable(tmp_path):
    """Oldroyd-B SAOS at omega lambda_b <= 0.25: G'' is about mu omega and G' about (1 - fv) mu lambda_b omega^2,
    so fv and lambda_b trade off; at omega lambda_b <= 0.025 they are not determined at all."""
    v = viscosity("oldroyd-b", mu=3.0, fv=0.2, lambda_b=0.5)
    space = ParameterSpace("oldroyd-b", {})
    res = fit([read_dataset(saos_file(tmp_path / "s.csv", v, np.random.default_rng(2), np.logspace(-2, -0.3, 8)))],
              space, starts=1)
    assert not res.not_identifiable
    assert res.intervals["fv"][0] == 0.0 and 0.2 < res.intervals["fv"][1] < 0.5  # clipped at fv = 0
    for name in space.free:
        lo, hi = res.intervals[name]
        assert lo <= getattr(v, name) <= hi
    res = fit([read_dataset(saos_file(tmp_path / "s.csv", v, np.random.default_rng(2), np.logspace(-2, -1.3, 8)))],
              space, starts=1)
    assert sorted(res.not_identifiable) == ["fv", "lambda_b"]
    assert "does not reach the 95 % level within a factor 10 above" in res.not_identifiable["lambda_b"]
    assert res.intervals["fv"] is None and res.intervals["mu"][0] <= 3.0 <= res.intervals["mu"][1]


def test_startup_fit_through_the_cli_and_the_material_loads_in_a_scene(tmp_path, capsys):
    rng = np.random.default_rng(3)
    v = viscosity("oldroyd-b", mu=2.0, fv=0.1, lambda_b=0.5)
    rows = []
    for rate in (1.0, 4.0):
        r = rheometer.startup(v, "shear", rate, 2.0, 0.002)
        k = np.arange(0, r["t"].size, 40)
        rows.append(np.column_stack([r["t"][k], np.full(k.size, rate), noisy(rng, r["sxy"][k]), noisy(rng, r["N1"][k])]))
    data = write(tmp_path / "startup.csv", "t,rate,sigma_xy,N1,temperature", *np.vstack(rows).T, np.zeros(sum(map(len, rows))))
    out = tmp_path / "fit"
    assert main(["fit", str(data), "--model", "oldroyd-b", "--out", str(out), "--starts", "2"]) == 0
    report = json.loads((out / "fit.json").read_text())
    assert report["model"] == "oldroyd-b" and report["files"][0]["type"] == "startup-shear"
    assert report["interval_method"] == "profile-likelihood"
    assert report["excluded_values"] == {"startup.csv:N1": 2}  # N1 = 0 at t = 0: no log
    for name in ("mu", "fv", "lambda_b"):
        lo, hi = report["intervals"][name]
        assert lo <= getattr(v, name) <= hi and lo < report["parameters"][name] < hi
    names, corr = report["correlation"]["names"], np.array(report["correlation"]["matrix"])
    assert names == ["mu", "fv", "lambda_b"] and np.allclose(np.diag(corr), 1) and np.allclose(corr, corr.T)
    assert (out / "fit_0_startup.png").read_bytes()[:4] == b"\x89PNG"
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE + (out / "material.toml").read_text())
    mat = load_scene(scene).materials[0]
    assert mat.name == "fitted" and mat.model == "oldroyd-b"
    assert mat.mu == pytest.approx(report["parameters"]["mu"], rel=1e-12)
    assert mat.lambda_b == pytest.approx(report["parameters"]["lambda_b"], rel=1e-12)


SCENE = """
[domain]
size = [0.4, 0.4, 0.4]
cells = 8

[time]
end = 0.1

[[bodies]]
shape = "box"
material = "fitted"
center = [0.2, 0.16, 0.2]
size = [0.12, 0.12, 0.12]

"""


def test_saos_alone_cannot_identify_the_xpp_nonlinear_parameters(tmp_path, capsys):
    data = saos_file(tmp_path / "saos.csv", viscosity("xpp", **XPP), np.random.default_rng(4))
    out = tmp_path / "fit"
    assert main(["fit", str(data), "--model", "xpp", "--out", str(out), "--starts", "1"]) == 0
    report = json.loads((out / "fit.json").read_text())
    assert sorted(report["not_identifiable"]) == ["alpha", "lambda_0s", "q"]
    for name in ("alpha", "lambda_0s", "q"):
        assert report["parameters"][name] is None and report["intervals"][name] is None
        assert "do not depend on it" in report["not_identifiable"][name]
    for name in ("mu", "fv", "lambda_b"):
        lo, hi = report["intervals"][name]
        assert lo <= XPP[name] <= hi
    printed = capsys.readouterr().out
    assert "lambda_0s  NOT IDENTIFIABLE" in printed
    assert "lambda_0s is not identifiable" in (out / "material.toml").read_text()


def test_one_shear_rate_is_not_enough(tmp_path):
    v = viscosity("oldroyd-b", mu=2.0, fv=0.1, lambda_b=0.5)
    s = rheometer.steady_curve(v, "shear", [1.0], tol=1e-10)
    data = write(tmp_path / "one.csv", "rate,eta,psi1", [1.0], s["eta"], s["psi1"])
    res = fit([read_dataset(data)], ParameterSpace("oldroyd-b", {}), starts=1)
    assert sorted(res.not_identifiable) == ["fv", "lambda_b", "mu"]
    assert all("2 measured values for 3 free parameters" in why for why in res.not_identifiable.values())
    assert all(iv is None for iv in res.intervals.values())


def test_oldroyd_b_steady_viscosity_determines_only_mu(tmp_path):
    rng = np.random.default_rng(5)
    rates = np.logspace(-1, 2, 8)
    v = viscosity("oldroyd-b", mu=2.0, fv=0.1, lambda_b=0.5)
    eta = rheometer.steady_curve(v, "shear", rates, tol=1e-10)["eta"]
    res = fit([read_dataset(write(tmp_path / "eta.csv", "rate,eta", rates, noisy(rng, eta)))],
              ParameterSpace("oldroyd-b", {}), starts=1)
    assert sorted(res.not_identifiable) == ["fv", "lambda_b"]  # Oldroyd-B's eta is mu at every rate
    lo, hi = res.intervals["mu"]
    assert lo <= 2.0 <= hi and hi / lo < 1.1


def test_fixed_parameters(tmp_path):
    data = saos_file(tmp_path / "saos.csv", viscosity("xpp", **XPP), np.random.default_rng(6))
    out = tmp_path / "fit"
    assert main(["fit", str(data), "--out", str(out), "--starts", "1", "--fix", "q=4", "--fix", "alpha=0.3",
                 "--fix", "lambda_0s=0.2", "--intervals", "wald"]) == 0
    report = json.loads((out / "fit.json").read_text())
    assert report["interval_method"] == "wald" and "(wald, fit.json)" in (out / "material.toml").read_text()
    assert report["fixed"] == {"lambda_0s": 0.2, "alpha": 0.3, "q": 4.0} and not report["not_identifiable"]
    assert report["parameters"]["q"] == 4.0


@pytest.mark.parametrize(
    "args, words",
    [
        (["--model", "oldroyd-b", "--fix", "alpha=0.5"], ["alpha", "oldroyd-b"]),
        (["--model", "ucm", "--fix", "fv=0.5"], ["fixes fv"]),
        (["--fix", "alpha=2"], ["alpha", "admissible"]),
        (["--fix", "q"], ["NAME=VALUE"]),
        (["--fix", "beta=1"], ["beta", "unknown"]),
    ],
)
def test_bad_fix(tmp_path, capsys, args, words):
    data = saos_file(tmp_path / "saos.csv", viscosity("xpp", **XPP), np.random.default_rng(7))
    assert main(["fit", str(data), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words) and "Traceback" not in err


@pytest.mark.parametrize(
    "text, words",
    [
        ("rate,eta\n1,2\n2,abc\n", ["bad.csv: line 3", "'eta'", "'abc'", "not a number"]),
        ("rate,eta\n1,2\n-2,1\n", ["bad.csv: line 3", "rate = -2", "> 0"]),
        ("omega,G_storage,G_loss\n1,2,3\n2,-1,3\n", ["bad.csv: line 3", "G_storage = -1"]),
        ("# a comment\nt,rate,sigma_xy\n0,1,0\n0.2,1,1\n0.1,1,2\n", ["bad.csv: line 5", "not increasing", "t = 0.1"]),
        ("t,rate,sigma_xy\n0,1,0\n0,2,0\n0.1,1,1\n", ["bad.csv: line 4", "second block"]),
        ("x,y\n1,2\n", ["bad.csv: line 1", "not a known test type", "omega, G_storage, G_loss"]),
        ("rate,eta\n", ["bad.csv", "no data rows"]),
        ("", ["bad.csv", "empty"]),
        ("rate,eta\n1,nan\n", ["bad.csv: line 2", "not finite"]),
        ("rate,eta\n1\n", ["bad.csv: line 2", "'eta'", "not a number"]),
    ],
)
def test_bad_data_names_file_and_line(tmp_path, capsys, text, words):
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    with pytest.raises(InputError):
        read_dataset(bad)
    assert main(["fit", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "o").exists()


def test_missing_file(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.csv: no such file" in capsys.readouterr().err


def test_header_types_and_ignored_columns(tmp_path):
    cases = {"t,rate,sigma_e": "startup-extension", "rate,eta_e,temperature": "steady-extension",
             "Rate,Eta,Psi1": "steady-shear", "omega,G_storage,G_loss,tan_delta": "saos"}
    for header, kind in cases.items():
        path = tmp_path / "h.csv"
        path.write_text(header + "\n" + ",".join(["1"] * len(header.split(","))) + "\n")
        assert read_dataset(path).type.name == kind


def test_shipped_examples_read_and_the_example_scene_loads():
    root = Path(__file__).resolve().parents[1] / "examples" / "rheology"
    kinds = {p.name: read_dataset(p).type.name for p in sorted(root.glob("*.csv"))}
    assert kinds == {"saos.csv": "saos", "startup_extension.csv": "startup-extension",
                     "startup_shear.csv": "startup-shear", "steady_extension.csv": "steady-extension",
                     "steady_shear.csv": "steady-shear"}
    truth = json.loads((root / "truth.json").read_text())
    mat = load_scene(root / "drop.toml").materials[0]
    assert mat.model == truth["model"] and abs(mat.mu / truth["mu"] - 1) < 0.01


@pytest.mark.parametrize("model, kw", [("newtonian", dict(mu=3.0)), ("ucm", dict(mu=2.0, lambda_b=0.4))])
def test_newtonian_and_ucm_fits(tmp_path, model, kw):
    v = viscosity(model, **kw)
    rng = np.random.default_rng(9)
    if model == "newtonian":
        rates = np.logspace(-1, 2, 6)
        path = write(tmp_path / "eta.csv", "rate,eta", rates, noisy(rng, np.full(rates.size, v.mu)))
    else:
        path = saos_file(tmp_path / "saos.csv", v, rng, np.logspace(-1, 2, 8))
    res = fit([read_dataset(path)], ParameterSpace(model, {}), starts=2)
    assert res.space.free == tuple(kw) and res.values["fv"] == (1.0 if model == "newtonian" else 0.0)
    # The intervals' coverage is tested above (and measured at 95/100 for this UCM case); one draw may miss,
    # so here: within 1.5 half-widths of the truth, and a tight interval.
    for name, true in kw.items():
        lo, hi = res.intervals[name]
        assert abs(res.values[name] - true) < 1.5 * (hi - lo) / 2 and hi / lo < 1.1
