"""Monte-Carlo study planner: power calibration, agreement with the per-study pipeline, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from _clirun import run_cli as _run
from _paths import STUDIES
from psychodrive.edt import edt_table
from psychodrive.errors import PsychodriveError
from psychodrive.planner import (
    POWER_COLUMNS,
    fit_spec,
    parse_subjects,
    plan_study,
    simulate_batch,
)
from psychodrive.stats.tables import pairwise_tests, rm_anova, rm_manova
from psychodrive.study import load_study
from psychodrive.synth import design_arrays, generate, latent_means, load_spec, parse_spec

CRITS = ["sportiness", "jerkiness", "comfort"]


def _spec(
    effects: dict[str, list[float]] | None = None, residual_sd: float = 0.9, **extra
) -> object:
    crit = {}
    for c in CRITS:
        crit[c] = {"intercept": 3.0, "subject_sd": 0.5, "residual_sd": residual_sd}
        if effects and c in effects:
            crit[c]["effects"] = {"max_acceleration": effects[c]}
    raw = {"synth": {"subjects": 20, "criteria": CRITS}, "criteria": crit}
    raw.update(extra)
    return parse_spec(raw)


@pytest.fixture(scope="module")
def study1():
    return load_study(STUDIES / "study1_acc_jerk")


# ----------------------------------------------------------------- subjects


def test_parse_subjects_forms():
    assert parse_subjects("10:60:5") == list(range(10, 61, 5))
    assert parse_subjects("30") == [30]
    assert parse_subjects("20,10,20") == [10, 20]
    assert parse_subjects("5:7") == [5, 6, 7]


@pytest.mark.parametrize(
    "bad",
    # the last two ran for hours or ran out of memory (bad-input audit)
    # ... and "10,,20" / "10,20," dropped the empty item silently (review)
    [
        "",
        "a:b",
        "10:5:1",
        "10:60:0",
        "2",
        "10:20:5:1",
        "x",
        "10:1000000:1",
        "20000",
        "10,,20",
        "10,20,",
    ],
)
def test_parse_subjects_rejects(bad):
    with pytest.raises(PsychodriveError, match="--subjects"):
        parse_subjects(bad)


@given(start=st.integers(3, 200), span=st.integers(0, 200), step=st.integers(1, 50))
def test_parse_subjects_range_is_inclusive_arithmetic(start, span, step):
    got = parse_subjects(f"{start}:{start + span}:{step}")
    assert got == list(range(start, start + span + 1, step))


# ----------------------------------------------------------------- calibration


def test_large_effect_power_approaches_one(study1):
    spec = _spec({"sportiness": [-1.5, 0.0, 1.5]}, residual_sd=0.6)
    res = plan_study(study1, spec, [30], sims=400, seed=1, reference_edt=None)
    pw = res.power.set_index(["kind", "criterion", "factor", "level_a", "level_b"])["power"]
    for la, lb in ((2.5, 3.0), (2.5, 3.5), (3.0, 3.5)):
        assert pw[("pairwise", "sportiness", "max_acceleration", la, lb)] > 0.99
    assert pw[("anova", "sportiness", "max_acceleration", np.nan, np.nan)] == 1.0
    # the other criteria and the jerk factor have no effect
    assert pw[("pairwise", "comfort", "max_acceleration", 2.5, 3.5)] < 0.1


def test_zero_effect_false_positive_rates_at_most_alpha(study1):
    """No effects: Bonferroni family-wise rate <= alpha; ANOVA/MANOVA rates near alpha."""
    sims = 2000
    res = plan_study(study1, _spec(), [20], sims=sims, seed=7, reference_edt=None)
    p = res.power
    mc = 3 * math.sqrt(0.05 * 0.95 / sims)  # 3 Monte-Carlo SE
    fam = p[p["kind"] == "familywise"]["power"]
    assert len(fam) == 6 and (fam <= 0.05 + mc).all(), fam.tolist()
    pair = p[p["kind"] == "pairwise"]["power"]
    assert (pair <= 0.05 / 3 + 3 * math.sqrt(0.0167 / sims)).all()
    for kind in ("anova", "manova"):
        rate = p[p["kind"] == kind]["power"]
        assert (abs(rate - 0.05) < mc + 0.01).all(), (kind, rate.tolist())
    assert ((p["power"] >= 0) & (p["power"] <= 1)).all()


def test_power_grows_with_subjects(study1):
    spec = _spec({"comfort": [0.25, 0.0, -0.25]})
    res = plan_study(study1, spec, [10, 40, 80], sims=300, seed=3, reference_edt=None)
    pw = res.power
    row = pw[
        (pw["kind"] == "pairwise")
        & (pw["criterion"] == "comfort")
        & (pw["level_a"] == 2.5)
        & (pw["level_b"] == 3.5)
    ]
    powers = row.sort_values("n_subjects")["power"].to_numpy()
    assert powers[0] < powers[1] < powers[2]
    assert powers[2] > 0.9 and powers[0] < 0.5


def test_reproducible_per_subject_count(study1):
    spec = _spec({"sportiness": [-0.3, 0.0, 0.3]})
    a = plan_study(study1, spec, [12, 20], sims=60, seed=5, reference_edt=None).power
    b = plan_study(study1, spec, [20], sims=60, seed=5, reference_edt=None).power
    pd.testing.assert_frame_equal(
        a[a["n_subjects"] == 20].reset_index(drop=True), b.reset_index(drop=True)
    )


# ----------------------------------------------------------------- agreement with the pipeline


def _tidy(study, Y: np.ndarray) -> pd.DataFrame:
    fa, fb = study.factor_names
    la, lb = study.factor(fa).levels, study.factor(fb).levels
    n = Y.shape[0]
    rows = []
    for s in range(n):
        for i, x in enumerate(la):
            for j, z in enumerate(lb):
                for c, crit in enumerate(study.criterion_names):
                    rows.append(
                        {
                            "subject": f"s{s}",
                            fa: x,
                            fb: z,
                            "criterion": crit,
                            "rating": Y[s, i, j, c],
                        }
                    )
    return pd.DataFrame(rows)


def test_power_equals_decisions_of_the_per_study_tables(study1):
    """Each simulated study analysed with the DataFrame pipeline gives the planner's counts."""
    spec = load_spec(STUDIES / "study1_acc_jerk" / "synth.toml")
    sims, n, seed = 6, 12, 4
    ref = pd.DataFrame(
        {
            "factor": ["max_acceleration", "mean_jerk"],
            "criterion": ["comfort", "sportiness"],
            "region_low": [2.5, 7.0],
            "region_high": [3.5, 9.0],
            "edt_lower": [0.5, math.nan],
            "edt_upper": [1.0, 2.0],
            "text": ["> 0.5 and <= 1", "<= 2"],
        }
    )
    res = plan_study(study1, spec, [n], sims=sims, seed=seed, reference_edt=ref).power
    Y = simulate_batch(spec, study1, n, sims, np.random.default_rng([seed, n]))
    within = study1.factor_names
    counts: dict[tuple, int] = {}
    for k in range(sims):
        df = _tidy(study1, Y[k])
        kw = {"within": within, "criteria": study1.criterion_names}
        pw = pairwise_tests(df, **kw)
        for r in pw.itertuples():
            key = ("pairwise", r.criterion, r.factor, float(r.level_a), float(r.level_b))
            counts[key] = counts.get(key, 0) + int(r.p_bonf < 0.05)
        for r in rm_anova(df, **kw).itertuples():
            key = ("anova", r.criterion, r.effect)
            counts[key] = counts.get(key, 0) + int(r.p < 0.05)
        for r in rm_manova(df, **kw).query("statistic == 'wilks'").itertuples():
            key = ("manova", "all", r.effect)
            counts[key] = counts.get(key, 0) + int(r.p < 0.05)
        edt = edt_table(pw, 0.05)
        for r in ref.itertuples():
            got = edt[(edt["factor"] == r.factor) & (edt["criterion"] == r.criterion)]
            # elementary intervals inside the reference region must carry its bounds
            inside = got[
                (got["region_low"] <= r.region_high) & (got["region_high"] >= r.region_low)
            ]
            ok = all(
                (math.isnan(r.edt_lower) and math.isnan(g.edt_lower) or g.edt_lower == r.edt_lower)
                and g.edt_upper == r.edt_upper
                for g in inside.itertuples()
            )
            key = ("edt", r.criterion, r.factor, r.region_low, r.region_high)
            counts[key] = counts.get(key, 0) + int(ok)
    checked = 0
    for r in res.itertuples():
        if r.kind == "pairwise":
            key = (r.kind, r.criterion, r.factor, r.level_a, r.level_b)
        elif r.kind in ("anova", "manova"):
            if math.isnan(r.power):
                continue
            key = (r.kind, r.criterion, r.factor)
        elif r.kind == "edt":
            key = (r.kind, r.criterion, r.factor, r.level_a, r.level_b)
        else:
            continue
        assert round(r.power * sims) == counts[key], key
        checked += 1
    # 18 pairwise, 9 ANOVA, 2 estimable MANOVA (interaction: 12 variables >= 12 subjects), 2 EDT
    assert checked == 18 + 9 + 2 + 2
    manova_ab = res[(res["kind"] == "manova") & (res["factor"] == "max_acceleration:mean_jerk")]
    assert (
        math.isnan(manova_ab["power"].iloc[0]) and manova_ab["reference"].iloc[0] == "not estimable"
    )


