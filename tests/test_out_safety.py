"""An output path never overwrites the command's own input or a study's stored files.

Bad-input audit: ``fit --out study/responses.csv`` replaced the study's ratings with a model
file, ``validate --out`` did the same to the validation study, ``metrics --out`` and
``score --out`` replaced their input, and ``cycle trace.csv --out`` (the cycle file in the
output folder) overwrote the cycle with the simulated trace; all exited 0.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from _clirun import run_cli, run_sim
from _paths import STUDIES

_sim = run_sim  # driveoff-sim ARGV -> exit status


def _digest(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def study(tmp_path):
    dst = tmp_path / "s1"
    shutil.copytree(STUDIES / "study1_acc_jerk", dst)
    val = tmp_path / "study1_validation"
    shutil.copytree(STUDIES / "study1_validation", val)
    return dst, val


@pytest.mark.parametrize("name", ["responses.csv", "manifest.json", "study.toml", "README.md"])
def test_fit_and_validate_refuse_to_overwrite_a_study_file(study, capsys, name):
    s1, val = study
    before = _digest(s1), _digest(val)
    assert run_cli(["fit", str(s1), "--out", str(s1 / name)]) == 2
    assert f"would overwrite the {name} of the study" in capsys.readouterr().err
    assert run_cli(["validate", "published", str(val), "--out", str(val / name)]) == 2
    assert f"would overwrite the {name} of the study" in capsys.readouterr().err
    assert (_digest(s1), _digest(val)) == before


def test_score_and_metrics_refuse_to_overwrite_their_input(tmp_path, capsys):
    m = tmp_path / "d.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,7\n")
    before = m.read_bytes()
    assert run_cli(["score", str(m), "--out", str(m)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert m.read_bytes() == before
    out = tmp_path / "o"
    assert _sim(["driveoff", "--app", "30", "--em", "off", "--out", str(out)]) == 0
    trace = out / "traces" / "app30_without_em.csv"
    before = trace.read_bytes()
    capsys.readouterr()
    assert _sim(["metrics", str(trace), "--out", str(trace)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert trace.read_bytes() == before
    # a different output is written as before, and said so on stderr (it was silent)
    assert _sim(["metrics", str(trace), "--out", str(tmp_path / "m.json")]) == 0
    assert f"wrote {tmp_path / 'm.json'}" in capsys.readouterr().err


def test_metrics_csv_output_is_scored_and_other_suffixes_are_refused(tmp_path, capsys):
    """README review: `metrics --out m30.csv` wrote JSON into the .csv (exit 0) and
    `psychodrive score m30.csv` then failed on 'row 2: 2 fields': the README's route from
    measured metrics to scores did not exist. A .csv is one scorable row now, a .json the
    object as before, anything else is refused before any work."""
    import json

    import pandas as pd

    out = tmp_path / "o"
    assert _sim(["driveoff", "--app", "30", "--em", "off", "--out", str(out)]) == 0
    trace = out / "traces" / "app30_without_em.csv"
    assert _sim(["metrics", str(trace), "--out", str(tmp_path / "m.csv")]) == 0
    assert _sim(["metrics", str(trace), "--out", str(tmp_path / "m.json")]) == 0
    row = pd.read_csv(tmp_path / "m.csv")
    obj = json.loads((tmp_path / "m.json").read_text())
    assert len(row) == 1 and sorted(row.columns) == sorted(obj)
    obj = {k: float("nan") if v is None else v for k, v in obj.items()}  # JSON null = NaN
    assert row.iloc[0].to_dict() == pytest.approx(obj, nan_ok=True)
    capsys.readouterr()
    assert run_cli(["score", str(tmp_path / "m.csv"), "--out", str(tmp_path / "s.csv")]) == 0
    scored = pd.read_csv(tmp_path / "s.csv")
    assert 0.0 < scored.loc[0, "p_sportiness"] < 1.0
    assert scored.loc[0, "max_acceleration_mps2"] == pytest.approx(obj["max_acceleration_mps2"])
    # the JSON is named as such by score
    assert run_cli(["score", str(tmp_path / "m.json")]) == 2
    assert "looks like JSON" in capsys.readouterr().err
    assert _sim(["metrics", str(trace), "--out", str(tmp_path / "m.txt")]) == 2
    assert "expected a .json file" in capsys.readouterr().err
    assert not (tmp_path / "m.txt").exists()


def test_cycle_refuses_an_output_folder_holding_its_cycle_under_an_output_name(tmp_path, capsys):
    out = tmp_path / "cy"
    out.mkdir()
    cyc = out / "trace.csv"
    cyc.write_text("time_s,speed_kmh\n0,0\n1,5\n2,10\n3,10\n4,5\n5,0\n6,0\n")
    before = cyc.read_bytes()
    assert _sim(["cycle", str(cyc), "--no-compare", "--out", str(out)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert cyc.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["trace.csv"]


@pytest.mark.parametrize("bad", ["-1", "0", "nan"])
def test_metrics_refuses_a_non_positive_sync_tolerance(tmp_path, capsys, bad):
    t = tmp_path / "t.csv"
    t.write_text("time_s,acceleration_mps2\n0,0\n0.1,1\n0.2,2\n")
    assert _sim(["metrics", str(t), "--sync-tolerance-rpm", bad]) == 2
    assert "--sync-tolerance-rpm" in capsys.readouterr().err


def test_analyze_with_a_file_in_place_of_figures_changes_nothing(study, tmp_path, capsys):
    """analyze exited 2 with "figures: File exists" after results.json and tables/ had been
    replaced, leaving the old index.html and figures beside them."""
    s1, _ = study
    out = tmp_path / "rep"
    assert run_cli(["analyze", str(s1), "--out", str(out)]) == 0
    shutil.rmtree(out / "figures")
    (out / "figures").write_text("notes")
    before = _digest(out)
    assert run_cli(["analyze", str(s1), "--out", str(out)]) == 2
    assert "it is a file, expected a folder" in capsys.readouterr().err
    assert _digest(out) == before
    # a read-only figure is refused before results.json and tables/ are replaced
    (out / "figures").unlink()
    assert run_cli(["analyze", str(s1), "--out", str(out)]) == 0
    fig = sorted((out / "figures").iterdir())[0]
    fig.chmod(0o444)
    (out / "results.json").write_text("{}")
    before = _digest(out)
    assert run_cli(["analyze", str(s1), "--out", str(out)]) == 2
    assert f"cannot replace {fig}: the file is read-only" in capsys.readouterr().err
    assert _digest(out) == before
    # files analyze does not write are no reason to refuse: a read-only model file (the
    # pipeline's fit writes it) or a user's read-only note beside the figures (review)
    fig.chmod(0o644)
    (out / "models").mkdir(exist_ok=True)
    for q in (out / "models" / "objectivation.json", out / "figures" / "mine.txt"):
        q.write_text("{}")
        q.chmod(0o444)
    assert run_cli(["analyze", str(s1), "--out", str(out)]) == 0
    assert (out / "figures" / "mine.txt").read_text() == "{}"


def test_staged_outputs_check_every_target_folder_before_moving(tmp_path, monkeypatch):
    """A read-only traces/ failed after driveoffs.csv, energy.csv and the figures had been
    replaced. (As root the permission itself cannot be taken away: os.access is faked.)"""
    import os

    from psychodrive._io import StagedOutputs
    from psychodrive.errors import PsychodriveError

    out = tmp_path / "o"
    (out / "traces").mkdir(parents=True)
    (out / "a.csv").write_text("old")
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, m: False if str(p).endswith("traces") else real(p, m)
    )
    with pytest.raises(PsychodriveError, match="traces: permission denied"):
        with StagedOutputs(out, ("a.csv",)) as stage:
            (stage / "a.csv").write_text("new")
            (stage / "traces").mkdir()
            (stage / "traces" / "t.csv").write_text("new")
    assert (out / "a.csv").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "traces"]


def test_atomic_writes_go_through_a_symbolic_link(tmp_path):
    """Ingest replaced a responses.csv linked to a shared store by a plain file; the store
    kept the old data (bad-input audit)."""
    from psychodrive._io import atomic_write_text

    store = tmp_path / "store"
    store.mkdir()
    (store / "responses.csv").write_text("old")
    link = tmp_path / "responses.csv"
    link.symlink_to(store / "responses.csv")
    assert atomic_write_text(link, "new") == link
    assert link.is_symlink() and (store / "responses.csv").read_text() == "new"
    assert [p.name for p in store.iterdir()] == ["responses.csv"]  # no temporary file left


def test_a_failed_write_names_the_file_not_its_temporary(tmp_path, monkeypatch):
    """Errors read '.responses.csv.hbusyspo.tmp: Permission denied'."""
    import os

    from psychodrive._io import atomic_write_text

    def denied(src, dst):
        raise PermissionError(13, "Permission denied", str(src))

    monkeypatch.setattr(os, "replace", denied)
    target = tmp_path / "responses.csv"
    with pytest.raises(PermissionError) as exc:
        atomic_write_text(target, "x")
    assert exc.value.filename == str(target) and ".tmp" not in str(exc.value)
    assert list(tmp_path.iterdir()) == []


def test_a_command_does_not_write_over_another_command_s_outputs(study, tmp_path, capsys):
    """driveoff --out CYCLE_FOLDER rewrote the cycle's driveoffs.csv (another layout) beside
    its summary.json; score and analyze share index.html (bad-input audit)."""
    s1, _ = study
    cyc = tmp_path / "cyc"
    (cyc).mkdir()
    (cyc / "shifts.csv").write_text("time_s\n")
    (cyc / "driveoffs.csv").write_text("cycle's\n")
    assert _sim(["driveoff", "--app", "30", "--em", "off", "--out", str(cyc)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "holds the outputs of `driveoff-sim cycle` (shifts.csv)" in err
    assert "would replace its driveoffs.csv" in err
    assert (cyc / "driveoffs.csv").read_text() == "cycle's\n"

    do = tmp_path / "do"
    do.mkdir()
    (do / "energy.csv").write_text("x\n")
    (do / "driveoffs.csv").write_text("driveoff's\n")
    assert _sim(["cycle", "urban", "--no-compare", "--out", str(do)]) == 2
    assert "`driveoff-sim driveoff`" in capsys.readouterr().err
    assert (do / "driveoffs.csv").read_text() == "driveoff's\n"

    rep = tmp_path / "rep"
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    before = _digest(rep)
    assert _sim(["score", "--app", "30", "--em", "off", "--quiet", "--out", str(rep)]) == 2
    assert "`psychodrive analyze` (results.json)" in capsys.readouterr().err
    assert _digest(rep) == before
    sc = tmp_path / "sc"
    sc.mkdir()
    (sc / "scores.csv").write_text("x\n")
    (sc / "index.html").write_text("score's page\n")
    assert run_cli(["analyze", str(s1), "--out", str(sc)]) == 2
    assert "`driveoff-sim score` (scores.csv)" in capsys.readouterr().err
    # the same command into its own folder is a re-run, as before
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0


def test_plan_refuses_to_overwrite_its_effects_spec(study, tmp_path, capsys):
    """plan --effects OUT/effects.toml --out OUT rewrote the user's spec (its comments, or
    the spec itself with --levels; review finding)."""
    s1, _ = study
    out = tmp_path / "pln"
    argv = ["plan", str(s1), "--subjects", "10", "--sims", "5", "--out", str(out)]
    assert run_cli(argv) == 0
    spec = out / "effects.toml"
    spec.write_text("# my notes\n" + spec.read_text())
    before = spec.read_bytes()
    assert run_cli([*argv, "--effects", str(spec)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert spec.read_bytes() == before
    # the same spec from elsewhere is fine
    other = tmp_path / "mine.toml"
    other.write_bytes(before)
    assert run_cli([*argv, "--effects", str(other)]) == 0


def test_a_hard_link_to_the_input_counts_as_the_input(tmp_path, capsys):
    import os

    m = tmp_path / "d.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,7\n")
    link = tmp_path / "link.csv"
    os.link(m, link)
    assert run_cli(["score", str(m), "--out", str(link)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert m.read_text() == "max_acceleration_mps2,mean_jerk_mps3\n3,7\n"


def test_staged_outputs_write_through_a_symbolic_link(tmp_path):
    """A staged move replaced a symlinked output by a plain file, unlike atomic_write_bytes
    (review finding)."""
    from psychodrive._io import StagedOutputs

    store = tmp_path / "store"
    store.mkdir()
    (store / "a.csv").write_text("old")
    out = tmp_path / "o"
    out.mkdir()
    (out / "a.csv").symlink_to(store / "a.csv")
    with StagedOutputs(out, ("a.csv",)) as stage:
        (stage / "a.csv").write_text("new")
    assert (out / "a.csv").is_symlink() and (store / "a.csv").read_text() == "new"


def test_fit_refuses_to_overwrite_the_study_s_generator_spec(study, capsys):
    s1, _ = study
    before = (s1 / "synth.toml").read_bytes()
    assert run_cli(["fit", str(s1), "--out", str(s1 / "synth.toml")]) == 2
    assert "would overwrite the synth.toml of the study" in capsys.readouterr().err
    assert (s1 / "synth.toml").read_bytes() == before


def test_driveoff_never_prunes_its_own_vehicle_file(tmp_path):
    """A vehicle file named like a trace in --out/traces was deleted by the clean-up of the
    run that had just read it (re-check finding)."""
    from driveoff_sim.params import default_vehicle

    out = tmp_path / "o"
    (out / "traces").mkdir(parents=True)
    veh = out / "traces" / "app10_with_em.csv"
    veh.write_text("[vehicle]\nmass_kg = 1620.0\n")
    assert default_vehicle().vehicle.mass_kg == 1620.0
    assert (
        _sim(["driveoff", "--app", "20", "--em", "off", "--vehicle", str(veh), "--out", str(out)])
        == 0
    )
    assert veh.is_file()


def test_staging_in_a_folder_that_cannot_be_written_names_the_folder(tmp_path, monkeypatch):
    """'RO/.stage-ixlqcejn: Permission denied' named the staging folder (re-check finding)."""
    import tempfile

    from psychodrive._io import StagedOutputs
    from psychodrive.errors import PsychodriveError

    def denied(**kw):
        raise PermissionError(13, "Permission denied", str(kw.get("dir")) + "/.stage-x")

    monkeypatch.setattr(tempfile, "mkdtemp", denied)
    out = tmp_path / "ro"
    out.mkdir()
    with pytest.raises(
        PsychodriveError, match=rf"cannot write into {out}: Permission denied"
    ) as exc:
        with StagedOutputs(out, ("a.csv",)):
            pass
    assert ".stage" not in str(exc.value)


def test_read_only_outputs_are_not_replaced(study, tmp_path, capsys):
    """An output file its owner made read-only (chmod 444) was replaced silently; now the
    file-output commands refuse before any work, staged folders before the first move, and
    the atomic writer as open() would (write bits checked, so this holds for root)."""
    from psychodrive._io import StagedOutputs, atomic_write_text
    from psychodrive.errors import PsychodriveError

    s1, _ = study
    model = tmp_path / "model.json"
    model.write_text("{}")
    model.chmod(0o444)
    assert run_cli(["fit", str(s1), "--out", str(model)]) == 2
    assert "the file is read-only" in capsys.readouterr().err
    assert model.read_text() == "{}"

    out = tmp_path / "o"
    out.mkdir()
    (out / "a.csv").write_text("old a")
    (out / "b.csv").write_text("old b")
    (out / "b.csv").chmod(0o444)
    with pytest.raises(PsychodriveError, match=r"cannot replace .*b\.csv: the file is read-only"):
        with StagedOutputs(out, ("a.csv", "b.csv")) as stage:
            (stage / "a.csv").write_text("new a")
            (stage / "b.csv").write_text("new b")
    assert (out / "a.csv").read_text() == "old a"  # nothing moved before the refusal
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "b.csv"]

    with pytest.raises(PermissionError) as exc:
        atomic_write_text(out / "b.csv", "x")
    assert exc.value.filename == str(out / "b.csv")
    assert (out / "b.csv").read_text() == "old b"
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "b.csv"]


def test_plan_and_pipeline_refuse_read_only_outputs_before_writing(study, tmp_path, capsys):
    """plan replaced power.csv and its figures, then failed on a read-only plan.json; the
    pipeline rewrote summary.json and summary/ and then died with a PermissionError
    traceback on a read-only index.html, and its fit step on a read-only model file
    (review findings)."""
    s1, _ = study
    p = tmp_path / "p"
    args = ["plan", str(s1), "--subjects", "10:20:10", "--sims", "20", "--out", str(p)]
    assert run_cli(args) == 0
    (p / "plan.json").chmod(0o444)
    before = _digest(p)
    assert run_cli(args) == 2
    assert "plan.json: the file is read-only" in capsys.readouterr().err
    assert _digest(p) == before

    studies = tmp_path / "studies"
    studies.mkdir()
    shutil.copytree(STUDIES / "study3_engine_speed", studies / "study3_engine_speed")
    r = tmp_path / "r"
    pipe = ["pipeline", "--studies", str(studies), "--out", str(r), "--skip-scoring", "--quiet"]
    assert run_cli(pipe) == 0
    (r / "index.html").chmod(0o444)
    model = r / "study3_engine_speed" / "models" / "objectivation.json"
    model.chmod(0o444)
    top = {k: v for k, v in _digest(r).items() if "/" not in k or k.startswith("summary/")}
    capsys.readouterr()
    assert run_cli(pipe) == 1
    err = "".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert "Traceback" not in err and "PermissionError" not in err
    assert "".join(f"cannot replace {r / 'index.html'}: the file is read-only".split()) in err
    assert "".join(f"cannot replace {model}: the file is read-only".split()) in err
    assert {k: v for k, v in _digest(r).items() if k in top} == top


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["cycle", "urban", "--no-compare"], "trace.csv"),
        (["driveoff", "--app", "20", "--em", "off"], "energy.csv"),
        (["upshift"], "upshifts.csv"),
        (["score", "--app", "20", "--em", "off"], "scores.csv"),
    ],
)
def test_a_read_only_output_is_refused_before_the_simulation(
    tmp_path, capsys, args, name, monkeypatch
):
    """The staged commands found a read-only output only when moving files in, after the
    whole simulation (review finding): a file they always write is checked first."""
    import driveoff_sim.cycle_sim as cs
    import driveoff_sim.experiments as ex
    import driveoff_sim.shifting as sh

    out = tmp_path / "o"
    out.mkdir()
    (out / name).write_text("mine")
    (out / name).chmod(0o444)

    def no_simulation(*a, **k):  # pragma: no cover - reached only by the old code
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(cs, "simulate", no_simulation)
    monkeypatch.setattr(ex, "simulate_driveoff", no_simulation)
    monkeypatch.setattr(sh, "upshift_study", no_simulation)
    assert _sim([*args, "--out", str(out)]) == 2
    assert "the file is read-only" in " ".join(capsys.readouterr().err.split())
    assert (out / name).read_text() == "mine"


def test_a_file_output_does_not_replace_another_command_s_output(tmp_path, capsys):
    """metrics --out DRIVEOFF_FOLDER/driveoffs.csv replaced driveoff's table with JSON
    (bad-input audit); a new file name in that folder is fine."""
    base = tmp_path / "d"
    assert _sim(["driveoff", "--app", "30", "--em", "off", "--out", str(base)]) == 0
    before = _digest(base)
    trace = base / "traces" / "app30_without_em.csv"
    assert _sim(["metrics", str(trace), "--out", str(base / "driveoffs.csv")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "is an output of `driveoff-sim driveoff` (beside its energy.csv)" in err
    assert _digest(base) == before
    assert _sim(["metrics", str(trace), "--out", str(base / "metrics.json")]) == 0
    # the other command's signature file beside its shared outputs is refused too ...
    assert _sim(["metrics", str(trace), "--out", str(base / "energy.csv")]) == 2
    assert _digest(base) == {**before, **{"metrics.json": _digest(base)["metrics.json"]}}
    # ... but a lone file of that name is a re-run's own output (psychodrive score --out
    # scores.csv twice was refused the second time: review finding)
    scores = tmp_path / "scores.csv"
    for _ in range(2):
        assert run_cli(["score", str(base / "driveoffs.csv"), "--out", str(scores)]) == 0


def test_a_killed_run_s_staging_folder_is_removed_by_the_next_run(tmp_path):
    """kill -9 of driveoff-sim cycle left OUT/.stage-*/ with half its outputs for good."""
    import os
    import subprocess
    import sys
    import time

    from psychodrive._io import StagedOutputs

    out = tmp_path / "o"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = out / f".stage-{dead.pid}-abc"
    (stale / "traces").mkdir(parents=True)
    (stale / "traces" / "half.csv").write_text("x\n")
    young = out / f".stage-{dead.pid}-young"  # perhaps another PID namespace's live run
    young.mkdir()
    old = time.time() - 3600.0
    os.utime(stale, (old, old))
    big = out / ".stage-4294967296-x"  # not a PID (os.kill raised OverflowError)
    big.mkdir()
    os.utime(big, (old, old))
    alive = out / ".stage-1-live"  # pid 1 (init) always exists
    alive.mkdir()
    mine = out / "my.stage-notes"
    mine.write_text("user file\n")
    # the earlier format without a PID: removed only when older than a day
    legacy = out / ".stage-ixlqcejn"
    (legacy / "figures").mkdir(parents=True)
    week = time.time() - 7 * 86400.0
    os.utime(legacy, (week, week))
    legacy_young = out / ".stage-k2h_9zqa"
    legacy_young.mkdir()
    os.utime(legacy_young, (old, old))
    other = out / ".stage-notes-of-mine"  # not the earlier format either
    other.mkdir()
    os.utime(other, (week, week))
    with StagedOutputs(out, ("a.txt",)) as stage:
        (stage / "a.txt").write_text("a\n")
    assert not stale.exists() and not legacy.exists()
    assert alive.exists() and mine.exists() and young.exists() and big.exists()
    assert (out / "a.txt").read_text() == "a\n"
    names = sorted(p.name for p in out.iterdir())
    kept = [alive.name, mine.name, young.name, big.name, legacy_young.name, other.name]
    assert names == sorted(["a.txt", *kept])


def test_a_one_file_score_beside_a_report_is_no_score_folder(study, tmp_path, capsys):
    """psychodrive score --out R/scores.csv into an analyze folder R: the second run was
    refused (its scores.csv and analyze's index.html looked like a driveoff-sim score
    folder), and so was the re-run of analyze into R (re-check finding)."""
    s1, _ = study
    rep = tmp_path / "R"
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    m = tmp_path / "m.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n2.5,3.0\n1.5,2.0\n")
    for _ in range(2):
        assert run_cli(["score", str(m), "--out", str(rep / "scores.csv")]) == 0
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    assert (rep / "scores.csv").is_file()
    # but analyze's own files are still protected, and a real score folder too
    assert run_cli(["score", str(m), "--out", str(rep / "results.json")]) == 2
    assert "is an output of `psychodrive analyze`" in capsys.readouterr().err
    sc = tmp_path / "sc"
    assert _sim(["score", "--app", "30", "--em", "off", "--quiet", "--out", str(sc)]) == 0
    assert run_cli(["score", str(m), "--out", str(sc / "scores.csv")]) == 2
    assert "is an output of `driveoff-sim score`" in capsys.readouterr().err


def test_metrics_does_not_replace_a_cycle_s_trace(tmp_path, capsys):
    """metrics --out CYCLE/trace.csv replaced the cycle's trace with JSON (rc 0)."""
    cyc = tmp_path / "c"
    assert _sim(["cycle", "urban", "--no-compare", "--out", str(cyc)]) == 0
    before = _digest(cyc)
    t = tmp_path / "t.csv"
    t.write_text("time_s,acceleration_mps2\n0,0\n0.1,1\n0.2,2\n0.3,1.5\n0.4,1\n")
    assert _sim(["metrics", str(t), "--out", str(cyc / "trace.csv")]) == 2
    assert "is an output of `driveoff-sim cycle`" in capsys.readouterr().err
    assert _digest(cyc) == before


