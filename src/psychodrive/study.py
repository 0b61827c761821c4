"""Study definitions: ``studies/<name>/study.toml`` loaded into frozen objects.

A study is data, not code. Its definition names the factors (with units and
numeric levels), the drive-off profiles (profile number → factor levels, plus
optional numeric covariates), the rating criteria with their scale anchors, the
rating scale and the rule that counts a rating as *high* for objectivation, the
significance level, optional ingest layout hints and the predictors of the
objectivation models. Everything downstream reads it; nothing hard-codes a study.

The schema is documented in the README ("Study definition"). :func:`load_study`
validates it and raises :class:`~psychodrive.errors.StudyDefinitionError` naming
the file and key at fault.
"""

from __future__ import annotations

import difflib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from psychodrive.errors import InputError, StudyDefinitionError

__all__ = [
    "Scale",
    "Factor",
    "Criterion",
    "Profile",
    "IngestHints",
    "Study",
    "load_study",
    "find_studies",
    "RESPONSE_COLUMNS",
    "natural_key",
]

RESPONSE_COLUMNS = ("subject", "profile", "criterion", "rating")
DEFAULT_MISSING_CODES = ("", "-9", "-1")
_NAME_OK = set("abcdefghijklmnopqrstuvwxyz0123456789_")


@dataclass(frozen=True)
class Scale:
    """Rating scale: integer ratings ``min..max``; ``high`` are counted as a high rating."""

    min: int
    max: int
    high: tuple[int, ...]


@dataclass(frozen=True)
class Factor:
    """A within-subject factor with its unit and ascending numeric levels."""

    name: str
    unit: str
    levels: tuple[float, ...]


@dataclass(frozen=True)
class Criterion:
    """A rating criterion with its low and high anchor words and item-name aliases."""

    name: str
    low: str
    high: str
    aliases: tuple[str, ...] = ()


@dataclass(frozen=True)
class Profile:
    """A drive-off profile: its number, a level per factor, optional numeric covariates."""

    id: int
    levels: dict[str, float]
    covariates: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class IngestHints:
    """Layout hints for questionnaire exports.

    ``pattern`` names the per-criterion-and-profile columns of a one-row-per-subject
    export (placeholders ``{criterion}`` and ``{profile}``); ``subject_column``
    names the subject-ID column when it is not ``subject``; ``missing_codes`` are
    the cell values that mean "no answer".
    """

    pattern: str = "{criterion}_{profile}"
    subject_column: str | None = None
    missing_codes: tuple[str, ...] = DEFAULT_MISSING_CODES


