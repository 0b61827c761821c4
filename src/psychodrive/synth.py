"""Generative model of repeated-measures rating studies (reconstructed study data).

The thesis published summary statistics, not raw questionnaires. This module
generates *synthetic* responses from an explicit, seeded latent-variable model so
that the whole pipeline can be run on realistic data, and so that the study
planner (:mod:`psychodrive.planner`) can simulate many studies.

Model
-----
For subject ``s``, drive-off profile ``p`` and criterion ``c`` a latent value

.. math::

    \\eta_{spc} = \\mu_c(p) + u_{sc} + \\sum_f g_{sfc}\\,(x_{pf} - \\bar x_f) + e_{spc}

is drawn, where

* :math:`\\mu_c(p)` is the fixed part: ``intercept`` + per-level ``effects`` of
  each factor + linear ``slopes`` per unit of a factor or covariate (centred on
  the mean over profiles) + an optional ``interaction`` table + optional
  per-``profile_effects``;
* :math:`u_{s\\cdot} \\sim N(0, D_u R_u D_u)` are the subject's correlated
  tendencies (random intercepts, SD ``subject_sd``, correlation ``[correlation]
  subject``);
* :math:`g_{sf\\cdot} \\sim N(0, D_f R_u D_f)` are random slopes per unit of a
  factor or covariate (SD ``random_slopes``), correlated across criteria like
  the intercepts;
* :math:`e_{sp\\cdot} \\sim N(0, D_e R_e D_e)` is the drive-off error,
  correlated across criteria within one drive-off (``[correlation] residual``):
  sporty and jerky go together, comfort opposite.

Ordinal ``thresholds`` :math:`\\tau_{c,1} < \\dots < \\tau_{c,K}` turn the
latent value into a rating ``scale.min + #{k: eta > tau_k}``. Optional
``[[quota]]`` entries fix the exact number of *high* ratings (``scale.high``)
of one profile × criterion: the subjects with the largest latent values get the
high ratings (their rating is raised to at least ``min(high)``), the others are
capped below it. Optional ``[[missing]]`` entries leave cells unrated.

Reproducibility: all randomness comes from one :class:`numpy.random.Generator`
(PCG64) seeded explicitly; normal deviates are made from its uniform doubles
by the inverse normal CDF, so the stream does not depend on NumPy's
(version-dependent) normal sampler. Draws happen in a fixed order (intercepts,
slopes, errors).

Spec file (TOML)
----------------
::

    [synth]
    subjects = 23
    seed = 1
    subject_format = "S{:02d}"          # subject IDs, formatted with 1..n
    criteria = ["sportiness", "jerkiness", "comfort"]   # order of matrices

    [correlation]
    subject = [[1, 0.4, -0.5], [0.4, 1, -0.4], [-0.5, -0.4, 1]]
    residual = [[1, 0.3, -0.4], [0.3, 1, -0.5], [-0.4, -0.5, 1]]

    [criteria.sportiness]
    intercept = 3.0
    thresholds = [1.5, 2.5, 3.5, 4.5]
    subject_sd = 0.5
    residual_sd = 0.7
    effects = { max_acceleration = [-0.6, 0.2, 0.4] }   # one value per level
    slopes = { mean_jerk = 0.1 }                          # per unit [rating/unit]
    random_slopes = { max_acceleration = 0.3 }            # SD per unit
    interaction = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]        # rows: 1st factor
    profile_effects = { "1" = 0.0 }

    [[quota]]
    profile = 1
    criterion = "sportiness"
    high = 1

    [[missing]]
    subjects = ["V29", "V30"]
    profiles = [1, 2]
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.special import ndtri

from psychodrive.errors import InputError, PsychodriveError

__all__ = [
    "CriterionModel",
    "Quota",
    "Missing",
    "SynthSpec",
    "load_spec",
    "parse_spec",
    "spec_to_toml",
    "design_arrays",
    "check_spec_against_design",
    "latent_means",
    "simulate_latent",
    "simulate_ratings",
    "generate",
    "synth_study",
]


#: Prefix of the manifest ``file`` entry of a generated dataset.
SOURCE_PREFIX = "synth:"


@dataclass(frozen=True)
class CriterionModel:
    """Fixed and random parts of the latent model of one criterion.

    Attributes
    ----------
    name : str
        Criterion name (as in ``study.toml``).
    intercept : float
        Latent mean when every effect is zero [rating].
    thresholds : tuple of float
        Ascending ordinal cut points on the latent scale, ``max - min`` of them [rating].
    subject_sd : float
        SD of the subject's random intercept [rating].
    residual_sd : float
        SD of the drive-off error [rating].
    effects : dict
        Factor name -> one additive effect per factor level [rating].
    slopes : dict
        Factor or covariate name -> slope per unit (centred predictor) [rating/unit].
    random_slopes : dict
        Factor or covariate name -> between-subject SD of the slope [rating/unit].
    interaction : tuple of tuple of float or None
        Additive table indexed by (level of first factor, level of second factor) [rating].
    profile_effects : dict
        Profile id -> additive effect [rating].
    """

    name: str
    intercept: float
    thresholds: tuple[float, ...]
    subject_sd: float
    residual_sd: float
    effects: dict[str, tuple[float, ...]] = field(default_factory=dict)
    slopes: dict[str, float] = field(default_factory=dict)
    random_slopes: dict[str, float] = field(default_factory=dict)
    interaction: tuple[tuple[float, ...], ...] | None = None
    profile_effects: dict[int, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Quota:
    """Exact number of high ratings of one profile × criterion."""

    profile: int
    criterion: str
    high: int


@dataclass(frozen=True)
class Missing:
    """Cells left unrated: every listed subject × listed profile (all criteria)."""

    subjects: tuple[str, ...]
    profiles: tuple[int, ...]


@dataclass(frozen=True)
class SynthSpec:
    """A complete generator specification (see the module docstring for the file format).

    Attributes
    ----------
    subjects : int
        Number of simulated subjects.
    seed : int
        Seed of the PCG64 generator.
    subject_format : str
        ``str.format`` pattern of the subject IDs, applied to 1..subjects.
    criteria : tuple of CriterionModel
        One model per criterion, in the order of the correlation matrices.
    subject_corr : numpy.ndarray
        Correlation of the random intercepts (and slopes) across criteria.
    residual_corr : numpy.ndarray
        Correlation of the drive-off errors across criteria.
    quotas : tuple of Quota
        Exact high-rating counts.
    missing : tuple of Missing
        Unrated cells.
    """

    subjects: int
    seed: int
    subject_format: str
    criteria: tuple[CriterionModel, ...]
    subject_corr: np.ndarray
    residual_corr: np.ndarray
    quotas: tuple[Quota, ...] = ()
    missing: tuple[Missing, ...] = ()

    @property
    def criterion_names(self) -> tuple[str, ...]:
        """Criterion names in model order."""
        return tuple(c.name for c in self.criteria)

    def subject_ids(self, n: int | None = None) -> list[str]:
        """Subject IDs ``subject_format.format(i)`` for i = 1..n (default: ``subjects``)."""
        n = self.subjects if n is None else n
        return [self.subject_format.format(i) for i in range(1, n + 1)]


# --------------------------------------------------------------------------- parsing


def rated_values(responses: pd.DataFrame) -> dict[str, np.ndarray]:
    """The distinct ratings of each criterion, missing answers left out.

    Parameters
    ----------
    responses : pandas.DataFrame
        At least ``criterion, rating`` (canonical responses or generated ratings).

    Returns
    -------
    dict
        Criterion (in order of first appearance) → its distinct ratings; one value means
        a constant criterion, which the statistics cannot test.
    """
    return {
        str(c): pd.unique(r.dropna())
        for c, r in responses.groupby("criterion", sort=False)["rating"]
    }


def _err(source: str, key: str, expected: str, got: Any = None) -> InputError:
    got_txt = "" if got is None else f", got {got!r}"
    return InputError(f"{source}: key '{key}': expected {expected}{got_txt}")


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _table(c: Mapping[str, Any], key: str, source: str, where: str) -> dict[str, Any]:
    v = c.get(key, {})
    if not isinstance(v, Mapping):
        raise _err(source, f"{where}.{key}", "a table (inline { name = value })", v)
    return dict(v)


def _corr(raw: Any, k: int, source: str, key: str) -> np.ndarray:
    if raw is None:
        return np.eye(k)
    try:
        m = np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _err(source, key, f"a {k}x{k} numeric matrix") from exc
    if m.shape != (k, k):
        raise _err(source, key, f"a {k}x{k} matrix (one row per criterion)", m.shape)
    if not np.allclose(m, m.T) or not np.allclose(np.diag(m), 1.0):
        raise _err(source, key, "a symmetric matrix with ones on the diagonal")
    if np.linalg.eigvalsh(m).min() <= 0:
        raise _err(source, key, "a positive definite correlation matrix")
    return m


#: Largest subject or residual SD of a generator spec, on the latent rating scale (a 1-5
#: scale's thresholds lie 1 apart: 100 is pure noise already).
MAX_LATENT_SD = 100.0


def parse_spec(raw: Mapping[str, Any], source: str = "spec") -> SynthSpec:
    """Validate a spec mapping (parsed TOML) and build a :class:`SynthSpec`.

    Parameters
    ----------
    raw : mapping
        Parsed TOML document.
    source : str
        Name used in error messages (the file name).

    Returns
    -------
    SynthSpec

    Raises
    ------
    InputError
        Naming the key at fault and what was expected.
    """
    syn = raw.get("synth")
    if not isinstance(syn, Mapping):
        raise _err(source, "synth", "a [synth] table")
    # an unknown key (a typo such as "subject = 30") was ignored silently
    for where, keys, known in (
        ("", raw, ("synth", "correlation", "criteria", "quota", "missing")),
        ("synth.", syn, ("subjects", "seed", "subject_format", "criteria")),
    ):
        extra = sorted(set(keys) - set(known))
        if extra:
            raise _err(source, f"{where}{extra[0]}", f"a known key ({', '.join(known)})")
    n = syn.get("subjects")
    if not isinstance(n, int) or isinstance(n, bool) or not 2 <= n <= 10_000:
        # 1e11 subjects ran out of memory (bad-input audit)
        raise _err(source, "synth.subjects", "an integer in 2..10000", n)
    seed = syn.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _err(source, "synth.seed", "a non-negative integer", seed)
    fmt = syn.get("subject_format", "S{:02d}")
    try:
        ids = [fmt.format(i) for i in range(1, n + 1)]
    except (AttributeError, ValueError, IndexError, KeyError) as exc:
        raise _err(
            source, "synth.subject_format", "a str.format pattern such as 'S{:02d}'", fmt
        ) from exc
    if len(set(ids)) != n:
        raise _err(source, "synth.subject_format", "a pattern giving distinct IDs", fmt)
    from psychodrive.ingest import has_control_characters

    if any(not i.strip() or has_control_characters(i) for i in ids):
        # a newline in the pattern gave one ingest error per generated row (re-check)
        raise _err(
            source,
            "synth.subject_format",
            "a pattern giving non-empty IDs without line breaks or control characters",
            fmt,
        )
    crits_raw = raw.get("criteria")
    if not isinstance(crits_raw, Mapping) or not crits_raw:
        raise _err(source, "criteria", "one [criteria.<name>] table per criterion")
    order = syn.get("criteria", list(crits_raw))
    if (
        not isinstance(order, list)
        or not all(isinstance(o, str) for o in order)
        or sorted(order) != sorted(crits_raw)
    ):
        raise _err(
            source, "synth.criteria", f"a list of exactly the criteria {sorted(crits_raw)}", order
        )
    crits = []
    for name in order:
        c = crits_raw[name]
        k = f"criteria.{name}"
        if not isinstance(c, Mapping):
            raise _err(source, k, "a table")
        unknown = set(c) - {
            "intercept",
            "thresholds",
            "subject_sd",
            "residual_sd",
            "effects",
            "slopes",
            "random_slopes",
            "interaction",
            "profile_effects",
        }
        if unknown:
            raise _err(
                source,
                f"{k}.{sorted(unknown)[0]}",
                "a known key (intercept, thresholds, subject_sd, residual_sd, effects, slopes, random_slopes, interaction, profile_effects)",
            )
        intercept = c.get("intercept", 3.0)
        if not _num(intercept):
            raise _err(source, f"{k}.intercept", "a number", intercept)
        thr = c.get("thresholds", [1.5, 2.5, 3.5, 4.5])
        if not isinstance(thr, list) or not all(_num(t) for t in thr) or np.any(np.diff(thr) <= 0):
            raise _err(source, f"{k}.thresholds", "an ascending list of numbers", thr)
        sds = {}
        for key in ("subject_sd", "residual_sd"):
            v = c.get(key, 0.5 if key == "subject_sd" else 0.8)
            if not _num(v) or not 0 <= v <= MAX_LATENT_SD:
                # 1e300 overflowed the simulation with numpy RuntimeWarnings (review)
                raise _err(
                    source, f"{k}.{key}", f"a number in 0..{MAX_LATENT_SD:g} (latent scale)", v
                )
            sds[key] = float(v)
        effects = {}
        for f, vals in _table(c, "effects", source, k).items():
            if not isinstance(vals, list) or not all(_num(v) for v in vals):
                raise _err(
                    source, f"{k}.effects.{f}", "a list of numbers, one per factor level", vals
                )
            effects[f] = tuple(float(v) for v in vals)
        slopes, rslopes = {}, {}
        for key, dst in (("slopes", slopes), ("random_slopes", rslopes)):
            for f, v in _table(c, key, source, k).items():
                if not _num(v) or (key == "random_slopes" and v < 0):
                    raise _err(
                        source,
                        f"{k}.{key}.{f}",
                        "a number" + (" >= 0" if key == "random_slopes" else ""),
                        v,
                    )
                dst[f] = float(v)
        inter = c.get("interaction")
        if inter is not None:
            try:
                arr = np.asarray(inter, dtype=float)
            except (TypeError, ValueError) as exc:
                raise _err(source, f"{k}.interaction", "a numeric table (list of rows)") from exc
            if arr.ndim != 2 or not np.all(np.isfinite(arr)):
                raise _err(source, f"{k}.interaction", "a numeric table (list of rows)")
            inter = tuple(tuple(float(x) for x in row) for row in arr)
        peff = {}
        for pid, v in _table(c, "profile_effects", source, k).items():
            try:
                pid_i = int(pid)
            except ValueError as exc:
                raise _err(source, f"{k}.profile_effects.{pid}", "an integer profile id") from exc
            if not _num(v):
                raise _err(source, f"{k}.profile_effects.{pid}", "a number", v)
            peff[pid_i] = float(v)
        crits.append(
            CriterionModel(
                name=name,
                intercept=float(intercept),
                thresholds=tuple(float(t) for t in thr),
                subject_sd=sds["subject_sd"],
                residual_sd=sds["residual_sd"],
                effects=effects,
                slopes=slopes,
                random_slopes=rslopes,
                interaction=inter,
                profile_effects=peff,
            )
        )
    corr = raw.get("correlation", {})
    if not isinstance(corr, Mapping):
        raise _err(source, "correlation", "a [correlation] table")
    k = len(crits)
    r_u = _corr(corr.get("subject"), k, source, "correlation.subject")
    r_e = _corr(corr.get("residual"), k, source, "correlation.residual")
    quotas = []
    quota_raw = raw.get("quota", [])
    if not isinstance(quota_raw, list):
        raise _err(source, "quota", "an array of [[quota]] tables")
    for i, q in enumerate(quota_raw):
        key = f"quota[{i}]"
        if not isinstance(q, Mapping) or set(q) != {"profile", "criterion", "high"}:
            raise _err(source, key, "a table with profile, criterion, high")
        if not isinstance(q["criterion"], str) or q["criterion"] not in crits_raw:
            raise _err(source, f"{key}.criterion", f"one of {list(order)}", q["criterion"])
        if not _int(q["profile"]):
            raise _err(source, f"{key}.profile", "an integer profile id", q["profile"])
        if not _int(q["high"]) or q["high"] < 0:
            raise _err(source, f"{key}.high", "a non-negative integer", q["high"])
        quotas.append(Quota(int(q["profile"]), str(q["criterion"]), int(q["high"])))
    missing = []
    missing_raw = raw.get("missing", [])
    if not isinstance(missing_raw, list):
        raise _err(source, "missing", "an array of [[missing]] tables")
    for i, m in enumerate(missing_raw):
        key = f"missing[{i}]"
        if not isinstance(m, Mapping) or set(m) != {"subjects", "profiles"}:
            raise _err(source, key, "a table with subjects and profiles")
        if not isinstance(m["subjects"], list):
            raise _err(source, f"{key}.subjects", "a list of subject IDs", m["subjects"])
        if not isinstance(m["profiles"], list) or not all(_int(p) for p in m["profiles"]):
            raise _err(source, f"{key}.profiles", "a list of integer profile ids", m["profiles"])
        bad = [s for s in m["subjects"] if s not in ids]
        if bad:
            raise _err(
                source,
                f"{key}.subjects",
                f"subject IDs made by subject_format ({ids[0]}..{ids[-1]})",
                bad[0],
            )
        missing.append(
            Missing(tuple(map(str, m["subjects"])), tuple(int(p) for p in m["profiles"]))
        )
    return SynthSpec(
        subjects=n,
        seed=seed,
        subject_format=fmt,
        criteria=tuple(crits),
        subject_corr=r_u,
        residual_corr=r_e,
        quotas=tuple(quotas),
        missing=tuple(missing),
    )


def load_spec(path: str | Path) -> SynthSpec:
    """Read and validate a generator spec TOML file.

    Parameters
    ----------
    path : path-like
        The spec file (e.g. ``studies/study1_acc_jerk/synth.toml``).

    Returns
    -------
    SynthSpec
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(f"{path}: spec file not found") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a valid TOML file ({exc})") from exc
    return parse_spec(raw, source=str(path))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(round(float(v), 6))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + " }"
    raise TypeError(type(v))


