"""``psychodrive analyze``: study in, tables + results.json out (end to end against R)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from _clirun import run_cli
from _paths import REPO
from psychodrive.analysis import (
    TABLE_COLUMNS,
    TABLE_NAMES,
    AnalysisResult,
    analyze_study,
    run_analyze,
    write_analysis,
)
from psychodrive.stats import (
    ANOVA_COLUMNS,
)
from psychodrive.study import load_study

REF = REPO / "tests" / "reference"
CRITERIA = ["sportiness", "jerkiness", "comfort"]
LEV_A = [2.5, 3.0, 3.5]
LEV_B = [5.0, 7.0, 9.0]


def write_study(root, name="tiny_study", design="factorial", tidy=None, predictors=()):
    """A study folder built from a reference dataset (A x B -> profiles 1..9, A-major)."""
    d = root / name
    d.mkdir(parents=True)
    prof = []
    pid = 0
    for a in LEV_A:
        for b in LEV_B:
            pid += 1
            prof.append(f"[[profiles]]\nid = {pid}\nmax_acceleration = {a}\nmean_jerk = {b}\n")
    crits = "".join(f'[[criteria]]\nname = "{c}"\nlow = "low"\nhigh = "high"\n\n' for c in CRITERIA)
    (d / "study.toml").write_text(
        f"""[study]
name = "{name}"
title = "Tiny test study"
description = "test"
synthetic = true
alpha = 0.05
design = "{design}"

[scale]
min = 1
max = 5
high = [4, 5]

[[factors]]
name = "max_acceleration"
unit = "m/s^2"
levels = {LEV_A}

[[factors]]
name = "mean_jerk"
unit = "m/s^3"
levels = {LEV_B}