# ----------------------------------------------------------------- fitted effects


def test_fit_spec_recovers_generating_parameters(study1):
    true = load_spec(STUDIES / "study1_acc_jerk" / "synth.toml")
    true = dataclasses.replace(
        true,
        subjects=3000,
        criteria=tuple(
            dataclasses.replace(c, thresholds=(1.5, 2.5, 3.5, 4.5)) for c in true.criteria
        ),
    )
    df = generate(study1, true, seed=2).merge(study1.profile_table(), on="profile")
    fitted = fit_spec(study1, df)
    d = design_arrays(study1)
    assert np.allclose(latent_means(fitted, d), latent_means(true, d), atol=0.1)
    for t, f in zip(true.criteria, fitted.criteria, strict=True):
        assert f.subject_sd == pytest.approx(t.subject_sd, abs=0.06)
        assert f.residual_sd == pytest.approx(t.residual_sd, abs=0.05)
        assert f.random_slopes.get("max_acceleration", 0.0) == pytest.approx(
            t.random_slopes.get("max_acceleration", 0.0), abs=0.12
        )
    assert np.allclose(fitted.subject_corr, true.subject_corr, atol=0.1)
    assert np.allclose(fitted.residual_corr, true.residual_corr, atol=0.05)


def test_fit_spec_needs_data(tmp_path, study1):
    dst = tmp_path / "s"
    dst.mkdir()
    shutil.copy(STUDIES / "study1_acc_jerk" / "study.toml", dst / "study.toml")
    with pytest.raises(PsychodriveError, match="--effects FILE"):
        fit_spec(load_study(dst))