def spec_to_toml(spec: SynthSpec, header: str = "") -> str:
    """Serialise a spec to TOML text that :func:`load_spec` reads back.

    Parameters
    ----------
    spec : SynthSpec
    header : str
        Comment lines put at the top (without ``#``).

    Returns
    -------
    str
    """
    lines = [f"# {h}" for h in header.splitlines()]
    lines += [
        "[synth]",
        f"subjects = {spec.subjects}",
        f"seed = {spec.seed}",
        f"subject_format = {_toml_value(spec.subject_format)}",
        f"criteria = {_toml_value(list(spec.criterion_names))}",
        "",
        "[correlation]",
        f"subject = {_toml_value(np.round(spec.subject_corr, 6).tolist())}",
        f"residual = {_toml_value(np.round(spec.residual_corr, 6).tolist())}",
    ]
    for c in spec.criteria:
        lines += ["", f"[criteria.{c.name}]"]
        lines.append(f"intercept = {_toml_value(c.intercept)}")
        lines.append(f"thresholds = {_toml_value(list(c.thresholds))}")
        lines.append(f"subject_sd = {_toml_value(c.subject_sd)}")
        lines.append(f"residual_sd = {_toml_value(c.residual_sd)}")
        for key in ("effects", "slopes", "random_slopes"):
            d = getattr(c, key)
            if d:
                lines.append(
                    f"{key} = {_toml_value({k: list(v) if isinstance(v, tuple) else v for k, v in d.items()})}"
                )
        if c.interaction is not None:
            lines.append(f"interaction = {_toml_value([list(r) for r in c.interaction])}")
        if c.profile_effects:
            lines.append(
                f"profile_effects = {_toml_value({str(k): v for k, v in c.profile_effects.items()})}"
            )
    for q in spec.quotas:
        lines += [
            "",
            "[[quota]]",
            f"profile = {q.profile}",
            f'criterion = "{q.criterion}"',
            f"high = {q.high}",
        ]
    for m in spec.missing:
        lines += [
            "",
            "[[missing]]",
            f"subjects = {_toml_value(list(m.subjects))}",
            f"profiles = {_toml_value(list(m.profiles))}",
        ]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- model