@dataclass(frozen=True)
class Study:
    """A loaded, validated study definition (see the README for the TOML schema)."""

    name: str
    title: str
    description: str
    synthetic: bool
    alpha: float
    design: str
    scale: Scale
    factors: tuple[Factor, ...]
    criteria: tuple[Criterion, ...]
    profiles: tuple[Profile, ...]
    ingest: IngestHints
    predictors: tuple[str, ...]
    validation: str | None
    path: Path
    covariate_units: dict[str, str] = field(default_factory=dict)

    # ------------------------------------------------------------------ names
    @property
    def factor_names(self) -> tuple[str, ...]:
        """Factor names in definition order (first factor = ``A``)."""
        return tuple(f.name for f in self.factors)

    @property
    def criterion_names(self) -> tuple[str, ...]:
        """Criterion names in definition order."""
        return tuple(c.name for c in self.criteria)

    @property
    def profile_ids(self) -> tuple[int, ...]:
        """Profile numbers in definition order."""
        return tuple(p.id for p in self.profiles)

    @property
    def covariate_names(self) -> tuple[str, ...]:
        """Names of the profile covariates (sorted)."""
        names: set[str] = set()
        for p in self.profiles:
            names.update(p.covariates)
        return tuple(sorted(names))

    @property
    def responses_path(self) -> Path:
        """The canonical responses file ``<study dir>/responses.csv``."""
        return self.path / "responses.csv"

    @property
    def manifest_path(self) -> Path:
        """The ingest manifest ``<study dir>/manifest.json``."""
        return self.path / "manifest.json"

    def factor(self, name: str) -> Factor:
        """The factor called ``name``."""
        for f in self.factors:
            if f.name == name:
                return f
        raise KeyError(name)

    def unit_of(self, name: str) -> str:
        """Unit of a factor or covariate ``name`` (``""`` when none is declared)."""
        for f in self.factors:
            if f.name == name:
                return f.unit
        if name in self.covariate_units:
            return self.covariate_units[name]
        if name in self.covariate_names:
            return ""
        raise KeyError(f"{name!r} is neither a factor nor a covariate of study {self.name!r}")

    def criterion_lookup(self) -> dict[str, str]:
        """Map every accepted item name (name and aliases, case-folded) to the criterion name."""
        out: dict[str, str] = {}
        for c in self.criteria:
            for key in (c.name, *c.aliases):
                out[key.casefold()] = c.name
        return out

    # ------------------------------------------------------------------ tables
    def profile_table(self) -> pd.DataFrame:
        """Profiles as a table: ``profile``, one column per factor, one per covariate."""
        rows = []
        covs = self.covariate_names
        for p in self.profiles:
            row: dict[str, Any] = {"profile": p.id}
            row.update({f: p.levels[f] for f in self.factor_names})
            row.update({c: p.covariates.get(c, math.nan) for c in covs})
            rows.append(row)
        return pd.DataFrame(rows, columns=["profile", *self.factor_names, *covs])

    def empty_responses(self) -> pd.DataFrame:
        """An empty canonical responses table with the right columns and dtypes."""
        df = pd.DataFrame({c: pd.Series(dtype=object) for c in RESPONSE_COLUMNS})
        return _finish_canonical(df, self)

    def load_responses(self) -> pd.DataFrame:
        """Read the canonical responses table (empty table when nothing was ingested).

        Returns
        -------
        pandas.DataFrame
            Columns ``subject`` (str), ``profile`` (int), ``criterion`` (str),
            ``rating`` (nullable ``Int64``; missing answers are ``<NA>``), then one
            column per factor (numeric level) and one per covariate.
        """
        if not self.responses_path.exists():
            return self.empty_responses()
        from psychodrive._read import read_csv_table

        # the checked reader: a hand edit with a field too many had shifted the columns (30
        # wrong messages, fuzz review); it also gives each row's file line (blank lines
        # counted) for the messages
        raw = read_csv_table(
            self.responses_path,
            "responses file",
            number_columns=("profile", "rating"),
            dtype={"subject": str, "criterion": str},
            keep_default_na=False,
            na_values={"rating": [""]},
        )
        missing = [c for c in RESPONSE_COLUMNS if c not in raw.columns]
        if missing:
            raise InputError(
                f"{self.responses_path}: missing column(s) {missing}; expected {list(RESPONSE_COLUMNS)}"
            )
        _check_stored(raw, self)
        out = _finish_canonical(raw[list(RESPONSE_COLUMNS)], self)
        out.attrs["stale_levels"] = _stale_levels(raw, self)
        return out

    def wide_array(
        self, responses: pd.DataFrame | None = None
    ) -> tuple[np.ndarray, tuple[str, ...], dict[str, str]]:
        """Complete subjects as an array ``Y[subject, a, b, criterion]``.

        A thin front to :func:`psychodrive.stats.prepare_rm` with the study's
        factor levels and criterion order. Subjects missing any cell of any
        criterion are excluded (listwise, as SPSS).

        Returns
        -------
        Y : numpy.ndarray
            Ratings, shape ``(n_subjects, n_levels_A, n_levels_B, n_criteria)``.
        subjects : tuple of str
            Subject IDs of the rows of ``Y`` (natural sort order).
        excluded : dict
            Excluded subject ID → reason.
        """
        from psychodrive.stats import prepare_rm

        if self.design != "factorial" or len(self.factors) != 2:
            raise StudyDefinitionError(
                f"{self.path / 'study.toml'}: wide_array needs a two-factor factorial design"
            )
        df = self.load_responses() if responses is None else responses
        if len(df) == 0:
            shape = (0, *(len(f.levels) for f in self.factors), len(self.criteria))
            return np.empty(shape), (), {}
        rm = prepare_rm(
            df,
            within=self.factor_names,
            levels={f.name: f.levels for f in self.factors},
            criteria=self.criterion_names,
        )
        return rm.Y, rm.subjects, dict(rm.exclusion_reasons)


