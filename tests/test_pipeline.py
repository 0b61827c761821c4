"""The pipeline: failure isolation, exit codes, determinism, consistency of its outputs."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from _paths import STUDIES
from psychodrive.cli import main
from psychodrive.errors import PsychodriveError
from psychodrive.models import load_model
from psychodrive.pipeline import run_pipeline


def _copy(names, dst):
    dst.mkdir(parents=True, exist_ok=True)
    for n in names:
        shutil.copytree(STUDIES / n, dst / n)
    return dst


#: Simulated drive-offs for the fake scoring of the tests (one or two APPs).
_ONE_DRIVEOFF = {"app_pct": [20.0], "em": [False], "max_acceleration_mps2": [2.6],
                 "mean_jerk_mps3": [4.0]}  # fmt: skip
_TWO_DRIVEOFFS = {"app_pct": [20.0, 50.0], "em": [False, True],
                  "max_acceleration_mps2": [2.6, 3.4], "mean_jerk_mps3": [4.0, 8.0]}  # fmt: skip
#: The model whose fake scoring fails (its predictors are engine-speed metrics).
_STUDY3_MODEL = "study3_engine_speed/models/objectivation.json"


def _fake_scoring(drive_offs: dict, fail_on: str | None = None, calls: list | None = None):
    """A stand-in for the simulator's scoring: scores ``drive_offs`` with the model, writes
    ``scores.csv``; raises for a model whose path ends with ``fail_on``; logs ``calls``."""
    from psychodrive._io import atomic_write_csv
    from psychodrive.scoring import score_table

    table = pd.DataFrame(drive_offs)

    def fake_score(model, out_dir, links=()):
        if calls is not None:
            calls.append((model, out_dir))
        if fail_on is not None and str(model).endswith(fail_on):
            raise PsychodriveError("needs engine-speed metrics")
        scores = score_table(table, model)
        atomic_write_csv(out_dir / "scores.csv", scores)
        return scores

    return fake_score


def _files(root):
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_failing_study_is_reported_and_others_still_run(tmp_path, capsys):
    studies = _copy(["study3_engine_speed", "study2_response_time"], tmp_path / "studies")
    # break study2: its responses file lacks the rating column
    path = studies / "study2_response_time" / "responses.csv"
    lines = path.read_text(encoding="utf-8").splitlines()
    lines[0] = lines[0].replace("rating", "score")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    # and add a folder whose study.toml is not TOML
    (studies / "zz_broken").mkdir()
    (studies / "zz_broken" / "study.toml").write_text("[study\nname = ", encoding="utf-8")

    out = tmp_path / "reports"
    res = run_pipeline(studies, out, progress=False, jobs=1, scoring=False)
    assert not res.ok
    failed = {(s.study, s.step) for s in res.failures}
    assert ("study2_response_time", "fit") in failed or (
        "study2_response_time",
        "analyze",
    ) in failed
    assert ("zz_broken", "analyze") in failed
    msgs = " ".join(s.message for s in res.failures)
    assert "responses.csv" in msgs and "study.toml" in msgs
    # the good study is complete
    assert (out / "study3_engine_speed" / "index.html").is_file()
    assert (out / "study3_engine_speed" / "tables" / "anova.csv").is_file()
    assert (out / "study3_engine_speed" / "models" / "objectivation.json").is_file()
    # summary names the failures, the page shows them
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert {f["study"] for f in summary["failures"]} == {"study2_response_time", "zz_broken"}
    ok = {s["name"]: s["ok"] for s in summary["studies"]}
    assert ok["study3_engine_speed"] and not ok["study2_response_time"]
    page = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="problems"' in page and "zz_broken" in page

    # the CLI exits non-zero at the end (and still writes everything)
    out2 = tmp_path / "reports_cli"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "pipeline",
                "--studies",
                str(studies),
                "--out",
                str(out2),
                "--quiet",
                "--jobs",
                "2",
                "--skip-scoring",
            ]
        )
    assert exc.value.code == 1
    assert (out2 / "study3_engine_speed" / "index.html").is_file()
    assert (out2 / "index.html").is_file()
    # each failure's reason is printed once, on stderr; stdout lists the studies
    cap = capsys.readouterr()
    assert cap.err.count("not valid TOML") == 1 and "not valid TOML" not in cap.out
    assert "zz_broken: analyze failed (reason on stderr)" in cap.out


def test_missing_studies_folder_is_a_user_error(tmp_path):
    with pytest.raises(PsychodriveError, match="does not exist"):
        run_pipeline(tmp_path / "nope", tmp_path / "out", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(PsychodriveError, match="no study folders"):
        run_pipeline(tmp_path / "empty", tmp_path / "out", progress=False)
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "pipeline",
                "--studies",
                str(tmp_path / "nope"),
                "--out",
                str(tmp_path / "o"),
                "--quiet",
            ]
        )
    assert exc.value.code == 2


def test_outputs_are_deterministic_and_consistent(tmp_path):
    studies = _copy(
        ["study1_acc_jerk", "study1_validation", "study3_engine_speed"], tmp_path / "studies"
    )
    a, b = tmp_path / "a", tmp_path / "b"
    res = run_pipeline(studies, a, progress=False, jobs=1, scoring=False)
    assert res.ok
    run_pipeline(studies, b, progress=False, jobs=2, scoring=False)
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, differ

    # the model the report shows is the model file the pipeline fitted
    model = load_model(a / "study1_acc_jerk" / "models" / "objectivation.json")
    coefs = pd.read_csv(a / "study1_acc_jerk" / "tables" / "logistic.csv")
    for cm in model.criteria:
        g = coefs[coefs["criterion"] == cm.criterion].set_index("term")["estimate"]
        assert g["intercept"] == pytest.approx(cm.intercept, rel=1e-8)
        for p, b_ in zip(model.predictor_names, cm.slopes, strict=True):
            assert g[p] == pytest.approx(b_, rel=1e-8)
    html = (a / "study1_acc_jerk" / "index.html").read_text(encoding="utf-8")
    assert 'href="models/objectivation.json"' in html

    # the cross-study EDT table is the union of the per-study tables
    edt_all = pd.read_csv(a / "summary" / "edt.csv")
    parts = []
    for name in ("study1_acc_jerk", "study3_engine_speed"):
        e = pd.read_csv(a / name / "tables" / "edt.csv")
        parts.append(e)
        got = (
            edt_all[edt_all["study"] == name].drop(columns=["study", "unit"]).reset_index(drop=True)
        )
        pd.testing.assert_frame_equal(got, e, check_dtype=False)
    assert len(edt_all) == sum(len(p) for p in parts)
    assert set(edt_all.loc[edt_all["factor"] == "mean_jerk", "unit"]) == {"m/s^3"}

    summary = json.loads((a / "summary.json").read_text(encoding="utf-8"))
    assert [s["name"] for s in summary["studies"]] == [
        "study1_acc_jerk",
        "study1_validation",
        "study3_engine_speed",
    ]
    n1 = json.loads((a / "study1_acc_jerk" / "results.json").read_text(encoding="utf-8"))[
        "metadata"
    ]["n"]
    assert summary["studies"][0]["n"] == n1


def test_a_fitted_model_the_simulator_cannot_score_is_named(tmp_path, monkeypatch):
    """README review: a study whose predictors are not simulator metrics (a factor renamed
    jerk_level) had only scoring/published and no word why; it is named with its
    predictors in summary.json, on the summary page and by the CLI."""
    import psychodrive.pipeline as pl

    fake_score = _fake_scoring(_ONE_DRIVEOFF)
    monkeypatch.setattr(pl, "_simulator_scoring", lambda: fake_score)
    monkeypatch.setattr(pl, "SIMULATED_PREDICTORS", frozenset({"max_acceleration"}))
    studies = _copy(["study1_acc_jerk", "study1_validation"], tmp_path / "studies")
    out = tmp_path / "reports"
    res = run_pipeline(studies, out, progress=False, jobs=1)
    why = res.scoring["not_scored"]["study1_acc_jerk"]
    assert "mean_jerk are not drive-off metrics of the simulator (max_acceleration)" in why
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["scoring"]["not_scored"] == {"study1_acc_jerk": why}
    assert set(summary["scoring"]["runs"]) == {"published"}
    page = " ".join((out / "index.html").read_text(encoding="utf-8").split())
    assert "<b>study1_acc_jerk</b> model: not scored: its model" in page
    # an analyze re-run of a study in the pipeline's folder keeps the link up to the summary
    # page (README review: it was dropped)
    from psychodrive.analysis import run_analyze

    link = 'href="../index.html"'
    assert link in (out / "study1_acc_jerk" / "index.html").read_text(encoding="utf-8")
    run_analyze(studies / "study1_acc_jerk", out / "study1_acc_jerk")
    assert link in (out / "study1_acc_jerk" / "index.html").read_text(encoding="utf-8")
    run_analyze(studies / "study1_acc_jerk", tmp_path / "alone")
    assert link not in (tmp_path / "alone" / "index.html").read_text(encoding="utf-8")


def test_scoring_step_uses_the_fitted_and_the_published_model(tmp_path, monkeypatch):
    """The pipeline hands the simulator scoring the model file it fitted, and the published model."""
    import psychodrive.pipeline as pl

    drive_offs = pd.DataFrame(_TWO_DRIVEOFFS)
    calls = []
    fake_score = _fake_scoring(_TWO_DRIVEOFFS, fail_on=_STUDY3_MODEL, calls=calls)
    monkeypatch.setattr(pl, "_simulator_scoring", lambda: fake_score)
    studies = _copy(
        ["study1_acc_jerk", "study1_validation", "study3_engine_speed"], tmp_path / "studies"
    )
    out = tmp_path / "reports"
    res = run_pipeline(studies, out, progress=False, jobs=1)
    used = {str(m) for m, _ in calls}
    fitted = out / "study1_acc_jerk" / "models" / "objectivation.json"
    assert used == {
        "published",
        str(fitted),
        str(out / "study3_engine_speed" / "models" / "objectivation.json"),
    }
    # the scores written for the fitted model are the fitted model's predictions
    got = pd.read_csv(out / "scoring" / "study1_acc_jerk" / "scores.csv")
    want = load_model(fitted).predict(
        drive_offs.rename(
            columns={"max_acceleration_mps2": "max_acceleration", "mean_jerk_mps3": "mean_jerk"}
        )
    )
    assert got["p_sportiness"].to_numpy() == pytest.approx(
        want["p_sportiness"].to_numpy(), rel=1e-9
    )
    # a failing scoring run is a reported failure, the rest is written
    assert [(s.study, s.step) for s in res.failures] == [("scoring:study3_engine_speed", "score")]
    page = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="scoring/published/scores.csv"' in page and "needs engine-speed metrics" in page
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["scoring"]["runs"]["published"] == {
        "ok": True,
        "dir": "scoring/published",
        "error": None,
    }


def test_model_file_lands_in_the_report_folder_of_the_study_name(tmp_path):
    # the folder name differs from [study] name: every output goes to <out>/<study name>/
    studies = tmp_path / "studies"
    studies.mkdir()
    shutil.copytree(STUDIES / "study3_engine_speed", studies / "renamed_folder")
    out = tmp_path / "reports"
    res = run_pipeline(studies, out, progress=False, jobs=1, scoring=False)
    assert res.ok, res.failures
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["study3_engine_speed", "summary"]
    model_file = out / "study3_engine_speed" / "models" / "objectivation.json"
    assert load_model(model_file).study == "study3_engine_speed"
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["studies"][0]["model"] == "study3_engine_speed/models/objectivation.json"
    assert "models/objectivation.json" in (out / "study3_engine_speed" / "index.html").read_text(
        encoding="utf-8"
    )


def test_two_studies_with_one_name_are_refused_before_anything_is_written(tmp_path, capsys):
    """A copied study whose [study] name was not changed: both analyses wrote into one
    output folder at once (review: files of the two studies mixed, exit 0)."""
    src = _copy(["study1_acc_jerk", "study1_validation"], tmp_path / "s")
    shutil.copytree(src / "study1_acc_jerk", src / "b_copy")
    with pytest.raises(SystemExit) as exc:
        main(["pipeline", "--studies", str(src), "--out", str(tmp_path / "o"), "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "study1_acc_jerk" in err and "b_copy" in err and "[study] name" in err
    assert not (tmp_path / "o").exists()
    # a study named like the pipeline's own folders would share them
    shutil.rmtree(src / "b_copy")
    toml = src / "study1_acc_jerk" / "study.toml"
    toml.write_text(toml.read_text().replace('name = "study1_acc_jerk"', 'name = "summary"'))
    with pytest.raises(SystemExit) as exc:
        main(["pipeline", "--studies", str(src), "--out", str(tmp_path / "o"), "--quiet"])
    assert exc.value.code == 2
    assert "is used by the pipeline's own outputs" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    # "published" is the published model's scoring label: with two workers a study of that
    # name and the published model wrote scoring/published/ at once (diff review)
    toml.write_text(toml.read_text().replace('name = "summary"', 'name = "published"'))
    with pytest.raises(SystemExit) as exc:
        main(["pipeline", "--studies", str(src), "--out", str(tmp_path / "o"), "--quiet"])
    assert exc.value.code == 2
    assert "'published'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_kill_of_the_pipeline_stops_its_workers(tmp_path):
    """A plain `kill PID` of `psychodrive pipeline` left its two worker processes asleep
    under init for good (bad-input audit); it now terminates them, cleans up and dies of
    the signal (shell status 143)."""
    import signal
    import subprocess
    import sys
    import time

    src = _copy(["study1_acc_jerk", "study1_validation", "study2_response_time"], tmp_path / "s")
    exe = Path(sys.executable).parent / "psychodrive"
    proc = subprocess.Popen(
        [str(exe), "pipeline", "--studies", str(src), "--out", str(tmp_path / "o"),
         "--skip-scoring", "--quiet", "--jobs", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip

    def children() -> list[int]:
        try:
            text = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text()
        except OSError:
            return []
        return [int(c) for c in text.split()]

    deadline = time.monotonic() + 60.0
    kids: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None and len(kids) < 2:
        kids = children()
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("the pipeline finished before its workers could be seen")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == -signal.SIGTERM  # died of the signal, after clean-up
    assert "terminated" in proc.stderr.read().decode()
    gone = time.monotonic() + 10.0
    alive = list(kids)
    while alive and time.monotonic() < gone:
        alive = [k for k in alive if Path(f"/proc/{k}").exists() and _not_zombie(k)]
        time.sleep(0.05)
    assert alive == [], "worker processes outlived the pipeline"
    assert not list((tmp_path / "o").rglob(".stage-*"))


def _not_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_a_failed_fit_still_writes_the_study_s_rm_report(tmp_path):
    """Study CLI review: when a study's fit failed (a criterion rated high by everyone) the
    pipeline wrote no reports/<study>/ at all, although `analyze` writes the RM report with
    a warning. The RM report is written; the study is still reported as failed."""
    studies = _copy(["study3_engine_speed"], tmp_path / "studies")
    path = studies / "study3_engine_speed" / "responses.csv"
    df = pd.read_csv(path, dtype={"subject": str}, keep_default_na=False)
    crit = df["criterion"].iloc[0]
    df.loc[df["criterion"] == crit, "rating"] = 5
    df.to_csv(path, index=False)
    out = tmp_path / "reports"
    res = run_pipeline(studies, out, jobs=1, scoring=False, progress=False)
    failed = {(s.study, s.step) for s in res.failures}
    assert ("study3_engine_speed", "fit") in failed
    assert ("study3_engine_speed", "analyze") not in failed
    rep = out / "study3_engine_speed"
    assert (rep / "index.html").is_file() and (rep / "tables" / "anova.csv").is_file()
    assert len(pd.read_csv(rep / "tables" / "anova.csv")) > 0
    assert not (rep / "models" / "objectivation.json").exists()


def test_summary_page_marks_wilks_p_at_each_study_s_alpha(tmp_path):
    """Pages review: the summary's Wilks table marked p at a hard-coded .05, so p = .015 of a
    study at alpha = .01 showed as significant there and not on the study's own page."""
    studies = _copy(["study1_acc_jerk", "study1_validation"], tmp_path / "studies")
    toml = studies / "study1_acc_jerk" / "study.toml"
    toml.write_text(toml.read_text().replace("alpha = 0.05", "alpha = 0.0001"))
    out = tmp_path / "reports"
    run_pipeline(studies, out, progress=False, jobs=1, scoring=False)
    w = pd.read_csv(out / "summary" / "manova_wilks.csv")
    html = (out / "index.html").read_text(encoding="utf-8")
    table = html[html.index('data-table="manova_wilks"') :]
    table = table[: table.index("</table>")]
    cells = re.findall(r'<td class="num( sig)?" data-col="p" data-v="([^"]+)"', table)
    marked = {float(v) for sig, v in cells if sig}
    p = w["p"].to_numpy(dtype=float)
    assert ((p >= 0.0001) & (p < 0.05)).any()  # a p the old .05 marked
    for x in p[np.isfinite(p)]:
        assert any(abs(x - m) <= 1e-9 * max(abs(x), 1e-300) for m in marked) == (x < 0.0001)
    # its df cells carry their values too, as every other number of the page (pages review)
    dfs = re.findall(r'data-col="df([12])" data-v="([^"]*)"', table)
    assert len(dfs) == 2 * len(w)
    got = [float(v) for k, v in dfs if k == "1"]
    assert got == pytest.approx(w["df1"].to_numpy(dtype=float))


