"""Writers: PLY frames, diagnostics CSV, run.json, and the atomic-replace guarantee behind them."""
import json
import os

import numpy as np
import pytest

from rheompm.errors import InputError, SimulationError
from rheompm.io import (
    DIAGNOSTICS_COLUMNS, DiagnosticsCSV, atomic_open, atomic_write, read_particles_ply, write_particles_ply,
    write_run_json,
)


def leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


# --- atomic writes ---------------------------------------------------------------------------------

def test_atomic_write_replaces_whole_file(tmp_path):
    target = tmp_path / "f.txt"
    atomic_write(target, "old")
    atomic_write(target, b"new")
    assert target.read_bytes() == b"new"
    assert leftovers(tmp_path) == []


def test_failed_stream_keeps_old_file_and_no_temp(tmp_path):
    target = tmp_path / "f.bin"
    atomic_write(target, b"complete old contents")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write(b"partial")
            raise RuntimeError("writer died mid-way")
    assert target.read_bytes() == b"complete old contents"
    assert leftovers(tmp_path) == []


def test_failed_stream_creates_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_open(tmp_path / "new.bin") as f:
            f.write(b"partial")
            raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_atomic_file_gets_normal_permissions(tmp_path):
    target = tmp_path / "f.txt"
    atomic_write(target, "x", fsync=True)
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


# --- PLY -------------------------------------------------------------------------------------------

def random_particles(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)), rng.normal(size=(n, 3)), rng.random(n), rng.integers(0, 4, n)


def test_ply_round_trip_types_and_values(tmp_path):
    x, v, pressure, material = random_particles(1000)
    path = tmp_path / "frame.ply"
    write_particles_ply(path, x, v, {"pressure": pressure, "material": material})
    data = read_particles_ply(path)
    assert list(data) == ["x", "y", "z", "vx", "vy", "vz", "pressure", "material"]
    np.testing.assert_array_equal(data["y"], x[:, 1].astype(np.float32))
    np.testing.assert_array_equal(data["vz"], v[:, 2].astype(np.float32))
    np.testing.assert_array_equal(data["pressure"], pressure.astype(np.float32))
    assert data["material"].dtype == np.int32
    np.testing.assert_array_equal(data["material"], material)


def test_ply_is_readable_by_plyfile(tmp_path):
    plyfile = pytest.importorskip("plyfile")
    x, _, _, material = random_particles(50)
    path = tmp_path / "frame.ply"
    write_particles_ply(path, x, None, {"material": material})
    vertex = plyfile.PlyData.read(str(path))["vertex"]
    assert [p.name for p in vertex.properties] == ["x", "y", "z", "material"]
    np.testing.assert_allclose(vertex["x"], x[:, 0], rtol=1e-6)
    assert plyfile.PlyData.read(str(path)).text is False  # binary


def test_ply_empty_frame(tmp_path):
    write_particles_ply(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3)), {"J": np.zeros(0)})
    assert read_particles_ply(tmp_path / "e.ply")["J"].shape == (0,)


@pytest.mark.parametrize("attribute, bad_index", [("vy", 7), ("pressure", 3), ("x", 0)])
def test_ply_refuses_nonfinite_and_names_it(tmp_path, attribute, bad_index):
    x, v, pressure, _ = random_particles(20)
    {"vy": v[:, 1], "pressure": pressure, "x": x[:, 0]}[attribute][bad_index] = np.nan
    path = tmp_path / "frame.ply"
    atomic_write(path, b"previous frame")
    with pytest.raises(SimulationError, match=rf"'{attribute}' is not finite at particle {bad_index}\b"):
        write_particles_ply(path, x, v, {"pressure": pressure})
    assert path.read_bytes() == b"previous frame"
    assert leftovers(tmp_path) == []


def test_ply_catches_float32_overflow(tmp_path):
    x, _, _, _ = random_particles(5)
    with pytest.raises(SimulationError, match="'J' is not finite at particle 2"):
        write_particles_ply(tmp_path / "f.ply", x, None, {"J": np.array([1.0, 1.0, 1e300, 1.0, 1.0])})