@dataclass(frozen=True)
class DesignArrays:
    """Numeric view of a study design for the generator.

    Attributes
    ----------
    profile_ids : numpy.ndarray
        Profile ids, shape ``(P,)``.
    values : dict
        Factor or covariate name -> value per profile, shape ``(P,)`` [unit].
    level_index : dict
        Factor name -> index of the profile's level in the factor's levels, ``(P,)``.
    n_levels : dict
        Factor name -> number of levels.
    factor_names : tuple of str
    scale_min, scale_max : int
    high_min : int
        Smallest rating counted as high.
    """

    profile_ids: np.ndarray
    values: dict[str, np.ndarray]
    level_index: dict[str, np.ndarray]
    n_levels: dict[str, int]
    factor_names: tuple[str, ...]
    scale_min: int
    scale_max: int
    high_min: int


def design_arrays(study: Any) -> DesignArrays:
    """Extract profile values and level indices from a :class:`psychodrive.study.Study`.

    Parameters
    ----------
    study : Study
        Needs ``factors`` (``name``, ``levels``), ``profiles`` (``id``, ``levels``,
        ``covariates``) and ``scale`` (``min``, ``max``, ``high``).

    Returns
    -------
    DesignArrays
    """
    profiles = sorted(study.profiles, key=lambda p: p.id)
    pids = np.array([p.id for p in profiles], dtype=int)
    values: dict[str, np.ndarray] = {}
    level_index: dict[str, np.ndarray] = {}
    n_levels: dict[str, int] = {}
    for f in study.factors:
        lv = list(f.levels)
        vals = np.array([float(p.levels[f.name]) for p in profiles])
        values[f.name] = vals
        level_index[f.name] = np.array([int(np.argmin(np.abs(np.asarray(lv) - v))) for v in vals])
        n_levels[f.name] = len(lv)
    cov_names = sorted({k for p in profiles for k in p.covariates})
    for name in cov_names:
        if name in values:
            continue
        if not all(name in p.covariates for p in profiles):
            continue
        values[name] = np.array([float(p.covariates[name]) for p in profiles])
    return DesignArrays(
        profile_ids=pids,
        values=values,
        level_index=level_index,
        n_levels=n_levels,
        factor_names=tuple(f.name for f in study.factors),
        scale_min=int(study.scale.min),
        scale_max=int(study.scale.max),
        high_min=int(min(study.scale.high)),
    )