def absent_cells(
    rows: pd.DataFrame, study: Study, subjects: list[str] | None = None
) -> dict[str, list[tuple[int, str]]]:
    """Design cells (profile, criterion) that ``rows`` hold for none of a subject's rows.

    Parameters
    ----------
    rows : pandas.DataFrame
        At least ``subject, profile, criterion``.
    study : Study
        The design (profiles × criteria).
    subjects : list of str, optional
        The subjects to check (default: those in ``rows``).

    Returns
    -------
    dict
        Subject → its absent cells in design order, for subjects lacking any (natural
        subject order).
    """
    design = [(p.id, c) for p in study.profiles for c in study.criterion_names]
    have: dict[str, set[tuple[int, str]]] = {}
    for s_, p_, c_ in rows[["subject", "profile", "criterion"]].itertuples(index=False, name=None):
        have.setdefault(str(s_), set()).add((int(p_), str(c_)))
    out: dict[str, list[tuple[int, str]]] = {}
    for subj in sorted(have if subjects is None else subjects, key=natural_key):
        got = have.get(subj, set())
        absent = [cell for cell in design if cell not in got]
        if absent:
            out[subj] = absent
    return out


def natural_key(text: str) -> tuple:
    """Sort key that orders ``s2`` before ``s10`` (digit runs compared as numbers)."""
    parts = []
    for is_digit, run in itertools.groupby(str(text), key=str.isdigit):
        s = "".join(run)
        parts.append((0, int(s), s) if is_digit else (1, 0, s))
    return tuple(parts)


def _stale_levels(raw: pd.DataFrame, study: Study) -> list[str]:
    """Factor and covariate columns of ``responses.csv`` that disagree with study.toml.

    The analysis takes the levels from study.toml (ingest wrote them into the file as a
    copy); a hand-edited column, or study.toml edited after the ingest, disagreed silently
    (review). One message per column, naming the first profile and both values.
    """
    out = []
    ptab = study.profile_table().set_index("profile")
    prof = pd.to_numeric(raw["profile"], errors="coerce")
    for col in ptab.columns:
        if col not in raw.columns:
            continue
        stored = pd.to_numeric(raw[col], errors="coerce").to_numpy(dtype=float)
        want = prof.map(ptab[col]).to_numpy(dtype=float)
        both = np.isfinite(stored) & np.isfinite(want)
        bad = np.flatnonzero(
            (both & ~np.isclose(stored, want, rtol=1e-9, atol=1e-12))
            | (np.isfinite(stored) != np.isfinite(want))
        )
        if bad.size:
            i = int(bad[0])
            out.append(
                f"{study.responses_path}: column {col!r} holds {stored[i]:g} for profile "
                f"{int(prof.iloc[i])} where {study.path / 'study.toml'} gives {want[i]:g} "
                f"({bad.size} row(s)); the analysis uses study.toml's levels (to refresh the "
                "file, move responses.csv and manifest.json aside and ingest the "
                "questionnaires again: re-ingesting a recorded file changes nothing)"
            )
    return out


