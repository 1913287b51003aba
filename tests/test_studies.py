"""The `--quick` versions of the validation studies (docs/validation.md), end to end through the CLI,
asserting the physics each measures. Whole file: well under a minute on one core."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from rheompm.cli import main
from rheompm.studies import STUDIES


def quick(name: str, tmp_path, *extra) -> dict:
    out = tmp_path / name
    assert main(["study", name, "--quick", "--out", str(out), "--threads", "1", *extra]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for f in summary["files"]:
        assert (out / f).stat().st_size > 0, f
        if f.endswith(".csv"):
            with open(out / f) as fh:
                assert len(list(csv.reader(fh))) > 2, f
    assert summary["machine"]["threads"] == 1
    return summary


def test_time_order_gs4_is_second_order_and_baseline_first(tmp_path):
    r = quick("time-order", tmp_path)["results"]
    gs4, euler = r["explicit-gs4"], r["symplectic-euler"]
    assert gs4["slope_x"] > 1.8 and gs4["slope_v"] > 1.8, gs4
    assert 0.8 < euler["slope_x"] < 1.3 and 0.8 < euler["slope_v"] < 1.3, euler
    # At the same dt the second-order scheme is also the more accurate one.
    assert all(g < e for g, e in zip(gs4["error_x"], euler["error_x"]))
    # With APIC, the default transfer, the per-step filter's error hides the integrator's: GS4 and symplectic
    # Euler then differ by little, and neither converges at order 1 (docs/validation.md, time-order).
    gs4_apic, euler_apic = r["explicit-gs4/apic"], r["symplectic-euler/apic"]
    assert gs4_apic["slope_x"] < 0.7 and euler_apic["slope_x"] < 0.7, (gs4_apic, euler_apic)
    assert all(abs(g / e - 1) < 0.25 for g, e in zip(gs4_apic["error_x"], euler_apic["error_x"]))
    assert all(a > 10 * g for a, g in zip(gs4_apic["error_x"], gs4["error_x"]))


def test_volume_error_falls_with_sound_speed(tmp_path):
    cases = quick("volume", tmp_path)["cases"]
    dev = [cases[f"explicit-gs4/c0={c0}"]["max_abs_deviation"] for c0 in ("0.1", "0.5", "1", "10")]
    # Tait compression ~ (U / c0)^2: Mach 10 ... 0.1 must order the errors, and Mach 0.1 stay within 5 %.
    assert all(a > b for a, b in zip(dev, dev[1:])), dev
    assert dev[-1] < 0.05, dev
    assert dev[0] > 0.2, dev  # Mach 10 is far from incompressible
    assert abs(cases["explicit-gs4/c0=10"]["mean_V_over_V0"] - 1.0) < 0.02


# long: about 30 s on 2 cores; keeps the default suite under 4 minutes.
@pytest.mark.long
def test_droplet_spreads_and_resolutions_agree(tmp_path):
    s = quick("droplet-width", tmp_path)
    for case, per in s["cases"].items():
        coarse, fine = per[str(s["cells"][0])], per[str(s["cells"][-1])]
        # A drop hitting a plate at Re = 5 spreads beyond its diameter within t U / D = 2 ...
        assert fine["final_width_over_D"] > 1.1, (case, fine)
        # ... but not to a film: viscosity (Re = 5) and the short time limit it well below 2 D.
        assert fine["max_width_over_D"] < 2.0, (case, fine)
        # The grid changes the width by less than the coarse cell (dx / D = 1 / 6.4).
        assert coarse["max_diff_to_finest_over_D"] < 1.0 / coarse["D_over_dx"], (case, coarse)


def oldroyd_b_spread(solver: dict) -> tuple[np.ndarray, np.ndarray]:
    """t U / D and the spread diameter / D of the Oldroyd-B drop at 48 cells (D/dx = 9.6) to t U / D = 2."""
    from rheompm.studies.droplet_width import width_history

    h = width_history("oldroyd-b", "explicit-gs4", 48, 0.04, solver)
    return h["t"] * h["U"] / h["D"], h["diameter"] / h["D"]


def test_oldroyd_b_drop_overshoots_and_recoils_like_the_vof_solution():
    """Issue 11 item 10: the Oldroyd-B drop (Fv = 1/9, Wi = 1) spreads to about 1.63 D at t U / D = 1 in an
    independent VOF solution, then recoils. Measured (docs/validation.md, "Droplet"): 1.65 D at 64 cells with
    APIC and the ghost-node plate; the PIC/FLIP blend with the plate's nodes beyond it held at zero (the scenes
    before) damped the elastic overshoot to 1.45 D. Both configurations run, so the test shows it tells them
    apart. About 10 s on one core."""
    from rheompm.studies.droplet_width import VOF

    vof = VOF["oldroyd-b"][1.0]
    tau, d = oldroyd_b_spread({"transfer": "apic", "wall_ghosts": True})
    peak = int(np.argmax(d))
    assert 0.75 <= tau[peak] <= 1.25, (tau[peak], d[peak])
    assert abs(d[peak] / vof - 1) < 0.04, d[peak]
    assert d[-1] < d[peak] - 0.1, (d[peak], d[-1])  # the elastic recoil
    _, damped = oldroyd_b_spread({"transfer": "pic-flip", "wall_ghosts": False})
    assert damped.max() < 0.93 * vof, damped.max()


@pytest.mark.long  # 35 s: the default suite stays within its 4 minutes on 2 cores
def test_efficiency_times_every_scene(tmp_path):
    from rheompm.scene import load_scene
    from rheompm.scene.library import scenes_dir

    s = quick("efficiency", tmp_path)
    rows = {r["scene"]: r for r in s["scenes"]}
    assert set(rows) == {p.name for p in scenes_dir().glob("*.toml")} and len(rows) >= 8
    for r in rows.values():
        # A scene without bodies (3d_printing: an emitter fills it later) starts with no particles.
        starts_empty = not load_scene(scenes_dir() / r["scene"]).bodies
        assert r["seconds_per_step"] > 0 and (r["particles"] > 0 or starts_empty)
        # Occupied nodes: at least the cells the particles sit in (at most 27 particles per cell), at
        # most the whole grid and the particles' 27-node stencils.
        assert (r["particles"] / 27 <= r["occupied_nodes_mean"] or starts_empty) and r["occupied_nodes_mean"] <= r["grid_nodes"]
        assert r["occupied_nodes_mean"] <= 27 * r["particles"]
        # The rates are the measured times: per-step time x steps and particle-steps per second agree.
        assert r["steps"] == 3
        assert r["particle_steps_per_s"] * r["seconds_per_step"] == pytest.approx(r["particles"], rel=1e-9)
        scene = load_scene(scenes_dir() / r["scene"])
        assert 0 < r["mean_dt_s"] <= 1.0 / scene.time.fps
    # Cost ordering: the scenes with no particles yet (emitters that have not started; the median, as a
    # shared machine can stall any one of them) step far faster than every scene with thousands of
    # particles (measured: ~0.02 ms against >= 8 ms).
    empty = sorted(r["seconds_per_step"] for r in rows.values() if r["particles"] == 0)
    busy = [r["seconds_per_step"] for r in rows.values() if r["particles"] >= 3000]
    assert empty and busy and empty[len(empty) // 2] < 0.25 * min(busy), (empty, busy)
    assert s["machine"]["cpu_model"] is not None
    # The droplet rows (Table 3 rows 1-3): the steps reach the end time, and the explicit step obeys the
    # viscous limit rho dx^2 / (2 mu) at every viscosity (at mu = 100 Pa s it is the binding one).
    drop = s["droplet"]
    for r in drop["runs"]:
        assert r["steps"] * r["mean_dt_s"] == pytest.approx(drop["end_s"], rel=1e-9)
        assert r["mean_dt_s"] <= r["viscous_limit_dt_s"] and r["cpu_s_per_step"] > 0, r
        assert r["linear_iterations_per_step"] == 0, r  # explicit: no linear solve
    assert {r["mu_Pa_s"] for r in drop["runs"]} == {4.0, 100.0}


def test_implicit_droplet_beats_explicit_where_mu_is_at_least_10():
    """Issue 10's goal for `study efficiency`: to the same end time an implicit scheme costs less CPU than
    the explicit one wherever mu >= 10 Pa s (here at the quick droplet resolution, 24 cells, t = 0 ... 5 ms;
    measured speedups 4x at mu = 10, 24x at mu = 100), with steps far above the explicit viscous limit."""
    from rheompm.studies.efficiency import QUICK, compare, droplet_cost

    cfg = QUICK["droplet"]
    runs = [droplet_cost(scheme, mu, cfg["cells"], cfg["end"]) for mu in (10.0, 100.0)
            for scheme in ("explicit-gs4", "semi-implicit-gs4")]
    result = compare(runs)
    for mu in (10, 100):
        assert result[f"semi-implicit-gs4/mu={mu}"]["speedup_to_end_time"] > 1.0, result
    implicit = [r for r in runs if r["scheme"] == "semi-implicit-gs4"]
    assert all(r["linear_iterations_per_step"] >= 1 for r in implicit), implicit
    assert implicit[-1]["mean_dt_s"] > 10 * implicit[-1]["viscous_limit_dt_s"], implicit[-1]


def test_semi_implicit_droplet_keeps_its_volume():
    """The `volume` study's semi-implicit case, coarse and short (t = 0 ... 0.02 s, the impact, at about 20x
    the explicit step; c0 = 10 m/s: Mach 0.1): the grid volume stays within 1 % of V0. The particles'
    kinematic volume sum V0 det F loses a few % at the impact (measured 5.2 % at 24 cells, 4.0 % at 32,
    2.5 % at 64 by t = 0.1 s; explicit GS4 0.3 %): F's update over a long step; the loss must shrink with dx."""
    from rheompm.studies.volume import volume_history

    losses = []
    for cells in (24, 32):
        h = volume_history("semi-implicit-gs4", None, cells, 0.02, 1e-4)
        grid, kinematic = h["volume"] / h["volume"][0], h["kinematic_volume"] / h["kinematic_volume"][0]
        assert np.max(np.abs(grid - 1)) < 0.01, (cells, grid)
        losses.append(1 - kinematic.min())
    assert losses[0] < 0.07 and losses[1] < losses[0], losses