def test_scoring_in_the_worker_pool_gives_what_the_serial_run_gives(tmp_path, monkeypatch):
    """With jobs = 2 the scoring runs in the pool beside the studies (after it, one core sat
    idle for a third of the run; speed review): the same step records in the same order,
    the same scoring runs (a failing one included) and the same files as jobs = 1."""
    import psychodrive.pipeline as pl

    fake_score = _fake_scoring(_TWO_DRIVEOFFS, fail_on=_STUDY3_MODEL)
    monkeypatch.setattr(pl, "_simulator_scoring", lambda: fake_score)
    studies = _copy(
        ["study1_acc_jerk", "study1_validation", "study3_engine_speed"], tmp_path / "studies"
    )
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        res = run_pipeline(studies, out, progress=False, jobs=jobs)
        runs[jobs] = (
            [(r.study, r.step, r.ok, r.message) for r in res.steps],
            {k: (v["ok"], v.get("error")) for k, v in res.scoring["runs"].items()},
            {
                p.relative_to(out).as_posix(): p.read_bytes()
                for p in sorted((out / "scoring").rglob("scores.csv"))
            },
        )
    assert runs[1] == runs[2]
    assert runs[2][1]["study3_engine_speed"] == (False, "needs engine-speed metrics")
    assert runs[2][1]["published"][0] and runs[2][1]["study1_acc_jerk"][0]


