"""Ingest: layouts, encodings, validation errors, atomicity and idempotence."""

from __future__ import annotations

import csv
import io
import multiprocessing as mp
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _paths import STUDIES
from psychodrive import ingest as ingest_mod
from psychodrive.cli import main
from psychodrive.errors import InputError
from psychodrive.ingest import IngestError, ingest_dataframe, ingest_files
from psychodrive.study import load_study

CRITS = ("sportiness", "jerkiness", "comfort")
ALIASES = {"sportiness": "Sportlichkeit", "jerkiness": "Ruckartigkeit", "comfort": "Komfort"}


@pytest.fixture
def study_dir(tmp_path: Path) -> Path:
    dst = tmp_path / "study"
    dst.mkdir()
    shutil.copy(STUDIES / "study1_acc_jerk" / "study.toml", dst / "study.toml")
    return dst


def _random_table(rng: np.random.Generator, n_subjects: int, p_missing: float) -> pd.DataFrame:
    rows = []
    for s in range(n_subjects):
        for p in range(1, 10):
            for c in CRITS:
                r = None if rng.random() < p_missing else int(rng.integers(1, 6))
                rows.append((f"S{s + 1}", p, c, r))
    df = pd.DataFrame(rows, columns=["subject", "profile", "criterion", "rating"])
    df["rating"] = pd.array(df["rating"], dtype="Int64")
    return df


def _write_layout(
    df: pd.DataFrame, layout: str, delim: str, decimal_comma: bool, encoding: str, use_alias: bool
) -> bytes:
    """Write a tidy table in one of the questionnaire layouts, the way exporters do."""
    study = load_study(STUDIES / "study1_acc_jerk")
    name = (lambda c: ALIASES[c]) if use_alias else (lambda c: c)
    missing = "-9"
    buf = io.StringIO()
    w = csv.writer(buf, delimiter=delim, lineterminator="\r\n" if encoding == "cp1252" else "\n")

    def num(x: float) -> str:
        s = f"{x:g}" if float(x) != int(x) else f"{x:.1f}"
        return s.replace(".", ",") if decimal_comma else s

    def rating(r) -> str:
        if r is pd.NA:
            return missing
        return num(float(r)) if decimal_comma else str(int(r))

    levels = {p.id: p.levels for p in study.profiles}
    if layout == "long":
        w.writerow(["subject", "profile", "criterion", "rating", "max_acceleration", "mean_jerk"])
        for s, p, c, r in df.itertuples(index=False, name=None):
            lv = levels[p]
            w.writerow(
                [s, p, name(c), rating(r), num(lv["max_acceleration"]), num(lv["mean_jerk"])]
            )
    elif layout == "wide":
        w.writerow(["subject", "profile", *(name(c) for c in CRITS), "timestamp"])
        for (s, p), g in df.groupby(["subject", "profile"], sort=False):
            vals = dict(zip(g["criterion"], g["rating"], strict=True))
            w.writerow([s, p, *(rating(vals[c]) for c in CRITS), "2024-05-01 10:00"])
    else:
        cols = [f"{name(c)}_{p}" for p in range(1, 10) for c in CRITS]
        w.writerow(["subject", *cols])
        for s, g in df.groupby("subject", sort=False):
            vals = {
                (p, c): r for p, c, r in zip(g["profile"], g["criterion"], g["rating"], strict=True)
            }
            w.writerow([s, *(rating(vals[(p, c)]) for p in range(1, 10) for c in CRITS)])
    text = buf.getvalue()
    if encoding == "utf-8-sig":
        return b"\xef\xbb\xbf" + text.encode("utf-8")
    return text.encode(encoding)


def _snapshot(d: Path) -> dict[str, bytes]:
    return {
        p.name: p.read_bytes()
        for p in sorted(d.iterdir())
        if p.name in ("responses.csv", "manifest.json")
    }


def _canonical(study_dir: Path) -> pd.DataFrame:
    return load_study(study_dir).load_responses()


# --------------------------------------------------------------------------- property tests

LAYOUTS = st.sampled_from(["long", "wide", "export"])
DELIMS = st.sampled_from([",", ";", "\t"])
ENCODINGS = st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "cp1252"])


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_subjects=st.integers(1, 6),
    layout=LAYOUTS,
    delim=DELIMS,
    decimal_comma=st.booleans(),
    encoding=ENCODINGS,
    use_alias=st.booleans(),
)
def test_every_layout_ingests_to_the_same_canonical_table(
    tmp_path_factory, seed, n_subjects, layout, delim, decimal_comma, encoding, use_alias
):
    if decimal_comma and delim == ",":
        delim = ";"  # exporters never combine a decimal comma with a comma delimiter
    rng = np.random.default_rng(seed)
    df = _random_table(rng, n_subjects, p_missing=0.1)
    base = tmp_path_factory.mktemp("prop")
    ref_dir, dut_dir = base / "ref", base / "dut"
    for d in (ref_dir, dut_dir):
        d.mkdir()
        shutil.copy(STUDIES / "study1_acc_jerk" / "study.toml", d / "study.toml")
    ingest_dataframe(ref_dir, df, "reference.csv")
    f = base / f"export.{layout}.csv"
    f.write_bytes(_write_layout(df, layout, delim, decimal_comma, encoding, use_alias))
    report = ingest_files(dut_dir, [f])
    assert (dut_dir / "responses.csv").read_bytes() == (ref_dir / "responses.csv").read_bytes()
    n_missing = int(df["rating"].isna().sum())
    if n_missing:
        word = "answer" if n_missing == 1 else "answers"
        assert any(f"{n_missing} missing {word}" in m for m in report.messages)
    # missing answers are not counted as ratings (review: "36 ratings ..., 2 missing")
    n_rated = len(df) - n_missing
    assert any(f"layout, {n_rated} ratings from" in m for m in report.messages)
    assert any(
        f"{n_rated} ratings from" in m
        and m.endswith(
            "stored" if not n_missing else f"({n_missing} missing answer{'s' * (n_missing > 1)})"
        )
        for m in report.messages
    )
    # idempotent: the same file again changes nothing
    before = _snapshot(dut_dir)
    again = ingest_files(dut_dir, [f])
    assert not again.changed and again.skipped == [f.name]
    assert _snapshot(dut_dir) == before


