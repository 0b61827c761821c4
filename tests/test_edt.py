"""EDT extraction: the thesis's Table 3.20 from its pairwise tables, and the general rule."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _clirun import run_cli
from _paths import PUBLISHED
from psychodrive.edt import (
    EDT_COLUMNS,
    edt_from_csv,
    edt_table,
    format_bound_text,
    parse_p,
    same_bound,
)
from psychodrive.errors import InputError

# factor of Table 3.20 -> (study key, pairwise table key)
SOURCES = {
    "max_acceleration": ("study1", "table_3_5_pairwise_bonferroni_p"),
    "mean_jerk": ("study1", "table_3_6_pairwise_bonferroni_p"),
    "response_time": ("study2", "table_3_14_pairwise_bonferroni_p"),
    "engine_speed_flare": ("study3", "table_3_19_pairwise_bonferroni_p"),
}

# The two intended readings of the issue where the rule states more than the thesis:
# the thesis gives one bound, the same pairwise table implies the other.
ADDED_BOUND = {
    ("max_acceleration", "sportiness", "above 3 m/s2"): ("upper", 1.0),  # 2.5 vs 3.5 significant
    ("mean_jerk", "sportiness", "below 7 m/s3"): ("upper", 4.0),  # 5 vs 9 significant
    ("mean_jerk", "jerkiness", "below 7 m/s3"): ("upper", 4.0),
    ("mean_jerk", "comfort", "below 7 m/s3"): ("upper", 4.0),
}


def published_pairwise() -> pd.DataFrame:
    rows = []
    for factor, (study, key) in SOURCES.items():
        for crit, entries in PUBLISHED[study][key].items():
            for la, lb, p in entries:
                rows.append(
                    {"criterion": crit, "factor": factor, "level_a": la, "level_b": lb, "p_bonf": p}
                )
    return pd.DataFrame(rows)


def parse_published(text: str) -> tuple[float, float, bool]:
    """Published EDT phrase -> (lower, upper, no_significance).

    '< 300 ms' (every step significant) is read as 'EDT <= 300': the issue's first
    intended reading (the smallest tested step is already significant).
    """
    t = text.lower()
    if "no significance" in t:
        return math.nan, math.nan, True
    lower = upper = math.nan
    m = re.search(r">\s*([\d.]+)", t)
    if m:
        lower = float(m.group(1))
    m = re.search(r"<=?\s*([\d.]+)", t)
    if m:
        upper = float(m.group(1))
    return lower, upper, False


def _table_320_entries():
    for factor, crits in PUBLISHED["table_3_20_edt_ranges"].items():
        for crit, spec in crits.items():
            if isinstance(spec, dict):
                for region, text in spec.items():
                    yield factor, crit, region, text
            else:
                yield factor, crit, "between all levels", spec


def _select_rows(edt: pd.DataFrame, factor: str, crit: str, region: str) -> pd.DataFrame:
    sub = edt[(edt["factor"] == factor) & (edt["criterion"] == crit)]
    if region == "between all levels":
        return sub
    x = float(re.search(r"([\d.]+)", region).group(1))
    if region.startswith("below"):
        return sub[sub["region_high"] <= x + 1e-9]
    if region.startswith("above"):
        return sub[sub["region_low"] >= x - 1e-9]
    raise AssertionError(f"unknown region phrase {region!r}")


def test_published_pairwise_has_all_tables():
    pw = published_pairwise()
    assert len(pw) == 36  # 4 factors x 3 criteria x 3 pairs
    assert set(pw["factor"]) == set(SOURCES)


@pytest.mark.parametrize(
    "factor,crit,region,text", list(_table_320_entries()), ids=lambda v: str(v)[:18]
)
def test_table_3_20_reproduced(factor, crit, region, text):
    edt = edt_table(published_pairwise(), alpha=PUBLISHED["alpha"])
    rows = _select_rows(edt, factor, crit, region)
    assert len(rows) == 1, f"{factor}/{crit}/{region}: expected one merged row, got\n{rows}"
    row = rows.iloc[0]
    levels = sorted(
        {lv for e in PUBLISHED[SOURCES[factor][0]][SOURCES[factor][1]][crit] for lv in e[:2]}
    )
    if region == "between all levels":
        assert (row["region_low"], row["region_high"]) == (levels[0], levels[-1])
    lower, upper, no_sig = parse_published(text)
    added = ADDED_BOUND.get((factor, crit, region))
    if added is not None:
        which, value = added
        assert math.isnan(upper if which == "upper" else lower)  # the thesis states only one
        if which == "upper":
            upper = value
        else:
            lower = value
    if no_sig:
        assert row["text"] == "no significant difference"
        assert math.isnan(row["edt_upper"])
        return
    for got, want in ((row["edt_lower"], lower), (row["edt_upper"], upper)):
        if math.isnan(want):
            assert math.isnan(got)
        else:
            assert got == pytest.approx(want, rel=1e-12)
    assert row["text"] == format_bound_text(lower, upper)


def test_table_3_20_full_table_shape():
    edt = edt_table(published_pairwise())
    assert list(edt.columns) == EDT_COLUMNS
    # one row per published entry: sportiness/acc 2, mean jerk 3 x 2, everything else 1
    assert len(edt) == len(list(_table_320_entries())) == 16
    row = edt[(edt["factor"] == "max_acceleration") & (edt["criterion"] == "sportiness")]
    assert row["text"].tolist() == ["<= 0.5", "> 0.5 and <= 1"]
    row = edt[(edt["factor"] == "response_time") & (edt["criterion"] == "comfort")].iloc[0]
    assert (row["region_low"], row["region_high"], row["text"]) == (250, 850, "> 300 and <= 600")


def test_parse_p():
    assert parse_p("<0.001") == 0.0005
    assert parse_p("< 0.001") == 0.0005
    assert parse_p("<0.01") == 0.005
    assert parse_p("0.216") == 0.216
    assert parse_p(1) == 1.0
    with pytest.raises(ValueError):
        parse_p("1.5")
    with pytest.raises(ValueError):
        parse_p("n.s.")


def _pw(levels, sig_pairs, factor="f", crit="c"):
    rows = []
    for i in range(len(levels)):
        for j in range(i + 1, len(levels)):
            rows.append(
                {
                    "criterion": crit,
                    "factor": factor,
                    "level_a": levels[i],
                    "level_b": levels[j],
                    "p_bonf": 0.001 if (i, j) in sig_pairs else 0.5,
                }
            )
    return pd.DataFrame(rows)


def test_four_levels_unequal_spacing():
    # levels 0, 1, 3, 7; significant: (0,2) span 3, (1,3) span 6, (0,3) span 7
    edt = edt_table(_pw([0.0, 1.0, 3.0, 7.0], {(0, 2), (1, 3), (0, 3)}))
    # region 0-1: ns covering (0,1) span 1; sig covering (0,2)=3, (0,3)=7 -> > 1 and <= 3
    # region 1-3: ns (1,2)=2; sig (0,2)=3,(1,3)=6,(0,3)=7 -> > 2 and <= 3
    # region 3-7: ns (2,3)=4; sig (1,3)=6,(0,3)=7 -> > 4 and <= 6
    assert edt["text"].tolist() == ["> 1 and <= 3", "> 2 and <= 3", "> 4 and <= 6"]
    assert edt["region_low"].tolist() == [0, 1, 3]


def test_alpha_boundary_is_not_significant():
    pw = _pw([1.0, 2.0], set())
    pw["p_bonf"] = 0.05
    assert edt_table(pw, alpha=0.05)["text"].tolist() == ["no significant difference"]
    assert edt_table(pw, alpha=0.051)["text"].tolist() == ["<= 1"]


def test_inconsistent_pattern_is_flagged():
    # narrow pair significant, wider covering pair not
    edt = edt_table(_pw([0.0, 1.0, 2.0], {(0, 1)}))
    assert edt["text"].iloc[0].startswith("> 2 and <= 1 (inconsistent")


def test_missing_pair_and_partial_regions():
    pw = _pw([0.0, 1.0, 2.0], {(1, 2)})
    pw = pw[~((pw["level_a"] == 0.0) & (pw["level_b"] == 2.0))]  # span-2 pair not tested
    edt = edt_table(pw)
    assert edt["text"].tolist() == ["> 1", "<= 1"]


@settings(max_examples=60, deadline=None)
@given(
    k=st.integers(2, 6),
    gaps=st.lists(st.floats(0.1, 10, allow_nan=False), min_size=5, max_size=5),
    sig=st.lists(st.booleans(), min_size=15, max_size=15),
    seed=st.integers(0, 2**32 - 1),
)
def test_rule_properties(k, gaps, sig, seed):
    levels = np.concatenate([[0.0], np.cumsum(np.round(gaps[: k - 1], 3))])
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    sig_pairs = {p for p, s in zip(pairs, sig, strict=False) if s}
    pw = _pw(list(levels), sig_pairs)
    edt = edt_table(pw)
    # row order of the input does not matter
    shuffled = pw.sample(frac=1.0, random_state=seed % 1000).reset_index(drop=True)
    pd.testing.assert_frame_equal(edt, edt_table(shuffled))
    # merged regions tile the level range without gaps
    assert edt["region_low"].iloc[0] == levels[0] and edt["region_high"].iloc[-1] == levels[-1]
    assert (edt["region_low"].to_numpy()[1:] == edt["region_high"].to_numpy()[:-1]).all()
    # bounds are spans of tested pairs
    spans = {round(levels[j] - levels[i], 9) for i, j in pairs}
    for v in pd.concat([edt["edt_lower"], edt["edt_upper"]]).dropna():
        assert round(v, 9) in spans
    if not sig_pairs:
        assert len(edt) == 1 and edt["text"].iloc[0] == "no significant difference"
        assert edt["edt_lower"].iloc[0] == pytest.approx(levels[-1] - levels[0])
    if len(sig_pairs) == len(pairs):  # every step significant: EDT <= each adjacent step
        steps = np.diff(levels)
        got = [
            edt[(edt["region_low"] <= levels[i]) & (edt["region_high"] >= levels[i + 1])][
                "edt_upper"
            ].iloc[0]
            for i in range(k - 1)
        ]
        np.testing.assert_allclose(got, steps, rtol=1e-9)


def test_bad_input_errors(tmp_path):
    with pytest.raises(InputError, match="missing column"):
        edt_table(pd.DataFrame({"criterion": ["c"], "factor": ["f"]}))
    pw = _pw([1.0, 2.0], set())
    pw["p_bonf"] = pw["p_bonf"].astype(object)
    pw.loc[0, "p_bonf"] = "n.s."
    with pytest.raises(InputError, match=r"row 2 \(header = row 1\): column 'p_bonf'"):
        edt_table(pw)
    bad = tmp_path / "pw.csv"
    bad.write_text("criterion,factor,level_a,level_b,p_bonf\nc,f,low,2,0.1\n")
    with pytest.raises(
        InputError, match=r"pw\.csv: pairwise table row 2 \(header = row 1\): column 'level_a'"
    ):
        edt_from_csv(bad)
    # a non-finite level made bounds "> inf and <= 1" with exit 0 (fuzz review)
    for level in ("inf", "1e400", "-inf"):
        bad.write_text(f"criterion,factor,level_a,level_b,p_bonf\nc,f,1,{level},0.1\n")
        with pytest.raises(InputError, match=r"column 'level_b' = .* \(a finite number\)"):
            edt_from_csv(bad)
    with pytest.raises(InputError, match="no such file"):
        edt_from_csv(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="is a directory"):
        edt_from_csv(tmp_path)
    header_only = tmp_path / "empty.csv"
    header_only.write_text("criterion,factor,level_a,level_b,p_bonf\n")
    with pytest.raises(InputError, match=r"empty\.csv: no pairwise comparisons"):
        edt_from_csv(header_only)


def test_cli_edt_prints_csv(tmp_path, capsys):
    path = tmp_path / "pairwise.csv"
    published_pairwise().to_csv(path, index=False)
    assert run_cli(["edt", str(path), "--alpha", "0.05"]) == 0
    out = capsys.readouterr().out
    from io import StringIO

    got = pd.read_csv(StringIO(out))
    assert list(got.columns) == EDT_COLUMNS
    pd.testing.assert_frame_equal(
        got, edt_table(published_pairwise()).astype(got.dtypes.to_dict()), check_dtype=False
    )


def test_cli_edt_bad_file_exit_2(tmp_path, capsys):
    path = tmp_path / "pairwise.csv"
    path.write_text("criterion,factor\nx,y\n")
    assert run_cli(["edt", str(path)]) == 2
    assert "missing column" in capsys.readouterr().err


def test_same_bound_nan_is_unbounded_and_tolerance_is_relative():
    nan = float("nan")
    assert same_bound(nan, nan)
    assert not same_bound(nan, 0.5) and not same_bound(0.5, nan)
    assert same_bound(1800.0, 1800.0 + 1e-7)  # 5.6e-11 relative: rounding noise in rpm
    assert not same_bound(0.5, 0.5 + 1e-7)  # 2e-7 relative: a different bound
    assert same_bound(np.float64(0.5), 0.5)


def test_a_pair_listed_twice_is_refused_and_missing_p_values_are_said(tmp_path, capsys):
    """Duplicated pair rows were accepted, and NaN / empty p_bonf counted as not significant
    without a word, changing the EDT text (bad-input audit)."""
    from _clirun import run_cli

    f = tmp_path / "pw.csv"
    f.write_text(
        "criterion,factor,level_a,level_b,p_bonf\n"
        "comfort,mean_jerk,5,7,0.01\ncomfort,mean_jerk,7,9,0.2\ncomfort,mean_jerk,7,5,0.3\n"
    )
    assert run_cli(["edt", str(f)]) == 2
    assert "row 4 (header = row 1): the pair 7 / 5 of 'mean_jerk', 'comfort' is listed twice" in (
        capsys.readouterr().err
    )
    # a "pair" of one level displaced the real pair and changed the EDT (bad-input audit)
    f.write_text(
        "criterion,factor,level_a,level_b,p_bonf\n"
        "comfort,mean_jerk,5,7,0.01\ncomfort,mean_jerk,7,7,0.2\ncomfort,mean_jerk,5,9,0.3\n"
    )
    assert run_cli(["edt", str(f)]) == 2
    assert "row 3 (header = row 1): level_a = level_b = 7" in capsys.readouterr().err
    f.write_text(
        "criterion,factor,level_a,level_b,p_bonf\n"
        "comfort,mean_jerk,5,7,\ncomfort,mean_jerk,7,9,0.2\ncomfort,mean_jerk,5,9,<0.001\n"
    )
    assert run_cli(["edt", str(f)]) == 0
    err = capsys.readouterr().err
    assert "1 comparison(s) have no p_bonf" in err and "count as not significant" in err


def test_a_huge_cell_is_shown_cut_in_the_error(tmp_path, capsys):
    """The error echoed a 140 kB level cell in full (re-check finding)."""
    f = tmp_path / "pw.csv"
    f.write_text(
        "factor,criterion,level_a,level_b,p_bonf\n"
        f"acc,sportiness,{'9' * 20}x{'9' * 140000},3,0.01\n"
    )
    assert run_cli(["edt", str(f)]) == 2
    err = capsys.readouterr().err
    assert "column 'level_a' = '99999" in err and "… (140021 characters) is not a numeric" in err
    assert len(err) < 400


def test_shown_cuts_values_once_and_writes_numbers_plainly():
    """errors.shown repr'd a long non-string twice and showed np.float64(...) (review)."""
    from psychodrive.errors import shown

    assert shown("abc") == "'abc'"
    assert shown("x" * 100) == "'" + "x" * 40 + "'… (100 characters)"
    assert shown(["a"] * 30).startswith("['a', 'a'") and shown(["a"] * 30).endswith(
        "(150 characters)"
    )
    assert shown(np.float64(1e300)) == "1e+300" and shown(3.5) == "3.5"
    assert shown(10**50) == "1" + "0" * 39 + "… (51 characters)"


