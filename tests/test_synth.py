"""The generator of psychodrive.synth: reproducibility, model moments, quotas, spec validation, CLI."""

from __future__ import annotations

import json
import re
import shutil
import tomllib

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from _clirun import run_cli as _run
from _paths import STUDIES
from psychodrive._io import sha256_file
from psychodrive.errors import InputError, PsychodriveError
from psychodrive.study import load_study
from psychodrive.synth import (
    design_arrays,
    generate,
    latent_means,
    load_spec,
    parse_spec,
    simulate_latent,
    simulate_ratings,
    spec_to_toml,
    synth_study,
)

BUNDLED = ["study1_acc_jerk", "study1_validation", "study2_response_time", "study3_engine_speed"]

BASE = {
    "synth": {"subjects": 8, "seed": 3, "criteria": ["sportiness", "jerkiness", "comfort"]},
    "criteria": {
        "sportiness": {"intercept": 3.0, "effects": {"max_acceleration": [-0.5, 0.0, 0.5]}},
        "jerkiness": {"intercept": 3.0, "slopes": {"mean_jerk": 0.2}},
        "comfort": {"intercept": 3.0, "random_slopes": {"max_acceleration": 0.3}},
    },
}


def _copy_study(tmp_path, name):
    dst = tmp_path / name
    dst.mkdir()
    shutil.copy(STUDIES / name / "study.toml", dst / "study.toml")
    return dst


@pytest.fixture(scope="module")
def study1():
    return load_study(STUDIES / "study1_acc_jerk")


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_data_regenerate_byte_identically(tmp_path, name):
    dst = _copy_study(tmp_path, name)
    report = synth_study(dst, STUDIES / name / "synth.toml")
    assert report.changed
    assert (dst / "responses.csv").read_bytes() == (STUDIES / name / "responses.csv").read_bytes()
    # the bundled manifest records the generated source and the stored file's hash
    manifest = json.loads((STUDIES / name / "manifest.json").read_text())
    spec = load_spec(STUDIES / name / "synth.toml")
    assert manifest["responses_sha256"] == sha256_file(STUDIES / name / "responses.csv")
    assert [f["file"] for f in manifest["files"]] == [f"synth:synth.toml:seed={spec.seed}"]
    assert load_study(STUDIES / name).synthetic is True


def test_same_seed_same_data_other_seed_other_data(study1):
    spec = load_spec(STUDIES / "study1_acc_jerk" / "synth.toml")
    a = generate(study1, spec)
    b = generate(study1, spec, seed=spec.seed)
    c = generate(study1, spec, seed=spec.seed + 1)
    pd.testing.assert_frame_equal(a, b)
    assert not a["rating"].equals(c["rating"])
    assert a["rating"].between(1, 5).all()
    assert len(a) == 23 * 9 * 3


def test_latent_moments_match_spec(study1):
    """Large sample: cell means, SDs and error correlations of the latent values equal the spec."""
    raw = {
        "synth": {"subjects": 2, "criteria": ["sportiness", "jerkiness", "comfort"]},
        "correlation": {
            "subject": [[1, 0.5, -0.4], [0.5, 1, -0.3], [-0.4, -0.3, 1]],
            "residual": [[1, 0.3, -0.6], [0.3, 1, -0.2], [-0.6, -0.2, 1]],
        },
        "criteria": {
            "sportiness": {
                "intercept": 3.1,
                "subject_sd": 0.6,
                "residual_sd": 0.8,
                "effects": {"max_acceleration": [-0.6, 0.1, 0.5]},
            },
            "jerkiness": {
                "intercept": 2.9,
                "subject_sd": 0.5,
                "residual_sd": 0.7,
                "slopes": {"mean_jerk": 0.25},
            },
            "comfort": {
                "intercept": 3.3,
                "subject_sd": 0.4,
                "residual_sd": 0.9,
                "interaction": [[0.2, 0, -0.2], [0, 0, 0], [-0.2, 0, 0.2]],
            },
        },
    }
    spec = parse_spec(raw)
    d = design_arrays(study1)
    mu = latent_means(spec, d)
    # closed form of the fixed part
    acc = d.values["max_acceleration"]
    jerk = d.values["mean_jerk"]
    assert np.allclose(mu[:, 0], 3.1 + np.select([acc == 2.5, acc == 3.0], [-0.6, 0.1], 0.5))
    assert np.allclose(mu[:, 1], 2.9 + 0.25 * (jerk - 7.0))
    eta = simulate_latent(spec, d, 40000, np.random.default_rng(5))
    assert np.allclose(eta.mean(axis=0), mu, atol=0.02)
    u = eta.mean(axis=1) - mu.mean(axis=0)  # subject intercept + averaged error
    e = eta - mu - u[:, None, :]
    sd_e = np.sqrt(e.var(axis=(0, 1)) * 9 / 8)
    assert np.allclose(sd_e, [0.8, 0.7, 0.9], atol=0.02)
    var_u = u.var(axis=0) - sd_e**2 / 9
    assert np.allclose(np.sqrt(var_u), [0.6, 0.5, 0.4], atol=0.02)
    corr_e = np.corrcoef(e.reshape(-1, 3), rowvar=False)
    assert np.allclose(corr_e, raw["correlation"]["residual"], atol=0.02)


