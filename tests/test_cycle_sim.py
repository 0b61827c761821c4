"""Cycle simulation: user cycles, options, numerics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from driveoff_sim import cycle_sim, cycles
from driveoff_sim.params import default_vehicle
from psychodrive.errors import PsychodriveError


def test_csv_cycle_with_grade_books_potential_energy(tmp_path):
    p = tmp_path / "hill.csv"
    t = np.arange(0, 61)
    v = np.clip((t - 2) * 1.0, 0, 12) * 3.6
    grade = np.where(t > 20, 4.0, 0.0)
    p.write_text(
        "time_s,speed_kmh,grade_pct\n"
        + "\n".join(f"{a},{b:.1f},{g}" for a, b, g in zip(t, v, grade, strict=True))
    )
    c = cycles.load_cycle_csv(p)
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="conventional"))
    # grade work = m g sin(atan(0.04)) x distance on the grade (independent closed form)
    x = r.trace
    on = x.time_s > 21
    dist = float(np.sum(x.v_mps[on] * x.dt_s[on]))
    expected = 1620 * 9.81 * np.sin(np.arctan(0.04)) * dist
    assert r.energy["grade_work_J"] == pytest.approx(expected, rel=0.05)
    assert abs(r.energy["energy_balance_residual_pct"]) < 0.5
    # no energy management without the motor: no equivalence factor in the trace (review:
    # it showed the A-ECMS law's λ)
    assert x.equivalence_factor.isna().all()


def test_bad_options_are_reported():
    c = cycles.urban()
    with pytest.raises(PsychodriveError, match="--mode"):
        cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="electric"))
    with pytest.raises(PsychodriveError, match="--strategy"):
        cycle_sim.simulate(c, options=cycle_sim.CycleOptions(strategy="dp"))


def test_coarse_step_halving_changes_little():
    c = cycles.urban()
    a = cycle_sim.simulate(
        c, options=cycle_sim.CycleOptions(mode="conventional", dt_coarse_s=0.5)
    ).summary
    b = cycle_sim.simulate(
        c, options=cycle_sim.CycleOptions(mode="conventional", dt_coarse_s=0.25)
    ).summary
    assert b["fuel_g"] == pytest.approx(a["fuel_g"], rel=0.03)
    assert b["distance_m"] == pytest.approx(a["distance_m"], rel=0.005)


def test_start_state_continues_a_run():
    c = cycles.urban()
    r = cycle_sim.simulate(
        c,
        options=cycle_sim.CycleOptions(),
        start_state={"time_s": 12.0, "v_mps": 2.5, "soc": 0.49, "distance_m": 6.0, "gear": 1},
    )
    assert r.summary["soc_start_pct"] == pytest.approx(49.0)
    assert r.trace.time_s.iloc[0] > 12.0
    assert r.summary["drive_offs"] == 0
    assert abs(r.energy["energy_balance_residual_pct"]) < 0.5


def test_aged_clutch_changes_drive_off_heat():
    c = cycles.urban()
    fresh = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="conventional")).summary
    aged = cycle_sim.simulate(
        c, options=cycle_sim.CycleOptions(mode="conventional", clutch_health=1.0)
    ).summary
    assert aged["clutch_heat_J"] != pytest.approx(fresh["clutch_heat_J"], rel=1e-3)
    assert aged["dv_aca_mps"] < 0.2


def test_cli_cycle_writes_outputs(tmp_path):
    import json

    from driveoff_sim.cli import main

    main(["cycle", "urban", "--mode", "conventional", "--no-compare", "--out", str(tmp_path)])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(cycle_sim.SUMMARY_KEYS) <= set(s)
    import pandas as pd

    tr = pd.read_csv(tmp_path / "trace.csv")
    assert list(tr.columns) == list(cycle_sim.TRACE_COLUMNS) + list(cycle_sim.TEMPERATURE_COLUMNS)
    assert (tmp_path / "ice_operating_points_conventional.png").exists()
    assert s["start_stop"] is False and s["engine_restarts"] == 0
    main(["cycle", "urban", "--start-stop", "--no-compare", "--out", str(tmp_path / "ss")])
    s2 = json.loads((tmp_path / "ss" / "summary.json").read_text())
    assert s2["start_stop"] is True and s2["engine_restarts"] >= 1 and s2["engine_off_s"] > 0
    tr2 = pd.read_csv(tmp_path / "ss" / "trace.csv")
    assert (tr2.phase == cycle_sim.PH_ENGINE_OFF).any()


def test_cli_cycle_page_shows_the_summary_numbers(tmp_path):
    """index.html: the key-figure cells carry the exact summary values (data-v), the drive-off
    table one row per drive-off, the figures embedded as PNG data URIs (no file fetched)."""
    import json
    import re

    from driveoff_sim.cli import main

    out = tmp_path / "c"
    main(["cycle", "urban", "--start-stop", "--out", str(out)])
    html = (out / "index.html").read_text(encoding="utf-8")
    s = json.loads((out / "summary.json").read_text())
    comp = s["comparison"]

    def row(label):
        m = re.search(re.escape(label) + r"</td>(.*?)</tr>", html, re.S)
        assert m, label
        return [float(v) for v in re.findall(r'data-v="([^"]+)"', m.group(1))]

    assert row("fuel [g]") == pytest.approx(
        [s["fuel_g"], comp["conventional"]["fuel_g"], comp["ecms"]["fuel_g"]], rel=1e-9
    )
    assert row("SOC end [%]")[0] == pytest.approx(s["soc_end_pct"], rel=1e-9)
    assert row("engine off by start-stop [s]")[0] == pytest.approx(s["engine_off_s"], rel=1e-9)
    table = html.split('data-table="driveoffs"')[1].split("</table>")[0]
    assert table.count("<tr") - 1 == s["drive_offs"]
    imgs = re.findall(r'<img src="([^"]{0,30})', html)
    assert len(imgs) == 7 and all(i.startswith("data:image/png;base64,") for i in imgs)
    assert "Start-stop" in html and "Reconstructed simulator maps" in html
    assert "thesis" not in html.split('data-table="key_figures"')[1].split("</table>")[0].lower()
    # numbers as on the study reports: a real minus sign, no thousands separators (the page
    # printed "44 819.1" beside "2972", and ASCII "-1.92"; visual review)
    shown = re.findall(r'class="num"[^>]*data-v="([^"]+)">([^<]*)<', html)
    assert shown
    for v, txt in shown:
        assert not re.search(r"\d \d", txt) and "-" not in txt, txt
        if float(v) < 0 and txt not in ("0", "0.0", "0.00", "0.000"):
            assert txt.startswith("−"), (v, txt)
    # the cycle's folder is its own: score would replace its index.html
    from _clirun import run_sim

    assert run_sim(["score", "--app", "20", "--em", "off", "--out", str(out)]) == 2


def test_cli_cycle_bad_csv_exits_2(tmp_path):
    from driveoff_sim.cli import main

    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_kmh\n0,0\n1,-3\n")
    with pytest.raises(SystemExit) as exc:
        main(["cycle", str(bad), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert not (tmp_path / "o").exists()


def test_cli_cycle_soc_neutral(tmp_path):
    import json

    from driveoff_sim.cli import main

    main(["cycle", "urban", "--soc-neutral", "--no-compare", "--out", str(tmp_path)])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert abs(s["soc_end_pct"] - s["soc_start_pct"]) <= 0.05
    assert s["shooting_iterations"] >= 1
    assert abs(s["energy"]["energy_balance_residual_pct"]) < 0.5


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--clutch-health", "3"], "--clutch-health: expected 0..1.2"),
        (["--mode", "ev"], "--mode"),
        (["--dt-coarse", "5"], "--dt-coarse: expected"),
        (["--dt-fine", "1"], "--dt-fine: expected"),
        (["--lambda0", "0.1"], "--lambda0: expected 0.2..12, got 0.1"),
        (["--recuperation-cap", "-1"], "--recuperation-cap: expected 0..50 percentage points"),
        (["--anticipation", "3"], "--anticipation: expected a weight 0..2, got 3"),
    ],
)
def test_cli_cycle_bad_options(tmp_path, capsys, args, pattern):
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["cycle", "urban", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert pattern in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_cycle_ems_calibration_options(tmp_path):
    """--lambda0, --recuperation-cap and --anticipation reach the EMS (the A-ECMS's
    calibration was not reachable from the command line) and are recorded in the summary;
    the defaults are CycleOptions' (a run without them equals one that gives them)."""
    import json

    from driveoff_sim.cli import main

    def run(name, *extra):
        main(["cycle", "urban", "--no-compare", *extra, "--out", str(tmp_path / name)])
        return json.loads((tmp_path / name / "summary.json").read_text())

    base = run("base")
    same = run("same", "--lambda0", "2.2", "--recuperation-cap", "10.2", "--anticipation", "0.92")
    assert same["fuel_g"] == base["fuel_g"] and same["soc_end_pct"] == base["soc_end_pct"]
    plain = run("plain", "--anticipation", "0")
    assert plain["recuperation_anticipation"] == 0.0 and base["recuperation_anticipation"] == 0.92
    assert base["recuperation_cap_pct"] == 10.2
    # the weight acts (urban ends at 43.4 % with it, 47.1 % without: the offset lowers the
    # SOC reference while moving)
    assert plain["soc_end_pct"] > base["soc_end_pct"] + 1.0
    ecms = run("ecms", "--strategy", "ecms", "--lambda0", "3.0")
    assert ecms["lambda0"] == 3.0 and ecms["recuperation_cap_pct"] is None
    conv = run("conv", "--mode", "conventional")
    assert conv["recuperation_anticipation"] is None


def test_cli_cycle_names_an_ems_option_no_run_uses(tmp_path, capsys):
    """--recuperation-cap under the plain ECMS without comparisons (and --lambda0 in a
    conventional-only run) was ignored silently; with comparisons the A-ECMS comparison
    uses it and records it."""
    import json

    from driveoff_sim.cli import main

    main(["cycle", "urban", "--no-compare", "--strategy", "ecms", "--recuperation-cap", "5",
          "--out", str(tmp_path / "a")])  # fmt: skip
    err = capsys.readouterr().err
    assert "--recuperation-cap 5: no A-ECMS run in this command uses it" in err
    main(["cycle", "urban", "--no-compare", "--mode", "conventional", "--lambda0", "3",
          "--strategy", "ecms", "--out", str(tmp_path / "b")])  # fmt: skip
    err = capsys.readouterr().err
    assert "--lambda0 3: no hybrid run in this command uses it" in err
    assert "--strategy ecms: no hybrid run in this command uses it" in err  # review
    # --soc-neutral without a hybrid run was ignored silently too (walkthrough review), and
    # the terminal line then named "1 shooting runs" (review)
    main(["cycle", "urban", "--no-compare", "--mode", "conventional", "--soc-neutral",
          "--out", str(tmp_path / "b2")])  # fmt: skip
    cap = capsys.readouterr()
    assert "--soc-neutral: no hybrid run in this command uses it" in cap.err
    assert "shooting runs" not in cap.out and "--strategy" not in cap.err
    main(["cycle", "urban", "--strategy", "ecms", "--recuperation-cap", "5",
          "--out", str(tmp_path / "c")])  # fmt: skip
    assert "no A-ECMS run" not in capsys.readouterr().err
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert s["comparison"]["a-ecms"]["recuperation_cap_pct"] == 5.0
    assert s["recuperation_cap_pct"] is None  # the main run is the plain ECMS


def test_vehicle_file_changes_the_cycle(tmp_path):
    from driveoff_sim.params import load_vehicle

    f = tmp_path / "heavy.toml"
    f.write_text("[vehicle]\nmass_kg = 1950.0\n")
    heavy = load_vehicle(f)
    c = cycles.urban()
    opt = cycle_sim.CycleOptions(mode="conventional")
    base = cycle_sim.simulate(c, options=opt)
    r = cycle_sim.simulate(c, heavy, opt)
    assert r.summary["fuel_g"] > base.summary["fuel_g"]
    # rolling-resistance work scales with the mass (same distance, mu_roll = a + c v)
    assert r.energy["rolling_J"] == pytest.approx(base.energy["rolling_J"] * 1950 / 1620, rel=0.02)


def test_expected_recuperation_closed_form():
    from scipy.integrate import quad

    from driveoff_sim.params import default_vehicle, pack_params

    p = pack_params(default_vehicle())
    m = float(cycle_sim._m_vehicle(p))

    def power(u, a=1.0):
        f_road = (0.010 + 1e-4 * u) * 1620 * 9.81 + 0.5 * 1.25 * 1.6 * 0.39 * u * u
        return min(max((m * a - f_road) * u, 0.0), 15e3)

    for v in (5.0, 12.0, 30.0):
        e_ref = 0.8 * quad(power, 0.0, v, limit=200)[0] / 1.0
        e = float(cycle_sim.expected_recuperation_J(np.array([v]), p, 1.0, 0.8)[0])
        assert e == pytest.approx(e_ref, rel=2e-3)


@pytest.mark.parametrize("gear", [2, 3, 5, 7])
def test_impulsive_sync_conserves_momentum_and_books_the_kinetic_loss(gear):
    from driveoff_sim.params import default_vehicle, pack_params

    p = pack_params(default_vehicle())
    S = np.zeros(cycle_sim.N_S)
    A = np.zeros(cycle_sim.N_A)
    S[cycle_sim.S_V] = 12.0
    S[cycle_sim.S_WE] = 300.0
    S[cycle_sim.S_GEAR] = gear - 1
    SH = np.zeros((2, cycle_sim.N_SH))
    cycle_sim._impulsive_sync(S, A, p, gear, SH, 0)
    r = 0.31
    i = p[cycle_sim.P_I_1 + gear - 1]
    m_v = float(cycle_sim._m_vehicle(p))
    m_e = 0.1772 * i * i / r**2
    # momentum (reduced to the wheel) before = after, speeds locked
    assert m_v * 12.0 + m_e * 300.0 * r / i == pytest.approx(
        (m_v + m_e) * S[cycle_sim.S_V], rel=1e-12
    )
    assert S[cycle_sim.S_WE] == pytest.approx(S[cycle_sim.S_V] * i / r)
    heat = 0.5 * m_v * m_e / (m_v + m_e) * (12.0 - 300.0 * r / i) ** 2
    assert SH[0, 4] == pytest.approx(heat, rel=1e-9)
    assert (A[cycle_sim.A_L_CL1] + A[cycle_sim.A_L_CL2]) == pytest.approx(heat, rel=1e-9)


@pytest.mark.parametrize("app", [10.0, 20.0])
def test_cycle_drive_off_motor_torque_rises_at_its_gradient(app):
    """The drive-offs inside a cycle build the motor torque up at the APP's drivability
    gradient, like the drive-off simulator ([controller] em_torque_rate_Nm_per_s); before,
    the launch phase stepped it to the EMS decision within 10 ms (a step at the start)."""
    from driveoff_sim.params import default_vehicle

    ctl = default_vehicle().controller
    rate = float(np.interp(app, ctl.map_app_pct, ctl.em_torque_rate_Nm_per_s))
    r = cycle_sim.simulate(cycles.urban(), options=cycle_sim.CycleOptions(driveoff_app_pct=app))
    tr = r.trace
    t = tr.time_s.to_numpy()
    tem = tr.em_torque_Nm.to_numpy()
    launch = tr.phase.to_numpy() == 1
    into = launch[1:]  # every step into or within a drive-off (the motor starts at 0 N m)
    assert tem[:-1][into & ~launch[:-1]].max() == 0.0
    slope = np.diff(tem)[into] / np.diff(t)[into]
    assert slope.max() <= rate * 1.001
    assert tem[launch].max() > 0.3 * default_vehicle().em.max_torque_Nm