def check_spec_against_design(
    spec: SynthSpec, d: DesignArrays, study_criteria: Sequence[str]
) -> None:
    """Check that a spec fits a study design: same criteria, a cut point per scale step,
    effects and slopes only of the study's factors and covariates, one value per level.

    Raises
    ------
    PsychodriveError
        Naming the spec key at fault and what the design expects.
    """
    if sorted(spec.criterion_names) != sorted(study_criteria):
        raise PsychodriveError(
            f"spec criteria {list(spec.criterion_names)} do not match the study's criteria {list(study_criteria)}"
        )
    k = d.scale_max - d.scale_min
    for c in spec.criteria:
        key = f"criteria.{c.name}"
        if len(c.thresholds) != k:
            raise PsychodriveError(
                f"{key}.thresholds: expected {k} cut points for the scale {d.scale_min}..{d.scale_max}, got {len(c.thresholds)}"
            )
        for f, eff in c.effects.items():
            if f not in d.n_levels:
                raise PsychodriveError(
                    f"{key}.effects.{f}: expected a factor of the study {list(d.factor_names)}"
                )
            if len(eff) != d.n_levels[f]:
                raise PsychodriveError(
                    f"{key}.effects.{f}: expected {d.n_levels[f]} values (one per level), got {len(eff)}"
                )
        for key2 in ("slopes", "random_slopes"):
            for f in getattr(c, key2):
                if f not in d.values:
                    raise PsychodriveError(
                        f"{key}.{key2}.{f}: expected a factor or covariate of the study {sorted(d.values)}"
                    )
        if c.interaction is not None:
            if len(d.factor_names) != 2:
                raise PsychodriveError(f"{key}.interaction: needs a study with exactly two factors")
            shape = (d.n_levels[d.factor_names[0]], d.n_levels[d.factor_names[1]])
            if np.shape(c.interaction) != shape:
                raise PsychodriveError(
                    f"{key}.interaction: expected a {shape[0]}x{shape[1]} table, got {np.shape(c.interaction)}"
                )
        for pid in c.profile_effects:
            if pid not in d.profile_ids:
                raise PsychodriveError(f"{key}.profile_effects.{pid}: no such profile")
    for q in spec.quotas:
        if q.profile not in d.profile_ids:
            raise PsychodriveError(f"quota: profile {q.profile} is not a profile of the study")
    for i, m in enumerate(spec.missing):
        bad = [p for p in m.profiles if p not in d.profile_ids]
        if bad:  # a KeyError traceback in generate (fuzz review)
            raise PsychodriveError(
                f"missing[{i}].profiles: profile {bad[0]} is not a profile of the study "
                f"(profiles {', '.join(str(int(p)) for p in d.profile_ids)})"
            )


