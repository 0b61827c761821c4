"""`psychodrive analyze` writes nothing when a step fails, and the pipeline fits once."""

from __future__ import annotations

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
