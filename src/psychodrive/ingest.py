"""Validated, all-or-nothing ingest of questionnaire files into a study.

``psychodrive ingest STUDY_DIR FILE...`` merges questionnaire exports into the
study's canonical dataset ``responses.csv`` and records each file in
``manifest.json``. Three layouts are recognised from the header:

``long``
    ``subject, profile, criterion, rating`` (extra factor-level columns are
    checked against the study; other extra columns are ignored and reported).
``wide``
    One row per subject and drive-off: ``subject, profile, <criterion>...``
    (criterion names or their aliases, e.g. ``Sportlichkeit``).
``export``
    One row per subject with a column per criterion and profile named by the
    study's ``[ingest] pattern`` (default ``{criterion}_{profile}``, e.g.
    ``Komfort_7``), as SoSci Survey or LimeSurvey produce.

Delimiter (``,`` ``;`` tab), decimal comma and encoding (UTF-8, UTF-8 with BOM,
UTF-16, cp1252) are detected. Missing-answer codes (default empty, ``-9``,
``-1``) become missing ratings. Every problem is reported with file, row and
column before anything is written; writes are atomic and serialised with a lock.
"""

from __future__ import annotations

import codecs
import csv
import difflib
import io
import math
import re
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from psychodrive._io import (
    atomic_write_bytes,
    check_replaceable,
    csv_text,
    dir_lock,
    json_text,
    sha256_bytes,
)
from psychodrive._read import is_number
from psychodrive.errors import InputError, shown
from psychodrive.study import RESPONSE_COLUMNS, Study, load_study, natural_key

__all__ = [
    "IngestError",
    "IngestReport",
    "ParsedFile",
    "ingest_files",
    "ingest_dataframe",
    "parse_questionnaire",
    "read_manifest",
]

MANIFEST_VERSION = 1
MAX_ERRORS_SHOWN = 50
_SUBJECT_CANDIDATES = ("subject", "subject_id", "participant", "id", "case", "vp", "proband")


