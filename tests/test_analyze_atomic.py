"""`psychodrive analyze` writes nothing when a step fails, and the pipeline fits once."""

from __future__ import annotations

from pathlib import Path

import pytest

from _paths import STUDIES
from psychodrive import analysis, objectivation, report


def test_failing_report_leaves_no_partial_output(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("figure rendering failed")

    monkeypatch.setattr(report, "build_study_report", broken)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="figure rendering failed"):
        analysis.run_analyze(STUDIES / "study1_acc_jerk", out)
    assert not out.exists() or not any(out.rglob("*"))


def test_pipeline_fits_each_study_once(tmp_path, monkeypatch):
    from psychodrive.pipeline import run_pipeline

    calls: list[str] = []
    real = objectivation.fit_study

    def counting(study, **kwargs):
        calls.append(study.name)
        return real(study, **kwargs)

    monkeypatch.setattr(objectivation, "fit_study", counting)
    studies = tmp_path / "studies"
    studies.mkdir()
    import shutil

    for name in ("study1_acc_jerk", "study1_validation"):
        shutil.copytree(STUDIES / name, studies / name)
    res = run_pipeline(studies, tmp_path / "reports", progress=False, jobs=1, scoring=False)
    assert res.ok
    assert calls == ["study1_acc_jerk"]
    assert (tmp_path / "reports" / "study1_acc_jerk" / "tables" / "logistic.csv").is_file()


def test_rerun_without_models_removes_the_earlier_model_tables_and_figures(tmp_path):
    """Re-running analyze into a folder after the models could no longer be fitted left the
    old logistic.csv, logistic_fit.csv, validation.csv and model figures beside the new
    results.json (README walkthrough finding); files that are not the analysis's stay."""
    import re
    import shutil

    src = tmp_path / "studies"
    for name in ("study1_acc_jerk", "study1_validation"):
        shutil.copytree(STUDIES / name, src / name)
    out = tmp_path / "out"
    analysis.run_analyze(src / "study1_acc_jerk", out)
    assert (out / "tables" / "logistic.csv").exists()
    assert (out / "figures" / "region_map.svg").exists()
    (out / "tables" / "notes.txt").write_text("mine")
    (out / "tables" / "my_own.csv").write_text("a\n1\n")  # a user's CSV: never pruned
    (out / "figures" / "logo.svg").write_text("<svg/>")
    toml = src / "study1_acc_jerk" / "study.toml"
    text = re.sub(r"(?m)^predictors = .*$", "predictors = []", toml.read_text())
    toml.write_text(text)
    analysis.run_analyze(src / "study1_acc_jerk", out)
    for stale in ("logistic.csv", "logistic_fit.csv", "validation.csv"):
        assert not (out / "tables" / stale).exists(), stale
    assert not (out / "figures" / "region_map.svg").exists()
    assert (out / "tables" / "anova.csv").exists()
    assert (out / "figures" / "descriptives_comfort.svg").exists()
    assert (out / "tables" / "notes.txt").read_text() == "mine"
    assert (out / "tables" / "my_own.csv").exists() and (out / "figures" / "logo.svg").exists()
    import json

    outputs = json.loads((out / "results.json").read_text())["metadata"]["outputs"]
    assert "tables/anova.csv" in outputs and "tables/logistic.csv" not in outputs


def _snapshot(folder):
    return {
        q.relative_to(folder).as_posix(): q.read_bytes() for q in folder.rglob("*") if q.is_file()
    }


def test_write_failing_half_way_leaves_the_earlier_analysis_unchanged(tmp_path, monkeypatch):
    """A re-run whose writing fails after some files (disk full, a kill) left a folder that
    mixed two runs: new tables and results.json beside the old figures and page. Now the
    outputs are staged and moved in at the end, so the earlier analysis is kept byte for
    byte and no staging folder is left behind."""
    import shutil

    src = tmp_path / "studies"
    for name in ("study1_acc_jerk", "study1_validation"):
        shutil.copytree(STUDIES / name, src / name)
    out = tmp_path / "out"
    analysis.run_analyze(src / "study1_acc_jerk", out)
    before = _snapshot(out)
    # a different analysis (one subject fewer) so that every table would change
    resp = src / "study1_acc_jerk" / "responses.csv"
    lines = resp.read_text().splitlines(keepends=True)
    first = lines[1].split(",")[0]
    resp.write_text("".join(ln for ln in lines if ln.split(",")[0] != first))
    real = report.atomic_write_bytes
    calls = []

    def failing(path, data):
        calls.append(path)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(report, "atomic_write_bytes", failing)
    with pytest.raises(OSError, match="No space left"):
        analysis.run_analyze(src / "study1_acc_jerk", out)
    assert len(calls) == 5
    assert _snapshot(out) == before
    assert not list(out.glob(".stage-*"))
    monkeypatch.setattr(report, "atomic_write_bytes", real)
    analysis.run_analyze(src / "study1_acc_jerk", out)
    after = _snapshot(out)
    assert after["tables/descriptives.csv"] != before["tables/descriptives.csv"]
    assert sorted(after) == sorted(before)