def test_a_stray_results_json_does_not_unprotect_a_score_folder(tmp_path, capsys):
    """metrics --out S/results.json (allowed: a new name) made analyze a candidate whose
    outputs (index.html, figures/) hid the score folder's: score --out S/scores.csv and
    analyze --out S then replaced its files (review finding)."""
    s = tmp_path / "S"
    assert _sim(["score", "--app", "30", "--em", "off", "--quiet", "--out", str(s)]) == 0
    t = tmp_path / "t.csv"
    t.write_text("time_s,acceleration_mps2\n0,0\n0.1,1\n0.2,2\n0.3,1.5\n0.4,1\n")
    assert _sim(["metrics", str(t), "--out", str(s / "results.json")]) == 0
    before = _digest(s)
    m = tmp_path / "m.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n2.5,3.0\n")
    assert run_cli(["score", str(m), "--out", str(s / "scores.csv")]) == 2
    assert run_cli(["analyze", str(STUDIES / "study1_acc_jerk"), "--out", str(s)]) == 2
    assert _digest(s) == before


def test_files_in_an_output_folder_s_subfolders_are_protected(study, tmp_path, capsys):
    """validate --out R/tables/validation.csv replaced analyze's table; metrics --out
    S/figures/x.svg a score page's figure (review finding). fit's default place beside a
    report (models/objectivation.json) stays writable."""
    s1, val = study
    rep = tmp_path / "R"
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    before = _digest(rep)
    target = rep / "tables" / "validation.csv"
    assert target.is_file()
    assert run_cli(["validate", "published", str(val), "--out", str(target)]) == 2
    assert "is an output of `psychodrive analyze`" in capsys.readouterr().err
    assert _digest(rep) == before
    for _ in range(2):
        assert run_cli(["fit", str(s1), "--out", str(rep / "models" / "objectivation.json")]) == 0