@pytest.mark.parametrize("alpha", ["1.5", "0", "-0.1", "nan"])
def test_cli_edt_bad_alpha_names_the_option(tmp_path, capsys, alpha):
    """README review: `edt e.csv --alpha 1.5` said 'e.csv: alpha must be in (0, 1)', blaming
    the file for an option; the option is checked first and named."""
    path = tmp_path / "pairwise.csv"
    published_pairwise().to_csv(path, index=False)
    assert run_cli(["edt", str(path), "--alpha", alpha]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "--alpha" in err and "expected a significance level in (0, 1)" in err
    assert str(path) not in err


def test_edt_row_numbers_count_blank_lines_as_the_readers_do(tmp_path, capsys):
    """Code review: edt reported 'row 3' for a bad row on file row 5 (blank lines between)."""
    f = tmp_path / "pw.csv"
    f.write_text(
        "criterion,factor,level_a,level_b,p_bonf\n\nsportiness,acc,2.5,3.5,0.01\n\n"
        "sportiness,acc,x,3.5,0.01\n"
    )
    assert run_cli(["edt", str(f)]) == 2
    assert "row 5 (header = row 1): column 'level_a'" in capsys.readouterr().err


def test_an_undecidable_p_bound_is_refused_and_a_lacking_pair_is_noted(tmp_path, capsys):
    """Review: '<0.05' at --alpha 0.01 (or '<0.001' at 0.0001) was read as half its bound
    and decided; a table lacking a pair was bounded from the others without a word."""
    from _clirun import run_cli

    f = tmp_path / "pw.csv"
    f.write_text(
        "criterion,factor,level_a,level_b,p_bonf\nc,f,1,2,<0.05\nc,f,1,3,<0.001\nc,f,2,3,0.3\n"
    )
    assert run_cli(["edt", str(f), "--alpha", "0.01"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "row 2 (header = row 1): column 'p_bonf' = '<0.05' does not say whether p < alpha" in err
    assert run_cli(["edt", str(f), "--alpha", "0.05"]) == 0  # <0.05 decides at 0.05
    assert "not in the table" not in capsys.readouterr().err
    g = tmp_path / "pw2.csv"
    g.write_text("criterion,factor,level_a,level_b,p_bonf\nc,f,2.5,3,0.01\nc,f,3,3.5,0.2\n")
    assert run_cli(["edt", str(g)]) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert "pair(s) not in the table: 'f', 'c': 2.5 / 3.5" in err