def test_ply_rejects_bad_shapes_and_names(tmp_path):
    x, v, p, _ = random_particles(10)
    with pytest.raises(ValueError, match="velocities"):
        write_particles_ply(tmp_path / "f.ply", x, v[:5])
    with pytest.raises(ValueError, match="pressure"):
        write_particles_ply(tmp_path / "f.ply", x, v, {"pressure": p[:3]})
    with pytest.raises(ValueError, match="identifier"):
        write_particles_ply(tmp_path / "f.ply", x, v, {"vx": p})
    assert list(tmp_path.iterdir()) == []


def test_read_rejects_truncated_file(tmp_path):
    x, v, p, _ = random_particles(100)
    path = tmp_path / "f.ply"
    write_particles_ply(path, x, v, {"pressure": p})
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(InputError, match="truncated"):
        read_particles_ply(path)


# --- diagnostics -----------------------------------------------------------------------------------

def diagnostics_row(frame, **extra):
    row = {c: float(frame) for c in DIAGNOSTICS_COLUMNS}
    row.update(frame=frame, substeps=10 * frame, particles=123, t=frame / 30, **extra)
    return row


def read_rows(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_diagnostics_columns_and_exact_floats(tmp_path):
    path = tmp_path / "diagnostics.csv"
    log = DiagnosticsCSV(path, extra_columns=["max_stress"])
    assert path.read_text().strip() == ",".join(DIAGNOSTICS_COLUMNS + ("max_stress",))
    for frame in range(3):
        log.append(diagnostics_row(frame, max_stress=0.1 * frame))
    rows = read_rows(path)
    assert [int(r["frame"]) for r in rows] == [0, 1, 2]
    assert float(rows[1]["t"]) == 1 / 30
    assert float(rows[2]["max_stress"]) == 0.1 * 2
    assert leftovers(tmp_path) == []


def test_diagnostics_rejects_incomplete_or_undeclared_rows(tmp_path):
    log = DiagnosticsCSV(tmp_path / "d.csv")
    incomplete = diagnostics_row(0)
    del incomplete["mass"]
    with pytest.raises(ValueError, match="mass"):
        log.append(incomplete)
    with pytest.raises(ValueError, match="surprise"):
        log.append(diagnostics_row(0, surprise=1))
    assert read_rows(tmp_path / "d.csv") == []


def test_diagnostics_resume_truncates_after_frame(tmp_path):
    path = tmp_path / "d.csv"
    log = DiagnosticsCSV(path, extra_columns=["e"])
    for frame in range(6):
        log.append(diagnostics_row(frame, e=frame))
    resumed = DiagnosticsCSV.resume(path, after_frame=3, extra_columns=["e"])
    assert [int(r["frame"]) for r in read_rows(path)] == [0, 1, 2, 3]
    resumed.append(diagnostics_row(4, e=40))
    rows = read_rows(path)
    assert [int(r["frame"]) for r in rows] == [0, 1, 2, 3, 4] and rows[-1]["e"] == "40"


def test_diagnostics_resume_checks_columns_and_existence(tmp_path):
    DiagnosticsCSV(tmp_path / "d.csv", extra_columns=["e"])
    with pytest.raises(InputError, match="columns"):
        DiagnosticsCSV.resume(tmp_path / "d.csv", after_frame=0)
    with pytest.raises(InputError, match="not found"):
        DiagnosticsCSV.resume(tmp_path / "missing.csv", after_frame=0)


# --- run.json --------------------------------------------------------------------------------------

def test_run_json_records_environment(tmp_path):
    import rheompm

    path = tmp_path / "run.json"
    returned = write_run_json(path, ["rheompm", "run", "scene.toml"], threads=2, extra={"scene": "scene.toml"})
    info = json.loads(path.read_text())
    assert info == returned
    assert info["rheompm_version"] == rheompm.__version__
    assert info["command"] == ["rheompm", "run", "scene.toml"] and info["threads"] == 2
    assert info["scene"] == "scene.toml"
    assert info["cpu_count"] == os.cpu_count()
    assert info["python"].count(".") == 2
    if info["git"] is not None:
        assert len(info["git"]["commit"]) == 40 and isinstance(info["git"]["dirty"], bool)
    assert info["started_utc"].endswith("+00:00")