CORRUPTIONS = [
    "out_of_scale",
    "not_integer",
    "unknown_profile",
    "unknown_criterion",
    "duplicate",
    "text",
]


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(CORRUPTIONS), row=st.integers(0, 10_000)
)
def test_corruptions_are_rejected_and_change_nothing(tmp_path_factory, seed, kind, row):
    base = tmp_path_factory.mktemp("corrupt")
    d = base / "study"
    d.mkdir()
    shutil.copy(STUDIES / "study1_acc_jerk" / "study.toml", d / "study.toml")
    rng = np.random.default_rng(seed)
    ingest_dataframe(d, _random_table(rng, 2, 0.0), "first.csv")
    before = _snapshot(d)
    df = _random_table(rng, 3, 0.0)
    df["subject"] = df["subject"].str.replace("S", "T")
    text = df.astype({"rating": object}).to_csv(index=False, lineterminator="\n")
    lines = text.splitlines()
    i = 1 + row % (len(lines) - 1)
    s, p, c, r = lines[i].split(",")
    bad = {
        "out_of_scale": f"{s},{p},{c},{rng.choice([0, 6, 9, 42])}",
        "not_integer": f"{s},{p},{c},3.5",
        "unknown_profile": f"{s},{rng.choice([0, 10, 99])},{c},{r}",
        "unknown_criterion": f"{s},{p},agility,{r}",
        "duplicate": lines[1 + (i % (len(lines) - 1))],
        "text": f"{s},{p},{c},gut",
    }[kind]
    if kind == "duplicate":
        lines.append(bad)
        expected_row = len(lines)
    else:
        lines[i] = bad
        expected_row = i + 1
    f = base / "bad.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        ingest_files(d, [f])
    assert f"bad.csv, row {expected_row}" in str(err.value)
    assert _snapshot(d) == before


# --------------------------------------------------------------------------- examples


def test_reingesting_a_subject_with_different_ratings_needs_replace(study_dir, tmp_path):
    df = _random_table(np.random.default_rng(1), 2, 0.0)
    ingest_dataframe(study_dir, df, "a.csv")
    changed = df.copy()
    changed.loc[0, "rating"] = 1 if df.loc[0, "rating"] != 1 else 2
    f = tmp_path / "b.csv"
    changed.to_csv(f, index=False)
    before = _snapshot(study_dir)
    with pytest.raises(InputError, match="already stored with a different rating.*--replace"):
        ingest_files(study_dir, [f])
    assert _snapshot(study_dir) == before
    rep = ingest_files(study_dir, [f], replace=True)
    got = _canonical(study_dir)
    assert int(got.loc[0, "rating"]) == int(changed.loc[0, "rating"])
    assert len(got) == len(df)
    # the overwritten cell is named (it was overwritten without a word)
    r0 = df.loc[0]
    said = [m for m in rep.messages if ": replaced " in m]
    assert said == [
        f"b.csv: replaced 1 stored rating (subject {r0.subject!r}, profile "
        f"{r0.profile}, {r0.criterion!r}: {r0.rating} -> {changed.loc[0, 'rating']})"
    ]


def test_replace_with_a_file_ingested_before_restores_its_ratings(study_dir, tmp_path):
    """Review: after b.csv replaced a rating of a.csv, ingesting a.csv again (same sha256)
    said "nothing to do", also with --replace, and kept b's rating."""
    df = _random_table(np.random.default_rng(2), 2, 0.0)
    a = tmp_path / "a.csv"
    df.to_csv(a, index=False)
    ingest_files(study_dir, [a])
    original = _canonical(study_dir)
    changed = df.copy()
    changed.loc[0, "rating"] = 1 if df.loc[0, "rating"] != 1 else 2
    b = tmp_path / "b.csv"
    changed.to_csv(b, index=False)
    ingest_files(study_dir, [b], replace=True)
    before = _snapshot(study_dir)
    rep = ingest_files(study_dir, [a])  # without --replace: said, nothing changed
    assert _snapshot(study_dir) == before and rep.skipped == ["a.csv"]
    assert any(
        "1 stored rating differs from it now" in m and "--replace restores" in m
        for m in rep.messages
    )
    a2 = tmp_path / "a2.csv"  # the same content twice in one command (review)
    a2.write_bytes(a.read_bytes())
    rep = ingest_files(study_dir, [a, a2], replace=True)
    pd.testing.assert_frame_equal(_canonical(study_dir), original)
    assert any("a.csv: replaced 1 stored rating" in m for m in rep.messages)
    assert any("a2.csv: same content as a.csv given earlier" in m for m in rep.messages)
    assert not any("differs from it now" in m for m in rep.messages)
    # once restored, the same file again has nothing to do
    rep = ingest_files(study_dir, [a], replace=True)
    assert rep.skipped == ["a.csv"] and "nothing to do" in rep.messages[-1]


