"""Checked readers of user input files: the one place a CSV table or a UTF-8 text file
given on the command line is read.

The readers refuse what pandas would silently misread (a ragged row shifting every
column, a repeated header renamed ``name.1``, a file that is not UTF-8, a decimal mark
that is not one per file) with a message naming the file, the row (header = row 1,
counted in file lines) and what was expected; a semicolon- or tab-separated file, once
read as one column, is read with its decimal commas.
"""

from __future__ import annotations

import os
import re
from collections.abc import Collection
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["read_csv_table", "read_utf8_text"]


def read_utf8_text(path: str | os.PathLike[str], label: str, what: str, advice: str) -> str:
    """The text of a UTF-8 file (a byte-order mark is dropped), with errors that name it.

    Parameters
    ----------
    path : path-like
        The file.
    label : str
        How messages name the file (``"vehicle file v.toml"``).
    what : str
        What the file is (``"trace file"``).
    advice : str
        What to do about text that is not UTF-8.

    Raises
    ------
    InputError
        The file is missing or unreadable, or not UTF-8 (UTF-16 is named as such).
    """
    from psychodrive.errors import InputError

    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{label}: {what} not found") from None
    except OSError as exc:
        raise InputError(f"{label}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        hint = " (it looks like UTF-16)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        # utf-8-sig reports the position after a byte-order mark (code review: line 1 for a
        # bad byte on line 2 of a file with a BOM)
        pos = exc.start + (3 if raw.startswith(b"\xef\xbb\xbf") else 0)
        line = raw[:pos].count(b"\n") + 1
        raise InputError(
            f"{label}: not UTF-8 text{hint} at line {line} (byte {pos}); {advice}"
        ) from None


#: a number written with a decimal comma (``-1,25``, ``3,0e-2``), as spreadsheets in many
#: locales export it into ``;``-separated files (the convention of ``psychodrive ingest``)
_DEC_COMMA = re.compile(r"^\s*[<>]?\s*[+-]?\d+,\d+([eE][+-]?\d+)?\s*$")
#: a number written with a decimal point (``0.25``, ``1.393``)
_DEC_POINT = re.compile(r"^\s*[+-]?\d+\.\d+([eE][+-]?\d+)?\s*$")
#: digits grouped in threes by commas (``1,270``, ``12,500,000``): a thousands separator
#: as much as a decimal comma (never with a leading 0: ``0,045`` is a decimal, as SPSS
#: writes p-values into tab-separated exports)
_GROUPED = re.compile(r"^\s*[+-]?[1-9]\d{0,2}(,\d{3})+\s*$")
#: digits grouped in threes by dots (``12.000``, ``1.270.500``): in a ``;``-separated
#: export a thousands separator as much as a decimal point (never with a leading 0)
_GROUPED_DOT = re.compile(r"^\s*[+-]?[1-9]\d{0,2}(\.\d{3})+\s*$")
#: a field of a number column: a number with either mark, an integer, a bound
#: (``<0,001``) or a missing value
_NUMBERISH = re.compile(r"^\s*[<>]?\s*[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?\s*$")
_MISSING = frozenset({"", "na", "nan", "n/a", "#n/a", "null", "none", "<na>"})


def _number_columns(rows: list[list[str]]) -> set[int]:
    """Indices of the columns whose every field in ``rows`` is a number or missing: only
    their decimal commas are decimal marks (``2,10`` in a ``driver`` column of names is
    text)."""
    width = max((len(r) for r in rows), default=0)
    text = {
        k
        for r in rows
        for k, f in enumerate(r)
        if f.strip().lower() not in _MISSING and not _NUMBERISH.match(f)
    }
    return set(range(width)) - text


def _as_comma_csv(
    text: str, label: str, delimiter: str | None = None, number_columns: Collection[str] = ()
) -> str | None:
    """``text`` re-written as a comma-separated CSV if it is ``;``- or tab-separated (its
    header is one field for commas and several for one of them), with decimal commas made
    decimal points; ``None`` if it is not.

    Only the columns of numbers (every field a number, a bound such as ``<0,001`` or
    missing) have decimal commas; a text column keeps ``2,10`` as it is written. The
    decimal mark is decided once for the file: a file that writes numbers with a
    decimal comma in one place and a decimal point in another (``0,8`` beside ``1.393``,
    a thousands dot? ``0.1`` beside ``1,270``, a thousands comma?) is refused, and so is a
    tab-separated file whose only comma numbers are grouped in threes (``1,270``: 1.27 or
    1270?), or a ``;``-separated one whose only decimal-point numbers are grouped in
    threes (``12.000``: 12 or 12000?), naming the row and the column.

    ``delimiter``: the delimiter an Excel ``sep=`` line named (``;`` or tab: used instead
    of the guess from the header; another one: ``None``, read as a comma CSV).

    ``number_columns``: header names the caller reads as numbers; their decimal commas are
    decimal points even where a field is text (a typo, ``abc``), so that the caller names
    that field (the column was taken for text, and the message blamed its first number:
    "row 2 ... got '8,5'" for an ``abc`` in row 1800, README review).
    """
    import csv
    import io

    from psychodrive.errors import InputError

    if delimiter is not None:  # named by an Excel "sep=" line
        if delimiter not in (";", "\t"):
            return None
        delim = delimiter
    else:
        first = next((ln for ln in text.splitlines() if ln.strip()), "")
        counts = {d: len(next(csv.reader([first], delimiter=d), [])) for d in (",", ";", "\t")}
        delim = max((";", "\t"), key=lambda d: counts[d])
        if counts[","] != 1 or counts[delim] <= 1:  # a comma CSV (even with ';' in a name)
            return None
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delim)
    rows: list[tuple[int, list[str]]] = []
    start = 1
    for r in reader:
        rows.append((start, r))
        start = reader.line_num + 1
    hi = next((i for i, (_, r) in enumerate(rows) if any(f.strip() for f in r)), len(rows))
    header = rows[hi][1] if hi < len(rows) else []
    numeric = _number_columns([r for _, r in rows[hi + 1 :]])
    wanted = {str(c).strip() for c in number_columns}
    numeric |= {k for k, h in enumerate(header) if h.strip() in wanted}

    def at(line: int, k: int, value: str) -> str:
        col = header[k].strip() if k < len(header) else f"field {k + 1}"
        return f"row {line}, column {col!r}: {value.strip()!r}"

    # one pass over the fields: every decimal-comma number, and the first decimal-point one
    commas: list[tuple[int, int, str]] = []
    point = None
    points_grouped = True  # every decimal-point number grouped in threes (12.000)
    for ln, r in rows[hi + 1 :]:
        for k, f in enumerate(r):
            if k not in numeric:
                continue
            if _DEC_COMMA.match(f):
                commas.append((ln, k, f))
            elif "." in f:
                # a number with a point: .012, 0.25, <0.001 and 1.5 are decimals whatever the
                # rest; only a file whose every point number is grouped in threes is in doubt
                if point is None and _DEC_POINT.match(f):
                    point = (ln, k, f)
                if points_grouped and not _GROUPED_DOT.match(f):
                    points_grouped = False
    if commas and point is not None:
        raise InputError(
            f"{label}: {at(*point)} has a decimal point, but {at(*commas[0])} a decimal "
            "comma: use one decimal mark (and no thousands separators) in the file"
        )
    if commas and delim == "\t" and all(_GROUPED.match(f) for _, _, f in commas):
        raise InputError(
            f"{label}: {at(*commas[0])}: a decimal comma or a thousands separator? write the "
            "number without thousands separators (e.g. 1,270 as 1270 or as 1,27)"
        )
    if point is not None and not commas and delim == ";" and points_grouped:
        raise InputError(
            f"{label}: {at(*point)}: a decimal point or a thousands separator? in a "
            "';'-separated file every number with a point is grouped in threes; write it "
            "without thousands separators (12000) or with another decimal digit (12.0 or 12,0)"
        )
    out = io.StringIO()
    # "\r\n" ends the records: a field holding a bare CR is then quoted, not split
    writer = csv.writer(out, lineterminator="\r\n")
    for i, (_, r) in enumerate(rows):
        writer.writerow(
            [
                f.replace(",", ".") if i > hi and k in numeric and _DEC_COMMA.match(f) else f
                for k, f in enumerate(r)
            ]
        )
    return out.getvalue()


