"""Shift heat of sequential upshifts with and without EM (thesis 5.2.2, Table 5.6)."""

from __future__ import annotations

import numpy as np
import pytest

from _paths import PUBLISHED
from driveoff_sim import shifting

T56 = PUBLISHED["section_5_2"]["table_5_6_upshift_heat_J"]


@pytest.fixture(scope="module")
def downshift_case():
    # EM driving: start SOC above the 50 % target, the A-ECMS discharges (load-point downshifting)
    tab, res = shifting.upshift_study(0.4, soc_start_pct=60.0)
    return tab, res


@pytest.fixture(scope="module")
def upshift_case():
    # load-point upshifting: start SOC below the target, the A-ECMS charges through the ICE
    tab, res = shifting.upshift_study(0.7, soc_start_pct=45.0)
    return tab, res


def test_all_upshifts_2_to_7_present(downshift_case):
    tab, _ = downshift_case
    assert list(tab.gear) == [2, 3, 4, 5, 6, 7]
    assert tab.heat_without_em_J.notna().all()
    assert (tab.heat_without_em_J > 0).all()
    # odd gears on C1, even gears on C2
    assert list(tab.clutch) == ["C2", "C1", "C2", "C1", "C2", "C1"]


def test_without_em_pattern_matches_table_5_6(downshift_case):
    """Without EM the big ratio steps into 3rd and 5th cost more heat than those into 2nd/4th (Table 5.6)."""
    tab, _ = downshift_case
    h = dict(zip(tab.gear, tab.heat_without_em_J, strict=True))
    pub = {int(g): T56[g][0] for g in ("2", "3", "4", "5", "6", "7")}
    assert h[3] > h[2] and h[3] > h[4]
    assert h[5] > h[4] and h[5] > h[6]
    assert pub[3] > pub[2] and pub[5] > pub[4]


def test_em_driving_lowers_shift_heat_in_3rd_and_5th(downshift_case):
    tab, _ = downshift_case
    h0 = dict(zip(tab.gear, tab.heat_without_em_J, strict=True))
    h1 = dict(zip(tab.gear, tab.heat_with_em_J, strict=True))
    for g in (3, 5):
        assert h1[g] <= 0.7 * h0[g], g  # thesis: -47 % and -70 %
    for g in range(2, 8):
        assert h1[g] <= 1.05 * h0[g], g  # EM driving never adds shift heat


def test_load_point_upshifting_raises_shift_heat_several_fold(upshift_case):
    tab, res = upshift_case
    ratio = tab.heat_with_em_J / tab.heat_without_em_J
    charging = tab.em_torque_with_em_Nm < -1.0
    assert charging.any()
    assert ratio[charging].max() >= 2.0  # thesis: 1143 J vs 247 J in 4th gear
    assert (ratio[charging] >= 0.95).all()


def test_energy_balance_of_upshift_runs(downshift_case):
    _, res = downshift_case
    for r in res.values():
        assert abs(r.energy["energy_balance_residual_pct"]) < 0.5


def test_phased_upshift_heat_is_integral_of_torque_times_slip(downshift_case):
    """Independent check: the shift heat of the conventional run equals ∫ T_clutch (ω_e − ω_out) dt of the trace
    within the resolution of the logged 20 ms samples."""
    _, res = downshift_case
    r = res[False]
    tr = r.trace
    sh = r.shifts[(r.shifts.phased == 1) & (r.shifts.to_gear == 3)].iloc[0]
    win = tr[(tr.phase == 2.0) & (tr.time_s > sh.time_s) & (tr.time_s < sh.time_s + 3.0)]
    ratios = np.array(PUBLISHED["vehicle_table_4_1"]["transmission"]["ratios_incl_final_drive"])
    w_e = win.engine_speed_rpm.to_numpy() * np.pi / 30
    w_out = win.v_mps.to_numpy() / 0.31 * ratios[2]
    q = float(
        np.sum(
            win.clutch_torque_Nm.to_numpy() * np.clip(w_e - w_out, 0, None) * win.dt_s.to_numpy()
        )
    )
    assert q == pytest.approx(sh.heat_J, rel=0.1)


def test_cli_upshift(tmp_path, capsys):
    """The terminal names the settings used (the SOC defaults follow the vehicle's target)
    and the load-point-upshifting shifts, which were only in their CSV; a shift the EM
    carried is 0 J, not its 1.5e-11 J round-off (walkthrough review)."""
    import pandas as pd

    from driveoff_sim.cli import main

    main(["upshift", "--out", str(tmp_path)])
    up = pd.read_csv(tmp_path / "upshifts.csv")
    assert list(up.columns[:3]) == ["gear", "heat_without_em_J", "heat_with_em_J"]
    assert (tmp_path / "load_point_upshift.csv").exists()
    heats = up.heat_with_em_J.to_numpy()
    assert ((heats == 0.0) | (heats > 1e-3)).all()
    assert (heats == 0.0).any()
    out = capsys.readouterr().out
    assert "settings: 0.4 m/s², EM run from 60 % SOC (target 50 %)" in out
    lpu = pd.read_csv(tmp_path / "load_point_upshift.csv")
    charging = lpu[lpu.em_torque_with_em_Nm < -1.0]
    assert len(charging) >= 1
    for g in charging.gear:
        assert f"load-point upshifting into gear {g} (" in out
    assert "warning" not in capsys.readouterr().err  # the defaults need no warning


