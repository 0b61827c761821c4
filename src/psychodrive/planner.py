"""Monte-Carlo study planner: power of the RM analysis as a function of subjects.

The thesis names its limitation: three levels per factor cannot pin the EDTs
down, "additional experiments are required". To plan that next study, this
module simulates many studies of a candidate size with the generator of
:mod:`psychodrive.synth`, analyses every simulated study with the statistics
core of the pipeline (:func:`psychodrive.stats.core.rm_batch`, vectorised over
simulated studies; the same code the per-study tables call) and reports

* per criterion × factor × level pair the probability that the Bonferroni
  pairwise comparison comes out significant (``kind = "pairwise"``);
* per criterion × factor the probability that at least one pair of the family
  is significant (``"familywise"``; under zero effects this is the family's
  false-positive rate, at most α by Bonferroni);
* per criterion × effect the probability of a significant RM ANOVA
  (sphericity assumed, ``"anova"``) and per effect of a significant Wilks
  MANOVA (``"manova"``, criterion ``"all"``);
* per criterion × factor × stimulus region the probability that the EDT bounds
  come out as in the reference study (``"edt"``; the reference is the analysis
  of the study's own responses).

Effects come either from a generator spec file (``--effects FILE``) or, by
default, from a model fitted to the study's own data (:func:`fit_spec`), so
planning the follow-up of a finished study is one command. A candidate design
with other levels (:func:`candidate_study`) takes the effects interpolated
between the tested levels (:func:`adapt_spec`).

Example
-------
>>> from psychodrive.study import load_study
>>> from psychodrive.planner import fit_spec, plan_study
>>> study = load_study("studies/study1_acc_jerk")  # doctest: +SKIP
>>> res = plan_study(study, fit_spec(study), [20, 40], sims=200)  # doctest: +SKIP
>>> res.power.query("kind == 'pairwise'").head()  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.special import ndtr

from psychodrive.edt import edt_table, same_bound
from psychodrive.errors import InputError, PsychodriveError, written_alike
from psychodrive.stats.core import rm_batch
from psychodrive.synth import (
    CriterionModel,
    DesignArrays,
    SynthSpec,
    check_spec_against_design,
    design_arrays,
    load_spec,
    simulate_latent,
    simulate_ratings,
)

__all__ = [
    "POWER_COLUMNS",
    "PlanResult",
    "parse_subjects",
    "fit_spec",
    "simulate_batch",
    "plan_study",
    "power_figure",
    "write_plan",
    "summary_lines",
    "load_effects",
    "parse_levels",
    "candidate_study",
    "adapt_spec",
]

#: Columns of ``power.csv`` (the first six are the interface of the issue).
POWER_COLUMNS = [
    "criterion",
    "factor",
    "level_a",
    "level_b",
    "n_subjects",
    "power",
    "kind",
    "reference",
    "mc_se",
]

_KIND_ORDER = ("pairwise", "edt", "familywise", "anova", "manova")
_CHUNK = 250  # simulated studies per vectorised batch (memory ~ chunk * n * 27 doubles)
#: Largest planned sample [subjects] and most subject counts of one plan
#: (``--subjects 10:1000000:1`` ran for hours; bad-input audit).
MAX_SUBJECTS = 10_000
MAX_SUBJECT_COUNTS = 1000


def parse_subjects(text: str) -> list[int]:
    """Parse a subject-count range ``START:STOP:STEP`` (inclusive), a list ``10,20`` or ``30``.

    Parameters
    ----------
    text : str

    Returns
    -------
    list of int
        Ascending, unique subject counts.

    Raises
    ------
    PsychodriveError
        When the text is malformed or a count is below 3.
    """
    msg = f"--subjects {text!r}: expected START:STOP:STEP (e.g. 10:60:5), a list 10,20,30 or one number"
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) == 2:
                parts.append(1)
            if len(parts) != 3:
                raise ValueError
            if parts[1] < parts[0]:  # a generic format error before (review)
                raise PsychodriveError(
                    f"--subjects {text!r}: STOP {parts[1]} lies below START {parts[0]}"
                )
            if parts[2] <= 0:
                raise PsychodriveError(
                    f"--subjects {text!r}: STEP must be positive, got {parts[2]}"
                )
            if (parts[1] - parts[0]) // parts[2] + 1 > MAX_SUBJECT_COUNTS:
                raise PsychodriveError(
                    f"--subjects {text!r}: at most {MAX_SUBJECT_COUNTS} subject counts per plan "
                    "(each is a Monte-Carlo run of --sims studies)"
                )
            values = list(range(parts[0], parts[1] + 1, parts[2]))
        else:
            items = text.split(",")
            if len(items) > 1 and any(not p.strip() for p in items):
                # "10,,20" dropped the empty item silently (review)
                raise PsychodriveError(
                    f"--subjects {text!r}: an empty item (a doubled or trailing comma?)"
                )
            values = [int(p) for p in items if p.strip()]
    except ValueError as exc:
        raise PsychodriveError(msg) from exc
    if not values:
        raise PsychodriveError(msg)
    if min(values) < 3:
        raise PsychodriveError(f"--subjects {text!r}: every subject count must be at least 3")
    if max(values) > MAX_SUBJECTS:
        raise PsychodriveError(
            f"--subjects {text!r}: at most {MAX_SUBJECTS} subjects (a driving-simulator study, "
            "not a survey)"
        )
    if len(set(values)) > MAX_SUBJECT_COUNTS:
        raise PsychodriveError(f"--subjects {text!r}: at most {MAX_SUBJECT_COUNTS} subject counts")
    return sorted(set(values))


# --------------------------------------------------------------------------- fitting


def _expected_rating(mu: np.ndarray, sd: np.ndarray, thr: np.ndarray, lo: int) -> np.ndarray:
    """E[rating] of N(mu, sd^2) cut at ``thr`` [rating]."""
    return lo + ndtr((mu[..., None] - thr) / sd[..., None]).sum(axis=-1)


def _invert_mean(
    target: np.ndarray, sd: np.ndarray, thr: np.ndarray, lo: int, hi: int
) -> np.ndarray:
    """Latent mean whose expected rating is ``target`` (vectorised bisection)."""
    t = np.clip(target, lo + 0.02, hi - 0.02)
    a = np.full_like(t, thr[0] - 6 * sd.max() - 1)
    b = np.full_like(t, thr[-1] + 6 * sd.max() + 1)
    for _ in range(60):
        m = 0.5 * (a + b)
        up = _expected_rating(m, sd, thr, lo) < t
        a = np.where(up, m, a)
        b = np.where(up, b, m)
    return 0.5 * (a + b)


@dataclass(frozen=True)
class _Moments:
    cell_mean: np.ndarray  # (P, C)
    subject_cov: np.ndarray  # (C, C) of subject intercepts (noise-corrected)
    slope_var: np.ndarray  # (F, C)
    resid_cov: np.ndarray  # (C, C)


def _moments(R: np.ndarray, X: np.ndarray) -> _Moments:
    """Rating-scale moments of complete data ``R`` (n, P, C) with centred slope design ``X`` (P, F)."""
    n, P, C = R.shape
    F = X.shape[1]
    cell = R.mean(axis=0)
    D = R - cell
    Z = np.column_stack([np.ones(P), X])  # (P, 1+F)
    ZtZi = np.linalg.inv(Z.T @ Z)
    coef = np.einsum("kp,spc->skc", ZtZi @ Z.T, D)  # (n, 1+F, C)
    resid = D - np.einsum("pk,skc->spc", Z, coef)
    dof = max((n - 1) * (P - 1 - F), 1)
    resid_cov = np.einsum("spc,spd->cd", resid, resid) / dof
    u = coef[:, 0, :]
    cov_u = np.cov(u, rowvar=False, ddof=1).reshape(C, C) - resid_cov * ZtZi[0, 0]
    slope_var = np.empty((F, C))
    for f in range(F):
        g = coef[:, 1 + f, :]
        slope_var[f] = g.var(axis=0, ddof=1) - np.diag(resid_cov) * ZtZi[1 + f, 1 + f]
    return _Moments(cell, cov_u, slope_var, resid_cov)


def _cov_to_sd_corr(cov: np.ndarray, floor: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (V * np.maximum(w, floor)) @ V.T
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    corr = 0.5 * (corr + corr.T)
    np.fill_diagonal(corr, 1.0)
    # shrink slightly towards the identity so the matrix stays positive definite
    corr = 0.98 * corr + 0.02 * np.eye(len(sd))
    return sd, corr


def _near_corr(r: np.ndarray) -> np.ndarray:
    """Nearest (clipped-eigenvalue) positive definite correlation matrix."""
    r = np.clip(0.5 * (r + r.T), -0.99, 0.99)
    np.fill_diagonal(r, 1.0)
    return _cov_to_sd_corr(r, floor=1e-3)[1]


def fit_spec(
    study: Any, responses: pd.DataFrame | None = None, iterations: int = 6, seed: int = 0
) -> SynthSpec:
    """Fit a generator spec to a study's data (the planner's ``--effects fitted``).

    A moment-matched ordinal-normal model: thresholds are fixed at the rating
    midpoints (so the latent scale is the rating scale); the latent cell means,
    the subjects' random-intercept covariance over criteria, the random-slope
    SD of each factor (per unit) and the drive-off error covariance are adjusted
    (simulated method of moments, ``iterations`` rounds with a large simulated
    sample) until data simulated from the model reproduce the observed cell
    means, intercept covariance, slope variances and residual covariance of the
    ratings. Only complete subjects are used (listwise, as the analysis).

    Parameters
    ----------
    study : Study
        A factorial two-factor study.
    responses : DataFrame or None
        Canonical responses; default ``study.load_responses()``.
    iterations : int
        Moment-matching rounds.
    seed : int
        Seed of the simulated sample used for moment matching.

    Returns
    -------
    SynthSpec
        With ``subjects`` = the number of complete subjects of the data.
    """
    if study.design != "factorial" or len(study.factors) != 2:
        raise PsychodriveError(
            f"{study.path / 'study.toml'}: the planner needs a two-factor factorial study"
        )
    Y, subjects, _ = study.wide_array(responses)
    n = len(subjects)
    if n < 3:
        raise PsychodriveError(
            f"{study.responses_path}: {n} complete subject(s); fitting effects needs at least 3 "
            "(ingest data, or give --effects FILE)"
        )
    d = design_arrays(study)
    fa, fb = study.factor_names
    ia, ib = d.level_index[fa], d.level_index[fb]
    R = Y[:, ia, ib, :]  # (n, P, C) in profile order
    X = np.column_stack([d.values[f] - d.values[f].mean() for f in (fa, fb)])
    obs = _moments(R, X)
    lo, hi = d.scale_min, d.scale_max
    thr = np.arange(lo, hi) + 0.5
    # start: rating-scale moments as latent parameters
    su, ru = _cov_to_sd_corr(obs.subject_cov)
    se, re_ = _cov_to_sd_corr(obs.resid_cov)
    sg = np.sqrt(np.maximum(obs.slope_var, 0.0))
    tot = np.sqrt(su**2 + se**2)
    mu = _invert_mean(obs.cell_mean, np.broadcast_to(tot, obs.cell_mean.shape), thr, lo, hi)
    n_big = 4000
    for it in range(iterations):
        spec = _spec_from_arrays(study, d, mu, su, ru, sg, se, re_, thr, n)
        rng = np.random.default_rng([seed, it])
        eta = simulate_latent(spec, d, n_big, rng)
        sim = _moments(simulate_ratings(spec, d, eta).astype(float), X)
        # additive updates on the mean and variance scale: the map from latent to
        # rating moments has slope ~1 away from the scale ends, so this converges
        mu = mu + (obs.cell_mean - sim.cell_mean)
        su = np.sqrt(np.maximum(su**2 + np.diag(obs.subject_cov) - np.diag(sim.subject_cov), 1e-4))
        se = np.sqrt(np.maximum(se**2 + np.diag(obs.resid_cov) - np.diag(sim.resid_cov), 1e-2))
        sg = np.sqrt(np.maximum(sg**2 + obs.slope_var - sim.slope_var, 0.0))
        # correlations likewise (rounding to ratings attenuates them)
        ru = _near_corr(
            ru + _cov_to_sd_corr(obs.subject_cov)[1] - _cov_to_sd_corr(sim.subject_cov)[1]
        )
        re_ = _near_corr(
            re_ + _cov_to_sd_corr(obs.resid_cov)[1] - _cov_to_sd_corr(sim.resid_cov)[1]
        )
    return _spec_from_arrays(study, d, mu, su, ru, sg, se, re_, thr, n)


def _spec_from_arrays(
    study: Any,
    d: DesignArrays,
    mu: np.ndarray,
    su: np.ndarray,
    ru: np.ndarray,
    sg: np.ndarray,
    se: np.ndarray,
    re_: np.ndarray,
    thr: np.ndarray,
    n: int,
) -> SynthSpec:
    """Build a spec with main effects + interaction decomposition of the cell means ``mu`` (P, C)."""
    fa, fb = study.factor_names
    a, b = d.n_levels[fa], d.n_levels[fb]
    ia, ib = d.level_index[fa], d.level_index[fb]
    crits = []
    for j, name in enumerate(study.criterion_names):
        T = np.zeros((a, b))
        T[ia, ib] = mu[:, j]
        g = T.mean()
        ea = T.mean(axis=1) - g
        eb = T.mean(axis=0) - g
        inter = T - g - ea[:, None] - eb[None, :]
        crits.append(
            CriterionModel(
                name=name,
                intercept=float(g),
                thresholds=tuple(float(t) for t in thr),
                subject_sd=float(su[j]),
                residual_sd=float(se[j]),
                effects={fa: tuple(map(float, ea)), fb: tuple(map(float, eb))},
                slopes={},
                random_slopes={f: float(sg[k, j]) for k, f in enumerate((fa, fb)) if sg[k, j] > 0},
                interaction=tuple(tuple(map(float, r)) for r in inter),
            )
        )
    return SynthSpec(
        subjects=n,
        seed=0,
        subject_format="S{:03d}",
        criteria=tuple(crits),
        subject_corr=ru,
        residual_corr=re_,
    )


# --------------------------------------------------------------------------- candidate designs


def parse_levels(items: Sequence[str], study: Any) -> dict[str, tuple[float, ...]]:
    """Parse ``--levels FACTOR=L1,L2,...`` options.

    Parameters
    ----------
    items : sequence of str
        One ``name=levels`` item per factor to change.
    study : Study
        The reference study (its factor names).

    Returns
    -------
    dict
        Factor name -> ascending candidate levels [factor unit].
    """
    out: dict[str, tuple[float, ...]] = {}
    for item in items:
        name, sep, vals = item.partition("=")
        name = name.strip()
        if not sep or name not in study.factor_names:
            raise PsychodriveError(
                f"--levels {item!r}: expected FACTOR=L1,L2,... with FACTOR one of {list(study.factor_names)}"
            )
        if name in out:  # the later one silently won
            raise PsychodriveError(
                f"--levels {item!r}: the levels of {name} are given twice (give each factor once)"
            )
        try:
            levels = tuple(float(v) for v in vals.split(","))
        except ValueError as exc:
            raise PsychodriveError(
                f"--levels {item!r}: levels must be numbers separated by commas"
            ) from exc
        if not all(math.isfinite(v) for v in levels):  # nan slipped through the ascending test
            raise PsychodriveError(f"--levels {item!r}: levels must be finite numbers")
        if len(levels) < 2 or any(b <= a for a, b in zip(levels, levels[1:], strict=False)):
            raise PsychodriveError(
                f"--levels {item!r}: expected at least two strictly ascending levels"
            )
        # the tables keep 10 significant digits: 7 and 7.00000000001 made two rows "7, 7"
        # and pairs "5, 7" twice with different powers (options review)
        alike = written_alike(list(levels), ".10g")
        if alike:
            text, which = next(iter(alike.items()))  # levels ascend: the first pair
            raise PsychodriveError(
                f"--levels {item!r}: {' and '.join(map(repr, which))} are both written as "
                f"{text} in the tables (10 significant digits); give levels that differ there"
            )
        out[name] = levels
    return out


def candidate_study(study: Any, levels: dict[str, tuple[float, ...]]) -> Any:
    """The study with other factor levels (full factorial, profiles numbered 1.., no covariates).

    Parameters
    ----------
    study : Study
    levels : dict
        Factor name -> new levels; factors not named keep theirs.

    Returns
    -------
    Study
        An in-memory study (``path`` unchanged; it has no responses of its own).
    """
    from psychodrive.study import Factor, Profile

    factors = tuple(
        Factor(f.name, f.unit, tuple(levels.get(f.name, f.levels))) for f in study.factors
    )
    fa, fb = factors
    profiles = []
    pid = 0
    for lb in fb.levels:
        for la in fa.levels:
            pid += 1
            profiles.append(Profile(pid, {fa.name: float(la), fb.name: float(lb)}, {}))
    return replace(study, factors=factors, profiles=tuple(profiles), name=f"{study.name}_candidate")


def adapt_spec(spec: SynthSpec, study: Any, candidate: Any) -> SynthSpec:
    """Carry a spec's effects over to a candidate design's levels.

    Per-level ``effects`` are interpolated linearly between the reference levels
    and the ``interaction`` table bilinearly (an assumption: the effect between
    two tested levels is linear); linear ``slopes`` and ``random_slopes`` are per
    unit and carry over (the intercept is shifted so that the latent mean at a
    given level stays the same; random slopes act around each design's mean
    level). Levels outside the reference range (with per-level effects),
    per-profile effects and slopes of covariates cannot be carried over and raise
    an error.

    Parameters
    ----------
    spec : SynthSpec
    study : Study
        The design the spec was made for.
    candidate : Study
        The design to simulate.

    Returns
    -------
    SynthSpec
    """
    old = {f.name: np.asarray(f.levels, float) for f in study.factors}
    new = {f.name: np.asarray(f.levels, float) for f in candidate.factors}
    for f in new:
        if new[f].min() < old[f].min() - 1e-9 or new[f].max() > old[f].max() + 1e-9:
            uses = any(f in c.effects or c.interaction is not None for c in spec.criteria)
            if uses:
                raise PsychodriveError(
                    f"--levels {f}: {new[f].tolist()} leaves the range {old[f].min():g}..{old[f].max():g} "
                    "of the per-level effects; give --effects FILE with linear slopes to extrapolate"
                )
    fa, fb = study.factor_names
    crits = []
    for c in spec.criteria:
        if c.profile_effects:
            raise PsychodriveError(
                f"criteria.{c.name}.profile_effects cannot be carried over to other levels"
            )
        bad = [k for k in (*c.slopes, *c.random_slopes) if k not in new]
        if bad:
            raise PsychodriveError(
                f"criteria.{c.name}: slopes of covariate {bad[0]!r} cannot be carried over to other levels"
            )
        effects = {
            f: tuple(np.interp(new[f], old[f], np.asarray(v, float))) for f, v in c.effects.items()
        }
        inter = None
        if c.interaction is not None:
            T = np.asarray(c.interaction, float)
            rows = np.array([np.interp(new[fb], old[fb], r) for r in T])  # (a_old, b_new)
            full = np.array(
                [np.interp(new[fa], old[fa], col) for col in rows.T]
            ).T  # (a_new, b_new)
            inter = tuple(tuple(map(float, r)) for r in full)
        # slopes act on the predictor centred on the design's mean level: keep the
        # latent means at given levels unchanged by shifting the intercept
        shift = sum(b * (new[f].mean() - old[f].mean()) for f, b in c.slopes.items())
        crits.append(
            replace(c, intercept=c.intercept + float(shift), effects=effects, interaction=inter)
        )
    return replace(spec, criteria=tuple(crits))


# --------------------------------------------------------------------------- simulation


def simulate_batch(
    spec: SynthSpec, study: Any, n_subjects: int, n_sims: int, rng: np.random.Generator
) -> np.ndarray:
    """Simulate ``n_sims`` complete studies as ``Y[sim, subject, a, b, criterion]``.

    Parameters
    ----------
    spec : SynthSpec
    study : Study
        Two-factor factorial study (levels, profiles).
    n_subjects, n_sims : int
    rng : numpy.random.Generator

    Returns
    -------
    numpy.ndarray
        Ratings as floats, criteria in the study's order.
    """
    d = design_arrays(study)
    fa, fb = study.factor_names
    eta = simulate_latent(spec, d, n_subjects, rng, n_sims=n_sims)
    R = simulate_ratings(spec, d, eta).astype(float)  # (S, n, P, C) spec order
    order = [spec.criterion_names.index(c) for c in study.criterion_names]
    R = R[..., order]
    Y = np.empty((n_sims, n_subjects, d.n_levels[fa], d.n_levels[fb], R.shape[-1]))
    Y[:, :, d.level_index[fa], d.level_index[fb], :] = R
    return Y


# --------------------------------------------------------------------------- EDT


def _edt_key(tab: pd.DataFrame) -> dict[tuple[str, str, float, float], tuple[float, float, str]]:
    """EDT rows keyed by (criterion, factor, region_low, region_high) -> (lower, upper, text)."""
    out = {}
    for r in tab.itertuples(index=False):
        out[(str(r.criterion), str(r.factor), float(r.region_low), float(r.region_high))] = (
            float(r.edt_lower) if pd.notna(r.edt_lower) else math.nan,
            float(r.edt_upper) if pd.notna(r.edt_upper) else math.nan,
            str(r.text),
        )
    return out


def _elementary(
    key: dict[tuple[str, str, float, float], tuple[float, float, str]], levels: Sequence[float]
) -> dict[tuple[str, str, float, float], tuple[float, float, str]]:
    """Split merged EDT rows into the intervals between adjacent levels."""
    lv = [float(x) for x in levels]
    out = {}
    for (c, f, lo, hi), val in key.items():
        for x0, x1 in zip(lv[:-1], lv[1:], strict=True):
            if x0 >= lo - 1e-12 and x1 <= hi + 1e-12:
                out[(c, f, x0, x1)] = val
    return out


def _same_bounds(x: tuple[float, float, str], y: tuple[float, float, str]) -> bool:
    """Two EDT rows (lower, upper, text) have the same bounds."""
    return same_bound(x[0], y[0]) and same_bound(x[1], y[1])


# --------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class PlanResult:
    """Outcome of :func:`plan_study`.

    Attributes
    ----------
    power : DataFrame
        Columns :data:`POWER_COLUMNS`.
    spec : SynthSpec
        The effects simulated.
    reference_edt : DataFrame or None
        EDT table of the study's own data (None without data).
    meta : dict
        Study, sims, seed, subjects, effects source, alpha, timing.
    """

    power: pd.DataFrame
    spec: SynthSpec
    reference_edt: pd.DataFrame | None
    meta: dict[str, Any] = field(default_factory=dict)


def _reference_edt(study: Any) -> pd.DataFrame | None:
    """EDT table of the real analysis of the study's own responses (None without data)."""
    responses = study.load_responses()
    if responses["rating"].notna().sum() == 0:
        return None
    from psychodrive.analysis import analyze_study

    res = analyze_study(study)
    return res.edt if len(res.edt) else None


