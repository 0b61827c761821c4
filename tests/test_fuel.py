"""Charge-neutral fuel evaluation: shooting method and the fuel-improvement study (Table 5.4)."""

from __future__ import annotations

import numpy as np
import pytest

from _paths import PUBLISHED
from driveoff_sim import cycle_sim, cycles, fuel
from psychodrive.errors import PsychodriveError

F512 = PUBLISHED["section_5_1_2_fuel_findings"]


def test_shooting_reaches_neutrality_ecms_and_a_ecms():
    # plain ECMS on this engine map is nearly bang-bang in lambda: its end SOC jumps by
    # ~0.5 pp between neighbouring lambdas, so it is shot to 0.5 pp; A-ECMS to the 0.05 pp
    c = cycles.urban()
    for strategy, tol in (("a-ecms", fuel.SOC_TOL_PP), ("ecms", 0.5)):
        r = fuel.soc_neutral(
            c, options=cycle_sim.CycleOptions(strategy=strategy, em_drive=False), tol_pp=tol
        )
        assert abs(r.summary["soc_end_pct"] - r.summary["soc_start_pct"]) <= tol
        assert r.summary["shooting_iterations"] >= 1
        runs = r.extra["shooting_runs"]
        assert len(runs) == r.summary["shooting_iterations"]
        assert abs(runs.soc_error_pp.iloc[-1]) <= tol


def test_shooting_failure_is_reported():
    c = cycles.urban()
    with pytest.raises(PsychodriveError, match="shooting did not reach SOC neutrality"):
        fuel.soc_neutral(
            c, options=cycle_sim.CycleOptions(strategy="ecms"), tol_pp=1e-9, max_iter=3
        )


def test_a_short_cycle_jump_is_one_coarse_step_and_the_advice_converges():
    """One 40 s drive-off: whether the A-ECMS stops charging one 0.5 s step earlier moves the
    end SOC across the band (no neutral run at 0.5 s); the message's advice, a finer coarse
    step, makes the run neutral."""
    t = np.arange(0.0, 41.0)
    v = np.interp(t, [0, 2, 10, 25, 33, 41], [0, 0, 20, 20, 0, 0]) / 3.6
    c = cycles.cycle_from_arrays("short", t, v)
    with pytest.raises(PsychodriveError) as exc:
        fuel.soc_neutral(c, options=cycle_sim.CycleOptions(), max_iter=40)
    assert "--dt-coarse 0.2" in str(exc.value) and "the end SOC jumps" in str(exc.value)
    r = fuel.soc_neutral(c, options=cycle_sim.CycleOptions(dt_coarse_s=0.2), max_iter=40)
    assert abs(r.summary["soc_end_pct"] - r.summary["soc_start_pct"]) <= fuel.SOC_TOL_PP


def test_a_shooting_failure_at_a_jump_says_where():
    """The urban slice at anticipation 0.94: the end SOC jumps across the ±0.05 pp band at
    a discrete decision; the message names the jump and the parameter step it lies in."""
    import re

    opt = cycle_sim.CycleOptions(recuperation_anticipation=0.94)
    with pytest.raises(PsychodriveError) as exc:
        fuel.soc_neutral(cycles.urban(), options=opt, max_iter=40)
    m = re.search(
        r"the end SOC jumps from ([-+.\d]+) to ([-+.\d]+) pp at soc_target_pct = [\d.]+ "
        r"\(within a step of ([\d.e+-]+):",
        str(exc.value),
    )
    assert m, str(exc.value)
    lo, hi, step = (float(g) for g in m.groups())
    assert lo < -fuel.SOC_TOL_PP and hi > fuel.SOC_TOL_PP and 0.0 < step < 1e-3
    assert "neighbouring anticipation weight" in str(exc.value)
    assert fuel._jump_hint("x", [1.0, 2.0], [0.3, 0.4]) == ""  # no sign change: no hint
    # a plain-ECMS (lambda0) jump gets no A-ECMS advice
    hint = fuel._jump_hint("lambda0", [3.0, 4.0], [-0.2, 0.3])
    assert "lambda0 = 3" in hint and "anticipation" not in hint and "plain ECMS" in hint