def has_control_characters(text: str) -> bool:
    """Whether ``text`` holds a line break or another control or format character
    (refused in subject IDs: a quoted ID with a line break broke every table printed
    later; a no-break space is allowed)."""
    return any(unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp") for ch in text)


@dataclass
class ParsedFile:
    """One questionnaire file parsed into the canonical long form (not yet merged)."""

    name: str
    sha256: str
    layout: str
    encoding: str
    delimiter: str
    decimal_comma: bool
    data: pd.DataFrame  # subject, profile, criterion, rating (Int64, NA = missing)
    n_missing: int
    ignored_columns: list[str] = field(default_factory=list)
    #: criterion x profile columns of the design that the file does not have (wide and
    #: export layouts): their cells are absent, not missing answers
    absent_columns: list[str] = field(default_factory=list)
    #: (row, column) in the file of each row of ``data`` (rows are the file's line numbers)
    cell_refs: list[tuple[int, str]] = field(default_factory=list)


@dataclass
class IngestReport:
    """What an ingest did: messages for the user and the files added."""

    messages: list[str] = field(default_factory=list)
    added: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    changed: bool = False


#: Overwritten cells listed per file by an ingest with ``--replace`` (the rest counted).
REPLACED_SHOWN = 10


class _Errors:
    def __init__(self) -> None:
        self.items: list[str] = []
        self._seen: set[str] = set()

    def add(self, file: str, row: int | None, column: str | None, msg: str) -> None:
        where = file
        if row is not None:
            where += f", row {row}"
        if column is not None:
            where += f", column '{column}'"
        item = f"{where}: {msg}"
        if item not in self._seen:  # a wide row's empty ID was reported once per item (27x)
            self._seen.add(item)
            self.items.append(item)

    def raise_if_any(self) -> None:
        if self.items:
            # in file and row order (the checks run column by column: rows 3, 4, 2, 5 were
            # listed in that order; README review); the sort is stable within a row
            keys = [self._where(i) for i in self.items]
            rank = {f: k for k, f in reversed(list(enumerate(f for f, _ in keys)))}
            order = sorted(range(len(keys)), key=lambda i: (rank[keys[i][0]], keys[i][1]))
            raise IngestError([self.items[i] for i in order])

    @staticmethod
    def _where(item: str) -> tuple[str, int]:
        """(file, row) of an item (row -1 for a file-wide one)."""
        m = re.match(r"(.*?), row (\d+)", item)
        return (
            (m.group(1), int(m.group(2))) if m else (item.split(":", 1)[0].split(", column")[0], -1)
        )


class IngestError(InputError):
    """Problems found while validating questionnaire files (``problems`` lists each one)."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        shown = self.problems[:MAX_ERRORS_SHOWN]
        text = f"{len(self.problems)} problem(s); nothing was changed:\n  " + "\n  ".join(shown)
        if len(self.problems) > len(shown):
            text += f"\n  ... and {len(self.problems) - len(shown)} more"
        super().__init__(text)


# ------------------------------------------------------------------ decoding


def _decode(raw: bytes, name: str) -> tuple[str, str]:
    """Decode bytes, detecting UTF-8 (with/without BOM), UTF-16 and cp1252."""
    if raw.startswith(codecs.BOM_UTF8):
        return raw[len(codecs.BOM_UTF8) :].decode("utf-8"), "utf-8-sig"
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16"), "utf-16"
        except UnicodeDecodeError as exc:
            raise InputError(
                f"{name}: has a UTF-16 byte-order mark but is not valid UTF-16 ({exc})"
            ) from exc
    if len(raw) >= 4 and raw.count(b"\x00") > len(raw) // 4:
        # UTF-16 without BOM: every other byte of ASCII text is NUL
        enc = "utf-16-le" if raw[1:2] == b"\x00" else "utf-16-be"
        try:
            return raw.decode(enc), enc
        except UnicodeDecodeError as exc:
            raise InputError(f"{name}: looks like UTF-16 but cannot be decoded ({exc})") from exc
    if b"\x00" in raw:
        raise InputError(f"{name}: is a binary file, not a text questionnaire export")
    try:
        return raw.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        pass
    try:
        return raw.decode("cp1252"), "cp1252"
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{name}: cannot be decoded as UTF-8, UTF-16 or cp1252 (byte {exc.start})"
        ) from exc


def _sniff_delimiter(text: str, name: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise InputError(f"{name}: is empty (expected a header row and data rows)")
    header = lines[0]
    best, best_count = None, 0
    for cand in ("\t", ";", ","):
        n = len(next(csv.reader([header], delimiter=cand)))
        if n > best_count:
            best, best_count = cand, n
    if best_count < 2:
        raise InputError(
            f"{name}, row 1: header has a single column ({header[:60]!r}); expected columns separated by ',', ';' or tab"
        )
    return best


_DEC_COMMA = re.compile(r"^\s*-?\d+,\d+\s*$")
_NUMBER = re.compile(r"^\s*-?\d+(\.\d+)?\s*$")


# ------------------------------------------------------------------ parsing


def _norm(col: str) -> str:
    return col.strip().casefold()


def _pattern_regex(pattern: str) -> re.Pattern:
    rx = re.escape(pattern)
    rx = rx.replace(re.escape("{criterion}"), r"(?P<criterion>.+?)").replace(
        re.escape("{profile}"), r"(?P<profile>\d+)"
    )
    return re.compile(rf"^{rx}$", re.IGNORECASE)


def _subject_column(header: Sequence[str], study: Study) -> int | None:
    normed = [_norm(h) for h in header]
    if study.ingest.subject_column is not None:
        key = _norm(study.ingest.subject_column)
        return normed.index(key) if key in normed else None
    for cand in _SUBJECT_CANDIDATES:
        if cand in normed:
            return normed.index(cand)
    return None


def parse_questionnaire(raw: bytes, name: str, study: Study) -> ParsedFile:
    """Parse one questionnaire file into the canonical long form and validate it.

    Parameters
    ----------
    raw : bytes
        The file's content.
    name : str
        File name used in messages and the manifest.
    study : Study
        The study the file belongs to.

    Returns
    -------
    ParsedFile

    Raises
    ------
    InputError
        Listing every problem with file, row (1 = header) and column.
    """
    from psychodrive._read import strip_excel_sep

    text, encoding = _decode(raw, name)
    text, sep = strip_excel_sep(text)
    delim = sep if sep in ("\t", ";", ",") else _sniff_delimiter(text, name)
    # (line number where the record starts, record); blank lines are skipped but
    # keep their numbers, so that "row N" is line N of the file
    records: list[tuple[int, list[str]]] = []
    csv.field_size_limit(max(csv.field_size_limit(), 1 << 24))
    # newline="": CR-only (classic Mac) line ends are record ends, not a field's content
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delim)
    start = 1
    try:
        for r in reader:
            if any(c.strip() for c in r):
                records.append((start, r))
            start = reader.line_num + 1
    except csv.Error as exc:
        raise InputError(f"{name}, row {reader.line_num}: not readable as CSV ({exc})") from None
    if not records:  # only separators (",,,") and blank lines
        raise InputError(f"{name}: has no values (expected a header row and data rows)")
    hrow, header_cells = records[0]
    header = [h.strip() for h in header_cells]
    if header and all(_NUMBER.match(h) or _DEC_COMMA.match(h) for h in header if h):
        # a headerless export: "has a header but no data rows" or "duplicate column
        # name(s) ['1']" before (study CLI review)
        raise InputError(
            f"{name}, row {hrow}: the first row holds only numbers ({', '.join(header[:4])}"
            f"{', ...' if len(header) > 4 else ''}): a missing header row? The first row must "
            "name the columns"
        )
    body = records[1:]
    errors = _Errors()
    width = len(header)
    for i, r in body:
        if len(r) != width:
            errors.add(name, i, None, f"has {len(r)} fields, the header has {width}")
    errors.raise_if_any()
    if not body:
        raise InputError(f"{name}: has a header but no data rows")
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise InputError(f"{name}, row {hrow}: duplicate column name(s) {dupes}")
    decimal_comma = delim != "," and any(_DEC_COMMA.match(c) for _, r in body for c in r)

    normed = [_norm(h) for h in header]
    crit_lookup = study.criterion_lookup()
    subj_idx = _subject_column(header, study)
    if subj_idx is None:
        if study.ingest.subject_column:
            expected = (
                f"a column named '{study.ingest.subject_column}' ([ingest] subject_column "
                "of study.toml)"
            )
        else:
            expected = "a column named " + " or ".join(f"'{c}'" for c in _SUBJECT_CANDIDATES)
            expected += ", or set [ingest] subject_column in study.toml"
        raise InputError(f"{name}, row {hrow}: no subject column (expected {expected})")
    missing_codes = {m.strip() for m in study.ingest.missing_codes}
    missing_numbers = {float(m) for m in missing_codes if _NUMBER.match(m)}
    fnames = study.factor_names
    profiles = {p.id: p for p in study.profiles}
    scale = study.scale

    # cells: list of (row_no, column_name, subject, profile_text, criterion, rating_text)
    cells: list[tuple[int, str, str, str, str | None, str]] = []
    ignored: list[str] = []
    absent: list[str] = []
    if {"profile", "criterion", "rating"} <= set(normed):
        layout = "long"
        ip, ic, ir = normed.index("profile"), normed.index("criterion"), normed.index("rating")
        fac_idx = {f: normed.index(f) for f in fnames if f in normed}
        used = {subj_idx, ip, ic, ir, *fac_idx.values()}
        ignored = [header[j] for j in range(width) if j not in used]
        for i, r in body:
            crit_raw = r[ic].strip()
            crit = crit_lookup.get(crit_raw.casefold())
            if crit is None:
                errors.add(
                    name,
                    i,
                    header[ic],
                    f"unknown criterion {crit_raw!r}; expected one of {list(study.criterion_names)} or an alias",
                )
            cells.append((i, header[ir], r[subj_idx].strip(), r[ip].strip(), crit, r[ir]))
            pid = _parse_profile(r[ip], name, i, header[ip], profiles, errors)
            if pid is not None:
                for f, j in fac_idx.items():
                    _check_level(
                        r[j], name, i, header[j], profiles[pid].levels[f], decimal_comma, errors
                    )
    elif "profile" in normed:
        layout = "wide"
        ip = normed.index("profile")
        crit_cols = {j: crit_lookup[normed[j]] for j in range(width) if normed[j] in crit_lookup}
        if not crit_cols:
            raise InputError(
                f"{name}, row {hrow}: a 'profile' column but no criterion column; expected columns named after "
                f"{list(study.criterion_names)} (or their aliases)"
            )
        fac_idx = {f: normed.index(f) for f in fnames if f in normed}
        used = {subj_idx, ip, *crit_cols, *fac_idx.values()}
        ignored = [header[j] for j in range(width) if j not in used]
        _reject_misspelled_criteria(ignored, crit_lookup, name, hrow, study, errors)
        have = set(crit_cols.values())
        absent = [c for c in study.criterion_names if c not in have]
        for i, r in body:
            pid = _parse_profile(r[ip], name, i, header[ip], profiles, errors)
            if pid is not None:
                for f, j in fac_idx.items():
                    _check_level(
                        r[j], name, i, header[j], profiles[pid].levels[f], decimal_comma, errors
                    )
            for j, crit in crit_cols.items():
                cells.append((i, header[j], r[subj_idx].strip(), r[ip].strip(), crit, r[j]))
    else:
        layout = "export"
        rx = _pattern_regex(study.ingest.pattern)
        item_cols: dict[int, tuple[str, str]] = {}
        crit_text: dict[str, str] = {}  # criterion -> the name (or alias) the file uses
        unmatched: list[str] = []
        for j, h in enumerate(header):
            if j == subj_idx:
                continue
            m = rx.match(h)
            if m is None:
                unmatched.append(h)
                continue
            crit = crit_lookup.get(m.group("criterion").strip().casefold())
            if crit is None:
                errors.add(
                    name,
                    hrow,
                    h,
                    f"unknown criterion {m.group('criterion')!r}; expected one of {list(study.criterion_names)} or an alias",
                )
                continue
            item_cols[j] = (crit, m.group("profile"))
            crit_text.setdefault(crit, m.group("criterion"))
            if int(m.group("profile")) not in profiles:
                errors.add(
                    name,
                    hrow,
                    h,
                    f"unknown profile {m.group('profile')}; the study has profiles {sorted(profiles)}",
                )
        if not item_cols and not errors.items:
            raise InputError(
                f"{name}, row {hrow}: layout not recognised; expected 'subject,profile,criterion,rating' (long), "
                f"'subject,profile,<criterion>...' (wide) or columns named like {study.ingest.pattern!r} (export)"
            )
        ignored = unmatched
        have_cells = {(c, int(pt)) for c, pt in item_cols.values()}
        absent = [
            study.ingest.pattern.replace("{criterion}", crit_text.get(c, c)).replace(
                "{profile}", str(pid)
            )
            for c in study.criterion_names
            for pid in sorted(profiles)
            if (c, pid) not in have_cells
        ]
        for i, r in body:
            for j, (crit, ptxt) in item_cols.items():
                cells.append((i, header[j], r[subj_idx].strip(), ptxt, crit, r[j]))

    out_subj, out_prof, out_crit, out_rating = [], [], [], []
    refs: list[tuple[int, str]] = []
    n_missing = 0
    seen: dict[tuple[str, int, str], int] = {}
    subj_col = header[subj_idx]
    for row_no, col, subj, ptxt, crit, rtxt in cells:
        if not subj:
            errors.add(name, row_no, subj_col, "empty subject ID")
            continue
        if has_control_characters(subj):
            # a quoted ID with a line break was stored and broke every table printed later
            errors.add(
                name,
                row_no,
                subj_col,
                f"subject ID {subj!r} holds a line break or control character",
            )
            continue
        pid = _parse_profile(ptxt, name, row_no, "profile", profiles, _Errors())
        if pid is None or crit is None:
            continue  # already reported
        val = rtxt.strip()
        num = val.replace(",", ".") if decimal_comma else val
        if val in missing_codes or (_NUMBER.match(num) and float(num) in missing_numbers):
            rating = None
            n_missing += 1
        else:
            if (
                not _NUMBER.match(num)
                or not math.isfinite(float(num))  # 1e999 or a 200 000-digit number
                or float(num) != int(float(num))
            ):
                errors.add(
                    name,
                    row_no,
                    col,
                    f"rating {shown(val)} is not an integer in {scale.min}..{scale.max}",
                )
                continue
            rating = int(float(num))
            if not scale.min <= rating <= scale.max:
                errors.add(
                    name,
                    row_no,
                    col,
                    f"rating {rating} is outside the scale {scale.min}..{scale.max}",
                )
                continue
        key = (subj, pid, crit)
        if key in seen:
            errors.add(
                name,
                row_no,
                col,
                f"duplicate rating for subject {subj!r}, profile {pid}, criterion {crit!r} (first in row {seen[key]})",
            )
            continue
        seen[key] = row_no
        out_subj.append(subj)
        out_prof.append(pid)
        out_crit.append(crit)
        out_rating.append(rating)
        refs.append((row_no, col))
    errors.raise_if_any()
    data = pd.DataFrame(
        {
            "subject": out_subj,
            "profile": pd.Series(out_prof, dtype="int64"),
            "criterion": out_crit,
            "rating": pd.array(out_rating, dtype="Int64"),
        }
    )
    return ParsedFile(
        name=name,
        sha256=sha256_bytes(raw),
        layout=layout,
        encoding=encoding,
        delimiter={"\t": "tab"}.get(delim, delim),
        decimal_comma=decimal_comma,
        data=data,
        n_missing=n_missing,
        ignored_columns=ignored,
        absent_columns=absent,
        cell_refs=refs,
    )


def _reject_misspelled_criteria(
    columns: list[str],
    crit_lookup: dict[str, str],
    name: str,
    row: int,
    study: Study,
    errors: _Errors,
) -> None:
    """Columns the wide layout would ignore but that look like a misspelled criterion.

    Extra columns (age, timestamp, comments) are ignored and reported; a column whose
    name is close to a criterion name or alias (``komfrot``) would silently lose that
    criterion's ratings, so it is an error.
    """
    names = list(crit_lookup)
    for col in columns:
        close = difflib.get_close_matches(_norm(col), names, n=1, cutoff=0.75)
        if close:
            errors.add(
                name,
                row,
                col,
                f"unknown criterion column (did you mean {close[0]!r}?); expected one of "
                f"{list(study.criterion_names)} or an alias",
            )


def _parse_profile(
    text: str, file: str, row: int, col: str, profiles: dict, errors: _Errors
) -> int | None:
    t = text.strip()
    try:
        f = float(t.replace(",", "."))
        pid = int(f)
        if f != pid:
            raise ValueError
    except ValueError:
        errors.add(file, row, col, f"profile {t!r} is not an integer profile number")
        return None
    if pid not in profiles:
        errors.add(
            file, row, col, f"unknown profile {pid}; the study has profiles {sorted(profiles)}"
        )
        return None
    return pid


def _check_level(
    text: str, file: str, row: int, col: str, expected: float, decimal_comma: bool, errors: _Errors
) -> None:
    t = text.strip().replace(",", ".") if decimal_comma else text.strip()
    try:
        v = float(t)
    except ValueError:
        errors.add(
            file, row, col, f"{text!r} is not a number (expected the profile's level {expected:g})"
        )
        return
    if abs(v - expected) > 1e-9 * max(1.0, abs(expected)):
        errors.add(
            file,
            row,
            col,
            f"level {v:g} does not match the study's level {expected:g} for this profile",
        )


# ------------------------------------------------------------------ merging


def read_manifest(study: Study) -> dict:
    """The study's ingest manifest (an empty one when nothing was ingested)."""
    import json

    if not study.manifest_path.exists():
        return {"schema_version": MANIFEST_VERSION, "study": study.name, "files": []}
    try:
        data = json.loads(study.manifest_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{study.manifest_path}: is not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        raise InputError(f"{study.manifest_path}: key 'files' missing or not a list")
    # a hand-edited entry ({"files": [null]}, a list as a hash) gave tracebacks in ingest
    # and analyze (fuzz review)
    for i, entry in enumerate(data["files"]):
        if not isinstance(entry, dict):
            raise InputError(
                f"{study.manifest_path}: key 'files[{i}]': expected an object (one ingested "
                f"file), got {json.dumps(entry)[:40]}"
            )
        for key in ("file", "sha256", "layout", "encoding", "delimiter", "ingested_at"):
            if key in entry and not isinstance(entry[key], str):
                raise InputError(
                    f"{study.manifest_path}: key 'files[{i}].{key}': expected a string, got "
                    f"{json.dumps(entry[key])[:40]}"
                )
    return data


def _incomplete_subjects(
    study: Study, merged: pd.DataFrame, parsed: list[ParsedFile]
) -> list[tuple[str, list[tuple[int, str]]]]:
    """Subjects of ``parsed`` whose merged data lack design cells (no row at all: neither
    a rating nor a missing answer), with the absent (profile, criterion) cells."""
    from psychodrive.study import absent_cells

    subjects = sorted({str(s) for pf in parsed for s in pd.unique(pf.data["subject"])})
    return list(absent_cells(merged, study, subjects).items())


def _unanswered_cells(
    merged: pd.DataFrame, parsed: list[ParsedFile]
) -> list[tuple[str, list[tuple[int, str]]]]:
    """Subjects of ``parsed`` with missing answers (a row without a rating) in the merged
    data, with those (profile, criterion) cells, in natural subject order."""
    from psychodrive.study import natural_key

    subjects = {str(s) for pf in parsed for s in pd.unique(pf.data["subject"])}
    gaps = merged[merged["rating"].isna() & merged["subject"].astype(str).isin(subjects)]
    out: dict[str, list[tuple[int, str]]] = {}
    for s_, p_, c_ in gaps[["subject", "profile", "criterion"]].itertuples(index=False, name=None):
        out.setdefault(str(s_), []).append((int(p_), str(c_)))
    return [(k, out[k]) for k in sorted(out, key=natural_key)]


def _cells_shown(subjects: list[tuple[str, list[tuple[int, str]]]]) -> str:
    """``"S2: 1 cell(s), e.g. comfort × profile 9; …"`` for up to five subjects."""
    return "; ".join(
        f"{subj}: {len(cells)} cell(s), e.g. {cells[0][1]} × profile {cells[0][0]}"
        for subj, cells in subjects[:5]
    ) + (f"; … ({len(subjects)} subjects in all)" if len(subjects) > 5 else "")


def _exclusion_note(study: Study) -> str:
    """What the analyses do with a subject lacking ratings (listwise in factorial designs;
    a profiles design describes each profile with the ratings there are)."""
    if study.design == "factorial":
        return "the RM analyses exclude them listwise"
    return "a profiles design keeps them: each profile's descriptives use the ratings it has"


def _merge(
    study: Study,
    existing: pd.DataFrame,
    parsed: list[ParsedFile],
    replace: bool,
    replaced: dict[str, list[str]] | None = None,
) -> tuple[pd.DataFrame, _Errors]:
    """Merge parsed files into the stored ratings; with ``replaced`` (file -> cells) the
    stored ratings that ``--replace`` overwrites are listed there."""
    errors = _Errors()
    store = _store_of(existing)
    origin: dict[tuple[str, int, str], str] = {}
    for pf in parsed:
        refs = pf.cell_refs or [(None, None)] * len(pf.data)
        for (s, p, c, r), (row, col) in zip(
            pf.data.itertuples(index=False, name=None), refs, strict=True
        ):
            key = (s, int(p), c)
            if key in origin and not _same(store[key], r):
                errors.add(
                    pf.name,
                    row,
                    col,
                    f"subject {s!r}, profile {p}, criterion {c!r}: rating {_fmt(r)} conflicts with {_fmt(store[key])} in {origin[key]}",
                )
                continue
            if key in store and key not in origin and not _same(store[key], r) and not replace:
                errors.add(
                    pf.name,
                    row,
                    col,
                    f"subject {s!r} is already stored with a different rating for profile {p}, criterion {c!r} "
                    f"(stored {_fmt(store[key])}, new {_fmt(r)}); use --replace to overwrite",
                )
                continue
            if replaced is not None and key in store and key not in origin:
                if not _same(store[key], r):
                    replaced.setdefault(pf.name, []).append(
                        f"subject {s!r}, profile {p}, {c!r}: {_fmt(store[key])} -> {_fmt(r)}"
                    )
            store[key] = r
            origin[key] = pf.name
    keys = list(store)
    merged = pd.DataFrame(
        {
            "subject": [k[0] for k in keys],
            "profile": [k[1] for k in keys],
            "criterion": [k[2] for k in keys],
            "rating": pd.array(
                [None if _isna(store[k]) else store[k] for k in keys], dtype="Int64"
            ),
        }
    )
    return merged, errors


#: First characters that make a spreadsheet program read a CSV cell as a formula.
FORMULA_PREFIXES = ("=", "+", "-", "@")


def _id_key(sid: str) -> str:
    """Comparison key of a subject id: case, spaces and character width ignored."""
    return re.sub(r"\s+", "", unicodedata.normalize("NFKC", sid)).casefold()


def _subject_id_warnings(existing: pd.DataFrame, fresh: list[ParsedFile]) -> list[str]:
    """Warnings about the subject ids this ingest adds: ids that differ from another id
    (stored or in this ingest) only in case, spaces or character width (probably one person
    typed twice; stored as two subjects), and ids a spreadsheet program would read as a
    formula (stored verbatim). Each names the file that brings the id."""
    stored = (
        {str(x) for x in pd.unique(existing["subject"].astype(str))} if len(existing) else set()
    )
    source: dict[str, str] = {}
    for pf in fresh:
        for x in pd.unique(pf.data["subject"]):
            source.setdefault(str(x), pf.name)
    added = [i for i in sorted(source, key=natural_key) if i not in stored]
    groups: dict[str, list[str]] = {}
    for sid in sorted(stored | set(source), key=natural_key):
        groups.setdefault(_id_key(sid), []).append(sid)
    out = []
    warned: set[str] = set()  # one warning per group, at its first added id
    for sid in added:
        key = _id_key(sid)
        others = [o for o in groups[key] if o != sid]
        if others and key not in warned:
            warned.add(key)
            where = ", ".join(f"{o!r} ({'stored' if o in stored else source[o]})" for o in others)
            out.append(
                f"WARNING: {source[sid]}: subject id {sid!r} differs from {where} only in case, "
                "spaces or character width; they are stored as different subjects (rename one "
                "in the files if they are one person)"
            )
    formula = [i for i in added if i.startswith(FORMULA_PREFIXES) and not is_number(i)]
    for sid in formula[:5]:
        out.append(
            f"WARNING: {source[sid]}: subject id {sid!r} begins with {sid[0]!r}: spreadsheet "
            "programs read such a cell of the written CSV tables as a formula; psychodrive "
            "stores the id verbatim"
        )
    if len(formula) > 5:
        out.append(f"WARNING: … and {len(formula) - 5} more such subject ids")
    return out


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _store_of(existing: pd.DataFrame) -> dict[tuple[str, int, str], object]:
    """The stored ratings by (subject, profile, criterion)."""
    return {
        (s, int(p), c): r
        for s, p, c, r in existing[list(RESPONSE_COLUMNS)].itertuples(index=False, name=None)
    }


def _stored_differs(store: dict, pf: ParsedFile) -> int:
    """Number of the file's cells whose stored rating differs (or is not stored)."""
    n = 0
    for s, p, c, r in pf.data[list(RESPONSE_COLUMNS)].itertuples(index=False, name=None):
        key = (s, int(p), c)
        if key not in store or not _same(store[key], r):
            n += 1
    return n


def _isna(v: object) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float) and v != v)