def test_rating_probabilities_closed_form(study1):
    """Without random effects P(rating = k) = Phi((tau_k - mu)/sd) - Phi((tau_{k-1} - mu)/sd)."""
    thr = [1.2, 2.4, 3.3, 4.7]
    raw = {
        "synth": {"subjects": 2},
        "criteria": {
            c: {"intercept": 3.0, "subject_sd": 0.0, "residual_sd": 1.1, "thresholds": thr}
            for c in ("sportiness", "jerkiness", "comfort")
        },
    }
    spec = parse_spec(raw)
    d = design_arrays(study1)
    r = simulate_ratings(spec, d, simulate_latent(spec, d, 30000, np.random.default_rng(0)))
    cdf = norm.cdf((np.array([-np.inf, *thr, np.inf]) - 3.0) / 1.1)
    expected = np.diff(cdf)
    freq = np.bincount(r.ravel(), minlength=6)[1:] / r.size
    assert np.allclose(freq, expected, atol=0.004)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    counts=st.lists(st.integers(0, 10), min_size=3, max_size=3),
    seed=st.integers(0, 2**32 - 1),
)
def test_quota_gives_exact_high_counts(study1, counts, seed):
    raw = json.loads(json.dumps(BASE))
    raw["synth"]["subjects"] = 10
    raw["quota"] = [
        {"profile": p, "criterion": "comfort", "high": k}
        for p, k in zip((1, 5, 9), counts, strict=True)
    ]
    df = generate(study1, parse_spec(raw), seed=seed)
    for p, k in zip((1, 5, 9), counts, strict=True):
        sub = df[(df["profile"] == p) & (df["criterion"] == "comfort")]
        assert int((sub["rating"] >= 4).sum()) == k


def test_missing_cells_are_left_empty(tmp_path):
    name = "study1_validation"
    spec = load_spec(STUDIES / name / "synth.toml")
    df = generate(load_study(STUDIES / name), spec)
    miss = df[df["rating"].isna()]
    assert set(miss["subject"]) == {"V29", "V30"} and set(miss["profile"]) == {1, 2}
    assert len(miss) == 2 * 2 * 3