def test_an_excel_sep_line_is_skipped_and_rows_keep_their_file_lines(study_dir, tmp_path):
    """Review: an Excel export starting 'sep=;' gave "row 2: has 4 fields, the header has 2"."""
    df = _random_table(np.random.default_rng(5), 1, 0.0)
    body = _write_layout(df, "long", ";", True, "utf-8", False).decode("utf-8")
    f = tmp_path / "x.csv"
    f.write_text("sep=;\n" + body)
    ingest_files(study_dir, [f])
    ref = tmp_path / "ref"
    ref.mkdir()
    shutil.copy(study_dir / "study.toml", ref / "study.toml")
    ingest_dataframe(ref, df, "ref.csv")
    assert (study_dir / "responses.csv").read_bytes() == (ref / "responses.csv").read_bytes()
    bad = tmp_path / "bad.csv"
    lines = body.splitlines()
    lines[3] = lines[3].rsplit(";", 3)[0] + ";9;2,5;5,0"  # rating 9 on file line 5
    bad.write_text("sep=;\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"bad\.csv, row 5"):
        ingest_files(study_dir, [bad])


def test_cli_ingest_prints_subject_ids_verbatim(study_dir, tmp_path, capsys):
    """The CLI printed ingest messages as rich markup: a subject id "[s1]" vanished from
    "replaced ... subject '[s1]'" (and from the incomplete-subject warning)."""
    from _clirun import run_cli

    df = _random_table(np.random.default_rng(4), 1, 0.0)
    df["subject"] = "[s1]"
    a = tmp_path / "a.csv"
    df.to_csv(a, index=False)
    assert run_cli(["ingest", str(study_dir), str(a)]) == 0
    changed = df.copy()
    changed.loc[0, "rating"] = 1 if df.loc[0, "rating"] != 1 else 2
    b = tmp_path / "b [v2].csv"
    changed.to_csv(b, index=False)
    capsys.readouterr()
    assert run_cli(["ingest", str(study_dir), str(b), "--replace"]) == 0
    out = capsys.readouterr().out
    assert "b [v2].csv: replaced 1 stored rating (subject '[s1]', profile 1" in out


def test_subject_ids_differing_in_case_and_formula_ids_are_warned(study_dir, tmp_path):
    """'S1' and 's1' were stored as two subjects without a note, and an id such as
    '=cmd|...' without a word that spreadsheet programs run it as a formula. The warnings
    name the file, are given once (not again when a later file touches the id), also for
    internal spaces and full-width characters, and spare numbers such as '-1'."""
    a = _random_table(np.random.default_rng(5), 2, 0.0)  # S1, S2
    ingest_dataframe(study_dir, a, "a.csv")
    b = _random_table(np.random.default_rng(6), 2, 0.0)
    b["subject"] = b["subject"].map({"S1": "s1", "S2": "=cmd|' /C calc'!A0"})
    f = tmp_path / "b.csv"
    b.to_csv(f, index=False)
    rep = ingest_files(study_dir, [f])
    warn = [m for m in rep.messages if m.startswith("WARNING")]
    assert (
        "WARNING: b.csv: subject id 's1' differs from 'S1' (stored) only in case, spaces or "
        "character width"
    ) in " ".join(warn), warn
    assert any("b.csv: subject id \"=cmd|' /C calc'!A0\" begins with '='" in m for m in warn)
    stored = _canonical(study_dir)
    assert {"S1", "s1", "=cmd|' /C calc'!A0"} <= set(stored["subject"])  # verbatim
    # two new variants in one ingest (internal space, full width) and a negative number
    c = _random_table(np.random.default_rng(7), 3, 0.0)
    c["subject"] = c["subject"].map({"S1": "S 2", "S2": "\uff33\uff12", "S3": "-1"})
    g = tmp_path / "c.csv"
    c.to_csv(g, index=False)
    rep = ingest_files(study_dir, [g])
    warn = [m for m in rep.messages if m.startswith("WARNING")]
    twins = [m for m in warn if "only in case" in m]
    assert len(twins) == 1, warn  # one warning for the group of 'S 2', 'Ｓ２' and 'S2'
    assert "subject id 'S 2' differs from 'S2' (stored), 'Ｓ２' (c.csv)" in twins[0]
    assert not [m for m in warn if "formula" in m]  # '-1' is a number
    # a file touching 's1' again: no repeated warning
    d = b[b.subject == "s1"].copy()
    d["rating"] = d["rating"]
    h = tmp_path / "d.csv"
    d.iloc[::-1].to_csv(h, index=False)
    rep = ingest_files(study_dir, [h])
    assert not [m for m in rep.messages if "only in case" in m], rep.messages


def test_replace_lists_the_first_overwritten_cells_and_counts_the_rest(study_dir, tmp_path):
    df = _random_table(np.random.default_rng(2), 3, 0.0)
    ingest_dataframe(study_dir, df, "a.csv")
    changed = df.copy()
    changed["rating"] = np.where(df["rating"] == 5, 1, df["rating"] + 1)
    f = tmp_path / "all.csv"
    changed.to_csv(f, index=False)
    rep = ingest_files(study_dir, [f], replace=True)
    said = [m for m in rep.messages if ": replaced " in m]
    assert len(said) == 1
    assert said[0].startswith(f"all.csv: replaced {len(df)} stored ratings (")
    assert said[0].count(" -> ") == 10 and f"… ({len(df)} in all)" in said[0]
    # same ratings again: nothing is overwritten, nothing is said (same sha256: skipped)
    g = tmp_path / "same.csv"
    changed.iloc[::-1].to_csv(g, index=False)
    rep = ingest_files(study_dir, [g], replace=True)
    assert not [m for m in rep.messages if ": replaced " in m]


@pytest.mark.parametrize("tamper", ["manifest_deleted", "responses_edited"])
def test_provenance_the_manifest_cannot_vouch_for_is_said_and_recorded(study_dir, tmp_path, tamper):
    """With manifest.json deleted, an ingest wrote a new manifest listing only its own file
    and the stored ratings' sources were lost without a word; a responses.csv edited by
    hand (SHA-256 no longer the manifest's) was re-hashed silently (bad-input audit)."""
    import json

    df = _random_table(np.random.default_rng(3), 2, 0.0)
    ingest_dataframe(study_dir, df.iloc[: len(df) // 2], "a.csv")
    st = load_study(study_dir)
    if tamper == "manifest_deleted":
        st.manifest_path.unlink()
        expect = "was missing: their source files are not recorded"
    else:
        stored = pd.read_csv(st.responses_path)
        stored.loc[0, "rating"] = 1 if stored.loc[0, "rating"] != 1 else 2  # a valid hand edit
        stored.to_csv(st.responses_path, index=False)
        expect = "had been changed outside psychodrive ingest"
    f = tmp_path / "b.csv"
    df.iloc[len(df) // 2 :].to_csv(f, index=False)
    rep = ingest_files(study_dir, [f])
    assert any(m.startswith("WARNING: ") and expect in m for m in rep.messages), rep.messages
    man = json.loads(st.manifest_path.read_text())
    assert [expect in n["note"] for n in man["notes"]] == [True]
    # an untampered ingest adds no note
    g = tmp_path / "c.csv"
    _random_table(np.random.default_rng(4), 3, 0.0).query("subject == 'S3'").to_csv(g, index=False)
    rep = ingest_files(study_dir, [g])
    assert not any(m.startswith("WARNING: ") and "manifest" in m for m in rep.messages)
    assert len(json.loads(st.manifest_path.read_text())["notes"]) == 1


def test_missing_cells_are_stored_and_counted(study_dir, tmp_path):
    df = _random_table(np.random.default_rng(2), 3, 0.0)
    df.loc[[0, 5, 7], "rating"] = pd.NA
    ingest_dataframe(study_dir, df, "a.csv")
    got = _canonical(study_dir)
    assert int(got["rating"].isna().sum()) == 3
    Y, subjects, excluded = load_study(study_dir).wide_array(got)
    assert Y.shape == (2, 3, 3, 3) and list(excluded) == ["S1"]
    assert "3 of 27 ratings missing" in excluded["S1"]


def test_export_layout_with_subject_column_hint(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    toml = (STUDIES / "study1_acc_jerk" / "study.toml").read_text()
    toml = toml.replace(
        'pattern = "{criterion}_{profile}"',
        'pattern = "{criterion}[{profile}]"\nsubject_column = "CASE"',
    )
    (d / "study.toml").write_text(toml)
    cols = [f"{ALIASES[c]}[{p}]" for p in range(1, 10) for c in CRITS]
    f = tmp_path / "sosci.csv"
    f.write_text(
        "CASE;STARTED;" + ";".join(cols) + "\n" + "101;2024-01-01;" + ";".join(["3"] * 27) + "\n",
        encoding="cp1252",
    )
    rep = ingest_files(d, [f])
    assert "export layout" in rep.messages[0] and "STARTED" in rep.messages[0]
    got = _canonical(d)
    assert set(got["subject"]) == {"101"} and (got["rating"] == 3).all()


def test_absent_design_columns_are_reported_and_recorded(tmp_path):
    """An export without the Komfort_9 column (or a wide file without a criterion column)
    was accepted as complete: "26 ratings from 1 subject", manifest "missing: 0", and the
    subject later dropped listwise without a word at ingest (README walkthrough finding).
    The warning is about the merged data: complementary files give none (review)."""
    import json

    d = tmp_path / "s"
    d.mkdir()
    (d / "study.toml").write_text((STUDIES / "study1_acc_jerk" / "study.toml").read_text())
    cols = [f"{ALIASES[c]}_{p}" for p in range(1, 10) for c in CRITS]
    gone = cols.pop()  # the last criterion of profile 9
    f = tmp_path / "export.csv"
    f.write_text("subject," + ",".join(cols) + "\n" + "S1," + ",".join(["3"] * 26) + "\n")
    rep = ingest_files(d, [f])
    text = " ".join(rep.messages)
    assert f"1 criterion × profile column(s) of the design not in this file ({gone})" in text
    assert "WARNING: 1 subject(s) of this ingest lack cells of the design" in text
    assert "S1: 1 cell(s), e.g. comfort × profile 9" in text
    entry = json.loads((d / "manifest.json").read_text())["files"][0]
    assert entry["absent_columns"] == [gone] and entry["missing"] == 0
    # a second file supplying the cell completes S1: no warning any more
    g = tmp_path / "export2.csv"
    g.write_text(f"subject,{gone}\nS1,4\n")
    assert "WARNING" not in " ".join(ingest_files(d, [g]).messages)
    # two complementary files in one call: no warning
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("subject," + ",".join(cols[:13]) + "\nS2," + ",".join(["2"] * 13) + "\n")
    b.write_text("subject," + ",".join([*cols[13:], gone]) + "\nS2," + ",".join(["2"] * 14) + "\n")
    assert "WARNING" not in " ".join(ingest_files(d, [a, b]).messages)
    # a long file with one criterion only
    lng = tmp_path / "long.csv"
    lng.write_text(
        "subject,profile,criterion,rating\n"
        + "".join(f"S3,{p},sportiness,3\n" for p in range(1, 10))
    )
    assert "WARNING: 1 subject(s)" in " ".join(ingest_files(d, [lng]).messages)


def test_missing_answers_are_named_and_the_design_decides_the_wording(tmp_path):
    """A subject whose gap is a missing-answer code was only counted at ingest ("1 missing
    answers") and then excluded listwise by analyze; a profiles design was told "the
    analyses exclude them listwise" although it keeps them (stats review)."""
    d = tmp_path / "s"
    d.mkdir()
    toml = (STUDIES / "study1_acc_jerk" / "study.toml").read_text()
    (d / "study.toml").write_text(toml)
    cols = [f"{ALIASES[c]}_{p}" for p in range(1, 10) for c in CRITS]
    f = tmp_path / "e.csv"
    f.write_text(
        "subject,"
        + ",".join(cols)
        + "\n"
        + "S1,"
        + ",".join(["3"] * 27)
        + "\n"
        + "S2,-9,"
        + ",".join(["3"] * 26)
        + "\n"
    )
    text = " ".join(ingest_files(d, [f]).messages)
    first = CRITS[0]
    assert (
        f"WARNING: 1 subject(s) of this ingest have missing answers (S2: 1 cell(s), e.g. "
        f"{first} × profile 1); the RM analyses exclude them listwise" in text
    )
    assert "S1" not in text.split("missing answers")[1]
    # the same file in a profiles design: kept, and said so
    p = tmp_path / "p"
    p.mkdir()
    assert 'design = "factorial"' in toml
    (p / "study.toml").write_text(toml.replace('design = "factorial"', 'design = "profiles"'))
    text = " ".join(ingest_files(p, [f]).messages)
    assert "have missing answers (S2" in text
    assert "a profiles design keeps them" in text and "listwise" not in text


def test_absent_columns_with_a_pattern_of_further_placeholders(tmp_path):
    """`pattern = "{criterion}_{profile}_{wave}"`: naming an absent column raised KeyError
    'wave' (review)."""
    d = tmp_path / "s"
    d.mkdir()
    toml = (STUDIES / "study1_acc_jerk" / "study.toml").read_text()
    (d / "study.toml").write_text(
        toml.replace(
            'pattern = "{criterion}_{profile}"', 'pattern = "{criterion}_{profile}_{wave}"'
        )
    )
    cols = [f"{ALIASES[c]}_{p}_{{wave}}" for p in range(1, 10) for c in CRITS][:-1]
    f = tmp_path / "e.csv"
    f.write_text("subject," + ",".join(cols) + "\nS1," + ",".join(["3"] * 26) + "\n")
    rep = ingest_files(d, [f])
    assert "Komfort_9_{wave}" in " ".join(rep.messages)


def test_unreadable_and_empty_files(study_dir, tmp_path):
    with pytest.raises(InputError, match="nope.csv.*cannot be read"):
        ingest_files(study_dir, [tmp_path / "nope.csv"])
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(InputError, match="empty.csv.*empty"):
        ingest_files(study_dir, [empty])
    seps = tmp_path / "seps.csv"
    seps.write_text(",,,\n , ,,\n")
    with pytest.raises(InputError, match="seps.csv: has no values"):
        ingest_files(study_dir, [seps])
    binary = tmp_path / "x.xlsx"
    binary.write_bytes(b"PK\x03\x04\x00\x00binary\x00")
    with pytest.raises(InputError, match="binary"):
        ingest_files(study_dir, [binary])
    assert not (study_dir / "responses.csv").exists()


def test_crash_between_write_and_rename_keeps_stored_data(study_dir, tmp_path, monkeypatch):
    df = _random_table(np.random.default_rng(3), 2, 0.0)
    ingest_dataframe(study_dir, df, "a.csv")
    before = _snapshot(study_dir)
    more = _random_table(np.random.default_rng(4), 2, 0.0)
    more["subject"] = more["subject"].str.replace("S", "N")
    f = tmp_path / "b.csv"
    more.to_csv(f, index=False)

    def crash(src, dst):
        raise OSError("simulated crash before rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated crash"):
        ingest_files(study_dir, [f])
    monkeypatch.undo()
    assert _snapshot(study_dir) == before
    assert not [p for p in study_dir.iterdir() if p.name.endswith(".tmp")]
    ingest_files(study_dir, [f])
    assert _canonical(study_dir)["subject"].nunique() == 4


def test_crash_between_the_two_renames_recovers_on_reingest(study_dir, tmp_path, monkeypatch):
    ingest_dataframe(study_dir, _random_table(np.random.default_rng(5), 2, 0.0), "a.csv")
    more = _random_table(np.random.default_rng(6), 1, 0.0)
    more["subject"] = "Z1"
    f = tmp_path / "z.csv"
    more.to_csv(f, index=False)
    real = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError("simulated crash")
        real(src, dst)

    monkeypatch.setattr(os, "replace", second_fails)
    with pytest.raises(OSError):
        ingest_files(study_dir, [f])
    monkeypatch.undo()
    # responses already hold Z1, the manifest does not know the file: re-ingest is a no-op merge
    ingest_files(study_dir, [f])
    got = _canonical(study_dir)
    assert got["subject"].nunique() == 3
    assert len(got) == 3 * 27


def _killable_ingest(study_dir: str, file: str) -> None:  # pragma: no cover - runs in child
    real = os.replace

    def slow(src, dst):
        import time

        time.sleep(30)
        real(src, dst)

    os.replace = slow
    ingest_files(study_dir, [file])


def test_killed_ingest_leaves_the_study_intact(study_dir, tmp_path):
    ingest_dataframe(study_dir, _random_table(np.random.default_rng(7), 2, 0.0), "a.csv")
    before = _snapshot(study_dir)
    more = _random_table(np.random.default_rng(8), 2, 0.0)
    more["subject"] = more["subject"].str.replace("S", "K")
    f = tmp_path / "k.csv"
    more.to_csv(f, index=False)
    proc = mp.get_context("fork").Process(target=_killable_ingest, args=(str(study_dir), str(f)))
    proc.start()
    import time

    deadline = time.time() + 20
    while time.time() < deadline and not [
        p for p in study_dir.iterdir() if p.name.endswith(".tmp")
    ]:
        time.sleep(0.02)
    proc.kill()
    proc.join()
    assert _snapshot(study_dir) == before
    assert load_study(study_dir).load_responses()["subject"].nunique() == 2


def test_concurrent_ingests_are_serialised(study_dir, tmp_path):
    files = []
    for k in range(4):
        df = _random_table(np.random.default_rng(10 + k), 2, 0.0)
        df["subject"] = df["subject"].str.replace("S", f"P{k}_")
        f = tmp_path / f"p{k}.csv"
        df.to_csv(f, index=False)
        files.append(str(f))
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=ingest_files, args=(str(study_dir), [f])) for f in files]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    assert all(p.exitcode == 0 for p in procs)
    got = _canonical(study_dir)
    assert got["subject"].nunique() == 8
    manifest = ingest_mod.read_manifest(load_study(study_dir))
    assert sorted(e["file"] for e in manifest["files"]) == sorted(Path(f).name for f in files)


def test_cli_exit_codes(study_dir, tmp_path, capsys):
    f = tmp_path / "bad.csv"
    f.write_text("subject,profile,criterion,rating\ns1,1,sportiness,9\n")
    with pytest.raises(SystemExit) as e:
        main(["ingest", str(study_dir), str(f)])
    assert e.value.code == 2
    assert "bad.csv, row 2, column 'rating'" in capsys.readouterr().err
    assert not (study_dir / "responses.csv").exists()
    good = tmp_path / "good.csv"
    _random_table(np.random.default_rng(0), 1, 0.0).to_csv(good, index=False)
    main(["ingest", str(study_dir), str(good)])
    assert "27 ratings" in capsys.readouterr().out


def test_atomic_writes_get_normal_permissions(tmp_path):
    from psychodrive._io import atomic_write_text

    out = atomic_write_text(tmp_path / "x.txt", "hello\n")
    mask = os.umask(0)
    os.umask(mask)
    assert (out.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert out.read_text() == "hello\n"


def test_cp1252_file_with_umlauts(study_dir, tmp_path):
    """A real cp1252 export (non-UTF-8 bytes) is decoded and recorded as cp1252."""
    f = tmp_path / "export.csv"
    rows = [f"S1;{p};3;4;2;Prüfung ä" for p in range(1, 10)]
    f.write_bytes(
        (
            "subject;profile;Sportlichkeit;Ruckartigkeit;Komfort;Bemerkung\r\n"
            + "\r\n".join(rows)
            + "\r\n"
        ).encode("cp1252")
    )
    with pytest.raises(UnicodeDecodeError):
        f.read_bytes().decode("utf-8")
    rep = ingest_files(study_dir, [f])
    assert "Bemerkung" in rep.messages[0]
    got = _canonical(study_dir)
    assert len(got) == 27 and (got.loc[got.criterion == "comfort", "rating"] == 2).all()
    manifest = ingest_mod.read_manifest(load_study(study_dir))
    assert manifest["files"][0]["encoding"] == "cp1252"
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"subject,profile,sportiness\nS1,1,3\x81\n")  # 0x81 is undefined in cp1252
    with pytest.raises(InputError, match=r"bad.csv: cannot be decoded as UTF-8, UTF-16 or cp1252"):
        ingest_files(study_dir, [bad])


def test_rows_are_numbered_by_file_line_despite_blank_lines(study_dir, tmp_path):
    f = tmp_path / "blank.csv"
    f.write_text("\nsubject,profile,sportiness,jerkiness,comfort\n\nS1,1,3,3,3\n\nS1,2,9,3,3\n")
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [f])
    assert exc.value.problems == [
        "blank.csv, row 6, column 'sportiness': rating 9 is outside the scale 1..5"
    ]
    f.write_text("\nsubject,profile,sportiness,sportiness\nS1,1,3,3\n")
    with pytest.raises(InputError, match=r"blank.csv, row 2: duplicate column"):
        ingest_files(study_dir, [f])
    assert not (study_dir / "responses.csv").exists()


def _wide_file(path: Path, ratings: dict[int, tuple[int, int, int]], header=None) -> Path:
    header = header or "subject,profile,sportiness,jerkiness,comfort"
    lines = [header] + [f"S1,{p},{a},{b},{c}" for p, (a, b, c) in ratings.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_conflicts_name_row_and_column_and_come_with_parse_errors(study_dir, tmp_path):
    full = {p: (3, 3, 3) for p in range(1, 10)}
    ingest_files(study_dir, [_wide_file(tmp_path / "a.csv", full)])
    before = _snapshot(study_dir)
    changed = dict(full)
    changed[4] = (3, 5, 3)
    b = _wide_file(tmp_path / "b.csv", changed)
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [b])
    (msg,) = exc.value.problems
    assert msg.startswith("b.csv, row 5, column 'jerkiness': subject 'S1' is already stored")
    # a file with a parse error and a file with a conflict: both reported in one run
    broken = _wide_file(tmp_path / "c.csv", {1: (3, 3, 7)})
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [broken, b])
    probs = exc.value.problems
    assert any(p.startswith("c.csv, row 2, column 'comfort'") for p in probs)
    assert any(p.startswith("b.csv, row 5, column 'jerkiness'") for p in probs)
    assert _snapshot(study_dir) == before


def test_wide_layout_rejects_a_misspelled_criterion_column(study_dir, tmp_path):
    full = {p: (3, 3, 3) for p in range(1, 10)}
    f = _wide_file(
        tmp_path / "typo.csv", full, header="subject,profile,sportiness,jerkiness,komfrot"
    )
    with pytest.raises(
        InputError,
        match=r"typo.csv, row 1, column 'komfrot': unknown criterion "
        r"column \(did you mean 'komfort'\?\)",
    ):
        ingest_files(study_dir, [f])
    assert not (study_dir / "responses.csv").exists()
    # unrelated extra columns stay ignored and reported
    g = tmp_path / "extra.csv"
    g.write_text(
        "subject,profile,sportiness,jerkiness,comfort,age\n"
        + "".join(f"S1,{p},3,3,3,34\n" for p in range(1, 10))
    )
    rep = ingest_files(study_dir, [g])
    assert "ignored columns ['age']" in rep.messages[0]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.lists(
            st.one_of(
                st.sampled_from(["", " ", "subject", "profile", "criterion", "rating", "3"]),
                st.sampled_from(["sportiness", "Komfort", "Komfort_1", "S1", "1", "-9", "x"]),
                st.text(alphabet=',;\t"\n äöü0123456789', max_size=4),
            ),
            max_size=6,
        ),
        max_size=6,
    ),
    st.sampled_from([",", ";", "\t"]),
    st.sampled_from(["utf-8", "utf-16", "cp1252"]),
)
def test_arbitrary_files_give_a_parse_or_an_input_error(rows, delim, encoding):
    """Whatever a file holds, parsing ends in a result or a clear InputError, never a crash."""
    study = load_study(STUDIES / "study1_acc_jerk")
    text = "\n".join(delim.join(r) for r in rows)
    try:
        pf = ingest_mod.parse_questionnaire(text.encode(encoding), "f.csv", study)
    except InputError as exc:
        assert str(exc).startswith("f.csv") or "f.csv" in str(exc)
    else:
        assert list(pf.data.columns) == ["subject", "profile", "criterion", "rating"]
        assert len(pf.cell_refs) == len(pf.data)