def test_cycle_drive_off_at_20_pct_app_is_electric_like_the_drive_off_simulator():
    """At a fixed 20 % APP the drive-off simulator drives off on the motor alone (Table 5.1:
    no clutch torque with EM); the cycle's drive-off EMS must reach the same decision. Its
    engine-jerk cost C4 compared each candidate with the best one so far instead of the
    previous engine command, which kept the engine on the clutch (113 J of heat)."""
    from driveoff_sim.experiments import simulate_driveoff

    k = simulate_driveoff(20.0, True, t_end=20.0, t_after_sync=0.0)
    assert k.metrics["heat_J"] < 1.0
    r = cycle_sim.simulate(cycles.urban(), options=cycle_sim.CycleOptions(driveoff_app_pct=20.0))
    d = r.driveoffs.iloc[0]
    assert d.heat_J < 20.0
    assert d.electric_energy_J > 0.8 * k.metrics["electric_energy_J"]


def _cli_cycle_summary(tmp_path, name: str, t, v_kmh) -> dict:
    """Write the trace ``t, v_kmh`` as ``name.csv``, run ``driveoff-sim cycle`` on it and
    return its summary.json."""
    import json

    from driveoff_sim.cli import main

    f = tmp_path / f"{name}.csv"
    f.write_text(
        "time_s,speed_kmh\n" + "\n".join(f"{a},{b}" for a, b in zip(t, v_kmh, strict=True))
    )
    main(["cycle", str(f), "--no-compare", "--out", str(tmp_path / name)])
    return json.loads((tmp_path / name / "summary.json").read_text())


def _graded_wltc(grade_pct: float):
    w = cycles.wltc3b()
    return cycles.cycle_from_arrays(
        "graded", w.time_s, w.speed_mps, np.full_like(w.speed_mps, grade_pct)
    )


def test_long_descent_keeps_lambda_positive_and_the_soc_window():
    """WLTC 3b on a -30 % slope: the recuperation offset and the PI integrator used to drive
    the A-ECMS equivalence factor to -1.0, so discharging was profitable and the motor drove
    against the friction brake; the SOC left the 30-70 % window (25.6 %)."""
    from driveoff_sim.params import default_vehicle

    r = cycle_sim.simulate(_graded_wltc(-30.0), options=cycle_sim.CycleOptions(mode="hybrid"))
    tr = r.trace
    lam0 = cycle_sim.CycleOptions().lambda0
    assert tr.equivalence_factor.min() >= cycle_sim.LAMBDA_MIN_FRACTION * lam0 - 1e-9
    assert not ((tr.em_torque_Nm > 0.0) & (tr.brake_torque_Nm < 0.0)).any()
    b = default_vehicle().battery
    assert b.min_soc_pct - 0.05 <= tr.soc_pct.min() and tr.soc_pct.max() <= b.max_soc_pct + 0.05
    assert abs(r.summary["energy_balance_residual_pct"]) < 1e-3


def test_a_tiny_battery_keeps_near_its_window_and_the_cli_says_when_it_leaves(tmp_path, capsys):
    """Review: a 10 Wh battery (allowed, 0.01 kWh) ran the urban slice at 14.6-83.1 % SOC
    without a word: the EMS checked the window only at each 0.5 s step's start. With the
    step-ahead check the motor stops at the edges; what is left (the spinning motor's
    no-load loss) is in the summary and on stderr."""
    import json

    import pandas as pd

    from driveoff_sim.cli import main

    veh = tmp_path / "tiny.toml"
    veh.write_text("[battery]\ncapacity_kWh = 0.01\n")
    out = tmp_path / "o"
    main(["cycle", "urban", "--vehicle", str(veh), "--no-compare", "--out", str(out)])
    s = json.loads((out / "summary.json").read_text())
    tr = pd.read_csv(out / "trace.csv")
    assert s["soc_min_pct"] == pytest.approx(tr.soc_pct.min())
    # 29.46-70.16 %; the idle motor's no-load loss took it to 27.1 % (it now generates its
    # own loss at the minimum); what is left is a 0.5 s step whose motor speeds up and the
    # 10 ms block before a cut in an upshift (10 ms of 15 kW is 0.4 pp of 10 Wh)
    assert 29.0 < s["soc_min_pct"] < 30.0 and 70.0 < s["soc_max_pct"] < 70.5
    assert 0.0 < s["soc_outside_window_s"] < 10.0
    # decoupled with traction asked, the car is never left without a drive (it stood
    # decoupled with no motor torque for 7.5 s over the slice, up to the 2 s mode dwell)
    dec = tr[(tr.phase == cycle_sim.PH_DECOUPLED) & (tr.gear > 0)]
    assert not ((dec.wheel_torque_request_Nm > 1.0) & (dec.em_torque_Nm <= 0.0)).any()
    assert "warning: the SOC left its window 30–70 %" in " ".join(capsys.readouterr().err.split())
    # the shipped battery stays inside and says nothing
    main(["cycle", "urban", "--no-compare", "--out", str(tmp_path / "d")])
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert s["soc_outside_window_s"] == 0.0 and "SOC left" not in capsys.readouterr().err


def test_a_narrow_soc_window_is_kept_by_the_idle_motor(tmp_path):
    """A 49-51 % window: at the minimum the motor generates its own no-load loss (1.05 x)
    instead of draining it at zero torque, which ended the urban slice at 48.3 % (review)."""
    from driveoff_sim.params import load_vehicle

    f = tmp_path / "narrow.toml"
    f.write_text("[battery]\nmin_soc_pct = 49.0\nmax_soc_pct = 51.0\n")
    veh = load_vehicle(f)
    r = cycle_sim.simulate(cycles.urban(), vehicle=veh, options=cycle_sim.CycleOptions())
    s = r.summary
    assert s["soc_min_pct"] >= 49.0 - 0.05 and s["soc_outside_window_s"] == 0.0
    assert abs(s["energy_balance_residual_pct"]) < 1e-6
    tr = r.trace
    # the rows' SOC is at their step's end: a step that starts below the minimum generates
    at_min = tr[(tr.soc_pct.shift(1) < 49.0) & (tr.phase == cycle_sim.PH_COARSE)]
    assert len(at_min) > 10 and (at_min.em_torque_Nm < 0.0).all()


def test_at_200_kmh_the_motor_stands_in_neutral_and_an_even_gear_overspeed_is_flagged(
    tmp_path, capsys
):
    """Review: at a constant 200 km/h in 7th the even shaft stayed in 6th, the motor at
    13 489 rpm against its 12 000 rpm limit, unable to give torque while its no-load loss
    drained the battery to -110.8 % SOC. With no even gear below 95 % of its speed limit the
    shaft is in neutral and the motor stands; where it must turn with an even driving gear
    (the upshift through 6th at 200 km/h) the overspeed is in the summary, on stderr and on
    the page."""

    from driveoff_sim.params import default_vehicle, pack_params

    p = pack_params(default_vehicle())
    v200 = 200.0 / 3.6
    assert cycle_sim._em_gear(7, v200, p) == 0 and cycle_sim._em_gear_open(v200, p) == 0
    assert cycle_sim._em_gear(7, 30.0, p) == 6 and cycle_sim._em_gear(5, 20.0, p) == 4
    assert cycle_sim._em_ratio(0, p) == 0.0
    t = np.arange(0.0, 301.0)
    const = cycles.cycle_from_arrays("c200", t, np.full_like(t, v200))
    r = cycle_sim.simulate(const, options=cycle_sim.CycleOptions())
    s = r.summary
    assert s["soc_min_pct"] == pytest.approx(50.0, abs=1e-9) and s["em_overspeed_s"] == 0.0
    assert (r.trace.em_speed_rpm == 0.0).all() and (r.trace.gear == 7).all()
    assert abs(s["energy_balance_residual_pct"]) < 1e-6
    tt = np.arange(0.0, 201.0)
    vv = np.interp(tt, [0.0, 5.0, 60.0, 150.0, 190.0, 200.0], [0, 0, 200, 200, 0, 0])
    s = _cli_cycle_summary(tmp_path, "h", tt, vv)
    assert s["em_overspeed_s"] > 0.0 and s["max_em_speed_rpm"] > 13000.0
    assert s["em_max_speed_rpm"] == pytest.approx(12000.0)
    assert 30.0 <= s["soc_min_pct"] and s["soc_max_pct"] <= 70.0
    assert "the motor ran above its 12000 rpm limit" in " ".join(capsys.readouterr().err.split())
    assert "Motor overspeed" in (tmp_path / "h" / "index.html").read_text(encoding="utf-8")


@pytest.mark.parametrize("grade", [0.0, 5.0])
def test_each_cycle_drive_off_row_closes_its_own_energy_balance(grade):
    """Physics review: a cycle's driveoffs.csv did not add up (fuel + electric against the
    kinetic energy and the losses): 811 J of 29.3 kJ on the flat (the engine's rotational
    energy, in no column), 4028 J of 37.2 kJ at 5 % (no grade column), -133 kJ for a drive-off
    that began rolling (kinetic_energy_J was 1/2 m v^2 at the end, not the gain), and
    electric_energy_J was the DC energy, so loss_battery_J was not part of it. Each row
    now closes: fuel (LHV) + electric = kinetic gain + engine + grade energy + losses."""
    from driveoff_sim.params import default_vehicle

    t = np.arange(0.0, 101.0)
    v = np.interp(t, [0, 5, 20, 35, 40, 45, 60, 100], [0, 0, 30, 30, 4, 4, 40, 40]) / 3.6
    r = cycle_sim.simulate(cycles.cycle_from_arrays("roll", t, v, np.full_like(t, grade)))
    d = r.driveoffs
    assert len(d) == 2 and list(d.from_standstill) == [1, 0]
    lhv = default_vehicle().ice.fuel_lhv_J_per_g
    e_in = d.fuel_g * lhv + d.electric_energy_J
    losses = d[[c for c in d.columns if c.startswith("loss_")]].sum(axis=1)
    e_out = d.kinetic_energy_J + d.engine_kinetic_energy_J + d.grade_energy_J + losses
    np.testing.assert_allclose(e_in - e_out, d.energy_residual_J, atol=1e-6)
    assert (d.energy_residual_J.abs() < 1e-6 * e_in).all()
    m = cycle_sim._m_vehicle(cycle_sim.pack_params(default_vehicle()))
    ke = 0.5 * m * (d.velocity_after_mps**2 - d.velocity_start_mps**2)
    np.testing.assert_allclose(d.kinetic_energy_J, ke, rtol=1e-12)
    assert (d.engine_kinetic_energy_J > 0.0).all()
    if grade > 0.0:
        assert (d.grade_energy_J > 0.0).all()
    else:
        assert (d.grade_energy_J == 0.0).all()


@pytest.mark.parametrize("grade", [5.0, 8.0])
def test_uphill_wltc_is_followed(grade):
    """The shift map is built on the flat; it is entered at the grade-equivalent acceleration,
    and the PI integral is limited (anti-windup). Before, WLTC 3b at +8 % was followed with
    dv_ACA 2.85 m/s (the car stayed in 5th gear at 1200 rpm, the request wound up to 126 kN m)."""
    r = cycle_sim.simulate(_graded_wltc(grade), options=cycle_sim.CycleOptions(mode="conventional"))
    assert r.summary["dv_aca_mps"] < 0.1
    assert r.trace.wheel_torque_request_Nm.max() < 5000.0


def test_steep_hill_start_does_not_hunt_or_drain_the_battery():
    """A 25 % hill, 1 m/s^2 to 15 m/s: 23 shifts (4-5, 2-3 hunting) and an SOC down to 22.7 %
    before the grade-equivalent shift map and the SOC window."""
    t = np.arange(0.0, 61.0)
    v = np.minimum(np.maximum(t - 5.0, 0.0), 15.0)
    r = cycle_sim.simulate(cycles.cycle_from_arrays("hill", t, v, np.full_like(t, 25.0)))
    assert r.summary["shifts"] <= 6
    assert r.trace.soc_pct.min() >= 30.0 - 0.05
    assert r.summary["dv_aca_mps"] < 0.2


def test_electric_driving_does_not_brake_a_positive_request():
    """The EMS has an exact candidate that meets the request with the engine decoupled (or
    fuel-cut); on the 41-point grid alone the friction brake took the overshoot of electric
    driving (about 400 steps of WLTC 3b braked under a positive request)."""
    r = cycle_sim.simulate(cycles.wltc3b(), options=cycle_sim.CycleOptions(mode="hybrid"))
    tr = r.trace
    bad = (tr.brake_torque_Nm < -1e-6) & (tr.wheel_torque_request_Nm > 1.0)
    assert int(bad.sum()) == 0


def test_traction_after_rolling_down_a_hill_couples_into_a_gear():
    """A car that rolled down a -10 % slope to 15 m/s without traction used to start a
    drive-off in first gear at 15 m/s (impulsive lock at 6870 rpm, 28 kJ of clutch heat,
    speed 15 -> 12.4 m/s) with the motor at up to 30 000 rpm in 2nd. It is now coupled into
    the shift-map gear, and the motor rides in an even gear within its speed limit."""
    from driveoff_sim.params import default_vehicle

    t = np.arange(0.0, 81.0)
    v = np.minimum(t * 0.5, 15.0)
    c = cycles.cycle_from_arrays("roll", t, v, np.where(t < 40.0, -10.0, 0.0))
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="hybrid"))
    assert len(r.driveoffs) == 0
    assert r.summary["clutch_heat_J"] < 2000.0
    assert r.trace.engine_speed_rpm.max() < 3000.0
    assert r.trace.em_speed_rpm.max() <= default_vehicle().em.max_speed_rpm
    assert r.summary["dv_aca_mps"] < 0.05


def test_upshift_late_in_a_long_cycle_finishes():
    """The upshift's phase clock was S[S_T] - t0: past t = 2^15 s its 1e-12 s phase
    boundaries fell below the clock's resolution and the preparation step stopped advancing
    (an endless loop that Ctrl-C could not stop)."""
    t = np.arange(0.0, 32861.0)
    v = np.clip(t - 32800.0, 0.0, 16.7)
    r = cycle_sim.simulate(
        cycles.cycle_from_arrays("late", t, v), options=cycle_sim.CycleOptions(mode="conventional")
    )
    assert (r.shifts.phased == 1).sum() >= 3
    assert r.summary["dv_aca_mps"] < 0.05


def test_long_cycles_keep_every_shift_drive_off_and_trace_row():
    """The kernels wrote into fixed buffers (2000 shifts, 500 drive-offs, a trace sized for
    mostly coarse steps) and silently dropped the rest; the tables now hold every event and
    add up to the summary."""
    w = cycles.wltc3b()
    n = 14  # about 2300 shifts
    t = np.concatenate([w.time_s + k * (w.time_s[-1] + 1.0) for k in range(n)])
    v = np.tile(w.speed_mps, n)
    r = cycle_sim.simulate(
        cycles.cycle_from_arrays("wltc x14", t, v),
        options=cycle_sim.CycleOptions(mode="conventional"),
    )
    assert r.summary["shifts"] > 2000
    assert len(r.shifts) == r.summary["shifts"]
    assert r.trace.time_s.iloc[-1] == pytest.approx(t[-1], abs=1.0)
    heat = r.shifts.heat_J.sum() + r.driveoffs.heat_J.sum()
    assert heat == pytest.approx(r.summary["clutch_heat_J"], rel=1e-9)
    # 600 stop-and-go drive-offs, mostly fine (1 ms, logged every 20 ms) phases
    t2 = np.arange(0.0, 3600.0, 0.5)
    v2 = np.clip(2.0 * np.sin(2.0 * np.pi * t2 / 6.0), 0.0, None)
    r2 = cycle_sim.simulate(cycles.cycle_from_arrays("stop-go", t2, v2))
    assert len(r2.driveoffs) == r2.summary["drive_offs"] > 500
    assert r2.trace.time_s.iloc[-1] == pytest.approx(t2[-1], abs=1.0)
    assert r2.trace.soc_pct.iloc[-1] == pytest.approx(r2.summary["soc_end_pct"], abs=0.01)