@settings(max_examples=30, deadline=None)
@given(
    intercepts=st.lists(st.floats(1.0, 5.0), min_size=3, max_size=3),
    sds=st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3),
    eff=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    rho=st.floats(-0.45, 0.45),
    seed=st.integers(0, 10**9),
)
def test_spec_toml_round_trip(intercepts, sds, eff, rho, seed):
    raw = json.loads(json.dumps(BASE))
    raw["synth"]["seed"] = seed
    raw["correlation"] = {"subject": [[1, rho, 0], [rho, 1, rho], [0, rho, 1]]}
    for c, i, s in zip(("sportiness", "jerkiness", "comfort"), intercepts, sds, strict=True):
        raw["criteria"][c]["intercept"] = i
        raw["criteria"][c]["subject_sd"] = s
    raw["criteria"]["sportiness"]["effects"]["max_acceleration"] = eff
    spec = parse_spec(raw)
    back = parse_spec(tomllib.loads(spec_to_toml(spec, header="round trip")))
    assert back.seed == spec.seed and back.subjects == spec.subjects
    for a, b in zip(spec.criteria, back.criteria, strict=True):
        assert b.intercept == pytest.approx(a.intercept, abs=1e-6)
        assert b.subject_sd == pytest.approx(a.subject_sd, abs=1e-6)
        assert b.effects.keys() == a.effects.keys()
        for k in a.effects:
            assert np.allclose(b.effects[k], a.effects[k], atol=1e-6)
        assert b.slopes == pytest.approx(a.slopes) and b.random_slopes == pytest.approx(
            a.random_slopes
        )
    assert np.allclose(back.subject_corr, spec.subject_corr, atol=1e-6)


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda r: r.pop("synth"), "synth"),
        (lambda r: r["synth"].update(subjects=1), "synth.subjects"),
        (lambda r: r["synth"].update(subjects=100_000_000_000), "synth.subjects"),  # OOM
        (lambda r: r["synth"].update(bogus=1), "synth.bogus"),  # ignored silently (audit)
        (lambda r: r.update(correlations={}), "correlations"),
        (lambda r: r["synth"].update(seed=-4), "synth.seed"),
        (lambda r: r["synth"].update(criteria=["sportiness"]), "synth.criteria"),
        (
            lambda r: r["criteria"]["comfort"].update(thresholds=[3, 2, 4, 5]),
            "criteria.comfort.thresholds",
        ),
        (lambda r: r["criteria"]["comfort"].update(residual_sd=-1), "criteria.comfort.residual_sd"),
        # 1e300 overflowed the simulation with numpy RuntimeWarnings (review)
        (
            lambda r: r["criteria"]["comfort"].update(residual_sd=1e300),
            "criteria.comfort.residual_sd",
        ),
        (
            lambda r: r["criteria"]["comfort"].update(subject_sd=101.0),
            "criteria.comfort.subject_sd",
        ),
        (lambda r: r["criteria"]["comfort"].update(colour=1), "criteria.comfort.colour"),
        (
            lambda r: r["criteria"]["sportiness"]["effects"].update(max_acceleration=["a"]),
            "criteria.sportiness.effects.max_acceleration",
        ),
        (
            lambda r: r.update(correlation={"subject": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}),
            "correlation.subject",
        ),
        (lambda r: r.update(correlation={"residual": [[1, 0], [0, 1]]}), "correlation.residual"),
        (
            lambda r: r.update(quota=[{"profile": 1, "criterion": "speed", "high": 1}]),
            "quota[0].criterion",
        ),
        (
            lambda r: r.update(missing=[{"subjects": ["X1"], "profiles": [1]}]),
            "missing[0].subjects",
        ),
        # a line break in the pattern gave one ingest error per generated row (re-check)
        (lambda r: r["synth"].update(subject_format="S\n{:02d}"), "synth.subject_format"),
    ],
)
def test_bad_spec_names_the_key(mutate, key):
    raw = json.loads(json.dumps(BASE))
    mutate(raw)
    with pytest.raises(InputError, match=re.escape(f"key '{key}'")):
        parse_spec(raw, source="x.toml")


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda r: r["criteria"]["sportiness"]["effects"].update(max_acceleration=[0.0, 1.0]),
            "expected 3 values",
        ),
        (
            lambda r: r["criteria"]["sportiness"]["effects"].update(app=[0.0, 1.0, 2.0]),
            "expected a factor",
        ),
        (
            lambda r: r["criteria"]["comfort"].update(thresholds=[1.5, 2.5, 3.5]),
            "expected 4 cut points",
        ),
        (lambda r: r["criteria"]["jerkiness"].update(slopes={"speed": 1.0}), "factor or covariate"),
        (
            lambda r: r.update(quota=[{"profile": 12, "criterion": "comfort", "high": 1}]),
            "profile 12",
        ),
        # a KeyError traceback in generate (fuzz review)
        (
            lambda r: r.update(missing=[{"subjects": ["S01"], "profiles": [1, 12]}]),
            r"missing\[0\].profiles: profile 12 is not a profile of the study",
        ),
    ],
)
def test_spec_inconsistent_with_study(study1, mutate, match):
    raw = json.loads(json.dumps(BASE))
    mutate(raw)
    with pytest.raises(PsychodriveError, match=match):
        generate(study1, parse_spec(raw))


def test_cli_synth_writes_through_ingest_and_is_idempotent(tmp_path, capsys):
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_to_toml(parse_spec(BASE)))
    assert _run(["synth", str(dst), "--spec", str(spec), "--seed", "11"]) == 0
    df = load_study(dst).load_responses()
    assert df["subject"].nunique() == 8 and len(df) == 8 * 27
    manifest = json.loads((dst / "manifest.json").read_text())
    assert manifest["files"][0]["file"] == "synth:spec.toml:seed=11"
    before = (dst / "responses.csv").read_bytes(), (dst / "manifest.json").read_bytes()
    assert _run(["synth", str(dst), "--spec", str(spec), "--seed", "11"]) == 0
    assert "already ingested" in capsys.readouterr().out
    assert ((dst / "responses.csv").read_bytes(), (dst / "manifest.json").read_bytes()) == before