def is_number(text: str) -> bool:
    """``text`` parses as a float (e.g. ``"-1"``, ``"2.5e3"``, ``"nan"``)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


_EXCEL_SEP = re.compile(r'\s*"?sep=(.)"?(?:\1)*\s*', re.IGNORECASE)


def strip_excel_sep(text: str) -> tuple[str, str | None]:
    """Drop an Excel ``sep=;`` first line (the delimiter hint Excel reads and writes),
    keeping the line numbers (the line is left blank); returns the text and the delimiter
    it names (``None`` without such a line). It was read as the header: "row 2 has 4
    fields, the header has 2" (review)."""
    first, nl, rest = text.partition("\n")
    m = _EXCEL_SEP.fullmatch(first.rstrip("\r"))
    if m is None:
        return text, None
    return ("\r" if first.endswith("\r") else "") + nl + rest, m.group(1)


def header_row(table: pd.DataFrame) -> int:
    """File row of a table's header (1, or 2 below an Excel ``sep=`` line; README review:
    messages said "header = row 1" there)."""
    return int(table.attrs.get("header_line", 1))


def row_label(table: pd.DataFrame, i: int) -> str:
    """``row N (header = row H)`` of data row ``i`` for a message (:func:`file_row`,
    :func:`header_row`)."""
    return f"row {file_row(table, i)} (header = row {header_row(table)})"