@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_trace_dt_adds_up_to_the_cycle_and_integrates_the_fuel(mode):
    """dt_s of the first coarse row after a fine (slip) phase covered only the coarse step, so
    sum(dt_s) fell short of the cycle (1799.19 s of WLTC 3b) and the fuel rate integrated to
    1036.6 g instead of the summary's 1044.8 g. In hybrid mode the engine's spin-up fuel at
    re-coupling after electric driving was booked outside the trace (0.6 % of WLTC 3b); it is
    now part of that step's logged rate."""
    w = cycles.wltc3b()
    r = cycle_sim.simulate(w, options=cycle_sim.CycleOptions(mode=mode))
    tr = r.trace
    assert tr.dt_s.sum() == pytest.approx(w.time_s[-1] - w.time_s[0], abs=0.6)
    assert (tr.fuel_rate_gps * tr.dt_s).sum() == pytest.approx(r.summary["fuel_g"], rel=1e-9)


def test_cli_cycle_soc_neutral_survives_a_failing_comparison(tmp_path, capsys, monkeypatch):
    """On the urban slice the plain ECMS comparison could not be made SOC-neutral; that used
    to fail the whole command (exit 2, nothing written) though the requested A-ECMS run
    converges. Now the requested run is written and the comparison is flagged. (Since the
    friction brake acts within upshifts the ECMS converges there, so its failure is forced.)"""
    import json

    from driveoff_sim import fuel
    from driveoff_sim.cli import main
    from psychodrive.errors import PsychodriveError

    real = fuel.soc_neutral

    def shoot(cycle, vehicle=None, options=None, **kw):
        if options is not None and options.strategy == "ecms":
            raise PsychodriveError("plain ECMS: the shooting method did not converge (forced)")
        return real(cycle, vehicle, options, **kw)

    monkeypatch.setattr(fuel, "soc_neutral", shoot)
    main(["cycle", "urban", "--soc-neutral", "--out", str(tmp_path)])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert abs(s["soc_end_pct"] - s["soc_start_pct"]) <= 0.05
    assert any("ecms" in n for n in s["comparison_notes"])
    assert "warning: comparison 'ecms'" in capsys.readouterr().err
    # the reported compute time covers every shooting run, not only the last
    assert s["compute_time_s"] > 2.0 * s["comparison"]["conventional"]["compute_time_s"] / max(
        s["comparison"]["conventional"]["shooting_iterations"], 1
    )


def test_cli_cycle_writes_all_or_nothing_and_drops_stale_outputs(tmp_path):
    import hashlib

    from driveoff_sim.cli import main

    out = tmp_path / "o"
    main(["cycle", "urban", "--out", str(out)])
    assert (out / "soc_ecms_vs_a_ecms.png").is_file()
    # a second run without comparison: the first run's comparison figures must not linger
    main(["cycle", "urban", "--mode", "conventional", "--no-compare", "--out", str(out)])
    assert not (out / "ice_operating_points_hybrid.png").exists()
    # a conventional run alone draws no SOC figure (a flat line titled "ECMS vs A-ECMS"
    # misled; UX audit): the first run's is removed too
    assert not (out / "soc_ecms_vs_a_ecms.png").exists()

    def digest():
        return {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir() if p.is_file()
        }

    before = digest()
    (out / "em_operating_points.png").mkdir()  # a target the next run cannot replace
    with pytest.raises(SystemExit) as exc:
        main(["cycle", "wltc3b", "--out", str(out)])
    assert exc.value.code == 2
    after = digest()
    after.pop("em_operating_points.png", None)
    assert after == before  # trace, summary, ... are still the urban run's
    assert not [p for p in out.iterdir() if p.name.startswith(".stage-")]


def test_cli_cycle_out_under_a_file_fails_before_simulating(tmp_path, capsys):
    from driveoff_sim.cli import main

    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["cycle", "wltc3b", "--out", str(f / "sub")])
    assert exc.value.code == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert f.read_text() == "x"


def test_vehicle_file_road_grade_applies_to_the_cycle(tmp_path):
    """[vehicle] road_grade_pct (a drive-off scenario key) was ignored by the cycle model;
    it now adds to the cycle's grade: the same result as the grade in the cycle file."""
    from driveoff_sim.params import load_vehicle

    f = tmp_path / "hill.toml"
    f.write_text("[vehicle]\nroad_grade_pct = 5.0\n")
    u = cycles.urban()
    opt = cycle_sim.CycleOptions(mode="conventional")
    a = cycle_sim.simulate(u, load_vehicle(f), opt)
    graded = cycles.cycle_from_arrays("u5", u.time_s, u.speed_mps, np.full_like(u.speed_mps, 5.0))
    b = cycle_sim.simulate(graded, None, opt)
    assert a.energy["grade_work_J"] > 1e5
    assert a.summary["fuel_g"] == pytest.approx(b.summary["fuel_g"], rel=1e-9)
    f.write_text("[vehicle]\nroad_grade_pct = 25.0\n")
    steep = cycles.cycle_from_arrays("u10", u.time_s, u.speed_mps, np.full_like(u.speed_mps, 10.0))
    with pytest.raises(
        PsychodriveError, match=r"road_grade_pct = 25 % plus the grade of cycle arrays reaches 35 %"
    ):
        cycle_sim.simulate(steep, load_vehicle(f), opt)
    # downhill: the sign is kept ('reaches 60 %' for -60 %)
    f.write_text("[vehicle]\nroad_grade_pct = -30.0\n")
    down = cycles.cycle_from_arrays("d", u.time_s, u.speed_mps, np.full_like(u.speed_mps, -30.0))
    with pytest.raises(PsychodriveError, match=r"reaches -60 % at t = 0 s"):
        cycle_sim.simulate(down, load_vehicle(f), opt)


def test_cli_cycle_out_on_another_file_system(tmp_path):
    """The staging folder lives inside --out: moving into a folder on another file system
    (a symlink to /dev/shm, a bind mount) failed with EXDEV after the whole simulation."""
    import os
    from pathlib import Path

    from driveoff_sim.cli import main

    shm = Path("/dev/shm")
    if not shm.is_dir() or os.stat(shm).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("no second file system to write to")
    target = Path(os.path.realpath(shm)) / f"psychodrive-test-{os.getpid()}"
    target.mkdir()
    try:
        link = tmp_path / "link"
        link.symlink_to(target)
        main(["cycle", "urban", "--no-compare", "--out", str(link)])
        assert (target / "summary.json").is_file()
        assert not [p for p in target.iterdir() if p.name.startswith(".stage-")]
    finally:
        import shutil

        shutil.rmtree(target, ignore_errors=True)


def test_cli_cycle_failed_write_leaves_no_new_folders(tmp_path, monkeypatch):
    from driveoff_sim import cycle_sim as cs
    from driveoff_sim.cli import main

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cs, "plot_cycle_figures", broken)
    with pytest.raises(SystemExit) as exc:
        main(["cycle", "urban", "--no-compare", "--out", str(tmp_path / "a" / "b" / "c")])
    assert exc.value.code == 2
    assert list(tmp_path.iterdir()) == []


def test_cli_out_through_a_broken_symlink_fails_first(tmp_path, capsys):
    from driveoff_sim.cli import main

    (tmp_path / "dang").symlink_to(tmp_path / "nowhere" / "zzz")
    with pytest.raises(SystemExit) as exc:
        main(["clutch-life", "--out", str(tmp_path / "dang" / "x")])
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert "broken symbolic link" in out.err and "lifetime" not in out.out


@pytest.mark.parametrize("grade", [0.0, 25.0])
def test_energy_balance_closes_to_round_off_when_the_car_stops(grade):
    """When the resistances alone stop the car within a step, their work is booked up to the
    stop only; booking it over the whole step leaked energy (-194 J on a 25 % hill start,
    the whole -5e-6 % residual of flat WLTC 3b)."""
    if grade == 0.0:
        c = cycles.wltc3b()
    else:
        t = np.arange(0.0, 61.0)
        c = cycles.cycle_from_arrays(
            "hill", t, np.minimum(np.maximum(t - 5.0, 0.0), 15.0), np.full_like(t, grade)
        )
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="conventional"))
    assert abs(r.energy["residual_J"]) < 1e-3


def _w_idle_rad_s():
    from driveoff_sim.params import default_vehicle

    return default_vehicle().ice.idle_speed_rpm * np.pi / 30.0


def _lock_speed_mps():
    """Vehicle speed at which first gear runs the engine at 1.02 x idle."""
    from driveoff_sim.params import default_vehicle

    veh = default_vehicle()
    i1 = veh.transmission.ratios_incl_final_drive[0]
    return cycle_sim.LOCK_MIN_FRACTION * _w_idle_rad_s() * veh.vehicle.dynamic_radius_m / i1


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
@pytest.mark.parametrize("grade", [0.0, 25.0])
def test_a_strong_launch_is_one_drive_off_locked_above_idle(mode, grade):
    """A 5 km/h/s launch on the flat, and a 25 % hill start: the clutch controller pulled the
    engine to 470 rpm (rate-limited release) and locked first gear there; the coarse phase
    opened it again and counted a new drive-off (2 on the flat, 3 on the hill)."""
    t = np.arange(0.0, 31.0)
    v = np.minimum(np.maximum(t - 1.0, 0.0) * 5.0 / 3.6, 30.0 / 3.6)
    c = cycles.cycle_from_arrays("launch", t, v, np.full_like(t, grade))
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode=mode))
    assert len(r.driveoffs) == 1
    d = r.driveoffs.iloc[0]
    assert d.locked_up == 1
    assert d.velocity_after_mps >= _lock_speed_mps() - 1e-6
    launch = r.trace[r.trace.phase == cycle_sim.PH_LAUNCH]
    floor = 0.9 if grade == 0.0 else 0.75
    assert launch.engine_speed_rpm.min() >= floor * _w_idle_rad_s() * 30.0 / np.pi
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_creeping_below_idle_speed_is_one_slipping_drive_off(mode):
    """Creeping at 1 m/s (below first-gear idle speed) for 47 s: the launch was forced to
    lock after 20 s below idle and restarted, 4 drive-offs, with the engine sagging to
    550 rpm on its drag. Now the clutch slips throughout under idle-speed control, and the
    drive-off ends unlocked when the cycle brakes."""
    t = np.arange(0.0, 61.0)
    v = np.where((t > 2.0) & (t < 50.0), 1.0, 0.0)
    r = cycle_sim.simulate(
        cycles.cycle_from_arrays("creep", t, v), options=cycle_sim.CycleOptions(mode=mode)
    )
    assert len(r.driveoffs) == 1
    d = r.driveoffs.iloc[0]
    assert d.locked_up == 0
    assert 40.0 < d.duration_s < 50.0
    launch = r.trace[r.trace.phase == cycle_sim.PH_LAUNCH]
    assert launch.engine_speed_rpm.min() >= 0.9 * _w_idle_rad_s() * 30.0 / np.pi
    assert r.summary["dv_aca_mps"] < 0.2
    assert r.trace.v_mps.iloc[-1] == pytest.approx(0.0, abs=1e-9)  # braked to a stop


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_stop_before_lock_up_brakes_with_the_clutch_open(mode):
    """Crawl to 3 km/h and stop again before first gear can lock: the launch used to go on
    without a brake until its 20 s limit (the car rolled on while the cycle stood)."""
    t = np.arange(0.0, 16.0)
    v = np.array([0, 0, 0, 1.5, 3, 3, 3, 1.5, 0, 0, 0, 0, 0, 0, 0, 0]) / 3.6
    r = cycle_sim.simulate(
        cycles.cycle_from_arrays("stop-go", t, v), options=cycle_sim.CycleOptions(mode=mode)
    )
    assert len(r.driveoffs) == 1
    assert r.driveoffs.locked_up.iloc[0] == 0
    assert r.driveoffs.duration_s.iloc[0] < 6.0
    late = r.trace[r.trace.time_s >= 9.0]
    assert (late.v_mps.abs() < 1e-9).all()
    assert r.summary["dv_aca_mps"] < 0.05


def test_cycle_ending_in_a_drive_off_keeps_the_clutch_slipping():
    """A cycle that ends while the clutch still slips: the launch was locked at the last
    instant, a momentum exchange that changed the final speed after the last trace row."""
    t = np.arange(0.0, 6.0)
    v = np.maximum(t - 3.0, 0.0) * 2.0 / 3.6
    r = cycle_sim.simulate(
        cycles.cycle_from_arrays("cut", t, v), options=cycle_sim.CycleOptions(mode="conventional")
    )
    d = r.driveoffs.iloc[0]
    assert d.locked_up == 0
    assert d.velocity_after_mps == pytest.approx(r.trace.v_mps.iloc[-1], abs=1e-3)
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


def test_equivalence_factor_follows_the_soc_through_a_drive_off():
    """The drive-off EMS froze λ at the drive-off's start, so λ jumped by 0.06-0.11 when the
    coarse phase took over after lock-up (WLTC 3b, A-ECMS). It now follows the SOC every
    10 ms block: the step from the last drive-off row to the next row is small against the
    drift within the drive-off."""
    r = cycle_sim.simulate(cycles.wltc3b())
    ph = r.trace.phase.to_numpy()
    lam = r.trace.equivalence_factor.to_numpy()
    starts = np.flatnonzero((ph[1:] == cycle_sim.PH_LAUNCH) & (ph[:-1] != cycle_sim.PH_LAUNCH)) + 1
    assert len(starts) == len(r.driveoffs) >= 5
    for s in starts:
        e = s
        while ph[e] == cycle_sim.PH_LAUNCH:
            e += 1
        drift = lam[s:e].max() - lam[s:e].min()
        assert drift > 0.02
        assert abs(lam[e] - lam[e - 1]) < 0.2 * drift


def _run(t, v, grade=0.0, mode="conventional"):
    c = cycles.cycle_from_arrays("c", t, v, np.full_like(t, grade, dtype=float))
    return cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode=mode))


def test_a_dip_during_a_drive_off_does_not_restart_it_every_step():
    """The exit on a braking request looked 10 ms ahead, the coarse phase's start 0.5 s: in a
    V-shaped dip a drive-off ended and restarted every millisecond (277 drive-offs instead
    of 2, most of 1 ms). Review finding."""
    t = np.arange(15.0)
    v = np.array([0, 0, 0, 1.0, 1.5, 1.5, 0.9, 0.3, 2.0, 2.0, 2.0, 1.0, 0, 0, 0])
    r = _run(t, v)
    assert len(r.driveoffs) <= 3
    assert (r.driveoffs.duration_s >= cycle_sim.LAUNCH_MIN_S - 1e-9).all()
    assert r.trace.dt_s.max() <= 0.5 + 0.02 + 1e-9  # no trace gap (coarse step + 20 ms log)


@pytest.mark.parametrize(
    ("grade", "mode"), [(4.0, "hybrid"), (8.0, "hybrid"), (8.0, "conventional")]
)
def test_a_crawl_above_lock_speed_locks_after_the_force_lock_time(grade, mode):
    """Crawling at 1.9 m/s (above first-gear idle speed) uphill: with the EM driving, the
    engine sat at its plateau speed above the clutch speed, so the slip never closed; the
    clutch slipped for 208 s and the battery ran down to 29.9 % (was 46.9 % with the old
    20 s lock). Review finding."""
    t = np.arange(221.0)
    v = np.interp(t, [0, 2, 6, 210, 214, 220], [0, 0, 1.9, 1.9, 0, 0])
    r = _run(t, v, grade, mode)
    # (a conventional car creeps again to follow the final gentle stop uphill)
    assert len(r.driveoffs) == 1 or (r.driveoffs.time_s.iloc[1:] > 205.0).all()
    d = r.driveoffs.iloc[0]
    assert d.locked_up == 1
    assert d.duration_s <= cycle_sim.LAUNCH_FORCE_LOCK_S + 3.0 + 0.01  # controlled closing
    assert r.summary["soc_end_pct"] > 40.0
    assert r.summary["clutch_heat_J"] < 20000.0


