"""APA-style (7th edition) sentences for every statistical test in a report.

Each function turns one row of a result table (the column names of
:mod:`psychodrive.analysis` and :mod:`psychodrive.objectivation`) into the
sentence fragment a journal article would print, for example
``Wilks' Λ = 0.41, F(6, 17) = 4.10, p = .010, ηp² = .59`` or
``F(1.67, 36.74) = 7.92, p = .001, ηp² = .26, Greenhouse–Geisser corrected (ε = .84)``.

Conventions (APA Publication Manual, 7th ed., section 6.36 and Table 6.5):

- *p* values with three decimals and no leading zero; below .001 written ``p < .001``;
  values that round to 1 written ``p > .999``.
- Statistics that cannot exceed 1 in magnitude (ηp², ε, Shapiro–Wilk *W*, Mauchly's *W*)
  without a leading zero; test statistics (*F*, *t*, *z*, χ², Λ, *V*) with two decimals.
- Corrected degrees of freedom (ε × df) with two decimals.
- Statistical symbols in italics when ``html=True`` (the returned string is then
  HTML-escaped :class:`markupsafe.Markup`); plain Unicode text otherwise.

Whenever a value is not finite the sentence says the test was not estimable
instead of printing ``nan``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from markupsafe import Markup, escape

__all__ = [
    "is_finite",
    "fmt_level",
    "fmt_p",
    "fmt_p_bare",
    "fmt_num",
    "fmt_sig",
    "fmt_unit_interval",
    "fmt_df",
    "sphericity_correction",
    "CORRECTION_LABELS",
    "anova_sentence",
    "manova_sentence",
    "ci_label",
    "pairwise_sentence",
    "shapiro_sentence",
    "mauchly_sentence",
    "logistic_sentence",
    "validation_sentence",
]

#: Human-readable names of the sphericity corrections.
CORRECTION_LABELS = {
    "none": "sphericity assumed",
    "gg": "Greenhouse–Geisser corrected",
    "hf": "Huynh–Feldt corrected",
}

_MANOVA_SYMBOLS = {
    "pillai": ("Pillai's ", "V"),
    "wilks": ("Wilks' ", "Λ"),
    "hotelling": ("Hotelling–Lawley ", "T"),
    "roy": ("Roy's largest root ", "Θ"),
}


def is_finite(x: Any) -> bool:
    """``x`` is a finite number (not ``None``, NaN, ±inf or text)."""
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _sym(name: str, html: bool) -> str:
    """A statistical symbol, italic in HTML (Greek letters stay upright as APA asks)."""
    if not html:
        return name
    if name and name[0].isascii():
        return f"<i>{escape(name)}</i>"
    return str(escape(name))


def _eta(html: bool) -> str:
    """Partial eta squared, ηp² (subscript p in HTML)."""
    return "η<sub>p</sub>²" if html else "ηp²"


def _out(parts: list[str], html: bool) -> str:
    text = "".join(parts)
    return Markup(text) if html else text


def _t(text: str, html: bool) -> str:
    return str(escape(text)) if html else text


def fmt_p(p: float, *, html: bool = False, symbol: str = "p") -> str:
    """Format a *p* value the APA way: ``p = .032``, ``p < .001``, ``p > .999``.

    Parameters
    ----------
    p : float
        The probability [-], 0 ≤ p ≤ 1.
    html : bool
        Italicise the symbol and escape the text.
    symbol : str
        The symbol printed (``p`` or e.g. ``p_bonf``-style labels such as ``pBonf``).

    Returns
    -------
    str
        The formatted value, or ``p = n/a`` when ``p`` is not finite.
    """
    s = _sym(symbol, html)
    if not is_finite(p):
        return f"{s} = n/a"
    p = float(p)
    if p < 0.001:
        return f"{s} {_t('<', html)} .001"
    if round(p, 3) >= 1.0:
        return f"{s} {_t('>', html)} .999"
    return f"{s} = {fmt_unit_interval(p, 3)}"


def fmt_p_bare(p: float) -> str:
    """A *p* value for a table cell: ``.032``, ``<.001``, ``>.999`` (``n/a`` if not finite)."""
    if not is_finite(p):
        return "n/a"
    p = float(p)
    if p < 0.001:
        return "<.001"
    if round(p, 3) >= 1.0:
        return ">.999"
    return fmt_unit_interval(p, 3)


def fmt_num(x: float, digits: int = 2) -> str:
    """A number with ``digits`` decimals and a real minus sign (``−``); ``n/a`` if not finite."""
    if not is_finite(x):
        return "n/a"
    x = float(x)
    text = f"{x:.{digits}f}"
    if text.startswith("-"):
        # "-0.00" is printed as "0.00": the sign of a value that rounds to zero is noise
        text = text[1:] if float(text) == 0 else "−" + text[1:]
    return text


def fmt_sig(x: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, without exponent notation below 10⁶.

    Used for regression coefficients, whose scale depends on the predictor's unit
    (a slope per rpm is small): ``0.301``, ``−0.00123``, ``12.3``. From 10⁶ on (the odds
    ratio of a diverging, separated fit) the value is written ``8.56 × 10³⁷`` instead of
    38 digits.
    """
    if not is_finite(x):
        return "n/a"
    x = float(x)
    if x == 0:
        return fmt_num(0.0, max(digits - 1, 0))
    mag = math.floor(math.log10(abs(x)))
    if mag == 5 and abs(float(fmt_num(x, 0).replace("−", "-"))) >= 1e6:
        mag = 6  # 999999.6 rounds to 1000000: as 1.00 × 10⁶
    if mag >= 6:
        mant = x / 10.0**mag
        if round(abs(mant), max(digits - 1, 0)) >= 10.0:  # 9.996e6 -> 1.00 x 10^7
            mag += 1
            mant /= 10.0
        return f"{fmt_num(mant, max(digits - 1, 0))} × 10{str(mag).translate(_SUPERSCRIPT)}"
    return fmt_num(x, min(max(0, digits - 1 - mag), 10))