def test_cli_upshift_says_what_its_settings_leave_out(tmp_path, capsys):
    """Review: at --lpu-acc 4 the load-point run's gears 5-7 were NaN without a word; a
    start SOC below the target let the EM charge into the main run's shifts, and one above
    it gave no load-point upshifting, both unnamed."""
    import pandas as pd

    from driveoff_sim.cli import main

    main(["upshift", "--lpu-acc", "4", "--out", str(tmp_path / "a")])
    lpu = pd.read_csv(tmp_path / "a" / "load_point_upshift.csv").set_index("gear")
    out = " ".join(capsys.readouterr().out.split())
    assert lpu.heat_with_em_J.isna().sum() >= 2
    for g in lpu.index[lpu.heat_with_em_J.isna() | lpu.heat_without_em_J.isna()]:
        assert f"load-point upshifting run: into gear {g} (" in out and "NaN in the table" in out
    main(["upshift", "--soc-start", "45", "--lpu-soc-start", "55", "--out", str(tmp_path / "b")])
    err = " ".join(capsys.readouterr().err.split())
    up = pd.read_csv(tmp_path / "b" / "upshifts.csv")
    gears = ", ".join(str(g) for g in up.gear[up.em_torque_with_em_Nm < -1.0])
    assert (
        gears
        and f"warning: --soc-start 45 %: the EM charges into the shifts into gear(s) {gears}" in err
    )
    assert "the EM charges into no upshift, so the run shows no load-point upshifting" in err


def test_fine_step_halving_changes_shift_and_driveoff_heat_little():
    from driveoff_sim import cycle_sim, cycles

    a, _ = shifting.upshift_study(0.4, options=cycle_sim.CycleOptions(dt_fine_s=1e-3))
    b, _ = shifting.upshift_study(0.4, options=cycle_sim.CycleOptions(dt_fine_s=5e-4))
    assert np.allclose(a.heat_without_em_J, b.heat_without_em_J, rtol=0.02)
    u = cycles.urban()
    r1 = cycle_sim.simulate(u, options=cycle_sim.CycleOptions(mode="conventional", dt_fine_s=1e-3))
    r2 = cycle_sim.simulate(u, options=cycle_sim.CycleOptions(mode="conventional", dt_fine_s=5e-4))
    assert r2.driveoffs.heat_J.iloc[0] == pytest.approx(r1.driveoffs.heat_J.iloc[0], rel=0.02)
    # a conventional urban drive-off (backward-following pedal): heat of the order of Table 5.3
    assert 1000.0 < r1.driveoffs.heat_J.iloc[0] < 10000.0


def _max_shift_clutch_torque(res, to_gear):
    sh = res.shifts
    r = sh[(sh.to_gear == to_gear) & (sh.from_gear == to_gear - 1) & (sh.phased == 1)].iloc[0]
    tr = res.trace
    w = tr[(tr.time_s > r.time_s) & (tr.time_s <= r.time_s + 2.0) & (tr.phase == 2)]
    return float(w.clutch_torque_Nm.max())


def test_load_point_upshift_heat_scales_with_clutch_torque(upshift_case):
    """With the fixed phase durations of 5.2.2 the shift heat grows in proportion to the
    on-coming clutch torque: charging shifts' heat ratio equals their torque ratio within
    15 % (this is why the thesis's 4.6x at 1.5x torque, 5.2.2, is not reached)."""
    tab, res = upshift_case
    charging = tab[tab.em_torque_with_em_Nm < -1.0]
    assert len(charging)
    for _, row in charging.iterrows():
        g = int(row.gear)
        t_ratio = _max_shift_clutch_torque(res[True], g) / _max_shift_clutch_torque(res[False], g)
        h_ratio = row.heat_with_em_J / row.heat_without_em_J
        assert t_ratio > 1.5, g  # charging torque flows through the on-coming clutch
        assert h_ratio == pytest.approx(t_ratio, rel=0.15), g


@pytest.mark.xfail(
    strict=True,
    reason="the A-ECMS decision held into a shift is near bang-bang (EM off or 11-25 N m); at "
    "60 % start SOC the EM also drives in 1st and 3rd, so the shifts into 2nd and 4th lose "
    "heat too (thesis: -3.5 %, -3.1 %)",
)
def test_em_leaves_shifts_into_2nd_and_4th_nearly_unchanged(downshift_case):
    tab, _ = downshift_case
    h0 = dict(zip(tab.gear, tab.heat_without_em_J, strict=True))
    h1 = dict(zip(tab.gear, tab.heat_with_em_J, strict=True))
    for g in (2, 4):
        assert abs(h1[g] / h0[g] - 1.0) <= 0.2, g


