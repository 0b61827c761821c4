"""Scoring simulated drive-offs subjectively and ecologically (issue 9, thesis 5.1.2).

Three kinds of checks:

* the join on the thesis's own drive-offs (Tables 5.1 and 5.3) reproduces Table 5.2
  and the 83.82 % heat reduction, and its probabilities equal an independent
  evaluation of Eqs. 3.1-3.3;
* on the *simulated* drive-offs the qualitative findings of 5.1.2 hold (asserted on
  the numbers, not on :func:`driveoff_sim.score.findings`);
* the contract: exact column order, other-study models, ``--with-fuel``, the CLI's
  errors (exit 2, nothing written) and its files.
"""

from __future__ import annotations

import math
import re
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED
from driveoff_sim import score as S
from psychodrive.errors import InputError, PsychodriveError
from psychodrive.models import CriterionModel, ModelSet, Predictor, load_model, save_model
from psychodrive.scoring import score_table

#: The columns of ``scores.csv`` for the published model, exactly as issue 9 lists them.
ISSUE_COLUMNS = [
    "app_pct",
    "em",
    "max_acceleration_mps2",
    "mean_jerk_mps3",
    "response_time_ms",
    "p_sportiness",
    "p_jerkiness",
    "p_comfort",
    "region",
    "extrapolated",
    "heat_J",
    "max_clutch_temperature_C",
    "fuel_g",
    "electric_energy_J",
    "overall_efficiency_pct",
]
APPS = (10.0, 20.0, 30.0, 40.0, 50.0)
EQ = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]


def thesis_driveoffs() -> pd.DataFrame:
    """Tables 5.1 + 5.3 (+ the overall efficiencies of 5.1.2) as a drive-off table."""
    t51 = PUBLISHED["table_5_1_drive_offs"]
    t53 = PUBLISHED["table_5_3_clutch_thermal"]
    eff = PUBLISHED["section_5_1_2_fuel_findings"]["overall_efficiency_pct"]
    rows = []
    for app in ("10", "20", "30", "40", "50"):
        for em in ("without_em", "with_em"):
            r = {"app_pct": float(app), "em": em}
            r.update(dict(zip(t51["columns"], t51[app][em], strict=True)))
            r.update(dict(zip(t53["columns"], t53[app][em], strict=True)))
            r.update(
                {
                    "response_time_ms": math.nan,
                    "fuel_g": math.nan,
                    "electric_energy_J": math.nan,
                    "overall_efficiency_pct": eff[em][app],
                }
            )
            rows.append(r)
    return pd.DataFrame(rows)


def eq_3_1_to_3_3(jerk, acc) -> dict[str, np.ndarray]:
    """Independent evaluation of the printed Equations 3.1-3.3 (fractions)."""
    out = {}
    for c in ("sportiness", "jerkiness", "comfort"):
        z = EQ[c]["intercept"] + EQ[c]["jerk"] * np.asarray(jerk) + EQ[c]["acc"] * np.asarray(acc)
        out[c] = 1.0 / (1.0 + np.exp(-z))
    return out


# ------------------------------------------------------------------ thesis drive-offs


def test_columns_are_exactly_the_issue_contract():
    assert S.score_columns("published") == ISSUE_COLUMNS
    assert S.score_columns("published", with_fuel=True) == [
        *ISSUE_COLUMNS,
        "effective_fuel_saving_g",
    ]
    scores = S.join_scores(thesis_driveoffs(), "published")
    assert list(scores.columns) == ISSUE_COLUMNS


def test_table_5_1_through_the_join_reproduces_table_5_2():
    df = thesis_driveoffs()
    scores = S.join_scores(df, "published")
    ref = eq_3_1_to_3_3(df["mean_jerk_mps3"], df["max_acceleration_mps2"])
    for c, v in ref.items():
        # the printed coefficients, evaluated independently
        np.testing.assert_allclose(scores[f"p_{c}"], v, rtol=1e-12)
    row = scores[(scores["app_pct"] == 50) & (scores["em"] == "with_em")].iloc[0]
    # Table 5.2, 50 % APP with EM (quoted in issue 4)
    assert round(100 * row["p_sportiness"], 1) == 66.7
    assert round(100 * row["p_jerkiness"], 1) == 54.9
    assert round(100 * row["p_comfort"], 1) == 18.1
    # one way to score: the join's subjective part is psychodrive.scoring.score_table's
    direct = score_table(df, "published")
    for c in ("p_sportiness", "p_jerkiness", "p_comfort", "region", "extrapolated"):
        assert list(scores[c]) == list(direct[c])
    # the ecological columns pass through untouched
    pd.testing.assert_frame_equal(
        scores[list(S.ECOLOGICAL_COLUMNS)], df[list(S.ECOLOGICAL_COLUMNS)], check_dtype=False
    )
    # only the 50 % with-EM drive-off lies inside the study-1 design range
    assert list(scores.loc[~scores["extrapolated"], ["app_pct", "em"]].itertuples(index=False)) == [
        (50.0, "with_em")
    ]