def test_a_driveoff_folder_with_low_app_figures_reruns(tmp_path):
    """fig_5_2_driveoffs.* (APP <= 20) was not claimed by driveoff: with a stray shifts.csv
    the folder looked like a cycle's and driveoff's own re-run was refused (review finding)."""
    d = tmp_path / "D"
    assert _sim(["driveoff", "--app", "20", "--em", "off", "--out", str(d)]) == 0
    assert (d / "fig_5_2_driveoffs.png").is_file()
    t = d / "traces" / "app20_without_em.csv"
    assert _sim(["metrics", str(t), "--out", str(d / "fig_5_2_driveoffs.svg")]) == 2
    assert _sim(["metrics", str(t), "--out", str(d / "shifts.csv")]) == 0
    assert _sim(["driveoff", "--app", "20", "--em", "off", "--out", str(d)]) == 0


def test_staged_outputs_write_through_links_onto_another_disk(tmp_path):
    """StagedOutputs (every staged command): an output file or sub-folder that is a link onto
    another file system failed with 'Invalid cross-device link' part-way through the move;
    now each file is first copied beside its destination, then renamed into place."""
    import os
    import shutil
    import tempfile

    from psychodrive._io import StagedOutputs

    shm = "/dev/shm"
    if not os.path.isdir(shm) or os.stat(shm).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("no second file system (/dev/shm) to link onto")
    other = tempfile.mkdtemp(dir=shm)
    try:
        out = tmp_path / "o"
        (out).mkdir()
        os.mkdir(os.path.join(other, "traces"))
        (out / "traces").symlink_to(os.path.join(other, "traces"))
        with open(os.path.join(other, "summary.json"), "w") as fh:
            fh.write("old")
        (out / "summary.json").symlink_to(os.path.join(other, "summary.json"))
        with StagedOutputs(out, ("summary.json", "a.csv"), last=("summary.json",)) as stage:
            (stage / "traces").mkdir()
            (stage / "traces" / "t.csv").write_text("t\n")
            (stage / "a.csv").write_text("a\n")
            (stage / "summary.json").write_text("new")
        with open(os.path.join(other, "summary.json")) as fh:
            assert fh.read() == "new"
        with open(os.path.join(other, "traces", "t.csv")) as fh:
            assert fh.read() == "t\n"
        assert (out / "a.csv").read_text() == "a\n" and (out / "summary.json").is_symlink()
        assert not [n for n in os.listdir(other) if n.endswith(".tmp")]
        assert not list(out.glob(".stage-*"))
    finally:
        shutil.rmtree(other, ignore_errors=True)