_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def fmt_unit_interval(x: float, digits: int = 2) -> str:
    """A value bounded by 1 in magnitude, without a leading zero (``.26``, ``−.04``)."""
    text = fmt_num(x, digits)
    if text == "n/a":
        return text
    if text.startswith("0."):
        return text[1:]
    if text.startswith("−0."):
        return "−" + text[2:]
    return text


def fmt_df(df: float) -> str:
    """Degrees of freedom: integers without decimals, corrected (fractional) df with two."""
    if not is_finite(df):
        return "n/a"
    df = float(df)
    if abs(df - round(df)) < 1e-9:
        return str(int(round(df)))
    return f"{df:.2f}"


def sphericity_correction(
    mauchly_p: float, eps_gg: float, *, alpha: float = 0.05, threshold: float = 0.75
) -> str:
    """Choose the sphericity correction for one within-subject effect.

    The rule printed in the report (Girden, 1992; Field, 2018, section 15.5): when
    Mauchly's test is not significant (or the effect has two levels, W = 1) the
    sphericity-assumed test is used; otherwise Greenhouse–Geisser when ε_GG ≤ 0.75
    and Huynh–Feldt when ε_GG > 0.75 (GG is conservative for mild violations). When
    Mauchly's test is undefined for an effect of more than two levels (fewer subjects
    than its contrasts need: p NaN, ε_GG < 1), sphericity cannot be tested and the
    conservative Greenhouse–Geisser test is reported.

    Parameters
    ----------
    mauchly_p : float
        *p* value of Mauchly's test [-] (NaN for two-level effects).
    eps_gg : float
        Greenhouse–Geisser ε [-].
    alpha : float
        Significance level of Mauchly's test [-].
    threshold : float
        ε_GG above which the Huynh–Feldt correction is preferred [-].

    Returns
    -------
    str
        ``"none"``, ``"gg"`` or ``"hf"`` (keys of :data:`CORRECTION_LABELS`).
    """
    if not is_finite(mauchly_p):
        # two-level effect (ε = 1) or no error variance (ε NaN): nothing to correct;
        # untestable sphericity of a larger effect: the conservative correction
        return "gg" if is_finite(eps_gg) and float(eps_gg) < 1.0 - 1e-12 else "none"
    if float(mauchly_p) >= alpha:
        return "none"
    if is_finite(eps_gg) and float(eps_gg) > threshold:
        return "hf"
    return "gg"


def anova_sentence(row: Mapping[str, Any], correction: str = "none", *, html: bool = False) -> str:
    """APA sentence of one univariate RM-ANOVA effect.

    Parameters
    ----------
    row : mapping
        One row of the ANOVA table: ``df1, df2, F, p, p_gg, p_hf, eps_gg, eps_hf,
        partial_eta_sq``.
    correction : {"none", "gg", "hf"}
        Which test to report (see :func:`sphericity_correction`); corrected tests
        print ε-scaled degrees of freedom, the corrected *p* and ε.
    html : bool
        Return italicised, escaped HTML.

    Returns
    -------
    str
        E.g. ``F(1.67, 36.74) = 7.92, p = .001, ηp² = .26, Greenhouse–Geisser corrected (ε = .84)``.
    """
    if correction not in CORRECTION_LABELS:
        raise ValueError(
            f"correction must be one of {sorted(CORRECTION_LABELS)}, got {correction!r}"
        )
    F = row.get("F")
    if not is_finite(F):
        return _out([_sym("F", html), _t(" not estimable", html)], html)
    df1, df2 = float(row["df1"]), float(row["df2"])
    p = row.get("p")
    eps = 1.0
    if correction == "gg":
        eps, p = row.get("eps_gg"), row.get("p_gg")
    elif correction == "hf":
        eps, p = row.get("eps_hf"), row.get("p_hf")
    if correction != "none" and is_finite(eps):
        df1, df2 = df1 * float(eps), df2 * float(eps)
    parts = [
        _sym("F", html),
        f"({fmt_df(df1)}, {fmt_df(df2)}) = {fmt_num(F)}, ",
        fmt_p(p, html=html),
        f", {_eta(html)} = {fmt_unit_interval(row.get('partial_eta_sq'))}",
    ]
    if correction != "none":
        parts.append(
            _t(f", {CORRECTION_LABELS[correction]} (", html)
            + _sym("ε", html)
            + f" = {fmt_unit_interval(eps)})"
        )
    return _out(parts, html)