def _same(a: object, b: object) -> bool:
    if _isna(a) or _isna(b):
        return _isna(a) and _isna(b)
    return int(a) == int(b)


def _fmt(v: object) -> str:
    return "missing" if _isna(v) else str(int(v))


def canonical_csv(study: Study, df: pd.DataFrame) -> str:
    """The canonical ``responses.csv`` text of a tidy table (sorted, with factor columns)."""
    from psychodrive.study import _finish_canonical

    return csv_text(_finish_canonical(df, study))


def _ingest_parsed(
    study: Study,
    parsed: list[ParsedFile],
    replace: bool,
    report: IngestReport,
    supersede_prefix: str | None = None,
) -> IngestReport:
    manifest = read_manifest(study)
    known = {entry.get("sha256") for entry in manifest["files"]}
    fresh: list[ParsedFile] = []
    existing = study.load_responses()
    store = None
    for pf in parsed:
        twin = next((f for f in fresh if f.sha256 == pf.sha256), None)
        differ = 0
        if pf.sha256 in known and twin is None:
            if store is None:
                store = _store_of(existing)
            differ = _stored_differs(store, pf)
        if twin is None and pf.sha256 in known and differ and replace:
            # a later --replace overwrote some of this file's ratings: --replace with the
            # file again restores them (it said "nothing to do" and kept them, review)
            fresh.append(pf)
        elif twin is None and pf.sha256 in known:
            report.skipped.append(pf.name)
            if differ:
                n = _count(differ, "stored rating")
                report.messages.append(
                    f"{pf.name}: already ingested (same sha256), but {n} "
                    f"{'differs' if differ == 1 else 'differ'} from it now (replaced by a "
                    "later ingest); nothing changed; --replace restores the file's ratings"
                )
            else:
                report.messages.append(f"{pf.name}: already ingested (same sha256); nothing to do")
        elif twin is not None:
            # said "already ingested" before the line that ingested its first copy
            report.skipped.append(pf.name)
            report.messages.append(
                f"{pf.name}: same content as {twin.name} given earlier in this command "
                "(same sha256); ingested once"
            )
        else:
            fresh.append(pf)
    if not fresh:
        return report
    replaced: dict[str, list[str]] = {}
    merged, errors = _merge(study, existing, fresh, replace, replaced)
    errors.raise_if_any()
    new_text = canonical_csv(study, merged)
    if supersede_prefix:
        manifest["files"] = [
            e for e in manifest["files"] if not str(e.get("file", "")).startswith(supersede_prefix)
        ]
    now = datetime.now(UTC).replace(microsecond=0).isoformat()
    for pf in fresh:
        subjects = sorted(pd.unique(pf.data["subject"]), key=natural_key)
        manifest["files"].append(
            {
                "file": pf.name,
                "sha256": pf.sha256,
                "rows": int(len(pf.data)),
                "subjects": len(subjects),
                "missing": int(pf.n_missing),
                "absent_columns": list(pf.absent_columns),
                "layout": pf.layout,
                "encoding": pf.encoding,
                "delimiter": pf.delimiter,
                "decimal_comma": pf.decimal_comma,
                "ingested_at": now,
            }
        )
        msg = (
            # missing answers are cells, not ratings ("36 ratings ..., 2 missing answers"
            # counted the 2 among the 36, review)
            f"{pf.name}: {pf.layout} layout, {len(pf.data) - pf.n_missing} ratings from "
            f"{_count(len(subjects), 'subject')}"
        )
        if pf.n_missing:
            msg += f", {_count(pf.n_missing, 'missing answer')}"
        if pf.ignored_columns:
            msg += f"; ignored columns {pf.ignored_columns}"
        if pf.absent_columns:
            shown = ", ".join(pf.absent_columns[:6]) + (
                f", … ({len(pf.absent_columns)} in all)" if len(pf.absent_columns) > 6 else ""
            )
            what = "criterion" if pf.layout == "wide" else "criterion × profile"
            msg += f"; {len(pf.absent_columns)} {what} column(s) of the design not in this file ({shown})"
        report.messages.append(msg)
        report.added.append(pf.name)
        cells = replaced.get(pf.name, [])
        if cells and not supersede_prefix:  # a regenerated synthetic set replaces by design
            shown = "; ".join(cells[:REPLACED_SHOWN]) + (
                f"; … ({len(cells)} in all)" if len(cells) > REPLACED_SHOWN else ""
            )
            report.messages.append(
                f"{pf.name}: replaced {_count(len(cells), 'stored rating')} ({shown})"
            )
    report.messages.extend(_subject_id_warnings(existing, fresh))
    incomplete = _incomplete_subjects(study, merged, fresh)
    if incomplete:
        report.messages.append(
            f"WARNING: {len(incomplete)} subject(s) of this ingest lack cells of the design "
            f"that no ingested file supplies ({_cells_shown(incomplete)}); "
            + _exclusion_note(study)
            + (" until another file supplies the cells" if study.design == "factorial" else "")
        )
    # a missing answer leaves a cell as empty as a missing row: the RM analyses exclude
    # the subject too, which only analyze said (stats review)
    unanswered = _unanswered_cells(merged, fresh)
    if unanswered:
        report.messages.append(
            f"WARNING: {len(unanswered)} subject(s) of this ingest have missing answers "
            f"({_cells_shown(unanswered)}); " + _exclusion_note(study)
        )
    old_text = (
        study.responses_path.read_text(encoding="utf-8") if study.responses_path.exists() else None
    )
    # provenance the manifest can no longer vouch for is said, and recorded in it
    note = None
    if len(existing) and not study.manifest_path.exists():
        note = (
            f"{study.responses_path.name} held {len(existing)} ratings but {study.manifest_path.name} "
            "was missing: their source files are not recorded"
        )
    elif (
        old_text is not None
        and manifest.get("responses_sha256")
        and sha256_bytes(old_text.encode("utf-8")) != manifest["responses_sha256"]
    ):
        note = (
            f"{study.responses_path.name} had been changed outside psychodrive ingest since the "
            f"last ingest (its SHA-256 differed from the one in {study.manifest_path.name})"
        )
    if note:
        manifest.setdefault("notes", []).append({"at": now, "note": note})
        report.messages.append(f"WARNING: {note}; the manifest records this")
    manifest["schema_version"] = MANIFEST_VERSION
    manifest["study"] = study.name
    manifest["responses_sha256"] = sha256_bytes(new_text.encode("utf-8"))
    check_replaceable((study.responses_path, study.manifest_path))
    # responses first, manifest second: after a crash between the two renames the
    # manifest simply lacks the entry, and re-ingesting the same file is a no-op merge.
    if new_text != old_text:
        atomic_write_bytes(study.responses_path, new_text.encode("utf-8"))
    atomic_write_bytes(study.manifest_path, json_text(manifest).encode("utf-8"))
    report.changed = True
    n_subj = merged["subject"].nunique()
    n_na = int(merged["rating"].isna().sum())
    report.messages.append(
        f"{study.responses_path}: {len(merged) - n_na} ratings from "
        f"{_count(n_subj, 'subject')} stored"
        + (f" ({_count(n_na, 'missing answer')})" if n_na else "")
    )
    return report