def test_cruising_at_the_lock_speed_does_not_cycle_the_clutch():
    """Lock-up and re-opening used the same 1.02 x idle, without hysteresis: cruising at
    1.8 m/s on a 3 % grade locked, dropped below the threshold in one coarse step and
    relaunched every ~4.8 s (14 drive-offs, 31.9 kJ, Δv_ACA 0.151). Review finding."""
    t = np.arange(81.0)
    v = np.interp(t, [0, 2, 5, 70, 73, 80], [0, 0, 1.8, 1.8, 0, 0])
    r = _run(t, v, 3.0)
    assert len(r.driveoffs) == 1
    assert r.summary["dv_aca_mps"] < 0.05
    assert cycle_sim.OPEN_FRACTION < cycle_sim.LOCK_MIN_FRACTION


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_a_stop_without_braking_ends_the_drive_off(mode):
    """Crawl, stop on a 10 % uphill (no braking request: the grade stops the car), crawl
    again: the drive-off went on through the stop as one 118 s drive-off at 1 ms. It now
    ends at standstill, and the second crawl is a drive-off of its own. Review finding."""
    t = np.arange(121.0)
    v = np.interp(t, [0, 2, 4, 20, 22, 60, 62, 80, 84, 120], [0, 0, 1, 1, 0, 0, 1, 1, 0, 0])
    r = _run(t, v, 10.0, mode)
    assert len(r.driveoffs) == 2
    assert (r.driveoffs.locked_up == 0).all()
    assert r.driveoffs.duration_s.max() < 30.0
    stand = r.trace[(r.trace.time_s > 30.0) & (r.trace.time_s < 58.0)]
    assert (stand.phase != cycle_sim.PH_LAUNCH).all()
    assert (stand.v_mps.abs() < 1e-6).all()


@settings(max_examples=300, deadline=None)
@given(st.floats(-50.0, 400.0), st.floats(40.0, 700.0))
def test_app_for_torque_inverts_the_desired_torque_map(t_req, w_e):
    """The exact node walk that replaced the 30-step bisection: the returned APP reproduces
    the requested torque wherever it is inside the map's 1-60 % range, and clamps outside."""
    from driveoff_sim.maps import M_TDES, build_maps, interp2
    from driveoff_sim.params import default_vehicle

    ms = build_maps(default_vehicle())
    app = cycle_sim._app_for_torque(ms.maps, ms.moff, t_req, w_e)
    assert 1.0 <= app <= 60.0
    t_lo = interp2(ms.maps, ms.moff[M_TDES], 1.0, w_e)
    t_hi = interp2(ms.maps, ms.moff[M_TDES], 60.0, w_e)
    if t_req <= t_lo:
        assert app == 1.0
    elif t_req >= t_hi:
        assert app == 60.0
    else:
        assert interp2(ms.maps, ms.moff[M_TDES], app, w_e) == pytest.approx(t_req, abs=1e-9)


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_a_downhill_creep_is_braked_to_the_cycle(mode):
    """Creeping at 1 m/s on a -1.1 % slope: the drive-off had no brake and its exit needed a
    decelerating cycle, so the car ran up to 0.8 m/s ahead for minutes (Δv_ACA 0.573,
    second review). The driver now brakes against the creep torque."""
    t = np.arange(200.0)
    v = np.interp(t, [0, 2, 3, 190, 192, 200], [0, 0, 1, 1, 0, 0])
    r = _run(t, v, -1.1, mode)
    assert r.summary["dv_aca_mps"] < 0.05
    launch = r.trace[r.trace.phase == cycle_sim.PH_LAUNCH]
    assert (launch.brake_torque_Nm < 0.0).any()
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


def test_cruising_inside_the_hysteresis_band_locks_after_the_force_lock_time():
    """At 1.75 m/s (0.99 x idle in first gear) on 8 % the drive-off never locked (lock needs
    1.02 x idle) and slipped for 199 s with 211 kJ, while 1.77 m/s locked at once (second
    review). Past the force-lock time it now locks from 0.97 x idle."""
    t = np.arange(200.0)
    r = _run(t, np.full_like(t, 1.75), 8.0)  # starts rolling inside the band
    assert r.driveoffs.duration_s.max() <= cycle_sim.LAUNCH_FORCE_LOCK_S + 3.5
    assert r.summary["clutch_heat_J"] < 40000.0


def test_the_force_lock_closes_the_slip_under_control():
    """The 20 s force-lock was an impulsive lock with the engine 350 rpm above the clutch:
    a speed step of about 0.15 m/s in 1 ms (second review). It now targets the clutch speed,
    so the car's acceleration stays that of a drive-off."""
    t = np.arange(60.0)
    v = np.interp(t, [0, 2, 6, 50, 54, 59], [0, 0, 1.85, 1.85, 0, 0])
    r = _run(t, v, 12.0, "hybrid")
    tr = r.trace
    fine = tr[(tr.phase == cycle_sim.PH_LAUNCH) & (tr.time_s > 10.0)]
    acc = np.diff(fine.v_mps.to_numpy()) / fine.dt_s.to_numpy()[1:]
    assert np.abs(acc).max() < 1.5
    assert r.driveoffs.locked_up.iloc[0] == 1
    # the last drive-off row: the engine is already down at the clutch speed
    last = fine.iloc[-1]
    w_co_rpm = last.v_mps / 0.31 * 14.736 * 30.0 / np.pi
    assert abs(last.engine_speed_rpm - w_co_rpm) < 60.0


def test_a_fixed_pedal_that_cannot_climb_is_not_locked_at_standstill():
    """With a fixed 20 % APP on a 20 % grade the car cannot move; the 20 s rule locked first
    gear at standstill anyway and the engine's momentum threw the car to 0.43 m/s (101 kJ per
    lock, second review)."""
    t = np.arange(120.0)
    v = np.interp(t, [0, 2, 6, 100, 105, 119], [0, 0, 2, 2, 0, 0])
    c = cycles.cycle_from_arrays("c", t, v, np.full_like(t, 20.0))
    r = cycle_sim.simulate(
        c, options=cycle_sim.CycleOptions(mode="conventional", driveoff_app_pct=20.0)
    )
    assert (r.driveoffs.locked_up == 0).all()
    assert r.trace.v_mps.max() < 0.05


@pytest.mark.parametrize("dt_coarse", [0.25, 1.0])
def test_short_stops_split_drive_offs_at_any_coarse_step(dt_coarse):
    """1 s stops on a 10 % hill: with dt_coarse 1 s the standstill exit looked past the stop
    and merged the ten drive-offs into one of 69 s (second review)."""
    tt, vv, t0 = [], [], 0.0
    for _ in range(10):
        for d, x in ((2, 0.0), (1, 0.8), (2, 1.2), (1, 0.3), (1, 0.0)):
            tt.append(t0)
            vv.append(x)
            t0 += d
    t = np.array(tt)
    c = cycles.cycle_from_arrays("pulses", t, np.array(vv), np.full_like(t, 10.0))
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(dt_coarse_s=dt_coarse))
    # (a stop the car does not reach before the cycle moves on joins two drive-offs)
    assert len(r.driveoffs) >= 7
    assert r.driveoffs.duration_s.max() < 15.0


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_the_force_lock_grace_runs_from_the_start_of_the_controlled_closing(mode):
    """The 3 s grace of the controlled closing was counted from the drive-off's start, so a
    creep that reached 0.97 x idle only after 23 s was locked impulsively at once (a
    1.708 -> 1.850 m/s step; final review)."""
    t = np.arange(60.0)
    v = np.interp(t, [0, 2, 3, 29, 35, 50, 54, 59], [0, 0, 1, 1, 4, 4, 0, 0])
    r = _run(t, v, 0.0, mode)
    tr = r.trace
    d = r.driveoffs.iloc[0]
    end = d.time_s + d.duration_s
    last = tr[(tr.phase == cycle_sim.PH_LAUNCH) & (tr.time_s <= end + 1e-9)].iloc[-1]
    w_co_rpm = last.v_mps / 0.31 * 14.736 * 30.0 / np.pi
    assert d.locked_up == 1
    assert abs(last.engine_speed_rpm - w_co_rpm) < 80.0  # slip closed, no impulsive lock
    assert r.driveoffs.locked_up.dtype.kind == "i"


@pytest.mark.parametrize("grade", [5.0, 10.0])
def test_a_gentle_stop_uphill_is_followed_by_creeping(grade):
    """A conventional car decelerating from 2.6 m/s to 0 over 25 s uphill: first gear opened
    at 0.95 x idle and, the cycle decelerating, no drive-off started, so the grade stopped
    the car up to 1.5 m/s short of the cycle (Δv_ACA 0.19-0.21). Behind the cycle under
    traction, the clutch now creeps again."""
    t = np.arange(0.0, 60.0)
    v = np.interp(t, [0, 2, 8, 20, 45, 59], [0, 0, 2.6, 2.6, 0, 0])
    r = _run(t, v, grade)
    assert r.summary["dv_aca_mps"] < 0.06
    assert (r.trace.v_des_mps - r.trace.v_mps).max() < 0.9
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


@pytest.mark.parametrize("grade", [5.0, 10.0])
def test_creeps_while_rolling_are_told_apart_from_drive_offs_from_standstill(grade):
    """The creep that follows a gentle stop uphill starts while the car rolls: it is a row of
    driveoffs.csv like a drive-off, so its start speed and a from_standstill flag say which
    rows are standstill-to-motion starts, and the summary counts those apart."""
    t = np.arange(0.0, 60.0)
    v = np.interp(t, [0, 2, 8, 20, 45, 59], [0, 0, 2.6, 2.6, 0, 0])
    r = _run(t, v, grade)
    d = r.driveoffs
    assert d.from_standstill.dtype.kind == "i"
    assert len(d) >= 2  # the start, then at least one creep behind the decelerating cycle
    assert d.from_standstill.iloc[0] == 1 and d.velocity_start_mps.iloc[0] == 0.0
    rolling = d[d.from_standstill == 0]
    assert len(rolling) >= 1 and (rolling.velocity_start_mps >= cycle_sim.STANDSTILL_MPS).all()
    # the start speed is the car's speed in the trace at the row's time
    for row in d.itertuples():
        k = int(np.searchsorted(r.trace.time_s.to_numpy(), row.time_s))
        assert (
            r.trace.v_mps.iloc[max(k - 1, 0) : k + 2].sub(row.velocity_start_mps).abs().min() < 0.05
        )
    assert r.summary["drive_offs_from_standstill"] == int(d.from_standstill.sum()) == 1
    assert r.summary["drive_offs"] == len(d)


@pytest.mark.parametrize("strategy", ["a-ecms", "ecms"])
def test_a_long_idling_stop_charges_at_standstill_and_keeps_the_soc_window(strategy):
    """An hour of idling at a stop started at 33 % SOC: the motor's no-load loss drained the
    battery through the lower SOC limit (a 9 h stop went down to -11 % SOC), and the A-ECMS
    integral wound up, so the drive after the stop overshot the 50 % target to 68.5 %. Now
    the engine charges the battery through C2 at standstill below the limit, and the
    equivalence factor stops at 3 x lambda0."""
    t = np.concatenate([np.arange(0.0, 3600.0, 5.0), 3600.0 + np.arange(0.0, 1201.0)])
    v = np.interp(t, [0, 3605, 3615, 4700, 4710, 4721], [0, 0, 10, 10, 0, 0])
    opt = cycle_sim.CycleOptions(strategy=strategy, soc_start_pct=33.0)
    r = cycle_sim.simulate(cycles.cycle_from_arrays("stop", t, v), options=opt)
    tr = r.trace
    veh_min = 30.0
    assert tr.soc_pct.min() > veh_min - 0.05
    charging = tr[(tr.time_s < 3600.0) & (tr.v_mps == 0.0) & (tr.em_torque_Nm < 0.0)]
    assert len(charging) > 0
    # its own phase code, so the ICE operating-point figures show these load points
    assert (charging.phase == cycle_sim.PH_CHARGE).all()
    assert (tr.phase == cycle_sim.PH_CHARGE).sum() == len(charging)
    # the charging engine runs above its idle torque at idle speed; the car stands still
    assert (charging.engine_torque_Nm > 0.0).all()
    assert np.allclose(charging.engine_speed_rpm, tr.engine_speed_rpm.iloc[0])
    # booked as ICE charging (not recuperation), and the balance closes
    assert r.energy["battery_charge_ice_J"] > 1e5
    # recuperation only from the stop of the drive at 10 m/s (at most its kinetic energy)
    assert r.energy["battery_charge_recuperation_J"] < 0.5 * 1700.0 * 10.0**2
    assert r.energy["battery_charge_ice_J"] > 5.0 * r.energy["battery_charge_recuperation_J"]
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6
    # the band above the limit: charging stops within 2 pp (+ one coarse step)
    after = tr[(tr.time_s >= charging.time_s.iloc[0]) & (tr.time_s < 3600.0)]
    assert after.soc_pct.max() < veh_min + 2.0 + 0.3
    lam0 = r.summary["lambda0"]
    assert tr.equivalence_factor.max() <= cycle_sim.LAMBDA_MAX_FRACTION * lam0 + 1e-9
    # the 18 min drive after the stop recharges towards the 50 % target without a wound-up
    # integral overshooting it (without the ceiling: lambda 44 = 20 lambda0, SOC to 68.5 %)
    drive = tr[tr.time_s > 3600.0]
    assert drive.soc_pct.max() < 50.5
    assert drive.soc_pct.iloc[-1] > drive.soc_pct.iloc[0] + 3.0


@pytest.fixture(scope="module")
def wltc_start_stop():
    w = cycles.wltc3b()
    runs = {}
    for mode in ("conventional", "hybrid"):
        for ss in (False, True):
            o = cycle_sim.CycleOptions(mode=mode, start_stop=ss)
            runs[mode, ss] = cycle_sim.simulate(w, options=o)
    return runs