def _check_stored(raw: pd.DataFrame, study: Study) -> None:
    """Refuse a hand-edited ``responses.csv`` that breaks the study (row = file line)."""
    from psychodrive._read import file_row

    def row(i: int) -> int:
        return file_row(raw, int(i))

    problems: list[str] = []
    file = study.responses_path
    rating = pd.to_numeric(raw["rating"], errors="coerce")
    bad = raw["rating"].notna() & (
        rating.isna()
        | (rating != rating.round())
        | ~rating.between(study.scale.min, study.scale.max)
    )
    for i in np.flatnonzero(bad.to_numpy())[:10]:
        v, cell = rating.iat[i], raw["rating"].iat[i]
        if math.isfinite(v) and v == round(v):  # an integer, outside the scale (ingest's words)
            problems.append(
                f"row {row(i)}, column 'rating': {v:.15g} is outside the scale "
                f"{study.scale.min}..{study.scale.max}"
            )
        else:
            problems.append(
                f"row {row(i)}, column 'rating': '{cell}' is not an integer in "
                f"{study.scale.min}..{study.scale.max}"
            )
    # an emptied subject cell was analysed as a subject '' (fuzz review)
    for i in np.flatnonzero(raw["subject"].astype(str).str.strip().eq("").to_numpy())[:10]:
        problems.append(f"row {row(i)}, column 'subject': empty subject ID")
    profile = pd.to_numeric(raw["profile"], errors="coerce")
    for i in np.flatnonzero(~profile.isin(study.profile_ids).to_numpy())[:10]:
        problems.append(
            f"row {row(i)}, column 'profile': unknown profile '{raw['profile'].iat[i]}'"
        )
    crit_ok = raw["criterion"].isin(study.criterion_names).to_numpy()
    for i in np.flatnonzero(~crit_ok)[:10]:
        problems.append(
            f"row {row(i)}, column 'criterion': unknown criterion '{raw['criterion'].iat[i]}'"
        )
    # one rating per (subject, profile, criterion): a repeated cell was dropped silently by
    # ingest and fit (analyze refused it)
    key = raw[["subject", "profile", "criterion"]].astype(str)
    dup = key.duplicated(keep=False).to_numpy()
    if dup.any():
        first = key[dup].iloc[0]
        same = np.flatnonzero((key == first).all(axis=1).to_numpy())
        problems.append(
            f"rows {', '.join(str(row(i)) for i in same)}: subject {first['subject']!r}, profile "
            f"{first['profile']}, criterion {first['criterion']!r} is stored more than once"
        )
    if problems:
        raise InputError(
            f"{file}: does not match {study.path / 'study.toml'} (edited by hand? restore it, or "
            "move responses.csv and manifest.json aside and ingest the questionnaires "
            "again):\n  " + "\n  ".join(problems)
        )


def _finish_canonical(df: pd.DataFrame, study: Study) -> pd.DataFrame:
    """Add factor/covariate columns, fix dtypes and sort a tidy responses table."""
    out = pd.DataFrame(
        {
            "subject": df["subject"].astype(str).to_numpy(),
            "profile": pd.to_numeric(df["profile"]).astype("int64").to_numpy(),
            "criterion": df["criterion"].astype(str).to_numpy(),
            "rating": pd.array(pd.to_numeric(df["rating"]), dtype="Int64"),
        }
    )
    ptab = study.profile_table()
    out = out.merge(ptab, on="profile", how="left", validate="many_to_one")
    crit_order = {c: i for i, c in enumerate(study.criterion_names)}
    subjects = sorted(pd.unique(out["subject"]), key=natural_key)
    subj_rank = out["subject"].map({s: i for i, s in enumerate(subjects)}).to_numpy()
    crit_rank = out["criterion"].map(crit_order).fillna(len(crit_order)).to_numpy()
    order = np.lexsort((crit_rank, out["profile"].to_numpy(), subj_rank))
    return out.iloc[order].reset_index(drop=True)


# ---------------------------------------------------------------------- loading


class _Ctx:
    def __init__(self, file: Path):
        self.file = file

    def fail(self, key: str, msg: str) -> StudyDefinitionError:
        return StudyDefinitionError(f"{self.file}: key '{key}': {msg}")


def _get(
    ctx: _Ctx, table: dict, key: str, where: str, kind: type | tuple, required=True, default=None
):
    if key not in table:
        if required:
            raise ctx.fail(f"{where}.{key}" if where else key, "is required but missing")
        return default
    val = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds and isinstance(val, int) and not isinstance(val, bool):
        val = float(val)
    if not isinstance(val, kinds) or (isinstance(val, bool) and bool not in kinds):
        names = " or ".join(k.__name__ for k in kinds)
        raise ctx.fail(f"{where}.{key}" if where else key, f"expected {names}, got {val!r}")
    return val


