"""Scoring drive-off tables with the published model (thesis Table 5.1 → Table 5.2)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _clirun import run_cli
from _paths import PUBLISHED
from psychodrive.errors import InputError
from psychodrive.models import load_model, save_model
from psychodrive.scoring import score_file, score_table

EQ = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]
CRITERIA = ("sportiness", "jerkiness", "comfort")


def table_5_1() -> pd.DataFrame:
    t = PUBLISHED["table_5_1_drive_offs"]
    rows = []
    for app in ("10", "20", "30", "40", "50"):
        for key, em in (("without_em", False), ("with_em", True)):
            rows.append(
                {"app_pct": int(app), "em": em, **dict(zip(t["columns"], t[app][key], strict=True))}
            )
    return pd.DataFrame(rows)


def eq_3_1_to_3_3(jerk, acc):
    """Independent evaluation of the printed equations (percent)."""
    out = {}
    for c in CRITERIA:
        z = EQ[c]["intercept"] + EQ[c]["jerk"] * np.asarray(jerk) + EQ[c]["acc"] * np.asarray(acc)
        out[c] = 100.0 / (1.0 + np.exp(-z))
    return out


# Thesis Table 5.2 ("Subjective evaluation of drive-offs at different APPs with and
# without EM", Section 5.1.2). The table itself is not in the text transcription of
# the thesis; the values below are those quoted in issue 4 for 50 % APP with EM.
TABLE_5_2_50_WITH_EM = {"sportiness": 66.7, "jerkiness": 54.9, "comfort": 18.1}


def test_table_5_2_50pct_app_with_em_to_0_1_pp():
    scored = score_table(table_5_1(), "published")
    row = scored[(scored["app_pct"] == 50) & scored["em"]].iloc[0]
    for c, pct in TABLE_5_2_50_WITH_EM.items():
        assert round(100 * row[f"p_{c}"], 1) == pytest.approx(pct, abs=1e-9)


def test_all_table_5_1_drive_offs_match_the_printed_equations():
    df = table_5_1()
    scored = score_table(df, "published")
    ref = eq_3_1_to_3_3(df["mean_jerk_mps3"], df["max_acceleration_mps2"])
    for c in CRITERIA:
        np.testing.assert_allclose(100 * scored[f"p_{c}"], ref[c], atol=0.05)
    # input columns pass through unchanged and in order
    assert list(scored.columns[: len(df.columns)]) == list(df.columns)
    pd.testing.assert_frame_equal(scored[df.columns], df)


def test_section_5_1_2_findings():
    s = score_table(table_5_1(), "published").set_index(["app_pct", "em"])
    without = s.xs(False, level="em")
    # "as the APP increases ... drive-offs become sportier and jerkier, resulting in reduced comfort"
    assert without["p_sportiness"].is_monotonic_increasing
    assert without["p_jerkiness"].is_monotonic_increasing
    assert without["p_comfort"].is_monotonic_decreasing
    # "with EM support at 20 % APP, a high mean jerk leads to a significant jerky perception"
    assert s.loc[(20, True), "p_jerkiness"] > 0.9 > 0.1 > s.loc[(20, False), "p_jerkiness"]
    # at 50 % APP the EM raises sportiness and jerkiness and lowers comfort
    for app in (20, 50):
        assert s.loc[(app, True), "p_jerkiness"] > s.loc[(app, False), "p_jerkiness"]
        assert s.loc[(app, True), "p_comfort"] < s.loc[(app, False), "p_comfort"]
    assert s.loc[(50, True), "p_sportiness"] > s.loc[(50, False), "p_sportiness"]


def test_extrapolation_flag_follows_the_fitted_range():
    scored = score_table(table_5_1(), "published")
    inside = scored["mean_jerk_mps3"].between(5, 9) & scored["max_acceleration_mps2"].between(
        2.5, 3.5
    )
    assert (scored["extrapolated"] == ~inside).all()
    # only 50 % APP with EM lies inside study 1's design
    assert scored.loc[~scored["extrapolated"], ["app_pct", "em"]].values.tolist() == [[50, True]]


def test_factor_names_are_accepted_and_regions_reported():
    df = pd.DataFrame(
        {
            "mean_jerk": [5.0, 5.0, 9.0, 3.0],
            "max_acceleration": [3.5, 2.5, 3.5, 1.0],
            "id": list("abcd"),
        }
    )
    scored = score_table(df, "published")
    assert scored["region"].tolist() == ["A", "comfortable", "sporty+jerky", "comfortable"]
    assert scored["id"].tolist() == list("abcd")
    both = df.assign(mean_jerk_mps3=df["mean_jerk"])
    pd.testing.assert_frame_equal(score_table(both)[scored.columns], scored)


def test_bad_metric_tables_give_clear_errors():
    with pytest.raises(InputError, match=r"no column 'mean_jerk_mps3' \(or 'mean_jerk'\)"):
        score_table(pd.DataFrame({"max_acceleration_mps2": [3.0]}))
    with pytest.raises(
        InputError, match=r"row 3 \(header = row 1\), column 'mean_jerk_mps3'.*'fast'"
    ):
        score_table(
            pd.DataFrame({"max_acceleration_mps2": [3.0, 3.0], "mean_jerk_mps3": ["5", "fast"]})
        )
    with pytest.raises(InputError, match="row 1.*finite"):
        score_table(pd.DataFrame({"max_acceleration_mps2": [np.inf], "mean_jerk_mps3": [5.0]}))
    # the first data row is row 2 with the header as row 1, as in the other messages
    # (it said "row 1"; review: a disagreement on file line 4 was "row 3")
    with pytest.raises(InputError, match=r"disagree in row 2 \(header = row 1\)"):
        score_table(
            pd.DataFrame(
                {"max_acceleration_mps2": [3.0], "max_acceleration": [2.0], "mean_jerk": [5.0]}
            )
        )


def test_a_predictor_beyond_any_drive_off_is_refused_not_overflowed(tmp_path, capsys):
    """Review: 1e308 printed numpy's 'overflow encountered in matmul' RuntimeWarning (and
    slopes of both signs give inf - inf = NaN)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning on the way to the error
        with pytest.raises(InputError, match=r"row 3 \(header = row 1\), column "
                           r"'max_acceleration_mps2': 1e\+308 \[m/s\^2\] is beyond"):  # fmt: skip
            score_table(pd.DataFrame({"max_acceleration_mps2": [3.0, 1e308],
                                      "mean_jerk_mps3": [5.0, 5.0]}))  # fmt: skip
    ok = score_table(pd.DataFrame({"max_acceleration_mps2": [1e5], "mean_jerk_mps3": [5.0]}))
    assert ok["extrapolated"].iloc[0] and 0.0 <= ok["p_sportiness"].iloc[0] <= 1.0