def test_start_stop_saves_exactly_the_idle_fuel_less_the_restarts(wltc_start_stop):
    """Conventional WLTC 3b: with the engine off at stops the drive itself is unchanged, so
    the fuel difference is the idle fuel rate (read from the run without start-stop) times
    the engine-off time, less the restarts — each the restart energy of fuel-improvement's
    credit (crankshaft to idle at 300 rad/s², kinetic energy + drag work) at 30 %."""
    from driveoff_sim import fuel
    from driveoff_sim.params import default_vehicle

    off, on = wltc_start_stop["conventional", False], wltc_start_stop["conventional", True]
    s = on.summary
    tr0 = off.trace
    idle = tr0[(tr0.phase == cycle_sim.PH_DECOUPLED) & (tr0.v_mps <= 0.01)].fuel_rate_gps
    assert idle.std() < 1e-12  # one idle operating point
    veh = default_vehicle()
    per_restart = fuel.restart_energy_J(veh.ice.idle_speed_rpm * np.pi / 30, veh) / (
        fuel.RESTART_EFFICIENCY * veh.ice.fuel_lhv_J_per_g
    )
    # one restart per stop long enough to switch off for (START_STOP_MIN_OFF_S after the
    # coarse step), the final stop excepted: WLTC 3b's 2 s stop at 530 s idles
    w = cycles.wltc3b()
    z = w.speed_mps <= 0.0
    starts = np.flatnonzero(z & ~np.r_[False, z[:-1]])
    ends = np.flatnonzero(z & ~np.r_[z[1:], False])
    long_stops = [
        w.time_s[e] - w.time_s[b]
        for b, e in zip(starts, ends, strict=True)
        if e < len(z) - 1 and w.time_s[e] - w.time_s[b] >= cycle_sim.START_STOP_MIN_OFF_S + 1.0
    ]
    assert s["engine_restarts"] == len(long_stops) == 7
    assert s["restart_fuel_g"] == pytest.approx(7 * per_restart, rel=1e-9)
    assert 0.03 < per_restart < 0.2  # g: ~0.8 kJ at 30 %
    saved = off.summary["fuel_g"] - s["fuel_g"]
    assert saved == pytest.approx(idle.iloc[0] * s["engine_off_s"] - s["restart_fuel_g"], rel=1e-6)
    # engine-off time: most of the cycle's standstill (restart one coarse step early)
    stand = float(np.sum(np.diff(w.time_s)[(w.speed_mps[:-1] == 0) & (w.speed_mps[1:] == 0)]))
    assert 0.85 * stand < s["engine_off_s"] < stand
    # the drive is unchanged
    assert s["dv_aca_mps"] == pytest.approx(off.summary["dv_aca_mps"], rel=1e-9)
    assert s["clutch_heat_J"] == pytest.approx(off.summary["clutch_heat_J"], rel=1e-9)
    assert off.summary["engine_restarts"] == 0 and off.summary["engine_off_s"] == 0


@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_start_stop_trace_and_energy_balance(wltc_start_stop, mode):
    r = wltc_start_stop[mode, True]
    tr = r.trace
    eo = tr[tr.phase == cycle_sim.PH_ENGINE_OFF]
    assert len(eo) and (eo.engine_speed_rpm == 0).all() and (eo.fuel_rate_gps == 0).all()
    assert (eo.v_mps <= 0.01).all() and (eo.v_des_mps == 0).all()
    assert eo.dt_s.sum() == pytest.approx(r.summary["engine_off_s"], rel=1e-9)
    # the restart fuel is logged with the step it happens in: the trace misses the summary
    # by exactly what it misses without start-stop (a restart left out of the trace, 0.06 g,
    # fell within a relative tolerance; review finding)
    base_tr = wltc_start_stop[mode, False].trace
    gap = r.summary["fuel_g"] - (tr.fuel_rate_gps * tr.dt_s).sum()
    base_gap = (
        wltc_start_stop[mode, False].summary["fuel_g"]
        - (base_tr.fuel_rate_gps * base_tr.dt_s).sum()
    )
    assert gap == pytest.approx(base_gap, abs=1e-4)
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6
    base = wltc_start_stop[mode, False]
    assert r.summary["fuel_g"] < base.summary["fuel_g"] - 10.0
    if mode == "hybrid":  # the battery does not notice: no EM use at standstill either way
        assert r.summary["soc_end_pct"] == pytest.approx(base.summary["soc_end_pct"], abs=0.01)


def test_start_stop_keeps_standstill_charging():
    """Below the SOC limit the engine must run at a stop to charge the battery through C2
    (the hour-long stop above): start-stop restarts it for that, and stops it again."""
    t = np.concatenate([np.arange(0.0, 3600.0, 5.0), 3600.0 + np.arange(0.0, 1201.0)])
    v = np.interp(t, [0, 3605, 3615, 4700, 4710, 4721], [0, 0, 10, 10, 0, 0])
    opt = cycle_sim.CycleOptions(soc_start_pct=33.0, start_stop=True)
    r = cycle_sim.simulate(cycles.cycle_from_arrays("stop", t, v), options=opt)
    tr = r.trace
    assert tr.soc_pct.min() > 30.0 - 0.05
    stop = tr[tr.time_s < 3600.0]
    assert (stop.phase == cycle_sim.PH_ENGINE_OFF).any()
    assert (stop.phase == cycle_sim.PH_CHARGE).any()
    # every charging spell began with a restart: restarts = drive-offs + charging spells
    chg = (tr.phase == cycle_sim.PH_CHARGE).to_numpy()
    spells = int(np.sum(chg[1:] & ~chg[:-1]) + chg[0])
    assert r.summary["engine_restarts"] == spells + r.summary["drive_offs_from_standstill"]
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


@pytest.mark.parametrize("dt_coarse", [0.25, 0.5, 1.0])
def test_start_stop_never_costs_fuel_at_short_stops(dt_coarse):
    """Ten 1 s stops: switching off for a step or two cost 0.22 g more than idling
    (10 restarts at 0.06 g; review finding). The engine now stops only when the cycle stands
    START_STOP_MIN_OFF_S after the step."""
    t, v, tt = [0.0], [0.0], 0.0
    for _ in range(10):
        for a, b in ((tt + 1, 0.0), (tt + 5, 8.0), (tt + 15, 8.0), (tt + 19, 0.0), (tt + 20, 0.0)):
            t.append(a)
            v.append(b)
        tt += 20
    c = cycles.cycle_from_arrays("short", np.array(t), np.array(v))
    base = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(dt_coarse_s=dt_coarse))
    ss = cycle_sim.simulate(
        c, options=cycle_sim.CycleOptions(dt_coarse_s=dt_coarse, start_stop=True)
    )
    assert ss.summary["engine_restarts"] == 0
    assert ss.summary["fuel_g"] <= base.summary["fuel_g"] + 1e-9


def test_start_stop_a_creep_at_a_stop_does_not_restart_the_engine():
    """On a -4 % grade the car creeps at up to 0.06 m/s while the cycle stands; every creep
    restarted the engine (8 restarts for 2 stops; review finding)."""
    t = np.arange(0, 81.0)
    v = np.where(((t > 5) & (t < 20)) | ((t > 45) & (t < 60)), 5.0, 0.0)
    c = cycles.Cycle("creep", t, v, np.full_like(t, -4.0), "test")
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(start_stop=True))
    assert r.summary["engine_restarts"] == r.summary["drive_offs_from_standstill"] == 2
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


def test_cycle_page_wltc_phases_modes_and_settings(tmp_path):
    """The WLTC 3b page splits the fuel by phase (the phase distances are the cycle's own,
    data README: 3.095 / 4.756 / 7.162 / 8.254 km), gives the time per operating mode (adding
    up to the cycle) and the run's settings (UX audit: missing for a calibration engineer)."""
    import json
    import re

    from driveoff_sim.cli import main

    out = tmp_path / "w"
    main(["cycle", "wltc3b", "--no-compare", "--out", str(out)])
    html = (out / "index.html").read_text(encoding="utf-8")
    s = json.loads((out / "summary.json").read_text())
    phases = html.split('data-table="phases"')[1].split("</table>")[0]
    vals = [float(v) for v in re.findall(r'data-v="([^"]+)"', phases)]
    dist, fuel = vals[0::2], vals[1::2]
    assert np.allclose(np.array(dist) / 1e3, [3.095, 4.756, 7.162, 8.254], rtol=0.01)
    assert sum(fuel) == pytest.approx(s["fuel_g"], rel=1e-9)
    # CO2 per phase [g/km] (shown to 0.1): the phases' CO2 adds up to the summary's
    co2 = [float(c) for c in re.findall(r'data-col="co2">([0-9.]+)<', phases)]
    assert len(co2) == 4
    assert sum(c * d / 1e3 for c, d in zip(co2, dist, strict=True)) == pytest.approx(
        s["co2_g"], rel=0.003
    )
    # the phases' SOC changes (shown to 0.01 pp) add up to the cycle's
    d_soc = [  # printed with a real minus sign
        float(c.replace("−", "-")) for c in re.findall(r'data-col="dsoc">(−?[0-9.]+)<', phases)
    ]
    assert len(d_soc) == 4
    assert sum(d_soc) == pytest.approx(s["soc_end_pct"] - s["soc_start_pct"], abs=0.021)
    assert sum(s["time_in_mode_s"].values()) == pytest.approx(1800.0, abs=0.6)
    modes = html.split('data-table="modes"')[1].split("</table>")[0]
    assert sum(float(v) for v in re.findall(r'data-v="([^"]+)"', modes)) == pytest.approx(
        1800.0, abs=0.6
    )
    settings = html.split('data-table="settings"')[1].split("</table>")[0]
    assert "0.5 s" in settings and "0.001 s" in settings and "A-ECMS" in settings
    assert "The requested run (no comparison runs" in html


def test_a_short_lag_and_an_engine_overspeed_are_flagged(tmp_path, capsys):
    """A 50 -> 120 km/h step in 3 s inside a long cruise left the car 12.7 m/s behind for
    18 s with a Δv_ACA of 0.08 m/s: no warning; 0 -> 120 km/h in 3 s ran the engine at
    8188 rpm, beyond its 7500 rpm, silently (UX audit)."""
    import json

    from driveoff_sim.cli import main

    t = np.arange(0.0, 1021.0)
    v = np.interp(t, [0.0, 5, 25, 500, 503, 1020], [0.0, 0, 50, 50, 120, 120])
    s = _cli_cycle_summary(tmp_path, "s", t, v)
    assert s["dv_aca_mps"] < 0.5 and s["time_outside_2kmh_s"] > 5.0
    assert s["max_speed_error_mps"] > 5.0
    err = " ".join(capsys.readouterr().err.split())
    assert "could not follow the cycle" in err and "outside ±2 km/h" in err
    html = (tmp_path / "s" / "index.html").read_text(encoding="utf-8")
    assert "The car could not follow the cycle" in html
    g = tmp_path / "fast.csv"
    g.write_text("time_s,speed_kmh\n0,0\n1,0\n4,120\n10,120\n20,120\n30,120\n")
    main(["cycle", str(g), "--mode", "conventional", "--no-compare", "--out", str(tmp_path / "f")])
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert s["max_engine_speed_rpm"] > s["engine_max_speed_rpm"] == 7500.0
    assert s["engine_overspeed_s"] > 0.0
    assert "above its 7500 rpm limit" in " ".join(capsys.readouterr().err.split())
    assert "Engine overspeed" in (tmp_path / "f" / "index.html").read_text(encoding="utf-8")
    # a conventional run alone has no SOC figure and no SOC numbers on its page
    assert not (tmp_path / "f" / "soc_ecms_vs_a_ecms.png").exists()


# ------------------------------------------------------------ clutch temperatures in cycles
def _thermal_args():
    from driveoff_sim import params as P
    from driveoff_sim.clutch import heat_transfer_coefficient

    p = P.pack_params(P.default_vehicle(), em_enabled=True)
    alpha = heat_transfer_coefficient(
        p[P.P_OIL_FLOW_M3S], p[P.P_GROOVE_AREA], p[P.P_L_CHAR], p[P.P_NU_OIL],
        p[P.P_RHO_OIL], p[P.P_C_OIL], p[P.P_K_OIL],
    )  # fmt: skip
    c = p[P.P_M_FRIC] * p[P.P_C_FRIC]
    return p, float(c), float(p[P.P_AREA_CONV_CLOSED]), float(p[P.P_AREA_CONV_OPEN]), alpha


@pytest.mark.parametrize("app", [10.0, 30.0, 50.0])
@pytest.mark.parametrize("every", [1, 10])
def test_cycle_clutch_temperature_is_the_drive_off_kernels(app, every):
    """The cycles' plate temperature (exact solution per trace row) fed with a drive-off's
    friction heat reproduces the drive-off kernel's own temperature (explicit 1 ms steps,
    Eqs. 4.27-4.32) within 0.02 K, also when the heat is sampled only every 10 ms."""
    import pandas as pd

    from driveoff_sim.experiments import simulate_driveoff

    p = _thermal_args()[0]
    tr = simulate_driveoff(app, False).trace
    dt = np.diff(tr.time_s.to_numpy(), prepend=0.0)
    cum = np.cumsum(tr.clutch_heat_flow_W.to_numpy() * dt)
    rows = pd.DataFrame(
        {
            "t": tr.time_s,
            "clutch1_heat_J": cum,
            "clutch2_heat_J": 0.0,
            "ref": tr.clutch_temperature_C,
        }
    ).iloc[::every]
    rows["dt_s"] = np.diff(rows.t.to_numpy(), prepend=0.0)
    rows["clutch1_engaged"] = 1
    rows["clutch2_engaged"] = 0
    t1, t2 = cycle_sim.clutch_temperatures(rows, p)
    assert np.abs(t1 - rows.ref.to_numpy()).max() < 0.02
    assert t1.max() > 95.0  # the drive-off heats the plates (Table 5.3: 96.6-106.6 °C)
    assert np.all(t2 == p[cycle_sim.P_T_OIL_C])


def test_lumped_temperature_closed_forms():
    """Constant heat flow: T -> T_oil + q/(A alpha); afterwards the excess decays with
    tau = m c/(A alpha); without oil flow the plates store all heat (T0 + Q/(m c))."""
    from driveoff_sim.clutch import lumped_temperature

    _, c, a_eng, a_open, alpha = _thermal_args()
    n, dt, q = 2000, 0.5, 800.0
    heat = np.concatenate([np.arange(1, n + 1) * q * dt, np.full(n, n * q * dt)])
    dts = np.full(2 * n, dt)
    eng = np.ones(2 * n)
    t = lumped_temperature(dts, heat, eng, 85.0, 85.0, c, a_eng, a_open, alpha)
    assert t[n - 1] == pytest.approx(85.0 + q / (a_eng * alpha), rel=1e-9)
    tau = c / (a_eng * alpha)
    k = 40
    assert t[n - 1 + k] - 85.0 == pytest.approx((t[n - 1] - 85.0) * np.exp(-k * dt / tau), rel=1e-9)
    # open clutch: larger area, faster cooling
    t_open = lumped_temperature(dts, heat, 0 * eng, 85.0, 85.0, c, a_eng, a_open, alpha)
    assert t_open[n - 1] == pytest.approx(85.0 + q / (a_open * alpha), rel=1e-9)
    t_adiabatic = lumped_temperature(dts, heat, eng, 85.0, 85.0, c, a_eng, a_open, 0.0)
    assert t_adiabatic[-1] == pytest.approx(85.0 + heat[-1] / c, rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    cuts=st.lists(st.floats(0.01, 9.99), min_size=1, max_size=12),
    t0=st.floats(60.0, 200.0),
)
def test_lumped_temperature_does_not_depend_on_the_sampling(cuts, t0):
    """The exact per-row solution: cutting a constant-heat-flow interval into any rows gives
    the same end temperature (so coarse cycle steps cost no accuracy)."""
    from driveoff_sim.clutch import lumped_temperature

    _, c, a_eng, a_open, alpha = _thermal_args()
    q, total = 1500.0, 10.0
    edges = np.unique(np.concatenate([[0.0], np.sort(cuts), [total]]))
    dts = np.diff(edges)
    one = lumped_temperature(
        np.array([total]), np.array([q * total]), np.ones(1), t0, 85.0, c, a_eng, a_open, alpha
    )[-1]
    many = lumped_temperature(
        dts, q * edges[1:], np.ones(dts.size), t0, 85.0, c, a_eng, a_open, alpha
    )
    assert many[-1] == pytest.approx(one, rel=1e-10)


def _light_load_vehicle(tmp_path, p5):
    from driveoff_sim.params import load_vehicle

    f = tmp_path / f"ll_{p5}.toml"
    f.write_text(f"[ice]\nlight_load_loss = 0.3\n[controller]\np5_em_jerk = {p5}\n")
    return load_vehicle(f)