# ----------------------------------------------------------------- CLI


def test_cli_plan_writes_outputs(tmp_path, capsys):
    out = tmp_path / "plan"
    code = _run(
        [
            "plan",
            str(STUDIES / "study1_acc_jerk"),
            "--subjects",
            "10:20:10",
            "--sims",
            "50",
            "--out",
            str(out),
            "--seed",
            "2",
        ]
    )
    assert code == 0
    power = pd.read_csv(out / "power.csv")
    assert list(power.columns) == POWER_COLUMNS
    assert list(power.columns[:6]) == [
        "criterion",
        "factor",
        "level_a",
        "level_b",
        "n_subjects",
        "power",
    ]
    assert set(power["kind"]) == {"pairwise", "edt", "familywise", "anova", "manova"}
    assert sorted(power["n_subjects"].unique()) == [10, 20]
    assert len(power[power["kind"] == "pairwise"]) == 2 * 18
    edt = power[power["kind"] == "edt"]
    assert set(edt["reference"]) >= {"<= 0.5", "> 0.5 and <= 1", "no significant difference"}
    for png in ("power.png", "edt.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = " ".join(capsys.readouterr().out.split())
    assert "power.csv" in printed
    # the plan of reconstructed ratings says so (review: only plan.json did)
    assert "study1_acc_jerk holds synthetic (reconstructed) ratings" in printed
    assert (
        "# The planned study holds synthetic (reconstructed) ratings."
        in (out / "effects.toml").read_text()
    )
    eff = load_spec(out / "effects.toml")
    assert eff.criterion_names == ("sportiness", "jerkiness", "comfort")
    meta = json.loads((out / "plan.json").read_text())
    assert (
        meta["sims"] == 50 and meta["subjects"] == [10, 20] and meta["effects"].startswith("fitted")
    )
    # the written effects file plans identically
    out2 = tmp_path / "plan2"
    assert (
        _run(
            [
                "plan",
                str(STUDIES / "study1_acc_jerk"),
                "--subjects",
                "10",
                "--sims",
                "20",
                "--effects",
                str(out / "effects.toml"),
                "--out",
                str(out2),
            ]
        )
        == 0
    )
    assert (out2 / "power.csv").exists()


def test_cli_plan_rerun_without_edt_rows_removes_the_old_edt_figure(tmp_path):
    """Review: with --levels (no EDT rows) a re-run into the same folder left the earlier
    run's edt.png beside the new plan; plan.json now lists what the run wrote."""
    out = tmp_path / "plan"
    base = ["plan", str(STUDIES / "study1_acc_jerk"), "--sims", "20", "--subjects", "10"]
    assert _run([*base, "--out", str(out)]) == 0
    assert (out / "edt.png").is_file()
    assert "edt.png" in json.loads((out / "plan.json").read_text())["outputs"]
    assert _run([*base, "--levels", "max_acceleration=2.5,3", "--out", str(out)]) == 0
    meta = json.loads((out / "plan.json").read_text())
    assert meta["outputs"] == ["power.csv", "power.png", "effects.toml", "plan.json"]
    assert sorted(p.name for p in out.iterdir()) == sorted(meta["outputs"])
    assert "edt" not in set(pd.read_csv(out / "power.csv")["kind"])


def test_cli_plan_effects_of_a_levels_run_are_reusable(tmp_path, capsys):
    """README: effects.toml is reusable as --effects FILE. After a --levels run it held the
    interpolated 5-value effects: reused with the same --levels it crashed in the
    interpolation (ValueError traceback), without them it was refused. It now keeps the
    study's tested levels, so both reuses run and the same --levels reproduces the run."""
    lv = ["--levels", "max_acceleration=2.5,2.75,3,3.25,3.5"]
    base = ["plan", str(STUDIES / "study1_acc_jerk"), "--sims", "20", "--subjects", "10"]
    a = tmp_path / "a"
    assert _run([*base, *lv, "--out", str(a)]) == 0
    text = (a / "effects.toml").read_text()
    assert "The effects at the study's tested levels; --levels interpolates them." in text
    again = tmp_path / "again"
    code = _run([*base, *lv, "--effects", str(a / "effects.toml"), "--out", str(again)])
    assert code == 0, capsys.readouterr().err
    pd.testing.assert_frame_equal(
        pd.read_csv(a / "power.csv"),
        pd.read_csv(again / "power.csv"),
        check_exact=False,
        rtol=1e-12,
    )
    plain = tmp_path / "plain"
    assert _run([*base, "--effects", str(a / "effects.toml"), "--out", str(plain)]) == 0
    # a file with 5 values per level (for other levels) is named with --levels too, not a
    # traceback
    import re

    bad = tmp_path / "bad.toml"
    bad.write_text(
        re.sub(r'"max_acceleration" = \[[^\]]*\]', '"max_acceleration" = [0, 0, 0, 0, 0]', text)
    )
    capsys.readouterr()
    code = _run([*base, *lv, "--effects", str(bad), "--out", str(tmp_path / "b")])
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2 and "bad.toml (against the study's levels)" in err
    assert "expected 3 values" in err and "Traceback" not in err
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["--subjects", "ten"], "--subjects"),
        (["--effects", "nope.toml"], "--effects"),
    ],
)
def test_cli_plan_errors_exit_2_and_write_nothing(tmp_path, capsys, args, msg):
    out = tmp_path / "plan"
    code = _run(["plan", str(STUDIES / "study1_acc_jerk"), "--sims", "5", "--out", str(out), *args])
    assert code == 2
    assert msg in capsys.readouterr().err
    assert not out.exists()