def test_a_predictor_disagreement_names_the_file_line(tmp_path):
    from psychodrive.scoring import score_file

    f = tmp_path / "m.csv"
    f.write_text(
        "name,max_acceleration_mps2,mean_jerk_mps3,max_acceleration\n"
        "a,3.0,7.0,3.0\n\nb,3.0,7.0,3.0\nc,3.0,7.0,9.0\n"
    )
    with pytest.raises(InputError, match=r"disagree in row 5 \(header = row 1\)"):
        score_file(f)


def test_score_file_and_cli(tmp_path, capsys):
    src = tmp_path / "metrics.csv"
    table_5_1().to_csv(src, index=False)
    out = tmp_path / "out" / "scores.csv"
    assert run_cli(["score", str(src), "--out", str(out)]) == 0
    got = pd.read_csv(out)
    ref = score_table(table_5_1())
    np.testing.assert_allclose(got["p_comfort"], ref["p_comfort"], rtol=1e-9)
    assert got["region"].tolist() == ref["region"].tolist()
    capsys.readouterr()
    assert run_cli(["score", str(src)]) == 0  # CSV on stdout
    assert (
        capsys.readouterr()
        .out.splitlines()[0]
        .endswith("p_sportiness,p_jerkiness,p_comfort,region,extrapolated")
    )
    # a fitted model file is accepted the same way
    mfile = save_model(load_model("published"), tmp_path / "copy.json")
    assert (
        run_cli(["score", str(src), "--model", str(mfile), "--out", str(tmp_path / "o2.csv")]) == 0
    )
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "o2.csv"), got)
    # re-scoring a scored table replaces its score columns, and says so (they were
    # replaced silently: bad-input audit)
    capsys.readouterr()
    assert run_cli(["score", str(out), "--out", str(tmp_path / "o3.csv")]) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "already has column(s) p_sportiness, p_jerkiness, p_comfort, region, extrapolated" in err
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "o3.csv"), got)