def test_em_change_cost_calms_the_light_load_ems(tmp_path):
    """With the opt-in light-load engine loss (0.3) the EMS's nearly flat costs switched the
    motor 0 <-> 25.3 N m 16 times in a 12 % hill drive-off and made the urban gear sequence
    and clutch peaks depend on --dt-fine (21 / 21 / 22 shifts, 2.7 K). The motor-torque
    change cost C5 (p5_em_jerk = 0.3) is the hysteresis that calms both (measured 4
    switches, as with the shipped map; 20 shifts at every fine step, peaks within 0.05 K;
    without C5 since the fuel table's drag-line fix 21 / 21 / 22 shifts, 1.4 K; since the
    motor recuperates within upshifts 20 shifts within 0.08 K with C5, 21 within 0.22 K
    without)."""
    t = np.arange(60.0)
    v = np.interp(t, [0, 2, 6, 50, 54, 59], [0, 0, 1.85, 1.85, 0, 0])
    hill = cycles.cycle_from_arrays("c", t, v, np.full_like(t, 12.0))
    switches = {}
    for p5 in (0.0, 0.3):
        r = cycle_sim.simulate(
            hill, _light_load_vehicle(tmp_path, p5), cycle_sim.CycleOptions(mode="hybrid")
        )
        on = r.trace.em_torque_Nm.to_numpy() > 5.0
        switches[p5] = int((on[1:] != on[:-1]).sum())
    assert switches[0.3] <= switches[0.0] / 2, switches
    veh = _light_load_vehicle(tmp_path, 0.3)
    shifts, peaks = [], []
    for dtf in (0.0005, 0.001, 0.002):
        opt = cycle_sim.CycleOptions(mode="hybrid", dt_fine_s=dtf)
        s = cycle_sim.simulate(cycles.urban(), veh, opt).summary
        shifts.append(s["shifts"])
        peaks.append((s["clutch1_max_temperature_C"], s["clutch2_max_temperature_C"]))
    assert len(set(shifts)) == 1, shifts
    assert np.ptp(np.array(peaks), axis=0).max() < 0.1


def test_cycle_clutch_heat_and_temperature_columns():
    """trace.csv's cumulative clutch heats end at the energy balance's C1 and C2 losses;
    the plate temperatures start at the oil temperature, never fall below it, peak in a
    drive-off or an upshift and converge with the fine step (0.5 / 1 / 2 ms within 0.1 K)."""
    c = cycles.urban()
    peaks = []
    for dtf in (0.0005, 0.001, 0.002):
        r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(dt_fine_s=dtf))
        tr, s = r.trace, r.summary
        assert tr.clutch1_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C1_J"], rel=1e-12)
        assert tr.clutch2_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C2_J"], rel=1e-12)
        # friction heat is never negative, in either clutch (at 2 ms a slip crossing zero
        # within an upshift's last step booked -0.7 mJ on C2 before the engine landed on
        # the on-coming shaft at the step's end)
        assert (np.diff(tr.clutch1_heat_J) >= -1e-9).all()
        assert (np.diff(tr.clutch2_heat_J) >= -1e-9).all()
        for k in (1, 2):  # heat flows only through a pressed clutch (review finding)
            took_heat = np.diff(tr[f"clutch{k}_heat_J"], prepend=0.0) > 1e-9
            assert not (took_heat & (tr[f"clutch{k}_engaged"] == 0)).any(), k
        # in an upshift the clutch of the row's gear is pressed; in the speed adjustment the
        # off-going clutch is open (it was flagged engaged through the whole shift)
        up = tr[tr.phase == cycle_sim.PH_SHIFT]
        own = np.where(up.gear % 2 == 1, up.clutch1_engaged, up.clutch2_engaged)
        assert (own == 1).all()
        assert ((up.clutch1_engaged + up.clutch2_engaged) == 1).any()
        for k in (1, 2):
            temp = tr[f"clutch{k}_temperature_C"]
            assert temp.min() >= 85.0 - 1e-9
            assert s[f"clutch{k}_max_temperature_C"] == temp.max()
        i = int(tr.clutch1_temperature_C.to_numpy().argmax())
        assert tr.phase.iloc[i] in (cycle_sim.PH_LAUNCH, cycle_sim.PH_SHIFT)
        assert s["clutch1_max_temperature_C"] > 95.0
        peaks.append((s["clutch1_max_temperature_C"], s["clutch2_max_temperature_C"]))
        # the hottest moment of each clutch is the peak of one of its events
        sh, do = r.shifts, r.driveoffs
        ev1 = max(sh[sh.clutch == 1].max_temperature_C.max(), do.max_temperature_C.max())
        assert ev1 == s["clutch1_max_temperature_C"]
        assert sh[sh.clutch == 2].max_temperature_C.max() == s["clutch2_max_temperature_C"]
        assert (sh.max_temperature_C >= 85.0 - 1e-9).all()
        assert (do[do.heat_J > 100.0].max_temperature_C > 85.5).all()
    assert np.ptp(np.array(peaks), axis=0).max() < 0.1


@settings(max_examples=12, deadline=None)
@given(end=st.floats(12.0, 130.0), mode=st.sampled_from(["hybrid", "conventional"]))
def test_trace_holds_all_fuel_and_heat_wherever_the_cycle_ends(tmp_path_factory, end, mode):
    """The trace's fuel rate (the mean over each row) integrates to fuel_g and its cumulative
    columns end at the totals, also for a cycle that ends inside a drive-off or an upshift
    (review finding: a WLTC cut at 70.123 s missed 0.5 % of its fuel; an instantaneous
    sample at the end of a 0.2 s synchroniser preparation missed 0.14 g)."""
    import pandas as pd

    w = cycles.wltc3b()
    keep = w.time_s < end - 1e-6
    csv = tmp_path_factory.mktemp("cut") / "cut.csv"
    t = np.append(w.time_s[keep], end)
    v = np.append(w.speed_mps[keep], np.interp(end, w.time_s, w.speed_mps))
    pd.DataFrame({"time_s": t, "speed_mps": v}).to_csv(csv, index=False)
    r = cycle_sim.simulate(cycles.load_cycle_csv(csv), options=cycle_sim.CycleOptions(mode=mode))
    tr, s = r.trace, r.summary
    assert (tr.fuel_rate_gps * tr.dt_s).sum() == pytest.approx(s["fuel_g"], rel=1e-9, abs=1e-12)
    assert tr.fuel_cum_g.iloc[-1] == pytest.approx(s["fuel_g"], rel=1e-12, abs=1e-12)
    assert tr.clutch1_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C1_J"], rel=1e-6, abs=1e-5)
    assert tr.clutch2_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C2_J"], rel=1e-6, abs=1e-5)
    assert tr.dt_s.sum() == pytest.approx(tr.time_s.iloc[-1], abs=1e-9)
    assert tr.time_s.iloc[-1] <= end + 2.5  # an upshift under way is completed (<= ~2 s)


def test_fuel_density_and_carbon_fraction_come_from_the_vehicle_file(tmp_path):
    """An E10 vehicle file (carbon fraction 0.829, 750 g/l) changes only the conversions:
    same fuel in grams, l/100 km scaled by 745/750 and CO2 by 0.829/0.866 (the constants
    were module-level, so another fuel silently kept E0: review finding)."""
    from driveoff_sim.params import load_vehicle

    f = tmp_path / "e10.toml"
    f.write_text("[ice]\nfuel_density_g_per_l = 750.0\nfuel_carbon_mass_fraction = 0.829\n")
    c = cycles.urban()
    a = cycle_sim.simulate(c).summary
    b = cycle_sim.simulate(c, load_vehicle(f)).summary
    assert b["fuel_g"] == a["fuel_g"]
    assert b["fuel_l_per_100km"] == pytest.approx(a["fuel_l_per_100km"] * 745.0 / 750.0, rel=1e-12)
    assert b["co2_g_per_km"] == pytest.approx(a["co2_g_per_km"] * 0.829 / 0.866, rel=1e-12)
    assert b["co2_per_fuel_g_per_g"] == pytest.approx(0.829 * 44.009 / 12.011, rel=1e-12)


@pytest.fixture(scope="module")
def electric_launch_runs():
    w = cycles.wltc3b()
    return {
        el: cycle_sim.simulate(
            w, options=cycle_sim.CycleOptions(start_stop=True, electric_launch=el)
        )
        for el in (False, True)
    }


def test_electric_launch_keeps_the_engine_off_into_drive_offs(electric_launch_runs):
    """--electric-launch: the engine stays off while the EM alone launches the car and is
    restarted once per stop (7 on WLTC 3b, as without); an engine that is off burns no fuel
    and carries no clutch torque; every lock-up of first gear has the engine running; the
    energy balance closes and the trace holds all the fuel."""
    base, el = electric_launch_runs[False], electric_launch_runs[True]
    tr, s = el.trace, el.summary
    assert s["electric_launch"] and not base.summary["electric_launch"]
    assert s["engine_restarts"] == base.summary["engine_restarts"] == 7
    launch_off = (tr.phase == cycle_sim.PH_LAUNCH) & (tr.engine_speed_rpm == 0.0)
    assert launch_off.sum() > 100  # the electric part of the drive-offs (20 ms rows)
    assert not (base.trace[base.trace.phase == cycle_sim.PH_LAUNCH].engine_speed_rpm == 0).any()
    off = tr.engine_speed_rpm == 0.0
    assert (tr.fuel_rate_gps[off] == 0.0).all()
    assert (tr.clutch_torque_Nm[off] == 0.0).all()
    assert s["engine_off_s"] > base.summary["engine_off_s"] + 5.0
    assert abs(el.energy["energy_balance_residual_pct"]) < 1e-6
    assert (tr.fuel_rate_gps * tr.dt_s).sum() == pytest.approx(s["fuel_g"], rel=1e-9)
    # the first coarse row after each lock-up has the engine at or above idle
    after = tr[(tr.phase.shift(1) == cycle_sim.PH_LAUNCH) & (tr.phase == cycle_sim.PH_COARSE)]
    assert len(after) >= 7 and (after.engine_speed_rpm >= 0.95 * 800.0).all()
    # the drive-offs burn less (the idle of their electric part is saved)
    assert el.driveoffs.fuel_g.sum() < base.driveoffs.fuel_g.sum() - 0.3


def test_electric_launch_saves_fuel_at_equal_charge():
    """SOC-neutral (shooting), the electric launch saves fuel on WLTC 3b and drive-off
    clutch heat (5 of the 8 drive-offs stay electric up to first-gear lock-up). The
    saving of one calibration scatters between 2 and 5 g (a few discrete EMS and shift
    decisions; 0.64 g was measured once), so it is asserted over three A-ECMS anticipation weights
    around the shipped 0.92: measured 2.68 / 2.15 / 5.23 g at 0.90 / 0.92 / 0.94 (heat
    3.03 -> 1.33, 3.01 -> 1.32, 3.05 -> 1.49 kJ)."""
    from driveoff_sim.fuel import soc_neutral

    w = cycles.wltc3b()
    savings = []
    for a in (0.90, 0.92, 0.94):
        r = {
            el: soc_neutral(
                w,
                options=cycle_sim.CycleOptions(
                    start_stop=True, electric_launch=el, recuperation_anticipation=a
                ),
            )
            for el in (False, True)
        }
        savings.append(r[False].summary["fuel_g"] - r[True].summary["fuel_g"])
        heat = {k: v.summary["clutch_heat_driveoffs_J"] for k, v in r.items()}
        assert heat[True] < 0.7 * heat[False], a
    assert min(savings) > 0.0, savings
    assert np.mean(savings) > 1.0, savings


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--electric-launch"], "--electric-launch: needs --start-stop"),
        (["--start-stop", "--electric-launch", "--mode", "conventional"], "needs --mode hybrid"),
    ],
)
def test_cli_electric_launch_needs_start_stop_and_hybrid(tmp_path, capsys, args, message):
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["cycle", "urban", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


_START_STOP_KW = [
    {"mode": "hybrid"},
    {"mode": "conventional"},
    {"start_stop": True},
    {"start_stop": True, "mode": "conventional"},
    {"start_stop": True, "electric_launch": True},
]


@pytest.mark.parametrize("kw", _START_STOP_KW)
@pytest.mark.parametrize(
    "shape",
    [
        ([0, 6, 30], [0, 30, 30]),  # a drive-off at t = 0 (the first trace row is a drive-off's)
        ([0, 5, 6, 8, 40, 50], [0, 0, 1, 0, 0, 20]),  # a creep to 1 km/h, a long stop
        ([0, 5, 6, 8, 40, 50], [0, 0, 4, 0, 0, 20]),
    ],
)
def test_each_phase_logs_its_own_fuel_and_time(tmp_path, kw, shape):
    """The drive-off and upshift kernels log their last step, so each row holds its own
    phase's fuel and time (review findings: the first row of a drive-off at t = 0 had an
    instantaneous rate; a drive-off's unlogged last steps put fuel into an engine-off row
    and time into the next mode): the trace integrates to fuel_g exactly, engine-off rows
    burn nothing, the time per mode equals the drive-offs' durations and the engine-off time."""
    import pandas as pd

    t = np.arange(0.0, shape[0][-1] + 1.0)
    f = tmp_path / "c.csv"
    pd.DataFrame({"time_s": t, "speed_kmh": np.interp(t, *shape)}).to_csv(f, index=False)
    r = cycle_sim.simulate(cycles.load_cycle_csv(f), options=cycle_sim.CycleOptions(**kw))
    tr, s = r.trace, r.summary
    assert (tr.fuel_rate_gps * tr.dt_s).sum() == pytest.approx(s["fuel_g"], rel=1e-12)
    assert (tr.fuel_rate_gps[tr.phase == cycle_sim.PH_ENGINE_OFF] == 0.0).all()
    modes = s["time_in_mode_s"]
    assert modes["drive_off"] == pytest.approx(r.driveoffs.duration_s.sum(), abs=1e-9)
    if not kw.get("electric_launch"):  # (there engine_off_s also counts the launches' parts)
        assert modes["engine_off"] == pytest.approx(s["engine_off_s"], abs=1e-9)


def test_a_cycle_ending_in_a_shift_keeps_the_shifts_lock_heat():
    """The closing lock of an upshift is booked into the shift's last row (review finding:
    a cycle ending in a 2-3 upshift on a 13 % grade lost the shift's 13.5 J from the trace)."""
    from _paths import REPO

    f = REPO / "tests" / "reference" / "cycle_ends_in_a_shift.csv"
    r = cycle_sim.simulate(cycles.load_cycle_csv(f))
    tr = r.trace
    assert tr.phase.iloc[-1] == cycle_sim.PH_SHIFT
    assert tr.clutch1_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C1_J"], abs=1e-9)
    assert tr.clutch2_heat_J.iloc[-1] == pytest.approx(r.energy["clutch_C2_J"], abs=1e-9)
    assert (tr.fuel_rate_gps * tr.dt_s).sum() == pytest.approx(r.summary["fuel_g"], rel=1e-12)


def test_dv_aca_of_a_cycle_ending_in_a_shift_averages_over_the_simulated_span():
    """The upshift under way at the cycle's end is completed past it (found with a 14.5 s
    cycle, completed at 15.02 s; the fixture now ends at 13.5 s, the shift 1.1 s later, since
    the EM's current limit moved the shifts); its speed error was integrated but divided by
    the cycle's duration (3.6 % too high)."""
    from _paths import REPO
    from driveoff_sim.backward import dv_aca

    f = REPO / "tests" / "reference" / "cycle_ends_in_a_shift.csv"
    c = cycles.load_cycle_csv(f)
    r = cycle_sim.simulate(c)
    tr = r.trace
    assert tr.time_s.iloc[-1] > c.time_s[-1] + 0.2
    t = tr.time_s.to_numpy()
    expect = dv_aca(t, tr.v_des_mps.to_numpy(), tr.v_mps.to_numpy())
    assert r.summary["dv_aca_mps"] == pytest.approx(expect, rel=0.01)


def _csv_cycle(tmp_path, knots_t, knots_kmh):
    import pandas as pd

    t = np.arange(0.0, knots_t[-1] + 1.0)
    f = tmp_path / "c.csv"
    pd.DataFrame({"time_s": t, "speed_kmh": np.interp(t, knots_t, knots_kmh)}).to_csv(
        f, index=False
    )
    return cycles.load_cycle_csv(f)


def test_electric_launch_books_its_restart_and_lock_in_the_drive_off(tmp_path):
    """A pure electric drive-off that locks restarts the engine and closes the clutch at its
    end: both belong to its last trace row, so the drive-off rows hold the fuel and heat
    driveoffs.csv gives it (they went into the next coupled row)."""
    c = _csv_cycle(tmp_path, [0, 10, 13, 40, 45, 55], [0, 0, 10, 10, 0, 0])
    opt = cycle_sim.CycleOptions(start_stop=True, electric_launch=True, soc_start_pct=69)
    r = cycle_sim.simulate(c, options=opt)
    tr, do = r.trace, r.driveoffs
    assert len(do) == 1 and do.pure_electric.iloc[0] == 1 and do.locked_up.iloc[0] == 1
    launch = tr.phase == cycle_sim.PH_LAUNCH
    heat = np.diff(tr.clutch1_heat_J, prepend=0.0)
    assert (tr.fuel_rate_gps * tr.dt_s)[launch].sum() == pytest.approx(do.fuel_g.iloc[0], rel=1e-9)
    assert do.fuel_g.iloc[0] == pytest.approx(r.summary["restart_fuel_g"], rel=1e-9)
    assert heat[launch.to_numpy()].sum() == pytest.approx(do.heat_J.iloc[0], rel=1e-9)
    last = tr[launch].iloc[-1]
    assert last.engine_speed_rpm > 800.0  # the row shows the engine after its restart


def test_electric_launch_keeps_the_engine_off_through_a_coast_down(tmp_path):
    """After an electric drive-off the driver leaves unlocked, the engine stays off while the
    car coasts to the stop (it was restarted to idle through the coast: 0.32 g, review)."""
    c = _csv_cycle(tmp_path, [0, 5, 7, 10, 30], [0, 0, 5, 0, 0])
    opt = cycle_sim.CycleOptions(start_stop=True, electric_launch=True, soc_start_pct=60)
    r = cycle_sim.simulate(c, options=opt)
    assert r.summary["fuel_g"] == 0.0 and r.summary["engine_restarts"] == 0
    rolling_off = (r.trace.phase == cycle_sim.PH_ENGINE_OFF) & (r.trace.v_mps > 0.1)
    assert rolling_off.any()
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6


@pytest.mark.parametrize("dt_coarse", [0.5, 1.0])
@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_a_firm_stop_does_not_lug_the_engine_in_gear(tmp_path, dt_coarse, mode):
    """50 -> 0 km/h in 3 s: the clutch opens (or the downshift skips gears) before the engine
    falls far below idle; it was left locked in 2nd-4th at 0-300 rpm (review finding)."""
    c = _csv_cycle(tmp_path, [0, 10, 25, 28, 40], [0, 50, 50, 0, 0])
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode=mode, dt_coarse_s=dt_coarse))
    tr = r.trace
    locked = (tr.phase == cycle_sim.PH_COARSE) & (tr.gear > 0)
    assert tr.engine_speed_rpm[locked].min() > 0.7 * 800.0
    assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6
    # braking, the clutch opens rather than spinning the engine up by a multi-gear downshift
    sh = r.shifts
    assert not ((sh.from_gear > 0) & (sh.from_gear - sh.to_gear >= 2)).any()