def _dies_in_its_worker(d, out, steps):
    """A study step whose worker process is killed (as by the OOM killer)."""
    import os
    import time as _t

    import psychodrive.pipeline as pl

    if d.name == "study3_engine_speed":
        _t.sleep(0.5)
        os._exit(137)
    return pl._ORIGINAL_RUN_STUDY(d, out, steps)


def test_a_killed_worker_fails_its_study_and_the_rest_is_still_scored(tmp_path, monkeypatch):
    """A worker killed mid-run broke the pool; submitting the next scoring task then raised
    BrokenProcessPool out of run_pipeline (no summary page), or the healthy studies'
    scoring failed with it (diff review). Now the dead study fails, the scoring the pool
    could not run runs in the main process, and the summary is written."""
    import psychodrive.pipeline as pl

    fake_score = _fake_scoring(_ONE_DRIVEOFF)
    monkeypatch.setattr(pl, "_simulator_scoring", lambda: fake_score)
    monkeypatch.setattr(pl, "_ORIGINAL_RUN_STUDY", pl._run_study, raising=False)
    monkeypatch.setattr(pl, "_run_study", _dies_in_its_worker)
    studies = _copy(
        ["study1_acc_jerk", "study1_validation", "study3_engine_speed"], tmp_path / "studies"
    )
    out = tmp_path / "reports"
    res = run_pipeline(studies, out, progress=False, jobs=2)
    failed = {r.study for r in res.failures}
    assert "study3_engine_speed" in failed
    runs = res.scoring["runs"]
    assert runs["published"]["ok"], runs["published"]
    assert (out / "scoring" / "published" / "scores.csv").exists()
    assert (out / "index.html").exists() and (out / "summary.json").exists()