def test_plan_refuses_non_factorial_study():
    st_ = load_study(STUDIES / "study1_validation")
    with pytest.raises(PsychodriveError, match="two-factor factorial"):
        fit_spec(st_)


def _write_study(path, acc_levels, jerk_levels):
    lines = [
        "[study]",
        'name = "next_study"',
        'title = "candidate design"',
        'description = "planning"',
        "synthetic = true",
        "",
        "[scale]",
        "min = 1",
        "max = 5",
        "high = [4, 5]",
        "",
        "[[factors]]",
        'name = "max_acceleration"',
        'unit = "m/s^2"',
        f"levels = {list(acc_levels)}",
        "",
        "[[factors]]",
        'name = "mean_jerk"',
        'unit = "m/s^3"',
        f"levels = {list(jerk_levels)}",
    ]
    for c in CRITS:
        lines += ["", "[[criteria]]", f'name = "{c}"', 'low = "low"', 'high = "high"']
    pid = 0
    for j in jerk_levels:
        for a in acc_levels:
            pid += 1
            lines += [
                "",
                "[[profiles]]",
                f"id = {pid}",
                f"max_acceleration = {a}",
                f"mean_jerk = {j}",
            ]
    path.mkdir()
    (path / "study.toml").write_text("\n".join(lines) + "\n")
    return load_study(path)