def test_an_engine_left_off_is_restarted_before_it_is_coupled():
    """A roll downhill from a stop asks for no traction, so start-stop (with the electric
    launch) keeps the engine off; when the cycle then asks for traction above first-gear
    speed, the engine is restarted before the impulsive engagement (it was coupled into 3rd
    at 0 rpm with no restart booked, the missing fuel hidden in 1.7 kJ of clutch heat)."""
    from _paths import REPO

    c = cycles.load_cycle_csv(REPO / "tests" / "reference" / "cycle_downhill_then_go.csv")
    runs = {
        el: cycle_sim.simulate(
            c, options=cycle_sim.CycleOptions(start_stop=True, electric_launch=el)
        )
        for el in (False, True)
    }
    for r in runs.values():
        tr = r.trace
        assert r.summary["engine_restarts"] == 1
        assert not (
            (tr.phase == cycle_sim.PH_COARSE) & (tr.gear > 0) & (tr.engine_speed_rpm < 1)
        ).any()
        assert abs(r.energy["energy_balance_residual_pct"]) < 1e-6
    heat = [r.shifts[r.shifts.from_gear == 0].heat_J.iloc[0] for r in runs.values()]
    assert heat[1] == pytest.approx(heat[0], rel=1e-9)  # the same engagement from idle


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self"), reason="needs Linux /proc")
def test_cli_cycle_unwritable_out_fails_before_simulating(tmp_path, monkeypatch, capsys):
    """--out on a folder no one can write into (/proc, a read-only mount) was found only
    after the simulation runs (3 of them; up to 80 shooting runs with --soc-neutral)."""
    from driveoff_sim.cli import main

    def no_sim(*a, **k):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(cycle_sim, "simulate", no_sim)
    with pytest.raises(SystemExit) as exc:
        main(["cycle", "urban", "--out", "/proc/psychodrive-out"])
    assert exc.value.code == 2
    assert "--out /proc/psychodrive-out: cannot write into /proc" in capsys.readouterr().err


def test_cli_cycle_standing_still_prints_no_nan(tmp_path, capsys):
    """A cycle without distance printed 'fuel 5.1 g = nan l/100 km (nan g CO2/km)'."""
    import json

    from driveoff_sim.cli import main

    f = tmp_path / "idle.csv"
    f.write_text("time_s,speed_kmh\n" + "".join(f"{i},0\n" for i in range(31)))
    main(["cycle", str(f), "--no-compare", "--out", str(tmp_path / "o")])
    out = " ".join(capsys.readouterr().out.split())
    assert "nan" not in out and "n/a per km (the car did not move)" in out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["distance_m"] == 0.0 and s["fuel_l_per_100km"] is None and s["fuel_g"] > 0.0


@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_the_friction_brake_acts_within_an_upshift(mode):
    """An upshift under way when the cycle turns to braking coasted: at 1146-1147 s of WLTC
    3b (conventional) -245 to -1050 N m were asked and none given, the speed error grew to
    0.63 m/s and the next step braked at -2.6 m/s2 (the cycle's strongest deceleration is
    -1.5 m/s2). The brake now takes the braking request in the shift's rows, after the
    motor's recuperation in hybrid mode."""
    r = cycle_sim.simulate(cycles.wltc3b(), options=cycle_sim.CycleOptions(mode=mode))
    tr = r.trace
    sh = tr[tr.phase == cycle_sim.PH_SHIFT]
    braking = sh[sh.wheel_torque_request_Nm < 0.0]
    assert len(braking) > 100
    # the brake gives what the request asks beyond the drive torque (and engine drag)
    assert (braking.brake_torque_Nm <= 1e-9).all()
    assert (braking.brake_torque_Nm >= braking.wheel_torque_request_Nm - 1e-6).all()
    assert (sh.v_des_mps - sh.v_mps).abs().max() < 0.3
    # the motor does not drive into the brake (its held +16 N m met -533 N m of brake)
    assert (braking.em_torque_Nm <= 1e-9).all()
    if mode == "conventional":
        assert braking.brake_torque_Nm.min() < -150.0
    else:
        # WLTC 3b's braking within shifts (401 rows, to -705 N m at the wheel) is the motor's: it
        # recuperates in every such row and the friction brake is not needed (13 kJ of
        # friction braking before the motor recuperated within upshifts)
        assert (braking.em_torque_Nm < 0.0).all()
        assert braking.brake_torque_Nm.min() > -1e-6
    a = np.diff(tr.v_mps.to_numpy()) / np.diff(tr.time_s.to_numpy())
    assert a.min() > -2.0
    assert abs(r.summary["energy_balance_residual_pct"]) < 1e-9


@pytest.mark.parametrize("g_to", [4, 6])
def test_braking_in_the_resynchronising_preparation_is_the_brakes_and_the_engines(g_to):
    """Braked 0.06 s into the preparation of an upshift into an even gear (the motor's shaft
    is re-synchronised, motor unloaded; review: that case had no test): the motor gives no
    torque, the friction brake and the engine's drag (fuel cut, -16.6 / -17.0 N m at the
    row's end) take the braking, and the energy balance closes."""
    t = np.arange(0.0, 40.01, 0.05)
    opt = cycle_sim.CycleOptions(dt_coarse_s=0.05)
    ramp = cycles.cycle_from_arrays("ramp", t, np.minimum(0.8 * t, 30.0))
    shifts = cycle_sim.simulate(ramp, options=opt).shifts
    ts = float(shifts.time_s[shifts.to_gear == g_to].iloc[0])
    t2 = np.arange(0.0, ts + 6.0, 0.05)
    v2 = np.where(t2 < ts + 0.06, 0.8 * t2, 0.8 * (ts + 0.06) - 1.5 * (t2 - ts - 0.06))
    r = cycle_sim.simulate(cycles.cycle_from_arrays("b", t2, np.maximum(v2, 0.0)), options=opt)
    tr = r.trace
    prep = tr[(tr.phase == cycle_sim.PH_SHIFT) & (tr.time_s > ts) & (tr.time_s <= ts + 0.2 + 1e-9)]
    assert len(prep) >= 1 and (prep.wheel_torque_request_Nm < 0.0).all()
    assert (prep.em_torque_Nm == 0.0).all()
    assert (prep.brake_torque_Nm < -100.0).all()
    assert (prep.engine_torque_Nm < -5.0).all()
    assert abs(r.summary["energy_balance_residual_pct"]) < 1e-9


def test_braking_before_an_upshifts_speed_adjustment_fuel_cuts_the_engine():
    """Braked in the preparation or torque transfer of an upshift (engine on the off-going
    gear), the conventional car's engine was held at 0 N m and fuelled while the friction
    brake acted; the braking split is now the coarse phase's EMS, so where the brake acts
    the engine is fuel-cut at its drag torque (WLTC 3b: 5 logged rows at 677 s, -16.9 N m)."""
    import pandas as pd

    r = cycle_sim.simulate(cycles.wltc3b(), options=cycle_sim.CycleOptions(mode="conventional"))
    rows = r.trace[r.trace.phase == cycle_sim.PH_SHIFT].sort_values("time_s")
    starts = r.shifts[r.shifts.phased == 1][["time_s", "from_gear"]].sort_values("time_s")
    m = pd.merge_asof(
        rows, starts.rename(columns={"time_s": "t_shift"}), left_on="time_s",
        right_on="t_shift", direction="backward",
    )  # fmt: skip
    braked = m[(m.gear == m.from_gear) & (m.brake_torque_Nm < -1.0)]
    assert len(braked) >= 3
    assert (braked.fuel_rate_gps == 0.0).all()
    assert (braked.engine_torque_Nm < -5.0).all()


def _braking_engine_torques(overrun_charging):
    """Engine torques of WLTC 3b's hybrid rows braked in gear: the coarse phase, and the
    upshifts before their speed adjustment (engine on the off-going gear)."""
    import pandas as pd

    r = cycle_sim.simulate(
        cycles.wltc3b(), options=cycle_sim.CycleOptions(overrun_charging=overrun_charging)
    )
    tr = r.trace
    braking = tr.wheel_torque_request_Nm < 0.0
    coarse = tr[(tr.phase == cycle_sim.PH_COARSE) & (tr.gear > 0) & braking]
    rows = tr[(tr.phase == cycle_sim.PH_SHIFT) & braking].sort_values("time_s")
    starts = r.shifts[r.shifts.phased == 1][["time_s", "from_gear"]].sort_values("time_s")
    m = pd.merge_asof(
        rows, starts.rename(columns={"time_s": "t_shift"}), left_on="time_s",
        right_on="t_shift", direction="backward",
    )  # fmt: skip
    return r, coarse.engine_torque_Nm, m[m.gear == m.from_gear].engine_torque_Nm


def test_no_engine_charging_while_the_driver_brakes_in_a_cycle():
    """The plain extended-ECMS cost ran WLTC 3b's engine at +70..125 N m in 5 braked coarse
    rows (2.3 g) and at +27..56 N m in 20 braked upshift rows, charging through the
    generating motor. By default the engine now gives no positive torque where the driver
    brakes; --overrun-charging restores the plain cost. Fuel and end SOC stay where they
    were (measured 1042.6 g / 49.99 % against 1041.8 g / 49.96 %)."""
    r, coarse, shift = _braking_engine_torques(False)
    assert len(coarse) > 200 and len(shift) >= 10
    assert (coarse <= 0.0).all() and (shift <= 0.0).all()
    assert r.summary["overrun_charging"] is False
    r1, coarse1, shift1 = _braking_engine_torques(True)
    assert coarse1.max() > 50.0 and shift1.max() > 20.0
    assert r1.summary["overrun_charging"] is True
    # the engine's share of an overrun charge is ICE charging, not recuperation (all of it
    # was booked as recuperation: 2100.5 kJ against 2074.0 kJ without overrun charging)
    rec, rec1 = (x.energy["battery_charge_recuperation_J"] for x in (r, r1))
    assert rec1 < rec + 1e3
    assert r1.energy["battery_charge_ice_J"] > r.energy["battery_charge_ice_J"] - 60e3
    assert abs(r.summary["fuel_g"] - r1.summary["fuel_g"]) < 5.0
    assert abs(r.summary["energy_balance_residual_pct"]) < 1e-9


def test_regen_share_closed_form():
    """Share of a charge booked as recuperation: none under traction, all in overrun without
    positive engine power, else braking power / (braking + engine power)."""
    share = cycle_sim._regen_share
    assert share(False, 30e3, 0.0) == 0.0
    assert share(True, 30e3, 0.0) == 1.0 and share(True, 30e3, -5e3) == 1.0
    assert share(True, 30e3, 10e3) == pytest.approx(0.75)
    assert share(True, 0.0, 10e3) == 0.0 and share(True, -1.0, 10e3) == 0.0


def test_cli_cycle_overrun_charging(tmp_path, capsys):
    """--overrun-charging reaches the run (summary key, the page's settings table) and is
    refused in conventional mode before anything is written."""
    import json
    import re

    from driveoff_sim.cli import main

    for flag, want in (
        (["--no-compare"], "no (engine ≤ 0 N·m)"),
        (["--overrun-charging"], "yes"),
    ):
        out = tmp_path / want[:2]
        main(["cycle", "urban", *flag, "--out", str(out)])
        s = json.loads((out / "summary.json").read_text())
        assert s["overrun_charging"] is (flag == ["--overrun-charging"])
        if "comparison" in s:  # the comparison runs carry it (the ECMS; a conventional car none)
            assert s["comparison"]["ecms"]["overrun_charging"] is True
            assert s["comparison"]["conventional"]["overrun_charging"] is False
        html = (out / "index.html").read_text(encoding="utf-8")
        m = re.search(
            r"engine charging in overrun \(--overrun-charging\)</td>\s*<td[^>]*>([^<]*)<", html
        )
        assert m and m.group(1).strip() == want
    with pytest.raises(SystemExit) as exc:
        main(["cycle", "urban", "--mode", "conventional", "--overrun-charging",
              "--out", str(tmp_path / "o")])  # fmt: skip
    assert exc.value.code == 2
    assert "--overrun-charging: needs --mode hybrid" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("g_to", [4, 5, 6])
