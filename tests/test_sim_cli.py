"""The driveoff / metrics / cooling commands of driveoff-sim."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from _clirun import run_sim
from driveoff_sim.metrics import METRIC_NAMES

run = run_sim  # driveoff-sim ARGV -> exit status


def test_driveoff_writes_table_traces_and_figures(tmp_path, capsys):
    out = tmp_path / "o"
    assert run(["driveoff", "--app", "20", "40", "--em", "both", "--out", str(out)]) == 0
    # the message names every file written (it left out energy.csv; README audit)
    said = " ".join(capsys.readouterr().out.split())
    assert (
        f"wrote {out}/: driveoffs.csv, energy.csv, fig_5_2_driveoffs.png/.svg, "
        "fig_5_3_driveoffs.png/.svg, traces/ (4 files)"
    ) in said
    table = pd.read_csv(out / "driveoffs.csv")
    assert list(table.columns) == ["app_pct", "em", *METRIC_NAMES]
    assert len(table) == 4
    assert set(table["em"]) == {"with_em", "without_em"}
    energy = pd.read_csv(out / "energy.csv")
    assert (energy["residual_pct"].abs() < 0.5).all()
    tr = pd.read_csv(out / "traces" / "app40_with_em.csv")
    for col in (
        "time_s",
        "speed_mps",
        "engine_speed_rpm",
        "em_torque_Nm",
        "clutch_temperature_C",
        "soc_pct",
    ):
        assert col in tr.columns
    for stem in ("fig_5_2_driveoffs", "fig_5_3_driveoffs"):
        assert (out / f"{stem}.png").stat().st_size > 1000
        assert (out / f"{stem}.svg").exists()
    # the EM curves at the torque limit lay on each other unnamed: the limit line's legend
    # names the APPs whose EM torque is on it (at 40 %: most of the drive-off, per trace)
    on = tr.loc[
        tr["time_s"]
        <= table.set_index("em").loc["with_em"].query("app_pct == 40")["duration_s"].iloc[0],
        "em_torque_Nm",
    ]
    assert (on >= 25.3 - 0.05).mean() > 0.5
    assert "EM limit 25.3 N·m: APP 40 % on it" in (out / "fig_5_3_driveoffs.svg").read_text()
    assert "EM limit 25.3 N·m -->" in (out / "fig_5_2_driveoffs.svg").read_text()


def test_driveoff_rerun_leaves_no_files_of_the_earlier_run(tmp_path):
    """A second run into the same folder kept the first run's traces and figures beside a
    driveoffs.csv that no longer listed them (README walkthrough finding)."""
    out = tmp_path / "o"
    (out / "traces").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")  # not the command's: kept
    # a user's files in traces/ are not the command's either (the whole folder was pruned)
    (out / "traces" / "measured_app30.csv").write_text("time_s\n0\n")
    (out / "traces" / "app30_with_em_edited.csv").write_text("x\n")
    assert run(["driveoff", "--app", "10", "20.5", "--em", "both", "--out", str(out)]) == 0
    assert len(list((out / "traces").iterdir())) == 6
    assert run(["driveoff", "--app", "30", "--em", "off", "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "traces").iterdir()) == [
        "app30_with_em_edited.csv",
        "app30_without_em.csv",
        "measured_app30.csv",
    ]
    assert not (out / "fig_5_2_driveoffs.png").exists()  # no APP <= 20 % in this run
    assert (out / "fig_5_3_driveoffs.png").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert list(pd.read_csv(out / "driveoffs.csv").app_pct) == [30]


def test_metrics_command_on_a_written_trace(tmp_path, capsys):
    out = tmp_path / "o"
    assert run(["driveoff", "--app", "30", "--em", "off", "--out", str(out)]) == 0
    capsys.readouterr()
    js = tmp_path / "m.json"
    assert run(["metrics", str(out / "traces" / "app30_without_em.csv"), "--out", str(js)]) == 0
    assert "max_acceleration_mps2" in capsys.readouterr().out
    assert js.exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["driveoff", "--app", "120"], "--app 120 %"),
        (["driveoff", "--app", "ten"], "--app: expected numbers"),
        (["driveoff", "--app", "30", "30,30"], "--app 30: each value once"),
        (["cooling", "--flow", "1", "5", "1"], "--flow 1: each value once"),
        # one trace file for both (vehicle-file review: the second overwrote the first)
        (
            ["driveoff", "--app", "30", "30.000001", "--em", "off"],
            "--app: 30.0 and 30.000001 are both written as 30",
        ),
        # an empty list wrote header-only CSVs / crashed in a regression (bad-input audit)
        (["driveoff", "--app", ""], "--app '': expected a value, got an empty string"),
        (["fuel-improvement", "--app", ","], "--app: expected at least one number"),
        (["cooling", "--flow", " "], "--flow: expected at least one number"),
        (
            ["driveoff", "--em", "maybe"],
            "--em 'maybe': expected on (motor available), off (motor disabled) or both",
        ),
        (["cooling", "--flow", "0"], "--flow 0 l/min: expected a positive flow rate"),
        (["cooling", "--flow", "1", "0.01"], "--flow 0.01 l/min: outside what the clutch"),
        # the range errors name the option, with one range for --app (walkthrough review)
        (["driveoff", "--app"], "--app needs at least one value (got the option --out"),
        (["driveoff", "--app", "101"], "--app 101 %: expected a pedal position between 1 and"),
        (["driveoff", "--dt", "0.005"], "--dt 0.005 s: expected 1e-5 <= dt <= 0.002 s"),
        (["cooling", "--t-end", "700"], "--t-end 700 s: expected a duration in (0, 600] s"),
        (["cooling", "--app", "0"], "--app 0 %: expected a pedal position between 1 and 100"),
        (["cooling", "--t-end", "600", "--dt", "1e-5"], "--t-end / --dt = 600 s / 1e-05 s"),
        (["score", "--app", "0.5"], "--app 0.5 %: expected a pedal position between 1 and 100"),
        (["score", "--app", "200"], "--app 200 %: expected a pedal position between 1 and 100"),
        (["score", "--dt", "0.01"], "--dt 0.01 s: expected 1e-5 <= dt <= 0.002 s"),
        (["driveoff", "--app", "10", "--bogus"], "no such option '--bogus'"),
        (["driveoff", "--em", "off", "30"], "unexpected value 30 after --em: --em takes one"),
        # it said "values go after --flow", as if 30 were an oil flow (review)
        (["cooling", "--app", "50", "30"], "unexpected value 30 after --app: --app takes one"),
    ],
)
def test_bad_options_exit_2_and_write_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    assert run([*argv, "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("mass_kg = 1750\n", "key mass_kg stands outside any section; it belongs in [vehicle]"),
        (
            "max_torque_Nm = 300\n",
            "key max_torque_Nm stands outside any section; it belongs in [ice] or [em]",
        ),
        ("massy = 1\n", "key massy stands outside any section; keys belong in one of the sections"),
        ("[[gears]]\nratio = 3\n", "unknown section [[gears]]; expected one of meta, ice"),
    ],
)
def test_vehicle_key_outside_any_section_is_named(tmp_path, capsys, text, needle):
    """A key above every header was reported as an unknown section [mass_kg]."""
    veh = tmp_path / "v.toml"
    veh.write_text(text, encoding="utf-8")
    out = tmp_path / "o"
    assert run(["driveoff", "--app", "20", "--vehicle", str(veh), "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_bad_vehicle_file_exit_2(tmp_path, capsys):
    veh = tmp_path / "v.toml"
    veh.write_text("[clutch]\noil_flow = 5\n", encoding="utf-8")
    out = tmp_path / "o"
    assert run(["driveoff", "--app", "20", "--vehicle", str(veh), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown key [clutch] oil_flow" in err
    assert not out.exists()


def test_metrics_command_bad_trace(tmp_path, capsys):
    f = tmp_path / "bad.csv"
    f.write_text("time_s,speed\n0,1\n", encoding="utf-8")
    assert run(["metrics", str(f)]) == 2
    assert "missing column 'acceleration_mps2'" in capsys.readouterr().err
    # a ;-separated export is read like a comma CSV (its error is about the content)
    f.write_text("time_s;speed\n0;1\n", encoding="utf-8")
    assert run(["metrics", str(f)]) == 2
    assert "missing column 'acceleration_mps2'" in capsys.readouterr().err


def test_cooling_command(tmp_path):
    out = tmp_path / "c"
    assert (
        run(["cooling", "--app", "50", "--flow", "1", "5", "--t-end", "5", "--out", str(out)]) == 0
    )
    s = pd.read_csv(out / "cooling.csv")
    assert sorted(set(s["oil_flow_l_per_min"])) == [1.0, 5.0]
    assert (out / "fig_5_5_cooling.png").exists()
    assert s["duration_s"].between(0.5, 2.0).all()


def test_cooling_cut_short_before_lock_up_is_said(tmp_path, capsys):
    """Review: --t-end 0.5 reported half the drive-off's heat and no cooling, exit 0 and no
    word (driveoff and score warn about the same case)."""
    out = tmp_path / "c"
    capsys.readouterr()
    assert run(["cooling", "--flow", "1", "--t-end", "0.5", "--out", str(out)]) == 0
    s = pd.read_csv(out / "cooling.csv")
    assert s["duration_s"].isna().all()
    err = " ".join(capsys.readouterr().err.split())
    for em in ("without EM", "with EM"):
        assert f"warning: oil flow 1 l/min {em}: no lock-up within the 0.5 s simulated" in err


def test_bad_step_size_exit_2(tmp_path, capsys):
    out = tmp_path / "o"
    assert run(["driveoff", "--app", "20", "--dt", "0.01", "--out", str(out)]) == 2
    assert "--dt 0.01 s: expected 1e-5 <= dt <= 0.002 s" in capsys.readouterr().err
    assert not out.exists()


def test_metrics_command_notes_a_trace_without_lockup(tmp_path, capsys):
    t = np.arange(0.0, 2.0, 0.01)
    f = tmp_path / "nolock.csv"
    pd.DataFrame(
        {
            "time_s": t,
            "acceleration_mps2": np.minimum(5.0 * t, 2.0),
            "engine_speed_rpm": np.full_like(t, 1000.0),
            "clutch_speed_rpm": 300.0 * t,
        }
    ).to_csv(f, index=False)
    assert run(["metrics", str(f)]) == 0
    captured = capsys.readouterr()
    assert "no lock-up" in captured.err
    assert "duration_s                   nan" in captured.out


def test_metrics_command_says_which_columns_an_acceleration_only_trace_lacks(tmp_path, capsys):
    """A trace without engine_speed_rpm gave NaN duration, heat and plateau without a word
    (bad-input audit)."""
    t = np.arange(0.0, 3.0, 0.01)
    f = tmp_path / "acc.csv"
    pd.DataFrame({"time_s": t, "acceleration_mps2": np.minimum(2.0 * t, 2.5)}).to_csv(
        f, index=False
    )
    assert run(["metrics", str(f)]) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "has no column(s)" in err and "engine_speed_rpm" in err
    assert "duration_s" in err and "heat_J" in err and "are NaN" in err


def test_driveoff_writes_all_or_nothing_including_traces(tmp_path):
    """driveoff writes driveoffs.csv, energy.csv, traces/*.csv and figures through a staging
    folder: when one target cannot be replaced (here a trace path that is a folder), none of
    the earlier results change and no staging folder is left behind."""
    import hashlib

    from driveoff_sim.cli import main

    out = tmp_path / "d"
    main(["driveoff", "--app", "10", "--out", str(out)])
    assert (out / "traces" / "app10_with_em.csv").is_file()

    def digest():
        return {
            str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in out.rglob("*")
            if p.is_file()
        }

    before = digest()
    (out / "traces" / "app20_without_em.csv").mkdir()  # in the way of the next run's trace
    with pytest.raises(SystemExit) as exc:
        main(["driveoff", "--app", "20", "--out", str(out)])
    assert exc.value.code == 2
    assert digest() == before
    assert not [p for p in out.iterdir() if p.name.startswith(".stage-")]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["cooling", "--app", "30", "40", "--flow", "1"],
            "unexpected value 40 after --app: --app takes one value",
        ),
        (["cooling", "40", "--app", "30", "--flow", "1"], "unexpected value 40 before any option"),
        (
            ["fuel-improvement", "--start-stop", "10", "--app", "20"],
            "after --start-stop: --start-stop takes no value",
        ),
    ],
)
def test_a_stray_value_after_a_one_value_option_is_refused(tmp_path, capsys, argv, message):
    """cooling --app 30 40 --flow 1 ran with an oil flow of 40 l/min (bad-input audit)."""
    out = tmp_path / "c"
    assert run([*argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [
        # values repeated elsewhere on the line were taken for strays (review finding)
        ["cooling", "--t-end", "1", "--flow", "0.5", "1", "3"],
        ["cooling", "--app", "30", "--t-end", "1", "--flow", "1", "30"],
        ["driveoff", "--em", "off", "--app", "10", "20"],
        ["driveoff", "--app=10", "20", "--em", "off"],
    ],
)
def test_list_values_anywhere_on_the_line_are_accepted(tmp_path, argv):
    assert (
        run(
            [*argv, "--dt", "0.002", "--out", str(tmp_path / "o")]
            if argv[0] == "driveoff"
            else [*argv, "--out", str(tmp_path / "o")]
        )
        == 0
    )


def test_an_unknown_option_is_named_as_such(capsys):
    assert run(["driveoff", "--app", "10", "--em", "off", "--bogus"]) == 2
    assert "no such option '--bogus'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "heads"),
    [
        (["driveoff", "--app", "20"], ["a_max", "T_max", "E_el"]),
        (["cooling", "--flow", "1", "--t-end", "2"], ["oil flow", "T_end", "drop"]),
    ],
)
def test_terminal_tables_fit_80_columns(tmp_path, capsys, monkeypatch, argv, heads):
    """`driveoff` and `cooling` printed pandas tables wider than 80 columns that wrapped
    into pairs of lines (README walkthrough finding): now rich tables with short headers
    and units that fit an 80-column terminal."""
    from _clirun import run_sim

    monkeypatch.setenv("COLUMNS", "80")
    assert run_sim([*argv, "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(ln) for ln in lines) <= 80
    assert all(h in out for h in heads) and "…" not in out


def _off_argv(cmd: str, apps: list[str], vehicle, out) -> list[str]:
    """argv of a drive-off command without EM on a vehicle file."""
    return [cmd, "--app", *apps, "--em", "off", "--vehicle", str(vehicle), "--out", str(out)]


def test_driveoff_that_never_locks_up_is_warned(tmp_path, capsys):
    """On a 12 % grade at 20 % APP the pedal's torque does not climb the hill: the car
    rolls back ~1 m/s and never locks up; the table showed '–' and 51 kJ without comment.
    A drive-off that locks up is not warned."""
    from driveoff_sim.cli import main

    f = tmp_path / "hill.toml"
    f.write_text("[vehicle]\nroad_grade_pct = 12.0\n")
    main(_off_argv("driveoff", ["20", "30"], f, tmp_path / "o"))
    err = " ".join(capsys.readouterr().err.split())
    assert "APP 20 % without EM: no lock-up within the 10.0 s simulated" in err
    assert "rolled back up to" in err and "12 % grade" in err
    assert "APP 30 %" not in err
    # README review: its drive-off row of energy.csv was empty; it is the whole run, as
    # its metrics are (the run's fuel and heat), and it still balances
    import pandas as pd

    e = pd.read_csv(tmp_path / "o" / "energy.csv").set_index(["app_pct", "window"])
    d20, r20 = e.loc[(20, "driveoff")], e.loc[(20, "run")]
    num = [c for c in e.columns if c.endswith("_J") or c.endswith("_pct")]
    assert d20[num].notna().all() and (d20[num] == r20[num]).all()
    assert abs(d20["residual_pct"]) < 1e-6
    t = pd.read_csv(tmp_path / "o" / "driveoffs.csv").set_index("app_pct")
    assert t.loc[20, "fuel_g"] * 43000.0 == pytest.approx(d20["fuel_J"], rel=1e-3)
    assert t.loc[20, "heat_J"] == pytest.approx(d20["loss_clutch_J"], rel=1e-3)
    d30, r30 = e.loc[(30, "driveoff")], e.loc[(30, "run")]
    assert d30["fuel_J"] < r30["fuel_J"]  # locked up: the window ends there


def test_a_lock_up_with_the_car_standing_is_warned(tmp_path, capsys):
    """Vehicle-file review: with near-zero driveline and wheel inertias the wheels spin, the
    clutch closes after 0.05-0.3 s with the car at ~0 m/s, and the table reported a finished
    drive-off (exit 0, no warning)."""
    from driveoff_sim.cli import main

    f = tmp_path / "spin.toml"
    f.write_text(
        "[transmission]\nodd_shaft_inertia_kgm2 = 1e-12\neven_shaft_inertia_kgm2 = 1e-12\n"
        "differential_inertia_kgm2 = 1e-12\n[vehicle]\nwheel_inertia_kgm2 = 1e-12\n"
    )
    main(_off_argv("driveoff", ["30"], f, tmp_path / "o"))
    err = " ".join(capsys.readouterr().err.split())
    assert "APP 30 % without EM: the clutch locked up after" in err
    assert "it did not drive off" in err
    capsys.readouterr()
    main([*_off_argv("score", ["30"], f, tmp_path / "s"), "--quiet"])
    err = " ".join(capsys.readouterr().err.split())
    assert "the clutch locked up with the car at 0.000 m/s: it did not drive off" in err


def test_a_wheel_spin_launch_is_warned(tmp_path, capsys):
    """The README's example vehicle file (1750 kg, 4 % grade, 1200 rpm plateaus) at 50 % APP
    without EM spins the wheels: tyre slip 193 % at lock-up, a_max 4.74 m/s², no warning
    (review). Now the slip beyond the tyre's friction peak is said; 30 % APP stays below
    it, and so does every shipped drive-off (<= 5.6 %)."""
    from driveoff_sim.cli import main

    f = tmp_path / "readme.toml"
    f.write_text(
        "[vehicle]\nmass_kg = 1750.0\nroad_grade_pct = 4.0\n[clutch]\noil_flow_l_per_min = 2.0\n"
        "[controller]\nplateau_rpm = [800.0, 1000.0, 1200.0, 1200.0, 1200.0, 1200.0, 1200.0, "
        "1200.0, 1200.0]\n"
    )
    main(_off_argv("driveoff", ["30", "50"], f, tmp_path / "o"))
    err = " ".join(capsys.readouterr().err.split())
    assert "APP 50 % without EM: the wheels spin, tyre slip up to" in err
    assert "(the friction peak is at 10 %, [tire] slip_at_mu_max)" in err
    assert "APP 30 %" not in err
    import pandas as pd

    tr = pd.read_csv(tmp_path / "o" / "traces" / "app50_without_em.csv")
    assert tr.tire_slip.max() > 1.0
    main(["driveoff", "--app", "50", "--out", str(tmp_path / "s")])
    assert "wheels spin" not in capsys.readouterr().err


def test_simulator_figures_and_json_say_the_maps_are_reconstructed(tmp_path):
    """Cycle review: only the HTML pages said the maps are reconstructed; the figures that
    cite the thesis (Figs. 5.2/5.3, 5.7, 5.8) and the JSON summaries did not."""
    import json

    from driveoff_sim import params
    from driveoff_sim.cli import main

    main(["driveoff", "--app", "30", "--em", "off", "--out", str(tmp_path / "d")])
    svg = (tmp_path / "d" / "fig_5_3_driveoffs.svg").read_text()
    assert "reconstructed simulator maps" in svg
    main(["clutch-life", "--out", str(tmp_path / "c")])
    doc = json.loads((tmp_path / "c" / "clutch_life.json").read_text())
    assert doc["maps"] == params.MAPS_LABEL
    import matplotlib.pyplot as plt

    fig = plt.figure()
    params.stamp_reconstructed(fig)
    assert [t.get_text() for t in fig.texts] == [params.MAPS_LABEL]
    plt.close(fig)


def test_terminal_tables_show_apps_flows_and_tiny_distances_as_given(tmp_path, capsys):
    """Review: APP 12.5 and 12.4 % both showed "12", a 0.02 l/min oil flow "0.0", a 1 ms cycle
    of 0.3 µm printed 43703.75 l/100 km, a 100 km lifetime "0.0 years"."""
    from driveoff_sim.cli import main

    main(["driveoff", "--app", "12.5", "12.4", "--em", "off", "--out", str(tmp_path / "d")])
    out = capsys.readouterr().out
    assert " 12.5 " in out and " 12.4 " in out
    main(["cooling", "--flow", "0.02", "--out", str(tmp_path / "c")])
    assert " 0.02 " in capsys.readouterr().out
    f = tmp_path / "ms.csv"
    f.write_text("time_s,speed_kmh\n0,0\n0.001,10\n")
    main(["cycle", str(f), "--no-compare", "--out", str(tmp_path / "m")])
    out = " ".join(capsys.readouterr().out.split())
    assert "n/a per km (the car moved" in out and "l/100 km" not in out
    main(["clutch-life", "--lifetime-km", "100", "--out", str(tmp_path / "l")])
    out = capsys.readouterr().out
    assert "0.0 years" not in out and "0.00667 years" in out
    main(["clutch-life", "--lifetime-km", "30000000", "--out", str(tmp_path / "l2")])
    assert "lifetime                 2000.0 years" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args",
    [
        ["clutch-life", "--km-per-year", "1000001"],
        ["upshift", "--acc", "5.0000001"],
        ["cycle", "urban", "--lambda0", "12.0000001"],
        ["cycle", "urban", "--anticipation", "2.0000001"],
        ["cooling", "--flow", "1000.0001"],
        ["fuel-improvement", "--app", "100.0000001"],
    ],
)
def test_a_refused_value_is_shown_as_given(tmp_path, capsys, args):
    """Refused values just beyond a bound were rounded onto it ("expected (0, 5], got 5";
    options review)."""
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert args[-1].rstrip("0") in capsys.readouterr().err.replace("1000001.0", "1000001")
    assert not (tmp_path / "o").exists()


def test_number_text_is_exact_and_short():
    from psychodrive.errors import number_text

    assert number_text(5.0000001) == "5.0000001" and number_text(5.0) == "5"
    assert number_text(1e9) == "1e+09" and number_text(0.1) == "0.1"
    for v in (1 / 3, 12.0000001, 1000001.0, 2.5e-300):
        assert float(number_text(v)) == v