def manova_sentence(row: Mapping[str, Any], *, html: bool = False) -> str:
    """APA sentence of one multivariate test (one statistic of one effect).

    Parameters
    ----------
    row : mapping
        One row of the MANOVA table: ``statistic`` (pillai, wilks, hotelling, roy),
        ``value, F, df1, df2, p, partial_eta_sq``.

    Returns
    -------
    str
        E.g. ``Wilks' Λ = 0.41, F(6, 17) = 4.10, p = .010, ηp² = .59``.
    """
    stat = str(row.get("statistic", "")).lower()
    if stat not in _MANOVA_SYMBOLS:
        raise ValueError(
            f"unknown MANOVA statistic {stat!r}; expected one of {sorted(_MANOVA_SYMBOLS)}"
        )
    prefix, symbol = _MANOVA_SYMBOLS[stat]
    head = [_t(prefix, html), _sym(symbol, html), f" = {fmt_num(row.get('value'))}"]
    if not is_finite(row.get("F")) or not is_finite(row.get("df2")):
        return _out(
            [*head, _t(", not estimable (too few subjects for the number of variables)", html)],
            html,
        )
    parts = [
        *head,
        ", ",
        _sym("F", html),
        f"({fmt_df(row['df1'])}, {fmt_df(row['df2'])}) = {fmt_num(row['F'])}, ",
        fmt_p(row.get("p"), html=html),
    ]
    if is_finite(row.get("partial_eta_sq")):
        parts.append(f", {_eta(html)} = {fmt_unit_interval(row['partial_eta_sq'])}")
    return _out(parts, html)


def _ci(lo: Any, hi: Any, fmt: Callable[[Any], str], level: str = "95%") -> str:
    """``95% CI [lo, hi]`` with the bounds formatted by ``fmt``."""
    return f"{level} CI [{fmt(lo)}, {fmt(hi)}]"


def ci_label(alpha: float) -> str:
    """The confidence level of ``1 − alpha`` intervals as a percentage (``95%``, ``99.9%``)."""
    return f"{100.0 * (1.0 - float(alpha)):.10g}%"


def pairwise_sentence(
    row: Mapping[str, Any], unit: str = "", *, html: bool = False, alpha: float = 0.05
) -> str:
    """APA sentence of one Bonferroni-adjusted pairwise comparison.

    Parameters
    ----------
    row : mapping
        One row of the pairwise table: ``level_a, level_b, mean_diff, t, df, p_bonf,
        ci_low, ci_high``.
    alpha : float
        Significance level of the analysis; the table's intervals are ``1 − alpha``
        intervals (a study at α = .01 has 99% CIs).
    unit : str
        Unit of the factor levels, printed after them.

    Returns
    -------
    str
        E.g. ``2.5 vs 3 m/s²: Mdiff = −0.52, 95% CI [−0.83, −0.21], t(22) = −4.10,
        p = .002 (Bonferroni)``.
    """
    u = f" {unit}" if unit else ""
    parts = [
        _t(f"{fmt_level(row['level_a'])} vs {fmt_level(row['level_b'])}{u}: ", html),
        _sym("M", html),
        _t("diff", html) if not html else "<sub>diff</sub>",
        f" = {fmt_num(row.get('mean_diff'))}, ",
        _t(_ci(row.get("ci_low"), row.get("ci_high"), fmt_num, ci_label(alpha)) + ", ", html),
    ]
    if is_finite(row.get("t")):
        parts += [_sym("t", html), f"({fmt_df(row.get('df'))}) = {fmt_num(row['t'])}, "]
    else:
        parts += [_sym("t", html), _t(" not estimable (no variance), ", html)]
    parts += [fmt_p(row.get("p_bonf"), html=html), _t(" (Bonferroni)", html)]
    return _out(parts, html)


def shapiro_sentence(row: Mapping[str, Any], *, html: bool = False) -> str:
    """APA sentence of one Shapiro–Wilk test: ``W = .93, p = .120``."""
    if not is_finite(row.get("W")):
        return _out([_sym("W", html), _t(" not estimable (constant ratings)", html)], html)
    return _out(
        [_sym("W", html), f" = {fmt_unit_interval(row['W'], 3)}, ", fmt_p(row.get("p"), html=html)],
        html,
    )


def mauchly_sentence(row: Mapping[str, Any], *, html: bool = False) -> str:
    """APA sentence of Mauchly's test: ``Mauchly's W = .78, χ²(2) = 5.12, p = .077``.

    Two-level effects (df = 0) cannot violate sphericity; the sentence says so.
    """
    df = row.get("df")
    head = [_t("Mauchly's ", html), _sym("W", html)]
    if is_finite(df) and float(df) == 0:
        return _out([*head, _t(" = 1 (two levels: sphericity holds trivially)", html)], html)
    if not is_finite(row.get("W")):
        return _out([*head, _t(" not estimable", html)], html)
    return _out(
        [
            *head,
            f" = {fmt_unit_interval(row['W'], 3)}, ",
            _sym("χ", html),
            _t("²", html),
            f"({fmt_df(df)}) = {fmt_num(row.get('chi2'))}, ",
            fmt_p(row.get("p"), html=html),
        ],
        html,
    )


def logistic_sentence(row: Mapping[str, Any], *, html: bool = False) -> str:
    """APA sentence of one logistic-regression coefficient.

    Parameters
    ----------
    row : mapping
        One row of ``tables/logistic.csv``: ``term, estimate, se, se_cluster, z, p,
        ci_low, ci_high, odds_ratio_ci_low, odds_ratio_ci_high`` (CIs and z from the
        cluster-robust SE).

    Returns
    -------
    str
        E.g. ``mean_jerk: b = 0.30, 95% CI [0.08, 0.52], SE = 0.11 (cluster-robust),
        z = 2.73, p = .006, OR = 1.35, 95% CI [1.08, 1.68]``: each interval follows its
        own estimate (the coefficient's interval after the odds ratio read as the odds
        ratio's: "OR = 0.612, 95% CI [−0.652, −0.329]", review).
    """
    b = row.get("estimate")
    se = row.get("se_cluster") if is_finite(row.get("se_cluster")) else row.get("se")
    se_kind = " (cluster-robust)" if is_finite(row.get("se_cluster")) else ""
    parts = [
        _t(f"{row.get('term')}: ", html),
        _sym("b", html),
        f" = {fmt_sig(b)}, ",
        _t(_ci(row.get("ci_low"), row.get("ci_high"), fmt_sig) + ", ", html),
        _sym("SE", html),
        _t(f" = {fmt_sig(se)}{se_kind}, ", html),
        _sym("z", html),
        f" = {fmt_num(row.get('z'))}, ",
        fmt_p(row.get("p"), html=html),
    ]
    if str(row.get("term")) != "intercept" and is_finite(b):
        parts += [", ", _sym("OR", html), f" = {fmt_sig(math.exp(float(b)))}"]
        lo, hi = row.get("odds_ratio_ci_low"), row.get("odds_ratio_ci_high")
        if not (is_finite(lo) and is_finite(hi)):  # a row without them: exp of b's bounds
            lo, hi = row.get("ci_low"), row.get("ci_high")
            lo = math.exp(float(lo)) if is_finite(lo) else lo
            hi = math.exp(float(hi)) if is_finite(hi) else hi
        parts.append(_t(", " + _ci(lo, hi, fmt_sig), html))
    return _out(parts, html)


def validation_sentence(
    observed: float,
    low: float,
    high: float,
    predicted: float,
    n: int | None = None,
    *,
    html: bool = False,
) -> str:
    """Sentence of one validation cell: observed share with its Wilson interval vs the model.

    Parameters
    ----------
    observed, low, high, predicted : float
        Observed share of high ratings, its Wilson 95 % interval and the model
        prediction, all as fractions [-].
    n : int, optional
        Number of ratings behind the observed share.
    """
    inside = is_finite(low) and is_finite(high) and float(low) <= float(predicted) <= float(high)
    n_txt = f" (n = {n})" if n is not None else ""
    verdict = "inside" if inside else "outside"
    text = (
        f"observed {100 * float(observed):.1f}%{n_txt}, Wilson 95% CI "
        f"[{100 * float(low):.1f}%, {100 * float(high):.1f}%]; model {100 * float(predicted):.1f}% ({verdict})"
    )
    return _out([_t(text, html)], html)


def fmt_level(x: Any, missing: str = "n/a") -> str:
    """A factor level without a spurious ``.0`` (``3.0`` → ``3``, ``2.5`` → ``2.5``).

    Text is returned as is; ``missing`` stands for NaN and ±inf.
    """
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:g}" if math.isfinite(v) else missing