def test_cli_synth_warns_about_a_constant_criterion(tmp_path, capsys):
    """A spec that leaves a criterion constant (here its intercept far above the scale)
    synthesised without a word; the analyses then failed on zero variance."""
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    raw = json.loads(json.dumps(BASE))
    raw["criteria"]["comfort"] = {"intercept": 40.0}
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_to_toml(parse_spec(raw)))
    assert _run(["synth", str(dst), "--spec", str(spec)]) == 0
    out = capsys.readouterr().out.replace("\n", " ")
    assert "every generated 'comfort' rating is 5" in out
    assert "sportiness" not in out.split("WARNING")[-1]
    ratings = load_study(dst).load_responses()
    assert set(ratings[ratings.criterion == "comfort"].rating) == {5}
    # all high but not constant: the dichotomised fit has no low rating (study 1 has
    # predictors); a regenerated set replaces by design and lists no replaced cells
    raw["criteria"]["comfort"] = {"intercept": 4.5, "thresholds": [-30.0, -20.0, -10.0, 4.5]}
    spec.write_text(spec_to_toml(parse_spec(raw)))
    assert _run(["synth", str(dst), "--spec", str(spec), "--seed", "4"]) == 0
    out = capsys.readouterr().out
    comfort = set(load_study(dst).load_responses().query("criterion == 'comfort'").rating)
    assert comfort <= {4, 5} and len(comfort) == 2, comfort
    assert "every generated 'comfort' rating is high (high = [4, 5])" in out
    assert "replaced" not in out


def test_cli_synth_bad_spec_exits_2_and_writes_nothing(tmp_path, capsys):
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    spec = tmp_path / "bad.toml"
    text = spec_to_toml(parse_spec(BASE))
    assert "residual_sd = 0.8" in text
    spec.write_text(text.replace("residual_sd = 0.8", "residual_sd = -1.0", 1))
    assert _run(["synth", str(dst), "--spec", str(spec)]) == 2
    assert "residual_sd" in capsys.readouterr().err
    assert not (dst / "responses.csv").exists() and not (dst / "manifest.json").exists()
    assert _run(["synth", str(dst), "--spec", str(tmp_path / "none.toml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_regenerating_with_fewer_subjects_is_refused(tmp_path):
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    raw = json.loads(json.dumps(BASE))
    spec = tmp_path / "s.toml"
    spec.write_text(spec_to_toml(parse_spec(raw)))
    synth_study(dst, spec)
    before = (dst / "responses.csv").read_bytes()
    raw["synth"]["subjects"] = 5
    spec.write_text(spec_to_toml(parse_spec(raw)))
    with pytest.raises(PsychodriveError, match="S06"):
        synth_study(dst, spec)
    assert (dst / "responses.csv").read_bytes() == before


_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 50),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.integers(-3, 9), max_size=5),
    st.lists(st.lists(st.floats(-2, 2), max_size=4), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(-2, 5), max_size=3),
)
_paths_in_spec = st.sampled_from(
    [
        ("synth", "subjects"),
        ("synth", "seed"),
        ("synth", "subject_format"),
        ("synth", "criteria"),
        ("criteria", "comfort"),
        ("criteria", "comfort", "intercept"),
        ("criteria", "comfort", "thresholds"),
        ("criteria", "comfort", "subject_sd"),
        ("criteria", "sportiness", "effects"),
        ("criteria", "sportiness", "effects", "max_acceleration"),
        ("criteria", "jerkiness", "slopes"),
        ("criteria", "jerkiness", "slopes", "mean_jerk"),
        ("criteria", "comfort", "random_slopes"),
        ("criteria", "comfort", "interaction"),
        ("criteria", "comfort", "profile_effects"),
        ("correlation",),
        ("correlation", "subject"),
        ("quota",),
        ("missing",),
        ("criteria",),
    ]
)


@settings(max_examples=300, deadline=None)
@given(path=_paths_in_spec, value=_values)
def test_any_malformed_spec_gives_input_error_not_a_crash(path, value):
    raw = json.loads(json.dumps(BASE))
    node = raw
    for k in path[:-1]:
        node = node.setdefault(k, {})
    node[path[-1]] = value
    try:
        spec = parse_spec(raw, source="fuzz.toml")
    except InputError as exc:
        assert "fuzz.toml" in str(exc)
    else:
        assert spec.subjects >= 2


