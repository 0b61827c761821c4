"""Model-file schema, the loader's error messages, and the built-in published model."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED
from psychodrive._io import json_text
from psychodrive.errors import InputError
from psychodrive.models import (
    METRIC_COLUMNS,
    SCHEMA_VERSION,
    CriterionModel,
    ModelSet,
    Predictor,
    load_model,
    metric_column_for,
    model_from_dict,
    model_to_dict,
    save_model,
)

EQ = PUBLISHED["study1"]["logistic_models_eq_3_1_to_3_3"]


def published_doc() -> dict:
    return model_to_dict(load_model("published"))


def test_published_model_is_eqs_3_1_to_3_3():
    m = load_model("published")
    assert m.kind == "binary" and m.name == "published"
    assert m.predictor_names == ("mean_jerk", "max_acceleration")
    assert [p.column for p in m.predictors] == ["mean_jerk_mps3", "max_acceleration_mps2"]
    assert [p.unit for p in m.predictors] == ["m/s^3", "m/s^2"]
    assert m.criterion_names == tuple(PUBLISHED["study1"]["criteria"])
    for c in m.criteria:
        assert c.intercept == EQ[c.criterion]["intercept"]
        assert c.slopes == (EQ[c.criterion]["jerk"], EQ[c.criterion]["acc"])
        assert c.covariance is None and c.covariance_cluster is None  # not published
    assert m.n_rows == EQ["n_points"] == 207
    assert m.high == tuple(PUBLISHED["dichotomization"]["high_ratings"])
    assert m.predictors[0].range == tuple(PUBLISHED["study1"]["factors"]["mean_jerk_mps3"][::2])
    assert m.predictors[1].range == tuple(
        PUBLISHED["study1"]["factors"]["max_acceleration_mps2"][::2]
    )
    assert "3.1" in m.provenance and "null" in m.provenance


def test_predict_is_the_logistic_formula():
    m = load_model("published")
    rng = np.random.default_rng(0)
    j, a = rng.uniform(0, 25, 50), rng.uniform(0, 5, 50)
    got = m.predict(pd.DataFrame({"mean_jerk": j, "max_acceleration": a}))
    for c in ("sportiness", "jerkiness", "comfort"):
        z = EQ[c]["intercept"] + EQ[c]["jerk"] * j + EQ[c]["acc"] * a
        np.testing.assert_allclose(got[f"p_{c}"], 1 / (1 + np.exp(-z)), rtol=1e-13)
    # array input in predictor order gives the same
    np.testing.assert_allclose(m.predict(np.column_stack([j, a])).to_numpy(), got.to_numpy())


def test_predict_rows_uses_each_rows_criterion():
    m = load_model("published")
    rng = np.random.default_rng(1)
    crits = rng.choice(["sportiness", "jerkiness", "comfort"], 40)
    j, a = rng.uniform(0, 25, 40), rng.uniform(0, 5, 40)
    table = pd.DataFrame({"criterion": crits, "mean_jerk": j, "max_acceleration": a})
    table.index = table.index * 3 + 7  # not a range index: rows are matched by label
    z = [
        EQ[c]["intercept"] + EQ[c]["jerk"] * x + EQ[c]["acc"] * y
        for c, x, y in zip(crits, j, a, strict=True)
    ]
    np.testing.assert_allclose(m.predict_rows(table), 1 / (1 + np.exp(-np.array(z))), rtol=1e-13)


def test_metric_column_mapping():
    assert metric_column_for("max_acceleration") == "max_acceleration_mps2"
    assert metric_column_for("mean_jerk") == "mean_jerk_mps3"
    assert metric_column_for("response_time") == "response_time_ms"
    assert metric_column_for("engine_speed_flare") == "engine_speed_flare_rpm"
    assert metric_column_for("engine_speed_plateau") == "engine_speed_plateau_rpm"
    assert metric_column_for("app") == "app_pct"
    assert metric_column_for("something_else") == "something_else"
    assert len(set(METRIC_COLUMNS.values())) == len(METRIC_COLUMNS)


def _toy(kind="binary") -> ModelSet:
    cov = np.array([[2.0, 0.1, 0.2], [0.1, 0.5, 0.0], [0.2, 0.0, 0.3]])
    cuts = ((1, -2.0), (2, -1.0), (3, 0.5), (4, 2.0)) if kind == "ordinal" else None
    return ModelSet(
        name="toy",
        kind=kind,
        predictors=(
            Predictor("app", "%", "app_pct", (20.0, 60.0)),
            Predictor("response_time", "ms", "response_time_ms", (250.0, 850.0)),
        ),
        criteria=(
            CriterionModel("agility", -0.5, (0.03, -0.004), cov, 1.5 * cov, cuts, {"auc": 0.7}),
            CriterionModel("comfort", 1.0, (-0.01, 0.002), None, None, cuts, {}),
        ),
        study="study2_response_time",
        provenance="unit test",
        n_rows=243,
        n_subjects=27,
    )


@pytest.mark.parametrize("kind", ["binary", "ordinal"])
def test_save_load_round_trip(tmp_path, kind):
    m = _toy(kind)
    path = save_model(m, tmp_path / "sub" / "model.json")
    back = load_model(path)
    assert back.predictors == m.predictors
    assert back.criterion_names == m.criterion_names
    assert back.kind == kind and back.study == m.study and back.n_subjects == 27
    for a, b in zip(back.criteria, m.criteria, strict=True):
        assert a.coefficients.tolist() == b.coefficients.tolist()
        assert a.cutpoints == b.cutpoints
        if b.covariance is None:
            assert a.covariance is None
        else:
            np.testing.assert_array_equal(a.covariance, b.covariance)
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION
    assert doc["criteria"][0]["terms"] == ["intercept", "app", "response_time"]
    # a file re-saved by an editor that adds a byte-order mark (Notepad) still loads;
    # it was refused as "not a valid JSON model file" (re-check finding)
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert load_model(bom).criterion_names == m.criterion_names
    utf16 = tmp_path / "utf16.json"
    utf16.write_bytes(path.read_text().encode("utf-16"))
    with pytest.raises(InputError, match="utf16.json: not UTF-8 text .it looks like UTF-16"):
        load_model(utf16)


def _expect_error(doc, *fragments):
    with pytest.raises(InputError) as exc:
        model_from_dict(doc, where="bad.json")
    msg = str(exc.value)
    assert "bad.json" in msg
    for f in fragments:
        assert f in msg, msg


def test_bad_documents_name_the_key():
    d = published_doc()
    d["schema_version"] = 99
    _expect_error(d, "schema_version", "99")
    d = published_doc()
    del d["format"]
    _expect_error(d, "format")
    d = published_doc()
    d["criteria"][1]["coefficients"] = [1.0, 2.0]
    _expect_error(d, "criteria[1].coefficients", "3 numbers")
    d = published_doc()
    d["criteria"][0]["coefficients"][2] = "2.5"
    _expect_error(d, "criteria[0].coefficients[2]", "finite number")
    d = published_doc()
    d["criteria"][0]["terms"] = ["intercept", "max_acceleration", "mean_jerk"]
    _expect_error(d, "criteria[0].terms")
    d = published_doc()
    d["criteria"][2]["covariance"] = [[1, 2, 0], [0, 1, 0], [0, 0, 1]]
    _expect_error(d, "criteria[2].covariance", "symmetric")
    d = published_doc()
    d["predictors"][1]["range"] = [3.5, 2.5]
    _expect_error(d, "predictors[1].range", "min <= max")
    d = published_doc()
    d["dichotomization"]["high"] = [1, 2, 3, 4, 5]
    _expect_error(d, "dichotomization.high")
    d = published_doc()
    d["kind"] = "probit"
    _expect_error(d, "kind", "binary")
    d = published_doc()
    d["criteria"][0]["cutpoints"] = [[1, 0.0]]
    _expect_error(d, "criteria[0].cutpoints", "null for a binary model")
    d = published_doc()
    d["criteria"].append(copy.deepcopy(d["criteria"][0]))
    _expect_error(d, "criteria", "distinct criterion names")
    d = model_to_dict(_toy("ordinal"))
    d["criteria"][0]["cutpoints"] = [[1, 0.0], [2, -1.0]]
    _expect_error(d, "criteria[0].cutpoints", "strictly increasing")
    _expect_error([1, 2], "JSON object")
    d = published_doc()
    d["coefficents"] = []  # a typo of a key was accepted silently
    _expect_error(d, "unknown key 'coefficents'")
    d = published_doc()
    d["synthetic_data"] = "yes"
    _expect_error(d, "synthetic_data", "true or false")


def test_load_model_file_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist.*published"):
        load_model(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="bad.json: not a valid JSON"):
        load_model(bad)
    bad.write_text(json_text({"format": "psychodrive-objectivation-model", "schema_version": 1}))
    with pytest.raises(InputError, match="bad.json: key 'name'"):
        load_model(bad)


def test_save_refuses_invalid_model_and_writes_nothing(tmp_path):
    m = _toy()
    bad = ModelSet(**{**m.__dict__, "criteria": (CriterionModel("x", float("nan"), (0.0, 0.0)),)})
    with pytest.raises(InputError, match="coefficients"):
        save_model(bad, tmp_path / "m.json")
    assert not (tmp_path / "m.json").exists()


def _all_paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield (*prefix, k)
            yield from _all_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _all_paths(v, (*prefix, i))


PATHS = [p for p in _all_paths(published_doc()) if not (len(p) >= 3 and p[-2] == "fit")]


@settings(max_examples=150, deadline=None)
@given(
    path=st.sampled_from(PATHS),
    value=st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-5, 10),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=5),
        st.lists(st.integers(0, 5), max_size=4),
        st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
        st.just("__delete__"),
    ),
)
def test_any_corruption_is_an_input_error_or_a_valid_model(path, value):
    d = published_doc()
    parent = d
    for k in path[:-1]:
        parent = parent[k]
    if value == "__delete__" and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    try:
        m = model_from_dict(d, where="fuzz.json")
    except InputError as exc:
        assert "fuzz.json" in str(exc)
    else:
        # whatever was accepted must still predict probabilities
        p = m.predict(np.array([[5.0] * len(m.predictors)]))
        assert np.all((p.to_numpy() >= 0) & (p.to_numpy() <= 1))


def test_the_allowed_top_level_keys_are_the_ones_the_writer_emits():
    """The reader's list of top-level keys is a second copy of what model_to_dict writes;
    the two must not drift apart (a written key the reader rejected would make every
    saved model unreadable)."""
    from psychodrive.models import _TOP_KEYS

    for kind in ("binary", "ordinal"):
        assert set(model_to_dict(_toy(kind))) == set(_TOP_KEYS)


def test_the_allowed_predictor_and_criterion_keys_are_the_ones_the_writer_emits():
    from psychodrive.models import _CRITERION_KEYS, _PREDICTOR_KEYS

    for kind in ("binary", "ordinal"):
        doc = model_to_dict(_toy(kind))
        assert all(set(p) == set(_PREDICTOR_KEYS) for p in doc["predictors"])
        assert all(set(c) == set(_CRITERION_KEYS) for c in doc["criteria"])


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (
            lambda d: d["criteria"][0].update(slope_typo=1.0),
            "criteria[0].slope_typo': expected no such key",
        ),
        (
            lambda d: d["predictors"][1].update(units="m/s"),
            "predictors[1].units': expected no such key",
        ),
        (
            lambda d: d["criteria"][0].update(name="sport,iness"),
            "criteria[0].name': expected a name",
        ),
        (
            lambda d: d["criteria"][0].update(name="sport\niness"),
            "criteria[0].name': expected a name",
        ),
        (  # overflowed the linear predictor (RuntimeWarning, inf - inf)
            lambda d: d["criteria"][0].update(coefficients=[1e308, 1e308, 1e308]),
            "criteria[0].coefficients[0]': expected a logistic coefficient within ±1e+06",
        ),
    ],
)
def test_unknown_nested_keys_and_unusable_criterion_names_are_refused(tmp_path, mutate, needle):
    """Only top-level keys were checked; a criterion name with a comma or newline wrote a
    broken scores.csv header (bad-input audit)."""
    import json

    doc = model_to_dict(_toy())
    mutate(doc)
    f = tmp_path / "m.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=re.escape(needle)):
        load_model(f)


def test_a_folder_given_as_model_file_is_named_as_a_folder(tmp_path):
    """Vehicle-file review: `score --model DIR` said the model file 'does not exist'."""
    (tmp_path / "objectivation.json").write_text("{}")
    with pytest.raises(InputError, match=r"is a folder; it holds objectivation\.json"):
        load_model(str(tmp_path))
