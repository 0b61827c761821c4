"""The checked CSV reader of score / metrics / edt (and the cycle reader's field check)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from _clirun import run_cli
from driveoff_sim.cycles import load_cycle_csv
from psychodrive._read import read_csv_table
from psychodrive.errors import InputError


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"a,b\n3,7,9\n2.5,5,1\n", r"row 2: 3 fields, but the header \(row 1\) names 2 columns"),
        (b"a,b\n3,7\n2.5\n", r"row 3: 1 fields"),
        # rows are file lines: a quoted field spanning two lines shifts the count (review)
        (b'a,b\n"x\ny",7\n1,2,3\n', r"row 4: 3 fields"),
        (b"a,b\n3,7\n,,,\n", r"row 3: 4 fields"),  # pandas' tokenizer message before
        (b"a,a\n1,2\n", r"row 1: duplicate column\(s\) a"),
        ("a,b\n1,2\n".encode("utf-16"), r"not UTF-8 text \(it looks like UTF-16\)"),
        ("a,b\n# für\n".encode("latin-1"), r"not UTF-8 text at line 2 \(byte 7\)"),
        # the JSON of `driveoff-sim metrics --out m.json` (README review: it was read as a
        # one-column CSV, "row 2: 2 fields, but the header (row 1) names 1 columns")
        (b'{\n  "max_acceleration_mps2": 2.25,\n  "mean_jerk_mps3": 1.85\n}\n', r"looks like JSON"),
        (b"  [1, 2]\n", r"looks like JSON \(starts with '\['\)"),
        # with a BOM the line and byte count the file's own bytes (code review)
        (b"\xef\xbb\xbfa,b\n\xff,1\n", r"not UTF-8 text at line 2 \(byte 7\)"),
        (b"a;b\n1;2\n3\n", r"row 3: 1 fields"),  # a ;-file is checked like any other
        # a header cell with a line break (Excel Alt+Enter) and a ragged row: the hint's
        # re-parse of the header raised csv.Error (fuzz review)
        (b'time_s,"speed_kmh\n[km/h]",note\n0,0,a\n1,0\n', r"row 4: 2 fields.*names 3 columns"),
        (b"", r"empty"),
        (b'a,b\n"unterminated,1\n' + b"x" * 10, None),  # read or refused, never a traceback
    ],
)
def test_misread_tables_are_refused_naming_the_row(tmp_path, content, pattern):
    """A row with one field more made pandas shift every column (scored acceleration 7 /
    jerk 9 instead of 3 / 7, exit 0); UTF-16, Latin-1 and CR-only files gave raw codec or
    csv errors (bad-input audit)."""
    f = tmp_path / "t.csv"
    f.write_bytes(content)
    if pattern is None:
        try:
            read_csv_table(f)
        except InputError as exc:
            assert str(f) in str(exc)
        return
    with pytest.raises(InputError, match=pattern) as exc:
        read_csv_table(f)
    assert str(f) in str(exc.value)


def test_cr_only_and_bom_files_read_like_plain_ones(tmp_path):
    plain = tmp_path / "p.csv"
    plain.write_bytes(b"a,b\n1,2\n3,4\n")
    for name, data in (
        ("cr.csv", b"a,b\r1,2\r3,4\r"),
        ("bom.csv", b"\xef\xbb\xbfa,b\r\n1,2\r\n3,4\r\n"),
        # a line of spaces is a blank line (it was refused as a row of one field; fuzz
        # review), and the rows after it keep their file lines
        ("spaces.csv", b"a,b\n1,2\n   \n3,4\n  \r\n"),
    ):
        f = tmp_path / name
        f.write_bytes(data)
        pd.testing.assert_frame_equal(read_csv_table(f), read_csv_table(plain))


@given(st.lists(st.lists(st.integers(-99, 99), min_size=1, max_size=4), min_size=1, max_size=6))
def test_any_ragged_table_is_refused_and_any_rectangular_one_read_exactly(tmp_path_factory, rows):
    width = len(rows[0])
    f = tmp_path_factory.mktemp("h") / "t.csv"
    header = ",".join(f"c{i}" for i in range(width))
    f.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    bad = [i for i, r in enumerate(rows) if len(r) != width]
    if bad:
        with pytest.raises(InputError, match=rf"row {bad[0] + 2}: {len(rows[bad[0]])} fields"):
            read_csv_table(f)
    else:
        df = read_csv_table(f)
        assert list(df.columns) == [f"c{i}" for i in range(width)]
        np.testing.assert_array_equal(df.to_numpy(), np.array(rows))


def test_score_cli_refuses_a_ragged_metrics_file(tmp_path, capsys):
    f = tmp_path / "m.csv"
    f.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,7,9\n2.5,5,1\n")
    assert run_cli(["score", str(f)]) == 2
    assert "row 2: 3 fields" in capsys.readouterr().err


def test_a_cycle_row_with_an_extra_field_is_refused(tmp_path):
    """cycle_distance_m came out 0 with exit 0 (every column shifted by one)."""
    f = tmp_path / "c.csv"
    f.write_text("time_s,speed_kmh\n0,0.0,0\n1,5.0,0\n2,10.0,0\n")
    with pytest.raises(
        InputError, match=r"row 2: 3 fields, but the header \(row 1\) names 2 columns"
    ):
        load_cycle_csv(f)


def test_a_utf16_cycle_file_is_named_as_such(tmp_path):
    f = tmp_path / "c.csv"
    f.write_bytes("time_s,speed_kmh\n0,0\n1,5\n".encode("utf-16"))
    with pytest.raises(InputError, match=r"not UTF-8 text \(it looks like UTF-16\)"):
        load_cycle_csv(f)


@given(
    st.lists(
        st.tuples(
            st.floats(-1e6, 1e6, allow_nan=False, width=32),
            st.floats(-1e6, 1e6, allow_nan=False, width=32),
        ),
        min_size=1,
        max_size=20,
    ),
    st.sampled_from([";", "\t"]),
)
def test_spreadsheet_exports_read_like_comma_csv(tmp_path_factory, rows, delim):
    """A ``;``- or tab-separated export with decimal commas (German-locale spreadsheets)
    was refused by score, metrics and cycle while ingest read it: it now reads to the same
    table as the comma-separated file (round trip)."""
    d = tmp_path_factory.mktemp("x")
    plain = d / "p.csv"
    plain.write_text("a,b\n" + "".join(f"{x!r},{y!r}\n" for x, y in rows))
    other = d / "o.csv"
    comma = delim == ";"  # a tab export may use either decimal mark
    body = "".join(
        f"{repr(x).replace('.', ',') if comma else repr(x)}{delim}"
        f"{repr(y).replace('.', ',') if comma else repr(y)}\n"
        for x, y in rows
    )
    other.write_text(f"a{delim}b\n" + body)
    pd.testing.assert_frame_equal(read_csv_table(other), read_csv_table(plain))


def test_a_semicolon_cycle_with_decimal_commas_is_the_comma_cycle(tmp_path):
    de = tmp_path / "de.csv"
    de.write_text("time_s;speed_kmh;grade_pct\n0;0;0\n1;3,5;0,5\n2;7,25;-1,0\n3;0;0\n")
    en = tmp_path / "en.csv"
    en.write_text("time_s,speed_kmh,grade_pct\n0,0,0\n1,3.5,0.5\n2,7.25,-1.0\n3,0,0\n")
    a, b = load_cycle_csv(de), load_cycle_csv(en)
    np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    np.testing.assert_array_equal(a.grade_pct, b.grade_pct)


def test_a_comma_csv_with_a_semicolon_in_a_quoted_name_stays_a_comma_csv(tmp_path):
    f = tmp_path / "q.csv"
    f.write_text('"a;b;c",d\n1.5,2\n')
    df = read_csv_table(f)
    assert list(df.columns) == ["a;b;c", "d"] and df.iloc[0].tolist() == [1.5, 2]


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        # an English tab export: 1,270 rpm was read as 1.27 (review)
        (
            "t\ta\tn\n0.1\t0.25\t1,270\n",
            r"row 2, column 't': '0.1' has a decimal point, but row 2, column 'n': '1,270' a decimal",
        ),
        # a German ; export with a thousands dot: 1.393 was read as 1.393
        ("t;a;n\n0,8;2,0;1.393\n", r"row 2, column 'n': '1.393' has a decimal point"),
        # grouped in threes and nothing else: 1.27 or 1270?
        ("t\tn\n1\t1,270\n", r"row 2, column 'n': '1,270': a decimal comma or a thousands"),
    ],
)
def test_an_ambiguous_decimal_mark_is_refused_not_misread(tmp_path, content, pattern):
    f = tmp_path / "x.csv"
    f.write_text(content)
    with pytest.raises(InputError, match=pattern):
        read_csv_table(f)


def test_a_tab_export_of_p_values_with_three_decimals_is_read_as_decimals(tmp_path):
    """Review: SPSS writes 0,045 / 0,001 / 1,000 into tab exports; a number with a leading
    0 is never a thousands grouping, so the file is not in doubt (it was refused)."""
    f = tmp_path / "pw.csv"
    f.write_text("c\tp_bonf\nx\t0,045\ny\t0,001\nz\t1,000\n")
    assert read_csv_table(f)["p_bonf"].tolist() == [0.045, 0.001, 1.0]
    g = tmp_path / "pw1.csv"
    g.write_text("c\tp_bonf\nz\t1,000\n")  # alone, 1,000 is still 1 or 1000
    with pytest.raises(InputError, match=r"'1,000': a decimal comma or a thousands"):
        read_csv_table(g)


def test_spreadsheet_quirks_read_like_the_comma_file(tmp_path):
    """Review: ';;;' rows above the header made the columns 'Unnamed: 0', and a bare CR
    inside a quoted field of a ;-file split its record."""
    f = tmp_path / "e.csv"
    f.write_text(";;\n\n;;\na;b;c\n1,5;2;3\n")
    df = read_csv_table(f)
    assert list(df.columns) == ["a", "b", "c"] and df.iloc[0].tolist() == [1.5, 2.0, 3.0]
    assert df.attrs["lines"] == [5]
    g = tmp_path / "cr.csv"
    g.write_bytes(b'a;b\r1;"x\ry"\r2;z\r')
    df = read_csv_table(g)
    assert df["b"].tolist() == ["x\ry", "z"] and df["a"].tolist() == [1, 2]


def test_score_and_metrics_name_the_file_line_of_a_bad_cell(tmp_path):
    """Review: with a blank line above it, a bad cell on file line 5 was reported as line 3."""
    from psychodrive.scoring import score_file

    f = tmp_path / "m.csv"
    f.write_text("max_acceleration_mps2,mean_jerk_mps3\n\n2.5,3\n\nx,4\n")
    with pytest.raises(
        InputError, match=r"row 5 \(header = row 1\), column 'max_acceleration_mps2'"
    ):
        score_file(f)
    from driveoff_sim.metrics import driveoff_metrics, read_trace_csv

    t = tmp_path / "t.csv"
    t.write_text("time_s,acceleration_mps2\n0,0\n\n0.1,oops\n0.2,1\n0.3,1\n0.4,1\n")
    with pytest.raises(InputError, match=r"column 'acceleration_mps2', row 4"):
        driveoff_metrics(read_trace_csv(str(t)), source=str(t))


def test_a_typo_in_a_decimal_comma_column_is_named_where_it_stands(tmp_path):
    """README review: one text cell in a decimal-comma column made the column text, so the
    error blamed its first number ("row 2 ... got '8,5'" for an 'abc' in the last row of a
    cycle). The columns a command reads as numbers get decimal points whatever stands in
    them; the typo is named."""
    from psychodrive.scoring import score_file

    f = tmp_path / "m.csv"
    f.write_text("max_acceleration_mps2;mean_jerk_mps3\n3,2;8,5\n3,1;7,5\n3,0;abc\n")
    with pytest.raises(InputError, match=r"row 4 \(header = row 1\), .*got 'abc'"):
        score_file(f)
    # ... while a text column that is mostly number-like keeps its commas and its marks
    # (diff review: 'driver' 2,10 / 2,11 / Anna became 2.10, and fw_version 1.2 / beta
    # beside decimal-comma metrics was refused as a mix of decimal marks)
    g = tmp_path / "g.csv"
    g.write_text(
        "driver;fw_version;max_acceleration_mps2;mean_jerk_mps3\n"
        "2,10;1.2;3,2;8,5\n2,11;1.3;3,1;7,5\nAnna;beta;3,0;6,5\n"
    )
    df = read_csv_table(g, number_columns=("max_acceleration_mps2", "mean_jerk_mps3"))
    assert df["driver"].tolist() == ["2,10", "2,11", "Anna"]
    assert df["fw_version"].tolist() == ["1.2", "1.3", "beta"]
    assert df["mean_jerk_mps3"].tolist() == [8.5, 7.5, 6.5]
    assert len(score_file(g)) == 3
    rows = ["time_s;speed_kmh", *(f"{t};{t},5" for t in range(30)), "30;abc"]
    c = tmp_path / "c.csv"
    c.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"row 32, column speed_kmh: expected a number, got 'abc'"):
        load_cycle_csv(c)


def test_only_number_columns_of_a_spreadsheet_export_get_decimal_points(tmp_path):
    """'2,10' in a column of names (a driver or a version) became '2.10'; a p-value bound
    '<0,001' stayed '<0,001' beside converted p-values (noticed in session 9)."""
    f = tmp_path / "e.csv"
    f.write_text("driver;p;x\nA;<0,001;1,5\n2,10;0,25;NA\n")
    df = read_csv_table(f, dtype=str, keep_default_na=False)
    assert df["driver"].tolist() == ["A", "2,10"]
    assert df["p"].tolist() == ["<0.001", "0.25"]
    assert df["x"].tolist() == ["1.5", "NA"]
    # the one-mark rule looks at the number columns only: '1.2' in a text column is text
    g = tmp_path / "g.csv"
    g.write_text("label;x\nv1.2;0,5\n1.2 beta;1,5\n")
    assert read_csv_table(g)["x"].tolist() == [0.5, 1.5]


def test_an_edt_pairwise_export_with_decimal_commas_and_bounds_is_read(tmp_path):
    from psychodrive.edt import edt_from_csv

    src = tmp_path / "en.csv"
    de = tmp_path / "de.csv"
    rows = [
        ("criterion", "factor", "level_a", "level_b", "p_bonf"),
        ("sportiness", "max_acceleration", "2.5", "3", "<0.001"),
        ("sportiness", "max_acceleration", "3", "3.5", "0.412"),
        ("sportiness", "max_acceleration", "2.5", "3.5", "<0.001"),
    ]
    src.write_text("".join(",".join(r) + "\n" for r in rows))
    de.write_text("".join(";".join(c.replace(".", ",") for c in r) + "\n" for r in rows))
    pd.testing.assert_frame_equal(edt_from_csv(de), edt_from_csv(src))


def test_a_ragged_row_under_a_semicolon_header_with_a_comma_hints_at_quoting(tmp_path):
    f = tmp_path / "h.csv"
    f.write_text("time_s;speed, km/h\n0;0\n1;2,5\n")
    with pytest.raises(InputError, match=r"row 2: 1 fields.*splits at semicolons.*quotes"):
        read_csv_table(f)


@pytest.mark.parametrize(
    "body",
    [
        "comfort;APP;20;30;1.000\ncomfort;APP;20;40;.012\ncomfort;APP;30;40;.000\n",
        "comfort;APP;20;30;1.000\ncomfort;APP;20;40;<0.001\n",
    ],
)
def test_semicolon_file_with_p_of_1_000_beside_other_decimals_reads(tmp_path, body):
    """SPSS writes p = 1.000 beside .012 or <0.001: those are decimals, so 1.000 is one too
    (review finding: the file was refused as '1.000: a thousands separator?')."""
    f = tmp_path / "pairwise.csv"
    f.write_text("criterion;factor;level_a;level_b;p_bonf\n" + body)
    df = read_csv_table(f, dtype=str)
    assert df.p_bonf.iloc[0] == "1.000"


def test_semicolon_file_of_only_thousands_grouped_points_is_refused(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("a;b\n1.250;12.000\n2.500;3\n")
    with pytest.raises(
        InputError, match=r"row 2, column 'a': '1.250': a decimal point or a thousands"
    ):
        read_csv_table(f)


def test_a_header_cell_in_brackets_is_not_json(tmp_path):
    """Code review: '[id],max_acceleration_mps2,...' (units in brackets, a logger export)
    was refused as JSON."""
    f = tmp_path / "t.csv"
    f.write_text("[id],max_acceleration_mps2,mean_jerk_mps3\n1,2.5,3\n")
    tab = read_csv_table(f)
    assert list(tab.columns) == ["[id]", "max_acceleration_mps2", "mean_jerk_mps3"]
    g = tmp_path / "o.csv"
    g.write_text("{a},b\n1,2\n")
    assert list(read_csv_table(g).columns) == ["{a}", "b"]


def test_an_excel_sep_line_sets_the_delimiter_and_keeps_line_numbers(tmp_path):
    """Review: Excel's 'sep=;' first line was taken for the header ("row 2 has 4 fields,
    the header has 2"); it names the delimiter and is skipped, lines still counted."""
    f = tmp_path / "s.csv"
    f.write_text("sep=;\r\nmax_acceleration_mps2;mean_jerk_mps3\r\n2,5;3\r\n3;x\r\n")
    # ... and the header is named as row 2 (it said "header = row 1", README review)
    with pytest.raises(InputError, match=r"row 4 \(header = row 2\)"):
        from psychodrive.scoring import score_file

        score_file(f)
    f.write_text("sep=;\nt;a\n0,5;1\n")
    df = read_csv_table(f)
    assert list(df.columns) == ["t", "a"] and df["t"].tolist() == [0.5]
    assert df.attrs["lines"] == [3] and df.attrs["header_line"] == 2
    from psychodrive.edt import edt_table

    p = tmp_path / "p.csv"
    p.write_text("sep=;\nlevel_a;level_b;criterion;factor;p_bonf\n2,5;3;c;f;x\n")
    with pytest.raises(InputError, match=r"pairwise table row 3 \(header = row 2\)"):
        edt_table(read_csv_table(p))
    # the named delimiter is used, not guessed from the header (review: a header cell
    # with a comma, and a one-column file, were misread)
    f.write_text("sep=;\ntime_s;acc;note, x\n0,5;1,2;a\n")
    df = read_csv_table(f)
    assert list(df.columns) == ["time_s", "acc", "note, x"] and df["acc"].tolist() == [1.2]
    f.write_text("sep=;\nspeed\n0,5\n1,5\n")
    assert read_csv_table(f)["speed"].tolist() == [0.5, 1.5]
    f.write_text("sep=;\ntime_s,speed\n0.0,1.5\n")  # a wrong sep= line (review)
    with pytest.raises(InputError, match="names ';' as the delimiter .* splits at commas"):
        read_csv_table(f)
    for first in ("SEP=;", '"sep=;";;', "sep=;;"):  # Excel's spellings of the line
        f.write_text(f"{first}\nt;a\n0,5;1\n")
        assert read_csv_table(f)["t"].tolist() == [0.5], first


def test_rows_after_a_line_of_spaces_keep_their_file_line(tmp_path):
    f = tmp_path / "s.csv"
    f.write_bytes(b"a,b\n1,2\n   \n3,x\n")
    assert read_csv_table(f).attrs["lines"] == [2, 4]


def test_an_empty_record_of_a_tab_file_is_a_record_as_in_a_comma_file(tmp_path):
    """Only lines of spaces are blank: a tab file's row of empty fields stays a row, as
    ",," does in a comma file (the blank-line rule had dropped it silently; diff review)."""
    for name, data in (
        ("c.csv", b"a,b,c\n1,2,3\n,,\n4,5,6\n"),
        ("t.csv", b"a\tb\tc\n1\t2\t3\n\t\t\n4\t5\t6\n"),
    ):
        f = tmp_path / name
        f.write_bytes(data)
        df = read_csv_table(f, number_columns=("a", "b", "c"))
        assert len(df) == 3 and df.attrs["lines"] == [2, 3, 4], name