def test_heat_reduction_equal_weights_is_the_thesis_83_82_pct():
    red = S.mean_heat_reduction_pct(S.join_scores(thesis_driveoffs(), "published"))
    assert red == pytest.approx(
        PUBLISHED["table_5_3_clutch_thermal"]["mean_heat_reduction_pct_equal_weights"], abs=0.005
    )
    hr = S.heat_reduction(S.join_scores(thesis_driveoffs(), "published")).set_index("app_pct")
    # "The lowest reduction is about 55.6 % at 50 % APP", "a maximum reduction of 21.57 °C"
    assert hr.loc[50.0, "heat_reduction_pct"] == pytest.approx(55.7, abs=0.1)
    assert hr["temperature_reduction_C"].max() == pytest.approx(21.57, abs=0.005)


def test_findings_hold_on_the_thesis_drive_offs_and_fail_when_the_modes_are_swapped():
    scores = S.join_scores(thesis_driveoffs(), "published")
    fs = {f.key: f for f in S.findings(scores)}
    assert set(fs) == {
        "sportiness_rises_with_app",
        "jerkiness_rises_with_app",
        "comfort_falls_with_app",
        "em_raises_jerkiness",
        "em_lowers_comfort",
        "em_lowers_heat",
    }
    assert all(f.holds is True for f in fs.values()), [f for f in fs.values() if not f.holds]
    swapped = scores.copy()
    swapped["em"] = swapped["em"].map({"with_em": "without_em", "without_em": "with_em"})
    fs2 = {f.key: f.holds for f in S.findings(swapped)}
    assert fs2["em_raises_jerkiness"] is False
    assert fs2["em_lowers_comfort"] is False
    assert fs2["em_lowers_heat"] is False
    # only one mode: the EM statements cannot be checked
    one = {f.key: f.holds for f in S.findings(scores[scores["em"] == "without_em"])}
    assert one["em_lowers_heat"] is None and one["sportiness_rises_with_app"] is True


def test_a_rise_or_fall_shows_on_the_page():
    """Pages review: "comfort falls" held on 87.3879 -> 87.3785 % (0.009 pp), which the
    page showed as "87.4 %, 87.4 %". The detail has as many decimals as show each step."""
    scores = S.join_scores(thesis_driveoffs(), "published")
    wo = scores["em"] == "without_em"
    last = scores[wo]["app_pct"].max()
    prev = scores[wo & (scores["app_pct"] < last)]["app_pct"].max()
    flat = scores.copy()
    p_prev = float(flat.loc[wo & (flat["app_pct"] == prev), "p_comfort"].iloc[0])
    flat.loc[wo & (flat["app_pct"] == last), "p_comfort"] = p_prev - 0.00009
    f = {x.key: x for x in S.findings(flat)}["comfort_falls_with_app"]
    assert f.holds is True
    shown = [part.split(": ")[1] for part in f.detail.split(", ")]
    assert len(set(shown[-2:])) == 2, f.detail  # 0.009 pp apart: three decimals
    assert shown[-1] == f"{100 * (p_prev - 0.00009):.3f} %"
    assert S._distinct_digits(np.array([87.3879, 87.3785])) == 2
    assert S._distinct_digits(np.array([10.0, 20.0, 20.0])) == 1


def test_missing_metric_column_is_named():
    df = thesis_driveoffs().drop(columns=["heat_J"])
    with pytest.raises(InputError, match="heat_J"):
        S.join_scores(df, "published")
    df = thesis_driveoffs()
    df.loc[3, "em"] = "hybrid"
    with pytest.raises(InputError, match="'em'.*hybrid"):
        S.join_scores(df, "published")


def test_fuel_table_goes_on_the_with_em_rows():
    df = thesis_driveoffs()
    fuel = pd.DataFrame(
        {"app_pct": APPS, "effective_fuel_saving_g": [0.78, 0.4, 0.12, -0.05, -0.1]}
    )
    scores = S.join_scores(df, "published", fuel)
    assert list(scores.columns) == [*ISSUE_COLUMNS, "effective_fuel_saving_g"]
    w = scores.set_index(["app_pct", "em"])["effective_fuel_saving_g"]
    assert w.loc[(10.0, "with_em")] == 0.78 and w.loc[(20.0, "with_em")] == 0.4
    assert (w.xs("without_em", level="em") == 0.0).all()
    with pytest.raises(InputError, match="APP"):
        S.join_scores(df, "published", fuel.iloc[:3])