def plan_study(
    study: Any,
    spec: SynthSpec,
    subjects: Sequence[int],
    sims: int = 1000,
    seed: int = 0,
    alpha: float | None = None,
    progress: Callable[[int], None] | None = None,
    reference_edt: pd.DataFrame | None | str = "auto",
) -> PlanResult:
    """Simulate and analyse ``sims`` studies for every subject count.

    Parameters
    ----------
    study : Study
        Two-factor factorial study (levels, profiles, criteria, alpha).
    spec : SynthSpec
        Effects and variance components to simulate.
    subjects : sequence of int
        Subject counts.
    sims : int
        Simulated studies per subject count.
    seed : int
        Seed; subject count ``n`` uses ``numpy.random.default_rng([seed, n])``,
        so each curve point is reproducible on its own.
    alpha : float or None
        Significance level (default: the study's).
    progress : callable or None
        Called with the number of simulated studies just finished.
    reference_edt : DataFrame, None or "auto"
        EDT table the EDT rows compare against; ``"auto"`` analyses the
        study's own responses (no EDT rows when it has none).

    Returns
    -------
    PlanResult
    """
    import time

    if study.design != "factorial" or len(study.factors) != 2:
        raise PsychodriveError(
            f"{study.path / 'study.toml'}: the planner needs a two-factor factorial study"
        )
    if sims < 1:
        raise PsychodriveError(f"--sims {sims}: expected a positive number of simulated studies")
    alpha = float(study.alpha if alpha is None else alpha)
    d = design_arrays(study)
    check_spec_against_design(spec, d, study.criterion_names)
    fa, fb = study.factor_names
    levels = {fa: study.factor(fa).levels, fb: study.factor(fb).levels}
    crits = study.criterion_names
    if isinstance(reference_edt, str):
        reference_edt = _reference_edt(study)
    ref = _edt_key(reference_edt) if reference_edt is not None else {}
    edt_fn = edt_table if ref else None  # the pipeline's EDT extraction
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for n in subjects:
        rng = np.random.default_rng([seed, int(n)])
        acc = {"pair": {}, "fam": {}, "anova": None, "manova": None}
        patterns: dict[str, list[np.ndarray]] = {"A": [], "B": []}
        done = 0
        while done < sims:
            k = min(_CHUNK, sims - done)
            Y = simulate_batch(spec, study, int(n), k, rng)
            r = rm_batch(Y, alpha=alpha)
            sig_an = np.nan_to_num(r["anova_p"], nan=1.0) < alpha  # (k, C, 3)
            sig_man = np.nan_to_num(r["manova_p"], nan=1.0) < alpha  # (k, 3)
            est_man = np.isfinite(r["manova_p"])
            acc["anova"] = sig_an.sum(axis=0) + (0 if acc["anova"] is None else acc["anova"])
            acc["manova"] = sig_man.sum(axis=0) + (0 if acc["manova"] is None else acc["manova"])
            acc["manova_est"] = est_man.sum(axis=0) + acc.get("manova_est", 0)
            for key in ("A", "B"):
                sig = np.nan_to_num(r[f"pairwise_p_bonf_{key}"], nan=1.0) < alpha  # (k, C, npairs)
                acc["pair"][key] = sig.sum(axis=0) + acc["pair"].get(key, 0)
                acc["fam"][key] = sig.any(axis=2).sum(axis=0) + acc["fam"].get(key, 0)
                patterns[key].append(sig)
            done += k
            if progress is not None:
                progress(k)
        se = lambda p: math.sqrt(max(p * (1 - p), 0.0) / sims)  # noqa: E731
        for ci, c in enumerate(crits):
            for e, eff in enumerate((fa, fb, f"{fa}:{fb}")):
                p = float(acc["anova"][ci, e]) / sims
                rows.append(_row(c, eff, None, None, n, p, "anova", "", se(p)))
        for e, eff in enumerate((fa, fb, f"{fa}:{fb}")):
            if acc["manova_est"][e] == 0:
                # q * c transformed variables >= n subjects: the MANOVA cannot be computed
                rows.append(
                    _row("all", eff, None, None, n, math.nan, "manova", "not estimable", math.nan)
                )
                continue
            p = float(acc["manova"][e]) / sims
            rows.append(_row("all", eff, None, None, n, p, "manova", "", se(p)))
        for key, fac in (("A", fa), ("B", fb)):
            lv = levels[fac]
            pairs = r[f"pairs_{key}"]
            for ci, c in enumerate(crits):
                for pi, (i, j) in enumerate(pairs):
                    p = float(acc["pair"][key][ci, pi]) / sims
                    rows.append(_row(c, fac, lv[i], lv[j], n, p, "pairwise", "", se(p)))
                p = float(acc["fam"][key][ci]) / sims
                rows.append(_row(c, fac, None, None, n, p, "familywise", "", se(p)))
            if edt_fn is not None:
                rows.extend(
                    _edt_rows(
                        np.concatenate(patterns[key]),
                        pairs,
                        lv,
                        fac,
                        crits,
                        n,
                        ref,
                        edt_fn,
                        alpha,
                        sims,
                    )
                )
    power = pd.DataFrame(rows, columns=POWER_COLUMNS)
    kind_rank = power["kind"].map({k: i for i, k in enumerate(_KIND_ORDER)})
    crit_rank = power["criterion"].map({c: i for i, c in enumerate((*crits, "all"))})
    fac_rank = power["factor"].map({f: i for i, f in enumerate((fa, fb, f"{fa}:{fb}"))})
    order = np.lexsort(
        (
            power["n_subjects"].to_numpy(),
            power["level_b"].fillna(np.inf).to_numpy(),
            power["level_a"].fillna(np.inf).to_numpy(),
            crit_rank.to_numpy(),
            fac_rank.to_numpy(),
            kind_rank.to_numpy(),
        )
    )
    power = power.iloc[order].reset_index(drop=True)
    meta = {
        "study": study.name,
        "synthetic_study": bool(study.synthetic),
        "sims": int(sims),
        "seed": int(seed),
        "subjects": [int(n) for n in subjects],
        "alpha": alpha,
        "levels": {f.name: [float(x) for x in f.levels] for f in study.factors},
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }
    return PlanResult(power=power, spec=spec, reference_edt=reference_edt, meta=meta)