def test_folder_lock_falls_back_to_a_lock_file_where_folders_cannot_be_locked(
    tmp_path, monkeypatch
):
    """On NFS flock() on a folder opened read-only fails (EBADF); the study folder lock then
    uses a lock file, as before (review)."""
    import errno
    import fcntl

    from psychodrive import _io

    real = fcntl.flock
    calls = []

    def flock(fd, op):
        import os
        import stat

        if stat.S_ISDIR(os.fstat(fd).st_mode):
            calls.append("dir")
            raise OSError(errno.EBADF, "Bad file descriptor")
        calls.append("file")
        return real(fd, op)

    monkeypatch.setattr(_io.fcntl, "flock", flock)
    with _io.dir_lock(tmp_path):
        pass
    assert calls[0] == "dir" and "file" in calls
    assert (tmp_path / ".ingest.lock").exists()


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"subject,profile,criterion,rating\rS1,1,sportiness,3\rS1,2,sportiness,4\r", None),
        (
            b"subject,profile,criterion,rating\nS1,1,sportiness," + b"3" * 200_000 + b"\n",
            r"row 2, column 'rating': rating '3{40}'… \(200000 characters\) is not an integer",
        ),
        (
            b"subject,profile,criterion,rating\nS1,1,sportiness,1e999\n",
            r"'1e999' is not an integer",
        ),
    ],
)
def test_cr_only_files_and_huge_cells_are_read_or_refused_clearly(tmp_path, content, pattern):
    """Classic-Mac line ends and a field over 131072 characters raised csv.Error tracebacks;
    a 200 000-digit rating an OverflowError (bad-input audit)."""
    d = tmp_path / "s1"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    (d / "responses.csv").unlink()
    (d / "manifest.json").unlink()
    f = tmp_path / "q.csv"
    f.write_bytes(content)
    if pattern is None:
        ingest_files(d, [f])
        got = pd.read_csv(d / "responses.csv")
        assert sorted(zip(got.profile, got.rating, strict=True)) == [(1, 3), (2, 4)]
    else:
        with pytest.raises(InputError, match=pattern):
            ingest_files(d, [f])
        assert not (d / "responses.csv").exists()