def test_synth_refuses_non_synthetic_study(tmp_path):
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    toml = dst / "study.toml"
    toml.write_text(toml.read_text().replace("synthetic = true", "synthetic = false"))
    spec = tmp_path / "s.toml"
    spec.write_text(spec_to_toml(parse_spec(BASE)))
    with pytest.raises(PsychodriveError, match="synthetic = false"):
        synth_study(dst, spec)
    assert not (dst / "responses.csv").exists()


def test_synth_never_mixes_with_collected_data(tmp_path):
    from psychodrive.ingest import ingest_files

    dst = _copy_study(tmp_path, "study1_acc_jerk")
    q = tmp_path / "questionnaire.csv"
    q.write_text("subject,profile,criterion,rating\nP1,1,comfort,4\n")
    ingest_files(dst, [q])
    before = (dst / "responses.csv").read_bytes(), (dst / "manifest.json").read_bytes()
    spec = tmp_path / "s.toml"
    spec.write_text(spec_to_toml(parse_spec(BASE)))
    with pytest.raises(PsychodriveError, match="questionnaire.csv"):
        synth_study(dst, spec)
    assert ((dst / "responses.csv").read_bytes(), (dst / "manifest.json").read_bytes()) == before


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(2, 6),
    seed=st.integers(0, 2**31),
    shift=st.floats(-3, 3),
    sd=st.floats(0, 3),
    name=st.sampled_from(["study1_acc_jerk", "study2_response_time", "study3_engine_speed"]),
)
def test_generated_data_round_trip_through_ingest(tmp_path_factory, n, seed, shift, sd, name):
    """Any generated dataset passes ingest validation and is stored exactly as generated."""
    study = load_study(STUDIES / name)
    crits = list(study.criterion_names)
    raw = {
        "synth": {"subjects": n, "seed": seed, "criteria": crits},
        "criteria": {c: {"intercept": 3.0 + shift, "residual_sd": sd} for c in crits},
    }
    spec = parse_spec(raw)
    dst = _copy_study(tmp_path_factory.mktemp("rt"), name)
    path = dst.parent / "spec.toml"
    path.write_text(spec_to_toml(spec))
    synth_study(dst, path)
    stored = load_study(dst).load_responses()[["subject", "profile", "criterion", "rating"]]
    expected = generate(study, spec)
    key = ["subject", "profile", "criterion"]
    merged = expected.merge(stored, on=key, suffixes=("_gen", "_stored"), validate="one_to_one")
    assert len(merged) == len(expected) == len(stored) == n * len(study.profiles) * len(crits)
    assert (merged["rating_gen"] == merged["rating_stored"]).all()
    assert stored["rating"].between(study.scale.min, study.scale.max).all()


def test_regenerating_with_another_seed_lists_only_that_seed(tmp_path):
    """`synth --seed 5` replaced every rating, but the manifest then listed the bundled
    seed and seed 5 as merged sources (README walkthrough finding); no lock file is left
    in the study folder either."""
    name = BUNDLED[0]
    dst = _copy_study(tmp_path, name)
    synth_study(dst, STUDIES / name / "synth.toml")
    synth_study(dst, STUDIES / name / "synth.toml", seed=5)
    manifest = json.loads((dst / "manifest.json").read_text())
    assert [f["file"] for f in manifest["files"]] == ["synth:synth.toml:seed=5"]
    assert manifest["responses_sha256"] == sha256_file(dst / "responses.csv")
    names = sorted(p.name for p in dst.iterdir())
    assert names == ["manifest.json", "responses.csv", "study.toml"]  # no .ingest.lock


def test_cli_synth_names_the_spec_file_when_it_does_not_fit_the_study(tmp_path, capsys):
    """'criteria.sportiness.effects.max_acceleration: expected 3 values' named no file
    (bad-input audit)."""
    dst = _copy_study(tmp_path, "study1_acc_jerk")
    raw = json.loads(json.dumps(BASE))
    raw["criteria"]["sportiness"]["effects"]["max_acceleration"] = [0.0, 1.0]
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_to_toml(parse_spec(raw)))
    assert _run(["synth", str(dst), "--spec", str(spec)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{spec}: criteria.sportiness.effects.max_acceleration: expected 3 values" in err