def test_partitioned_droplet_keeps_its_kinematic_volume():
    """sum V0 det F fell to 0.85 V0 by t = 0.02 s before the displacement's volume correction (the particles
    moved by the GS4 displacement, whose v^n part is not divergence free; docs/derivations.md, "Partitioned
    GS4"); now it stays within 0.1 %."""
    from rheompm.studies.volume import volume_history

    h = volume_history("partitioned-gs4", None, 24, 0.02, 1e-4)
    assert np.allclose(h["volume"], h["volume"][0], rtol=1e-12)
    kinematic = h["kinematic_volume"] / h["kinematic_volume"][0]
    assert kinematic.min() > 0.97, kinematic


def test_rheology_presets_behave_as_their_parameters_say(tmp_path):
    m = quick("rheology", tmp_path)["materials"]
    for name in ("cube-impact-1", "coiling-1"):  # Fv = 1: Newtonian
        assert m[name]["behaviour"] == "constant viscosity, no normal stress"
        assert m[name]["eta_min_over_mu"] == pytest.approx(1.0, abs=1e-9)
    for name, r in m.items():
        assert r["unconverged_rates"] == 0, name
        if r["fv"] < 1:
            # Zero-shear limit: eta -> mu (the G0 rule), and elastic stress gives positive N1.
            assert r["eta_low_rate_over_mu"] == pytest.approx(1.0, rel=0.02), name
            assert r["psi1_low_rate_Pa_s2"] > 0, name
    # XPP with a small solvent fraction thins strongly at high Weissenberg number.
    assert m["cube-impact-2 (alpha = 1)"]["eta_high_rate_over_mu"] < 0.5