def latent_means(spec: SynthSpec, d: DesignArrays) -> np.ndarray:
    """Fixed part :math:`\\mu_c(p)` of the latent model.

    Parameters
    ----------
    spec : SynthSpec
    d : DesignArrays

    Returns
    -------
    numpy.ndarray
        Shape ``(P, C)`` in profile order of ``d`` and criterion order of ``spec`` [rating].
    """
    P = len(d.profile_ids)
    mu = np.zeros((P, len(spec.criteria)))
    for j, c in enumerate(spec.criteria):
        m = np.full(P, c.intercept)
        for f, eff in c.effects.items():
            m += np.asarray(eff)[d.level_index[f]]
        for f, b in c.slopes.items():
            x = d.values[f]
            m += b * (x - x.mean())
        if c.interaction is not None:
            fa, fb = d.factor_names
            m += np.asarray(c.interaction)[d.level_index[fa], d.level_index[fb]]
        for pid, v in c.profile_effects.items():
            m[d.profile_ids == pid] += v
        mu[:, j] = m
    return mu


def _normals(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    # Inverse-CDF normals from the bit generator's doubles: platform- and
    # NumPy-version-stable, unlike Generator.standard_normal's ziggurat stream.
    u = rng.random(shape)
    u = np.where(u == 0.0, np.finfo(float).tiny, u)
    return ndtri(u)


def simulate_latent(
    spec: SynthSpec,
    d: DesignArrays,
    n_subjects: int,
    rng: np.random.Generator,
    n_sims: int | None = None,
) -> np.ndarray:
    """Draw latent values for ``n_sims`` studies of ``n_subjects`` subjects.

    Parameters
    ----------
    spec : SynthSpec
    d : DesignArrays
    n_subjects : int
    rng : numpy.random.Generator
    n_sims : int or None
        Number of simulated studies; ``None`` gives a single study without the
        leading axis.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_sims, n_subjects, P, C)`` (or without ``n_sims``) [rating].
    """
    lead = (1 if n_sims is None else n_sims, n_subjects)
    C = len(spec.criteria)
    P = len(d.profile_ids)
    mu = latent_means(spec, d)
    sd_u = np.array([c.subject_sd for c in spec.criteria])
    sd_e = np.array([c.residual_sd for c in spec.criteria])
    L_u = np.linalg.cholesky(spec.subject_corr)
    L_e = np.linalg.cholesky(spec.residual_corr)
    slope_names = sorted({f for c in spec.criteria for f in c.random_slopes})
    z_u = _normals(rng, (*lead, C))
    u = (z_u @ L_u.T) * sd_u
    eta = mu + u[..., None, :]
    for f in slope_names:
        sd_g = np.array([c.random_slopes.get(f, 0.0) for c in spec.criteria])
        z_g = _normals(rng, (*lead, C))
        g = (z_g @ L_u.T) * sd_g
        x = d.values[f] - d.values[f].mean()
        eta = eta + g[..., None, :] * x[:, None]
    z_e = _normals(rng, (*lead, P, C))
    eta = eta + (z_e @ L_e.T) * sd_e
    return eta[0] if n_sims is None else eta


def simulate_ratings(spec: SynthSpec, d: DesignArrays, eta: np.ndarray) -> np.ndarray:
    """Turn latent values into ratings with the ordinal thresholds.

    Parameters
    ----------
    spec : SynthSpec
    d : DesignArrays
    eta : numpy.ndarray
        Latent values, last axis = criteria in spec order.

    Returns
    -------
    numpy.ndarray of int8
        Ratings on ``d.scale_min .. d.scale_max``, same shape as ``eta``.
    """
    out = np.empty(eta.shape, dtype=np.int8)
    for j, c in enumerate(spec.criteria):
        thr = np.asarray(c.thresholds)
        out[..., j] = d.scale_min + (eta[..., j, None] > thr).sum(axis=-1)
    return out


def generate(study: Any, spec: SynthSpec, seed: int | None = None) -> pd.DataFrame:
    """Generate one synthetic study dataset in the long layout.

    Parameters
    ----------
    study : Study
        The study definition (factors, profiles, criteria, scale).
    spec : SynthSpec
        Generator parameters.
    seed : int or None
        Overrides ``spec.seed``.

    Returns
    -------
    pandas.DataFrame
        Columns ``subject, profile, criterion, rating`` (rating is a nullable
        integer; missing cells are ``<NA>``), sorted by subject, profile, criterion.
    """
    d = design_arrays(study)
    check_spec_against_design(spec, d, [c.name for c in study.criteria])
    rng = np.random.default_rng(spec.seed if seed is None else seed)
    eta = simulate_latent(spec, d, spec.subjects, rng)
    ratings = simulate_ratings(spec, d, eta).astype(float)  # (n, P, C)
    ids = spec.subject_ids()
    crit_idx = {c: j for j, c in enumerate(spec.criterion_names)}
    prof_idx = {int(p): i for i, p in enumerate(d.profile_ids)}
    mask = np.ones(ratings.shape, dtype=bool)
    for m in spec.missing:
        for s in m.subjects:
            for p in m.profiles:
                mask[ids.index(s), prof_idx[p], :] = False
    for q in spec.quotas:
        i, j = prof_idx[q.profile], crit_idx[q.criterion]
        rated = np.flatnonzero(mask[:, i, j])
        if q.high > len(rated):
            raise PsychodriveError(
                f"quota for profile {q.profile}, {q.criterion}: {q.high} high ratings but only {len(rated)} subjects rate it"
            )
        order = rated[np.argsort(-eta[rated, i, j], kind="stable")]
        top, rest = order[: q.high], order[q.high :]
        ratings[top, i, j] = np.maximum(ratings[top, i, j], d.high_min)
        ratings[rest, i, j] = np.minimum(ratings[rest, i, j], d.high_min - 1)
    ratings[~mask] = np.nan
    n, P, C = ratings.shape
    df = pd.DataFrame(
        {
            "subject": np.repeat(ids, P * C),
            "profile": np.tile(np.repeat(d.profile_ids, C), n),
            "criterion": np.tile(list(spec.criterion_names), n * P),
            "rating": pd.array(ratings.reshape(-1), dtype="Float64").astype("Int64"),
        }
    )
    return df.sort_values(["subject", "profile", "criterion"], kind="stable").reset_index(drop=True)


def synth_study(
    study_dir: str | Path, spec_path: str | Path, seed: int | None = None, replace: bool = True
) -> Any:
    """Generate a dataset from a spec and write it through the normal ingest path.

    Parameters
    ----------
    study_dir : path-like
        Study folder holding ``study.toml``.
    spec_path : path-like
        Generator spec TOML.
    seed : int or None
        Overrides the spec's seed.
    replace : bool
        Replace stored ratings of the same subjects (a regenerated dataset
        replaces the previous one).

    Returns
    -------
    object
        The ingest report returned by :func:`psychodrive.ingest.ingest_dataframe`.
    """
    from psychodrive.ingest import ingest_dataframe, read_manifest
    from psychodrive.study import load_study

    study = load_study(study_dir)
    if not study.synthetic:
        raise PsychodriveError(
            f"{study.path / 'study.toml'}: [study] synthetic = false, but generated responses "
            "must be labelled synthetic; set synthetic = true (or generate into a copy of the study)"
        )
    collected = [
        str(e.get("file"))
        for e in read_manifest(study)["files"]
        if not str(e.get("file", "")).startswith(SOURCE_PREFIX)
    ]
    if collected:
        raise PsychodriveError(
            f"{study.manifest_path}: the study holds ingested questionnaire data "
            f"({', '.join(collected[:3])}); synth never mixes generated with collected responses"
        )
    spec = load_spec(spec_path)
    try:
        df = generate(study, spec, seed=seed)
    except InputError:
        raise
    except PsychodriveError as exc:  # a spec that does not fit the study: name the spec file
        msg = str(exc)
        if not msg.startswith(str(spec_path)):
            raise PsychodriveError(
                f"{spec_path}: {msg} (the study is {study.path / 'study.toml'})"
            ) from None
        raise
    stored = study.load_responses()
    stale = sorted(set(stored["subject"]) - set(df["subject"]))
    if stale:
        raise PsychodriveError(
            f"{study.responses_path}: holds subjects the spec does not generate "
            f"({', '.join(stale[:5])}{', ...' if len(stale) > 5 else ''}); a generated dataset "
            "replaces a whole study, so remove responses.csv and manifest.json first"
        )
    used_seed = spec.seed if seed is None else seed
    source = f"{SOURCE_PREFIX}{Path(spec_path).name}:seed={used_seed}"
    report = ingest_dataframe(
        Path(study_dir), df, source, replace=replace, supersede_prefix=SOURCE_PREFIX
    )
    # a spec whose effects and noise leave a criterion constant generated silently; its
    # analyses then fail on zero variance (study-CLI review)
    high = set(study.scale.high)
    for crit, values in rated_values(df).items():
        if len(values) == 1:
            report.messages.append(
                f"WARNING: {spec_path}: every generated {crit!r} rating is {int(values[0])}; "
                "the statistics cannot test a constant criterion (zero variance): check the "
                "spec's effects and noise for it"
            )
        elif study.predictors and len({int(v) in high for v in values}) == 1:
            side = "high" if int(values[0]) in high else "low"
            report.messages.append(
                f"WARNING: {spec_path}: every generated {crit!r} rating is {side} (high = "
                f"{sorted(high)}); the objectivation's logistic fit needs both high and low "
                "ratings"
            )
    return report
