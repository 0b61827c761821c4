"""Validation against held-out profiles (thesis Table 3.8) and Wilson intervals."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from statsmodels.stats.proportion import proportion_confint

from _paths import PUBLISHED, STUDIES
from psychodrive.errors import InputError, PsychodriveError
from psychodrive.models import load_model
from psychodrive.validation import VALIDATION_COLUMNS, validate_model, wilson_interval

T38 = PUBLISHED["study1"]["table_3_8_validation"]["profiles"]
CRITERIA = ("sportiness", "jerkiness", "comfort")


def responses_from_table_3_8() -> pd.DataFrame:
    """Ratings whose high shares are the printed P_E (rounded to whole subjects)."""
    rows = []
    for pid, prof in enumerate(T38, start=1):
        n = prof["subjects"]
        for c in CRITERIA:
            k = round(prof["experiment_pct"][c] / 100 * n)
            for s in range(n):
                rows.append(
                    (
                        f"s{s}",
                        pid,
                        c,
                        5 if s < k else 2,
                        prof["max_acceleration_mps2"],
                        prof["mean_jerk_mps3"],
                    )
                )
    return pd.DataFrame(
        rows, columns=["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"]
    )


def test_table_3_8_model_column_to_0_1_pp():
    table = validate_model(load_model("published"), responses_from_table_3_8())
    assert list(table.columns) == ["mean_jerk", "max_acceleration", *VALIDATION_COLUMNS]
    assert len(table) == 9
    for _, row in table.iterrows():
        printed = T38[row["profile"] - 1]["model_pct"][row["criterion"]]
        assert round(100 * row["p_model"], 1) == pytest.approx(printed, abs=1e-9), row


def test_observed_shares_intervals_and_flags():
    table = validate_model(load_model("published"), responses_from_table_3_8()).set_index(
        ["profile", "criterion"]
    )
    # profile 1 (comfort): 21 of 28 comfortable = 75.0 % (printed P_E), Wilson [56.6, 87.3] %
    r = table.loc[(1, "comfort")]
    assert (r["n"], r["n_high"]) == (28, 21)
    assert round(100 * r["p_observed"], 1) == 75.0
    lo, hi = proportion_confint(21, 28, alpha=0.05, method="wilson")
    assert (r["ci_low"], r["ci_high"]) == pytest.approx((lo, hi), abs=1e-12)
    # the model's 94.5 % lies outside: the extrapolation error the thesis discusses
    assert not r["within_ci"]
    assert table["within_ci"].tolist() == [
        (a <= p <= b)
        for a, p, b in zip(table["ci_low"], table["p_model"], table["ci_high"], strict=True)
    ]
    # profile 1 has mean jerk 3 m/s^3, outside the fitted 5-9 m/s^3
    assert table.xs(1, level="profile")["extrapolated"].all()
    assert not table.drop(index=1, level="profile")["extrapolated"].any()


def test_wilson_matches_statsmodels():
    for k, n in [(0, 7), (1, 28), (17, 30), (30, 30), (4, 7)]:
        lo, hi = wilson_interval(k, n)
        ref = proportion_confint(k, n, alpha=0.05, method="wilson")
        assert (float(lo), float(hi)) == pytest.approx(ref, abs=1e-12)
    lo, hi = wilson_interval(3, 10, level=0.9)
    assert (float(lo), float(hi)) == pytest.approx(
        proportion_confint(3, 10, alpha=0.1, method="wilson"), abs=1e-12
    )
    with pytest.raises(ValueError):
        wilson_interval(5, 4)


@given(n=st.integers(1, 500), frac=st.floats(0, 1), level=st.floats(0.5, 0.999))
def test_wilson_contains_the_estimate(n, frac, level):
    k = round(frac * n)
    lo, hi = wilson_interval(k, n, level)
    assert 0 <= lo <= k / n + 1e-12 and k / n - 1e-12 <= hi <= 1
    lo2, hi2 = wilson_interval(k, n, min(level + 0.0005, 0.9995))
    assert lo2 <= lo + 1e-12 and hi2 >= hi - 1e-12  # wider at higher confidence


def test_validation_errors():
    m = load_model("published")
    df = responses_from_table_3_8()
    with pytest.raises(InputError, match="missing column.*mean_jerk"):
        validate_model(m, df.drop(columns="mean_jerk"))
    nan = df.copy()
    nan.loc[nan["profile"] == 2, "max_acceleration"] = np.nan
    with pytest.raises(
        InputError, match=r"profile 2 has no finite value of predictor\(s\) \['max_acceleration'\]"
    ):
        validate_model(m, nan)
    bad = df.assign(criterion="agility")
    with pytest.raises(PsychodriveError, match="no criterion in common"):
        validate_model(m, bad)


def test_bundled_validation_study_if_ingested():
    from psychodrive.study import load_study

    study = load_study(STUDIES / "study1_validation")
    if not study.responses_path.exists():
        pytest.skip("study1_validation responses not bundled yet")
    from psychodrive.validation import validate_study

    table = validate_study(load_model("published"), study)
    assert len(table) == 9
    # model column is Table 3.8's whatever the ratings are
    for _, row in table.iterrows():
        assert round(100 * row["p_model"], 1) == pytest.approx(
            T38[row["profile"] - 1]["model_pct"][row["criterion"]]
        )
    assert np.all(table["n"] > 0)


def test_validation_study_without_a_model_predictor_names_study_toml():
    """README review: validating the study-2 model (max_acceleration, response_time) on the
    study-1 validation profiles blamed responses.csv for the missing response_time; the
    profile values come from study.toml."""
    import dataclasses

    from psychodrive.study import load_study
    from psychodrive.validation import validate_study

    m = load_model("published")
    p0, p1 = m.predictors
    other = dataclasses.replace(m, predictors=(p0, dataclasses.replace(p1, name="response_time")))
    study = load_study(STUDIES / "study1_validation")
    with pytest.raises(InputError) as exc:
        validate_study(other, study)
    msg = str(exc.value)
    assert msg.startswith(f"{study.path / 'study.toml'}: the validation profiles give")
    assert "['response_time']" in msg and "responses.csv" not in msg


def test_validation_names_criteria_of_one_side_and_refuses_another_scale(tmp_path):
    """Study CLI review: a model without comfort (or with 'Komfort') validated two of three
    criteria silently, and a 1..7 model (high 6-7) was compared with a 1..5 study's 4-5."""
    import dataclasses
    import warnings

    from psychodrive.study import load_study
    from psychodrive.validation import validate_study

    m = load_model("published")
    study = load_study(STUDIES / "study1_validation")
    if not study.responses_path.exists():
        pytest.skip("validation study not ingested")
    two = dataclasses.replace(m, criteria=tuple(c for c in m.criteria if c.criterion != "comfort"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tab = validate_study(two, study)
    assert set(tab["criterion"]) == {"sportiness", "jerkiness"}
    msgs = [str(w.message) for w in caught]
    assert any("the data also rate ['comfort'] (not in the model)" in x for x in msgs), msgs
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        validate_study(m, study)
    assert not [w for w in caught if "validated criteria" in str(w.message)]
    seven = dataclasses.replace(m, scale=(1, 7), high=(6, 7))
    with pytest.raises(InputError, match=r"the study rates 1..5 with high = \[4, 5\], model"):
        validate_study(seven, study)
