"""APA-style formatting: rounding rules, corrected df, HTML markup equals the plain text."""

from __future__ import annotations

import html
import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from psychodrive import apa


def _plain_of_html(markup: str) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", str(markup)))


@pytest.mark.parametrize(
    ("p", "text"),
    [
        (0.0104, "p = .010"),
        (0.0496, "p = .050"),
        (0.001, "p = .001"),
        (0.00099, "p < .001"),
        (0.0, "p < .001"),
        (0.342, "p = .342"),
        (0.9994, "p = .999"),
        (0.9996, "p > .999"),
        (1.0, "p > .999"),
        (float("nan"), "p = n/a"),
    ],
)
def test_fmt_p_apa_rules(p, text):
    assert apa.fmt_p(p) == text


@given(st.floats(min_value=0.001, max_value=0.9994, allow_nan=False))
def test_fmt_p_round_trips_within_half_a_unit(p):
    text = apa.fmt_p(p)
    assert text.startswith("p = .")
    assert abs(float(text[4:]) - p) <= 0.0005 + 1e-12


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False), st.integers(0, 4))
def test_fmt_num_round_trips(x, digits):
    text = apa.fmt_num(x, digits)
    assert "-" not in text  # typographic minus only
    assert abs(float(text.replace("−", "-")) - x) <= 0.5 * 10**-digits + 1e-9 * max(1, abs(x))


@given(st.floats(min_value=-0.999, max_value=0.999, allow_nan=False))
def test_unit_interval_has_no_leading_zero(x):
    text = apa.fmt_unit_interval(x, 2)
    assert not text.lstrip("−").startswith("0")
    assert (
        abs(float(("-" if text.startswith("−") else "") + "0" + text.lstrip("−")) - x)
        <= 0.005 + 1e-12
    )


def test_fmt_df_integer_and_corrected():
    assert apa.fmt_df(2.0) == "2"
    assert apa.fmt_df(44) == "44"
    assert apa.fmt_df(1.6666) == "1.67"


ANOVA_ROW = {
    "df1": 2.0,
    "df2": 44.0,
    "F": 7.9213,
    "p": 0.00124,
    "p_gg": 0.00311,
    "p_hf": 0.00201,
    "eps_gg": 0.8351,
    "eps_hf": 0.9012,
    "partial_eta_sq": 0.2647,
}


def test_anova_sentence_sphericity_assumed():
    assert apa.anova_sentence(ANOVA_ROW) == "F(2, 44) = 7.92, p = .001, ηp² = .26"


def test_anova_sentence_greenhouse_geisser_scales_df_and_uses_corrected_p():
    text = apa.anova_sentence(ANOVA_ROW, "gg")
    # df × ε: 2 × 0.8351 = 1.6702, 44 × 0.8351 = 36.7444
    assert (
        text == "F(1.67, 36.74) = 7.92, p = .003, ηp² = .26, Greenhouse–Geisser corrected (ε = .84)"
    )


def test_anova_sentence_huynh_feldt():
    text = apa.anova_sentence(ANOVA_ROW, "hf")
    assert text.startswith("F(1.80, 39.65) = 7.92, p = .002")
    assert text.endswith("Huynh–Feldt corrected (ε = .90)")


def test_anova_sentence_rejects_unknown_correction():
    with pytest.raises(ValueError, match="correction"):
        apa.anova_sentence(ANOVA_ROW, "bonferroni")


@pytest.mark.parametrize(
    ("mauchly_p", "eps", "expected"),
    [
        (0.30, 0.6, "none"),
        (float("nan"), 1.0, "none"),  # two-level effect
        (float("nan"), float("nan"), "none"),  # no error variance: F undefined
        # Mauchly undefined (n - 1 < q; statistics review): sphericity untestable
        (float("nan"), 0.555, "gg"),
        (float("nan"), 0.95, "gg"),
        (0.01, 0.70, "gg"),
        (0.01, 0.75, "gg"),
        (0.01, 0.80, "hf"),
    ],
)
def test_sphericity_correction_rule(mauchly_p, eps, expected):
    assert apa.sphericity_correction(mauchly_p, eps) == expected


def test_manova_sentence_wilks_matches_issue_example():
    row = {
        "statistic": "wilks",
        "value": 0.4104,
        "F": 4.1,
        "df1": 6.0,
        "df2": 17.0,
        "p": 0.0099,
        "partial_eta_sq": 0.59,
    }
    assert apa.manova_sentence(row) == "Wilks' Λ = 0.41, F(6, 17) = 4.10, p = .010, ηp² = .59"


def test_manova_sentence_not_estimable():
    row = {
        "statistic": "pillai",
        "value": float("nan"),
        "F": float("nan"),
        "df1": 6,
        "df2": float("nan"),
        "p": float("nan"),
    }
    assert "not estimable" in apa.manova_sentence(row)


def test_pairwise_sentence():
    row = {
        "level_a": 2.5,
        "level_b": 3.0,
        "mean_diff": -0.5217,
        "t": -4.1034,
        "df": 22.0,
        "p_bonf": 0.0021,
        "ci_low": -0.8311,
        "ci_high": -0.2124,
    }
    assert apa.pairwise_sentence(row, "m/s²") == (
        "2.5 vs 3 m/s²: Mdiff = −0.52, 95% CI [−0.83, −0.21], t(22) = −4.10, p = .002 (Bonferroni)"
    )
    # a study at α = .01 has 99 % intervals in its table (review: labelled "95%")
    assert "99% CI [−0.83" in apa.pairwise_sentence(row, "m/s²", alpha=0.01)
    assert apa.ci_label(0.001) == "99.9%" and apa.ci_label(0.05) == "95%"


