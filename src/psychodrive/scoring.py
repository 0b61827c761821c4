"""Scoring drive-offs with objectivation models (thesis Section 5.1.2, Table 5.2).

Any table of drive-offs with predictor columns (drive-off metric names such as
``max_acceleration_mps2`` and ``mean_jerk_mps3``, or the study factor names
``max_acceleration`` and ``mean_jerk``) is scored with a model set: one column
``p_<criterion>`` per criterion (probability of a high rating, 0-1), the
evaluation ``region`` (``A`` = sporty ∧ comfortable ∧ ¬jerky, see
:mod:`psychodrive.regions`) and an ``extrapolated`` flag for drive-offs outside
the predictor range the model was fitted on. Other columns pass through.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from psychodrive._io import atomic_write_csv
from psychodrive._read import row_label
from psychodrive.errors import InputError
from psychodrive.errors import shown as shown_value
from psychodrive.models import ModelSet, Predictor, load_model
from psychodrive.regions import classify

__all__ = ["SCORE_COLUMNS", "predictor_values", "score_table", "score_file"]

SCORE_COLUMNS = ("region", "extrapolated")
#: Largest predictor magnitude a table may give (a drive-off's acceleration in m/s^2 or
#: jerk in m/s^3 is far below; larger values overflow the linear predictor).
MAX_PREDICTOR_ABS = 1.0e6


def _columns_of(predictor: Predictor) -> tuple[str, ...]:
    """The columns a predictor is read from: its metric column, then its name."""
    return tuple(dict.fromkeys((predictor.column, predictor.name)))


def predictor_values(
    df: pd.DataFrame, model: ModelSet, *, where: str = "metrics table"
) -> pd.DataFrame:
    """The model's predictor values from a drive-off table.

    Each predictor is read from its metric column (``mean_jerk_mps3``) or, if
    absent, its name (``mean_jerk``). If both are present they must agree.

    Returns
    -------
    DataFrame
        One float column per predictor *name*, index of ``df``.

    Raises
    ------
    InputError
        Missing column, ambiguous columns, or a non-numeric / non-finite value
        (naming the row and column).
    """
    out = {}
    for p in model.predictors:
        cands = [c for c in _columns_of(p) if c in df.columns]
        if not cands:
            raise InputError(
                f"{where}: no column {p.column!r} (or {p.name!r}) for predictor {p.name!r} "
                f"[{p.unit}] of model {model.name!r}; columns are {list(df.columns)}"
            )
        vals = []
        for c in cands:
            v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                cell = df[c].iloc[i]
                shown = (
                    "an empty cell"
                    if pd.isna(cell) or (isinstance(cell, str) and not cell.strip())
                    else shown_value(cell.item() if hasattr(cell, "item") else cell)
                )
                raise InputError(
                    f"{where}: {row_label(df, i)}, column {c!r}: expected a "
                    f"finite number [{p.unit}], got {shown}"
                )
            huge = np.abs(v) > MAX_PREDICTOR_ABS
            if huge.any():
                # 1e308 overflowed the linear predictor (numpy's RuntimeWarning, and an
                # inf - inf NaN for slopes of both signs; review)
                i = int(np.flatnonzero(huge)[0])
                raise InputError(
                    f"{where}: {row_label(df, i)}, column {c!r}: "
                    f"{v[i]:g} [{p.unit}] is beyond any drive-off (|value| at most "
                    f"{MAX_PREDICTOR_ABS:g})"
                )
            vals.append(v)
        if len(vals) == 2 and not np.allclose(vals[0], vals[1], rtol=1e-9, atol=1e-12):
            i = int(np.flatnonzero(~np.isclose(vals[0], vals[1], rtol=1e-9, atol=1e-12))[0])
            raise InputError(
                f"{where}: columns {cands[0]!r} and {cands[1]!r} both give predictor {p.name!r} "
                f"but disagree in {row_label(df, i)}; keep one of them"
            )
        out[p.name] = vals[0]
    return pd.DataFrame(out, index=df.index)


def score_table(
    df: pd.DataFrame,
    model: ModelSet | str | os.PathLike[str] = "published",
    *,
    where: str = "metrics table",
) -> pd.DataFrame:
    """Score drive-offs with a model set.

    Parameters
    ----------
    df : DataFrame
        Drive-offs, one per row, with the model's predictor columns (e.g.
        ``max_acceleration_mps2`` [m/s^2], ``mean_jerk_mps3`` [m/s^3]).
    model : ModelSet, "published" or path
        The model set (anything :func:`psychodrive.models.load_model` accepts).

    Returns
    -------
    DataFrame
        ``df`` with ``p_<criterion>`` (0-1) per criterion, ``region`` and
        ``extrapolated`` appended (existing columns of those names are replaced and
        listed in ``attrs["replaced"]``); ``attrs["model_warnings"]`` holds
        :meth:`~psychodrive.models.ModelSet.unestimated_warnings`.
    """
    model = load_model(model)
    x = predictor_values(df, model, where=where)
    probs = model.predict(x)
    drop = [c for c in [*probs.columns, *SCORE_COLUMNS] if c in df.columns]
    out = df.drop(columns=drop).copy()
    for c in probs.columns:
        out[c] = probs[c].to_numpy()
    out["region"] = classify(probs, model.criterion_names).to_numpy()
    out["extrapolated"] = model.outside_range(x.to_numpy())
    out.attrs["replaced"] = drop
    out.attrs["model_warnings"] = model.unestimated_warnings()
    return out


def score_file(
    metrics_csv: str | os.PathLike[str],
    model: ModelSet | str | os.PathLike[str] = "published",
    out: str | os.PathLike[str] | None = None,
) -> pd.DataFrame:
    """Score a CSV table of drive-offs; write the result atomically to ``out`` if given.

    Parameters
    ----------
    metrics_csv : path
        One row per drive-off with the model's predictor columns (e.g.
        ``max_acceleration_mps2`` [m/s²], ``mean_jerk_mps3`` [m/s³], as ``driveoff-sim
        metrics`` writes them).
    model : ModelSet, "published" or path
        The objectivation models (a model JSON file or the thesis's published models).
    out : path, optional
        Where to write the scored table (CSV; refused if it is one of the inputs or a
        file of another kind).

    Returns
    -------
    DataFrame
        As :func:`score_table`: the input columns, ``p_<criterion>`` (probability of a
        high rating, 0-1) per criterion, ``region`` and ``extrapolated``.

    Raises
    ------
    InputError
        A missing file, a missing or non-numeric predictor cell (naming file, row and
        column), a table without rows, or an unusable ``out``.
    """
    from psychodrive._io import check_out_file
    from psychodrive._read import read_csv_table

    path = Path(metrics_csv)
    if not path.exists():
        raise InputError(f"metrics file {path} does not exist")
    if out is not None:
        models = (model,) if isinstance(model, str | os.PathLike) and Path(model).exists() else ()
        check_out_file(
            out,
            "--out",
            inputs=(path, *models),
            expect_columns=SCORE_COLUMNS,
            command="psychodrive score",
        )
    # literal "nan"/"NA" cells are kept as text, so that errors quote them (they read as
    # "an empty cell"); pd.to_numeric below still parses every number
    model = load_model(model)
    numbers = [c for p in model.predictors for c in _columns_of(p)]
    df = read_csv_table(path, "metrics file", number_columns=numbers, keep_default_na=False)
    if df.empty:
        raise InputError(f"{path}: no drive-offs (the table has no data rows)")
    scored = score_table(df, model, where=str(path))
    if out is not None:
        atomic_write_csv(out, scored)
    return scored
