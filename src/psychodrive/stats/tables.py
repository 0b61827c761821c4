"""DataFrame-in / DataFrame-out repeated-measures statistics (pingouin style).

Every public function takes a *tidy* table — one row per subject × cell ×
criterion, the rating in ``dv``, the two within factors in ``within`` (numeric
levels), the subject in ``subject`` and the criterion in ``criterion`` — and
returns a tidy table whose columns are an interface (listed in each docstring).

Missing data are handled as SPSS does (listwise): a subject missing any cell of
any criterion is excluded from all RM statistics. Every RM table carries the
number of subjects used and the excluded subject IDs in ``DataFrame.attrs``
(``attrs["n"]``, ``attrs["excluded"]``, ``attrs["exclusion_reasons"]``).

Differences from SPSS / R: Mauchly's p includes Box's second-order term as SPSS prints
it (:func:`psychodrive.stats.core.mauchly_p`; R's ``mauchly.test`` uses the number of
cells instead of the number of contrasts in one term, a difference in the fourth
decimal); the Huynh–Feldt ε is capped at 1 (SPSS; ``car`` prints it uncapped but caps it
when computing the corrected p).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from psychodrive.errors import InputError
from psychodrive.stats import core
from psychodrive.study import natural_key

__all__ = [
    "RMData",
    "prepare_rm",
    "descriptives",
    "normality",
    "sphericity",
    "rm_anova",
    "rm_manova",
    "pairwise_tests",
    "DESCRIPTIVES_COLUMNS",
    "NORMALITY_COLUMNS",
    "SPHERICITY_COLUMNS",
    "ANOVA_COLUMNS",
    "MANOVA_COLUMNS",
    "PAIRWISE_COLUMNS",
]

DESCRIPTIVES_COLUMNS = ["criterion", "profile", "n", "mean", "sd", "sem", "median"]
NORMALITY_COLUMNS = ["criterion", "profile", "W", "p"]
SPHERICITY_COLUMNS = [
    "criterion",
    "effect",
    "W",
    "chi2",
    "df",
    "p",
    "eps_gg",
    "eps_hf",
    "eps_lb",
]
ANOVA_COLUMNS = [
    "criterion",
    "effect",
    "ss",
    "df1",
    "df2",
    "ms",
    "F",
    "p",
    "p_gg",
    "p_hf",
    "eps_gg",
    "eps_hf",
    "partial_eta_sq",
]
MANOVA_COLUMNS = [
    "effect",
    "statistic",
    "value",
    "F",
    "df1",
    "df2",
    "p",
    "partial_eta_sq",
    "note",
]
PAIRWISE_COLUMNS = [
    "criterion",
    "factor",
    "level_a",
    "level_b",
    "mean_diff",
    "se",
    "t",
    "df",
    "p_unc",
    "p_bonf",
    "ci_low",
    "ci_high",
]
_STATISTICS = ("pillai", "wilks", "hotelling", "roy")


def _codes(values: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Integer codes of ``values`` and the distinct values in order of appearance."""
    codes, uniques = pd.factorize(values)
    return codes, [str(u) for u in uniques]