def test_shapiro_and_mauchly_sentences():
    assert apa.shapiro_sentence({"W": 0.9312, "p": 0.1204}) == "W = .931, p = .120"
    assert "not estimable" in apa.shapiro_sentence({"W": float("nan"), "p": float("nan")})
    assert (
        apa.mauchly_sentence({"W": 0.7801, "chi2": 5.1234, "df": 2.0, "p": 0.0772})
        == "Mauchly's W = .780, χ²(2) = 5.12, p = .077"
    )
    assert "two levels" in apa.mauchly_sentence(
        {"W": 1.0, "chi2": 0.0, "df": 0.0, "p": float("nan")}
    )


def test_logistic_sentence_odds_ratio_is_exp_b():
    row = {
        "term": "mean_jerk",
        "estimate": 0.301,
        "se": 0.08,
        "se_cluster": 0.11,
        "z": 2.736,
        "p": 0.0062,
        "ci_low": 0.085,
        "ci_high": 0.517,
    }
    text = apa.logistic_sentence(row)
    assert f"OR = {math.exp(0.301):.3g}" in text
    assert "SE = 0.110 (cluster-robust)" in text
    assert "OR" not in apa.logistic_sentence({**row, "term": "intercept"})
    # each interval follows its own estimate: b's after b, the odds ratio's after OR (review:
    # b's interval after the OR read as the OR's, "OR = 0.612, 95% CI [−0.652, −0.329]")
    assert text.startswith("mean_jerk: b = 0.301, 95% CI [0.0850, 0.517], SE")
    assert text.endswith(f"OR = 1.35, 95% CI [{math.exp(0.085):.3g}, {math.exp(0.517):.3g}]")
    given = apa.logistic_sentence({**row, "odds_ratio_ci_low": 1.07, "odds_ratio_ci_high": 1.71})
    assert given.endswith("OR = 1.35, 95% CI [1.07, 1.71]")
    assert apa.logistic_sentence({**row, "term": "intercept"}).startswith(
        "intercept: b = 0.301, 95% CI [0.0850, 0.517]"
    )


def test_validation_sentence_inside_outside():
    assert apa.validation_sentence(0.571, 0.39, 0.74, 0.709, 30).endswith("(inside)")
    assert apa.validation_sentence(0.75, 0.57, 0.87, 0.945).endswith("(outside)")


@given(
    st.floats(0.01, 500, allow_nan=False),
    st.floats(0, 1, allow_nan=False),
    st.floats(0.3, 1, allow_nan=False),
    st.sampled_from(["none", "gg", "hf"]),
)
def test_html_markup_reads_as_the_plain_sentence(F, p, eps, corr):
    row = {**ANOVA_ROW, "F": F, "p": p, "p_gg": p, "p_hf": p, "eps_gg": eps, "eps_hf": eps}
    plain = apa.anova_sentence(row, corr)
    markup = apa.anova_sentence(row, corr, html=True)
    assert "<i>F</i>" in markup
    assert _plain_of_html(markup) == plain


def test_html_escapes_less_than():
    markup = apa.fmt_p(0.0001, html=True)
    assert markup == "<i>p</i> &lt; .001"
    for stat in ("pillai", "wilks", "hotelling", "roy"):
        row = {
            "statistic": stat,
            "value": 0.5,
            "F": 3.0,
            "df1": 2,
            "df2": 20,
            "p": 0.0002,
            "partial_eta_sq": 0.2,
        }
        assert _plain_of_html(apa.manova_sentence(row, html=True)) == apa.manova_sentence(row)


@given(st.floats(0, 1, allow_nan=False))
def test_table_p_agrees_with_sentence_p(p):
    bare = apa.fmt_p_bare(p)
    sentence = apa.fmt_p(p)
    assert (
        sentence.replace(" ", "").replace("p=", "") == bare.replace(" ", "")
        or sentence.replace(" ", "")[1:] == bare
    )


@pytest.mark.parametrize(
    ("x", "text"),
    [
        (0.301, "0.301"),
        (-0.001234, "−0.00123"),
        (12.34, "12.3"),
        (2503.0, "2503"),
        (0.0, "0.00"),
        (999_999.0, "999999"),
        (8.560283513e37, "8.56 × 10³⁷"),
        (-1.5e6, "−1.50 × 10⁶"),
        (9.9996e6, "1.00 × 10⁷"),
        (999_999.6, "1.00 × 10⁶"),  # rounds to 7 digits
    ],
)
def test_fmt_sig(x, text):
    assert apa.fmt_sig(x) == text


@given(st.floats(min_value=1e-6, max_value=1e300, allow_nan=False), st.booleans())
def test_fmt_sig_keeps_relative_precision(x, neg):
    """Below 10^6 plain digits; above (a separated fit's odds ratio printed 38 digits) the
    mantissa x 10^exponent form, which reads back to the same precision."""
    v = -x if neg else x
    text = apa.fmt_sig(v, 3).replace("−", "-")
    if "×" in text:
        mant, exp = text.split(" × 10")
        sup = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")
        got = float(mant) * 10.0 ** int(exp.translate(sup))
        assert 1.0 <= abs(float(mant)) < 10.0 and abs(v) >= 999_999.5
    else:
        got = float(text)
        assert abs(v) < 999_999.5
    assert abs(got - v) <= 0.0051 * abs(v) + 1e-12