def test_the_study_s_own_files_and_ids_with_line_breaks_are_refused(tmp_path):
    """`ingest s3 s3/responses.csv` added a manifest entry for the study's own file; a quoted
    subject ID holding a newline was stored (bad-input audit)."""
    d = tmp_path / "s1"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    before = _snapshot(d)
    with pytest.raises(InputError, match="is the study's own stored file"):
        ingest_files(d, [d / "responses.csv"])
    f = tmp_path / "q.csv"
    f.write_text('subject,profile,criterion,rating\n"S9\nX",1,sportiness,3\n')
    with pytest.raises(InputError, match="holds a line break or control character"):
        ingest_files(d, [f])
    assert _snapshot(d) == before
    # a no-break space (common from spreadsheets) is an ordinary character of an ID
    f.write_text("subject,profile,criterion,rating\nV\u00a09,1,sportiness,3\n", encoding="utf-8")
    ingest_files(d, [f])
    assert "V\u00a09" in set(pd.read_csv(d / "responses.csv", dtype=str)["subject"])


def test_a_read_only_responses_file_is_not_replaced(study_dir, tmp_path, capsys):
    """A chmod 444 responses.csv was replaced by a writable file holding the new ratings
    (re-check finding); the write bits are checked, so the test holds for root too."""
    ingest_dataframe(study_dir, _random_table(np.random.default_rng(3), 1, 0.0), "a.csv")
    resp = study_dir / "responses.csv"
    resp.chmod(0o444)
    before = _snapshot(study_dir)
    good = tmp_path / "b.csv"
    _random_table(np.random.default_rng(4), 2, 0.0).assign(
        subject=lambda d: d.subject + "x"
    ).to_csv(good, index=False)
    with pytest.raises(SystemExit) as e:
        main(["ingest", str(study_dir), str(good)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"cannot replace {resp}: the file is read-only" in err
    assert _snapshot(study_dir) == before
    assert resp.stat().st_mode & 0o777 == 0o444


def test_a_file_given_twice_in_one_command_is_named_as_a_copy(study_dir, tmp_path):
    """The second copy was reported "already ingested" before the line that ingested the
    first (cosmetic finding)."""
    a = tmp_path / "a.csv"
    _random_table(np.random.default_rng(5), 1, 0.0).to_csv(a, index=False)
    b = tmp_path / "b.csv"
    b.write_bytes(a.read_bytes())
    rep = ingest_files(study_dir, [a, b])
    assert rep.added == ["a.csv"] and rep.skipped == ["b.csv"]
    assert any(
        m.startswith("b.csv: same content as a.csv given earlier in this command")
        for m in rep.messages
    )
    rep = ingest_files(study_dir, [b])
    assert rep.messages[0] == "b.csv: already ingested (same sha256); nothing to do"


def test_an_empty_subject_id_of_a_wide_row_is_reported_once(study_dir, tmp_path):
    """A one-row-per-subject export row without its ID gave 27 identical error lines."""
    f = tmp_path / "wide.csv"
    items = [f"{c}_{p}" for p in range(1, 10) for c in CRITS]
    f.write_text(
        "subject," + ",".join(items) + "\n"
        + "S1," + ",".join("3" for _ in items) + "\n"
        + "," + ",".join("4" for _ in items) + "\n"
    )  # fmt: skip
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [f])
    assert exc.value.problems == ["wide.csv, row 3, column 'subject': empty subject ID"]
    assert not (study_dir / "responses.csv").exists()


def test_missing_subject_column_lists_the_names_looked_for(study_dir, tmp_path):
    """README review: the message said only "expected a column named 'subject'" though
    subject_id, participant, id, case, vp and proband are detected as well."""
    f = tmp_path / "r.csv"
    f.write_text("person,profile,sportiness\n1,1,3\n")
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [f])
    msg = str(exc.value)
    assert "r.csv, row 1: no subject column" in msg
    for name in ("subject", "subject_id", "participant", "id", "case", "vp", "proband"):
        assert f"'{name}'" in msg
    assert "[ingest] subject_column" in msg


