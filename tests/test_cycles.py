"""Cycles: packaged WLTC 3b against the published figures, the urban slice, CSV validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED, PUBLISHED_PATH, SHARED
from driveoff_sim import cycles
from psychodrive.errors import InputError


def test_wltc3b_matches_published_figures():
    c = cycles.wltc3b()
    pub = PUBLISHED["wltc_class3b"]
    assert c.duration_s == pub["duration_s"]
    # the trace is 1 Hz; the rectangle sum and the trapezoid agree (ends are at standstill)
    assert abs(c.distance_m - pub["distance_m"]) < 1.0
    assert abs(c.speed_mps.max() * 3.6 - pub["max_speed_kmh"]) < 0.05
    v = c.speed_mps
    central = (v[2:] - v[:-2]) / 2.0  # central difference, as in the provenance note
    assert abs(central.max() - pub["max_acc_mps2"]) < 0.01
    assert abs(central.min() - pub["min_acc_mps2"]) < 0.01
    # stop time: samples at standstill in the 1 Hz trace (242 s published)
    stop_s = np.sum(v[1:] == 0.0)
    assert abs(stop_s - pub["stop_time_s"]) <= 10


@pytest.mark.skipif(not SHARED.is_dir(), reason="no shared/ folder beside the checkout")
def test_packaged_copy_is_identical_to_shared():
    from importlib import resources

    pkg = (resources.files("driveoff_sim") / "data" / "wltc_class3b.csv").read_bytes()
    assert pkg == (SHARED / "data" / "wltc_class3b.csv").read_bytes()


@pytest.mark.skipif(not SHARED.is_dir(), reason="no shared/ folder beside the checkout")
def test_published_copy_is_identical_to_shared():
    assert PUBLISHED_PATH.read_bytes() == (SHARED / "reference" / "published.json").read_bytes()


def test_urban_slice_definition():
    u = cycles.urban()
    assert u.time_s[0] == 0.0
    assert u.duration_s == cycles.URBAN_SLICE_S[1] - cycles.URBAN_SLICE_S[0]
    assert 1400.0 < u.distance_m < 1650.0  # "about 1.5 km"
    assert u.speed_mps[0] == 0.0
    assert len(u.drive_off_times_s()) == 1  # exactly one drive-off
    # several decelerations: count contiguous braking segments with dv < -0.3 m/s per sample
    dec = np.diff(u.speed_mps) < -0.3
    n_dec = int(np.sum(dec[1:] & ~dec[:-1]) + dec[0])
    assert n_dec >= 4


def test_wltc_drive_offs():
    c = cycles.wltc3b()
    t = c.drive_off_times_s()
    assert list(t) == [11, 137, 391, 511, 532, 600, 1026, 1478]


def test_constant_acceleration_run():
    c = cycles.constant_acceleration(0.4, 30.0)
    a = np.diff(c.speed_mps) / np.diff(c.time_s)
    assert np.isclose(a.max(), 0.4)
    assert c.speed_mps.max() == pytest.approx(30.0)
    with pytest.raises(InputError, match="--acc"):
        cycles.constant_acceleration(-1.0)


def _write(tmp_path, text):
    p = tmp_path / "cyc.csv"
    p.write_text(text)
    return p


def test_csv_round_trip_kmh_and_grade(tmp_path):
    p = _write(tmp_path, "time_s,speed_kmh,grade_pct\n0,0,0\n1,3.6,1.5\n2,7.2,2\n")
    c = cycles.load_cycle_csv(p)
    assert np.allclose(c.speed_mps, [0, 1, 2])
    assert np.allclose(c.grade_pct, [0, 1.5, 2])
    assert c.distance_m == pytest.approx(2.0)
    p2 = _write(tmp_path, "time_s,speed_mps\n0,0\n1,1\n")
    assert np.allclose(cycles.get_cycle(str(p2)).speed_mps, [0, 1])


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("time_s,speed_kmh\n0,0\n0,1\n", "row 3, column time_s: time must increase"),
        (
            "time_s,speed_kmh\n0,0\n1,-2\n",
            "row 3, column speed_kmh: expected a non-negative speed, got -2$",
        ),
        (
            "time_s,speed_kmh\n0,0\n1,\n",
            "row 3, column speed_kmh: expected a number, got an empty cell",
        ),
        ("time_s,speed_kmh\n0,0\n60,5\n", "gap of 60 s"),
        ("time_s,speed\n0,0\n1,1\n", "exactly one of the columns speed_kmh or speed_mps"),
        ("speed_kmh\n0\n", "missing column time_s"),
        ("time_s,speed_kmh,speed_kmh\n0,0,0\n1,1,1\n", "row 1: duplicate column"),
        ("time_s,speed_mps\n0,0\n1,abc\n", "row 3, column speed_mps: expected a number, got 'abc'"),
        # blank lines are skipped but rows keep their file line numbers
        (
            "time_s,speed_kmh\n0,0\n\n\n1,5\n2,-3\n",
            "row 6, column speed_kmh: expected a non-negative speed, got -3$",
        ),
        ("time_s,speed_kmh\n0,0\n\n1,x\n", "row 4, column speed_kmh: expected a number, got 'x'"),
        ("time_s,speed_kmh\n0,0\n\n0,1\n", "row 4, column time_s: time must increase"),
        # a row with a field too many after the second row: pandas' "C error: Expected 2
        # fields in line 4, saw 3" (re-check finding)
        ("time_s,speed_kmh\n0,0\n1,2\n2,3,4\n", "row 4: 3 fields, but the header .row 1. names 2"),
        ("time_s,speed_kmh\n0,0\n1,2,5\n2,3\n", "row 3: 3 fields, but the header .row 1. names 2"),
        ("time_s,speed_kmh\n0,0\n1,nan\n", "row 3, column speed_kmh: expected a number, got 'nan'"),
        # a 100 kB cell is shown cut, not in full (re-check finding)
        (
            "time_s,speed_kmh\n0,0\n1," + "x" * 100000 + "\n",
            r"got 'x{40}'… \(100000 characters\)$",
        ),
    ],
)
def test_csv_errors_name_row_and_column(tmp_path, text, pattern):
    p = _write(tmp_path, text)
    with pytest.raises(InputError, match=pattern):
        cycles.load_cycle_csv(p)


def test_unknown_cycle_name():
    with pytest.raises(InputError, match="expected 'wltc3b', 'urban'"):
        cycles.get_cycle("nedc")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.05, 5.0), min_size=1, max_size=30),
    st.lists(st.floats(0.0, 60.0), min_size=31, max_size=31),
)
def test_valid_arrays_always_accepted_and_distance_is_trapezoid(steps, speeds):
    t = np.concatenate([[0.0], np.cumsum(steps)])
    v = np.asarray(speeds[: t.size])
    c = cycles.cycle_from_arrays("x", t + 5.0, v)
    assert c.time_s[0] == 0.0
    expected = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
    assert c.distance_m == pytest.approx(expected, rel=1e-12, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 40.0), min_size=3, max_size=20),
    st.integers(0, 19),
    st.floats(-100.0, -1e-6),
)
def test_a_negative_speed_anywhere_is_rejected_with_its_row(speeds, pos, neg):
    v = np.asarray(speeds)
    k = pos % v.size
    v[k] = neg
    with pytest.raises(InputError, match=f"row {k + 1}, column speed"):
        cycles.cycle_from_arrays("x", np.arange(v.size, dtype=float), v)


def test_cycle_argument_errors_for_folders_and_empty_names(tmp_path):
    (tmp_path / "trace.csv").mkdir()
    with pytest.raises(InputError, match="is a folder; expected a cycle CSV file"):
        cycles.get_cycle(str(tmp_path / "trace.csv"))
    with pytest.raises(InputError, match="is a folder"):
        cycles.get_cycle(str(tmp_path))
    with pytest.raises(InputError, match="cycle '': expected 'wltc3b', 'urban'"):
        cycles.get_cycle("")


def test_blank_lines_above_the_header_are_skipped_and_counted(tmp_path):
    p = _write(tmp_path, "\n\ntime_s,speed_kmh\n0,0\n1,2\n2,3\n")
    c = cycles.load_cycle_csv(p)
    assert np.allclose(c.speed_mps * 3.6, [0, 2, 3])
    p = _write(tmp_path, "\n \ntime_s,speed_kmh\n0,0\n1,-2\n")
    with pytest.raises(InputError, match="row 5, column speed_kmh"):
        cycles.load_cycle_csv(p)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        # a grade column under another name was ignored: the road was flat, 4x less fuel
        (
            "time_s,speed_kmh,grade\n0,0,25\n1,5,25\n",
            r"column 'grade': expected the name grade_pct",
        ),
        (
            "time_s,speed_kmh,Grade_pct\n0,0,25\n1,5,25\n",
            r"column 'Grade_pct': expected .*grade_pct",
        ),
        ("time_s,speed_kmh,slope_pct\n0,0,5\n1,5,5\n", r"column 'slope_pct': expected .*grade_pct"),
        (
            "time_s,speed_kmh,road_grade_deg\n0,0,5\n1,5,5\n",
            r"'road_grade_deg': expected .*grade_pct",
        ),
        ("Time_s,speed_kmh\n0,0\n1,5\n", r"column 'Time_s': expected the name time_s"),
        ("time_s,Speed_kmh\n0,0\n1,5\n", r"column 'Speed_kmh': expected the name speed_kmh"),
        # no header row: 'duplicate column(s) 0'
        ("0,0\n1,5\n2,0\n", r"row 1 holds numbers \(0, 0\), not column names"),
        ("0,0.5\n1,5\n", r"row 1 holds numbers"),
        # limits named in the file's units, with the digits that break them
        ("time_s,speed_mps\n0,0\n1,100\n", r"row 3, column speed_mps: 100 m/s exceeds 69.4 m/s"),
        ("time_s,speed_kmh\n0,0\n1,250.00001\n", r"250.00001 km/h exceeds 250 km/h"),
        ("time_s,speed_kmh\n0,0\n10.000001,5\n", r"gap of 10.000001 s"),
        ("time_s,speed_kmh,grade_pct\n0,0,0\n1,5,30.00001\n", r"30.00001 % outside ±30 %"),
        # a 150 ns cycle ran and wrote a one-row trace
        ("time_s,speed_kmh\n0,0\n1e-7,5\n1.5e-7,0\n", r"row 3, column time_s: step of 1e-07 s"),
        # in a ';' export, 12.000 is twelve thousand as much as twelve
        ("time_s;speed_kmh\n0;0\n1;12.000\n2;0\n", r"row 3, column 'speed_kmh': '12.000'"),
    ],
)
def test_csv_near_miss_columns_headers_and_limits(tmp_path, text, pattern):
    p = _write(tmp_path, text)
    with pytest.raises(InputError, match=pattern):
        cycles.load_cycle_csv(p)


@pytest.mark.parametrize(
    ("text", "speeds_kmh"),
    [
        # another decimal in the file decides the mark; a leading 0 is no thousands group
        ("time_s;speed_kmh\n0;0\n1;12.000\n2;12.5\n", [0.0, 12.0, 12.5]),
        ("time_s;speed_kmh\n0;0\n1;0.125\n", [0.0, 0.125]),
        # other columns are ignored, a grade column named grade_pct is used
        ("time_s,speed_kmh,note,grade_pct\n0,0,a,1\n1,3.6,b,2\n", [0.0, 3.6]),
        ("time_s,speed_kmh,upgrade_flag\n0,0,1\n1,3.6,0\n", [0.0, 3.6]),
        # columns that mention a grade but are not one (review finding: they were refused)
        ("time_s,speed_kmh,grade_source\n0,0,x\n1,3.6,y\n", [0.0, 3.6]),
        ("time_s,speed_kmh,downhill_grade_pct\n0,0,1\n1,3.6,2\n", [0.0, 3.6]),
    ],
)
def test_csv_that_is_not_ambiguous_still_reads(tmp_path, text, speeds_kmh):
    c = cycles.load_cycle_csv(_write(tmp_path, text))
    assert np.allclose(c.speed_mps * 3.6, speeds_kmh)


def test_float_noise_in_a_cycle_file_changes_nothing(tmp_path):
    """Review: the same cycle with times from a cumulative sum of 0.001 s (written with 17
    digits: 1.9999999999999996 for 2) started its drive-off one coarse step early, while
    the car stood, and changed the fuel; times are read to 1 ns, speeds below 1 nm/s are 0."""
    import pandas as pd

    from driveoff_sim import cycle_sim

    n = 12001
    t_exact = np.arange(n) * 0.001
    t_noisy = np.cumsum(np.r_[0.0, np.full(n - 1, 0.001)])
    assert np.abs(t_noisy - t_exact).max() > 0.0
    v = np.clip((t_exact - 2.0) * 3.0, 0.0, 15.0) * 3.6
    v[t_exact > 8.0] = np.clip(15.0 * 3.6 - (t_exact[t_exact > 8.0] - 8.0) * 10.8, 0.0, None)
    runs = []
    for name, t, vv in (("a", t_exact, v), ("b", t_noisy, np.where(v == 0, 1e-13, v))):
        f = tmp_path / f"{name}.csv"
        pd.DataFrame({"time_s": [repr(float(x)) for x in t], "speed_kmh": vv}).to_csv(
            f, index=False
        )
        c = cycles.load_cycle_csv(f)
        runs.append((c, cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="conventional"))))
    (ca, ra), (cb, rb) = runs
    np.testing.assert_array_equal(ca.time_s, cb.time_s)
    np.testing.assert_array_equal(ca.speed_mps, cb.speed_mps)
    assert ra.summary["fuel_g"] == rb.summary["fuel_g"]
    assert ra.driveoffs.time_s.tolist() == rb.driveoffs.time_s.tolist()