def file_row(table: pd.DataFrame, i: int) -> int:
    """File row (header = row 1) of data row ``i`` of a table.

    From ``attrs["lines"]`` of :func:`read_csv_table` (blank lines and multi-line fields
    counted); ``i + 2`` for a table not read from a file.
    """
    lines = table.attrs.get("lines")
    return int(lines[i]) if lines is not None and i < len(lines) else i + 2


def _is_json(text: str) -> bool:
    """Whether the whole text is a JSON document (a header cell may start with '[': '[s]')."""
    import json

    try:
        json.loads(text)
    except ValueError:
        return False
    return True


#: A line holding only spaces (up to its line break).
_SPACES_LINE = re.compile(r"(?m)^ +(?=\r?$)")  # not tabs: a tab file's empty record


def read_csv_table(
    path: str | os.PathLike[str],
    what: str = "CSV file",
    number_columns: Collection[str] = (),
    **kwargs: Any,
) -> pd.DataFrame:
    """Read a CSV table with a clear error for what pandas would misread.

    Every row must have as many fields as the header (a row with one field more made
    pandas take the first column as the index and shift the others silently), the header
    names must be unique (pandas renames a repeated one to ``name.1``) and the text must be
    UTF-8 (a BOM is allowed). A ``;``- or tab-separated file (a spreadsheet export) is read
    too, its decimal commas (``1,5``) as decimal points, as ``psychodrive ingest`` does.

    Parameters
    ----------
    path : path-like
        The CSV file.
    what : str
        What the file is, for the messages (``"trace file"``).
    number_columns : collection of str
        Columns the caller reads as numbers: in a ``;``/tab file their decimal commas are
        decimal points even beside a text field, which the caller then names.
    **kwargs
        Passed to :func:`pandas.read_csv` (``dtype``, ``keep_default_na``, ...).

    Returns
    -------
    pandas.DataFrame
        With ``attrs["lines"]``: the file line of each data row.

    Raises
    ------
    InputError
        Naming the file and, where there is one, the row (header = row 1).
    """
    import csv
    import io

    from psychodrive.errors import InputError

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder; expected a {what}")
    text = read_utf8_text(p, f"{p}", what, f"save the {what} as UTF-8 CSV")
    head = text.lstrip()[:1]
    if head in ("{", "[") and _is_json(text):  # e.g. `driveoff-sim metrics --out m.json`
        raise InputError(
            f"{p}: looks like JSON (starts with {head!r}); expected a {what} "
            "(a header row of column names, then one row per record)"
        )
    text, sep = strip_excel_sep(text)
    # a line of spaces is a blank line, as ingest reads it (it was refused as a row of one
    # field in score, edt, metrics and cycle; fuzz review)
    text = _SPACES_LINE.sub("", text)
    converted = _as_comma_csv(text, f"{p}", sep, number_columns)
    if converted is not None:
        text = converted
    csv.field_size_limit(max(csv.field_size_limit(), 1 << 24))
    # (file line where the record starts, record): a quoted field may span lines
    lines: list[tuple[int, list[str]]] = []
    reader = csv.reader(io.StringIO(text, newline=""))
    start = 1
    try:
        for r in reader:
            if r:  # a blank line is no record; ",,," is one (all fields empty)
                lines.append((start, r))
            start = reader.line_num + 1
    except csv.Error as exc:
        raise InputError(f"{p}: row {reader.line_num}: not a readable CSV ({exc})") from None
    while lines and not any(f.strip() for f in lines[0][1]):
        lines.pop(0)  # empty rows above the header
    if not lines:
        raise InputError(f"{p}: empty {what} (no header row)")
    hline, header = lines[0]
    names = [h.strip() for h in header]
    if sep in (";", "\t") and len(names) == 1 and "," in names[0]:
        # a "sep=;" line on a comma file read as one column, silently (review)
        shown_sep = "tab" if sep == "\t" else repr(sep)
        raise InputError(
            f"{p}: the first line names {shown_sep} as the delimiter (sep=), but the header "
            f"(row {hline}) holds none and splits at commas: correct or remove the sep= line"
        )
    if len(names) == 1 and (";" in names[0] or "\t" in names[0]):
        raise InputError(
            f"{p}: one column {names[0]!r}; the file looks semicolon- or tab-separated, "
            "expected a comma-separated CSV"
        )
    if names and all(_NUMBERISH.match(h) for h in names):
        # a file without a header row: its first data row was taken for the names
        raise InputError(
            f"{p}: row {hline} holds numbers ({', '.join(names)}), not column names: "
            f"expected a header row naming the columns of the {what}"
        )
    dupes = sorted({h for h in names if names.count(h) > 1})
    if dupes:
        raise InputError(f"{p}: row {hline}: duplicate column(s) {', '.join(dupes)}")
    for line, r in lines[1:]:
        if len(r) != len(names):
            hint = ""
            for d, name in ((";", "semicolon"), ("\t", "tab")):
                # a cell holding the other delimiter (no re-parse: a header cell with a line
                # break made csv.reader raise, fuzz review)
                if any(d in h for h in header):
                    hint = (
                        f"; the header also splits at {name}s: if the file is "
                        f"{name}-separated, put the header names that hold a comma in quotes"
                    )
                    break
            raise InputError(
                f"{p}: row {line}: {len(r)} fields, but the header (row {hline}) names "
                f"{len(names)} columns{hint}"
            )
    try:
        # rows of empty fields above the header (";;;;" of a spreadsheet) are not the header
        skip = {"skiprows": hline - 1} if hline > 1 and "skiprows" not in kwargs else {}
        df = pd.read_csv(io.StringIO(text), index_col=False, **skip, **kwargs)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        raise InputError(f"{p}: cannot be read as CSV ({' '.join(str(exc).split())})") from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == len(lines) - 1:
        # the file line of every data row (blank lines and an Excel sep= line counted), for
        # messages that name a row, and the header's (row 2 below a sep= line)
        df.attrs["lines"] = [line for line, _ in lines[1:]]
        df.attrs["header_line"] = int(lines[0][0])
    return df