@pytest.mark.parametrize("text", ["1,1,sportiness,4\n", "1,1,3,4\n2,1,3,5\n", "1;2,5;3\n"])
def test_a_headerless_file_is_named_as_missing_its_header(study_dir, tmp_path, text):
    """Study CLI review: a headerless file gave "has a header but no data rows" or
    "duplicate column name(s) ['1']" (README: refused as a missing header row)."""
    f = tmp_path / "r.csv"
    f.write_text(text)
    with pytest.raises(InputError) as exc:
        ingest_files(study_dir, [f])
    msg = str(exc.value)
    if "sportiness" in text:  # a text cell: the row may be a header (then other errors)
        assert "missing header" not in msg
    else:
        assert "r.csv, row 1: the first row holds only numbers" in msg
        assert "a missing header row?" in msg


def test_problems_are_listed_in_file_and_row_order(tmp_path):
    """The checks run column by column: the problems of rows 2-5 were listed as rows 3, 4,
    2, 5 (README review). Now by file (in the order given), then row; and "1 missing
    answer" is singular."""
    d = tmp_path / "s"
    d.mkdir()
    (d / "study.toml").write_text((STUDIES / "study1_acc_jerk" / "study.toml").read_text())
    bad = tmp_path / "z_bad.csv"
    bad.write_text(
        "subject,profile,criterion,rating\nS20,1,sportiness,7\nS20,10,comfort,3\n"
        "S20,2,Fahrspass,3\nS20,3,comfort,2.5\n"
    )
    other = tmp_path / "a_bad.csv"
    other.write_text("subject,profile,criterion,rating\nS21,1,sportiness,9\n")
    with pytest.raises(IngestError) as err:
        ingest_files(d, [bad, other])
    rows = [p.split(":", 1)[0] for p in err.value.problems]
    assert rows == [
        "z_bad.csv, row 2, column 'rating'",
        "z_bad.csv, row 3, column 'profile'",
        "z_bad.csv, row 4, column 'criterion'",
        "z_bad.csv, row 5, column 'rating'",
        "a_bad.csv, row 2, column 'rating'",
    ]
    one = tmp_path / "one.csv"
    one.write_text("subject,profile,criterion,rating\nS22,1,sportiness,-9\n")
    assert any(
        "1 missing answer" in m and "answers" not in m for m in ingest_files(d, [one]).messages
    )