#: Longest name: a study's name becomes folder and file names (300 characters failed later
#: in `analyze` with "File name too long"; review)
MAX_NAME_LENGTH = 64


def _check_name(ctx: _Ctx, key: str, name: str) -> str:
    if not name or not set(name) <= _NAME_OK or name[0].isdigit():
        raise ctx.fail(
            key,
            f"{name!r} is not a valid name (lower-case letters, digits and '_', not starting with a digit)",
        )
    if len(name) > MAX_NAME_LENGTH:
        raise ctx.fail(key, f"a name of {len(name)} characters; expected at most {MAX_NAME_LENGTH}")
    return name


def _number(ctx: _Ctx, key: str, val: Any) -> float:
    if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
        raise ctx.fail(key, f"expected a finite number, got {val!r}")
    return float(val)


def _no_unknown_keys(
    ctx: _Ctx, table: dict, where: str, known: tuple[str, ...], what: str = "unknown key"
) -> None:
    """Refuse a key the schema does not know (a typo such as ``alias`` or ``predictor`` was
    ignored silently: the aliases never matched, the models were dropped; review).
    ``where`` is the table's key path (``""`` for the top level)."""
    extra = sorted(set(table) - set(known))
    if extra:
        close = difflib.get_close_matches(extra[0], known, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        key = f"{where}.{extra[0]}" if where else extra[0]
        raise ctx.fail(key, f"{what}{hint}; expected {', '.join(known)}")


_KNOWN_TOP = {
    "study",
    "scale",
    "factors",
    "criteria",
    "profiles",
    "ingest",
    "objectivation",
    "covariate_units",
}


def load_study(path: str | Path) -> Study:
    """Load and validate a study definition.

    Parameters
    ----------
    path : str or pathlib.Path
        The study folder, or its ``study.toml``.

    Returns
    -------
    Study

    Raises
    ------
    StudyDefinitionError
        When the file is missing, is not TOML, or breaks the schema; the message
        names the file and the key.
    """
    path = Path(path)
    if path.is_file() and path.suffix != ".toml":
        # e.g. a questionnaire given where the study folder belongs (ingest FILE ...)
        raise StudyDefinitionError(
            f"{path}: is a file; expected a study folder (one holding a study.toml)"
        )
    if not path.exists():
        raise StudyDefinitionError(f"{path}: no such study folder")
    file = path if path.suffix == ".toml" else path / "study.toml"
    ctx = _Ctx(file)
    if not file.is_file():
        raise StudyDefinitionError(f"{file}: no study definition found (expected a study.toml)")
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise StudyDefinitionError(f"{file}: not valid TOML ({exc})") from exc
    _no_unknown_keys(ctx, data, "", tuple(sorted(_KNOWN_TOP)), "unknown top-level key")

    st = _get(ctx, data, "study", "", dict)
    name = _check_name(ctx, "study.name", _get(ctx, st, "name", "study", str))
    title = _get(ctx, st, "title", "study", str, required=False, default=name)
    description = _get(ctx, st, "description", "study", str, required=False, default="")
    synthetic = _get(ctx, st, "synthetic", "study", bool)
    alpha = _get(ctx, st, "alpha", "study", float, required=False, default=0.05)
    if not 0 < alpha < 1:
        raise ctx.fail("study.alpha", f"must lie in (0, 1), got {alpha}")
    design = _get(ctx, st, "design", "study", str, required=False, default="factorial")
    if design not in ("factorial", "profiles"):
        raise ctx.fail("study.design", f"expected 'factorial' or 'profiles', got {design!r}")
    validation = _get(ctx, st, "validation", "study", str, required=False, default=None)
    if validation is not None and (
        not validation.strip()
        or "/" in validation
        or "\\" in validation
        or validation in (".", "..")
        # "File name too long" without the key (fuzz review); the limit is in bytes
        or len(validation.encode("utf-8")) > 255
    ):
        # a sibling folder's name, not a path ("../../etc" was accepted)
        raise ctx.fail(
            "study.validation",
            f"{validation!r} is not a folder name (the validation study is a sibling folder "
            "of this study, named without a path)",
        )
    own = file.resolve().parent
    sibling = own.parent / validation if validation is not None else None
    if sibling is not None and (
        validation == own.name or (sibling.exists() and sibling.resolve() == own)
    ):  # by name or through a link to this folder (review finding)
        raise ctx.fail(
            "study.validation",
            f"{validation!r} is this study's own folder (a validation study is another study, "
            "a sibling folder, whose subjects did not enter the fit)",
        )
    _no_unknown_keys(
        ctx,
        st,
        "study",
        ("name", "title", "description", "synthetic", "alpha", "design", "validation"),
    )

    sc = _get(ctx, data, "scale", "", dict)
    _no_unknown_keys(ctx, sc, "scale", ("min", "max", "high"))
    smin = _get(ctx, sc, "min", "scale", int)
    smax = _get(ctx, sc, "max", "scale", int)
    if smax <= smin:
        raise ctx.fail("scale.max", f"must be greater than scale.min ({smin}), got {smax}")
    if smax - smin > 200:
        # a rating scale has at most 201 points (0..100 or -100..100 visual analogue);
        # 10000 hung the report's rating axis and 1e9 exhausted memory (review finding)
        raise ctx.fail(
            "scale.max",
            f"expected a scale of at most 201 points (max - min <= 200, e.g. 0..100 or "
            f"-100..100), got {smin}..{smax}",
        )
    high = _get(ctx, sc, "high", "scale", list)
    if not high or not all(
        isinstance(h, int) and not isinstance(h, bool) and smin <= h <= smax for h in high
    ):
        raise ctx.fail(
            "scale.high",
            f"expected a non-empty list of integer ratings within {smin}..{smax}, got {high!r}",
        )
    if set(range(smin, smax + 1)) <= set(high):
        # nothing would count as low: every objectivation fit fails (review)
        raise ctx.fail(
            "scale.high",
            f"{high!r} counts every rating of {smin}..{smax} as high; leave at least one low",
        )
    scale = Scale(smin, smax, tuple(sorted(set(high))))

    facs_raw = _get(ctx, data, "factors", "", list)
    factors: list[Factor] = []
    for i, f in enumerate(facs_raw):
        w = f"factors[{i}]"
        if not isinstance(f, dict):
            raise ctx.fail(w, "expected a table")
        _no_unknown_keys(ctx, f, w, ("name", "unit", "levels"))
        fname = _check_name(ctx, f"{w}.name", _get(ctx, f, "name", w, str))
        unit = _get(ctx, f, "unit", w, str)
        levels = _get(ctx, f, "levels", w, list)
        lv = tuple(_number(ctx, f"{w}.levels", v) for v in levels)
        if len(lv) < 2:
            raise ctx.fail(f"{w}.levels", f"need at least 2 levels, got {len(lv)}")
        if any(b <= a for a, b in zip(lv, lv[1:], strict=False)):
            raise ctx.fail(f"{w}.levels", f"levels must be strictly ascending, got {list(lv)}")
        factors.append(Factor(fname, unit, lv))
    fnames = [f.name for f in factors]
    if len(set(fnames)) != len(fnames):
        raise ctx.fail("factors", f"duplicate factor names {fnames}")
    if design == "factorial" and len(factors) != 2:
        raise ctx.fail("factors", f"a factorial study needs exactly 2 factors, got {len(factors)}")
    if not factors:
        raise ctx.fail("factors", "at least one factor is required")

    crits_raw = _get(ctx, data, "criteria", "", list)
    criteria: list[Criterion] = []
    for i, c in enumerate(crits_raw):
        w = f"criteria[{i}]"
        if not isinstance(c, dict):
            raise ctx.fail(w, "expected a table")
        _no_unknown_keys(ctx, c, w, ("name", "low", "high", "aliases"))
        cname = _check_name(ctx, f"{w}.name", _get(ctx, c, "name", w, str))
        aliases = _get(ctx, c, "aliases", w, list, required=False, default=[])
        if not all(isinstance(a, str) and a for a in aliases):
            raise ctx.fail(f"{w}.aliases", "expected a list of non-empty strings")
        criteria.append(
            Criterion(
                cname, _get(ctx, c, "low", w, str), _get(ctx, c, "high", w, str), tuple(aliases)
            )
        )
    if not criteria:
        raise ctx.fail("criteria", "at least one criterion is required")
    seen: dict[str, str] = {}
    for c in criteria:
        for key in (c.name, *c.aliases):
            k = key.casefold()
            if k in seen:
                raise ctx.fail(
                    "criteria", f"item name {key!r} used by both {seen[k]!r} and {c.name!r}"
                )
            seen[k] = c.name

    profs_raw = _get(ctx, data, "profiles", "", list)
    profiles: list[Profile] = []
    for i, p in enumerate(profs_raw):
        w = f"profiles[{i}]"
        if not isinstance(p, dict):
            raise ctx.fail(w, "expected a table")
        pid = _get(ctx, p, "id", w, int)
        levels: dict[str, float] = {}
        for f in factors:
            if f.name not in p:
                raise ctx.fail(
                    f"{w}.{f.name}", f"profile {pid} gives no level for factor {f.name!r}"
                )
            v = _number(ctx, f"{w}.{f.name}", p[f.name])
            if not any(math.isclose(v, lv, rel_tol=0, abs_tol=1e-9) for lv in f.levels):
                raise ctx.fail(
                    f"{w}.{f.name}", f"{v:g} is not a level of {f.name!r} {list(f.levels)}"
                )
            levels[f.name] = next(
                lv for lv in f.levels if math.isclose(v, lv, rel_tol=0, abs_tol=1e-9)
            )
        covs = {}
        for k, v in p.items():
            if k in ("id", *fnames):
                continue
            _check_name(ctx, f"{w}.{k}", k)
            covs[k] = _number(ctx, f"{w}.{k}", v)
        profiles.append(Profile(pid, levels, covs))
    ids = [p.id for p in profiles]
    dup_ids = sorted({i for i in ids if ids.count(i) > 1})
    if dup_ids:
        raise ctx.fail("profiles", f"duplicate profile id(s) {dup_ids}")
    if not profiles:
        raise ctx.fail("profiles", "at least one profile is required")
    if design == "factorial":
        cells: dict[tuple, list[int]] = {}
        for p in profiles:
            cells.setdefault(tuple(p.levels[f] for f in fnames), []).append(p.id)
        problems = []
        for combo in itertools.product(*(f.levels for f in factors)):
            got = cells.get(combo, [])
            desc = ", ".join(f"{n}={v:g}" for n, v in zip(fnames, combo, strict=True))
            if not got:
                problems.append(f"cell ({desc}) is missing")
            elif len(got) > 1:
                problems.append(f"cell ({desc}) is duplicated by profiles {got}")
        if problems:
            raise ctx.fail(
                "profiles",
                "profiles must form the full factorial of the factors: " + "; ".join(problems),
            )

    cov_names = {k for p in profiles for k in p.covariates}
    cov_units_raw = _get(ctx, data, "covariate_units", "", dict, required=False, default={})
    cov_units: dict[str, str] = {}
    for k, v in cov_units_raw.items():
        if k not in cov_names:
            raise ctx.fail(f"covariate_units.{k}", f"no profile has a covariate {k!r}")
        if not isinstance(v, str):
            raise ctx.fail(f"covariate_units.{k}", f"expected a unit string, got {v!r}")
        cov_units[k] = v

    ing = _get(ctx, data, "ingest", "", dict, required=False, default={})
    _no_unknown_keys(ctx, ing, "ingest", ("pattern", "subject_column", "missing_codes"))
    pattern = _get(
        ctx, ing, "pattern", "ingest", str, required=False, default="{criterion}_{profile}"
    )
    if pattern.count("{criterion}") != 1 or pattern.count("{profile}") != 1:
        # a repeated placeholder made the column regex fail to compile (fuzz review)
        raise ctx.fail(
            "ingest.pattern",
            f"must contain {{criterion}} and {{profile}} once each, got {pattern!r}",
        )
    subject_column = _get(ctx, ing, "subject_column", "ingest", str, required=False, default=None)
    missing_codes = _get(
        ctx,
        ing,
        "missing_codes",
        "ingest",
        list,
        required=False,
        default=list(DEFAULT_MISSING_CODES),
    )
    if not all(isinstance(m, str | int) and not isinstance(m, bool) for m in missing_codes):
        raise ctx.fail(
            "ingest.missing_codes", f"expected a list of strings or integers, got {missing_codes!r}"
        )
    missing_codes = tuple(str(m) for m in missing_codes)

    def inside(code: str) -> bool:
        try:
            v = float(code.strip().replace(",", "."))
        except ValueError:
            return False
        return scale.min <= v <= scale.max

    if "missing_codes" not in ing:
        # the default codes -9/-1 are ratings on a bipolar scale (-3..3): not codes there
        missing_codes = tuple(m for m in missing_codes if not inside(m))
    for m in missing_codes:
        if inside(m):
            # a code inside the scale would silently turn every such rating into a blank
            raise ctx.fail(
                "ingest.missing_codes",
                f"{m!r} lies inside the rating scale {scale.min}..{scale.max}; a missing-data "
                f"code must be outside it (e.g. {scale.min - 9}) or a word",
            )

    obj = _get(ctx, data, "objectivation", "", dict, required=False, default={})
    _no_unknown_keys(ctx, obj, "objectivation", ("predictors",))
    preds = _get(ctx, obj, "predictors", "objectivation", list, required=False, default=[])
    known = set(fnames) | cov_names
    for k in preds:
        if not isinstance(k, str):
            raise ctx.fail(
                "objectivation.predictors", f"expected a list of names (strings), got {k!r}"
            )
        if k not in known:
            raise ctx.fail(
                "objectivation.predictors",
                f"{k!r} is neither a factor nor a profile covariate ({sorted(known)})",
            )
    dup = sorted({k for k in preds if preds.count(k) > 1})
    if dup:  # a traceback in the fit before (review)
        raise ctx.fail("objectivation.predictors", f"{dup[0]!r} is listed more than once")
    for k in preds:
        if k in cov_names:
            lacking = [p.id for p in profiles if k not in p.covariates]
            if lacking:  # a typo on one profile was blamed on responses.csv (review)
                raise ctx.fail(
                    "profiles",
                    f"covariate {k!r} (an objectivation predictor) is missing on profile(s) "
                    f"{', '.join(map(str, lacking))}; give it on every profile",
                )

    for k in sorted(cov_names):
        having = [p.id for p in profiles if k in p.covariates]
        if len(having) < len(profiles):
            # a stray or misspelled key on one profile became a one-profile covariate ("-" on
            # every other profile of the report, review)
            close = difflib.get_close_matches(k, fnames, n=1)
            hint = f"; did you mean the factor '{close[0]}'?" if close else ""
            raise ctx.fail(
                "profiles",
                f"covariate {k!r} is given on profile(s) {', '.join(map(str, having))} only "
                f"({len(having)} of {len(profiles)}); give it on every profile or remove "
                f"it{hint}",
            )
    return Study(
        name=name,
        title=title,
        description=description,
        synthetic=synthetic,
        alpha=alpha,
        design=design,
        scale=scale,
        factors=tuple(factors),
        criteria=tuple(criteria),
        profiles=tuple(profiles),
        ingest=IngestHints(pattern, subject_column, missing_codes),
        predictors=tuple(preds),
        validation=validation,
        path=file.parent.resolve(),
        covariate_units=cov_units,
    )


def find_studies(root: str | Path) -> list[Path]:
    """Study folders (those holding a ``study.toml``) directly below ``root``, sorted by name."""
    root = Path(root)
    return sorted(p.parent for p in root.glob("*/study.toml"))
