"""Validation of objectivation models against held-out profiles (thesis Table 3.8).

For each validation profile and criterion the observed share of high ratings
``P_E = k / n`` is compared with the model prediction ``P_R`` at the profile's
predictor values; ``P_E`` carries a Wilson score interval, and ``P_R`` is
flagged when it lies outside it. Profiles outside the predictor range the model
was fitted on are flagged as extrapolated (the thesis's profile 1, mean jerk
3 m/s^3, tests extrapolation).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy import stats

from psychodrive.errors import InputError, PsychodriveError
from psychodrive.models import ModelSet

__all__ = ["VALIDATION_COLUMNS", "wilson_interval", "validate_model", "validate_study"]

#: Columns of the validation table (after the predictor columns).
VALIDATION_COLUMNS = [
    "profile",
    "criterion",
    "n",
    "n_high",
    "p_observed",
    "ci_low",
    "ci_high",
    "p_model",
    "within_ci",
    "extrapolated",
]


def wilson_interval(
    k: np.ndarray | int, n: np.ndarray | int, level: float = 0.95
) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion.

    ``(p̂ + z²/2n ± z·sqrt(p̂(1-p̂)/n + z²/4n²)) / (1 + z²/n)`` with ``p̂ = k/n``
    and ``z`` the ``(1 + level)/2`` normal quantile (Wilson 1927).

    Parameters
    ----------
    k : int or ndarray
        Successes (high ratings).
    n : int or ndarray
        Trials (ratings); must be positive.
    level : float
        Confidence level.

    Returns
    -------
    low, high : ndarray
        Interval bounds (0-1).
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    if np.any(n <= 0) or np.any(k < 0) or np.any(k > n):
        raise ValueError("wilson_interval needs 0 <= k <= n and n > 0")
    z = stats.norm.ppf(0.5 + level / 2.0)
    p = k / n
    denom = 1.0 + z**2 / n
    centre = (p + z**2 / (2.0 * n)) / denom
    half = z * np.sqrt(p * (1.0 - p) / n + z**2 / (4.0 * n**2)) / denom
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


def validate_model(
    model: ModelSet,
    responses: pd.DataFrame,
    high: tuple[int, ...] | None = None,
    *,
    level: float = 0.95,
    where: str = "validation responses",
) -> pd.DataFrame:
    """Table 3.8 style comparison of observed and predicted high-rating shares.

    Parameters
    ----------
    model : ModelSet
    responses : DataFrame
        Tidy responses with ``profile, criterion, rating`` and a column per model
        predictor (factor or covariate of the validation study).
    high : tuple of int, optional
        Ratings counted as high (default: the model's rule).
    level : float
        Confidence level of the Wilson intervals.

    Returns
    -------
    DataFrame
        The predictor columns, then :data:`VALIDATION_COLUMNS`; one row per
        profile × criterion common to model and data.
    """
    high = tuple(model.high if high is None else high)
    preds = list(model.predictor_names)
    missing = [c for c in ["profile", "criterion", "rating", *preds] if c not in responses.columns]
    if missing:
        raise InputError(
            f"{where}: missing column(s) {missing}; the validation profiles must give the "
            f"model predictors {preds} as factors or covariates"
        )
    df = responses[responses["rating"].notna()]
    crits = [c for c in model.criterion_names if c in set(df["criterion"])]
    if not crits:
        raise PsychodriveError(
            f"{where}: no criterion in common with model {model.name!r} "
            f"(model: {list(model.criterion_names)}, data: {sorted(set(df['criterion']))})"
        )
    only_model = [c for c in model.criterion_names if c not in crits]
    only_data = sorted(set(df["criterion"]) - set(model.criterion_names))
    if only_model or only_data:
        # criteria of one side only were dropped silently (review: a model without comfort,
        # or with 'Komfort', validated two criteria of three, exit 0)
        warnings.warn(
            f"{where}: validated criteria {crits}; "
            + (
                f"model {model.name!r} also has {only_model} (no ratings here)"
                if only_model
                else ""
            )
            + ("; " if only_model and only_data else "")
            + (f"the data also rate {only_data} (not in the model)" if only_data else ""),
            stacklevel=2,
        )
    rows = []
    for (prof, crit), g in df[df["criterion"].isin(crits)].groupby(
        ["profile", "criterion"], sort=False
    ):
        x = g[preds].apply(pd.to_numeric, errors="coerce").astype(float)
        if not np.isfinite(x.to_numpy()).all():
            bad = [p for p in preds if not np.isfinite(x[p].to_numpy()).all()]
            raise InputError(f"{where}: profile {prof} has no finite value of predictor(s) {bad}")
        if (x.nunique() > 1).any():
            raise InputError(f"{where}: profile {prof} has more than one value of a predictor")
        rating = g["rating"].astype(int)
        rows.append(
            {
                **{p: float(x[p].iloc[0]) for p in preds},
                "profile": int(prof),
                "criterion": crit,
                "n": int(len(g)),
                "n_high": int(rating.isin(high).sum()),
            }
        )
    out = pd.DataFrame(rows)
    out["criterion"] = pd.Categorical(out["criterion"], categories=crits, ordered=True)
    out = out.sort_values(["profile", "criterion"]).reset_index(drop=True)
    out["criterion"] = out["criterion"].astype(str)
    out["p_observed"] = out["n_high"] / out["n"]
    lo, hi = wilson_interval(out["n_high"].to_numpy(), out["n"].to_numpy(), level)
    out["ci_low"], out["ci_high"] = lo, hi
    out["p_model"] = model.predict_rows(out)
    out["within_ci"] = (out["p_model"] >= out["ci_low"]) & (out["p_model"] <= out["ci_high"])
    out["extrapolated"] = model.outside_range(out[preds].to_numpy(dtype=float))
    return out[[*preds, *VALIDATION_COLUMNS]]


def validate_study(model: ModelSet, study, *, level: float = 0.95) -> pd.DataFrame:
    """:func:`validate_model` on a validation study's ingested responses.

    Parameters
    ----------
    model : ModelSet
        The objectivation models to check.
    study : Study
        A study whose profiles give the model's predictors (as factors or covariates, in
        the model's units) and whose scale and high ratings are the model's.
    level : float
        Confidence level of the Wilson intervals of the observed shares, in (0, 1).

    Returns
    -------
    DataFrame
        As :func:`validate_model`: per profile × criterion the predicted and observed
        share of high ratings.

    Raises
    ------
    InputError
        Predictors the profiles lack, a scale or high-rating mismatch, or no ratings.
    """
    # the predictor values of the validation profiles come from study.toml, not from the
    # ratings file (README review: a missing predictor was blamed on responses.csv)
    given = {*study.factor_names, *study.covariate_names}
    lacking = [c for c in model.predictor_names if c not in given]
    if lacking:
        raise InputError(
            f"{study.path / 'study.toml'}: the validation profiles give {sorted(given)}, not "
            f"the predictor(s) {lacking} of model {model.name!r}; add them to the profiles as "
            "factors or covariates (values per [[profiles]] entry)"
        )
    # the model's P is the share of *its* high ratings: a 1..7 model with high 6-7 against
    # a 1..5 study's 4-5 compared two different things, exit 0 (review)
    m_scale, s_scale = tuple(model.scale), (study.scale.min, study.scale.max)
    if m_scale != s_scale or tuple(model.high) != tuple(study.scale.high):
        raise InputError(
            f"{study.path / 'study.toml'}: the study rates {s_scale[0]}..{s_scale[1]} with "
            f"high = {list(study.scale.high)}, model {model.name!r} predicts high = "
            f"{list(model.high)} of {m_scale[0]}..{m_scale[1]}: its probabilities are not "
            "shares of this study's high ratings"
        )
    responses = study.load_responses()
    if responses["rating"].notna().sum() == 0:
        raise InputError(f"{study.responses_path}: no ratings ingested; nothing to validate")
    return validate_model(
        model, responses, tuple(study.scale.high), level=level, where=str(study.responses_path)
    )
