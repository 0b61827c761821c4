"""Replication of the drive-offs of thesis 5.1 (Tables 5.1 and 5.3) and numerical checks.

The engine, motor, battery and controller maps are reconstructed, so the targets are
bands around the published values (issue 7).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from _paths import PUBLISHED
from driveoff_sim import experiments as E
from driveoff_sim import kernel as K
from driveoff_sim.experiments import simulate_driveoff, sweep
from driveoff_sim.metrics import METRIC_NAMES
from psychodrive.errors import PsychodriveError

T1 = PUBLISHED["table_5_1_drive_offs"]
T3 = PUBLISHED["table_5_3_clutch_thermal"]
APPS = (10.0, 20.0, 30.0, 40.0, 50.0)


@pytest.fixture(scope="module")
def runs():
    table, results = sweep((*APPS, 60.0), (False, True), keep_traces=True)
    by = {(r.app_pct, r.em): r for r in results}
    return table, by


def _m(runs, app, em, key):
    return runs[1][(app, em)].metrics[key]


def test_table_columns(runs):
    table, _ = runs
    assert list(table.columns) == ["app_pct", "em", *METRIC_NAMES]
    assert set(table["em"]) == {"with_em", "without_em"}


@pytest.mark.parametrize("app", APPS)
def test_without_em_matches_tables_5_1_and_5_3(runs, app):
    key = str(int(app))
    dur_pub = T3[key]["without_em"][1]
    amax_pub = T1[key]["without_em"][5]
    heat_pub = T3[key]["without_em"][2]
    rise_pub = T3[key]["without_em"][3] - 85.0
    assert _m(runs, app, False, "duration_s") == pytest.approx(dur_pub, rel=0.25)
    assert _m(runs, app, False, "max_acceleration_mps2") == pytest.approx(amax_pub, rel=0.20)
    assert _m(runs, app, False, "heat_J") == pytest.approx(heat_pub, rel=0.30)
    rise = _m(runs, app, False, "max_clutch_temperature_C") - 85.0
    assert rise == pytest.approx(rise_pub, rel=0.30)


def test_heat_ordering_without_em(runs):
    h = {a: _m(runs, a, False, "heat_J") for a in APPS}
    assert h[20] > h[10] > h[30] > h[40]
    assert h[30] > h[50]
    assert h[40] == pytest.approx(h[50], rel=0.05)


@pytest.mark.parametrize("em", [False, True])
def test_identical_dynamics_above_50_pct(runs, em):
    for key in ("max_acceleration_mps2", "duration_s", "heat_J", "velocity_after_mps"):
        assert _m(runs, 60.0, em, key) == pytest.approx(_m(runs, 50.0, em, key), rel=0.02)


@pytest.mark.parametrize("app", [10.0, 20.0])
def test_pure_electric_at_low_app(runs, app):
    r = runs[1][(app, True)]
    assert r.metrics["heat_J"] == 0.0
    assert r.metrics["mean_clutch_torque_Nm"] == 0.0
    assert r.metrics["max_clutch_temperature_C"] == pytest.approx(85.0, abs=1e-9)
    assert r.metrics["max_em_torque_Nm"] > 5.0
    assert math.isfinite(r.metrics["duration_s"])


@pytest.mark.parametrize("app", [30.0, 40.0, 50.0])
def test_motor_at_its_limit_through_most_of_hybrid_driveoffs(runs, app):
    r = runs[1][(app, True)]
    tr = r.trace
    win = tr[tr["time_s"] <= r.metrics["duration_s"]]
    share = float((win["em_torque_Nm"] >= 0.99 * 25.3).mean())
    assert share > 0.6
    assert r.metrics["max_em_torque_Nm"] == pytest.approx(25.3, abs=1e-6)


def test_heat_reduction_by_the_motor(runs):
    red = {a: 1.0 - _m(runs, a, True, "heat_J") / _m(runs, a, False, "heat_J") for a in APPS}
    for a in (30.0, 40.0, 50.0):
        assert red[a] >= 0.50
    assert np.mean(list(red.values())) >= 0.75  # thesis: 83.82 %
    # temperatures follow the heat
    for a in APPS:
        assert _m(runs, a, True, "max_clutch_temperature_C") < _m(
            runs, a, False, "max_clutch_temperature_C"
        )


@pytest.mark.parametrize("app", APPS)
def test_mean_jerk_higher_with_motor(runs, app):
    assert _m(runs, app, True, "mean_jerk_mps3") > _m(runs, app, False, "mean_jerk_mps3")


@pytest.mark.parametrize("app", (10.0, 20.0))
def test_electric_drive_off_jerk_matches_table_5_1(runs, app):
    """The motor torque builds up at the APP's drivability gradient ([controller]
    em_torque_rate_Nm_per_s), so the electric drive-offs have the published mean jerk
    (4.13 m/s^3 at 10 %, 20.27 m/s^3 at 20 % APP); a torque step gave 19.6 at 10 %."""
    pub = T1[str(int(app))]["with_em"][6]
    assert _m(runs, app, True, "mean_jerk_mps3") == pytest.approx(pub, rel=0.25)


def test_motor_torque_rises_no_faster_than_its_gradient(runs):
    from driveoff_sim.params import default_vehicle

    ctl = default_vehicle().controller
    for app in (10.0, 20.0):
        rate = float(np.interp(app, ctl.map_app_pct, ctl.em_torque_rate_Nm_per_s))
        tr = runs[1][(app, True)].trace
        t = tr["time_s"].to_numpy()
        tem = tr["em_torque_Nm"].to_numpy()
        slope = np.diff(tem) / np.diff(t)
        assert slope.max() <= rate * 1.001, app
        # and it does reach its request: the build-up is a ramp, not a cap
        assert tem.max() > 0.3 * default_vehicle().em.max_torque_Nm


def test_engine_and_motor_efficiency_agree_with_the_energy_accumulators(runs):
    """The trace metrics (power integrals of the written trace) and the kernel's energy
    accumulators of the drive-off window are two computations of the same efficiencies."""
    for (app, em), r in runs[1].items():
        e = r.energy_driveoff
        ice = 100.0 * (e["fuel_J"] - e["loss_engine_J"]) / e["fuel_J"]
        assert r.metrics["ice_efficiency_pct"] == pytest.approx(ice, abs=0.1), (app, em)
        if em:
            el = e["electric_J"]
            motor = 100.0 * (el - e["loss_batt_J"] - e["loss_em_J"]) / el
            assert r.metrics["em_efficiency_pct"] == pytest.approx(motor, abs=0.2), app
        else:
            assert math.isnan(r.metrics["em_efficiency_pct"])
    # thesis 5.1.2 / Table 5.5: with EM the engine efficiency rises and the motor's falls
    # with the APP
    ice = [_m(runs, a, True, "ice_efficiency_pct") for a in APPS]
    motor = [_m(runs, a, True, "em_efficiency_pct") for a in APPS]
    assert ice == sorted(ice) and motor == sorted(motor, reverse=True)


def test_energy_balance_closes(runs):
    for r in runs[1].values():
        e = r.energy
        assert abs(e["residual_pct"]) < 0.5
        assert abs(e["residual_J"]) < 1e-6 * (e["fuel_J"] + abs(e["electric_J"]))
        for k, v in e.items():
            if k.startswith("loss_"):
                assert v >= -1e-9, k
        assert e["kinetic_J"] > 0


def test_heat_metric_equals_kernel_clutch_loss(runs):
    # trace integral of T * slip (metrics) vs the kernel's mid-step accumulator
    r = runs[1][(20.0, False)]
    assert r.metrics["heat_J"] == pytest.approx(r.energy["loss_clutch_J"], rel=0.01)


def test_overall_efficiency_is_eq_5_1(runs):
    r = runs[1][(40.0, False)]
    m = r.metrics
    ke = 0.5 * 1620.0 * m["velocity_after_mps"] ** 2
    assert m["overall_efficiency_pct"] == pytest.approx(100 * ke / (m["fuel_g"] * 43000.0))
    assert 0 < m["overall_efficiency_pct"] < 35


@pytest.mark.parametrize(
    ("app", "em"), [(10.0, False), (20.0, False), (30.0, True), (40.0, True), (50.0, False)]
)
def test_halving_dt_changes_results_less_than_2_pct(app, em):
    a = simulate_driveoff(app, em, dt=1e-3).metrics
    b = simulate_driveoff(app, em, dt=5e-4).metrics
    for key in ("heat_J", "duration_s", "max_acceleration_mps2"):
        assert a[key] == pytest.approx(b[key], rel=0.02, abs=1.0 if key == "heat_J" else 1e-9)


@pytest.mark.parametrize("app", [-1.0, 100.5, float("nan")])
def test_bad_app_is_rejected(app):
    with pytest.raises(PsychodriveError, match="APP"):
        simulate_driveoff(app, False)


def test_nonfinite_state_stops_with_time_and_state(monkeypatch):
    real = K.initial_state

    def broken(p, maps, moff, soc=None):
        x = real(p, maps, moff, soc)
        x[K.X_FTR] = float("nan")
        return x

    monkeypatch.setattr(E.K, "initial_state", broken)
    with pytest.raises(
        PsychodriveError, match=r"unstable at t = 0\.0010 s: state '\w+' is not finite"
    ):
        simulate_driveoff(30.0, False)


def test_cooling_study_flow_rates():
    summary, curves = E.cooling_study(50.0, (0.5, 5.0), dt=1e-3, t_end=6.0)
    assert set(summary.columns) >= {
        "oil_flow_l_per_min",
        "em",
        "max_clutch_temperature_C",
        "cooling_drop_C",
    }
    g = summary.set_index(["oil_flow_l_per_min", "em"])
    # more oil flow cools faster after lock-up, mostly for the hotter clutch without EM
    drop_no = (
        g.loc[(5.0, "without_em"), "cooling_drop_C"] - g.loc[(0.5, "without_em"), "cooling_drop_C"]
    )
    drop_em = g.loc[(5.0, "with_em"), "cooling_drop_C"] - g.loc[(0.5, "with_em"), "cooling_drop_C"]
    assert drop_no > 0 and drop_em > 0
    assert drop_no > drop_em
    # flow barely changes the peak (small convection area, Fig. 5.5)
    assert (
        abs(
            g.loc[(5.0, "without_em"), "max_clutch_temperature_C"]
            - g.loc[(0.5, "without_em"), "max_clutch_temperature_C"]
        )
        < 2.0
    )
    assert len(curves) > 100


def test_engine_speed_deviation_within_the_250_rpm_edt(runs):
    for r in runs[1].values():
        tr = r.trace
        w = tr[tr["time_s"] <= r.metrics["duration_s"]]
        dev = (w["engine_speed_rpm"] - w["target_engine_speed_rpm"]).abs()
        assert dev.max() <= 255.0  # the plateau step itself is up to 250 rpm (20 % APP)
        assert dev[w["time_s"] > 0.5].max() < 250.0


def test_driveoff_window_energy_balance(runs):
    for r in runs[1].values():
        e = r.energy_driveoff
        assert abs(e["residual_pct"]) < 0.5
        # the drive-off part of the run: no more fuel or heat than the whole run
        assert e["fuel_J"] <= r.energy["fuel_J"] + 1e-9
        assert e["loss_clutch_J"] == pytest.approx(r.metrics["heat_J"], rel=0.02, abs=0.5)
        assert e["fuel_J"] / 43000.0 == pytest.approx(r.metrics["fuel_g"], rel=0.02)


def test_energy_table_columns(runs):
    tab = E.energy_table(list(runs[1].values()))
    assert set(tab["window"]) == {"driveoff", "run"}
    assert {
        "app_pct",
        "em",
        "fuel_J",
        "electric_J",
        "kinetic_J",
        "loss_clutch_J",
        "residual_pct",
    } <= set(tab.columns)
    assert len(tab) == 2 * len(runs[1])
    # the drive-off window ends at the kernel's lock-up, a few ms after the metrics'
    # duration (speeds within 10 rpm), the run window at the run's end (physics review)
    for r in runs[1].values():
        rows = tab[(tab.app_pct == r.app_pct) & (tab.em == E.EM_LABELS[r.em])]
        do = rows[rows.window == "driveoff"].window_end_s.iloc[0]
        run = rows[rows.window == "run"].window_end_s.iloc[0]
        assert do <= run == pytest.approx(float(r.trace.time_s.iloc[-1]), abs=2e-3)
        if math.isfinite(r.metrics["duration_s"]):
            assert 0.0 <= do - r.metrics["duration_s"] < 0.05


@pytest.mark.parametrize("app", [0.0, 1e-9, 0.5, 101.0, float("nan")])
def test_a_pedal_outside_1_to_100_pct_is_a_clear_error(app):
    """1e-9 % ran (duration NaN, speed 1e-43 m/s, shown as APP 0.0; bad-input audit)."""
    with pytest.raises(PsychodriveError, match="expected a pedal position between 1 and 100 %"):
        simulate_driveoff(app, False, t_end=1.0)


@pytest.mark.parametrize(
    ("kw", "needle"),
    [({"t_end": 1e9}, "t_end"), ({"dt": 1e-7}, "dt"), ({"t_end": 600.0, "dt": 1e-5}, "steps")],
)
def test_run_length_and_step_are_bounded(kw, needle):
    """--t-end 1e9 tried to allocate 175 TiB; --dt 1e-7 was accepted (bad-input audit)."""
    with pytest.raises(PsychodriveError, match=needle):
        simulate_driveoff(30.0, False, **kw)


def test_slow_driveoff_without_lockup_has_nan_duration():
    r = simulate_driveoff(1.0, False, t_end=3.0)
    assert math.isnan(r.metrics["duration_s"])
    assert r.metrics["max_acceleration_mps2"] > 0


@pytest.mark.parametrize("app", [40.0, 50.0, 60.0])
def test_battery_current_stays_within_its_limits(runs, app):
    """The drive-off ECMS judged the current as P/V_oc (342 A where the battery drew 425 A
    against the 350 A limit, right after lock-up at 50 % APP), and its 20 ms decision hold
    let a rising motor speed draw 1.3 % more: the inverter now derates on the limits."""
    from driveoff_sim.params import load_vehicle

    bat = load_vehicle().battery
    cur = runs[1][(app, True)].trace.battery_current_A
    # the limit holds at the step's start; the mid-step speed may add a hair
    assert cur.max() <= bat.max_discharge_current_A * 1.001
    assert cur.min() >= -bat.max_charge_current_A * 1.001


def test_current_limited_torque_sits_on_the_limit():
    """Second method: the derated torque's current, from the plant's own quadratic, is the
    limit; a torque within the limits is left alone."""
    from driveoff_sim import aecms, maps
    from driveoff_sim.battery import battery_current, internal_resistance, open_circuit_voltage
    from driveoff_sim.motor import current_limited_em_torque
    from driveoff_sim.params import load_vehicle

    ms = maps.build_maps(load_vehicle())
    m, off = ms.maps, ms.moff
    w = 5500.0 * math.pi / 30.0
    ocv = open_circuit_voltage(m, off, 0.49)
    r = internal_resistance(m, off, 0.49, 300.0)

    def current(t):
        return battery_current(aecms.em_dc_power(m, off, w, t), ocv, r, 0.98)

    for t_in, lim in ((25.3, 300.0), (-25.3, 100.0), (10.0, 350.0)):
        t = current_limited_em_torque(m, off, t_in, w, ocv, r, 0.98, lim, lim)
        if abs(current(t_in)) <= lim:
            assert t == t_in
        else:
            assert abs(t) < abs(t_in) and abs(current(t)) == pytest.approx(lim, rel=1e-6)


def test_em_change_cost_smooths_the_drive_off_motor_torque():
    """C5 (p5_em_jerk, our extension) in the drive-off simulator's EMS, anchored on the
    previous decision: with the light-load engine (0.3) and p5 = 2 the motor torque varies
    less (total variation 30.5 -> 22.1 N m at 20 % APP, 41.1 -> 25.3 at 40 %) and the 10 %
    drive-off stays electric (no clutch heat). Anchored on 0 instead, C5 becomes a motor-use
    penalty: the variation rose to 35 / 99 / 51 N m and the 10 % drive-off took 138 J."""
    from driveoff_sim.params import default_vehicle, with_overrides

    base = with_overrides(default_vehicle(), ice={"light_load_loss": 0.3})
    calm = with_overrides(base, controller={"p5_em_jerk": 2.0})
    for app in (10.0, 20.0, 40.0):
        tv = []
        for v in (base, calm):
            r = simulate_driveoff(app, True, v, 1e-3)
            tv.append(np.abs(np.diff(r.trace["em_torque_Nm"].to_numpy())).sum())
            if app == 10.0:
                assert r.metrics["heat_J"] == pytest.approx(0.0, abs=1.0)
        assert tv[1] <= tv[0] + 1e-9, (app, tv)
        if app > 10.0:
            assert tv[1] < 0.85 * tv[0], (app, tv)


def test_run_option_checks_count_steps_as_the_run_does_and_show_the_value():
    """600 s at 0.3 ms is 2 000 000 steps (the float quotient 2000000.0000000002 was refused
    as above the limit); the messages show the value given, not 6 digits of it (100.0000001 %
    read '100 %: expected ... between 1 and 100 %'). Review findings."""
    E.check_run_options((), 0.0003, 600.0)  # exactly at the limit
    with pytest.raises(PsychodriveError, match=r"= 2000001 steps: at most 2000000 steps"):
        E.check_run_options((), 600.0 / 2000001, 600.0)
    with pytest.raises(PsychodriveError, match=r"^APP = 100\.0000001 %: expected"):
        E.check_run_options((100.0000001,))
    with pytest.raises(PsychodriveError, match=r"^--dt 0\.00200000001 s: expected"):
        E.check_run_options((), 0.00200000001, names={"dt": "--dt"})
    with pytest.raises(PsychodriveError, match=r"^step size dt = nan s: expected"):
        E.check_run_options((), float("nan"))


# ------------------------------------------------------------- hill-start assist (ours)
def _hill(grade_pct: float, hold_s: float):
    from driveoff_sim.params import default_vehicle, with_overrides

    return with_overrides(
        default_vehicle(),
        vehicle={"road_grade_pct": grade_pct},
        controller={"hill_hold_s": hold_s},
    )


@pytest.mark.parametrize(("app", "em"), [(10, False), (10, True), (50, False), (50, True)])
def test_hill_hold_changes_nothing_on_the_flat(app, em):
    """On the flat no torque is needed to hold the car: the assist releases on the first
    step and the trace is bit-identical to the thesis's car without it."""
    a = simulate_driveoff(app, em, _hill(0.0, 0.0))
    b = simulate_driveoff(app, em, _hill(0.0, 2.0))
    assert a.trace.equals(b.trace)


@pytest.mark.parametrize("em", [False, True])
def test_hill_hold_stops_the_roll_back_of_a_hill_start(em):
    """12 % grade, 30 % APP: without the assist the car rolls back (0.19 m/s without EM,
    0.009 m/s with) until the clutch (and motor) torque climbs the grade; held, it waits
    at standstill and moves off forward (the tyre force's relaxation at release leaves
    < 0.1 mm/s backwards). It still locks up, and the energy balance closes (the held
    wheels do not move, so the brake does no work)."""
    free = simulate_driveoff(30, em, _hill(12.0, 0.0))
    held = simulate_driveoff(30, em, _hill(12.0, 2.0))
    back_free = -float(free.trace.speed_mps.min())
    back_held = -float(held.trace.speed_mps.min())
    assert back_free > (0.1 if not em else 0.005)
    assert back_held < 1e-4
    assert math.isfinite(held.sync_time_s)
    assert abs(held.energy["residual_pct"]) < 1e-9


def test_hill_hold_releases_after_its_time_and_the_car_may_roll_back():
    """5 % grade, 10 % APP without EM: the pedal's torque does not climb the grade; the car
    is held for the 1 s of hill_hold_s and rolls back after it."""
    r = simulate_driveoff(10, False, _hill(5.0, 1.0), t_end=3.0)
    t = r.trace.time_s.to_numpy()
    v = r.trace.speed_mps.to_numpy()
    assert v[t <= 1.0].min() >= 0.0
    assert v[t > 1.0].min() < -0.01


