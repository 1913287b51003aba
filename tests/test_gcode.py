"""The G-code reader (rheompm.sources.gcode): modes, units, G92, retraction, errors, extruded volume."""
import math

import numpy as np
import pytest

from rheompm.errors import InputError
from rheompm.sources.gcode import ignored_summary, parse_gcode, read_gcode

AREA = math.pi * 1.75e-3**2 / 4

ABSOLUTE = """
G21 G90 M82
G1 F600 X10 Y0 Z0.2
G1 X20 E1.5
G1 Y10 E3.0
G1 X10 E4.5 F1200
G1 Z0.4
G1 X20 E6.25
"""

RELATIVE = """
G21
G91
G1 F600 X10 Y0 Z0.2
G1 X10 E1.5
G1 Y10 E1.5
G1 X-10 E1.5 F1200
G1 Z0.2
G1 X10 E1.75
"""


def assert_same_path(a, b):
    np.testing.assert_allclose(a.times, b.times, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.positions, b.positions, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.filament, b.filament, rtol=1e-12, atol=1e-15)


def test_absolute_and_relative_modes_give_the_same_path():
    a, r = parse_gcode(ABSOLUTE), parse_gcode(RELATIVE)
    assert_same_path(a, r)
    np.testing.assert_allclose(a.positions[-1], [0.020, 0.010, 0.0004], rtol=1e-12)
    # M83 (relative E only) with absolute XYZ is the same path again
    mixed = ABSOLUTE.replace("M82", "M83").replace("E3.0", "E1.5").replace(
        "E4.5", "E1.5").replace("E6.25", "E1.75")
    assert_same_path(a, parse_gcode(mixed))


def test_durations_come_from_the_feed_rate_in_mm_per_min():
    path = parse_gcode(ABSOLUTE)
    seg = path.segments(1.75e-3)
    # (0,0,0) -> (10, 0, 0.2) mm at 600 mm/min = 10 mm/s
    assert seg[0].duration == pytest.approx(math.hypot(10, 0.2) / 10, rel=1e-12)
    assert seg[1].duration == pytest.approx(1.0, rel=1e-12)  # 10 mm at 10 mm/s
    assert seg[3].duration == pytest.approx(0.5, rel=1e-12)  # F1200
    assert seg[3].line == 6 and seg[0].volume == 0.0 and seg[1].volume == pytest.approx(1.5e-3 * AREA, rel=1e-12)
    assert path.layers == pytest.approx((0.0002, 0.0004))


def test_total_extruded_volume_is_the_sum_of_E_times_filament_area():
    path = parse_gcode(RELATIVE)
    total = (1.5 + 1.5 + 1.5 + 1.75) * 1e-3 * AREA
    assert path.extruded_volume(1.75e-3) == pytest.approx(total, rel=1e-12)
    assert sum(s.volume for s in path.segments(1.75e-3)) == pytest.approx(total, rel=1e-12)


def test_inches_are_converted():
    inch = parse_gcode(ABSOLUTE.replace("G21", "G20"))
    mm = parse_gcode(ABSOLUTE)
    np.testing.assert_allclose(inch.positions, 25.4 * mm.positions, rtol=1e-12)
    np.testing.assert_allclose(inch.filament, 25.4 * mm.filament, rtol=1e-12)
    np.testing.assert_allclose(inch.times, mm.times, rtol=1e-12)  # F is in inch/min too


def test_g92_resets_extrusion_and_redefines_coordinates():
    text = """
    G1 F600 X10 E2
    G92 E0
    G1 X20 E1
    G92 X0
    G1 X5 E2
    G92
    G1 Y1
    """
    path = parse_gcode(text)
    np.testing.assert_allclose(path.positions[:, 0], [0.0, 0.010, 0.020, 0.025, 0.025], atol=1e-15)
    np.testing.assert_allclose(path.filament, [0.0, 0.002, 0.003, 0.004, 0.004], atol=1e-15)
    np.testing.assert_allclose(path.positions[-1], [0.025, 0.001, 0.0], atol=1e-15)


def test_retraction_emits_nothing_and_unretracting_only_refills():
    text = """
    M83
    G1 F600 X10 E2
    G1 E-0.8
    G0 X20
    G1 E0.8
    G1 X30 E1
    """
    path = parse_gcode(text)
    seg = path.segments(1.75e-3)
    assert [s.volume > 0 for s in seg] == [True, False, False, False, True]
    assert path.extruded_volume(1.75e-3) == pytest.approx(3e-3 * AREA, rel=1e-12)
    assert seg[1].duration == pytest.approx(0.08)  # an E-only move runs the E axis at F


def test_comments_line_numbers_and_checksums():
    text = "N1 G1 F600 X1 (go) Y2 ; to (1, 2)\nN2 G1X3Y4E1*57\n; only a comment\n(G1 X100)\n"
    path = parse_gcode(text)
    np.testing.assert_allclose(path.positions[1:] * 1e3, [[1, 2, 0], [3, 4, 0]], rtol=1e-12)
    assert path.filament[-1] == pytest.approx(1e-3)


def test_modal_motion_repeats_the_last_move():
    assert_same_path(parse_gcode("G1 F600 X1\nX2 E1\n"), parse_gcode("G1 F600 X1\nG1 X2 E1\n"))


def test_unknown_commands_are_counted_not_errors(tmp_path):
    text = ("G28\nM104 S200\nM109 S210\nM140 S60\nM190 S60\nM106 S255\nM107\nM117 Printing now!\nT0\n"
            "G1 F600 X1 E1\nG2 X2 Y0 I1 J0\n")
    path = parse_gcode(text, "p.gcode")
    # the temperature and fan commands are documented no-ops, neither ignored nor counted
    assert dict(path.ignored) == {"G28": 1, "M117": 1, "T0": 1, "G2": 1}
    assert "ignored 4 command(s)" in ignored_summary(path) and "G28 (1)" in ignored_summary(path)
    assert ignored_summary(parse_gcode(ABSOLUTE)) is None


@pytest.mark.parametrize("bad, message", [
    ("G1 X1.2.3", "malformed number in 'X1.2.3'"),
    ("G1 Xabc", "malformed number in 'Xabc'"),
    ("G1 X1 (open comment", "unclosed"),
    ("G1 X1 F-5", "feed rate F = -5"),
    ("G1 X1 # 2", "unexpected '#'"),
])
def test_malformed_input_names_file_and_line(tmp_path, bad, message):
    path = tmp_path / "bad.gcode"
    path.write_text(f"G21\nG1 F600 X0\n{bad}\n")
    with pytest.raises(InputError, match=r"bad\.gcode:3: ") as err:
        read_gcode(path)
    assert message in str(err.value)


def test_a_move_needs_a_feed_rate_and_a_file_must_exist(tmp_path):
    with pytest.raises(InputError, match="<gcode>:1: G1 move before any feed rate"):
        parse_gcode("G1 X1 E1")
    with pytest.raises(InputError, match="nope.gcode"):
        read_gcode(tmp_path / "nope.gcode")