def test_an_interrupted_move_leaves_no_temporary_files(tmp_path, monkeypatch):
    """Review: Ctrl-C during the first phase of the move (a copy onto another disk) left
    .<name>.*.tmp files for good; a failing rename in the second phase raised a raw
    PermissionError naming the temporary file."""
    import os

    from psychodrive import _io
    from psychodrive._io import StagedOutputs
    from psychodrive.errors import PsychodriveError

    out = tmp_path / "o"
    out.mkdir()
    (out / "b.txt").write_text("old b\n")
    real_replace = os.replace
    calls = {"n": 0}

    def interrupted(src, dst):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(_io.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        with StagedOutputs(out, ("a.txt", "b.txt")) as stage:
            (stage / "a.txt").write_text("a\n")
            (stage / "b.txt").write_text("b\n")
    monkeypatch.setattr(_io.os, "replace", real_replace)
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]
    assert (out / "b.txt").read_text() == "old b\n"

    def failing_second_phase(src, dst):
        if str(dst).endswith("b.txt"):
            raise PermissionError(1, "Operation not permitted", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(_io.os, "replace", failing_second_phase)
    with pytest.raises(PsychodriveError, match=r"cannot write .*b\.txt: Operation not permitted"):
        with StagedOutputs(out, ("a.txt", "b.txt")) as stage:
            (stage / "a.txt").write_text("a\n")
            (stage / "b.txt").write_text("b\n")
    monkeypatch.setattr(_io.os, "replace", real_replace)
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp") or ".stage-" in p.name]


def test_a_failed_first_move_phase_removes_the_sub_folders_it_created(tmp_path, monkeypatch):
    """The first phase made traces/ (and traces/deep/) for its temporary siblings; a failure
    there removed the temporary files but left the empty folders in the output folder."""
    import os

    from psychodrive import _io
    from psychodrive._io import StagedOutputs
    from psychodrive.errors import PsychodriveError

    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("user\n")
    (out / "old").mkdir()  # an existing sub-folder stays
    real_replace = os.replace

    def full_disk(src, dst):
        if str(dst).endswith(".tmp") and "z.txt" in str(dst):
            raise OSError(28, "No space left on device", str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(_io.os, "replace", full_disk)
    owned = ("traces/deep/a.csv", "old/b.csv", "z.txt")
    with pytest.raises(PsychodriveError, match=r"z\.txt: No space left on device"):
        with StagedOutputs(out, owned) as stage:
            (stage / "traces" / "deep").mkdir(parents=True)
            (stage / "traces" / "deep" / "a.csv").write_text("a\n")
            (stage / "old").mkdir()
            (stage / "old" / "b.csv").write_text("b\n")
            (stage / "z.txt").write_text("z\n")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "old"]
    assert list((out / "old").iterdir()) == []


def test_reports_are_not_written_into_study_folders(study, tmp_path, capsys):
    """Study CLI review: `analyze --out <study folder>` and `pipeline --studies D --out D`
    were accepted and mixed reports into the data (stored files unchanged)."""
    s1, _ = study
    before = _digest(s1)
    assert run_cli(["analyze", str(s1), "--out", str(s1 / "rep")]) == 2
    assert "lies in the study folder" in " ".join(capsys.readouterr().err.split())
    assert _digest(s1) == before
    root = tmp_path / "studies"
    root.mkdir()
    shutil.copytree(s1, root / "s1")
    assert run_cli(["pipeline", "--studies", str(root), "--out", str(root), "--quiet"]) == 2
    assert "is (or lies in) the studies folder" in " ".join(capsys.readouterr().err.split())
    assert sorted(p.name for p in root.iterdir()) == ["s1"]
    # review: analyze --out STUDIES and plan --out STUDY ran
    assert run_cli(["analyze", str(root / "s1"), "--out", str(root)]) == 2
    assert "holds the study folder" in " ".join(capsys.readouterr().err.split())
    assert run_cli(["plan", str(s1), "--sims", "2", "--out", str(s1)]) == 2
    assert "lies in the study folder" in " ".join(capsys.readouterr().err.split())
    assert sorted(p.name for p in root.iterdir()) == ["s1"] and _digest(s1) == before
    # review: pipeline --out into another studies folder or one of its study folders ran
    other = tmp_path / "other"
    other.mkdir()
    shutil.copytree(s1, other / "s2")
    snap = _digest(other)
    for target in (other, other / "s2"):
        argv = ["pipeline", "--studies", str(root), "--out", str(target), "--quiet"]
        assert run_cli([*argv, "--skip-scoring"]) == 2
        assert "study folder" in " ".join(capsys.readouterr().err.split())
    assert _digest(other) == snap


def test_a_model_file_is_replaced_only_by_a_fit(study, tmp_path, capsys):
    """Review: score --out and validate --out silently turned a fitted model file into a
    CSV; fit --out replaced any file (a questionnaire export). A fit replaces only a model."""
    s1, val = study
    model = tmp_path / "m.json"
    assert run_cli(["fit", str(s1), "--out", str(model)]) == 0
    before = model.read_bytes()
    m = tmp_path / "d.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,7\n")
    capsys.readouterr()
    assert run_cli(["score", str(m), "--out", str(model)]) == 2
    assert "is an objectivation model file" in capsys.readouterr().err
    assert run_cli(["validate", "published", str(val), "--out", str(model)]) == 2
    assert "is an objectivation model file" in capsys.readouterr().err
    trace = tmp_path / "t.csv"
    trace.write_text("time_s,acceleration_mps2\n0,0\n0.1,1\n0.2,2\n0.3,1\n0.4,0\n")
    assert _sim(["metrics", str(trace), "--out", str(model)]) == 2
    assert model.read_bytes() == before
    # a re-fit replaces its model; a fit of another study or of a file that is no model
    # is refused (review: fit s2 --out reports/s1/models/objectivation.json ran)
    assert run_cli(["fit", str(s1), "--out", str(model)]) == 0
    other = tmp_path / "s2"
    shutil.copytree(s1, other)
    toml = other / "study.toml"
    toml.write_text(toml.read_text().replace('name = "study1_acc_jerk"', 'name = "s2"', 1))
    capsys.readouterr()
    assert run_cli(["fit", str(other), "--out", str(model)]) == 2
    assert "is the model of study 'study1_acc_jerk'" in capsys.readouterr().err
    assert model.read_bytes() != b"" and run_cli(["fit", str(s1), "--out", str(model)]) == 0
    export = tmp_path / "export1.csv"
    export.write_text("subject,profile\nS1,1\n")
    capsys.readouterr()
    assert run_cli(["fit", str(s1), "--out", str(export)]) == 2
    assert "is not a model file" in capsys.readouterr().err
    assert export.read_text() == "subject,profile\nS1,1\n"