@dataclass(frozen=True)
class RMData:
    """Complete-case ratings of a two-factor within-subject study as an array.

    Attributes
    ----------
    Y : numpy.ndarray
        Ratings, shape ``(n, a, b, c)`` (subjects × levels of A × levels of B ×
        criteria), no missing values.
    subjects : tuple of str
        IDs of the rows of ``Y`` (natural sort order).
    factors : tuple of str
        Names of factor A and factor B.
    levels : tuple of tuple of float
        Levels of A and of B, in array order.
    criteria : tuple of str
        Criteria, in array order.
    excluded : tuple of str
        Subjects excluded listwise.
    exclusion_reasons : dict
        Excluded subject → reason.
    """

    Y: np.ndarray
    subjects: tuple[str, ...]
    factors: tuple[str, str]
    levels: tuple[tuple[float, ...], tuple[float, ...]]
    criteria: tuple[str, ...]
    excluded: tuple[str, ...] = ()
    exclusion_reasons: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of subjects used."""
        return int(self.Y.shape[0])

    @property
    def effects(self) -> tuple[str, str, str]:
        """Effect names: A, B and ``A:B`` by factor name."""
        fa, fb = self.factors
        return (fa, fb, f"{fa}:{fb}")

    def attrs(self) -> dict[str, Any]:
        """Metadata attached to every RM table (``n``, ``excluded``, reasons)."""
        return {
            "n": self.n,
            "excluded": list(self.excluded),
            "exclusion_reasons": dict(self.exclusion_reasons),
        }


def _numeric_column(data: pd.DataFrame, col: str, what: str) -> np.ndarray:
    if col not in data.columns:
        raise InputError(f"responses table: missing column {col!r} ({what})")
    vals = pd.to_numeric(data[col], errors="coerce")
    bad = vals.isna() & data[col].notna()
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise InputError(
            f"responses table row {i + 1}: column {col!r} = {data[col].iloc[i]!r} "
            f"is not a number ({what})"
        )
    return vals.to_numpy(dtype=float)


def _level_codes(
    values: np.ndarray, levels: tuple[float, ...] | None, col: str
) -> tuple[np.ndarray, tuple[float, ...]]:
    if np.isnan(values).any():
        i = int(np.flatnonzero(np.isnan(values))[0])
        raise InputError(f"responses table row {i + 1}: factor column {col!r} is empty")
    if levels is None:
        levels = tuple(float(v) for v in np.unique(values))
    lev = np.asarray(levels, dtype=float)
    if len(lev) < 2:
        raise InputError(f"factor {col!r}: needs at least 2 levels, found {list(levels)}")
    # match with a tolerance so that 3.0 == 3.0000000001 from a CSV round trip
    idx = np.searchsorted(np.sort(lev), values)
    order = np.argsort(lev)
    srt = lev[order]
    idx = np.clip(idx, 0, len(lev) - 1)
    lo = np.clip(idx - 1, 0, len(lev) - 1)
    pick = np.where(np.abs(srt[lo] - values) < np.abs(srt[idx] - values), lo, idx)
    ok = np.isclose(srt[pick], values, rtol=1e-9, atol=1e-12)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(
            f"responses table row {i + 1}: {col} = {values[i]:g} is not one of the "
            f"levels {[float(v) for v in levels]}"
        )
    return order[pick], tuple(float(v) for v in levels)


def prepare_rm(
    data: pd.DataFrame,
    dv: str = "rating",
    within: tuple[str, str] | list[str] = ("A", "B"),
    subject: str = "subject",
    criterion: str = "criterion",
    levels: dict[str, tuple[float, ...]] | None = None,
    criteria: tuple[str, ...] | list[str] | None = None,
) -> RMData:
    """Pivot a tidy table to the complete-case array ``Y[subject, a, b, criterion]``.

    Parameters
    ----------
    data : pandas.DataFrame
        Tidy ratings, one row per subject × cell × criterion.
    dv : str
        Rating column (numeric; empty = missing).
    within : pair of str
        The two within-subject factor columns (numeric levels).
    subject, criterion : str
        Subject and criterion columns.
    levels : dict, optional
        Factor → level order (default: sorted unique values in the data).
    criteria : sequence of str, optional
        Criterion order (default: natural sort of the names).

    Returns
    -------
    RMData
        Complete subjects only; the others are listed with a reason.

    Raises
    ------
    InputError
        Missing columns, non-numeric ratings or levels, unknown levels or
        criteria, duplicate cells, or fewer than 2 complete subjects.
    """
    within = tuple(within)
    if len(within) != 2:
        raise InputError(f"expected exactly two within factors, got {list(within)}")
    for col in (subject, criterion):
        if col not in data.columns:
            raise InputError(f"responses table: missing column {col!r}")
    fa, fb = within
    if len(data) == 0:
        raise InputError("responses table: no ratings (nothing ingested yet?)")
    levels = levels or {}
    y = _numeric_column(data, dv, "rating")
    ia, lev_a = _level_codes(_numeric_column(data, fa, "factor level"), levels.get(fa), fa)
    ib, lev_b = _level_codes(_numeric_column(data, fb, "factor level"), levels.get(fb), fb)
    crit_vals = data[criterion].astype(str).to_numpy()
    crit_codes, crit_seen = _codes(crit_vals)
    if criteria is None:
        criteria = tuple(sorted(crit_seen, key=natural_key))
    criteria = tuple(str(c) for c in criteria)
    cmap = {c: i for i, c in enumerate(criteria)}
    ic = np.array([cmap.get(c, -1) for c in crit_seen], dtype=int)[crit_codes]
    if (ic < 0).any():
        i = int(np.flatnonzero(ic < 0)[0])
        raise InputError(
            f"responses table row {i + 1}: criterion {crit_vals[i]!r} is not one of {list(criteria)}"
        )
    subj_vals = data[subject].astype(str).to_numpy()
    subj_codes, subj_seen = _codes(subj_vals)
    order = sorted(range(len(subj_seen)), key=lambda k: natural_key(subj_seen[k]))
    all_subjects = [subj_seen[k] for k in order]
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    isub = rank[subj_codes]
    a, b, c, N = len(lev_a), len(lev_b), len(criteria), len(all_subjects)
    flat = ((isub * a + ia) * b + ib) * c + ic
    counts = np.bincount(flat, minlength=N * a * b * c)
    if (counts > 1).any():
        cell = int(np.flatnonzero(counts > 1)[0])
        rows = np.flatnonzero(flat == cell)[:2] + 1
        raise InputError(
            f"responses table rows {rows.tolist()}: duplicate rating for subject "
            f"{subj_vals[rows[0] - 1]!r}, {fa} = {lev_a[ia[rows[0] - 1]]:g}, "
            f"{fb} = {lev_b[ib[rows[0] - 1]]:g}, criterion {crit_vals[rows[0] - 1]!r}"
        )
    Y = np.full(N * a * b * c, np.nan)
    Y[flat] = y
    Y = Y.reshape(N, a, b, c)
    missing = np.isnan(Y).reshape(N, -1)
    bad = missing.any(axis=1)
    reasons: dict[str, str] = {}
    n_cells = a * b * c
    for s in np.flatnonzero(bad):  # loops over excluded subjects only
        k = int(missing[s].sum())
        first = int(np.argmax(missing[s]))
        i, rem = divmod(first, b * c)
        j, cc = divmod(rem, c)
        reasons[all_subjects[s]] = (
            f"{k} of {n_cells} ratings missing (first: criterion {criteria[cc]!r}, "
            f"{fa} = {lev_a[i]:g}, {fb} = {lev_b[j]:g})"
        )
    keep = ~bad
    subjects = tuple(s for s, k in zip(all_subjects, keep, strict=True) if k)
    if len(subjects) < 2:
        raise InputError(
            f"only {len(subjects)} subject(s) with complete ratings "
            f"({int(bad.sum())} excluded listwise); at least 2 are needed"
        )
    return RMData(
        Y=Y[keep],
        subjects=subjects,
        factors=(fa, fb),
        levels=(lev_a, lev_b),
        criteria=criteria,
        excluded=tuple(s for s, k in zip(all_subjects, bad, strict=True) if k),
        exclusion_reasons=reasons,
    )


def _as_rm(data: pd.DataFrame | RMData, **kw: Any) -> RMData:
    return data if isinstance(data, RMData) else prepare_rm(data, **kw)


def _finish(df: pd.DataFrame, rm: RMData) -> pd.DataFrame:
    df.attrs.update(rm.attrs())
    return df


# --------------------------------------------------------------------------- tables


def _cell_ratings(
    data: pd.DataFrame,
    dv: str,
    profile: str,
    criterion: str,
    criteria: tuple[str, ...] | list[str] | None,
) -> tuple[pd.DataFrame, dict[str, int]]:
    """Non-missing ratings as ``criterion, profile, y`` and the criterion order.

    Criteria not in ``criteria`` sort after the listed ones (default order: natural
    sort of the names).
    """
    for col in (dv, profile, criterion):
        if col not in data.columns:
            raise InputError(f"responses table: missing column {col!r}")
    crit = data[criterion].astype(str).to_numpy()
    d = pd.DataFrame(
        {
            "criterion": crit,
            "profile": data[profile].to_numpy(),
            "y": _numeric_column(data, dv, "rating"),
        }
    ).dropna(subset=["y"])
    if criteria is None:
        criteria = tuple(sorted(pd.unique(crit), key=natural_key))
    return d, {str(c): i for i, c in enumerate(criteria)}


def _sorted_cells(out: pd.DataFrame, rank: dict[str, int], columns: list[str]) -> pd.DataFrame:
    """Rows by criterion order, then profile; only ``columns``."""
    key = out["criterion"].map(rank).fillna(len(rank))
    out = out.assign(_r=key).sort_values(["_r", "profile"], kind="stable")
    return out[columns].reset_index(drop=True)


def descriptives(
    data: pd.DataFrame,
    dv: str = "rating",
    profile: str = "profile",
    criterion: str = "criterion",
    criteria: tuple[str, ...] | list[str] | None = None,
) -> pd.DataFrame:
    """Descriptive statistics per criterion × profile (non-missing ratings).

    Parameters
    ----------
    data : pandas.DataFrame
        Tidy ratings.
    dv, profile, criterion : str
        Rating, profile and criterion columns.
    criteria : sequence of str, optional
        Row order of the criteria (default: natural sort of the names).

    Returns
    -------
    pandas.DataFrame
        ``criterion, profile, n, mean, sd, sem, median`` (``sd`` with ddof 1,
        ``sem = sd/√n``), sorted by criterion order then profile.
    """
    d, rank = _cell_ratings(data, dv, profile, criterion, criteria)
    g = d.groupby(["criterion", "profile"], sort=False)["y"]
    out = g.agg(n="count", mean="mean", sd="std", median="median").reset_index()
    out["sem"] = out["sd"] / np.sqrt(out["n"])
    out["n"] = out["n"].astype(int)
    return _sorted_cells(out, rank, DESCRIPTIVES_COLUMNS)


def normality(
    data: pd.DataFrame,
    dv: str = "rating",
    profile: str = "profile",
    criterion: str = "criterion",
    criteria: tuple[str, ...] | list[str] | None = None,
) -> pd.DataFrame:
    """Shapiro–Wilk test per criterion × profile.

    A cell with fewer than 3 ratings or with constant ratings gives ``W = p = NaN``
    and a :class:`UserWarning` (the test is undefined there).

    Parameters
    ----------
    data : pandas.DataFrame
        Tidy ratings, one row per subject × cell × criterion.
    dv, profile, criterion : str
        Rating, profile (cell) and criterion columns.
    criteria : sequence of str, optional
        Criterion order (default: natural sort of the names).

    Returns
    -------
    pandas.DataFrame
        ``criterion, profile, W, p``, sorted by criterion order then profile.
    """
    d, rank = _cell_ratings(data, dv, profile, criterion, criteria)
    rows = []
    for (crit, prof), y in d.groupby(["criterion", "profile"], sort=False)["y"]:
        v = y.to_numpy()
        if len(v) < 3 or np.ptp(v) == 0:
            warnings.warn(
                f"Shapiro-Wilk undefined for criterion {crit!r}, profile {prof}: "
                f"{'fewer than 3 ratings' if len(v) < 3 else 'all ratings equal'}; W, p = NaN",
                UserWarning,
                stacklevel=2,
            )
            w, p = np.nan, np.nan
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # N > 5000 accuracy note
                res = sps.shapiro(v)
            w, p = float(res.statistic), float(res.pvalue)
        rows.append((crit, prof, w, p))
    return _sorted_cells(pd.DataFrame(rows, columns=NORMALITY_COLUMNS), rank, NORMALITY_COLUMNS)


def _effect_table(
    rm: RMData, kind: str, columns: list[str], source: dict[str, str] | None = None
) -> pd.DataFrame:
    """One row per criterion × within effect of :func:`core.univariate_rm` results.

    ``columns`` starts with ``criterion, effect``; the others are result keys, renamed
    through ``source`` (column → key) where they differ.
    """
    source = source or {}
    n, a, b, c = rm.Y.shape
    mats = core.effect_matrices(a, b, kind)
    Yc = np.moveaxis(rm.Y, -1, 0)  # (c, n, a, b)
    uni = [
        (name, core.univariate_rm(core.transform_scores(Yc, mats[key])))
        for key, name in zip(core.EFFECT_KEYS, rm.effects, strict=True)
    ]
    rows = [
        {"criterion": crit, "effect": name, **{k: r[source.get(k, k)][ci] for k in columns[2:]}}
        for ci, crit in enumerate(rm.criteria)
        for name, r in uni
    ]
    return _finish(pd.DataFrame(rows, columns=columns), rm)


def sphericity(
    data: pd.DataFrame | RMData,
    dv: str = "rating",
    within: tuple[str, str] | list[str] = ("A", "B"),
    subject: str = "subject",
    criterion: str = "criterion",
    kind: str = "polynomial",
    **prepare_kw: Any,
) -> pd.DataFrame:
    """Mauchly's test of sphericity and ε estimates per criterion × within effect.

    Parameters
    ----------
    data : pandas.DataFrame or RMData
        Tidy ratings (one row per subject × cell × criterion, pivoted by
        :func:`prepare_rm`) or an already prepared :class:`RMData`.
    dv : str
        Rating column (scale points, e.g. 1–5).
    within : pair of str
        The two within-subject factor columns (numeric levels in their units, e.g.
        m/s² and m/s³).
    subject, criterion : str
        Subject and criterion columns.
    kind : {"polynomial", "helmert"}
        Orthonormal contrasts of the within effects (the tests do not depend on the
        choice; SPSS's default is polynomial).
    **prepare_kw
        ``levels`` and ``criteria`` orders passed to :func:`prepare_rm`.

    Returns
    -------
    pandas.DataFrame
        ``criterion, effect, W, chi2, df, p, eps_gg, eps_hf, eps_lb`` with
        ``chi2 = −((n−1) − (2q²+q+2)/(6q))·ln W``, ``df = q(q+1)/2 − 1``; a two-level
        effect has ``W = 1, df = 0, p = NaN`` and all ε = 1. Rows: criteria in order,
        effects A, B, A:B.
    """
    rm = _as_rm(data, dv=dv, within=within, subject=subject, criterion=criterion, **prepare_kw)
    mauchly = {k: f"mauchly_{k}" for k in ("W", "chi2", "df", "p")}
    df = _effect_table(rm, kind, SPHERICITY_COLUMNS, mauchly)
    df["df"] = df["df"].astype(int)
    return df


def rm_anova(
    data: pd.DataFrame | RMData,
    dv: str = "rating",
    within: tuple[str, str] | list[str] = ("A", "B"),
    subject: str = "subject",
    criterion: str = "criterion",
    kind: str = "polynomial",
    **prepare_kw: Any,
) -> pd.DataFrame:
    """Two-way univariate RM ANOVA (type III, balanced) per criterion.

    Each effect is tested against its own effect × subject error term, as SPSS's
    *Tests of Within-Subjects Effects* and ``car::Anova(..., type = 3)``.

    Parameters
    ----------
    data : pandas.DataFrame or RMData
        Tidy ratings (one row per subject × cell × criterion, pivoted by
        :func:`prepare_rm`) or an already prepared :class:`RMData`.
    dv : str
        Rating column (scale points, e.g. 1–5).
    within : pair of str
        The two within-subject factor columns (numeric levels in their units, e.g.
        m/s² and m/s³).
    subject, criterion : str
        Subject and criterion columns.
    kind : {"polynomial", "helmert"}
        Orthonormal contrasts of the within effects (the tests do not depend on the
        choice; SPSS's default is polynomial).
    **prepare_kw
        ``levels`` and ``criteria`` orders passed to :func:`prepare_rm`.

    Returns
    -------
    pandas.DataFrame
        ``criterion, effect, ss, df1, df2, ms, F, p, p_gg, p_hf, eps_gg, eps_hf,
        partial_eta_sq``; ``p_gg``/``p_hf`` use ``ε·df1, ε·df2``; ``partial_eta_sq =
        ss/(ss + ss_error)``. Rows: criteria in order, effects A, B, A:B.
    """
    rm = _as_rm(data, dv=dv, within=within, subject=subject, criterion=criterion, **prepare_kw)
    return _effect_table(rm, kind, ANOVA_COLUMNS)


def rm_manova(
    data: pd.DataFrame | RMData,
    dv: str = "rating",
    within: tuple[str, str] | list[str] = ("A", "B"),
    subject: str = "subject",
    criterion: str = "criterion",
    kind: str = "polynomial",
    **prepare_kw: Any,
) -> pd.DataFrame:
    """Doubly-multivariate RM MANOVA over all criteria, per within effect.

    Each criterion's subject scores are transformed with the effect's orthonormal
    contrasts (main effect: average over the other factor, then ``k − 1``
    contrasts; interaction: the product contrasts), the criteria are stacked and
    the mean vector is tested against zero (SPSS *Multivariate Tests* of a
    doubly-multivariate GLM; the thesis's Tables 3.3, 3.12, 3.17).

    Parameters
    ----------
    data : pandas.DataFrame or RMData
        Tidy ratings (one row per subject × cell × criterion, pivoted by
        :func:`prepare_rm`) or an already prepared :class:`RMData`.
    dv : str
        Rating column (scale points, e.g. 1–5).
    within : pair of str
        The two within-subject factor columns (numeric levels in their units, e.g.
        m/s² and m/s³).
    subject, criterion : str
        Subject and criterion columns.
    kind : {"polynomial", "helmert"}
        Orthonormal contrasts of the within effects (the tests do not depend on the
        choice; SPSS's default is polynomial).
    **prepare_kw
        ``levels`` and ``criteria`` orders passed to :func:`prepare_rm`.

    Returns
    -------
    pandas.DataFrame
        ``effect, statistic, value, F, df1, df2, p, partial_eta_sq, note`` with
        ``statistic`` in ``pillai, wilks, hotelling, roy``. ``note`` is empty, or
        says why the row is NaN (``q·c`` transformed variables ≥ ``n`` subjects, or
        a singular covariance matrix).
    """
    rm = _as_rm(data, dv=dv, within=within, subject=subject, criterion=criterion, **prepare_kw)
    man = core.manova_effects(rm.Y, kind)
    rows = []
    for key, name in zip(core.EFFECT_KEYS, rm.effects, strict=True):
        r = man[key]
        status = int(r["status"])
        p_vars = int(r["df1"])
        if status == 1:
            note = (
                f"not estimable: {p_vars} transformed variables >= {rm.n} subjects "
                f"(needs at least {p_vars + 1})"
            )
        elif status == 2:
            note = "not estimable: covariance matrix of the transformed variables is singular"
        else:
            note = ""
        for stat in _STATISTICS:
            rows.append(
                {
                    "effect": name,
                    "statistic": stat,
                    "value": float(r[stat]),
                    "F": float(r["F"]),
                    "df1": float(r["df1"]),
                    "df2": float(r["df2"]),
                    "p": float(r["p"]),
                    "partial_eta_sq": float(r["partial_eta_sq"]),
                    "note": note,
                }
            )
    return _finish(pd.DataFrame(rows, columns=MANOVA_COLUMNS), rm)


def pairwise_tests(
    data: pd.DataFrame | RMData,
    dv: str = "rating",
    within: tuple[str, str] | list[str] = ("A", "B"),
    subject: str = "subject",
    criterion: str = "criterion",
    alpha: float = 0.05,
    **prepare_kw: Any,
) -> pd.DataFrame:
    """Bonferroni pairwise comparisons of marginal means per criterion and factor.

    SPSS ``EMMEANS TABLES(factor) COMPARE ADJ(BONFERRONI)`` for a within factor:
    paired t-tests on each subject's marginal means (averaged over the other
    factor), ``df = n − 1``, ``p_bonf = min(1, p_unc × number of pairs)``,
    Bonferroni-adjusted ``1 − alpha`` confidence intervals of the difference.

    Parameters
    ----------
    data : pandas.DataFrame or RMData
        Tidy ratings (one row per subject × cell × criterion, pivoted by
        :func:`prepare_rm`) or an already prepared :class:`RMData`.
    dv : str
        Rating column (scale points, e.g. 1–5).
    within : pair of str
        The two within-subject factor columns (numeric levels in their units, e.g.
        m/s² and m/s³).
    subject, criterion : str
        Subject and criterion columns.
    alpha : float
        Family-wise level of the Bonferroni confidence intervals, in (0, 1).
    **prepare_kw
        ``levels`` and ``criteria`` orders passed to :func:`prepare_rm`.

    Returns
    -------
    pandas.DataFrame
        ``criterion, factor, level_a, level_b, mean_diff, se, t, df, p_unc, p_bonf,
        ci_low, ci_high``; ``mean_diff`` = mean at ``level_a`` minus mean at
        ``level_b``, ``level_a`` < ``level_b`` in level order. Rows: criteria in
        order, factor A then B, pairs lexicographic.
    """
    if not 0.0 < alpha < 1.0:
        raise InputError(f"alpha must be in (0, 1), got {alpha}")
    rm = _as_rm(data, dv=dv, within=within, subject=subject, criterion=criterion, **prepare_kw)
    Yc = np.moveaxis(rm.Y, -1, 0)  # (c, n, a, b)
    rows = []
    results = []
    for fi, (fac, axis) in enumerate(((rm.factors[0], -1), (rm.factors[1], -2))):
        results.append((fi, fac, core.pairwise_marginal(Yc.mean(axis=axis), alpha)))
    for ci, crit in enumerate(rm.criteria):
        for fi, fac, r in results:
            lev = rm.levels[fi]
            for pi, (i, j) in enumerate(r["pairs"]):
                rows.append(
                    {
                        "criterion": crit,
                        "factor": fac,
                        "level_a": lev[i],
                        "level_b": lev[j],
                        **{k: float(r[k][ci, pi]) for k in PAIRWISE_COLUMNS[4:]},
                    }
                )
    df = pd.DataFrame(rows, columns=PAIRWISE_COLUMNS)
    df["df"] = df["df"].astype(int)
    return _finish(df, rm)