def test_joint_charge_regression_recovers_known_lines():
    import pandas as pd

    rng = np.random.default_rng(1)
    xs = np.linspace(-1.5, 1.5, 15)
    a_true, b_true = (70.0, 71.2), 1.6
    samples = [
        pd.DataFrame({"soc_error_pp": xs, "fuel_g": a + b_true * xs + rng.normal(0, 0.01, xs.size)})
        for a in a_true
    ]
    a, b = fuel.joint_charge_regression(samples)
    assert b == pytest.approx(b_true, abs=0.02)
    assert a == pytest.approx(a_true, abs=0.02)


def test_restart_energy_closed_form():
    from driveoff_sim.params import default_vehicle

    v = default_vehicle()
    # kinetic part alone for a frictionless engine would be 1/2 J w^2; drag only adds
    w = 100.0
    e = fuel.restart_energy_J(w, v)
    assert e > 0.5 * v.ice.crankshaft_inertia_kgm2 * w**2
    assert e < 0.5 * v.ice.crankshaft_inertia_kgm2 * w**2 + 40.0 * w * w / 300.0


@pytest.fixture(scope="module")
def study():
    return fuel.fuel_improvement((10, 20, 30, 40, 50), start_stop=True)


def test_fuel_table_contract(study):
    t = study.table
    assert list(t.columns[: len(fuel.FUEL_COLUMNS)]) == list(fuel.FUEL_COLUMNS)
    assert list(t.app_pct) == [10, 20, 30, 40, 50]
    # every scenario is charge neutral with respect to the SOC before the drive-off (50 %)
    for col in ("soc_end_without_em_pct", "soc_end_with_em_pct"):
        assert (np.abs(t[col] - 50.0) <= fuel.SOC_TOL_PP + 1e-9).all()


def test_marginal_charge_cost_is_physical(study):
    """Charge put back by the engine cannot cost less fuel than the best indicated efficiency allows."""
    from driveoff_sim.params import default_vehicle

    v = default_vehicle()
    best = v.ice.indicated_efficiency_max * v.ice.fuel_lhv_J_per_g / 1e3  # kJ per g at best
    b_kj = study.table.marginal_charge_cost_g_per_kJ.iloc[0]
    assert b_kj >= 1.0 / best
    assert b_kj <= 1.0 / (0.10 * v.ice.fuel_lhv_J_per_g / 1e3)
    t = study.table
    assert (t.electric_energy_J > 0).all()
    assert (t.driveoff_fuel_saving_g > 0).all()  # the EM always saves drive-off fuel
    # the drive-off's SOC drop matches its electric energy over the battery energy (with losses)
    kj_pp = v.battery.capacity_kWh * 3.6e6 / 100 / 1e3
    assert np.allclose(t.driveoff_soc_drop_pp * kj_pp, t.electric_energy_J / 1e3, rtol=0.15)


def test_conversion_factor_band(study):
    lo, hi = 0.05, 0.3  # issue band; thesis 0.1-0.2 g/kJ
    assert ((study.table.conversion_g_per_kJ >= lo) & (study.table.conversion_g_per_kJ <= hi)).all()


def test_recharge_fuel_of_electric_drive_offs_near_thesis(study):
    t = study.table.set_index("app_pct")
    for app in (10, 20):
        pub = F512["recharge_fuel_g"][str(app)]
        assert t.loc[app, "recharge_fuel_g"] == pytest.approx(pub, rel=0.5)
        assert bool(t.loc[app, "pure_electric"])


def test_recharge_is_mostly_recuperation(study):
    t = study.table
    assert (t.recharge_recuperation_J > t.recharge_ice_J).all()  # Fig. 5.7: recuperation dominates
    assert (t.recharge_ice_J > 0).all()