@pytest.mark.xfail(
    strict=True,
    reason="shift heat scales with the on-coming clutch torque at fixed phase durations; "
    "the thesis's 4.6x at 1.5x torque needs a longer slip it does not describe",
)
def test_load_point_upshifting_at_least_threefold(upshift_case):
    tab, _ = upshift_case
    charging = tab.em_torque_with_em_Nm < -1.0
    ratio = tab.heat_with_em_J / tab.heat_without_em_J
    assert ratio[charging].max() >= 3.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--lpu-acc", "-1"], "--lpu-acc: expected an acceleration in [0.05, 5] m/s^2, got -1.0"),
        # 1e-6 ran out of memory (127 GiB; options review); 5.0000001 was shown as 5
        (["--acc", "1e-6"], "--acc: expected an acceleration in [0.05, 5] m/s^2, got 1e-06"),
        (["--acc", "5.0000001"], "got 5.0000001"),
        (["--acc", "0"], "--acc: expected an acceleration"),
        (["--soc-start", "90"], "--soc-start: expected a SOC in the vehicle's window 30..70 %"),
        (["--lpu-soc-start", "20"], "--lpu-soc-start: expected a SOC in the vehicle's window"),
        # the vehicle's own window (vehicle-file review: a fixed 30..70 % accepted 35 for a
        # 45..55 % window)
        (
            ["--soc-start", "35", "--vehicle", "WINDOW"],
            "--soc-start: expected a SOC in the vehicle's window 45..55 %",
        ),
    ],
)
def test_cli_upshift_errors_name_the_option_before_simulating(tmp_path, capsys, args, message):
    """--lpu-acc was reported as --acc, and the SOC options as 'start SOC' after the first
    2 s run."""
    from driveoff_sim.cli import main

    win = tmp_path / "window.toml"
    win.write_text("[battery]\nmin_soc_pct = 45.0\nmax_soc_pct = 55.0\n")
    args = [str(win) if a == "WINDOW" else a for a in args]
    with pytest.raises(SystemExit) as exc:
        main(["upshift", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_upshift_names_the_run_that_lacks_a_shift(tmp_path, capsys):
    """At 3 m/s^2 the run without EM shifts into 5th before 30 m/s, the run with EM does
    not: the message named 'highest gear reached 5' for the gear it said was missing."""
    import pandas as pd

    from driveoff_sim.cli import main

    main(["upshift", "--acc", "3", "--out", str(tmp_path)])
    up = pd.read_csv(tmp_path / "upshifts.csv").set_index("gear")
    out = " ".join(capsys.readouterr().out.split())
    for g in (5, 6, 7):
        line = out.split(f"into gear {g} ")[1].split("into gear")[0]
        for col, label in (("heat_without_em_J", "without EM"), ("heat_with_em_J", "with EM")):
            named = f"run {label}" in line or f"and {label}" in line
            assert named == bool(np.isnan(up.loc[g, col])), (g, label, line)


def test_cli_upshift_defaults_follow_the_vehicle_s_soc_window(tmp_path, monkeypatch):
    """Code review: with fixed defaults of 60 / 45 % a vehicle with a 45..55 % window was
    refused although the user gave no SOC option; the defaults are 10 pp above and 5 pp
    below the target, inside the window."""
    from driveoff_sim import shifting
    from driveoff_sim.cli import main

    seen = []

    class Stop(Exception):
        pass

    def fake(acc, vehicle=None, soc_start_pct=None, **kw):
        seen.append(soc_start_pct)
        if len(seen) == 2:
            raise Stop
        return None, None

    monkeypatch.setattr(shifting, "upshift_study", fake)
    win = tmp_path / "window.toml"
    win.write_text("[battery]\nmin_soc_pct = 45.0\nmax_soc_pct = 55.0\n")
    with pytest.raises(Stop):
        main(["upshift", "--vehicle", str(win), "--out", str(tmp_path / "o")])
    assert seen == [55.0, 45.0]
    seen.clear()
    with pytest.raises(Stop):
        main(["upshift", "--out", str(tmp_path / "o2")])
    assert seen == [60.0, 45.0]  # the shipped vehicle: as before


def test_upshift_soc_defaults_follow_the_vehicle_window(tmp_path, capsys):
    """With a 40..90 % window and a 65 % target the default EM-run SOC (75 %) lies in the
    vehicle's window but CycleOptions refused it against a fixed 30..70 % (review); the
    cycle now checks the vehicle's own window."""
    from driveoff_sim import cycle_sim, cycles
    from driveoff_sim.cli import main
    from psychodrive.errors import PsychodriveError

    veh = tmp_path / "v.toml"
    veh.write_text(
        "[battery]\nmin_soc_pct = 40.0\nmax_soc_pct = 90.0\n[controller]\ntarget_soc_pct = 65.0\n"
    )
    main(["upshift", "--vehicle", str(veh), "--out", str(tmp_path / "o")])
    assert "EM run from 75 % SOC (target 65 %)" in capsys.readouterr().out
    with pytest.raises(
        PsychodriveError, match=r"soc_start_pct: expected a SOC in the vehicle's window 30\.\.70 %"
    ):
        cycle_sim.simulate(cycles.urban(), options=cycle_sim.CycleOptions(soc_start_pct=75.0))