def test_plan_other_levels_with_linear_effects(tmp_path):
    """A candidate design with five acceleration levels, effects as slopes per unit."""
    study = _write_study(tmp_path / "next", [2.5, 2.75, 3.0, 3.25, 3.5], [5.0, 9.0])
    raw = {
        "synth": {"subjects": 10, "criteria": CRITS},
        "criteria": {
            "sportiness": {"intercept": 3.0, "slopes": {"max_acceleration": 1.2}},
            "jerkiness": {"intercept": 3.0, "slopes": {"mean_jerk": 0.2}},
            "comfort": {"intercept": 3.0},
        },
    }
    res = plan_study(study, parse_spec(raw), [40], sims=200, seed=1)
    assert res.reference_edt is None  # no data yet: no EDT rows
    pw = res.power[res.power["kind"] == "pairwise"]
    acc = pw[(pw["factor"] == "max_acceleration") & (pw["criterion"] == "sportiness")]
    assert len(acc) == 10  # 5 levels -> 10 pairs
    span = (acc["level_b"] - acc["level_a"]).round(2)
    by_span = acc.groupby(span)["power"].mean()
    assert by_span.is_monotonic_increasing and by_span.iloc[-1] > 0.99
    jerk = pw[(pw["factor"] == "mean_jerk") & (pw["criterion"] == "jerkiness")]
    assert len(jerk) == 1 and jerk["power"].iloc[0] > 0.9
    assert (pw[pw["criterion"] == "comfort"]["power"] < 0.05 + 0.05).all()
    assert not (res.power["kind"] == "edt").any()


# ----------------------------------------------------------------- candidate levels


def test_adapt_spec_interpolates_effects_between_tested_levels(study1):
    from psychodrive.planner import adapt_spec, candidate_study, parse_levels

    spec = load_spec(STUDIES / "study1_acc_jerk" / "synth.toml")
    spec = dataclasses.replace(
        spec,
        criteria=tuple(
            dataclasses.replace(c, slopes={"mean_jerk": 0.1}) if c.name == "comfort" else c
            for c in spec.criteria
        ),
    )
    levels = parse_levels(["max_acceleration=2.5,2.75,3,3.25,3.5", "mean_jerk=5,7,8,9"], study1)
    cand = candidate_study(study1, levels)
    assert len(cand.profiles) == 20 and cand.factor("mean_jerk").levels == (5.0, 7.0, 8.0, 9.0)
    new = adapt_spec(spec, study1, cand)
    mu_old = latent_means(spec, design_arrays(study1))
    d_new = design_arrays(cand)
    mu_new = latent_means(new, d_new)

    def at(d, mu, acc, jerk):
        i = np.flatnonzero((d.values["max_acceleration"] == acc) & (d.values["mean_jerk"] == jerk))
        return mu[i[0]]

    d_old = design_arrays(study1)
    for acc in (2.5, 3.0, 3.5):
        for jerk in (5.0, 7.0, 9.0):
            assert np.allclose(at(d_new, mu_new, acc, jerk), at(d_old, mu_old, acc, jerk))
    # halfway levels: the average of the neighbours (linear interpolation)
    mid = at(d_new, mu_new, 2.75, 8.0)
    corners = [at(d_old, mu_old, a, j) for a in (2.5, 3.0) for j in (7.0, 9.0)]
    assert np.allclose(mid, np.mean(corners, axis=0))


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["speed=1,2"], "FACTOR=L1"),
        (["max_acceleration"], "FACTOR=L1"),
        (["max_acceleration=3,2.5"], "ascending"),
        (["max_acceleration=2.5"], "at least two"),
        (["max_acceleration=a,b"], "numbers"),
        (["max_acceleration=2.5,nan,3.5"], "finite"),  # wrote nan effects, exit 0 (audit)
        (["max_acceleration=2.5,inf"], "finite"),
        (["mean_jerk=5,9", "mean_jerk=6,8"], "given twice"),  # last-wins (re-check)
        # two rows "7, 7" in power.csv (options review)
        (["mean_jerk=5,7,7.00000000001,9"], r"both written as 7 in the tables"),
    ],
)
def test_parse_levels_rejects(study1, items, match):
    from psychodrive.planner import parse_levels

    with pytest.raises(PsychodriveError, match=match):
        parse_levels(items, study1)