def test_start_stop_credit_only_for_electric_drive_offs(study):
    t = study.table
    assert (t.loc[t.pure_electric, "start_stop_credit_g"] > 0).all()
    assert (t.loc[~t.pure_electric, "start_stop_credit_g"] == 0).all()


def test_drive_off_engine_efficiency_rises_with_app(study):
    """Without EM the engine works at higher load and efficiency as the APP rises (thesis
    10.37 % at 10 % and 14.81 % at 20 % APP); the column is engine work over fuel energy."""
    t = study.table.set_index("app_pct")
    eta = t.ice_efficiency_without_em_pct
    assert eta[10] < eta[20] < eta[30]
    assert ((eta > 0) & (eta < 40)).all()
    pub = F512["ice_efficiency_pct_without_em"]
    assert pub["10"] < pub["20"]


def test_overall_drive_off_efficiency_rises_with_em(study):
    t = study.table
    assert (t.overall_efficiency_with_em_pct > t.overall_efficiency_without_em_pct).all()


def test_cli_fuel_improvement(tmp_path):
    import pandas as pd

    from driveoff_sim.cli import main

    main(["fuel-improvement", "--app", "10", "40", "--out", str(tmp_path)])
    t = pd.read_csv(tmp_path / "fuel_improvement.csv")
    assert list(t.columns) == list(fuel.FUEL_COLUMNS)
    assert list(t.app_pct) == [10, 40]
    assert (tmp_path / "fuel_improvement.png").exists()
    assert (tmp_path / "driveoff_energy_flows.png").exists()


def test_cli_fuel_improvement_start_stop_columns(tmp_path):
    import pandas as pd

    from driveoff_sim.cli import main

    main(["fuel-improvement", "--app", "10", "--start-stop", "--out", str(tmp_path)])
    t = pd.read_csv(tmp_path / "fuel_improvement.csv")
    extra = ["start_stop_credit_g", "effective_fuel_saving_start_stop_g"]
    assert list(t.columns) == [*fuel.FUEL_COLUMNS, *extra]
    r = t.iloc[0]
    assert r.start_stop_credit_g > 0.0  # 10 % APP is a purely electric drive-off
    assert r.effective_fuel_saving_start_stop_g == pytest.approx(
        r.effective_fuel_saving_g + r.start_stop_credit_g
    )


