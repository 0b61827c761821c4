"""Objectivation: logistic models of the probability of a high rating.

Implements thesis Sections 2.4.3 and 3.1.3: ratings are dichotomised with the
study's ``[scale] high`` rule (study 1: 1-3 → 0, 4-5 → 1) and, per criterion, a
binary logistic regression ``P = 1 / (1 + exp(-z))``, ``z = b0 + Σ bi·xi``
(Eq. 2.2) is fitted by maximum likelihood (statsmodels ``Logit``, Newton's
method) on the predictors the study declares (``[objectivation] predictors``).

The rows of a study are repeated measures (study 1: 23 subjects × 9 profiles =
207 rows), not independent observations, so both the ordinary (model-based,
inverse Fisher information) and the subject-clustered (cluster-robust, CRV1
sandwich) standard errors are reported; z, p and confidence intervals use the
clustered ones by default. The clustered covariance is statsmodels'
``cov_type="cluster"``::

    V = c · H⁻¹ (Σ_g s_g s_gᵀ) H⁻¹,   c = G/(G-1) · (N-1)/(N-K)

with ``H`` the Hessian of the negative log-likelihood (``Xᵀ diag(p(1-p)) X``),
``s_g = Σ_{i∈g} x_i (y_i - p_i)`` the score summed over subject ``g``, ``G``
subjects, ``N`` rows and ``K`` coefficients (statsmodels' default small-sample
factor, the CR1 factor of linear regression; with G/(G-1) alone, as some packages
use for maximum-likelihood models, study 1's clustered SEs would be 0.5 % smaller).

Out-of-sample quality is estimated by leave-one-subject-out cross-validation
(pooled log-loss and AUC of the held-out predictions). (Quasi-)separation, for
which the maximum-likelihood estimate does not exist, is detected exactly with
a linear programme (Konis 2007) and reported as a warning.

With ``kind="ordinal"`` a proportional-odds model on the full rating scale
(statsmodels ``OrderedModel``, logit link) is fitted instead and ``P(high)`` is
derived from it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy import optimize, stats

from psychodrive import __version__
from psychodrive.errors import InputError, PsychodriveError
from psychodrive.models import (
    CriterionModel,
    ModelSet,
    Predictor,
    logistic,
    metric_column_for,
)

if TYPE_CHECKING:
    from psychodrive.study import Study

__all__ = [
    "COEFFICIENT_COLUMNS",
    "FIT_COLUMNS",
    "FitResult",
    "objectivation_data",
    "fit_models",
    "fit_study",
    "cv_progress",
    "auc_score",
    "log_loss",
    "hosmer_lemeshow",
    "separation_direction",
    "default_model_path",
    "analysis_extras",
    "profile_predictions",
    "compare_ordinal_binary",
]

#: Columns of ``tables/logistic.csv`` (one row per criterion × term).
COEFFICIENT_COLUMNS = [
    "criterion",
    "term",
    "estimate",
    "se",
    "se_cluster",
    "z",
    "p",
    "ci_low",
    "ci_high",
    "odds_ratio",
    "odds_ratio_ci_low",
    "odds_ratio_ci_high",
    "wald",
    "p_wald",
]

#: Columns of ``tables/logistic_fit.csv`` (one row per criterion).
FIT_COLUMNS = [
    "criterion",
    "kind",
    "n_rows",
    "n_subjects",
    "n_high",
    "log_likelihood",
    "null_log_likelihood",
    "mcfadden_r2",
    "neg2_log_likelihood",
    "cox_snell_r2",
    "nagelkerke_r2",
    "aic",
    "bic",
    "auc",
    "brier",
    "accuracy",
    "sensitivity",
    "specificity",
    "hosmer_lemeshow_chi2",
    "hosmer_lemeshow_df",
    "hosmer_lemeshow_p",
    "hosmer_lemeshow_groups",
    "cv_log_loss",
    "cv_auc",
    "separation",
    "converged",
]

_PROB_EPS = 1e-15


@dataclass(frozen=True)
class FitResult:
    """Result of fitting the objectivation models of one study.

    Attributes
    ----------
    model : ModelSet
        The fitted models (write with :func:`psychodrive.models.save_model`).
    coefficients : DataFrame
        Columns :data:`COEFFICIENT_COLUMNS`; ``z``, ``p`` and the CIs use the
        standard error named by ``se_type``.
    statistics : DataFrame
        Columns :data:`FIT_COLUMNS`.
    warnings : list of str
        Separation, convergence and similar warnings, one sentence each.
    se_type : {"cluster", "ordinary"}
        Which standard error the z, p and CI columns use.
    """

    model: ModelSet
    coefficients: pd.DataFrame
    statistics: pd.DataFrame
    warnings: list[str] = field(default_factory=list)
    se_type: str = "cluster"


# ------------------------------------------------------------------ metrics


def auc_score(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U / (n1·n0), ties count one half).

    Probabilities are compared after rounding to 12 decimals.

    Returns NaN when ``y`` holds only one class.
    """
    y = np.asarray(y, dtype=bool)
    p = np.asarray(p, dtype=float)
    n1 = int(y.sum())
    n0 = y.size - n1
    if n1 == 0 or n0 == 0:
        return math.nan
    # probabilities equal to 1e-12 are ties (refits of identical profiles differ
    # only by floating-point noise)
    ranks = stats.rankdata(np.round(p, 12))
    return float((ranks[y].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


def hosmer_lemeshow(y: np.ndarray, p: np.ndarray, groups: int = 10) -> dict[str, float]:
    """Hosmer–Lemeshow goodness-of-fit test on the "deciles of risk", as SPSS forms them.

    Rows are sorted by predicted probability and cut into ``groups`` groups of about equal
    size; rows with the same probability (the same profile) stay in one group (the one in
    which the last of them falls), and a design with at most ``groups`` distinct
    probabilities has one group per probability.
    ``HL = Σ_g (O_g − E_g)² / (E_g (1 − E_g / n_g))`` with ``O_g`` the observed and
    ``E_g = Σ p`` the expected number of high ratings of group ``g``; χ² with ``g − 2``
    degrees of freedom. The test assumes independent rows: with repeated ratings of the
    same subjects it rejects too often, so read it as descriptive there.

    Parameters
    ----------
    y : numpy.ndarray
        Observed outcomes (0/1).
    p : numpy.ndarray
        Predicted probabilities of 1, in (0, 1).
    groups : int
        Target number of groups (10: deciles).

    Returns
    -------
    dict
        ``chi2``, ``df``, ``p``, ``groups`` (number of groups formed); NaN statistics when
        fewer than 3 groups can be formed.
    """
    y = np.asarray(y, dtype=float)
    p = np.asarray(p, dtype=float)
    n = y.size
    key = np.round(p, 12)  # refits of identical profiles differ by floating-point noise
    values, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    if values.size <= groups:
        label = np.arange(values.size)
    else:
        # a block of equal probabilities joins the decile in which its last row falls
        target = n / groups
        label = np.minimum(np.ceil(np.cumsum(counts) / target - 1e-9).astype(int) - 1, groups - 1)
    lab = label[inverse]
    _, lab = np.unique(lab, return_inverse=True)
    n_g = np.bincount(lab).astype(float)
    o_g = np.bincount(lab, weights=y)
    e_g = np.bincount(lab, weights=p)
    k = n_g.size
    den = e_g * (1.0 - e_g / n_g)
    # fewer than 3 groups, or a group predicted at exactly 0 or 1 (a diverging fit)
    if k < 3 or not (den > 0).all():
        return {"chi2": math.nan, "df": math.nan, "p": math.nan, "groups": float(k)}
    chi2 = float(np.sum((o_g - e_g) ** 2 / den))
    return {
        "chi2": chi2,
        "df": float(k - 2),
        "p": float(stats.chi2.sf(chi2, k - 2)),
        "groups": float(k),
    }


def log_loss(y: np.ndarray, p: np.ndarray) -> float:
    """Mean negative Bernoulli log-likelihood [nats per row], ``p`` clipped to 1e-15."""
    y = np.asarray(y, dtype=float)
    p = np.clip(np.asarray(p, dtype=float), _PROB_EPS, 1.0 - _PROB_EPS)
    return float(-np.mean(y * np.log(p) + (1.0 - y) * np.log1p(-p)))


def separation_direction(y: np.ndarray, X: np.ndarray, tol: float = 1e-7) -> np.ndarray | None:
    """A direction ``b`` that (quasi-)separates the outcomes, or ``None``.

    Solves the linear programme ``max Σ_i s_i x_iᵀb`` subject to ``s_i x_iᵀb ≥ 0``
    for all rows and ``-1 ≤ b ≤ 1``, with ``s_i = 2 y_i - 1`` (Konis 2007). A
    positive optimum means the likelihood keeps rising along ``b`` and the
    maximum-likelihood estimate does not exist (complete or quasi-complete
    separation).

    Parameters
    ----------
    y : ndarray
        Binary outcomes ``(n,)``.
    X : ndarray
        Design matrix ``(n, k)`` including the constant column.
    """
    s = 2.0 * np.asarray(y, dtype=float) - 1.0
    A = s[:, None] * np.asarray(X, dtype=float)
    scale = np.maximum(np.abs(A).max(axis=0), 1e-300)
    As = A / scale  # column scaling keeps the LP well conditioned
    res = optimize.linprog(
        c=-As.sum(axis=0),
        A_ub=-As,
        b_ub=np.zeros(len(As)),
        bounds=[(-1.0, 1.0)] * As.shape[1],
        method="highs",
    )
    if res.status != 0 or -res.fun <= tol * len(As):
        return None
    return res.x / scale


# ------------------------------------------------------------------ data


def objectivation_data(
    responses: pd.DataFrame,
    predictors: Sequence[str],
    high: Sequence[int],
    *,
    where: str = "responses",
) -> pd.DataFrame:
    """Tidy design table of the logistic fits.

    Parameters
    ----------
    responses : DataFrame
        Canonical tidy responses (``subject, profile, criterion, rating`` and one
        column per factor/covariate).
    predictors : sequence of str
        Predictor column names (factor or covariate names).
    high : sequence of int
        Ratings counted as high.
    where : str
        Name of the data source for error messages.

    Returns
    -------
    DataFrame
        ``subject, profile, criterion, rating, high`` (0/1) and the predictor
        columns; rows with a missing rating are dropped.
    """
    need = ["subject", "profile", "criterion", "rating", *predictors]
    missing = [c for c in need if c not in responses.columns]
    if missing:
        raise InputError(f"{where}: missing column(s) {missing} needed for the objectivation fit")
    df = responses.loc[responses["rating"].notna(), need].copy()
    df["rating"] = df["rating"].astype("int64")
    for p in predictors:
        vals = pd.to_numeric(df[p], errors="coerce")
        bad = ~np.isfinite(vals.to_numpy(dtype=float))
        if bad.any():
            prof = df.loc[bad, "profile"].iloc[0]
            raise InputError(
                f"{where}: predictor {p!r} has no finite value for profile {prof} "
                f"(declare it as a factor level or a profile covariate)"
            )
        df[p] = vals.astype(float)
    df["high"] = df["rating"].isin(list(high)).astype("int64")
    df["subject"] = df["subject"].astype(str)
    return df.reset_index(drop=True)


# ------------------------------------------------------------------ fitting


def _logit_fit(y: np.ndarray, X: np.ndarray, groups: np.ndarray):
    from statsmodels.discrete.discrete_model import Logit

    model = Logit(y, X)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = model.fit(method="newton", maxiter=100, disp=0)
            res_c = model.fit(
                method="newton",
                maxiter=100,
                disp=0,
                cov_type="cluster",
                cov_kwds={"groups": groups},
            )
        except np.linalg.LinAlgError as exc:
            raise InputError(f"logistic fit failed: singular information matrix ({exc})") from None
    converged = bool(res.mle_retvals.get("converged", True))
    # non-convergence is reported from mle_retvals by the caller; statsmodels' own
    # ConvergenceWarning ("... Check mle_retvals") would only repeat it
    msgs = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    return res, res_c, converged, msgs


#: Receiver of the cross-validation's progress: ``callback(label, done, total)`` after
#: each leave-one-subject-out refit (set by :func:`cv_progress`).
_CV_PROGRESS: ContextVar[Callable[[str, int, int], None] | None] = ContextVar(
    "psychodrive_cv_progress", default=None
)


@contextmanager
def cv_progress(callback: Callable[[str, int, int], None]) -> Iterator[None]:
    """Report the leave-one-subject-out refits of the fits run inside the block.

    Parameters
    ----------
    callback : callable
        ``callback(label, done, total)``: ``label`` names the criterion (and model kind),
        ``done`` of ``total`` refits (one per subject) are finished. Called once with
        ``done = 0`` before the first refit of a criterion.
    """
    token = _CV_PROGRESS.set(callback)
    try:
        yield
    finally:
        _CV_PROGRESS.reset(token)


def _cv_ticker(label: str, total: int) -> Callable[[], None]:
    """A function to call after each refit (reports to the :func:`cv_progress` callback)."""
    cb = _CV_PROGRESS.get()
    if cb is None:
        return lambda: None
    done = 0
    cb(label, 0, total)

    def tick() -> None:
        nonlocal done
        done += 1
        cb(label, done, total)

    return tick


#: A training fold's largest |linear predictor| above which its refit is checked for
#: separation (P = 3e-7; a fit that did not converge is checked too).
_LOSO_SEPARATION_CHECK = 15.0


def _loso_predictions(
    y: np.ndarray, X: np.ndarray, groups: np.ndarray, label: str = ""
) -> tuple[np.ndarray, int]:
    """Held-out probabilities of leave-one-subject-out refits (NaN where a refit fails or
    its training fold is (quasi-)separated) and the number of separated folds.

    A separated fold has no maximum-likelihood estimate: its "fit" is the last Newton
    iterate, whose held-out probabilities depend on the iteration limit (review: one such
    fold gave a held-out P(high) of 2.8e-10, 44 % of the whole cv_log_loss).
    """
    from statsmodels.discrete.discrete_model import Logit

    separated = 0

    def held_out(test: np.ndarray) -> np.ndarray | None:
        nonlocal separated
        train = ~test
        if y[train].min() == y[train].max():
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = Logit(y[train], X[train]).fit(method="newton", maxiter=100, disp=0)
            except (np.linalg.LinAlgError, ValueError):
                return None
        params = np.asarray(res.params, dtype=float)
        suspicious = not res.mle_retvals.get("converged", True) or (
            np.abs(X[train] @ params).max() > _LOSO_SEPARATION_CHECK
        )
        if suspicious and separation_direction(y[train], X[train]) is not None:
            separated += 1
            return None
        return logistic(X[test] @ params)

    pred = _loso(groups, len(y), held_out, label)
    return pred, separated


def _loso(
    groups: np.ndarray,
    n_rows: int,
    held_out: Callable[[np.ndarray], np.ndarray | None],
    label: str,
) -> np.ndarray:
    """Leave-one-subject-out loop: ``held_out(test_mask)`` gives the held-out values of one
    refit (``None``: the refit is skipped or failed, NaN); every refit is reported to the
    :func:`cv_progress` callback."""
    out = np.full(n_rows, np.nan)
    subjects = np.unique(groups)
    tick = _cv_ticker(label, len(subjects))
    for g in subjects:
        test = groups == g
        values = held_out(test)
        if values is not None:
            out[test] = values
        tick()
    return out


def _usable_cov(cov, crit: str, what: str, warn: list[str]) -> np.ndarray | None:
    """The covariance matrix, or ``None`` (with a warning) if it is numerically unusable."""
    cov = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
        warn.append(
            f"criterion {crit!r}: the {what} covariance is numerically singular; SEs unavailable"
        )
        return None
    return 0.5 * (cov + cov.T)


def _se(cov: np.ndarray | None, k: int) -> np.ndarray:
    return np.full(k, np.nan) if cov is None else np.sqrt(np.diag(cov))


def _cv_stats(y: np.ndarray, held_out: np.ndarray | None) -> dict[str, float]:
    """``cv_log_loss`` and ``cv_auc`` of held-out probabilities (NaN rows: failed refits;
    ``None``: cross-validation not run)."""
    if held_out is None or not np.isfinite(held_out).any():
        return {"cv_log_loss": math.nan, "cv_auc": math.nan}
    ok = np.isfinite(held_out)
    return {"cv_log_loss": log_loss(y[ok], held_out[ok]), "cv_auc": auc_score(y[ok], held_out[ok])}


def _coef_rows(
    criterion: str,
    predictors: Sequence[str],
    est: np.ndarray,
    cov: np.ndarray | None,
    cov_c: np.ndarray | None,
    se_type: str,
    level: float,
) -> list[dict]:
    """Coefficient table rows (terms ``intercept`` then the predictors); z, p and CIs
    from the clustered or the ordinary SE (``se_type``); ``wald``/``p_wald`` are SPSS's
    Wald χ² (1 df) on the ordinary SE whatever ``se_type`` is."""
    terms = ["intercept", *predictors]
    se, se_c = _se(cov, len(est)), _se(cov_c, len(est))
    used = se_c if se_type == "cluster" else se
    zq = stats.norm.ppf(0.5 + level / 2.0)
    rows = []
    for t, b, s, sc, su in zip(terms, est, se, se_c, used, strict=True):
        z = b / su if su > 0 else math.nan
        p = 2.0 * stats.norm.sf(abs(z)) if math.isfinite(z) else math.nan
        lo, hi = b - zq * su, b + zq * su
        with np.errstate(over="ignore"):
            odds = np.exp([b, lo, hi])
        # SPSS's "Variables in the Equation": Wald = (B / S.E.)² on 1 df, ordinary S.E.
        wald = (b / s) ** 2 if s > 0 else math.nan
        p_wald = float(stats.chi2.sf(wald, 1)) if math.isfinite(wald) else math.nan
        rows.append(
            {
                "criterion": criterion,
                "term": t,
                "estimate": float(b),
                "se": float(s),
                "se_cluster": float(sc),
                "z": float(z),
                "p": float(p),
                "ci_low": float(lo),
                "ci_high": float(hi),
                "odds_ratio": float(odds[0]),
                "odds_ratio_ci_low": float(odds[1]),
                "odds_ratio_ci_high": float(odds[2]),
                "wald": float(wald),
                "p_wald": p_wald,
            }
        )
    return rows


def _fit_stats(
    y: np.ndarray, p: np.ndarray, llf: float, llnull: float, k: int, n_subj: int
) -> dict:
    n = len(y)
    # SPSS's pseudo-R²: Cox & Snell 1 − (L₀/L)^(2/n), Nagelkerke's rescaling to a maximum of 1
    cox_snell = -math.expm1(2.0 * (llnull - llf) / n)
    cs_max = -math.expm1(2.0 * llnull / n)
    hit = p >= 0.5  # SPSS's classification cut value .5
    pos = y == 1
    hl = hosmer_lemeshow(y, p)
    return {
        "n_rows": int(n),
        "n_subjects": int(n_subj),
        "n_high": int(y.sum()),
        "log_likelihood": float(llf),
        "null_log_likelihood": float(llnull),
        "mcfadden_r2": float(1.0 - llf / llnull) if llnull != 0 else math.nan,
        "neg2_log_likelihood": float(-2.0 * llf),
        "cox_snell_r2": float(cox_snell),
        "nagelkerke_r2": float(cox_snell / cs_max) if cs_max > 0 else math.nan,
        "aic": float(-2.0 * llf + 2.0 * k),
        "bic": float(-2.0 * llf + k * math.log(n)),
        "auc": auc_score(y, p),
        "brier": float(np.mean((p - y) ** 2)),
        "accuracy": float(np.mean(hit == pos)),
        "sensitivity": float(np.mean(hit[pos])) if pos.any() else math.nan,
        "specificity": float(np.mean(~hit[~pos])) if (~pos).any() else math.nan,
        "hosmer_lemeshow_chi2": hl["chi2"],
        "hosmer_lemeshow_df": hl["df"],
        "hosmer_lemeshow_p": hl["p"],
        "hosmer_lemeshow_groups": hl["groups"],
    }


def _check_rank(crit: str, X: np.ndarray, predictors: Sequence[str]) -> None:
    """Refuse collinear predictors (constant column included in ``X``)."""
    rank = int(np.linalg.matrix_rank(X))
    if rank < X.shape[1]:
        raise InputError(
            f"criterion {crit!r}: the predictors {list(predictors)} are collinear in the data "
            f"(design matrix rank {rank} < {X.shape[1]} terms); drop one of them"
        )


def _binary_criterion(
    crit: str,
    sub: pd.DataFrame,
    predictors: Sequence[str],
    se_type: str,
    level: float,
    cv: bool = True,
) -> tuple[CriterionModel, list[dict], dict, list[str]]:
    y = sub["high"].to_numpy(dtype=float)
    X = np.column_stack([np.ones(len(sub)), sub[list(predictors)].to_numpy(dtype=float)])
    groups = pd.factorize(sub["subject"])[0]
    n_subj = int(groups.max()) + 1
    warn: list[str] = []
    if y.min() == y.max():
        raise InputError(
            f"criterion {crit!r}: all {len(y)} ratings are {'high' if y[0] else 'low'}; "
            "a logistic model cannot be fitted"
        )
    _check_rank(crit, X, predictors)
    sep = separation_direction(y, X)
    if sep is not None:
        warn.append(
            f"criterion {crit!r}: the outcomes are (quasi-)separated by the predictors; "
            "the maximum-likelihood estimate does not exist: the coefficients are the last "
            "Newton iterate and no SEs, z, p or CIs are reported"
        )
    try:
        res, res_c, converged, msgs = _logit_fit(y, X, groups)
    except InputError as exc:
        raise InputError(f"criterion {crit!r}: {exc}") from None
    if not converged:
        warn.append(f"criterion {crit!r}: Newton iterations did not converge")
    warn.extend(f"criterion {crit!r}: {m}" for m in dict.fromkeys(msgs))
    if sep is None and n_subj <= X.shape[1]:
        # the cluster-robust covariance of G clusters has rank <= G - 1: with no more
        # subjects than coefficients its SEs, z, p and CIs are not usable (review: 2
        # subjects, 3 coefficients, p values written without comment)
        warn.append(
            f"criterion {crit!r}: {n_subj} subjects for {X.shape[1]} coefficients: the "
            "subject-clustered SEs (and z, p, CIs) rest on too few clusters; use the ordinary "
            "SE (Wald columns) with care too"
        )
    est = np.asarray(res.params, dtype=float)
    if sep is None:
        cov = _usable_cov(res.cov_params(), crit, "ordinary", warn)
        cov_c = _usable_cov(res_c.cov_params(), crit, "clustered", warn)
    else:
        # the Hessian of a diverging fit vanishes along the separating direction: its SEs
        # (1e-10 clustered, z = -1.8e9, p = 0 on a separated copy of study 1) mean nothing
        cov = cov_c = None
    p_hat = logistic(X @ est)
    st = _fit_stats(y, p_hat, float(res.llf), float(res.llnull), X.shape[1], n_subj)
    held, n_sep = _loso_predictions(y, X, groups, f"{crit} (binary)") if cv else (None, 0)
    if n_sep:
        warn.append(
            f"criterion {crit!r}: {n_sep} of {n_subj} leave-one-subject-out training folds "
            "are (quasi-)separated (no maximum-likelihood estimate without that subject); "
            "their held-out rows are left out of cv_log_loss and cv_auc"
        )
    st.update(_cv_stats(y, held))
    st["separation"] = sep is not None
    st["converged"] = converged
    if sep is not None:  # fitted probabilities of a diverging fit: no goodness-of-fit test
        for key in ("chi2", "df", "p"):
            st[f"hosmer_lemeshow_{key}"] = math.nan
    elif st["hosmer_lemeshow_groups"] < 3:
        # an empty HL cell needs its reason (stats review)
        warn.append(
            f"criterion {crit!r}: Hosmer-Lemeshow test undefined: the deciles of risk form "
            f"only {st['hosmer_lemeshow_groups']:g} group(s), it needs 3 (tied rows share a "
            "group, and a block of equal predicted probabilities spans most deciles)"
        )
    rows = _coef_rows(crit, predictors, est, cov, cov_c, se_type, level)
    cm = CriterionModel(
        crit, float(est[0]), tuple(float(v) for v in est[1:]), cov, cov_c, None, dict(st)
    )
    return cm, rows, st, warn


def _ordinal_criterion(
    crit: str,
    sub: pd.DataFrame,
    predictors: Sequence[str],
    high: Sequence[int],
    se_type: str,
    level: float,
    cv: bool = True,
) -> tuple[CriterionModel, list[dict], dict, list[str]]:
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    ratings = sub["rating"].to_numpy(dtype=int)
    labels = np.unique(ratings)
    low = [r for r in labels if r not in high]
    hi = [r for r in labels if r in high]
    if not low or not hi:
        raise InputError(
            f"criterion {crit!r}: all ratings are {'high' if hi else 'low'}; no model can be fitted"
        )
    if max(low) > min(hi):
        raise InputError(
            f"criterion {crit!r}: the high ratings {list(high)} are not the top of the scale; "
            "an ordinal model needs high = the upper ratings"
        )
    x = sub[list(predictors)].to_numpy(dtype=float)
    _check_rank(crit, np.column_stack([np.ones(len(x)), x]), predictors)
    groups = pd.factorize(sub["subject"])[0]
    n_subj = int(groups.max()) + 1
    k = len(predictors)
    warn: list[str] = []
    mod = OrderedModel(ratings, x, distr="logit")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = mod.fit(method="bfgs", maxiter=2000, disp=0)
        # same optimum, clustered covariance: start where the first fit ended
        res_c = mod.fit(
            start_params=res.params,
            method="bfgs",
            maxiter=2000,
            disp=0,
            cov_type="cluster",
            cov_kwds={"groups": groups},
        )
    converged = bool(res.mle_retvals.get("converged", True))
    if not converged:
        warn.append(f"criterion {crit!r}: BFGS did not converge for the ordinal model")
    params = np.asarray(res.params, dtype=float)
    beta = params[:k]
    thresholds, c = _ordinal_cut(mod, params, labels, high)
    # Jacobian of (intercept, β) = (-θ_c, β) with θ_c = t0 + Σ_{j<c} exp(t_j)
    J = np.zeros((k + 1, params.size))
    J[0, k] = -1.0
    for j in range(1, c + 1):
        J[0, k + j] = -math.exp(params[k + j])
    J[1:, :k] = np.eye(k)
    cov = _usable_cov(J @ np.asarray(res.cov_params()) @ J.T, crit, "ordinary", warn)
    cov_c = _usable_cov(J @ np.asarray(res_c.cov_params()) @ J.T, crit, "clustered", warn)
    est = np.concatenate([[-thresholds[c]], beta])
    p_hat = logistic(est[0] + x @ beta)
    y = np.isin(ratings, list(high)).astype(float)
    llnull = _ordinal_null_llf(ratings)
    st = _fit_stats(y, p_hat, float(res.llf), llnull, params.size, n_subj)
    st.update(
        _cv_stats(
            y,
            _ordinal_loso_p_high(ratings, x, groups, high, res.params, f"{crit} (ordinal)")
            if cv
            else None,
        )
    )
    st["separation"] = None  # not checked for ordinal fits
    # the Hosmer-Lemeshow df (g - 2) belong to a binary model fitted to these outcomes
    for key in ("chi2", "df", "p", "groups"):
        st[f"hosmer_lemeshow_{key}"] = math.nan
    st["converged"] = converged
    rows = _coef_rows(crit, predictors, est, cov, cov_c, se_type, level)
    cuts = tuple((int(r), float(t)) for r, t in zip(labels[:-1], thresholds, strict=True))
    cm = CriterionModel(
        crit, float(est[0]), tuple(float(v) for v in beta), cov, cov_c, cuts, dict(st)
    )
    return cm, rows, st, warn


def _ordinal_cut(
    mod, params: np.ndarray, labels: np.ndarray, high: Sequence[int]
) -> tuple[np.ndarray, int]:
    """Thresholds θ_1 < ... < θ_{K-1} of a fitted proportional-odds model and the
    index ``c`` of the cut between the highest low and the lowest high rating:
    P(rating >= lowest high) = F(x·β − θ_c), i.e. binary intercept −θ_c."""
    thresholds = np.asarray(mod.transform_threshold_params(params), dtype=float)[1:-1]
    low_max = max(r for r in labels if r not in high)
    return thresholds, int(np.searchsorted(labels, low_max))


def _ordinal_loso_p_high(
    ratings: np.ndarray,
    x: np.ndarray,
    groups: np.ndarray,
    high: Sequence[int],
    start: np.ndarray | None = None,
    label: str = "",
) -> np.ndarray:
    """Held-out P(high) of leave-one-subject-out proportional-odds refits (started at
    the full-data estimate ``start`` when the refit has the same rating categories)."""
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    def held_out(test: np.ndarray) -> np.ndarray | None:
        r = ratings[~test]
        labels = np.unique(r)
        low = [v for v in labels if v not in high]
        if not low or len(low) == len(labels):
            return None
        mod = OrderedModel(r, x[~test], distr="logit")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                same = start is not None and len(labels) == len(np.unique(ratings))
                res = mod.fit(
                    start_params=start if same else None, method="bfgs", maxiter=2000, disp=0
                )
            except (np.linalg.LinAlgError, ValueError):
                return None
        params = np.asarray(res.params, dtype=float)
        theta, c = _ordinal_cut(mod, params, labels, high)
        return logistic(x[test] @ params[: x.shape[1]] - theta[c])

    return _loso(groups, len(ratings), held_out, label)


def _ordinal_null_llf(ratings: np.ndarray) -> float:
    """Log-likelihood of the threshold-only ordinal model (category shares)."""
    _, counts = np.unique(ratings, return_counts=True)
    n = counts.sum()
    return float(np.sum(counts * np.log(counts / n)))


def fit_models(
    responses: pd.DataFrame,
    predictors: Sequence[str],
    *,
    high: Sequence[int] = (4, 5),
    scale: tuple[int, int] = (1, 5),
    criteria: Sequence[str] | None = None,
    units: dict[str, str] | None = None,
    name: str = "fitted",
    study: str | None = None,
    kind: str = "binary",
    se_type: str = "cluster",
    level: float = 0.95,
    cv: bool = True,
    where: str = "responses",
    synthetic: bool = False,
) -> FitResult:
    """Fit one logistic model per criterion on tidy responses.

    Parameters
    ----------
    responses : DataFrame
        Canonical tidy responses with predictor columns.
    predictors : sequence of str
        Predictor names (columns of ``responses``).
    high : sequence of int
        Ratings counted as high (thesis: 4 and 5).
    scale : tuple of int
        Rating scale ``(min, max)``.
    criteria : sequence of str, optional
        Criteria to fit, in order (default: as they appear).
    units : dict, optional
        Unit per predictor name (stored in the model file).
    name, study : str
        Model and study names stored in the model file.
    kind : {"binary", "ordinal"}
        Dichotomised logit or proportional-odds model.
    se_type : {"cluster", "ordinary"}
        Standard error used for z, p and confidence intervals.
    level : float
        Confidence level of the intervals.
    cv : bool
        Run the leave-one-subject-out cross-validation (binary fits; one refit
        per subject and criterion).
    where : str
        Name of the data source in error messages.
    synthetic : bool
        The ratings are synthetic: the model file records ``synthetic_data: true`` and
        its provenance says so, and reports built on it carry the label.

    Returns
    -------
    FitResult
    """
    if kind not in ("binary", "ordinal"):
        raise PsychodriveError(f"unknown model kind {kind!r}; expected 'binary' or 'ordinal'")
    if se_type not in ("cluster", "ordinary"):
        raise PsychodriveError(f"unknown se_type {se_type!r}; expected 'cluster' or 'ordinary'")
    if not predictors:
        raise PsychodriveError(f"{where}: no predictors given (declare [objectivation] predictors)")
    data = objectivation_data(responses, predictors, high, where=where)
    if data.empty:
        raise InputError(f"{where}: no ratings to fit")
    n_subj = int(data["subject"].nunique())
    if n_subj < 2:
        # every fit also computes the subject-clustered covariance (CRV1 scales by G/(G-1)):
        # a one-subject study ended in a ZeroDivisionError traceback (review)
        raise InputError(
            f"{where}: only {n_subj} subject(s) rated; a fit needs at least 2 (its standard "
            "errors are clustered by subject, its cross-validation leaves one subject out)"
        )
    crits = list(criteria) if criteria is not None else list(pd.unique(data["criterion"]))
    units = units or {}
    models: list[CriterionModel] = []
    coef_rows: list[dict] = []
    stat_rows: list[dict] = []
    warns: list[str] = []
    for crit in crits:
        sub = data[data["criterion"] == crit]
        if sub.empty:
            raise InputError(f"{where}: no ratings for criterion {crit!r}")
        if kind == "binary":
            cm, rows, st, w = _binary_criterion(crit, sub, predictors, se_type, level, cv)
        else:
            cm, rows, st, w = _ordinal_criterion(crit, sub, predictors, high, se_type, level, cv)
        models.append(cm)
        coef_rows.extend(rows)
        stat_rows.append({"criterion": crit, "kind": kind, **{k: st[k] for k in FIT_COLUMNS[2:]}})
        warns.extend(w)
    preds = tuple(
        Predictor(
            p,
            units.get(p, ""),
            metric_column_for(p),
            (float(data[p].min()), float(data[p].max())),
        )
        for p in predictors
    )
    provenance = (
        f"fitted by psychodrive {__version__} ({kind} logit, maximum likelihood; "
        f"high ratings {list(high)}; clustered covariance by subject, CRV1 with "
        f"G/(G-1)*(N-1)/(N-K) correction)"
        + (" on SYNTHETIC ratings (generated, not measured)" if synthetic else "")
    )
    model = ModelSet(
        name=name,
        kind=kind,
        predictors=preds,
        criteria=tuple(models),
        study=study,
        scale=(int(scale[0]), int(scale[1])),
        high=tuple(int(h) for h in high),
        provenance=provenance,
        n_rows=int(len(data[["subject", "profile"]].drop_duplicates())),
        n_subjects=int(data["subject"].nunique()),
        synthetic_data=bool(synthetic),
    )
    coefs = pd.DataFrame(coef_rows, columns=COEFFICIENT_COLUMNS)
    statistics = pd.DataFrame(stat_rows, columns=FIT_COLUMNS)
    return FitResult(model, coefs, statistics, warns, se_type)


def fit_study(
    study: Study, *, kind: str = "binary", se_type: str = "cluster", cv: bool = True
) -> FitResult:
    """Fit the objectivation models a study declares.

    Parameters
    ----------
    study : psychodrive.study.Study
        Study with ``[objectivation] predictors`` and ingested responses.
    kind : {"binary", "ordinal"}
    se_type : {"cluster", "ordinary"}
    cv : bool
        Run the leave-one-subject-out cross-validation (one refit per subject and
        criterion).

    Returns
    -------
    FitResult
    """
    if not study.predictors:
        raise PsychodriveError(
            f"{study.path / 'study.toml'}: the study declares no [objectivation] predictors"
        )
    responses = study.load_responses()
    if responses["rating"].notna().sum() == 0:
        raise InputError(f"{study.responses_path}: no ratings ingested; nothing to fit")
    units = {p: study.unit_of(p) for p in study.predictors}
    return fit_models(
        responses,
        study.predictors,
        high=study.scale.high,
        scale=(study.scale.min, study.scale.max),
        criteria=study.criterion_names,
        units=units,
        name=study.name,
        study=study.name,
        kind=kind,
        se_type=se_type,
        where=str(study.responses_path),
        synthetic=bool(study.synthetic),
        cv=cv,
    )


def default_model_path(study_name: str, kind: str = "binary", root: str | Path = "reports") -> Path:
    """Default model file: ``reports/<study>/models/objectivation.json``.

    Ordinal fits go to ``objectivation_ordinal.json`` so they never overwrite the
    binary model.
    """
    fname = "objectivation.json" if kind == "binary" else "objectivation_ordinal.json"
    return Path(root) / study_name / "models" / fname


def analysis_extras(study: Study, fit: FitResult | None = None) -> dict:
    """What ``psychodrive analyze`` adds for a study with predictors.

    ``fit`` is an already computed :func:`fit_study` result of the same study
    (the pipeline fits once for the model file and passes it on); by default the
    study is fitted here.

    Returns
    -------
    dict
        Empty for a study without ``[objectivation] predictors``; only
        ``objectivation_warnings`` (naming the reason) when the responses cannot
        be fitted (:class:`~psychodrive.errors.InputError` of :func:`fit_study`);
        otherwise ``logistic`` (:data:`COEFFICIENT_COLUMNS`), ``logistic_fit``
        (:data:`FIT_COLUMNS`), ``objectivation_warnings`` (list of str),
        ``model`` (the fitted :class:`~psychodrive.models.ModelSet`) and, when the
        study names a validation study that has responses, ``validation`` (the
        :func:`psychodrive.validation.validate_study` table of the fitted model).
    """
    if not study.predictors:
        return {}
    try:
        res = fit_study(study) if fit is None else fit
    except InputError as exc:
        # data that cannot carry a logistic model (e.g. every rating of a criterion
        # low) must not block the repeated-measures analysis of the same study
        return {"objectivation_warnings": [f"objectivation models not fitted: {exc}"]}
    out = {
        "logistic": res.coefficients,
        "logistic_fit": res.statistics,
        "objectivation_warnings": list(res.warnings),
        "model": res.model,
    }
    if study.validation:
        from psychodrive.study import load_study
        from psychodrive.validation import validate_study

        vdir = study.path.parent / study.validation
        if not (vdir / "study.toml").is_file():
            raise PsychodriveError(
                f"{study.path / 'study.toml'}: validation study {study.validation!r} not found "
                f"(expected {vdir / 'study.toml'})"
            )
        vstudy = load_study(vdir)
        if vstudy.responses_path.exists():
            import warnings

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                out["validation"] = validate_study(res.model, vstudy)
            out["objectivation_warnings"] += [str(w.message) for w in caught]
    return out


def profile_predictions(
    model: ModelSet, responses: pd.DataFrame, *, where: str = "responses"
) -> pd.DataFrame:
    """Observed share of high ratings and model P(high) per profile and criterion.

    Parameters
    ----------
    model : ModelSet
    responses : DataFrame
        Tidy responses with the model's predictor columns.

    Returns
    -------
    DataFrame
        ``profile``, the predictor columns, ``criterion``, ``n``, ``p_observed``, ``p_model``.
    """
    preds = list(model.predictor_names)
    data = objectivation_data(responses, preds, model.high, where=where)
    data = data[data["criterion"].isin(model.criterion_names)]
    g = data.groupby(["profile", "criterion"], sort=False)
    out = g[preds].first().join(g["high"].agg(n="size", p_observed="mean")).reset_index()
    out["criterion"] = pd.Categorical(
        out["criterion"], categories=list(model.criterion_names), ordered=True
    )
    out = out.sort_values(["profile", "criterion"]).reset_index(drop=True)
    out["criterion"] = out["criterion"].astype(str)
    out["p_model"] = model.predict_rows(out)
    return out[["profile", *preds, "criterion", "n", "p_observed", "p_model"]]


def compare_ordinal_binary(study: Study, ordinal: ModelSet) -> pd.DataFrame:
    """P(high) per profile from an ordinal fit next to the dichotomised (binary) fit.

    Returns
    -------
    DataFrame
        ``profile``, predictors, ``criterion``, ``n``, ``p_observed``,
        ``p_ordinal``, ``p_binary``.
    """
    responses = study.load_responses()
    # only the binary model's predictions are compared: no cross-validation refits (they
    # ran silently after the ordinal fit's, one per subject and criterion)
    binary = fit_study(study, kind="binary", cv=False).model
    out = profile_predictions(ordinal, responses, where=str(study.responses_path))
    out = out.rename(columns={"p_model": "p_ordinal"})
    out["p_binary"] = profile_predictions(binary, responses, where=str(study.responses_path))[
        "p_model"
    ]
    return out