def test_with_fuel_without_the_fuel_experiment_fails_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "driveoff_sim.fuel", None)  # import fails
    out = tmp_path / "out"
    with pytest.raises(PsychodriveError, match="--with-fuel"):
        S.score_driveoffs("published", out, with_fuel=True, driveoffs=thesis_driveoffs())
    assert not out.exists()


@pytest.mark.parametrize(
    ("module", "message"),
    [
        ("no function", "has no fuel_improvement"),
        (lambda apps, vehicle, progress=None: pd.DataFrame({"app_pct": apps}), "did not return"),
    ],
)
def test_with_fuel_from_a_broken_fuel_module_is_named_for_both_callers(
    tmp_path, monkeypatch, module, message
):
    """A stand-in without the function or returning no saving column is refused before
    anything is written; the message names the CLI option and the API argument alike (it
    said only --with-fuel to a Python caller)."""
    import types

    stub = (
        types.SimpleNamespace()
        if isinstance(module, str)
        else types.SimpleNamespace(fuel_improvement=module)
    )
    monkeypatch.setitem(sys.modules, "driveoff_sim.fuel", stub)
    out = tmp_path / "out"
    with pytest.raises(PsychodriveError, match=message) as err:
        S.score_driveoffs("published", out, with_fuel=True, driveoffs=thesis_driveoffs())
    assert "--with-fuel" in str(err.value) and "with_fuel=False" in str(err.value)
    assert not out.exists()


def test_with_fuel_takes_the_saving_from_the_fuel_experiment(tmp_path, monkeypatch):
    """The adapter to driveoff_sim.fuel (stubbed here: its physics is tested in its own
    tests): the saving of each APP lands on its with-EM row, the call gets the APPs."""
    import types

    calls = []

    def fuel_improvement(apps, vehicle, progress=None):
        calls.append((list(apps), vehicle))
        table = pd.DataFrame(
            {"app_pct": apps, "effective_fuel_saving_g": [0.1 * a for a in apps], "other": 1}
        )
        return types.SimpleNamespace(table=table, details={})

    monkeypatch.setitem(
        sys.modules,
        "driveoff_sim.fuel",
        types.SimpleNamespace(fuel_improvement=fuel_improvement),
    )
    df = thesis_driveoffs()
    out = tmp_path / "out"
    scores = S.score_driveoffs("published", out, with_fuel=True, driveoffs=df)
    assert calls and calls[0][0] == list(APPS)
    csv = pd.read_csv(out / "scores.csv")
    assert list(csv.columns) == [*ISSUE_COLUMNS, "effective_fuel_saving_g"]
    w = csv.set_index(["app_pct", "em"])["effective_fuel_saving_g"]
    for a in APPS:
        assert w.loc[(a, "with_em")] == pytest.approx(0.1 * a)
        assert w.loc[(a, "without_em")] == 0.0
    assert list(scores.columns) == list(csv.columns)
    html = (out / "index.html").read_text(encoding="utf-8")
    assert 'data-col="effective_fuel_saving_g"' in html
    # the without-EM row is the saving's reference, not a saving of 0.000 g (visual review)
    eco = html.split('data-table="scores_ecological"', 1)[1].split("</table>", 1)[0]
    cells = re.findall(r'data-col="effective_fuel_saving_g" data-v="[^"]*">([^<]*)<', eco)
    assert cells[0::2] == ["ref."] * len(APPS)
    assert "ref." not in cells[1::2]
    # the page no longer tells a user who ran --with-fuel to run it
    assert "(driveoff-sim score --with-fuel)" not in html
    # an APP cell's data-v is the APP, a number, in every table (it was "10 %"; pages review)
    assert 'data-v="10 %"' not in html and f'data-v="{APPS[0]:g}"' in html


def _study3_like_model(tmp_path) -> object:
    """A model file with predictors the simulator computes besides jerk/acceleration."""
    preds = (
        Predictor("engine_speed_plateau", "rpm", "engine_speed_plateau_rpm", (1200.0, 1800.0)),
        Predictor("engine_speed_flare", "rpm", "engine_speed_flare_rpm", (0.0, 400.0)),
    )
    crits = (
        CriterionModel("sportiness", -1.0, (0.001, 0.002)),
        CriterionModel("comfort", 2.0, (-0.0005, -0.004)),
        CriterionModel("acceptability", 1.5, (-0.0002, -0.003)),
    )
    m = ModelSet("study3_like", "binary", preds, crits, study="study3_engine_speed")
    return save_model(m, tmp_path / "m3.json")