def test_the_motor_recuperates_within_an_upshift_and_the_brake_takes_the_rest(g_to):
    """A ramp at 0.8 m/s2 that turns to -1.5 m/s2 0.6 s after the upshift into g_to began
    (in each mode its own upshift): in hybrid mode the motor generates in every braking
    row of the shift (held motoring torque was cut to 0 and the friction brake took all),
    at most its torque limit (25.3 N m); the friction brake then needs less than in
    conventional mode, and the energy balance still closes."""
    from driveoff_sim.params import default_vehicle

    r_dyn = default_vehicle().vehicle.dynamic_radius_m
    t = np.arange(0.0, 40.01, 0.1)
    brake_J = {}
    for mode in ("hybrid", "conventional"):
        opt = cycle_sim.CycleOptions(mode=mode)
        ramp = cycles.cycle_from_arrays("ramp", t, np.minimum(0.8 * t, 30.0))
        shifts = cycle_sim.simulate(ramp, options=opt).shifts
        ts = float(shifts.time_s[shifts.to_gear == g_to].iloc[0])
        t2 = np.arange(0.0, ts + 6.0, 0.1)
        v2 = np.where(t2 < ts + 0.6, 0.8 * t2, 0.8 * (ts + 0.6) - 1.5 * (t2 - ts - 0.6))
        c = cycles.cycle_from_arrays("brake-in-shift", t2, np.maximum(v2, 0.0))
        r = cycle_sim.simulate(c, options=opt)
        tr = r.trace
        sh = tr[(tr.phase == cycle_sim.PH_SHIFT) & (tr.time_s > ts)]
        braking = sh[sh.wheel_torque_request_Nm < 0.0]
        assert len(braking) > 20, mode
        brake_J[mode] = float((-sh.brake_torque_Nm / r_dyn * sh.v_mps * sh.dt_s).sum())
        if mode == "hybrid":
            assert (braking.em_torque_Nm < 0.0).all()
            assert braking.em_torque_Nm.min() >= -25.3 - 1e-9
            # that charge is recuperation, not engine charging (10-17 kJ of it were booked
            # as ICE charge; the ramp has no load-point upshifting: 0 J measured)
            e = r.energy
            assert e["battery_charge_ice_J"] <= 0.01 * e["battery_charge_recuperation_J"]
        assert abs(r.summary["energy_balance_residual_pct"]) < 1e-9
    assert brake_J["conventional"] > 1000.0
    assert brake_J["hybrid"] < 0.8 * brake_J["conventional"]


@pytest.mark.parametrize("dec", [4.0, 5.0])
def test_a_stop_within_an_upshift_abandons_it(dec):
    """Braked to a stop while shifting 1-2 (a ramp at 1.5 m/s2, then -4 or -5 m/s2): the
    shift ran to its timeout and locked 2nd onto the stopped wheels, pulling the engine to
    83 (36) rpm and pushing the car to 0.27 m/s while the cycle stood. Now the shift is
    abandoned below idle: the clutches open and the engine idles."""
    t = np.arange(0.0, 12.0001, 0.05)
    v = np.where(t < 2.0, 0.0, np.where(t <= 5.5, 1.5 * (t - 2.0), 5.25 - dec * (t - 5.5)))
    c = cycles.cycle_from_arrays("stop", t, np.maximum(v, 0.0))
    r = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(mode="conventional"))
    tr = r.trace
    assert len(r.shifts) >= 1 and r.shifts.from_gear.iloc[0] == 1
    running = tr.engine_speed_rpm[tr.engine_speed_rpm > 1.0]
    assert running.min() >= 0.95 * 800.0 - 1e-6
    stood = tr[(tr.time_s > 8.0)]
    assert stood.v_mps.abs().max() < 1e-9
    assert abs(r.summary["energy_balance_residual_pct"]) < 1e-9


def test_coarse_phase_em_change_cost_is_anchored_on_the_last_torque():
    """The coarse phase's C5 compares against the motor torque of the previous step
    (S_TEM, also after a drive-off or an upshift): with a large weight (10) the EM torque
    of WLTC 3b changes in 2.2 % of the coarse steps (54 % at 0) but keeps its level (mean
    3.2 N m in coarse rows). Anchored on 0 instead, C5 is a motor-use penalty: the torque
    fell to a mean of 0.6 N m."""
    from driveoff_sim.params import default_vehicle, with_overrides

    v = with_overrides(default_vehicle(), controller={"p5_em_jerk": 10.0})
    tr = cycle_sim.simulate(cycles.wltc3b(), v, cycle_sim.CycleOptions(mode="hybrid")).trace
    em = tr.em_torque_Nm.to_numpy()
    co = (tr.phase == cycle_sim.PH_COARSE).to_numpy()
    both = np.where(co[1:] & co[:-1])[0] + 1
    assert (np.abs(em[both] - em[both - 1]) > 0.5).mean() < 0.05
    assert np.abs(em[co]).mean() > 2.0


def test_cli_cycle_warns_of_a_clutch_beyond_its_material_limit(tmp_path, capsys):
    """Review: a 100 t car (inside the mass range) ran the urban slice to 3391 °C clutch
    plates with only a cycle-following warning."""
    import json

    from driveoff_sim.cli import CLUTCH_TEMPERATURE_WARN_C, main

    veh = tmp_path / "heavy.toml"
    veh.write_text("[vehicle]\nmass_kg = 100000\n")
    main(["cycle", "urban", "--vehicle", str(veh), "--no-compare", "--out", str(tmp_path / "o")])
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["clutch1_max_temperature_C"] > CLUTCH_TEMPERATURE_WARN_C
    err = " ".join(capsys.readouterr().err.split())
    assert f"warning: a clutch plate reached {s['clutch1_max_temperature_C']:.0f} °C" in err


def test_a_freed_vehicle_s_cached_maps_never_serve_another_vehicle():
    """Review (found as an order-dependent test failure): the cycle caches of maps and
    shift maps were keyed by id(vehicle) alone; a vehicle freed after its run left its maps
    to the next vehicle that got the same id, which then ran with the first one's
    parameters. The entry is used only for the very object it was built for."""
    import gc

    from driveoff_sim.params import default_vehicle, with_overrides

    c = cycles.urban()
    fuel = {}
    for mass in (1620.0, 2400.0, 1620.0, 2400.0):
        veh = with_overrides(default_vehicle(), vehicle={"mass_kg": mass})
        cycle_sim._vehicle_arrays(veh, True)  # fill the cache, then free the vehicle
        fuel.setdefault(mass, []).append(
            cycle_sim.simulate(c, veh, cycle_sim.CycleOptions(mode="conventional")).summary[
                "fuel_g"
            ]
        )
        del veh
        gc.collect()
    assert fuel[1620.0][0] == fuel[1620.0][1] and fuel[2400.0][0] == fuel[2400.0][1]
    assert fuel[2400.0][0] > 1.2 * fuel[1620.0][0]
    # a stale entry of an id is replaced, not used
    a = with_overrides(default_vehicle(), vehicle={"mass_kg": 1000.0})
    cache = {}
    assert cycle_sim._cached(cache, a, (), lambda: "a") == "a"
    b = with_overrides(default_vehicle(), vehicle={"mass_kg": 1001.0})
    cache[(id(b),)] = (a, "stale")  # as if b had got a's freed id
    assert cycle_sim._cached(cache, b, (), lambda: "b") == "b"


def test_soc_tolerance_is_tighter_for_a_large_battery():
    """Closed form of :func:`fuel.soc_tolerance_pp`: the shipped 0.48 kWh battery keeps the
    ±0.05 pp (0.05 pp = 864 J, below 0.5 % of any bundled cycle's fuel energy), 200 kWh
    with 3.2 MJ of fuel allows the 16 kJ of 0.5 % = 0.00222 pp, and a run without fuel the
    500 J floor."""
    from driveoff_sim import fuel

    assert fuel.soc_tolerance_pp(0.48, 1.6e6) == 0.05
    assert fuel.soc_tolerance_pp(200.0, 3.2e6) == pytest.approx(100 * 16e3 / 720e6, rel=1e-12)
    assert fuel.soc_tolerance_pp(200.0, 0.0) == pytest.approx(100 * 500 / 720e6, rel=1e-12)
    assert fuel.soc_tolerance_pp(0.48, 3.2e6, tol_pp=0.01) == 0.01
    # a short run tightens the shipped battery too (below 173 kJ of fuel), and the message
    # names what set the limit: the 500 J floor, not 0.5 % of 40 kJ = 200 J (diff review)
    tol = fuel.soc_tolerance_pp(0.48, 40e3)
    assert tol == pytest.approx(100 * 500 / 1.728e6, rel=1e-12)
    assert fuel._energy_note(tol, 0.05, 0.48) == ": 0.5 kJ of the 0.48 kWh battery, the 500 J floor"
    tol = fuel.soc_tolerance_pp(0.48, 120e3)
    assert fuel._energy_note(tol, 0.05, 0.48) == (
        ": 0.6 kJ of the 0.48 kWh battery, 0.5 % of the fuel's energy"
    )


def test_a_large_battery_is_made_neutral_in_energy_and_said_when_not(tmp_path, capsys):
    """A 200 kWh battery: 0.05 pp is 360 kJ, so the shooting accepted the urban slice's
    A-ECMS run 0.009 pp high, 66 kJ = 2.1 % of its 3.2 MJ of fuel energy (and the ECMS
    comparison 189 kJ, ~16 g of fuel of 82.5 g). The SOC-neutral run now keeps the battery
    within 0.5 % of the fuel's energy; a plain run that ends off is flagged on stderr and
    on the page although it ends within 0.5 pp (review)."""
    import json

    from driveoff_sim.cli import main

    veh = tmp_path / "big.toml"
    veh.write_text("[battery]\ncapacity_kWh = 200.0\n")
    out = tmp_path / "n"
    main(
        [
            "cycle",
            "urban",
            "--vehicle",
            str(veh),
            "--soc-neutral",
            "--no-compare",
            "--out",
            str(out),
        ]
    )
    s = json.loads((out / "summary.json").read_text())
    cap_J = 200.0 * 3.6e6
    stored = (s["soc_end_pct"] - s["soc_start_pct"]) / 100.0 * cap_J
    assert abs(stored) <= 0.005 * s["energy"]["fuel_chemical_J"]
    assert s["soc_tolerance_pp"] < 0.003
    # the ledger's chemical energy tells the same story (OCV vs nominal voltage aside)
    assert abs(s["battery_energy_share_of_fuel_pct"]) < 0.6
    assert "not at equal charge" not in capsys.readouterr().err
    out = tmp_path / "p"
    main(["cycle", "urban", "--vehicle", str(veh), "--no-compare", "--out", str(out)])
    s = json.loads((out / "summary.json").read_text())
    assert abs(s["soc_end_pct"] - s["soc_start_pct"]) < 0.5  # within the page's pp rule
    share = 100.0 * s["energy"]["battery_chemical_J"] / s["energy"]["fuel_chemical_J"]
    assert s["battery_energy_share_of_fuel_pct"] == pytest.approx(share, rel=1e-12)
    assert share > 1.0
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: fuel_g is not at equal charge" in err and "200 kWh battery" in err
    page = " ".join((out / "index.html").read_text().split())
    assert "Fuel at unequal battery charge" in page
    # one item per run with what put it off (the labels' commas made "hybrid, A-ECMS,
    # hybrid, ECMS" read as four runs; pages review)
    assert "Marked †: hybrid, A-ECMS (SOC -0.068" in page and "pp, its battery gave 31.1" in page
    # the shipped battery on WLTC 3b ends 49.99 % and is not flagged
    main(["cycle", "wltc3b", "--no-compare", "--out", str(tmp_path / "w")])
    assert "not at equal charge" not in capsys.readouterr().err
    assert "Fuel at unequal battery charge" not in (tmp_path / "w" / "index.html").read_text()


def _hill_block(grade_pct: float):
    """Stand 6 s, 3 km/h per s to 30 km/h, 10 s at 30 km/h, 30 -> 0 km/h in 7 s, stand 5 s."""
    v = [0.0] * 6 + [3.0 * k for k in range(1, 11)] + [30.0] * 10
    v += [30.0 - 30.0 * k / 7 for k in range(1, 8)] + [0.0] * 5
    t = np.arange(len(v), dtype=float)
    return cycles.cycle_from_arrays("hill", t, np.asarray(v) / 3.6, np.full(len(v), grade_pct))


@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_slowing_uphill_under_traction_opens_first_gear_before_the_engine_lugs(mode):
    """Slowing to a stop on a 15 % hill the wheels still ask traction; only braking steps
    looked at the step's end, so a 0.5 s step ended at 512 rpm (0.64 x idle) coupled in
    first gear (review). Now under traction too the clutch opens at the step whose end,
    the cycle's, is too slow for first gear: every coupled first-gear row ends above
    0.9 x idle (the car ends a little behind the cycle)."""
    veh = default_vehicle()
    r = cycle_sim.simulate(_hill_block(15.0), veh, cycle_sim.CycleOptions(mode=mode))
    tr = r.trace
    i1 = veh.transmission.ratios_incl_final_drive[0]
    rpm_per_mps = i1 / veh.vehicle.dynamic_radius_m * 60.0 / (2.0 * np.pi)
    first = tr[(tr.phase == cycle_sim.PH_COARSE) & (tr.gear == 1)]
    assert len(first) > 0
    idle = veh.ice.idle_speed_rpm
    assert (first.v_mps * rpm_per_mps).min() > 0.9 * idle
    # the stop under traction still happens: the car stands at the end
    assert tr.v_mps.iloc[-1] < 0.05


@pytest.mark.parametrize("mode", ["conventional", "hybrid"])
def test_a_cycle_starting_in_motion_starts_in_a_gear_the_motor_can_turn_in(mode):
    """At a constant 50 km/h the start gear was the lowest below 0.6 x the engine's maximum
    speed, 2nd: the motor on it ran at 12 099 rpm against 12 000 for 3.4 s, and the 2-3
    upshift at 1.5 s heated the clutch by 2.1 kJ while cruising (review). Even gears are
    now checked against the motor's speed as in the cycle's gear choice: 3rd."""
    t = np.arange(31, dtype=float)
    cyc = cycles.cycle_from_arrays("c50", t, np.full(31, 50.0 / 3.6))
    r = cycle_sim.simulate(cyc, None, cycle_sim.CycleOptions(mode=mode))
    assert r.summary["em_overspeed_s"] == 0.0
    assert int(r.trace.gear.iloc[0]) == 3
    assert r.summary["max_em_speed_rpm"] < r.summary["em_max_speed_rpm"]


@pytest.mark.parametrize("mode", ["hybrid", "conventional"])
def test_every_gear_change_is_a_shift_a_decoupled_change_or_to_and_from_neutral(mode):
    """``shifts`` counts the clutch shifts of shifts.csv; the gear the engine would take while
    the motor drives alone changes without clutch work, counted as decoupled_gear_changes
    (trace.csv shows all: WLTC 3b hybrid 280 changes = 150 shifts + 114 decoupled + 16 to or
    from neutral at the drive-offs and stops)."""
    r = cycle_sim.simulate(cycles.wltc3b(), None, cycle_sim.CycleOptions(mode=mode))
    g = r.trace.gear.to_numpy()
    k = np.flatnonzero(np.diff(g) != 0) + 1
    neutral = int(np.sum((g[k] == 0) | (g[k - 1] == 0)))
    # a coupling from neutral while rolling is a logged (impulsive) shift from gear 0
    neutral -= int(np.sum(r.shifts.from_gear == 0))
    s = r.summary
    assert s["shifts"] == len(r.shifts)
    assert len(k) == s["shifts"] + s["decoupled_gear_changes"] + neutral
    if mode == "conventional":
        assert s["decoupled_gear_changes"] == 0
    else:
        assert s["decoupled_gear_changes"] > 50  # the motor drives alone in low-load driving