def test_hill_hold_key_is_checked(tmp_path):
    from driveoff_sim.params import load_vehicle
    from psychodrive.errors import InputError

    f = tmp_path / "v.toml"
    f.write_text("[controller]\nhill_hold_s = -1\n")
    with pytest.raises(InputError, match=r"\[controller\] hill_hold_s"):
        load_vehicle(f)


def _veh(tmp_path, name, text):
    from driveoff_sim.params import load_vehicle

    f = tmp_path / name
    f.write_text(text)
    return load_vehicle(f)


def test_a_motor_that_cannot_help_leaves_the_drive_off_of_the_car_without_it(tmp_path):
    """Review: with a 0.001 N m motor the hybrid crept at 0.02 m/s² at 10 % APP and did not
    lock up (0.19 m/s after 10 s) where the car without the motor locks up in 7.61 s: the
    ECMS left the request to a motor that could not give it (C2 is small near standstill).
    The delivered torque is now at least the request less the motor's feasible torque, so
    as the motor shrinks the drive-off tends to the one without it."""
    tiny = _veh(tmp_path, "t.toml", "[em]\nmax_torque_Nm = 0.001\nmax_power_kW = 0.001\n")
    for app in (10, 20):
        a = simulate_driveoff(app, True, tiny).metrics
        b = simulate_driveoff(app, False, tiny).metrics
        for k in ("duration_s", "max_acceleration_mps2", "heat_J", "fuel_g"):
            assert a[k] == pytest.approx(b[k], rel=2e-3), (app, k)
    # a 5 N m motor locks up at 10 % APP too (it crept at 1.9 m/s without lock-up)
    m5 = simulate_driveoff(10, True, _veh(tmp_path, "m5.toml", "[em]\nmax_torque_Nm = 5.0\n"))
    assert math.isfinite(m5.metrics["duration_s"])