def test_a_model_without_region_a_gets_no_region_a_card_or_caption(tmp_path):
    """Scoring pages of the study-2/3 models (no jerkiness criterion) showed an "In region A:
    0" card and described region A (hatched) in the table note and figure caption, though
    the model has no region A (visual review)."""
    from psychodrive.models import load_model

    m = load_model(_study3_like_model(tmp_path))
    df = thesis_driveoffs()
    df["engine_speed_plateau_rpm"] = 1500.0
    df["engine_speed_flare_rpm"] = 100.0
    scores = S.join_scores(df, m)
    page = S.build_scores_report(scores, m, make_figures=False)
    html = page.html
    assert "In region A" not in html and "Region A = sporty" not in html
    assert "no region A" in html
    pub = S.build_scores_report(
        S.join_scores(thesis_driveoffs(), "published"), "published", make_figures=False
    )
    html = pub.html
    assert "In region A" in html and "Region A = sporty" in html


def test_models_with_other_predictors_are_scored_with_their_columns(tmp_path):
    path = _study3_like_model(tmp_path)
    df = thesis_driveoffs()
    df["engine_speed_plateau_rpm"] = np.linspace(1100, 1900, len(df))
    df["engine_speed_flare_rpm"] = np.linspace(0, 450, len(df))
    cols = S.score_columns(path)
    assert cols == [
        *ISSUE_COLUMNS[:5],
        "engine_speed_plateau_rpm",
        "engine_speed_flare_rpm",
        "p_sportiness",
        "p_comfort",
        "p_acceptability",
        *ISSUE_COLUMNS[8:],
    ]
    scores = S.join_scores(df, path)
    assert list(scores.columns) == cols
    m = load_model(path)
    for c in m.criteria:
        z = (
            c.intercept
            + c.slopes[0] * df["engine_speed_plateau_rpm"]
            + c.slopes[1] * df["engine_speed_flare_rpm"]
        )
        np.testing.assert_allclose(scores[f"p_{c.criterion}"], 1 / (1 + np.exp(-z)), rtol=1e-12)
    # outside 1200-1800 rpm or 0-400 rpm -> extrapolated
    out = (
        (df["engine_speed_plateau_rpm"] < 1200)
        | (df["engine_speed_plateau_rpm"] > 1800)
        | (df["engine_speed_flare_rpm"] > 400)
    )
    assert list(scores["extrapolated"]) == list(out)
    # no region A without jerkiness: regions are the high labels
    assert "A" not in set(scores["region"])


def test_a_predictor_the_simulator_does_not_compute_is_named(tmp_path):
    m = ModelSet(
        "steering",
        "binary",
        (Predictor("steering_angle", "deg", "steering_angle_deg", (0.0, 10.0)),),
        (CriterionModel("comfort", 1.0, (-0.1,)),),
    )
    path = save_model(m, tmp_path / "steer.json")
    with pytest.raises(InputError, match="steering_angle_deg"):
        S.join_scores(thesis_driveoffs(), path)
    out = tmp_path / "out"
    with pytest.raises(InputError, match="steering_angle_deg"):
        S.score_driveoffs(path, out, driveoffs=thesis_driveoffs())
    assert not out.exists()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 6.0, allow_nan=False),
            st.floats(0.0, 30.0, allow_nan=False),
            st.floats(0.0, 1e4, allow_nan=False),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_any_drive_off_table_scores_consistently(rows):
    df = pd.DataFrame(
        {
            "app_pct": [10.0 * (i + 1) for i in range(len(rows))],
            "em": ["with_em" if i % 2 else "without_em" for i in range(len(rows))],
            "max_acceleration_mps2": [r[0] for r in rows],
            "mean_jerk_mps3": [r[1] for r in rows],
            "response_time_ms": 300.0,
            "heat_J": [r[2] for r in rows],
            "max_clutch_temperature_C": 90.0,
            "fuel_g": 0.5,
            "electric_energy_J": 0.0,
            "overall_efficiency_pct": 10.0,
        }
    )
    s = S.join_scores(df, "published")
    ref = eq_3_1_to_3_3(df["mean_jerk_mps3"], df["max_acceleration_mps2"])
    for c, v in ref.items():
        np.testing.assert_allclose(s[f"p_{c}"], v, rtol=1e-9, atol=1e-300)
        assert ((s[f"p_{c}"] >= 0) & (s[f"p_{c}"] <= 1)).all()
    in_a = (ref["sportiness"] >= 0.5) & (ref["comfort"] >= 0.5) & (ref["jerkiness"] < 0.5)
    assert list(s["region"] == "A") == list(in_a)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True), st.text(max_size=4)), max_size=6))
def test_app_lists_are_accepted_or_refused_clearly(apps):
    try:
        out = S._check_apps(apps)
    except PsychodriveError as exc:
        assert str(exc).startswith(("APP ", "APPs"))  # the API names the quantity
        return
    assert all(1 <= a <= 100 for a in out) and len(set(out)) == len(out) >= 1