def ingest_files(
    study_dir: str | Path, files: Iterable[str | Path], replace: bool = False
) -> IngestReport:
    """Validate questionnaire files and merge them into the study (all or nothing).

    Parameters
    ----------
    study_dir : path-like
        Study folder holding ``study.toml``.
    files : iterable of path-like
        Questionnaire files (long, wide or export layout).
    replace : bool
        Let ratings of already stored subjects be overwritten by different ones.

    Returns
    -------
    IngestReport

    Raises
    ------
    InputError
        On any problem; nothing is written then.
    """
    study = load_study(study_dir)
    files = [Path(f) for f in files]
    if not files:
        raise InputError("no questionnaire files given")
    report = IngestReport()
    with dir_lock(study.path):
        parsed = []
        errs = _Errors()
        own = {study.responses_path.resolve(), study.manifest_path.resolve()}
        for f in files:
            if f.exists() and f.resolve() in own:
                # its own store re-ingested only added a manifest entry for itself
                errs.add(str(f), None, None, "is the study's own stored file, not a questionnaire")
                continue
            try:
                raw = f.read_bytes()
            except OSError as exc:
                errs.add(str(f), None, None, f"cannot be read ({exc.strerror or exc})")
                continue
            try:
                parsed.append(parse_questionnaire(raw, f.name, study))
            except IngestError as exc:
                errs.items.extend(exc.problems)
            except InputError as exc:
                errs.items.append(str(exc))
        if errs.items and parsed:
            # report the conflicts of the files that did parse in the same run
            try:
                existing = study.load_responses()
            except InputError as exc:
                errs.items.append(str(exc))
            else:
                errs.items.extend(_merge(study, existing, parsed, replace)[1].items)
        errs.raise_if_any()
        return _ingest_parsed(study, parsed, replace, report)