def test_cli_fuel_improvement_bad_app(tmp_path):
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["fuel-improvement", "--app", "120", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert not (tmp_path / "fuel_improvement.csv").exists()


def test_cli_fuel_improvement_refuses_a_drive_off_that_does_not_lock_up(tmp_path, capsys):
    """Review: --app 1 (the car barely creeps, no lock-up in 20 s) ran and printed an
    effective saving; such a drive-off is refused before any shooting."""
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["fuel-improvement", "--app", "10", "1", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "--app 1: the drive-off without EM does not lock up within 20 s" in err
    assert not (tmp_path / "o").exists()


def test_effective_saving_pattern_of_5_1_2(study):
    """Largest effective saving in the electric drive-offs (10-20 % APP); at 40-50 % APP the
    recharge eats the saving (|effective| within the method's ~0.1 g resolution)."""
    t = study.table.set_index("app_pct")
    eff = t.effective_fuel_saving_g
    assert eff[10] > eff[30] and eff[10] > eff[40] and eff[10] > eff[50]
    assert eff[10] > 0.0 and eff[20] > 0.0
    # largest in the electric drive-offs (issue target; thesis 0.78, 0.4 vs 0.12, <= 0)
    assert min(eff[10], eff[20]) > max(eff[30], eff[40], eff[50])
    assert abs(eff[40]) < 0.1 and abs(eff[50]) < 0.1
    ss = t.effective_fuel_saving_start_stop_g
    assert ss[10] > 0 and ss[20] > 0
    assert min(ss[10], ss[20]) > max(ss[30], ss[40], ss[50])


def test_speed_aligned_join_time_closed_form():
    """On a ramp the cycle reaches v at the closed-form instant; a cycle that stops first
    joins at its speed maximum."""
    t = np.arange(0.0, 21.0)
    v = np.clip(t - 2.0, 0.0, 10.0)  # standstill to 2 s, 1 m/s^2 to 10 m/s
    cyc = cycles.cycle_from_arrays("ramp", t, v)
    assert fuel.speed_aligned_time(cyc, 2.0, 2.5) == pytest.approx(4.5)
    assert fuel.speed_aligned_time(cyc, 2.0, 7.0) == pytest.approx(9.0)
    v2 = np.array([0, 0, 1, 2, 1, 0, 0, 3, 6, 9, 9], dtype=float)
    cyc2 = cycles.cycle_from_arrays("hump", np.arange(v2.size, dtype=float), v2)
    assert fuel.speed_aligned_time(cyc2, 1.0, 5.0) == pytest.approx(3.0)


def test_same_subsequent_driving_after_every_drive_off(study):
    """The subsequent driving joins the trace at the lock-up speed, so the SOC-neutral
    subsequent fuel of the drive-offs without EM (all ending near 2.2-2.8 m/s) is nearly the
    same for every APP, and the thesis's direct difference of the SOC-neutral totals agrees
    with the charge-regression estimate within the ~0.3 g jumps of single runs (joining at
    the drive-off's end time instead left the slow 10 % drive-off 3 m/s behind the trace:
    spread 1.9 g, direct estimate 1 g off)."""
    t = study.table
    sub0 = t.fuel_subsequent_without_em_g
    assert sub0.max() - sub0.min() < 0.75  # single runs jump by a few 0.1 g (discrete decisions)
    diff = (t.effective_fuel_saving_direct_g - t.effective_fuel_saving_g).abs()
    assert diff.max() < 0.4
    # the recharge seen in the subsequent driving (with minus without EM) has the sign of
    # the drive-off's charge drop wherever that drop is sizeable
    rech = t.fuel_subsequent_with_em_g - t.fuel_subsequent_without_em_g
    big = t.driveoff_soc_drop_pp > 0.3
    assert (rech[big] > 0.3).all()


@pytest.mark.xfail(
    strict=True,
    reason="drive-off model: its engine runs the drive-offs without EM at 18.7 %/24.8 % "
    "efficiency (thesis 10.37 %/14.81 %), so the EM saves ~0.1 g/kJ instead of 0.15-0.2 g/kJ "
    "and the effective saving stays near 0.1 g; the recharge side matches the thesis",
)
def test_effective_saving_magnitude_of_thesis(study):
    """Thesis 5.1.2: effective saving 0.78 g (10 % APP) and 0.4 g (20 % APP); at least half."""
    t = study.table.set_index("app_pct")
    for app in (10, 20):
        pub = F512["effective_fuel_saving_g"][str(app)]
        assert t.loc[app, "effective_fuel_saving_g"] >= 0.5 * pub, app


def test_energy_flow_legend_labels_cover_every_energy_term():
    """Fig. 5.8's legends showed the raw column names (electric_J, loss_aero_J, ...;
    browser audit finding): every term of a drive-off's energy balance has a label."""
    from driveoff_sim import fuel
    from driveoff_sim.experiments import simulate_driveoff

    r = simulate_driveoff(20.0, True)
    keys = [k for k in r.energy_driveoff if not k.startswith("residual")]
    assert keys and all(k in fuel.ENERGY_LABELS for k in keys), set(keys) - set(fuel.ENERGY_LABELS)
    labels = [fuel.ENERGY_LABELS[k] for k in keys]
    assert len(set(labels)) == len(labels)
    assert all("_" not in lab for lab in labels)