# ------------------------------------------------------------------ simulated drive-offs


@pytest.fixture(scope="module")
def simulated() -> pd.DataFrame:
    return S.score_driveoffs("published", None, apps=APPS, em="both")


def test_simulated_scores_are_the_join_of_the_sweep(simulated):
    from driveoff_sim.experiments import sweep

    assert list(simulated.columns) == ISSUE_COLUMNS
    table = sweep(APPS, (False, True))
    assert list(zip(simulated["app_pct"], simulated["em"], strict=True)) == list(
        zip(table["app_pct"], table["em"], strict=True)
    )
    direct = score_table(table, "published")
    for c in ISSUE_COLUMNS:
        assert list(simulated[c]) == list(direct[c]), c


def test_section_5_1_2_findings_hold_on_the_simulated_drive_offs(simulated):
    s = simulated.set_index(["app_pct", "em"])
    without = s.xs("without_em", level="em").sort_index()
    # "as the APP increases ... drive-offs become sportier and jerkier, resulting in reduced comfort"
    assert np.all(np.diff(without["p_sportiness"]) > 0), without["p_sportiness"]
    assert np.all(np.diff(without["p_jerkiness"]) > 0), without["p_jerkiness"]
    assert np.all(np.diff(without["p_comfort"]) < 0), without["p_comfort"]
    # the EM raises jerkiness and lowers comfort at 20 % and 50 % APP
    for app in (20.0, 50.0):
        assert s.loc[(app, "with_em"), "p_jerkiness"] > s.loc[(app, "without_em"), "p_jerkiness"], (
            app
        )
        assert s.loc[(app, "with_em"), "p_comfort"] < s.loc[(app, "without_em"), "p_comfort"], app
    # the EM lowers the clutch heat at every APP
    for app in APPS:
        assert s.loc[(app, "with_em"), "heat_J"] < s.loc[(app, "without_em"), "heat_J"], app
    # findings() reports the same verdicts
    assert all(f.holds for f in S.findings(simulated))


def test_vehicle_file_is_simulated(tmp_path, simulated):
    """--vehicle: the shipped file gives the default drive-offs; a heavier car more heat."""
    from importlib import resources

    shipped = resources.files("driveoff_sim") / "data" / "mini_clubman_p25.toml"
    same = S.score_driveoffs("published", None, apps=(30.0,), vehicle=str(shipped))
    ref = simulated[simulated["app_pct"] == 30.0].reset_index(drop=True)
    pd.testing.assert_frame_equal(same, ref)
    heavy = tmp_path / "heavy.toml"
    heavy.write_text("[vehicle]\nmass_kg = 2100.0\n", encoding="utf-8")
    h = S.score_driveoffs("published", None, apps=(30.0,), em="off", vehicle=heavy)
    assert h.loc[0, "heat_J"] > ref.loc[ref["em"] == "without_em", "heat_J"].iloc[0]
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass_kilograms = 2100.0\n", encoding="utf-8")
    with pytest.raises(InputError, match="mass_kilograms"):
        S.score_driveoffs("published", None, apps=(30.0,), vehicle=bad)


# ------------------------------------------------------------------ CLI