def ingest_dataframe(
    study_dir: str | Path,
    df: pd.DataFrame,
    source_name: str,
    replace: bool = False,
    supersede_prefix: str | None = None,
) -> IngestReport:
    """Ingest a tidy table (``subject, profile, criterion, rating``) through the normal path.

    The table is serialised as a long-layout CSV named ``source_name`` and
    validated and recorded exactly like a file given to ``psychodrive ingest``.
    With ``supersede_prefix`` the manifest entries whose ``file`` starts with it are
    dropped when this table is added (a regenerated synthetic dataset replaces the
    previous one, so the manifest lists only the seed the stored ratings come from).

    Parameters
    ----------
    study_dir : path
        The study folder (with ``study.toml``).
    df : DataFrame
        ``subject, profile, criterion, rating`` (ratings on the study's scale, empty =
        missing).
    source_name : str
        The file name the table is recorded under in the manifest.
    replace : bool
        Replace stored ratings of the same subjects (as ``ingest --replace``).
    supersede_prefix : str, optional
        Manifest entries to drop when this table is added.

    Returns
    -------
    IngestReport
        Messages for the user and the files added or skipped.

    Raises
    ------
    InputError
        What ``psychodrive ingest`` refuses, naming the table, row and column.
    """
    missing = [c for c in RESPONSE_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{source_name}: missing column(s) {missing}")
    tab = df[list(RESPONSE_COLUMNS)].copy()
    tab["rating"] = pd.array(tab["rating"], dtype="Int64")
    raw = tab.to_csv(index=False, lineterminator="\n", na_rep="").encode("utf-8")
    study = load_study(study_dir)
    with dir_lock(study.path):
        parsed = [parse_questionnaire(raw, source_name, study)]
        return _ingest_parsed(study, parsed, replace, IngestReport(), supersede_prefix)