@pytest.mark.parametrize("argv, message", [
    (["study", "nope", "--out", "x"], "unknown study 'nope'"),
    (["study", "volume", "--out", "x", "--scheme", "rk4"], "--scheme must be among"),
    (["study", "rheology", "--out", "x", "--scheme", "explicit-gs4"], "no time-integration scheme"),
    (["study", "volume", "--out", "x", "--threads", "0"], "--threads must be >= 1"),
])
def test_bad_study_arguments_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x" / "summary.json").exists()


def test_every_study_is_tested():
    assert set(STUDIES) == {"droplet-width", "volume", "time-order", "efficiency", "rheology"}


def test_droplet_width_study_reports_a_failed_run_and_keeps_the_others(tmp_path, monkeypatch):
    """A run that stops with a SimulationError (the partitioned XPP drop at 96 cells did) is listed in the
    summary with its error, and the study still writes its plot and compares the runs that finished."""
    from rheompm.errors import SimulationError
    from rheompm.studies import droplet_width as dw
    from rheompm.studies.common import StudyOutput

    def fake_history(case, scheme, cells, end, solver=None):
        if case == "xpp" and cells == 48:
            raise SimulationError("unstable at frame 4: backbone stretch Lambda^2 <= 0")
        t = np.linspace(0.0, end, 9)
        width = 0.02 * (1.0 + t / end * (0.3 + 0.001 * cells))
        return {"t": t, "width": width, "diameter": width * 1.05, "D": 0.02, "U": 1.0, "dx": 0.1 / cells,
                "particles": 10 * cells, "steps": 3 * cells}

    monkeypatch.setattr(dw, "width_history", fake_history)
    summary = dw.run(StudyOutput(tmp_path, "droplet-width", True, 1, ["test"]), quick=True, schemes=["explicit-gs4"])
    assert [(f["case"], f["cells"]) for f in summary["failed"]] == [("xpp", 48)]
    assert "Lambda^2" in summary["failed"][0]["error"]
    assert set(summary["cases"]["xpp/explicit-gs4"]) == {"32"}  # compared with its finest finished grid
    assert set(summary["cases"]["newtonian/explicit-gs4"]) == {"32", "48"}
    assert (tmp_path / "droplet_width.png").stat().st_size > 0