def _row(crit, factor, la, lb, n, p, kind, ref, se) -> dict[str, Any]:
    return {
        "criterion": crit,
        "factor": factor,
        "level_a": math.nan if la is None else float(la),
        "level_b": math.nan if lb is None else float(lb),
        "n_subjects": int(n),
        "power": p,
        "kind": kind,
        "reference": ref,
        "mc_se": se,
    }


def _edt_rows(
    sig, pairs, levels, factor, crits, n, ref, edt_fn, alpha, sims
) -> list[dict[str, Any]]:
    """EDT agreement rows: map each distinct significance pattern through the real EDT rule once.

    A simulated study agrees with a reference row when, in every interval between
    adjacent levels that the (possibly merged) reference row covers, its EDT
    bounds equal the reference's.
    """
    S, C, npairs = sig.shape
    weights = 1 << np.arange(npairs)
    codes = (sig.astype(np.int64) * weights).sum(axis=2)  # (S, C)
    ref_el = _elementary(ref, levels)
    rows = []
    for ci, c in enumerate(crits):
        regions = [k for k in ref if k[0] == c and k[1] == factor]
        if not regions:
            continue
        uniq, counts = np.unique(codes[:, ci], return_counts=True)
        agree = dict.fromkeys(regions, 0)
        for code, cnt in zip(uniq, counts, strict=True):
            p_b = [0.0 if (int(code) >> k) & 1 else 1.0 for k in range(npairs)]
            tab = pd.DataFrame(
                {
                    "criterion": c,
                    "factor": factor,
                    "level_a": [float(levels[i]) for i, _ in pairs],
                    "level_b": [float(levels[j]) for _, j in pairs],
                    "p_bonf": p_b,
                }
            )
            got = _elementary(_edt_key(edt_fn(tab, alpha)), levels)
            for reg in regions:
                parts = [
                    k
                    for k in ref_el
                    if k[:2] == reg[:2] and k[2] >= reg[2] - 1e-12 and k[3] <= reg[3] + 1e-12
                ]
                if parts and all(k in got and _same_bounds(got[k], ref_el[k]) for k in parts):
                    agree[reg] += int(cnt)
        for reg in regions:
            p = agree[reg] / sims
            rows.append(
                _row(
                    c,
                    factor,
                    reg[2],
                    reg[3],
                    n,
                    p,
                    "edt",
                    ref[reg][2],
                    math.sqrt(max(p * (1 - p), 0.0) / sims),
                )
            )
    return rows


