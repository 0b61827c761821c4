"""Evaluation difference thresholds (EDTs) from Bonferroni pairwise comparisons.

The EDT is the stimulus change needed for a significantly different evaluation
(thesis section 3.4, Table 3.20). The thesis reads it off the pairwise tables of a
three-level factor; :func:`edt_table` generalises that reading to ``k`` levels:

For each interval between adjacent levels ``x_i`` and ``x_{i+1}`` (a *stimulus
region*) consider every tested pair ``(x_j, x_k)`` with ``j <= i < k`` (a span
covering the region):

* the EDT there is **greater** than the largest span ``x_k − x_j`` whose pair is
  *not* significant (``edt_lower``);
* it is **at most** the smallest span whose pair *is* significant (``edt_upper``).

A pair is significant when ``p_bonf < alpha``. Adjacent regions with equal bounds
are merged into one row (``region_low`` … ``region_high``; a row spanning every
level is the thesis's "between all levels"). The ``text`` column reads
``"> L and <= U"``, ``"<= U"``, ``"> L"``, or ``"no significant difference"``
when no pair of that factor and criterion is significant at all.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from psychodrive.errors import InputError, shown

__all__ = [
    "EDT_COLUMNS",
    "edt_table",
    "edt_from_csv",
    "parse_p",
    "read_pairwise_csv",
    "format_bound_text",
    "same_bound",
]

EDT_COLUMNS = [
    "factor",
    "criterion",
    "region_low",
    "region_high",
    "edt_lower",
    "edt_upper",
    "text",
]
REQUIRED = ["criterion", "factor", "level_a", "level_b", "p_bonf"]
#: Value used for a p-value written as ``<0.001`` (midpoint of the open interval).
P_BELOW_0001 = 0.0005


def parse_p(value: object) -> float:
    """Read a p-value cell: a number, or ``<0.001`` (→ 0.0005; generally ``<x`` → x/2).

    Raises
    ------
    ValueError
        Not a number in [0, 1] and not of the form ``<x``.
    """
    if isinstance(value, int | float | np.floating | np.integer):
        p = float(value)
    else:
        s = str(value).strip().replace(" ", "")
        if s.startswith("<"):
            bound = float(s[1:])
            p = P_BELOW_0001 if math.isclose(bound, 0.001) else bound / 2.0
        else:
            p = float(s)
    if not (0.0 <= p <= 1.0) and not math.isnan(p):
        raise ValueError(f"p-value {value!r} is outside [0, 1]")
    return p


def _num(x: float) -> str:
    """Short number for the EDT text (10 significant digits, no trailing zeros)."""
    return f"{float(f'{x:.10g}'):g}"


def format_bound_text(lower: float, upper: float, any_significant: bool = True) -> str:
    """Human-readable EDT range from its bounds (NaN = no bound).

    Parameters
    ----------
    lower, upper : float
        ``edt_lower`` (EDT > lower) and ``edt_upper`` (EDT <= upper) [factor unit].
    any_significant : bool
        Whether any pair of this factor × criterion is significant.
    """
    has_lo, has_up = not math.isnan(lower), not math.isnan(upper)
    if has_lo and has_up:
        text = f"> {_num(lower)} and <= {_num(upper)}"
        if lower >= upper:
            text += " (inconsistent: a wider span is not significant)"
        return text
    if has_up:
        return f"<= {_num(upper)}"
    if not any_significant:
        return "no significant difference"
    if has_lo:
        return f"> {_num(lower)}"
    return "not tested"


def same_bound(x: float, y: float) -> bool:
    """Two EDT bounds [factor unit] are equal: both unbounded (NaN) or equal to 1e-9 relative."""
    x, y = float(x), float(y)
    return (math.isnan(x) and math.isnan(y)) or math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12)


def _one_group(levels: np.ndarray, pairs: pd.DataFrame, alpha: float) -> list[dict]:
    """EDT rows for one factor × criterion (pairs: level_a, level_b, p_bonf)."""
    lo = np.minimum(pairs["level_a"].to_numpy(float), pairs["level_b"].to_numpy(float))
    hi = np.maximum(pairs["level_a"].to_numpy(float), pairs["level_b"].to_numpy(float))
    p = pairs["p_bonf"].to_numpy(float)
    sig = p < alpha  # NaN p counts as not significant
    span = np.array([float(f"{h - l_:.12g}") for l_, h in zip(lo, hi, strict=True)])
    regions = []
    for i in range(len(levels) - 1):
        x0, x1 = levels[i], levels[i + 1]
        cover = (lo <= x0 + 1e-12) & (hi >= x1 - 1e-12)
        ns = cover & ~sig
        ss = cover & sig
        lower = float(span[ns].max()) if ns.any() else math.nan
        upper = float(span[ss].min()) if ss.any() else math.nan
        regions.append([x0, x1, lower, upper])
    merged: list[list[float]] = []
    for r in regions:
        if merged and same_bound(merged[-1][2], r[2]) and same_bound(merged[-1][3], r[3]):
            merged[-1][1] = r[1]
        else:
            merged.append(list(r))
    any_sig = bool(sig.any())
    return [
        {
            "region_low": r[0],
            "region_high": r[1],
            "edt_lower": r[2],
            "edt_upper": r[3],
            "text": format_bound_text(r[2], r[3], any_sig),
        }
        for r in merged
    ]


def edt_table(pairwise: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """EDT ranges per factor × criterion × stimulus region from a pairwise table.

    Parameters
    ----------
    pairwise : pandas.DataFrame
        At least ``criterion, factor, level_a, level_b, p_bonf`` (as written by
        :func:`psychodrive.stats.pairwise_tests`); ``p_bonf`` may hold strings such
        as ``"<0.001"`` (read as 0.0005).
    alpha : float
        Significance level (``p_bonf < alpha`` is significant).

    Returns
    -------
    pandas.DataFrame
        ``factor, criterion, region_low, region_high, edt_lower, edt_upper, text``
        [bounds in the factor's unit]; grouped by factor, then criterion (each in
        order of first appearance), regions by level.

    Raises
    ------
    InputError
        Missing columns, unreadable levels or p-values.

    Examples
    --------
    >>> pw = pd.DataFrame({"criterion": "sportiness", "factor": "max_acceleration",
    ...     "level_a": [2.5, 2.5, 3.0], "level_b": [3.0, 3.5, 3.5],
    ...     "p_bonf": [0.002, "<0.001", 0.216]})
    >>> edt_table(pw)["text"].tolist()
    ['<= 0.5', '> 0.5 and <= 1']
    """
    if not 0.0 < alpha < 1.0:
        raise InputError(f"alpha must be in (0, 1), got {alpha}")
    missing = [c for c in REQUIRED if c not in pairwise.columns]
    if missing:
        raise InputError(
            f"pairwise table: missing column(s) {missing}; expected at least {REQUIRED}"
        )
    from psychodrive._read import row_label  # rows as the CSV readers count them

    df = pairwise[REQUIRED].copy()
    for col in ("level_a", "level_b"):
        vals = pd.to_numeric(df[col], errors="coerce").astype(float)
        # inf (or 1e400) made EDT bounds "> inf and <= 1" (fuzz review)
        bad = ~np.isfinite(vals.to_numpy())
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"pairwise table {row_label(pairwise, i)}: column {col!r} = "
                f"{shown(df[col].iloc[i])} is not a numeric level (a finite number)"
            )
        df[col] = vals.astype(float)
    ps = []
    for i, v in enumerate(df["p_bonf"].tolist()):
        try:
            ps.append(
                math.nan if (v is None or (isinstance(v, float) and math.isnan(v))) else parse_p(v)
            )
        except ValueError as exc:
            raise InputError(
                f"pairwise table {row_label(pairwise, i)}: column 'p_bonf' = {shown(v)} is not "
                "a p-value (a number in [0, 1] or '<0.001')"
            ) from exc
        # a bound "<x" (read by parse_p) says p < alpha only when x <= alpha ("<0.05" at
        # alpha 0.01, or "<0.001" at 0.0001, was read as x/2 and decided; review)
        t = str(v).strip().replace(" ", "") if isinstance(v, str) else ""
        if t.startswith("<") and float(t[1:]) > alpha:
            raise InputError(
                f"pairwise table {row_label(pairwise, i)}: column 'p_bonf' = "
                f"{shown(v)} does not say whether p < alpha = {alpha:g}; give the exact p-value"
            )
    df["p_bonf"] = ps
    df["factor"] = df["factor"].astype(str)
    df["criterion"] = df["criterion"].astype(str)
    # one row per pair: a repeated pair (either order) made one p-value decide twice
    lo = np.minimum(df["level_a"], df["level_b"])
    hi = np.maximum(df["level_a"], df["level_b"])
    same = (lo == hi).to_numpy()
    if same.any():  # "3 vs 3" displaced the real pair and changed the EDT (review finding)
        i = int(np.flatnonzero(same)[0])
        raise InputError(
            f"pairwise table {row_label(pairwise, i)}: level_a = level_b = "
            f"{df['level_a'].iloc[i]:g}; a pairwise comparison needs two different levels"
        )
    key = pd.DataFrame({"f": df["factor"], "c": df["criterion"], "lo": lo, "hi": hi})
    dup = key.duplicated(keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise InputError(
            f"pairwise table {row_label(pairwise, i)}: the pair {df['level_a'].iloc[i]:g} / "
            f"{df['level_b'].iloc[i]:g} of {df['factor'].iloc[i]!r}, {df['criterion'].iloc[i]!r} "
            "is listed twice"
        )
    fac_rank = {f: i for i, f in enumerate(pd.unique(df["factor"]))}
    crit_rank = {c: i for i, c in enumerate(pd.unique(df["criterion"]))}
    groups = sorted(
        df.groupby(["factor", "criterion"], sort=False),
        key=lambda kv: (fac_rank[kv[0][0]], crit_rank[kv[0][1]]),
    )
    rows = []
    for (fac, crit), g in groups:
        levels = np.unique(np.concatenate([g["level_a"].to_numpy(), g["level_b"].to_numpy()]))
        for r in _one_group(levels, g, alpha):
            rows.append({"factor": fac, "criterion": crit, **r})
    return pd.DataFrame(rows, columns=EDT_COLUMNS)


def missing_pairs(pairwise: pd.DataFrame) -> list[str]:
    """The level pairs a pairwise table lacks, per factor × criterion (``"'f', 'c': 2.5 /
    3.5"``): :func:`edt_table` bounds the regions from the pairs given, so a lacking pair
    leaves its region's bound to the neighbouring pairs (the ``edt`` command says so)."""
    out = []
    df = pairwise.copy()
    for col in ("level_a", "level_b"):
        df[col] = pd.to_numeric(df[col], errors="coerce")
    for (fac, crit), g in df.groupby(["factor", "criterion"], sort=False):
        levels = np.unique(np.concatenate([g["level_a"].to_numpy(), g["level_b"].to_numpy()]))
        lo, hi = np.minimum(g.level_a, g.level_b), np.maximum(g.level_a, g.level_b)
        have = set(zip(lo, hi, strict=True))
        gone = [
            f"{a:g} / {b:g}" for k, a in enumerate(levels) for b in levels[k + 1 :]
            if (a, b) not in have
        ]  # fmt: skip
        if gone:
            out.append(f"{fac!r}, {crit!r}: {', '.join(gone)}")
    return out


def read_pairwise_csv(path: str | Path) -> pd.DataFrame:
    """Read a pairwise table CSV (``p_bonf`` kept as text so ``<0.001`` survives).

    Raises
    ------
    InputError
        File missing or not a CSV with the required columns.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "no such file"
        raise InputError(f"{path}: {what} (expected a pairwise-comparison CSV file)")
    from psychodrive._read import read_csv_table

    df = read_csv_table(
        path,
        "pairwise-comparison CSV",
        number_columns=("level_a", "level_b", "p_bonf", "mean_diff", "ci_low", "ci_high"),
        dtype={"p_bonf": str, "criterion": str, "factor": str},
    )
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing}; expected at least {REQUIRED}")
    if df.empty:
        raise InputError(f"{path}: no pairwise comparisons (the table has no data rows)")
    return df


def edt_from_csv(
    path: str | Path, alpha: float = 0.05, pairwise: pd.DataFrame | None = None
) -> pd.DataFrame:
    """:func:`edt_table` of a pairwise CSV file; errors name the file.

    Parameters
    ----------
    path : path
        A pairwise-comparisons CSV as ``psychodrive analyze`` writes it.
    alpha : float
        Significance level of the Bonferroni-adjusted p values.
    pairwise : DataFrame, optional
        The file's table when the caller has already read it (:func:`read_pairwise_csv`).

    Returns
    -------
    DataFrame
        :data:`EDT_COLUMNS`, as :func:`edt_table`.
    """
    df = read_pairwise_csv(path) if pairwise is None else pairwise
    try:
        return edt_table(df, alpha)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc
