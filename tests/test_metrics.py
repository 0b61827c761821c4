"""The one drive-off metrics function, on synthetic traces with known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from driveoff_sim.metrics import METRIC_NAMES, driveoff_metrics
from psychodrive.errors import InputError


def ramp_trace(a_max=3.0, jerk=5.0, delay=0.25, t_lock=1.5, dt=1e-3, ripple=0.0):
    """Pedal step at 0, acceleration ramp after ``delay`` to a plateau, drop at lock-up."""
    t = np.arange(0.0, max(2.5, t_lock + 1.0), dt)
    a = np.clip(jerk * (t - delay), 0.0, a_max)
    a = np.where(t > t_lock, 0.8 * a_max, a)
    a = a + ripple * np.sin(2 * np.pi * 200 * t)
    v = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(t))])
    n_e = np.full_like(t, 1000.0)
    n_c = np.minimum(1000.0 * t / t_lock, 1000.0)
    n_e = np.where(t > t_lock, n_c, n_e)
    return pd.DataFrame(
        {
            "time_s": t,
            "app_pct": np.where(t >= 0.0, 40.0, 0.0),
            "acceleration_mps2": a,
            "speed_mps": v,
            "engine_speed_rpm": n_e,
            "clutch_speed_rpm": n_c,
            "clutch_torque_Nm": np.where(t <= t_lock, 80.0, 0.0),
            "fuel_flow_gps": np.full_like(t, 0.5),
        }
    )


def test_known_ramp():
    m = driveoff_metrics(ramp_trace())
    assert set(m) == set(METRIC_NAMES)
    assert m["max_acceleration_mps2"] == pytest.approx(3.0, rel=1e-3)
    assert m["mean_jerk_mps3"] == pytest.approx(5.0, rel=1e-3)
    assert m["response_time_ms"] == pytest.approx((0.25 + 0.15 * 3.0 / 5.0) * 1e3, abs=1.5)
    # lock-up = first sample within the 10 rpm tolerance: 1.5 s * (1 - 10/1000)
    assert m["duration_s"] == pytest.approx(1.5 * 0.99, abs=1.5e-3)
    # heat: constant torque, slip falling linearly from 1000 rpm to 0 -> T * dw0 * t / 2
    assert m["heat_J"] == pytest.approx(80.0 * 1000 * np.pi / 30 * 1.5 / 2, rel=2e-3)
    assert m["mean_clutch_torque_Nm"] == pytest.approx(80.0, rel=1e-3)
    assert m["fuel_g"] == pytest.approx(0.5 * 1.485, rel=2e-3)
    v_end = m["velocity_after_mps"]
    assert m["overall_efficiency_pct"] == pytest.approx(
        100 * 0.5 * 1620 * v_end**2 / (0.5 * 1.485 * 43000), rel=3e-3
    )
    assert np.isnan(m["max_em_torque_Nm"]) and np.isnan(m["electric_energy_J"])


def test_ripple_is_not_a_local_maximum():
    m = driveoff_metrics(ramp_trace(ripple=0.03))
    assert m["max_acceleration_mps2"] == pytest.approx(3.0, rel=0.02)
    assert m["mean_jerk_mps3"] == pytest.approx(5.0, rel=0.03)


def test_first_local_maximum_not_the_global_one():
    df = ramp_trace()
    t = df["time_s"].to_numpy()
    # a hump to 2 m/s2 at 0.5 s that falls back to 1.5, then the ramp to 3 at lock-up
    a = np.interp(t, [0, 0.1, 0.5, 0.7, 1.4, 1.5, 2.5], [0, 0, 2.0, 1.5, 3.0, 2.4, 2.4])
    df["acceleration_mps2"] = a
    m = driveoff_metrics(df)
    assert m["max_acceleration_mps2"] == pytest.approx(2.0, rel=0.02)


def test_plateau_and_flare():
    df = ramp_trace()
    t = df["time_s"].to_numpy()
    n = np.interp(t, [0, 0.3, 0.6, 1.5], [800, 1400, 1200, 1350])
    df["engine_speed_rpm"] = n
    df["clutch_speed_rpm"] = np.minimum(1350 * t / 1.5, n)
    m = driveoff_metrics(df)
    assert m["engine_speed_flare_rpm"] == pytest.approx(200.0, abs=2.0)
    assert m["engine_speed_plateau_rpm"] == pytest.approx(1200.0, abs=2.0)
    # monotonic rise: the plateau is the knee, no flare
    df["engine_speed_rpm"] = np.interp(t, [0, 0.3, 1.5], [800, 1200, 1260])
    df["clutch_speed_rpm"] = np.minimum(1260 * t / 1.5, df["engine_speed_rpm"])
    m = driveoff_metrics(df)
    assert m["engine_speed_flare_rpm"] == 0.0
    assert 1150 <= m["engine_speed_plateau_rpm"] <= 1210


def test_minimal_trace_without_optional_columns():
    df = ramp_trace()[["time_s", "acceleration_mps2"]]
    m = driveoff_metrics(df)
    assert np.isnan(m["duration_s"]) and np.isnan(m["heat_J"])
    assert m["max_acceleration_mps2"] == pytest.approx(3.0, rel=1e-3)
    # velocity from the integrated acceleration over the whole trace
    assert m["velocity_after_mps"] > 0


@settings(max_examples=30, deadline=None)
@given(st.floats(0.3, 5.0), st.floats(0.5, 25.0), st.floats(0.0, 0.6))
def test_mean_jerk_recovered_for_any_ramp(a_max, jerk, delay):
    t_lock = delay + a_max / jerk + 0.5
    m = driveoff_metrics(ramp_trace(a_max, jerk, delay, t_lock))
    assert m["mean_jerk_mps3"] == pytest.approx(jerk, rel=0.02)
    assert m["max_acceleration_mps2"] == pytest.approx(a_max, rel=0.01)


def test_pedal_step_detected_from_the_pedal_column():
    df = ramp_trace()
    df["time_s"] = df["time_s"] + 2.0
    pre = pd.DataFrame({c: [0.0] * 5 for c in df.columns})
    pre["time_s"] = np.linspace(0.0, 1.9, 5)
    pre["engine_speed_rpm"] = 1000.0
    df = pd.concat([pre, df], ignore_index=True)
    df.loc[df["time_s"] < 2.0, "app_pct"] = 0.0
    m = driveoff_metrics(df)
    assert m["duration_s"] == pytest.approx(1.5 * 0.99, abs=1.5e-3)
    assert m["response_time_ms"] == pytest.approx(340.0, abs=1.5)


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda d: d.drop(columns=["acceleration_mps2"]), "missing column 'acceleration_mps2'"),
        (
            lambda d: d.assign(
                acceleration_mps2=d["acceleration_mps2"].astype(object).where(d.index != 7, "x")
            ),
            "row 9",
        ),
        (
            lambda d: d.assign(acceleration_mps2=d["acceleration_mps2"].where(d.index != 4)),
            "row 6: expected a finite number, got an empty or NaN cell",
        ),
        (
            lambda d: d.assign(speed_mps=d["speed_mps"].where(d.index != 4, np.inf)),
            "column 'speed_mps', row 6: expected a finite number, got inf",
        ),
        (lambda d: d.assign(time_s=d["time_s"].where(d.index != 10, 0.0)), "time must increase"),
        (lambda d: d.head(3), "at least 5 samples"),
        # times in ms or µs (review: duration 1590 s, efficiency 1.3e7 %)
        (lambda d: d.assign(time_s=d["time_s"] * 1000.0), "are the times in seconds?"),
        (lambda d: d.assign(time_s=d["time_s"] * 1e-6), "are the times in seconds?"),
        (lambda d: d.assign(acceleration_mps2=-1.0), "never becomes positive"),
        (lambda d: d.assign(app_pct=0.0), "no pedal step"),
        # 1e308 rpm gave heat_J inf with an overflow warning, exit 0 (fuzz review)
        (
            lambda d: d.assign(engine_speed_rpm=d["engine_speed_rpm"].where(d.index != 49, 1e308)),
            "column 'engine_speed_rpm', row 51: 1e+308 rpm is outside the plausible range",
        ),
        (
            lambda d: d.assign(clutch_speed_rpm=d["clutch_speed_rpm"].where(d.index != 3, -1e308)),
            "column 'clutch_speed_rpm', row 5: -1e+308 rpm",
        ),
        (lambda d: d.assign(acceleration_mps2=d["acceleration_mps2"] * 1e3), "plausible range"),
    ],
)
def test_unusable_traces_are_clear_errors(mutate, needle):
    with pytest.raises(InputError, match="trace") as err:
        driveoff_metrics(mutate(ramp_trace()))
    assert needle in str(err.value)


def test_simulated_trace_csv_round_trip(tmp_path):
    from driveoff_sim.experiments import simulate_driveoff

    r = simulate_driveoff(30.0, False)
    f = tmp_path / "t.csv"
    r.trace.iloc[::10].to_csv(f, index=False)
    m = driveoff_metrics(pd.read_csv(f))
    for k in ("max_acceleration_mps2", "duration_s", "heat_J", "fuel_g", "velocity_after_mps"):
        assert m[k] == pytest.approx(r.metrics[k], rel=0.03), k


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=3, max_size=40), st.floats(0.01, 3.0))
def test_first_peak_matches_scipy(ys, prom):
    from scipy.signal import find_peaks

    from driveoff_sim.metrics import first_peak

    y = np.round(np.array(ys), 2)
    peaks, _ = find_peaks(y, prominence=prom)
    assert first_peak(y, prom) == (int(peaks[0]) if peaks.size else -1)


@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3)),
            st.one_of(st.floats(-10, 10), st.floats(allow_nan=True), st.text(max_size=3)),
        ),
        min_size=0,
        max_size=30,
    )
)
def test_arbitrary_input_either_works_or_is_an_input_error(rows):
    df = pd.DataFrame(rows, columns=["time_s", "acceleration_mps2"])
    try:
        m = driveoff_metrics(df)
    except InputError as exc:
        assert "trace" in str(exc)
    else:
        assert set(m) == set(METRIC_NAMES)


def test_a_repeated_time_names_the_file_line(tmp_path):
    """Review: with a blank line above it, a repeated time on line 6 was reported as row 5."""
    from driveoff_sim.metrics import read_trace_csv

    f = tmp_path / "t.csv"
    f.write_text("time_s,acceleration_mps2\n0,0\n\n0.01,1\n0.02,2\n0.02,1\n0.04,0\n0.05,0\n")
    with pytest.raises(InputError, match=r"column 'time_s', row 6: time must increase"):
        driveoff_metrics(read_trace_csv(str(f)), source=str(f))


def test_a_trace_at_the_median_step_bounds_is_accepted():
    """Review: a 100 kHz trace starting at 5 s has a float median step of 9.9999999996e-06
    and was refused as 'expected 1e-05 to 0.5 s'."""
    for t in (5.0 + np.arange(20000) / 1e5, np.arange(40) * 0.5):
        a = np.clip(np.sin(np.pi * (t - t[0]) / (t[-1] - t[0])), 0.0, None) * 3.0
        m = driveoff_metrics(pd.DataFrame({"time_s": t, "acceleration_mps2": a}))
        assert np.isfinite(m["max_acceleration_mps2"])


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.05, 0.1])
def test_a_flat_rise_keeps_its_response_time_at_any_sampling(dt):
    """Diff review: the downhill baseline (first sample after the step at the 15 % level)
    caught a flat drive-off sampled at 0.1 s, whose first sample already holds the
    driveline's rise: its response time moved from 90 to 175 ms. The baseline applies only
    within 5 ms of the step. 0 -> 3 m/s^2 over 0.6 s: 15 % at 90 ms."""
    import numpy as np

    from driveoff_sim.metrics import driveoff_metrics

    t = np.arange(0, 3.0, dt)
    a = np.clip(t / 0.6, 0, 1) * 3.0
    a = np.where(t > 1.5, 3.0 - (t - 1.5), a)
    m = driveoff_metrics({"time_s": t, "acceleration_mps2": a})
    assert m["response_time_ms"] == pytest.approx(90.0, abs=1e-6)


def test_the_5_ms_downhill_rule_does_not_depend_on_float_rounding_of_the_step():
    """Quick review: a 200 Hz trace's step is 0.0049999... or 0.0050000...044 s depending on
    where the pedal step falls, and the rule applied to every other start (response time
    95 ms or 0 ms). Every start gives the same metrics."""
    import numpy as np
    import pandas as pd

    from driveoff_sim.metrics import driveoff_metrics

    t = np.round(np.arange(0, 3, 0.005), 3)
    got = set()
    for i0 in (20, 21, 23, 24):
        a = np.where(t < t[i0], 1.0, 1.0 + 2.0 * np.clip((t - t[i0] - 0.05) / 0.3, 0, 1))
        a = np.where(t > t[i0] + 0.8, 3.0 - 2.0 * np.clip((t - t[i0] - 0.8) / 0.3, 0, 1), a)
        app = np.where(t >= t[i0], 30.0, 0.0)
        m = driveoff_metrics(pd.DataFrame({"time_s": t, "acceleration_mps2": a, "app_pct": app}))
        got.add((round(m["response_time_ms"], 6), round(m["mean_jerk_mps3"], 6)))
    assert got == {(95.0, round(2.0 / 0.3, 6))}


# ------------------------------------------------------------- measured (noisy) traces


@pytest.fixture(scope="module")
def driveoff_20_at_100hz():
    """The simulator's 20 % APP drive-off without EM resampled to 100 Hz, and its
    metrics at 1 ms (the clean reference)."""
    from driveoff_sim.experiments import simulate_driveoff

    do = simulate_driveoff(20.0, False)
    return do.trace.iloc[::10].reset_index(drop=True), do.metrics


def _noisy(trace: pd.DataFrame, sd: float, seed: int) -> pd.DataFrame:
    out = trace.copy()
    rng = np.random.default_rng(seed)
    out["acceleration_mps2"] = out["acceleration_mps2"] + rng.normal(0.0, sd, len(out))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_accelerometer_noise_does_not_make_a_noise_peak_the_first_maximum(
    driveoff_20_at_100hz, seed
):
    """0.05 m/s^2 of white noise at 100 Hz (an accelerometer's): a noise peak before the
    rise had been the "first local maximum" (0.17 instead of 1.10 m/s^2, mean jerk NaN);
    the prominence now also counts the noise. The raw maximum stays biased up by the noise
    (about 2 sigma), and --lowpass-hz removes most of that."""
    tr, clean = driveoff_20_at_100hz
    noisy = _noisy(tr, 0.05, seed)
    m = driveoff_metrics(noisy)
    a0 = clean["max_acceleration_mps2"]
    assert a0 - 0.02 < m["max_acceleration_mps2"] < a0 + 0.2
    assert m["mean_jerk_mps3"] == pytest.approx(clean["mean_jerk_mps3"], rel=0.15)
    f = driveoff_metrics(noisy, lowpass_hz=10.0)
    assert f["max_acceleration_mps2"] == pytest.approx(a0, abs=0.07)
    assert f["mean_jerk_mps3"] == pytest.approx(clean["mean_jerk_mps3"], rel=0.1)
    assert f["response_time_ms"] == pytest.approx(clean["response_time_ms"], abs=60.0)


def test_noise_estimate_and_the_filter():
    """acceleration_noise recovers the σ of white noise on a ramp-and-plateau signal and is
    ~0 on the clean signal; lowpass passes 1 Hz, stops 40 Hz, without phase shift."""
    from driveoff_sim.metrics import acceleration_noise, lowpass

    t = np.arange(0.0, 5.0, 0.01)
    sig = np.clip(2.0 * (t - 0.5), 0.0, 3.0)
    rng = np.random.default_rng(5)
    for sd in (0.02, 0.1):
        assert acceleration_noise(sig + rng.normal(0, sd, t.size), 5) == pytest.approx(sd, rel=0.12)
    assert acceleration_noise(sig, 5) < 1e-9
    assert acceleration_noise(sig + rng.normal(0, 0.1, t.size), 1) == 0.0  # too coarse to tell
    t = np.arange(0.0, 4.0, 0.001)
    slow = np.sin(2 * np.pi * 1.0 * t)
    fast = np.sin(2 * np.pi * 40.0 * t)
    y = lowpass(t, slow + fast, 10.0)
    mid = slice(1000, 3000)
    assert np.max(np.abs(y[mid] - slow[mid])) < 0.03  # 1 Hz through, 40 Hz < 3 %
    # an uneven grid gives the same result (interpolated onto the median step and back)
    t2 = np.sort(np.concatenate([t, t[:-1] + 0.0004]))
    y2 = lowpass(t2, np.interp(t2, t, slow + fast), 10.0)
    assert np.max(np.abs(np.interp(t[mid], t2, y2) - slow[mid])) < 0.06
    with pytest.raises(InputError, match=r"--lowpass-hz 600: expected a cut-off in \(0, 500\) Hz"):
        lowpass(t, slow, 600.0)
    with pytest.raises(InputError, match="at least 10 samples"):
        lowpass(t[:5], slow[:5], 10.0)


def test_cli_metrics_notes_noise_and_filters_it(tmp_path, driveoff_20_at_100hz, capsys):
    from driveoff_sim.cli import main

    tr, clean = driveoff_20_at_100hz
    f = tmp_path / "measured.csv"
    _noisy(tr, 0.05, 0).to_csv(f, index=False)
    main(["metrics", str(f), "--out", str(tmp_path / "raw.json")])
    err = " ".join(capsys.readouterr().err.split())
    assert "sample noise of σ ≈ 0.05" in err and "--lowpass-hz 10" in err
    main(["metrics", str(f), "--lowpass-hz", "10", "--out", str(tmp_path / "f.json")])
    assert "sample noise" not in capsys.readouterr().err
    import json

    m = json.loads((tmp_path / "f.json").read_text())
    assert m["max_acceleration_mps2"] == pytest.approx(clean["max_acceleration_mps2"], abs=0.07)
    # the clean trace gets no note
    g = tmp_path / "clean.csv"
    tr.to_csv(g, index=False)
    main(["metrics", str(g)])
    assert "sample noise" not in capsys.readouterr().err
    for bad, msg in (
        ("-1", "expected a cut-off of at least 1 Hz"),
        ("0.01", "at least 1 Hz"),
        ("60", "below half the sample rate"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["metrics", str(f), "--lowpass-hz", bad, "--out", str(tmp_path / "x.json")])
        assert exc.value.code == 2 and msg in " ".join(capsys.readouterr().err.split())
        assert not (tmp_path / "x.json").exists()


def test_a_logger_clock_in_unix_time_gives_the_same_metrics():
    """Absolute time stamps are fine (the trace bounds had refused 1.7e9 s; diff review)."""
    tr = ramp_trace(dt=1e-3)
    m0 = driveoff_metrics(tr)
    m1 = driveoff_metrics(tr.assign(time_s=tr["time_s"] + 1.7e9))
    for k in ("max_acceleration_mps2", "mean_jerk_mps3", "response_time_ms", "duration_s"):
        assert m1[k] == pytest.approx(m0[k], rel=1e-3, abs=1e-3), k


@pytest.mark.parametrize("mass", ["999999", "1e-300", "99"])
def test_cli_metrics_mass_is_a_road_vehicle_s(tmp_path, capsys, mass):
    """999999 kg gave an overall efficiency of 13151 % (options review)."""
    from driveoff_sim.cli import main

    f = tmp_path / "t.csv"
    ramp_trace().to_csv(f, index=False)
    with pytest.raises(SystemExit) as exc:
        main(["metrics", str(f), "--mass-kg", mass])
    assert exc.value.code == 2
    assert "--mass-kg: expected a vehicle mass in [100, 1e5] kg" in capsys.readouterr().err