@pytest.mark.parametrize("app", [10, 20, 50])
def test_a_drive_off_at_the_soc_minimum_is_the_engine_s(tmp_path, app):
    """Starting at the 30 % SOC minimum, the motor may not discharge: 10 and 20 % APP
    with "EM" did not lock up (0.17 m/s after 10 s) and 50 % reached 1.70 m/s² against
    2.99 without it: the idle motor's no-load loss at zero torque counted as a discharge,
    so every candidate paid the C3 penalty and the motor motored on at 29.9 %. Now the
    engine drives off as without the motor (the motor may charge: a little more fuel)."""
    veh = _veh(tmp_path, "s.toml", "[battery]\ninitial_soc_pct = 30.0\n")
    a = simulate_driveoff(app, True, veh)
    b = simulate_driveoff(app, False, veh).metrics
    assert math.isfinite(a.metrics["duration_s"])
    assert a.metrics["duration_s"] < 1.15 * b["duration_s"]
    assert a.metrics["max_acceleration_mps2"] >= 0.95 * b["max_acceleration_mps2"]
    assert a.metrics["electric_energy_J"] <= 100.0  # no discharge to speak of
    # what it loses is the idle motor's no-load loss (0.025 pp at 10 % APP: at launch
    # speeds no generating torque covers it)
    assert a.trace.soc_pct.min() >= 30.0 - 0.05


@pytest.mark.parametrize("grade", [-3.0, -10.0])
@pytest.mark.parametrize("app", [10, 30])
def test_downhill_response_time_and_mean_jerk_do_not_depend_on_the_step(grade, app):
    """Physics review: downhill the car rolls from the pedal step, so the first sample
    after it was already above 15 % of the peak: the response time was a fraction of one
    step (0.35 ms at 1 ms, 0.035 ms at 0.1 ms) and the mean jerk the step over dt. The rise
    is measured from the roll's acceleration there; the values converge with dt."""
    v = _hill(grade, 0.0)
    fine = simulate_driveoff(app, False, v, dt=1e-4).metrics
    coarse = simulate_driveoff(app, False, v, dt=1e-3).metrics
    assert fine["response_time_ms"] > 100.0
    assert coarse["response_time_ms"] == pytest.approx(fine["response_time_ms"], rel=0.01)
    assert coarse["mean_jerk_mps3"] == pytest.approx(fine["mean_jerk_mps3"], rel=0.02)
    assert fine["mean_jerk_mps3"] < 5.0