@pytest.mark.parametrize(
    ("manifest", "message"),
    [
        ('{"files": [null]}', "key 'files[0]': expected an object (one ingested file), got null"),
        ('{"files": [{"sha256": [1]}]}', "key 'files[0].sha256': expected a string, got [1]"),
        ('{"files": [{"file": "a.csv"}, 7]}', "key 'files[1]': expected an object"),
    ],
)
def test_a_corrupted_manifest_entry_is_named_not_a_traceback(tmp_path, capsys, manifest, message):
    """Hand-edited manifest entries gave AttributeError/TypeError tracebacks in ingest and
    analyze (fuzz review); ingest refuses them by key, analyze's page says the manifest
    could not be read (it had said "No ingest manifest")."""
    dst = tmp_path / "s"
    dst.mkdir()
    src = STUDIES / "study1_acc_jerk"
    shutil.copy(src / "responses.csv", dst / "responses.csv")
    (dst / "study.toml").write_text(
        "\n".join(
            ln
            for ln in (src / "study.toml").read_text().splitlines()
            if not ln.startswith("validation")
        )
        + "\n"
    )
    (dst / "manifest.json").write_text(manifest)
    before = (dst / "responses.csv").read_bytes()
    with pytest.raises(SystemExit) as exc:
        main(["ingest", str(dst), str(src / "responses.csv")])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert (dst / "responses.csv").read_bytes() == before
    assert (dst / "manifest.json").read_text() == manifest
    main(["analyze", str(dst), "--out", str(tmp_path / "r")])
    page = (tmp_path / "r" / "index.html").read_text()
    assert "The ingest manifest could not be read: manifest.json: key" in page