def test_pipeline_summary_write_failing_keeps_the_earlier_summary(tmp_path, monkeypatch):
    """The pipeline's summary (summary/*.csv, summary.json, index.html) is staged too: a
    write failing after the tables kept the earlier summary.json and page beside new
    tables."""
    import shutil

    from psychodrive import pipeline

    studies = tmp_path / "studies"
    for name in ("study1_acc_jerk", "study1_validation"):
        shutil.copytree(STUDIES / name, studies / name)
    out = tmp_path / "reports"
    assert pipeline.run_pipeline(studies, out, progress=False, jobs=1, scoring=False).ok
    before = {
        q.relative_to(out).as_posix(): q.read_bytes()
        for q in [out / "summary.json", out / "index.html", *(out / "summary").glob("*.csv")]
    }
    assert len(before) > 3
    resp = studies / "study1_acc_jerk" / "responses.csv"  # one subject fewer: new tables
    lines = resp.read_text().splitlines(keepends=True)
    resp.write_text("".join(ln for ln in lines if not ln.startswith(lines[1].split(",")[0])))

    def failing(path, obj):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pipeline, "atomic_write_json", failing)
    res = pipeline.run_pipeline(studies, out, progress=False, jobs=1, scoring=False)
    assert not res.ok
    assert any("No space left" in f.message for f in res.failures)
    assert {k: (out / k).read_bytes() for k in before} == before
    assert not list(out.glob(".stage-*"))


def _other_device_dir(tmp_path):
    """A folder on another file system than ``tmp_path`` (``/dev/shm``), or skip."""
    import os
    import tempfile

    shm = "/dev/shm"
    if not os.path.isdir(shm) or os.stat(shm).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("no second file system (/dev/shm) to link onto")
    return Path(tempfile.mkdtemp(dir=shm))


def test_outputs_through_a_link_onto_another_disk_are_written(tmp_path):
    """Review finding: with staging, a tables/ (or index.html) that is a symbolic link onto
    another file system failed with 'Invalid cross-device link' after the figures had been
    moved in (a mix of two runs); the old code wrote through the link. Now the files are
    copied next to their destination first, and only then renamed into place."""
    import shutil

    other = _other_device_dir(tmp_path)
    try:
        out = tmp_path / "out"
        out.mkdir()
        (other / "tables").mkdir()
        (out / "tables").symlink_to(other / "tables")
        (other / "index.html").write_text("old page")
        (out / "index.html").symlink_to(other / "index.html")
        analysis.run_analyze(STUDIES / "study1_acc_jerk", out)
        assert (other / "tables" / "anova.csv").is_file()
        assert (out / "tables").is_symlink() and (out / "index.html").is_symlink()
        assert "<html" in (other / "index.html").read_text(encoding="utf-8")
        assert (out / "results.json").is_file()
        assert not list(out.glob(".stage-*")) and not list((other / "tables").glob(".*.tmp"))
    finally:
        shutil.rmtree(other, ignore_errors=True)


def test_a_failing_write_names_the_output_not_the_staging_folder(tmp_path, monkeypatch):
    """Review finding: a full disk was reported as OUT/.stage-<pid>-xxxx/figures/... ."""
    from psychodrive._io import atomic_write_bytes as real_write
    from psychodrive.errors import PsychodriveError

    def full(path, data):
        if str(path).endswith(".svg"):
            raise OSError(28, "No space left on device", str(path))
        return real_write(path, data)

    monkeypatch.setattr(report, "atomic_write_bytes", full)
    out = tmp_path / "out"
    with pytest.raises(PsychodriveError) as e:
        analysis.run_analyze(STUDIES / "study1_acc_jerk", out)
    msg = str(e.value)
    assert ".stage-" not in msg and str(out / "figures") in msg and "No space left" in msg
    assert not out.exists() or not any(out.rglob("*"))


def test_pipeline_summary_tables_of_an_earlier_run_are_removed(tmp_path):
    """Review finding: a re-run whose studies give no summary tables (only a profiles
    study) left the four summary/*.csv of the earlier run beside a summary.json listing
    none; a user's own file in summary/ stays."""
    import json
    import shutil

    from psychodrive import pipeline

    studies = tmp_path / "studies"
    for name in ("study1_acc_jerk", "study1_validation"):
        shutil.copytree(STUDIES / name, studies / name)
    out = tmp_path / "reports"
    assert pipeline.run_pipeline(studies, out, progress=False, jobs=1, scoring=False).ok
    assert sorted(q.name for q in (out / "summary").glob("*.csv")) == [
        "anova.csv",
        "edt.csv",
        "logistic.csv",
        "manova_wilks.csv",
    ]
    (out / "summary" / "notes.csv").write_text("mine\n")
    only = tmp_path / "only_profiles"
    shutil.copytree(STUDIES / "study1_validation", only / "study1_validation")
    pipeline.run_pipeline(only, out, progress=False, jobs=1, scoring=False)
    assert json.loads((out / "summary.json").read_text())["tables"] == []
    assert sorted(q.name for q in (out / "summary").glob("*.csv")) == ["notes.csv"]
