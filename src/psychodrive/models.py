"""Objectivation model files: schema, the one loader, and prediction.

An objectivation model set maps drive-off predictors (e.g. mean jerk and maximum
acceleration) to the probability of a *high* rating for each criterion (thesis
Section 2.4.3, Eq. 2.2): ``P = 1 / (1 + exp(-z))`` with
``z = b0 + b1 * x1 + ... + bk * xk``.

Model files are JSON documents following :data:`SCHEMA_VERSION` (documented in
README.md, "Objectivation models"). They are read only through
:func:`load_model`, which validates every key and names what is wrong, and are
written only through :func:`save_model`. The thesis's Equations 3.1-3.3 ship as
the built-in model ``published`` (``data/published_model.json``).

Predictor names are study factor or covariate names (``mean_jerk``); each
predictor also names the drive-off metric column it corresponds to
(``mean_jerk_mps3``), see :data:`METRIC_COLUMNS`, so that a model fitted on a
study scores simulator or measurement tables directly.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from psychodrive._io import atomic_write_json, json_text
from psychodrive.errors import InputError

__all__ = [
    "SCHEMA_VERSION",
    "MODEL_FORMAT",
    "METRIC_COLUMNS",
    "Predictor",
    "CriterionModel",
    "ModelSet",
    "metric_column_for",
    "load_model",
    "save_model",
    "model_to_dict",
    "model_from_dict",
    "logistic",
]

SCHEMA_VERSION = 1
MODEL_FORMAT = "psychodrive-objectivation-model"

#: The one mapping from study factor/covariate names to drive-off metric columns
#: (simulator output, ``driveoff_sim`` metrics, measured drive-off tables).
METRIC_COLUMNS: dict[str, str] = {
    "max_acceleration": "max_acceleration_mps2",
    "mean_jerk": "mean_jerk_mps3",
    "response_time": "response_time_ms",
    "engine_speed_flare": "engine_speed_flare_rpm",
    "engine_speed_plateau": "engine_speed_plateau_rpm",
    "app": "app_pct",
}

_KINDS = ("binary", "ordinal")


def metric_column_for(name: str) -> str:
    """Drive-off metric column of a predictor name (the name itself if not mapped).

    Parameters
    ----------
    name : str
        Study factor or covariate name, e.g. ``"mean_jerk"``.

    Returns
    -------
    str
        Metric column, e.g. ``"mean_jerk_mps3"``.
    """
    return METRIC_COLUMNS.get(name, name)


def logistic(z: np.ndarray | float) -> np.ndarray:
    """Logistic function ``1 / (1 + exp(-z))`` (thesis Eq. 2.2), overflow-safe."""
    z = np.asarray(z, dtype=float)
    return np.exp(-np.logaddexp(0.0, -z))


@dataclass(frozen=True)
class Predictor:
    """One predictor of a model set.

    Attributes
    ----------
    name : str
        Study factor/covariate name (``mean_jerk``).
    unit : str
        Unit of the predictor values (``m/s^3``).
    column : str
        Drive-off metric column it corresponds to (``mean_jerk_mps3``).
    range : tuple of float or None
        ``(min, max)`` of the values the model was fitted on; ``None`` if unknown.
    """

    name: str
    unit: str
    column: str
    range: tuple[float, float] | None = None


@dataclass(frozen=True)
class CriterionModel:
    """The logistic model of one criterion.

    ``P(high) = logistic(intercept + slopes @ x)``. For ordinal (proportional-odds)
    fits, ``cutpoints`` holds the thresholds θ_1 < ... < θ_{K-1} of
    ``P(rating <= k) = logistic(θ_k - slopes @ x)`` and ``intercept`` is the
    equivalent binary intercept ``-θ_c`` for the cut ``c`` between low and high
    ratings, so both kinds predict ``P(high)`` the same way.

    Attributes
    ----------
    criterion : str
        Criterion name.
    intercept : float
        Intercept of the linear predictor.
    slopes : tuple of float
        One coefficient per predictor of the model set [1/unit].
    covariance : ndarray or None
        Ordinary (model-based) covariance of ``(intercept, *slopes)``; ``None`` if unknown.
    covariance_cluster : ndarray or None
        Subject-clustered (cluster-robust) covariance; ``None`` if unknown.
    cutpoints : tuple of (int, float) or None
        Ordinal thresholds ``(r, θ_r)`` with ``P(rating <= r) = logistic(θ_r - slopes·x)``
        (ordinal models only; one per observed rating except the highest).
    fit : dict
        Fit statistics (log-likelihood, AIC, AUC, ...); empty if unknown.
    """

    criterion: str
    intercept: float
    slopes: tuple[float, ...]
    covariance: np.ndarray | None = None
    covariance_cluster: np.ndarray | None = None
    cutpoints: tuple[tuple[int, float], ...] | None = None
    fit: dict[str, Any] = field(default_factory=dict)

    @property
    def coefficients(self) -> np.ndarray:
        """``(intercept, *slopes)`` as an array."""
        return np.array([self.intercept, *self.slopes], dtype=float)

    def linear_predictor(self, x: np.ndarray) -> np.ndarray:
        """``z = intercept + x @ slopes`` for an ``(n, k)`` predictor array."""
        x = np.asarray(x, dtype=float)
        return self.intercept + x @ np.asarray(self.slopes, dtype=float)


@dataclass(frozen=True)
class ModelSet:
    """Models of several criteria over common predictors (one model file).

    Attributes
    ----------
    name : str
        Model name (``published`` or the fitted study's name).
    kind : {"binary", "ordinal"}
        Dichotomised logistic regression or proportional-odds fit.
    predictors : tuple of Predictor
        Predictors in coefficient order.
    criteria : tuple of CriterionModel
        One model per criterion.
    study : str or None
        Study the models were fitted on.
    scale : tuple of int
        Rating scale ``(min, max)``.
    high : tuple of int
        Ratings counted as high (dichotomisation rule), e.g. ``(4, 5)``.
    provenance : str
        Where the coefficients come from.
    n_rows, n_subjects : int or None
        Size of the fitted data set.
    synthetic_data : bool
        The model was fitted on synthetic (generated) ratings; every report built on it
        says so.
    source : str
        ``"builtin"`` or the path the model was loaded from.
    """

    name: str
    kind: str
    predictors: tuple[Predictor, ...]
    criteria: tuple[CriterionModel, ...]
    study: str | None = None
    scale: tuple[int, int] = (1, 5)
    high: tuple[int, ...] = (4, 5)
    provenance: str = ""
    n_rows: int | None = None
    n_subjects: int | None = None
    synthetic_data: bool = False
    source: str = ""

    @property
    def predictor_names(self) -> tuple[str, ...]:
        """Predictor names in coefficient order."""
        return tuple(p.name for p in self.predictors)

    @property
    def criterion_names(self) -> tuple[str, ...]:
        """Criterion names in file order."""
        return tuple(c.criterion for c in self.criteria)

    def unestimated_warnings(self) -> list[str]:
        """What to say of criteria whose fit has no maximum-likelihood estimate.

        A model file written by ``psychodrive fit`` from (quasi-)separated ratings, or
        whose Newton iterations did not converge, holds the last Newton iterate: any
        boundary between the separated groups fits as well, so the probabilities it
        gives there are arbitrary (``score`` and ``validate`` used them without a word;
        stats review).

        Returns
        -------
        list of str
            One message per such criterion (empty for published or regular fits).
        """
        out = []
        for c in self.criteria:
            head = f"model {self.name!r}, criterion {c.criterion!r}"
            if c.fit.get("separation") is True:
                out.append(
                    f"{head}: its ratings are (quasi-)separated by the predictors, so the fit "
                    "has no maximum-likelihood estimate; its coefficients are the last Newton "
                    f"iterate and its p_{c.criterion} between the separated groups is arbitrary"
                )
            elif c.fit.get("converged") is False:
                out.append(
                    f"{head}: the fit's iterations did not converge; its coefficients are the "
                    f"last iterate, not the maximum-likelihood estimate, so its p_{c.criterion} "
                    "may be off"
                )
        return out

    def criterion(self, name: str) -> CriterionModel:
        """The model of criterion ``name``."""
        for c in self.criteria:
            if c.criterion == name:
                return c
        raise KeyError(f"model {self.name!r} has no criterion {name!r}; has {self.criterion_names}")

    def predictor_array(self, df: pd.DataFrame) -> np.ndarray:
        """``(n, k)`` predictor array from a table with predictor *name* columns."""
        missing = [p for p in self.predictor_names if p not in df.columns]
        if missing:
            raise InputError(
                f"table lacks predictor column(s) {missing} of model {self.name!r} "
                f"(expected columns {list(self.predictor_names)})"
            )
        return df.loc[:, list(self.predictor_names)].to_numpy(dtype=float)

    def predict(self, df: pd.DataFrame | np.ndarray) -> pd.DataFrame:
        """Probability of a high rating per criterion.

        Parameters
        ----------
        df : DataFrame or ndarray
            One column per predictor *name* (e.g. ``mean_jerk`` [m/s^3],
            ``max_acceleration`` [m/s^2]) or an ``(n, k)`` array in predictor order.
            Use :func:`psychodrive.scoring.score_table` for metric-column tables.

        Returns
        -------
        DataFrame
            Columns ``p_<criterion>`` (0-1), index of ``df``.
        """
        if isinstance(df, pd.DataFrame):
            x = self.predictor_array(df)
            index = df.index
        else:
            x = np.atleast_2d(np.asarray(df, dtype=float))
            if x.shape[1] != len(self.predictors):
                raise ValueError(
                    f"expected {len(self.predictors)} predictor columns, got {x.shape[1]}"
                )
            index = pd.RangeIndex(len(x))
        out = {f"p_{c.criterion}": logistic(c.linear_predictor(x)) for c in self.criteria}
        return pd.DataFrame(out, index=index)

    def predict_rows(self, df: pd.DataFrame, criterion: str = "criterion") -> np.ndarray:
        """Probability of a high rating of each row under its own criterion's model.

        Parameters
        ----------
        df : DataFrame
            One column per predictor *name* and the column ``criterion`` naming a
            criterion of the model per row (a tidy profile × criterion table).

        Returns
        -------
        ndarray
            ``(len(df),)`` P(high rating) (0-1).
        """
        probs = self.predict(df)
        return np.array(
            [probs.at[i, f"p_{c}"] for i, c in zip(df.index, df[criterion], strict=True)],
            dtype=float,
        )

    def outside_range(self, x: np.ndarray) -> np.ndarray:
        """Boolean ``(n,)``: row lies outside the fitted range of any predictor."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        flag = np.zeros(len(x), dtype=bool)
        for j, p in enumerate(self.predictors):
            if p.range is None:
                continue
            lo, hi = p.range
            # a tiny tolerance so that design levels read from text are "inside"
            tol = 1e-9 * max(1.0, abs(lo), abs(hi))
            flag |= (x[:, j] < lo - tol) | (x[:, j] > hi + tol)
        return flag


# ---------------------------------------------------------------- serialisation


def _matrix_or_none(m: np.ndarray | None) -> list[list[float]] | None:
    return None if m is None else np.asarray(m, dtype=float).tolist()


def model_to_dict(model: ModelSet) -> dict[str, Any]:
    """The JSON document of a model set (schema :data:`SCHEMA_VERSION`).

    Parameters
    ----------
    model : ModelSet

    Returns
    -------
    dict
        JSON-serialisable; :func:`model_from_dict` reads it back (a round trip).
    """
    terms = ["intercept", *model.predictor_names]
    return {
        "format": MODEL_FORMAT,
        "schema_version": SCHEMA_VERSION,
        "name": model.name,
        "kind": model.kind,
        "link": "logit",
        "study": model.study,
        "provenance": model.provenance,
        "dichotomization": {
            "scale": [int(model.scale[0]), int(model.scale[1])],
            "high": [int(h) for h in model.high],
        },
        "n_rows": model.n_rows,
        "n_subjects": model.n_subjects,
        "synthetic_data": bool(model.synthetic_data),
        "predictors": [
            {
                "name": p.name,
                "unit": p.unit,
                "column": p.column,
                "range": None if p.range is None else [float(p.range[0]), float(p.range[1])],
            }
            for p in model.predictors
        ],
        "criteria": [
            {
                "name": c.criterion,
                "terms": terms,
                "coefficients": [float(v) for v in c.coefficients],
                "covariance": _matrix_or_none(c.covariance),
                "covariance_cluster": _matrix_or_none(c.covariance_cluster),
                "cutpoints": None
                if c.cutpoints is None
                else [[int(r), float(t)] for r, t in c.cutpoints],
                "fit": dict(c.fit),
            }
            for c in model.criteria
        ],
    }


#: Largest magnitude of a logistic coefficient a model file may hold (per predictor unit).
MAX_COEFFICIENT = 1e6

#: The keys ``model_to_dict`` writes per predictor and per criterion (read back strictly).
_PREDICTOR_KEYS = frozenset({"name", "unit", "column", "range"})
_CRITERION_KEYS = frozenset(
    {"name", "terms", "coefficients", "covariance", "covariance_cluster", "cutpoints", "fit"}
)
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")


def _known_keys(ck: Any, obj: dict, path: str, known: frozenset[str]) -> None:
    """An unknown key of a predictor or criterion object is an error naming it (only the
    top-level keys were checked)."""
    extra = sorted(set(obj) - known)
    if extra:
        ck.fail(f"{path}{extra[0]}", f"no such key; expected only {sorted(known)}")


class _Checker:
    """Small helper that names the file and key of every schema violation."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, key: str, expected: str, got: Any = None) -> None:
        got_txt = "" if got is None else f", got {got!r}"[:200]
        raise InputError(f"{self.where}: key '{key}': expected {expected}{got_txt}")

    def get(
        self, obj: dict, key: str, path: str, types: type | tuple, *, nullable: bool = False
    ) -> Any:
        if key not in obj:
            self.fail(f"{path}{key}", "to be present")
        val = obj[key]
        if val is None and nullable:
            return None
        if isinstance(val, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
            self.fail(f"{path}{key}", _type_name(types), val)
        if not isinstance(val, types):
            self.fail(f"{path}{key}", _type_name(types) + (" or null" if nullable else ""), val)
        return val

    def number(self, val: Any, key: str) -> float:
        if (
            isinstance(val, bool)
            or not isinstance(val, int | float)
            or not math.isfinite(float(val))
        ):
            self.fail(key, "a finite number", val)
        return float(val)

    def matrix(self, val: Any, key: str, k: int) -> np.ndarray | None:
        if val is None:
            return None
        if (
            not isinstance(val, list)
            or len(val) != k
            or any(not isinstance(r, list) or len(r) != k for r in val)
        ):
            self.fail(key, f"null or a {k}x{k} matrix (list of {k} lists of {k} numbers)", val)
        m = np.array(
            [
                [self.number(v, f"{key}[{i}][{j}]") for j, v in enumerate(r)]
                for i, r in enumerate(val)
            ]
        )
        if not np.allclose(m, m.T, rtol=1e-8, atol=1e-12):
            self.fail(key, "a symmetric covariance matrix")
        if np.any(np.diag(m) < 0):
            self.fail(key, "non-negative variances on the diagonal")
        return m


def _type_name(types: type | tuple) -> str:
    names = {
        str: "a string",
        int: "an integer",
        float: "a number",
        list: "a list",
        dict: "an object",
        bool: "true/false",
    }
    ts = types if isinstance(types, tuple) else (types,)
    return " or ".join(names.get(t, t.__name__) for t in ts)


#: Top-level keys of a model document (``synthetic_data`` is optional, default false).
_TOP_KEYS = frozenset(
    {
        "format",
        "schema_version",
        "name",
        "kind",
        "link",
        "study",
        "provenance",
        "dichotomization",
        "n_rows",
        "n_subjects",
        "synthetic_data",
        "predictors",
        "criteria",
    }
)


def model_from_dict(doc: Any, *, where: str = "model", source: str = "") -> ModelSet:
    """Validate a model document and build the :class:`ModelSet`.

    Parameters
    ----------
    doc : dict
        The parsed JSON document (``format``, ``schema_version``, ``predictors`` with
        their units and ranges, ``criteria`` with coefficients per term, ...).
    where : str
        The file (or other source) named in error messages.
    source : str
        Where the model came from, kept on the model set.

    Returns
    -------
    ModelSet

    Raises
    ------
    InputError
        Naming ``where`` (file) and the offending key and what was expected.
    """
    ck = _Checker(where)
    if not isinstance(doc, dict):
        raise InputError(
            f"{where}: expected a JSON object at the top level, got {type(doc).__name__}"
        )
    fmt = doc.get("format")
    if fmt != MODEL_FORMAT:
        ck.fail("format", f"'{MODEL_FORMAT}' (is this an objectivation model file?)", fmt)
    version = ck.get(doc, "schema_version", "", int)
    if version != SCHEMA_VERSION:
        ck.fail(
            "schema_version",
            f"{SCHEMA_VERSION} (this psychodrive reads schema {SCHEMA_VERSION})",
            version,
        )
    name = ck.get(doc, "name", "", str)
    kind = ck.get(doc, "kind", "", str)
    if kind not in _KINDS:
        ck.fail("kind", f"one of {list(_KINDS)}", kind)
    link = ck.get(doc, "link", "", str)
    if link != "logit":
        ck.fail("link", "'logit'", link)
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; expected only {sorted(_TOP_KEYS)}")
    study = ck.get(doc, "study", "", str, nullable=True)
    provenance = ck.get(doc, "provenance", "", str)
    synthetic_data = doc.get("synthetic_data", False)
    if not isinstance(synthetic_data, bool):
        ck.fail("synthetic_data", "true or false", synthetic_data)
    dich = ck.get(doc, "dichotomization", "", dict)
    scale = ck.get(dich, "scale", "dichotomization.", list)
    if (
        len(scale) != 2
        or any(isinstance(v, bool) or not isinstance(v, int) for v in scale)
        or scale[0] >= scale[1]
    ):
        ck.fail("dichotomization.scale", "[min, max] integers with min < max", scale)
    high = ck.get(dich, "high", "dichotomization.", list)
    if (
        not high
        or any(isinstance(v, bool) or not isinstance(v, int) for v in high)
        or any(not scale[0] <= v <= scale[1] for v in high)
        or len(set(high)) != len(high)
        or len(high) == scale[1] - scale[0] + 1
    ):
        ck.fail(
            "dichotomization.high",
            f"a non-empty proper subset of distinct ratings in {scale[0]}..{scale[1]}",
            high,
        )
    n_rows = ck.get(doc, "n_rows", "", int, nullable=True)
    n_subjects = ck.get(doc, "n_subjects", "", int, nullable=True)

    preds_doc = ck.get(doc, "predictors", "", list)
    if not preds_doc:
        ck.fail("predictors", "at least one predictor")
    predictors: list[Predictor] = []
    for i, p in enumerate(preds_doc):
        path = f"predictors[{i}]."
        if not isinstance(p, dict):
            ck.fail(f"predictors[{i}]", "an object with name, unit, column, range", p)
        _known_keys(ck, p, path, _PREDICTOR_KEYS)
        pname = ck.get(p, "name", path, str)
        unit = ck.get(p, "unit", path, str)
        column = ck.get(p, "column", path, str)
        rng = ck.get(p, "range", path, list, nullable=True)
        if rng is not None:
            if len(rng) != 2:
                ck.fail(f"{path}range", "null or [min, max]", rng)
            lo = ck.number(rng[0], f"{path}range[0]")
            hi = ck.number(rng[1], f"{path}range[1]")
            if lo > hi:
                ck.fail(f"{path}range", "min <= max", rng)
            rng = (lo, hi)
        if not pname:
            ck.fail(f"{path}name", "a non-empty string", pname)
        predictors.append(Predictor(pname, unit, column, rng))
    pnames = [p.name for p in predictors]
    if len(set(pnames)) != len(pnames):
        ck.fail("predictors", "distinct predictor names", pnames)
    if len({p.column for p in predictors}) != len(predictors):
        ck.fail("predictors", "distinct predictor columns", [p.column for p in predictors])
    terms_expected = ["intercept", *pnames]
    k = len(terms_expected)

    crit_doc = ck.get(doc, "criteria", "", list)
    if not crit_doc:
        ck.fail("criteria", "at least one criterion")
    criteria: list[CriterionModel] = []
    for i, c in enumerate(crit_doc):
        path = f"criteria[{i}]."
        if not isinstance(c, dict):
            ck.fail(f"criteria[{i}]", "an object", c)
        _known_keys(ck, c, path, _CRITERION_KEYS)
        cname = ck.get(c, "name", path, str)
        if not cname or not set(cname) <= _NAME_CHARS or cname[0].isdigit():
            # a comma or newline in the name broke the p_<name> column of scores.csv
            ck.fail(
                f"{path}name",
                "a name of letters, digits and '_' (not starting with a digit)",
                cname,
            )
        terms = ck.get(c, "terms", path, list)
        if terms != terms_expected:
            ck.fail(
                f"{path}terms", f"{terms_expected} (intercept, then the predictors in order)", terms
            )
        coefs = ck.get(c, "coefficients", path, list)
        if len(coefs) != k:
            ck.fail(f"{path}coefficients", f"{k} numbers (one per term {terms_expected})", coefs)
        coefs = [ck.number(v, f"{path}coefficients[{j}]") for j, v in enumerate(coefs)]
        for j, v in enumerate(coefs):
            if abs(v) > MAX_COEFFICIENT:  # 1e308 overflowed the linear predictor to inf - inf
                ck.fail(
                    f"{path}coefficients[{j}]",
                    f"a logistic coefficient within ±{MAX_COEFFICIENT:g}",
                    v,
                )
        for key in ("covariance", "covariance_cluster"):
            if key not in c:
                ck.fail(f"{path}{key}", "to be present (null if unknown)")
        cov = ck.matrix(c["covariance"], f"{path}covariance", k)
        covc = ck.matrix(c["covariance_cluster"], f"{path}covariance_cluster", k)
        cuts = ck.get(c, "cutpoints", path, list, nullable=True)
        if kind == "ordinal":
            expected = "a list of [rating, threshold] pairs (P(rating <= r) = logistic(threshold - slopes·x)), ratings and thresholds strictly increasing"
            if not cuts or any(not isinstance(v, list) or len(v) != 2 for v in cuts):
                ck.fail(f"{path}cutpoints", expected, cuts)
            pairs = []
            for j, (r, t) in enumerate(cuts):
                if isinstance(r, bool) or not isinstance(r, int) or not scale[0] <= r < scale[1]:
                    ck.fail(
                        f"{path}cutpoints[{j}][0]",
                        f"an integer rating in {scale[0]}..{scale[1] - 1}",
                        r,
                    )
                pairs.append((int(r), ck.number(t, f"{path}cutpoints[{j}][1]")))
            if any(b[0] <= a[0] or b[1] <= a[1] for a, b in zip(pairs, pairs[1:], strict=False)):
                ck.fail(f"{path}cutpoints", expected, cuts)
            cuts = tuple(pairs)
        elif cuts is not None:
            ck.fail(f"{path}cutpoints", "null for a binary model", cuts)
        fit = ck.get(c, "fit", path, dict)
        criteria.append(CriterionModel(cname, coefs[0], tuple(coefs[1:]), cov, covc, cuts, fit))
    cnames = [c.criterion for c in criteria]
    if len(set(cnames)) != len(cnames):
        ck.fail("criteria", "distinct criterion names", cnames)
    return ModelSet(
        name=name,
        kind=kind,
        predictors=tuple(predictors),
        criteria=tuple(criteria),
        study=study,
        scale=(int(scale[0]), int(scale[1])),
        high=tuple(int(h) for h in high),
        provenance=provenance,
        n_rows=n_rows,
        n_subjects=n_subjects,
        synthetic_data=synthetic_data,
        source=source,
    )


def _builtin_text(name: str) -> str:
    return (
        resources.files("psychodrive")
        .joinpath("data", f"{name}_model.json")
        .read_text(encoding="utf-8")
    )


BUILTIN_MODELS = ("published",)


def load_model(spec: str | os.PathLike[str] | ModelSet) -> ModelSet:
    """Load a model set: the built-in ``"published"`` model or a model file.

    This is the one loader of objectivation models (psychodrive and driveoff_sim).

    Parameters
    ----------
    spec : str, path or ModelSet
        ``"published"`` (thesis Eqs. 3.1-3.3), or the path of a JSON model file
        written by ``psychodrive fit``. A :class:`ModelSet` is returned unchanged.

    Returns
    -------
    ModelSet

    Raises
    ------
    InputError
        If the file is missing, is not JSON, or violates the schema (the message
        names the file and the key at fault).
    """
    if isinstance(spec, ModelSet):
        return spec
    if isinstance(spec, str) and spec in BUILTIN_MODELS:
        doc = json.loads(_builtin_text(spec))
        return model_from_dict(doc, where=f"built-in model '{spec}'", source="builtin")
    path = Path(spec)
    if not path.is_file():
        builtin = ", ".join(repr(b) for b in BUILTIN_MODELS)
        what = "is a folder" if path.is_dir() else "does not exist"
        hint = ""
        if path.is_dir():
            found = sorted(p.name for p in path.glob("objectivation*.json"))
            hint = f"; it holds {', '.join(found)}" if found else ""
        raise InputError(
            f"model file {path} {what}{hint} (give a model JSON file or a built-in model: "
            f"{builtin})"
        )
    from psychodrive._read import read_utf8_text

    text = read_utf8_text(
        path, str(path), "model file", "save it as UTF-8 (psychodrive fit writes UTF-8)"
    )
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not a valid JSON model file ({exc})") from None
    return model_from_dict(doc, where=str(path), source=str(path))


def save_model(model: ModelSet, path: str | os.PathLike[str]) -> Path:
    """Write a model set as a JSON model file (atomically).

    The document is validated with the loader before writing, so a file written
    here always loads.

    Parameters
    ----------
    model : ModelSet
        The fitted (or published) models.
    path : path
        The JSON file to write (replaced atomically; refused if read-only).

    Returns
    -------
    Path
        The file written.
    """
    from psychodrive._io import check_replaceable

    doc = model_to_dict(model)
    model_from_dict(json.loads(json_text(doc)), where=str(path))
    check_replaceable([path])  # a clear refusal, not a PermissionError traceback
    return atomic_write_json(path, doc)