def _run(argv) -> int:
    from driveoff_sim.cli import main

    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--app", "10", "abc"], "'abc'"),
        (["--app", "120"], "--app"),
        (["--app", "20", "20"], "once"),
        (["20"], "unexpected argument"),
        (["--em", "sometimes"], "--em"),
        (["--model", "no_such_model.json"], "no_such_model.json"),
        (["--vehicle", "no_such_vehicle.toml"], "no_such_vehicle.toml"),
        (["--with-fuel", "--em", "on"], "--em both"),
    ],
)
def test_cli_errors_exit_2_and_write_nothing(tmp_path, capsys, argv, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    assert _run(["score", *argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
    assert not (tmp_path / "reports").exists()


def test_cli_default_out_is_not_the_pipelines_scoring_folder(tmp_path, monkeypatch):
    """Without --out the scores go to reports/driveoff-score/MODEL: reports/scoring/ is the
    pipeline's, and a standalone run there replaced the page reports/index.html links with
    one for other APPs or another vehicle (README audit finding)."""
    monkeypatch.chdir(tmp_path)
    assert _run(["score", "--app", "20", "--em", "off", "--quiet"]) == 0
    assert (tmp_path / "reports" / "driveoff-score" / "published" / "scores.csv").is_file()
    assert not (tmp_path / "reports" / "scoring").exists()


def test_cli_out_under_a_file_fails_before_simulating(tmp_path, capsys):
    """`score --out` under a file simulated for ~5 s, then failed on figures/ without naming
    --out (README walkthrough finding)."""
    (tmp_path / "afile").write_text("x")
    assert _run(["score", "--app", "20", "--out", str(tmp_path / "afile" / "o")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a file, not a folder" in err
    assert (tmp_path / "afile").read_text() == "x"


def test_cli_writes_scores_and_page_consistent_with_the_table(tmp_path, capsys, simulated):
    out = tmp_path / "scores"
    assert _run(["score", "--app", "20", "50", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Scored drive-offs (published model): subjective" in printed
    assert "P(sporty)" in printed and "ecological" in printed and "[m/s²]" in printed
    csv = pd.read_csv(out / "scores.csv")
    assert list(csv.columns) == ISSUE_COLUMNS
    assert list(zip(csv["app_pct"], csv["em"], strict=True)) == [
        (20.0, "without_em"),
        (20.0, "with_em"),
        (50.0, "without_em"),
        (50.0, "with_em"),
    ]
    # same drive-offs as in the full sweep (the simulation does not depend on the others)
    ref = simulated[simulated["app_pct"].isin([20.0, 50.0])].reset_index(drop=True)
    for c in ("p_sportiness", "p_jerkiness", "p_comfort", "heat_J", "fuel_g"):
        np.testing.assert_allclose(csv[c], ref[c], rtol=1e-9)
    html = (out / "index.html").read_text(encoding="utf-8")
    for sec in ("summary", "findings", "tradeoffs", "model", "files"):
        assert f'data-section="{sec}"' in html
    assert html.count('<figure class="fig"') == 2
    assert (out / "figures" / "driveoffs_on_regions.svg").is_file()
    assert (out / "figures" / "probability_vs_heat_fuel.png").is_file()
    assert "http://" not in html and "https://" not in html
    # the numbers in the summary table are the CSV's
    table = html.split('data-table="scores"', 1)[1].split("</table>", 1)[0]
    vals = re.findall(r'data-col="p_comfort" data-v="([^"]+)"', table)
    np.testing.assert_allclose([float(v) for v in vals], csv["p_comfort"], rtol=1e-9)
    # the ecological half is a table of its own (the one table overflowed a printed page)
    assert 'data-col="heat_J"' not in table
    table = html.split('data-table="scores_ecological"', 1)[1].split("</table>", 1)[0]
    assert 'data-col="p_comfort"' not in table
    heats = re.findall(r'data-col="heat_J" data-v="([^"]+)"', table)
    np.testing.assert_allclose([float(v) for v in heats], csv["heat_J"], rtol=1e-9)
    # Table 5.5's engine and motor efficiencies are on the page (not in scores.csv)
    from driveoff_sim.experiments import sweep

    drive = sweep((20.0, 50.0), (False, True))
    for col in ("ice_efficiency_pct", "em_efficiency_pct"):
        assert col not in csv.columns
        got = re.findall(rf'data-col="{col}" data-v="([^"]*)"', table)
        assert len(got) == 4
        want = drive[col].to_numpy(dtype=float)
        np.testing.assert_allclose(
            [float(v) if v not in ("", "nan") else np.nan for v in got], want, rtol=1e-9
        )


def test_a_model_fitted_on_synthetic_ratings_labels_the_scoring_report(tmp_path):
    """The scoring pages of the pipeline scored with models fitted on the bundled (synthetic)
    studies and never said "synthetic" (psychodrive README walkthrough finding)."""
    import json

    from _paths import STUDIES
    from psychodrive.objectivation import fit_study
    from psychodrive.study import load_study

    study = load_study(STUDIES / "study1_acc_jerk")
    assert study.synthetic
    m = fit_study(study).model
    assert m.synthetic_data and "SYNTHETIC" in m.provenance
    path = save_model(m, tmp_path / "objectivation.json")
    assert json.loads(path.read_text())["synthetic_data"] is True
    back = load_model(path)
    assert back.synthetic_data
    table = S.simulate_driveoffs((20.0,), (False, True))
    page = S.build_scores_report(S.join_scores(table, back), back, make_figures=False)
    assert "Synthetic data" in page.html and "SYNTHETIC ratings" in page.html
    pub = load_model("published")
    assert not pub.synthetic_data
    page = S.build_scores_report(S.join_scores(table, pub), pub, make_figures=False)
    assert "Synthetic data" not in page.html


def test_score_writes_all_or_nothing_and_drops_its_own_stale_figures(tmp_path, monkeypatch):
    """score_driveoffs wrote its figures, scores.csv and index.html one by one: a failure
    after the figures left a page of the earlier run beside new figures, and figures the
    new run does not draw stayed behind. Now the files move in together, index.html last,
    and only the command's own stale figures are removed."""
    import psychodrive._io as io

    out = tmp_path / "s"
    table = thesis_driveoffs()
    S.score_driveoffs("published", out, driveoffs=table)
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == sorted(f"{n}.{e}" for n in S.SCORE_FIGURES for e in ("png", "svg"))
    (out / "figures" / "my_notes.png").write_bytes(b"mine")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def broken(path, text):  # the page fails to write: nothing of the new run lands
        raise OSError("disk full")

    monkeypatch.setattr(io, "atomic_write_text", broken)
    changed = table.copy()
    changed["heat_J"] *= 2.0
    with pytest.raises(OSError):
        S.score_driveoffs("published", out, driveoffs=changed)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert [p.name for p in out.iterdir() if p.name.startswith(".stage")] == []
    monkeypatch.undo()

    S.score_driveoffs("published", out, driveoffs=changed, figures=False)
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["my_notes.png"]
    csv = pd.read_csv(out / "scores.csv")
    np.testing.assert_allclose(csv["heat_J"], changed["heat_J"], rtol=1e-12)
    assert "figures/driveoffs_on_regions" not in (out / "index.html").read_text("utf-8")


def test_findings_of_a_model_without_jerkiness_say_why_and_that_they_are_the_thesis_s(tmp_path):
    """A study-3 model's page marked "The EM raises jerkiness at 20 % and 50 % APP" as "not
    checkable here (needs 20 % and 50 % APP in both modes)" although both were simulated
    (the model has no jerkiness), and showed "does not hold" verdicts on the thesis's
    study-1 statements without saying so; the published model's page read as fitted on the
    bundled study (browser audit findings)."""
    path = _study3_like_model(tmp_path)
    df = thesis_driveoffs()
    df["engine_speed_plateau_rpm"] = np.linspace(1300, 1700, len(df))
    df["engine_speed_flare_rpm"] = np.linspace(0, 300, len(df))
    m = load_model(path)
    scores = S.join_scores(df, m)
    got = {f.key: f for f in S.findings(scores)}
    assert got["em_raises_jerkiness"].holds is None
    assert got["em_raises_jerkiness"].detail == (
        "not checkable here: the model has no jerkiness criterion"
    )
    assert got["jerkiness_rises_with_app"].detail.endswith("no jerkiness criterion")
    assert got["em_lowers_comfort"].holds is not None  # comfort is there: checked
    html = S.build_scores_report(scores, m, make_figures=False).html
    assert "((" not in html
    assert "not whether the thesis holds" in html
    pub = load_model("published")
    page = S.build_scores_report(S.join_scores(df, pub), pub, make_figures=False).html
    assert "not whether the thesis holds" not in page
    assert "fitted on study study1_acc_jerk" not in page
    assert "thesis Eqs 3.1–3.3, fitted on the original ratings of study 1" in page


def test_the_region_map_labels_coinciding_drive_offs_once_and_draws_edge_points_whole(tmp_path):
    """Study 3's scoring map piled ten APP labels into unreadable text ("4B0%%"), half-
    clipped the drive-offs at zero flare, and listed a P(sportiness) = 50 % line that no
    boundary in the box drew (browser audit findings)."""
    path = _study3_like_model(tmp_path)
    df = thesis_driveoffs()
    df["engine_speed_plateau_rpm"] = 900.0  # every drive-off at one point, on the axis
    df["engine_speed_flare_rpm"] = 0.0
    m = load_model(path)
    scores = S.join_scores(df, m)
    fig = S.tradeoff_map(m, scores)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.texts if t.get_text().endswith("%")]
    apps = "/".join(f"{a:g}" for a in sorted(set(df["app_pct"])))
    assert sorted(labels) == [f"{apps} %", f"{apps} %"]  # one per mode
    assert all(not c.get_clip_on() for c in ax.collections if c.get_offsets().shape[0] == 5)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_region_map_legend_names_only_boundaries_it_draws():
    """The legend listed "P(sportiness) = 50 %" where no such boundary lay in the box."""
    import matplotlib.pyplot as plt

    from psychodrive.figures import region_map

    x = np.linspace(0.0, 1.0, 21)
    y = np.linspace(0.0, 1.0, 11)
    X, Y = np.meshgrid(x, y)
    probs = {"sportiness": 0.2 + 0.1 * X, "comfort": X, "jerkiness": 0.7 + 0.0 * X}
    fig = region_map(x, y, probs, None, x_label="x", y_label="y")
    texts = [
        t.get_text()
        for lg in [*fig.legends, fig.axes[0].get_legend()]
        if lg
        for t in lg.get_texts()
    ]
    assert "P(comfort) = 50 %" in texts
    assert "P(sportiness) < 50 % everywhere here" in texts
    assert "P(jerkiness) ≥ 50 % everywhere here" in texts
    assert not any(t in texts for t in ("P(sportiness) = 50 %", "P(jerkiness) = 50 %"))
    plt.close(fig)


def _label_boxes(fig):
    """Display-space boxes of the APP labels of every axes, with the axes' box."""
    from matplotlib.text import Text

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        texts = [
            t
            for t in ax.texts
            if t.get_text().strip()
            and "%" in t.get_text()
            or (t.get_text().replace("/", "").isdigit())
        ]
        # the text's own box (an annotation's extent includes its leader line)
        boxes = [Text.get_window_extent(t, r) for t in texts]
        out.append((ax.get_window_extent(r), boxes, texts))
    return out


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 - 0.5 and b.x0 < a.x1 - 0.5 and a.y0 < b.y1 - 0.5 and b.y0 < a.y1 - 0.5


def test_apps_labels_neither_overlap_nor_leave_the_axes(tmp_path):
    """Visual review: in the P-vs-heat/fuel figure the 40 and 50 labels stacked into "4050",
    and on the study-3 model's map drive-offs without flare (on the lower edge) were
    labelled on the tick labels, below the axes."""
    import matplotlib.pyplot as plt

    df = thesis_driveoffs()
    m3 = load_model(_study3_like_model(tmp_path))
    d3 = df.copy()
    d3["engine_speed_plateau_rpm"] = [900.0, 905.0, 910.0, 1100.0] * 2 + [915.0, 920.0]
    d3["engine_speed_flare_rpm"] = 0.0
    d3["engine_speed_flare_rpm"] = d3["engine_speed_flare_rpm"].where(d3.index % 3 > 0, 20.0)
    pub = S.join_scores(df, "published")
    figs = [
        S.probability_tradeoffs("published", pub),
        S.tradeoff_map("published", pub),
        S.tradeoff_map(m3, S.join_scores(d3, m3)),
    ]
    for fig in figs:
        labelled = _label_boxes(fig)
        assert sum(len(b) for _, b, _ in labelled) >= 3
        for axbox, boxes, texts in labelled:
            for b, t in zip(boxes, texts, strict=True):
                assert axbox.y0 - 1 <= b.y0 and b.y1 <= axbox.y1 + 1, t.get_text()
                assert axbox.x0 - 1 <= b.x0 and b.x1 <= axbox.x1 + 1, t.get_text()
            for i in range(len(boxes)):
                for k in range(i + 1, len(boxes)):
                    assert not _overlaps(boxes[i], boxes[k]), (
                        texts[i].get_text(),
                        texts[k].get_text(),
                    )
        plt.close(fig)


def test_cli_score_warns_about_a_drive_off_that_never_locks_up(tmp_path, capsys):
    """On a 12 % grade at 20 % APP without EM the car rolls back and never locks up; the
    score rated the run 99.9 % comfortable without comment."""
    from driveoff_sim.cli import main

    f = tmp_path / "hill.toml"
    f.write_text("[vehicle]\nroad_grade_pct = 12.0\n")
    main(["score", "--app", "20", "30", "--em", "off", "--vehicle", str(f), "--quiet",
          "--out", str(tmp_path / "o")])  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: APP 20 % without EM: no lock-up within the simulated time" in err
    assert "APP 30 %" not in err


def test_a_label_moved_off_its_marker_has_a_leader_to_it(tmp_path):
    """Browser review: on the study-3 map the drive-offs cluster at no flare and their labels
    stack one above the other, far from the markers, with nothing to tell whose is whose.
    A label moved off its first line gets a leader ending at its marker; one in place has
    none."""
    import matplotlib.pyplot as plt

    df = thesis_driveoffs()
    m3 = load_model(_study3_like_model(tmp_path))
    d3 = df.copy()
    d3["engine_speed_plateau_rpm"] = [900.0, 905.0, 910.0, 1100.0] * 2 + [915.0, 920.0]
    d3["engine_speed_flare_rpm"] = 0.0
    fig = S.tradeoff_map(m3, S.join_scores(d3, m3))
    ax = fig.axes[0]
    labels = [t for t in ax.texts if t.get_text().endswith(" %")]
    led = [t for t in labels if t.arrow_patch is not None]
    free = [t for t in labels if t.arrow_patch is None]
    assert led and free
    for t in led:
        assert t.xy[1] == 0.0  # anchored at the marker (no flare)
        assert abs(t.xyann[1]) > 11.0  # moved beyond the first line of either side
    plt.close(fig)


def test_scoring_figures_say_the_maps_are_reconstructed(figure_texts):
    """The scoring page's figures plot simulated drive-offs but, unlike the simulator's own
    figures, carried no 'reconstructed simulator maps' stamp (README review)."""
    from driveoff_sim.params import MAPS_LABEL

    seen = figure_texts
    S.build_scores_report(S.join_scores(thesis_driveoffs(), "published"), "published")
    assert seen and all(MAPS_LABEL in texts for texts in seen)