# --------------------------------------------------------------------------- output


def power_figure(
    power: pd.DataFrame,
    path: str | Path,
    alpha: float = 0.05,
    title: str = "",
    kind: str = "pairwise",
) -> Path:
    """Curves vs. subjects: one panel per factor (rows) × criterion (columns).

    Parameters
    ----------
    power : DataFrame
        :data:`POWER_COLUMNS` table.
    path : path-like
        PNG file to write (atomically).
    alpha : float
        Drawn as a dotted line (the false-positive level) for ``kind="pairwise"``.
    title : str
    kind : {"pairwise", "edt"}
        Power of the level pairs (one line per pair) or the probability that the
        EDT bounds come out as in the reference (one line per stimulus region).

    Returns
    -------
    pathlib.Path
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    from psychodrive._io import atomic_write_bytes

    pw = power[power["kind"] == kind].copy()
    if pw.empty:
        raise PsychodriveError(f"no {kind} rows to plot")
    a_txt, b_txt = pw["level_a"].map("{:g}".format), pw["level_b"].map("{:g}".format)
    if kind == "pairwise":
        pw["line"] = a_txt + " vs " + b_txt
        legend_title, ylabel = "pair", "power (p_bonf < α)"
    else:
        pw["line"] = a_txt + "–" + b_txt + ": " + pw["reference"].astype(str)
        legend_title, ylabel = "region: reference EDT", "P(EDT as reference)"
    factors = list(dict.fromkeys(pw["factor"]))
    crits = list(dict.fromkeys(pw["criterion"]))
    sns.set_theme(style="whitegrid", context="paper")
    fig, axes = plt.subplots(
        len(factors),
        len(crits),
        # the EDT panels each carry a legend beside them: wider
        figsize=((5.6 if kind == "edt" else 3.2) * len(crits), 2.6 * len(factors)),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    for fi, fac in enumerate(factors):
        for ci, crit in enumerate(crits):
            ax = axes[fi][ci]
            sub = pw[(pw["factor"] == fac) & (pw["criterion"] == crit)]
            show_legend = kind == "edt" or ci == len(crits) - 1
            if not sub.empty:
                sns.lineplot(
                    data=sub,
                    x="n_subjects",
                    y="power",
                    hue="line",
                    marker="o",
                    ax=ax,
                    legend=show_legend,
                )
            ax.axhline(0.8, color="0.4", lw=0.8, ls="--")
            if kind == "pairwise":
                ax.axhline(alpha, color="0.4", lw=0.8, ls=":")
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"{crit} — {fac}", fontsize=9)
            ax.set_xlabel("subjects")
            ax.set_ylabel(ylabel)
            if show_legend and ax.get_legend() is not None:
                # beside the panel: inside it covered curves at large n
                ax.legend(
                    title=legend_title,
                    fontsize=7,
                    title_fontsize=7,
                    loc="upper left",
                    bbox_to_anchor=(1.02, 1.0),
                    borderaxespad=0.0,
                )
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, metadata={"Software": None})
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def write_plan(
    result: PlanResult, out_dir: str | Path, effects_source: str = "", spec: Any = None
) -> dict[str, Path]:
    """Write ``power.csv``, ``power.png`` (+ ``edt.png``), ``effects.toml``, ``plan.json``.

    Parameters
    ----------
    result : PlanResult
    out_dir : path
    effects_source : str
        Where the effects came from (recorded in ``plan.json`` and the file's header).
    spec : SynthSpec, optional
        The effects at the study's tested levels, written to ``effects.toml`` (default:
        ``result.spec``, the simulated ones). A ``--levels`` run simulates them
        interpolated to other levels; keeping the study's levels in the file makes it
        reusable as ``--effects FILE`` with or without the same ``--levels`` (the
        interpolated file had 5 values per factor, which neither accepted, review).

    Returns
    -------
    dict
        Name -> written path.
    """
    from psychodrive._io import (
        StagedOutputs,
        atomic_write_csv,
        atomic_write_json,
        atomic_write_text,
    )
    from psychodrive.synth import spec_to_toml

    out = Path(out_dir)
    names = ["power.csv", "power.png", "effects.toml", "plan.json"]
    if (result.power["kind"] == "edt").any():
        names.insert(2, "edt.png")
    # staged: a read-only plan.json failed after power.csv and the figures had been
    # replaced, and an edt.png of an earlier run stayed beside a plan without EDT rows
    # (review); every name the planner writes is owned, so a stale one is removed
    owned = ("power.csv", "power.png", "edt.png", "effects.toml", "plan.json")
    with StagedOutputs(out, owned, last=("plan.json",)) as stage:
        atomic_write_csv(stage / "power.csv", result.power)
        # a plan of a study of reconstructed ratings says so on its figures (review)
        synthetic = bool(result.meta.get("synthetic_study"))
        syn = "\n(study of synthetic, reconstructed ratings)" if synthetic else ""
        power_figure(
            result.power,
            stage / "power.png",
            alpha=result.meta.get("alpha", 0.05),
            title=f"{result.meta.get('study', '')}: power of the Bonferroni pairwise "
            f"comparisons ({result.meta.get('sims')} simulated studies per point){syn}",
        )
        if "edt.png" in names:
            power_figure(
                result.power,
                stage / "edt.png",
                title=f"{result.meta.get('study', '')}: probability that the EDT bounds come "
                f"out as in the reference study{syn}",
                kind="edt",
            )
        base = result.spec if spec is None else spec
        base = replace(base, subjects=max(result.meta.get("subjects", [base.subjects])))
        at = (
            ""
            if spec is None or spec is result.spec
            else "\nThe effects at the study's tested levels; --levels interpolates them."
        )
        atomic_write_text(
            stage / "effects.toml",
            spec_to_toml(
                base,
                header=f"Effects simulated by 'psychodrive plan' ({effects_source or 'spec'}).{at}\n"
                + (
                    "The planned study holds synthetic (reconstructed) ratings.\n"
                    if synthetic
                    else ""
                )
                + "Usable as --effects FILE (its subjects/seed are checked, not used by the planner).",
            ),
        )
        meta = dict(result.meta)
        meta["effects"] = effects_source
        if result.reference_edt is not None:
            meta["reference_edt"] = result.reference_edt
        meta["outputs"] = names
        atomic_write_json(stage / "plan.json", meta)
    return {n: out / n for n in names}


def summary_lines(power: pd.DataFrame, target: float = 0.8) -> list[str]:
    """One line per level pair and EDT region: the smallest n reaching ``target``.

    Parameters
    ----------
    power : DataFrame
        :data:`POWER_COLUMNS` table.
    target : float
        Power (or EDT agreement probability) to reach.

    Returns
    -------
    list of str
    """
    lines = []
    n_max = int(power["n_subjects"].max())
    for kind, what in (("pairwise", "P(significant)"), ("edt", "P(EDT as reference)")):
        sub = power[power["kind"] == kind]
        keys = ["criterion", "factor", "level_a", "level_b"]
        for (crit, fac, la, lb), g in sub.groupby(keys, sort=False):
            ok = g[g["power"] >= target]["n_subjects"]
            span = (
                f"{la:g} vs {lb:g}"
                if kind == "pairwise"
                else f"{la:g}-{lb:g} ({g['reference'].iloc[0]})"
            )
            if len(ok):
                reach = "at n = " + ", ".join(str(int(n)) for n in ok)
            else:
                reach = f"at no n up to {n_max}"
            lines.append(f"{crit}, {fac} {span}: {what} >= {target:g} {reach}")
    return lines


def load_effects(study: Any, effects: str) -> tuple[SynthSpec, str]:
    """Resolve ``--effects``: ``"fitted"`` (fit to the study's data) or a spec file path."""
    if effects == "fitted":
        return fit_spec(study), f"fitted to {study.responses_path}"
    path = Path(effects)
    if not path.exists():
        raise InputError(f"--effects {effects!r}: expected 'fitted' or an existing spec TOML file")
    return load_spec(path), str(path)