{crits}{"".join(prof)}"""
        + (f"\n[objectivation]\npredictors = {list(predictors)}\n" if predictors else "")
    )
    if tidy is not None:
        pmap = {(a, b): i * 3 + j + 1 for i, a in enumerate(LEV_A) for j, b in enumerate(LEV_B)}
        resp = pd.DataFrame(
            {
                "subject": tidy["subject"],
                "profile": [pmap[(a, b)] for a, b in zip(tidy["A"], tidy["B"], strict=True)],
                "criterion": tidy["criterion"],
                "rating": tidy["rating"].map(lambda v: "" if pd.isna(v) else str(int(v))),
            }
        )
        resp.to_csv(d / "responses.csv", index=False)
    return d


def reference(name: str) -> pd.DataFrame:
    return pd.read_csv(REF / f"{name}.csv", dtype={"subject": str})


def test_analyze_writes_tables_matching_r(tmp_path, capsys):
    study = write_study(tmp_path, tidy=reference("synth_missing"))
    out = tmp_path / "out"
    assert run_cli(["analyze", str(study), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "n = 20 subjects, excluded s3, s11, s20" in printed
    for name in TABLE_NAMES:
        tab = pd.read_csv(out / "tables" / f"{name}.csv")
        assert list(tab.columns) == TABLE_COLUMNS[name], name
    # end to end against R/car on the same ratings
    an = pd.read_csv(out / "tables" / "anova.csv")
    ref = pd.read_csv(REF / "r_synth_missing_anova.csv")
    ref["effect"] = ref["effect"].map(
        {"A": "max_acceleration", "B": "mean_jerk", "A:B": "max_acceleration:mean_jerk"}
    )
    m = ref.merge(an, on=["criterion", "effect"], suffixes=("_r", ""))
    assert len(m) == 9
    for col in ["ss", "F", "p", "p_gg", "eps_gg"]:
        np.testing.assert_allclose(m[col], m[f"{col}_r"], rtol=1e-6)
    man = pd.read_csv(out / "tables" / "manova.csv")
    rman = pd.read_csv(REF / "r_synth_missing_manova.csv")
    wil = man[man["statistic"] == "wilks"]["p"].to_numpy()
    np.testing.assert_allclose(wil, rman[rman["statistic"] == "Wilks"]["p"], rtol=1e-6)
    res = json.loads((out / "results.json").read_text())
    meta = res["metadata"]
    assert meta["n"] == 20 and meta["excluded"] == ["s3", "s11", "s20"]
    assert meta["study"] == "tiny_study" and meta["synthetic"] is True
    assert "psychodrive_version" in meta and set(meta["exclusion_reasons"]) == {"s3", "s11", "s20"}
    assert set(res["tables"]) == set(TABLE_NAMES)
    assert len(res["tables"]["pairwise"]) == 18
    assert res["tables"]["edt"][0]["factor"] == "max_acceleration"


# The column lists of issue 3 / issue 4, spelled out (an interface: renaming a constant
# in the package must fail here).
ISSUE_COLUMNS = {
    "descriptives": "criterion,profile,n,mean,sd,sem,median",
    "normality": "criterion,profile,W,p",
    "sphericity": "criterion,effect,W,chi2,df,p,eps_gg,eps_hf,eps_lb",
    "anova": "criterion,effect,ss,df1,df2,ms,F,p,p_gg,p_hf,eps_gg,eps_hf,partial_eta_sq",
    "manova": "effect,statistic,value,F,df1,df2,p,partial_eta_sq,note",
    "pairwise": "criterion,factor,level_a,level_b,mean_diff,se,t,df,p_unc,p_bonf,ci_low,ci_high",
    "edt": "factor,criterion,region_low,region_high,edt_lower,edt_upper,text",
    "logistic": "criterion,term,estimate,se,se_cluster,z,p,ci_low,ci_high",
}


def test_written_headers_are_the_issue_contract(tmp_path):
    study = write_study(tmp_path, tidy=reference("synth_3x3x3"), predictors=("mean_jerk",))
    out = tmp_path / "o"
    run_analyze(study, out)
    for name, header in ISSUE_COLUMNS.items():
        got = (out / "tables" / f"{name}.csv").read_text().split("\n", 1)[0]
        if name in ("logistic", "anova"):  # odds ratios / the reported test follow the contract
            got = ",".join(got.split(",")[: header.count(",") + 1])
        assert got == header, name
    man = pd.read_csv(out / "tables" / "manova.csv")
    assert man["statistic"].tolist()[:4] == ["pillai", "wilks", "hotelling", "roy"]
    terms = pd.read_csv(out / "tables" / "logistic.csv")["term"].tolist()
    assert terms[:2] == ["intercept", "mean_jerk"]


def test_descriptives_use_complete_subjects_only(tmp_path):
    study = write_study(tmp_path, tidy=reference("synth_missing"))
    res = analyze_study(load_study(study))
    assert (res.descriptives["n"] == 20).all()
    assert len(res.descriptives) == 27
    assert list(pd.unique(res.descriptives["criterion"])) == CRITERIA
    used = set(res.responses["subject"])
    assert len(used) == 20 and not used & {"s3", "s11", "s20"}


def test_default_out_dir_and_deterministic_output(tmp_path, monkeypatch):
    study = write_study(tmp_path, tidy=reference("synth_3x3x3"))
    monkeypatch.chdir(tmp_path)
    run_analyze(study)
    out = tmp_path / "reports" / "tiny_study"

    def snapshot():
        files = sorted((out / "tables").glob("*.csv")) + [out / "results.json"]
        return {p.name: p.read_bytes() for p in files}

    first = snapshot()
    assert set(first) == {f"{n}.csv" for n in TABLE_NAMES} | {"results.json"}
    run_analyze(study)
    assert snapshot() == first


def test_profiles_study_gets_descriptives_only(tmp_path):
    tidy = reference("synth_3x3x3")
    study = write_study(tmp_path, design="profiles", tidy=tidy)
    res = analyze_study(load_study(study))
    assert len(res.descriptives) == 27 and res.n == 23
    for name in TABLE_NAMES[1:]:
        tab = getattr(res, name)
        assert len(tab) == 0 and list(tab.columns) == TABLE_COLUMNS[name]
    write_analysis(res, tmp_path / "o")
    assert (tmp_path / "o" / "tables" / "anova.csv").read_text().strip() == ",".join(
        TABLE_COLUMNS["anova"]
    )


def test_bundled_validation_study(tmp_path):
    res = run_analyze(REPO / "studies" / "study1_validation", tmp_path / "v")
    assert len(res.descriptives) > 0 and len(res.anova) == 0


def test_extra_tables_are_written(tmp_path):
    import dataclasses

    study = write_study(tmp_path, tidy=reference("synth_3x3x3"))
    res = analyze_study(load_study(study))
    extra = pd.DataFrame({"criterion": ["comfort"], "coef": [1.5]})
    res2 = dataclasses.replace(res, extra={"logistic": extra})
    assert isinstance(res2, AnalysisResult)
    write_analysis(res2, tmp_path / "o")
    got = pd.read_csv(tmp_path / "o" / "tables" / "logistic.csv")
    pd.testing.assert_frame_equal(got, extra)
    js = json.loads((tmp_path / "o" / "results.json").read_text())
    assert js["tables"]["logistic"] == [{"criterion": "comfort", "coef": 1.5}]
    with pytest.raises(ValueError, match="overwrite"):
        dataclasses.replace(res, extra={"anova": extra}).tables()
    # non-table extras (the fitted model, fit warnings) are for the report, not files
    res3 = dataclasses.replace(
        res, extra={"logistic": extra, "model": object(), "objectivation_warnings": ["w"]}
    )
    assert set(res3.tables()) == {*TABLE_NAMES, "logistic"}
    write_analysis(res3, tmp_path / "o3")
    assert {p.stem for p in (tmp_path / "o3" / "tables").iterdir()} == {*TABLE_NAMES, "logistic"}


def test_not_estimable_manova_is_printed_with_its_note(tmp_path, capsys):
    tidy = reference("synth_3x3x3")
    keep = sorted(pd.unique(tidy["subject"]))[:10]
    study = write_study(tmp_path, tidy=tidy[tidy["subject"].isin(keep)])
    assert run_cli(["analyze", str(study), "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr().out
    line = next(x for x in printed.splitlines() if "MANOVA max_acceleration:mean_jerk:" in x)
    assert "[not estimable: 12 transformed variables >= 10 subjects" in line
    # no negative or NaN degrees of freedom (it printed "F(12, -2) = nan")
    assert "undefined" in line and "F(" not in line and "nan" not in line
    man = pd.read_csv(tmp_path / "o" / "tables" / "manova.csv")
    inter = man[man["effect"] == "max_acceleration:mean_jerk"]
    assert len(inter) == 4 and inter["df2"].isna().all() and (inter["df1"] == 12).all()
    assert (man.loc[man["effect"] != "max_acceleration:mean_jerk", "df2"] > 0).all()


def test_mauchly_with_fewer_subjects_than_contrasts_is_warned(tmp_path, capsys):
    """Four subjects give 3 error df for the interaction's 4 contrasts: W = 0 by
    construction. The warning names the effect and the subjects needed; the main effects
    (2 contrasts) keep their test and no warning."""
    tidy = reference("synth_3x3x3")
    keep = sorted(pd.unique(tidy["subject"]))[:4]
    study = write_study(tmp_path, tidy=tidy[tidy["subject"].isin(keep)])
    assert run_cli(["analyze", str(study), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    msgs = [x for x in err.splitlines() if "Mauchly's test undefined" in x]
    assert len(msgs) == 1
    assert "effect max_acceleration:mean_jerk" in msgs[0]
    assert "4 subjects give 3 error df for its 4 contrasts (needs at least 5" in msgs[0]
    sph = pd.read_csv(tmp_path / "o" / "tables" / "sphericity.csv")
    inter = sph[sph["effect"] == "max_acceleration:mean_jerk"]
    assert len(inter) == 3 and (inter["W"] == 0).all() and inter["p"].isna().all()
    main = sph[sph["effect"] != "max_acceleration:mean_jerk"]
    assert ((main["W"] > 0) & main["p"].between(0, 1)).all()
    # sphericity untestable: the conservative Greenhouse-Geisser test is the reported one
    # (it was 'none', sphericity assumed; statistics review)
    assert "the ANOVA reports the Greenhouse-Geisser test" in msgs[0]
    an = pd.read_csv(tmp_path / "o" / "tables" / "anova.csv")
    ia = an[an["effect"] == "max_acceleration:mean_jerk"]
    assert (ia["correction"] == "gg").all()
    np.testing.assert_allclose(ia["df1_reported"], 4 * ia["eps_gg"])
    np.testing.assert_allclose(ia["p_reported"], ia["p_gg"])


def test_unfittable_objectivation_does_not_block_the_rm_analysis(tmp_path, capsys):
    tidy = reference("synth_3x3x3")
    tidy.loc[tidy["criterion"] == "comfort", "rating"] = 2  # no high comfort rating at all
    study = write_study(tmp_path, tidy=tidy, predictors=("mean_jerk", "max_acceleration"))
    out = tmp_path / "o"
    assert run_cli(["analyze", str(study), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: objectivation models not fitted: criterion 'comfort'" in err
    assert {p.stem for p in (out / "tables").iterdir()} == set(TABLE_NAMES)
    meta = json.loads((out / "results.json").read_text())["metadata"]
    assert any("all 207 ratings are low" in w for w in meta["warnings"])
    # the same data fit fine without the degenerate criterion
    tidy2 = reference("synth_3x3x3")
    study2 = write_study(tmp_path, "ok", tidy=tidy2, predictors=("mean_jerk", "max_acceleration"))
    assert run_cli(["analyze", str(study2), "--out", str(tmp_path / "o2")]) == 0
    assert (tmp_path / "o2" / "tables" / "logistic.csv").is_file()


def test_an_effect_without_error_variance_is_undefined_and_warned(tmp_path, capsys):
    """Jerkiness = subject offset + an acceleration pattern, no jerk effect at all: the
    jerk effect was reported as F(2, 44) = 11.7, p < .001 from rounding noise (stats
    review). Now every jerkiness effect is NaN with a warning naming it, and the other
    criteria are analysed as before."""
    tidy = reference("synth_3x3x3")
    base = {s: k % 3 + 1 for k, s in enumerate(sorted(pd.unique(tidy["subject"])))}
    m = tidy["criterion"] == "jerkiness"
    tidy.loc[m, "rating"] = [
        base[s] + (a == 3.5) for s, a in zip(tidy.loc[m, "subject"], tidy.loc[m, "A"], strict=True)
    ]
    study = write_study(tmp_path, tidy=tidy)
    out = tmp_path / "o"
    assert run_cli(["analyze", str(study), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    an = pd.read_csv(out / "tables" / "anova.csv")
    jerk = an[an.criterion == "jerkiness"].set_index("effect")
    assert jerk["F"].isna().all() and jerk["p"].isna().all()
    assert jerk.loc["mean_jerk", "ss"] == 0 and jerk.loc["max_acceleration", "ss"] > 0
    for effect in jerk.index:
        assert f"RM ANOVA undefined for criterion 'jerkiness', effect {effect}" in err
    assert an[an.criterion != "jerkiness"]["F"].notna().all()
    meta = json.loads((out / "results.json").read_text())["metadata"]
    assert sum("RM ANOVA undefined" in w for w in meta["warnings"]) == 3
    # the pairwise tests of jerkiness have no error either: every subject's difference is
    # 0 or exactly 1 (the pairs with 3.5 were t = -inf, p = 0, significant EDTs beside the
    # undefined F; stats review)
    pw = pd.read_csv(out / "tables" / "pairwise.csv")
    jp = pw[pw.criterion == "jerkiness"]
    assert len(jp) == 6 and jp["t"].isna().all() and jp["p_bonf"].isna().all()
    assert (jp["se"] == 0).all() and set(jp["mean_diff"].abs()) == {0.0, 1.0}
    assert pw[pw.criterion != "jerkiness"]["p_bonf"].notna().all()
    assert "pairwise comparison undefined for 6 pair(s)" in " ".join(err.split())
    edt = pd.read_csv(out / "tables" / "edt.csv")
    assert (edt[edt.criterion == "jerkiness"]["text"] == "no significant difference").all()


def test_bad_responses_exit_2_and_write_nothing(tmp_path, capsys):
    tidy = reference("synth_3x3x3")
    study = write_study(tmp_path, tidy=tidy)
    resp = pd.read_csv(study / "responses.csv", dtype=str)
    resp = pd.concat([resp, resp.iloc[[5]]])  # duplicate cell
    resp.to_csv(study / "responses.csv", index=False)
    out = tmp_path / "out"
    assert run_cli(["analyze", str(study), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "is stored more than once" in err and f"{study / 'responses.csv'}: " in err
    assert not out.exists()
    # too few complete subjects: the file is named too
    resp = pd.read_csv(REF / "synth_3x3x3.csv", dtype={"subject": str})
    resp.loc[resp["subject"] != "s1", "rating"] = np.nan
    study2 = write_study(tmp_path, "few", tidy=resp)
    assert run_cli(["analyze", str(study2), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{study2 / 'responses.csv'}: only 1 subject(s) with complete ratings" in err
    assert not out.exists()


def test_missing_study_exit_2(tmp_path, capsys):
    assert run_cli(["analyze", str(tmp_path / "nope")]) == 2
    assert "error" in capsys.readouterr().err


def test_no_responses_is_an_error(tmp_path, capsys):
    study = write_study(tmp_path)
    assert run_cli(["analyze", str(study), "--out", str(tmp_path / "o")]) == 2
    assert "no responses" in capsys.readouterr().err


def test_edt_cli_on_analyze_output_round_trips(tmp_path, capsys):
    study = write_study(tmp_path, tidy=reference("synth_3x3x3"))
    out = tmp_path / "out"
    assert run_cli(["analyze", str(study), "--out", str(out)]) == 0
    capsys.readouterr()
    assert run_cli(["edt", str(out / "tables" / "pairwise.csv"), "--alpha", "0.05"]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "tables" / "edt.csv").read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["analyze", "{study}", "--out", "{f}/x"], "--out {f}/x: {f} is a file, not a folder"),
        (
            ["fit", "{study}", "--out", "{f}/m.json"],
            "--out {f}/m.json: {f} is a file, not a folder",
        ),
        (["fit", "{study}", "--out", "{d}"], "--out {d}: is a folder; expected a file name"),
        (["plan", "{study}", "--sims", "5", "--out", "{f}"], "--out {f}: {f} is a file"),
        # typer's range checks printed a usage block instead of the error line
        (["plan", "{study}", "--sims", "0", "--out", "{d}/p"], "--sims: expected an integer in 1"),
        (["plan", "{study}", "--seed", "-1", "--out", "{d}/p"], "--seed: expected a non-negative"),
        (["pipeline", "--studies", "{studies}", "--out", "{f}"], "--out {f}: {f} is a file"),
    ],
)
def test_out_in_the_way_fails_first_and_names_out(tmp_path, capsys, argv, message):
    """--out pointing at (or under) a file: `pipeline` analysed every study, then exited 1
    with tracebacks; `fit` named an internal temporary file; `plan` simulated first;
    `analyze` named the tables/ folder (README walkthrough finding)."""
    f = tmp_path / "afile"
    f.write_text("mine")
    d = tmp_path / "adir"
    d.mkdir()
    fill = {
        "study": str(REPO / "studies" / "study1_acc_jerk"),
        "studies": str(REPO / "studies"),
        "f": str(f),
        "d": str(d),
    }
    code = run_cli([a.format(**fill) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message.format(**fill) in " ".join(err.split())
    assert f.read_text() == "mine" and list(d.iterdir()) == []


@pytest.mark.parametrize("name", ["study1_acc_jerk", "study3_engine_speed"])
def test_anova_table_names_the_reported_test(tmp_path, name):
    """anova.csv carries the test the report prints (browser review: the reported df of a
    Huynh–Feldt row, 1.65 and 43.00 in study 3, were in no file): the rule restated from
    the sphericity table (Mauchly p < alpha: GG when eps_GG <= .75, else HF)."""
    res = run_analyze(REPO / "studies" / name, tmp_path / "o")
    an = pd.read_csv(tmp_path / "o" / "tables" / "anova.csv")
    assert list(an.columns[: len(ANOVA_COLUMNS)]) == ANOVA_COLUMNS
    sph = res.sphericity.set_index(["criterion", "effect"])
    seen = set()
    for r in an.itertuples():
        key = (r.criterion, r.effect)
        if key in sph.index and sph.loc[key, "p"] < res.study.alpha:
            want = "gg" if sph.loc[key, "eps_gg"] <= 0.75 else "hf"
        else:
            want = "none"
        assert r.correction == want, key
        seen.add(want)
        eps = {"none": 1.0, "gg": r.eps_gg, "hf": r.eps_hf}[want]
        assert r.df1_reported == pytest.approx(r.df1 * eps)
        assert r.df2_reported == pytest.approx(r.df2 * eps)
        assert r.p_reported == pytest.approx({"none": r.p, "gg": r.p_gg, "hf": r.p_hf}[want])
        if want != "none":
            assert r.df2_reported < r.df2
    assert "none" in seen
    if name == "study3_engine_speed":
        assert "hf" in seen
        hf = an[an.correction == "hf"].iloc[0]
        assert f"{hf.df1_reported:.2f}" == "1.65" and f"{hf.df2_reported:.2f}" == "43.00"