def test_adapt_spec_refuses_extrapolating_per_level_effects(study1):
    from psychodrive.planner import adapt_spec, candidate_study

    spec = load_spec(STUDIES / "study1_acc_jerk" / "synth.toml")
    cand = candidate_study(study1, {"max_acceleration": (2.0, 3.0, 4.0)})
    with pytest.raises(PsychodriveError, match="leaves the range"):
        adapt_spec(spec, study1, cand)


def test_cli_plan_with_candidate_levels(tmp_path, capsys):
    out = tmp_path / "p"
    code = _run(
        [
            "plan",
            str(STUDIES / "study1_acc_jerk"),
            "--subjects",
            "20",
            "--sims",
            "40",
            "--levels",
            "max_acceleration=2.5,2.75,3,3.25,3.5",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    power = pd.read_csv(out / "power.csv")
    acc = power[(power["kind"] == "pairwise") & (power["factor"] == "max_acceleration")]
    assert len(acc) == 3 * 10  # 3 criteria x C(5, 2) pairs
    assert not (power["kind"] == "edt").any()  # the reference study's regions do not apply
    meta = json.loads((out / "plan.json").read_text())
    assert "interpolated" in meta["effects"]
    assert meta["levels"]["max_acceleration"] == [2.5, 2.75, 3.0, 3.25, 3.5]


def test_plan_with_another_study_s_spec_names_it_before_simulating(tmp_path, capsys):
    """README review: `plan study2 --effects study1/synth.toml` printed the criteria mismatch
    without naming the spec file, after the progress bar had started."""
    spec = STUDIES / "study1_acc_jerk" / "synth.toml"
    out = tmp_path / "plan"
    assert (
        _run(
            [
                "plan",
                str(STUDIES / "study2_response_time"),
                "--effects",
                str(spec),
                "--out",
                str(out),
            ]
        )
        == 2
    )
    err = " ".join(capsys.readouterr().err.split())
    assert f"--effects {spec}: spec criteria" in err
    assert "simulating" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("bad", "needle"),
    [("10:5:5", "STOP 5 lies below START 10"), ("10:60:0", "STEP must be positive, got 0")],
)
def test_parse_subjects_names_what_is_wrong_with_a_range(bad, needle):
    """Study CLI review: 10:5:5 got the generic format message."""
    with pytest.raises(PsychodriveError, match=needle):
        parse_subjects(bad)


def test_plan_warns_of_a_constant_criterion(tmp_path, capsys):
    """A criterion every subject rates alike was planned at power 0 without a word, where
    synth warns (review)."""
    d = tmp_path / "s"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    r = pd.read_csv(d / "responses.csv", dtype=str, keep_default_na=False)
    r.loc[r["criterion"] == "sportiness", "rating"] = "3"
    r.to_csv(d / "responses.csv", index=False)
    (d / "manifest.json").unlink(missing_ok=True)
    code = _run(["plan", str(d), "--subjects", "10", "--sims", "20", "--out", str(tmp_path / "p")])
    err = " ".join(capsys.readouterr().err.split())
    assert code == 0
    assert "warning: criterion 'sportiness' of" in err and "every rating is 3" in err
    assert "'jerkiness'" not in err


def test_plan_refuses_a_folder_of_another_study(tmp_path, capsys):
    """Study 2's plan was written beside study 1's report, or over study 1's plan, exit 0
    (options review); analyze refuses the same mix."""
    import hashlib

    plan1 = tmp_path / "plan1"
    assert _run(["plan", str(STUDIES / "study1_acc_jerk"), "--sims", "5", "--subjects", "10",
                 "--out", str(plan1)]) == 0  # fmt: skip
    report = tmp_path / "report1"
    assert _run(["analyze", str(STUDIES / "study1_acc_jerk"), "--out", str(report)]) == 0
    capsys.readouterr()
    for folder, what in ((plan1, "plan"), (report, "report")):
        before = {
            p: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
        }
        code = _run(["plan", str(STUDIES / "study2_response_time"), "--sims", "5", "--subjects",
                     "10", "--out", str(folder)])  # fmt: skip
        assert code == 2
        assert f"holds the {what} of study 'study1_acc_jerk'" in capsys.readouterr().err
        after = {
            p: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
        }
        assert after == before
    # the same study re-plans its own folder
    assert _run(["plan", str(STUDIES / "study1_acc_jerk"), "--sims", "5", "--subjects", "10",
                 "--out", str(plan1)]) == 0  # fmt: skip