def test_cli_score_errors_exit_2_and_write_nothing(tmp_path, capsys):
    src = tmp_path / "m.csv"
    src.write_text("app_pct,max_acceleration_mps2\n10,1.0\n")
    out = tmp_path / "never.csv"
    assert run_cli(["score", str(src), "--out", str(out)]) == 2
    assert "mean_jerk_mps3" in capsys.readouterr().err
    assert not out.exists()
    assert run_cli(["score", str(src), "--model", str(tmp_path / "nomodel.json")]) == 2
    empty = tmp_path / "e.csv"
    empty.write_text("")
    with pytest.raises(InputError, match="empty metrics file"):
        score_file(empty)
    semi = tmp_path / "semi.csv"  # a German-locale spreadsheet export: read, not refused
    semi.write_text("max_acceleration_mps2;mean_jerk_mps3\n3,2;5\n")
    plain = tmp_path / "plain.csv"
    plain.write_text("max_acceleration_mps2,mean_jerk_mps3\n3.2,5\n")
    pd.testing.assert_frame_equal(score_file(semi), score_file(plain))


@settings(max_examples=60, deadline=None)
@given(
    jerk=st.lists(st.floats(-50, 200, allow_nan=False), min_size=1, max_size=20),
    acc=st.floats(-5, 20, allow_nan=False),
)
def test_probabilities_and_regions_are_consistent(jerk, acc):
    df = pd.DataFrame({"mean_jerk_mps3": jerk, "max_acceleration_mps2": acc})
    s = score_table(df)
    p = s[["p_sportiness", "p_jerkiness", "p_comfort"]].to_numpy()
    assert np.all((p >= 0) & (p <= 1))
    in_a = (s["p_sportiness"] >= 0.5) & (s["p_comfort"] >= 0.5) & (s["p_jerkiness"] < 0.5)
    assert ((s["region"] == "A") == in_a).all()
    none = (p < 0.5).all(axis=1)
    assert ((s["region"] == "none") == none).all()


CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet="0123456789.-eE ,;\"'abc", max_size=6),
    st.just(""),
)


@settings(max_examples=80, deadline=None)
@given(
    header=st.lists(
        st.sampled_from(
            [
                "mean_jerk_mps3",
                "max_acceleration_mps2",
                "mean_jerk",
                "max_acceleration",
                "app_pct",
                "x",
            ]
        ),
        min_size=1,
        max_size=4,
        unique=True,
    ),
    rows=st.lists(st.lists(CELL, min_size=4, max_size=4), min_size=0, max_size=4),
)
def test_any_metrics_csv_scores_or_fails_cleanly(tmp_path_factory, header, rows):
    path = tmp_path_factory.mktemp("fuzz") / "m.csv"
    lines = [",".join(header)] + [",".join(r[: len(header)]) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    out = path.with_name("o.csv")
    try:
        scored = score_file(path, "published", out)
    except InputError as exc:
        assert str(path) in str(exc) or "metrics" in str(exc)
        assert not out.exists()
    else:
        assert out.exists() and len(scored) == len(pd.read_csv(out))
        assert scored[["p_sportiness", "p_jerkiness", "p_comfort"]].stack().between(0, 1).all()


def test_an_empty_metrics_cell_is_named_as_such(tmp_path):
    """The message read "got np.float64(nan)" for an empty cell (bad-input audit)."""
    f = tmp_path / "m.csv"
    f.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,\n")
    with pytest.raises(
        InputError,
        match=r"column 'mean_jerk_mps3': expected a finite number \[m/s\^3\], got an empty cell$",
    ):
        score_file(f)
    # a literal nan / NA is quoted as written (it read "got an empty cell"); other columns'
    # empty cells pass through as empty
    f.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,NA\n")
    with pytest.raises(InputError, match=r"\[m/s\^3\], got 'NA'$"):
        score_file(f)
    f.write_text("max_acceleration_mps2,mean_jerk_mps3,note\n3,7,\n")
    out = tmp_path / "s.csv"
    score_file(f, "published", out)
    assert out.read_text().splitlines()[1].startswith("3,7,,0.41")