def test_out_of_memory_is_an_error_message_not_a_traceback(study, tmp_path, capsys, monkeypatch):
    """Review: plan --subjects 10000 --sims 100000 under a memory limit ended in numpy's
    _ArrayMemoryError traceback; the planner's outputs are staged, so none is written."""
    import psychodrive.planner as planner

    def boom(*a, **k):
        raise MemoryError("Unable to allocate 515. MiB")

    monkeypatch.setattr(planner, "plan_study", boom)
    s1, _ = study
    out = tmp_path / "p"
    assert run_cli(["plan", str(s1), "--sims", "2", "--out", str(out)]) == 1
    err = " ".join(capsys.readouterr().err.split())
    assert "error: out of memory (Unable to allocate 515. MiB): ask for less" in err
    assert "Traceback" not in err and not out.exists()


def test_analyze_refuses_a_folder_holding_another_study_s_report(study, tmp_path, capsys):
    """Review: analyze of study B into A's report folder replaced A's report and left A's
    models/, plan/ and scores beside it (results.json saying B)."""
    s1, val = study
    rep = tmp_path / "R"
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    before = _digest(rep)
    assert run_cli(["analyze", str(val), "--out", str(rep)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "holds the report of study 'study1_acc_jerk'" in err and "would mix" in err
    assert _digest(rep) == before
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0  # its own report re-runs


def test_a_copied_study_toml_that_keeps_the_name_does_not_replace_the_report(
    study, tmp_path, capsys
):
    """README review: a copy of study1's study.toml that kept [study] name wrote into
    study1's report folder without a word (results.json then said n = 4). A report of the
    same name from another, still existing study folder is refused; a moved study folder
    (the recorded one gone) may re-run."""
    import shutil

    s1, _ = study
    rep = tmp_path / "R"
    assert run_cli(["analyze", str(s1), "--out", str(rep)]) == 0
    before = _digest(rep)
    copy = tmp_path / "my"
    shutil.copytree(s1, copy)
    capsys.readouterr()
    assert run_cli(["analyze", str(copy), "--out", str(rep)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"holds the report of the study 'study1_acc_jerk' in {s1.resolve()}" in err
    assert "[study] name" in err and _digest(rep) == before
    moved = tmp_path / "moved"
    shutil.move(str(s1), moved)
    # another study now in the old folder does not hold the report's study
    shutil.copytree(STUDIES / "study2_response_time", s1)
    assert run_cli(["analyze", str(moved), "--out", str(rep)]) == 0
    shutil.rmtree(s1)
    assert run_cli(["analyze", str(moved), "--out", str(rep)]) == 0


@pytest.mark.parametrize("cmd", ["validate", "score", "metrics"])
def test_a_one_file_output_replaces_only_an_earlier_output_of_its_command(tmp_path, capsys, cmd):
    """README review: `validate --out` and `score --out` replaced any unprotected file (a
    copy of a questionnaire export, the repository's README.md). An existing non-empty
    file is replaced only if it has the command's columns (an earlier output); an empty
    file or a new name is written."""
    import pandas as pd

    metrics = tmp_path / "m.csv"
    pd.DataFrame({"max_acceleration_mps2": [2.5], "mean_jerk_mps3": [6.0]}).to_csv(
        metrics, index=False
    )
    trace = tmp_path / "t.csv"
    t = [i * 0.01 for i in range(200)]
    pd.DataFrame({"time_s": t, "acceleration_mps2": [min(x, 1.0) * 2 for x in t]}).to_csv(
        trace, index=False
    )

    def run(out):
        if cmd == "validate":
            return run_cli(
                ["validate", "published", str(STUDIES / "study1_validation"), "--out", str(out)]
            )
        if cmd == "score":
            return run_cli(["score", str(metrics), "--out", str(out)])
        return run_sim(["metrics", str(trace), "--out", str(out)])

    notes = tmp_path / "notes.csv"
    notes.write_text("subject,profile,sportiness\nS1,1,4\n")
    before = notes.read_bytes()
    assert run(notes) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "exists and is not an output of" in err and "choose another file name" in err
    assert notes.read_bytes() == before
    own = tmp_path / "own.csv"
    assert run(own) == 0
    assert run(own) == 0  # its own earlier output is replaced
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert run(empty) == 0 and empty.stat().st_size > 0
    if cmd == "metrics":
        # a measured metrics table and a score output have the two metric columns too
        # (diff review: both were replaced by one metrics row)
        measured = tmp_path / "measured.csv"
        measured.write_text("driver,max_acceleration_mps2,mean_jerk_mps3\nA,2.5,6\nB,2.6,7\n")
        assert run(measured) == 2
        scored = tmp_path / "scored.csv"
        assert run_cli(["score", str(own), "--out", str(scored)]) == 0
        kept = scored.read_bytes()
        assert run(scored) == 2 and scored.read_bytes() == kept
        from driveoff_sim.metrics import METRIC_NAMES

        wide = tmp_path / "wide.csv"  # every metric plus subject and trial (quick review)
        wide.write_text(
            ",".join(["subject", "trial", *METRIC_NAMES])
            + "\n"
            + ",".join(["S1", "1"] + ["1"] * len(METRIC_NAMES))
            + "\n"
        )
        assert run(wide) == 2
        js = tmp_path / "own.json"
        assert run(js) == 0 and run(js) == 0  # its own JSON object


def test_out_of_memory_while_the_message_prints_is_still_a_message(
    study, tmp_path, monkeypatch, capfd
):
    """README review: memory ran out while modules loaded; the handler's rich print failed
    in turn and gave a nested traceback. The message then goes out as plain bytes."""
    import psychodrive._cli as cli_mod
    import psychodrive.planner as planner

    def boom(*a, **k):
        raise MemoryError("while importing")

    monkeypatch.setattr(planner, "plan_study", boom)
    monkeypatch.setattr(cli_mod._err_console, "print", boom)
    s1, _ = study
    out = tmp_path / "p"
    assert run_cli(["plan", str(s1), "--sims", "2", "--out", str(out)]) == 1
    err = capfd.readouterr().err
    assert "error: out of memory (while importing): ask for less" in err
    assert "Traceback" not in err and not out.exists()


def test_a_pipe_or_device_is_never_replaced_by_an_output(tmp_path, capsys):
    """A FIFO (and a device node: `--out /dev/null` run as root) has size 0 and had been
    replaced by the output as an "empty file" (fuzz review)."""
    import os
    import stat

    from psychodrive._io import atomic_write_text

    m = tmp_path / "d.csv"
    m.write_text("max_acceleration_mps2,mean_jerk_mps3\n3,7\n")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert run_cli(["score", str(m), "--out", str(fifo)]) == 2
    assert "is not a regular file (a device, pipe or socket)" in capsys.readouterr().err
    assert run_cli(["fit", str(STUDIES / "study1_acc_jerk"), "--out", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err
    with pytest.raises(OSError, match="not a regular file"):
        atomic_write_text(fifo, "x")
    # through a symbolic link too
    link = tmp_path / "link"
    link.symlink_to(fifo)
    with pytest.raises(OSError, match="not a regular file"):
        atomic_write_text(link, "x")
    assert stat.S_ISFIFO(fifo.lstat().st_mode)


def test_a_folder_command_never_replaces_a_pipe_among_its_outputs(tmp_path, capsys):
    """The staged outputs of a folder command replaced a FIFO (or a device behind a link)
    at one of their names (diff review)."""
    import os
    import stat

    out = tmp_path / "o"
    out.mkdir()
    os.mkfifo(out / "energy.csv")
    assert _sim(["driveoff", "--app", "30", "--em", "off", "--out", str(out)]) == 2
    assert "not a regular file" in capsys.readouterr().err
    assert stat.S_ISFIFO((out / "energy.csv").lstat().st_mode)
    assert not (out / "driveoffs.csv").exists()  # nothing moved in


@pytest.mark.parametrize(
    ("args", "inside"),
    [
        (["driveoff", "--app", "20"], "traces/app20_with_em.csv"),
        (["score", "--quiet", "--app", "20"], "figures/driveoffs_on_regions.png"),
    ],
)
def test_an_input_inside_a_folder_the_command_fills_is_refused(tmp_path, capsys, args, inside):
    """A vehicle file saved under a name the command writes in traces/ or figures/ was
    replaced by the output (driveoff exit 0; score exit 2 after writing; options review)."""
    out = tmp_path / "o"
    veh = out / inside
    veh.parent.mkdir(parents=True)
    veh.write_text("[vehicle]\nmass_kg = 1700.0\n")
    assert _sim([*args, "--vehicle", str(veh), "--out", str(out)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert veh.read_text() == "[vehicle]\nmass_kg = 1700.0\n"
    assert sorted(p.name for p in out.rglob("*")) == sorted(Path(inside).parts)
