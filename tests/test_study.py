"""Study definitions: the bundled studies load; schema errors name the key."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED, STUDIES
from psychodrive.errors import InputError, StudyDefinitionError
from psychodrive.study import find_studies, load_study, natural_key


def test_bundled_studies_match_the_published_designs():
    names = [p.name for p in find_studies(STUDIES)]
    assert names == [
        "study1_acc_jerk",
        "study1_validation",
        "study2_response_time",
        "study3_engine_speed",
    ]
    s1 = load_study(STUDIES / "study1_acc_jerk")
    assert s1.factor("max_acceleration").levels == tuple(
        PUBLISHED["study1"]["factors"]["max_acceleration_mps2"]
    )
    assert s1.factor("mean_jerk").levels == tuple(PUBLISHED["study1"]["factors"]["mean_jerk_mps3"])
    assert s1.criterion_names == tuple(PUBLISHED["study1"]["criteria"])
    # "drive-offs 3, 6 and 9" share the highest acceleration; 9 is the aggressive profile
    tab = s1.profile_table().set_index("profile")
    assert set(tab.loc[[3, 6, 9], "max_acceleration"]) == {3.5}
    assert tuple(tab.loc[9]) == (3.5, 9.0)
    s2 = load_study(STUDIES / "study2_response_time")
    t2 = s2.profile_table().set_index("profile")
    for app, ch in PUBLISHED["study2"]["app_characteristics_table_3_9"].items():
        rows = t2[t2["app"] == float(app)]
        assert (rows["max_acceleration"] == ch["max_acceleration_mps2"]).all()
        assert (rows["mean_jerk"] == ch["mean_jerk_mps3"]).all()
    assert list(t2.loc[[1, 2, 3], "response_time"]) == [250, 550, 850]  # Table 3.10 order
    s3 = load_study(STUDIES / "study3_engine_speed")
    assert s3.factor("engine_speed_flare").levels == tuple(
        float(x) for x in PUBLISHED["study3"]["factors"]["flare_rpm"]
    )
    v = load_study(STUDIES / "study1_validation")
    assert v.design == "profiles"
    got = {(p.levels["mean_jerk"], p.levels["max_acceleration"]) for p in v.profiles}
    want = {
        (p["mean_jerk_mps3"], p["max_acceleration_mps2"])
        for p in PUBLISHED["study1"]["table_3_8_validation"]["profiles"]
    }
    assert got == want
    assert all(load_study(p).synthetic for p in find_studies(STUDIES))


def _write(tmp_path: Path, text: str) -> Path:
    d = tmp_path / "s"
    d.mkdir(exist_ok=True)
    (d / "study.toml").write_text(text)
    return d


BASE = (STUDIES / "study1_acc_jerk" / "study.toml").read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("synthetic = true", "synthetic = 1"), "study.synthetic"),
        (
            lambda t: t.replace("levels = [2.5, 3.0, 3.5]", "levels = [3.0, 2.5, 3.5]"),
            r"factors\[0\].levels",
        ),
        (lambda t: t.replace("high = [4, 5]", "high = [4, 9]"), "scale.high"),
        # study CLI review: a traceback in the fit, then a fit that cannot be estimated
        (
            lambda t: t.replace(
                'predictors = ["mean_jerk", "max_acceleration"]',
                'predictors = ["mean_jerk", "mean_jerk"]',
            ),
            r"'objectivation.predictors': 'mean_jerk' is listed more than once",
        ),
        (
            lambda t: t.replace("high = [4, 5]", "high = [1, 2, 3, 4, 5]"),
            r"counts every rating of 1..5 as high",
        ),
        (
            lambda t: t.replace('name = "study1_acc_jerk"', 'name = "s' + "x" * 299 + '"'),
            r"'study.name': a name of 300 characters; expected at most 64",
        ),
        (
            lambda t: t.replace("id = 5\n", "id = 5\napp = 10.0\n", 1).replace(
                'predictors = ["mean_jerk", "max_acceleration"]',
                'predictors = ["mean_jerk", "app"]',
            ),
            r"covariate 'app' \(an objectivation predictor\) is missing on profile\(s\) 1, 2, 3",
        ),
        (lambda t: t.replace('name = "study1_acc_jerk"', 'name = "Study 1"'), "study.name"),
        (lambda t: t.replace("alpha = 0.05", "alpha = 5"), "study.alpha"),
        # "File name too long" without the key (fuzz review)
        (
            lambda t: t.replace(
                'validation = "study1_validation"', 'validation = "' + "v" * 300 + '"'
            ),
            r"'study.validation': 'v+' is not a folder name",
        ),
        # the limit is in bytes: 200 x "ü" is 400 (diff review)
        (
            lambda t: t.replace(
                'validation = "study1_validation"', 'validation = "' + "ü" * 200 + '"'
            ),
            r"'study.validation': 'ü+' is not a folder name",
        ),
        # a repeated placeholder made the column regex fail to compile (fuzz review)
        (
            lambda t: t.replace(
                'pattern = "{criterion}_{profile}"', 'pattern = "{criterion}_{criterion}_{profile}"'
            ),
            r"'ingest.pattern'.*once each",
        ),
        (lambda t: t + "\n[bogus]\nx = 1\n", "bogus"),
        (
            lambda t: t.replace(
                'predictors = ["mean_jerk", "max_acceleration"]', 'predictors = ["apps"]'
            ),
            "objectivation.predictors",
        ),
        (
            lambda t: t.replace(
                "id = 9\nmax_acceleration = 3.5\nmean_jerk = 9.0",
                "id = 9\nmax_acceleration = 3.0\nmean_jerk = 9.0",
            ),
            r"cell \(max_acceleration=3, mean_jerk=9\) is duplicated by profiles \[8, 9\]; cell \(max_acceleration=3.5, mean_jerk=9\) is missing",
        ),
        (
            lambda t: t.replace("id = 9\nmax_acceleration = 3.5", "id = 8\nmax_acceleration = 3.5"),
            r"duplicate profile id\(s\) \[8\]",
        ),
        (
            lambda t: t.replace("id = 2\nmax_acceleration = 3.0", "id = 2\nmax_acceleration = 3.1"),
            r"profiles\[1\].max_acceleration.*not a level",
        ),
        (
            lambda t: t.replace(
                'aliases = ["Komfort", "komfortabel"]', 'aliases = ["Sportlichkeit"]'
            ),
            "used by both",
        ),
        (lambda t: t + "\n[study]\n", "not valid TOML"),
        (
            lambda t: t.replace(
                'predictors = ["mean_jerk", "max_acceleration"]', "predictors = [[], 1]"
            ),
            "'objectivation.predictors': expected a list of names",
        ),
        (
            lambda t: t.replace("missing_codes = [", "missing_codes = [[1], "),
            "'ingest.missing_codes': expected a list of strings or integers",
        ),
        (  # a valid rating declared a missing code blanked every 3 (bad-input audit)
            lambda t: t.replace("missing_codes = [", 'missing_codes = ["3", '),
            r"ingest.missing_codes.*'3' lies inside the rating scale 1..5",
        ),
        (  # max = 10000 hung the report, 1e9 exhausted memory (bad-input audit)
            lambda t: t.replace("max = 5", "max = 10000"),
            r"scale.max.*at most 201 points",
        ),
        (  # a path was accepted as the sibling's name (bad-input audit)
            lambda t: t.replace('validation = "study1_validation"', 'validation = "../../etc"'),
            r"study.validation.*is not a folder name",
        ),
        (  # the study named itself as its validation (re-check finding)
            lambda t: t.replace('validation = "study1_validation"', 'validation = "s"'),
            r"study.validation.*is this study's own folder",
        ),
        # typos in four sections were ignored: the aliases never matched at ingest, the
        # models were silently dropped (walkthrough review)
        (
            lambda t: t.replace('aliases = ["Sportlichkeit"', 'alias = ["Sportlichkeit"'),
            r"criteria\[0\].alias': unknown key \(did you mean 'aliases'\?\)",
        ),
        (
            lambda t: t.replace("levels = [", "level = [", 1),
            r"factors\[0\].level': unknown key \(did you mean 'levels'\?\)",
        ),
        (
            lambda t: t.replace("high = [4, 5]", "high = [4, 5]\nhihg = [3]"),
            r"scale.hihg': unknown key",
        ),
        (
            lambda t: t.replace("predictors = [", "predictor = ["),
            r"objectivation.predictor': unknown key \(did you mean 'predictors'\?\)",
        ),
        (
            lambda t: t.replace("title = ", "titel = ", 1),
            r"study.titel': unknown key \(did you mean 'title'",
        ),
        (
            lambda t: t + "\n[objectivaton]\n",
            r"unknown top-level key \(did you mean 'objectivation'",
        ),
        (  # a stray key on one profile became a one-profile covariate
            lambda t: t.replace("id = 2\n", "id = 2\nmean_jerks = 5.0\n"),
            r"covariate 'mean_jerks' is given on profile\(s\) 2 only \(1 of 9\).*did you mean "
            r"the factor 'mean_jerk'",
        ),
    ],
)
def test_schema_errors_name_the_key(tmp_path, edit, message):
    text = edit(BASE)
    assert text != BASE
    with pytest.raises(StudyDefinitionError, match=message) as err:
        load_study(_write(tmp_path, text))
    assert "study.toml" in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(StudyDefinitionError, match="no study definition"):
        load_study(tmp_path)


def test_a_file_or_a_missing_folder_given_as_the_study_is_named(tmp_path):
    """`ingest answers.csv ...` (a file where the study folder belongs) said
    "answers.csv/study.toml: no study definition found" (bad-input audit)."""
    f = tmp_path / "answers.csv"
    f.write_text("subject,profile,criterion,rating\n")
    with pytest.raises(
        StudyDefinitionError, match="answers.csv: is a file; expected a study folder"
    ):
        load_study(f)
    with pytest.raises(StudyDefinitionError, match="nope: no such study folder"):
        load_study(tmp_path / "nope")


def test_natural_sort():
    assert sorted(["s10", "s2", "s1", "a"], key=natural_key) == ["a", "s1", "s2", "s10"]


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            ",sportiness,3,",
            ",sportiness,7,",
            r"row \d+, column 'rating': 7 is outside the scale 1..5",
        ),
        (
            ",sportiness,3,",
            ",sportiness,2.5,",
            r"row \d+, column 'rating': '2.5' is not an integer in 1..5",
        ),
        # inf crashed with OverflowError (round(inf); diff review), 1e300 printed 301 digits
        (",sportiness,3,", ",sportiness,inf,", r"'inf' is not an integer in 1..5"),
        (",sportiness,3,", ",sportiness,1e300,", r"1e\+300 is outside the scale 1..5"),
        (
            ",sportiness,3,",
            ",sportiness,gut,",
            r"row \d+, column 'rating': 'gut' is not an integer",
        ),
        (",sportiness,3,", ",speed,3,", r"column 'criterion': unknown criterion 'speed'"),
    ],
)
def test_hand_edited_responses_are_refused(tmp_path, old, new, message):
    import shutil

    from psychodrive.errors import InputError

    d = tmp_path / "s"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    text = (d / "responses.csv").read_text()
    assert old in text
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if old in ln)
    lines[k] = lines[k].replace(old, new, 1)
    (d / "responses.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=message) as err:
        load_study(d).load_responses()
    assert f"row {k + 1}," in str(err.value) and "responses.csv" in str(err.value)
    # a blank line above it: the message still names the file line (review: it said k)
    lines.insert(1, "")
    (d / "responses.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=message) as err:
        load_study(d).load_responses()
    assert f"row {k + 2}," in str(err.value)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # a field too many shifted pandas' columns: ~30 wrong messages ("'2.5' is not an
        # integer", cells "stored more than once"; fuzz review)
        (lambda ln: ln + ",1", r"row 5: 7 fields, but the header \(row 1\) names 6 columns"),
        # an emptied subject cell was analysed as a subject '' (exit 0)
        (lambda ln: ln[ln.index(",") :], r"row 5, column 'subject': empty subject ID"),
    ],
)
def test_a_hand_edited_row_is_named_by_its_file_line(tmp_path, edit, message):
    import shutil

    d = tmp_path / "s"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    lines = (d / "responses.csv").read_text().splitlines()
    lines[4] = edit(lines[4])
    (d / "responses.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=message):
        load_study(d).load_responses()


def test_cli_reports_os_errors_with_exit_2(tmp_path, capsys):
    from psychodrive.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SystemExit) as e:
        main(["analyze", str(STUDIES / "study1_acc_jerk"), "--out", str(blocker / "sub")])
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_prepare_rm_refuses_an_empty_table():
    from psychodrive.errors import InputError
    from psychodrive.stats import prepare_rm

    s1 = load_study(STUDIES / "study1_acc_jerk")
    with pytest.raises(InputError, match="no ratings"):
        prepare_rm(s1.empty_responses(), within=s1.factor_names)


# --------------------------------------------------------------------------- property test


def _to_toml(data: dict) -> str:
    """Minimal TOML writer for study files: tables and arrays of tables of plain values
    (values written by the synth spec writer)."""
    from psychodrive.synth import _toml_value as _toml_scalar

    out: list[str] = []
    for key, val in data.items():
        if isinstance(val, dict):
            out.append(f"[{key}]")
            out += [f"{k} = {_toml_scalar(v)}" for k, v in val.items()]
        elif isinstance(val, list) and val and all(isinstance(x, dict) for x in val):
            for item in val:
                out.append(f"[[{key}]]")
                out += [f"{k} = {_toml_scalar(v)}" for k, v in item.items()]
        else:
            out.insert(0, f"{key} = {_toml_scalar(val)}")
    return "\n".join(out) + "\n"


_VALUES = st.one_of(
    st.none(),  # None = delete the key
    st.booleans(),
    st.integers(-3, 12),
    st.floats(-10, 10, allow_nan=False),
    st.text(alphabet="abc _-/äx1", max_size=6),
    st.lists(st.integers(-2, 6), max_size=4),
    st.lists(st.floats(-5, 5, allow_nan=False), max_size=4),
    st.just({}),
)


@pytest.mark.parametrize("study", [p.name for p in find_studies(STUDIES)])
@settings(max_examples=100, deadline=None)
@given(rnd=st.randoms(use_true_random=False), value=_VALUES, n_edits=st.integers(1, 3))
def test_mutated_study_files_load_or_name_file_and_key(
    tmp_path_factory, study, rnd, value, n_edits
):
    """Any single-key corruption of a study file either still loads or raises a
    StudyDefinitionError naming the file; never another exception."""
    import copy
    import tomllib

    base = tomllib.loads((STUDIES / study / "study.toml").read_text("utf-8"))
    data = copy.deepcopy(base)
    for _ in range(n_edits):
        node = data
        path = []
        while True:
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            if not keys:
                break
            k = rnd.choice(keys)
            path.append(k)
            child = node[k]
            if isinstance(child, (dict, list)) and child and rnd.random() < 0.7:
                node = child
                continue
            if value is None and isinstance(node, dict):
                del node[k]
            elif value is None:
                node.pop(k)
            else:
                node[k] = copy.deepcopy(value)  # a fresh copy: no shared or cyclic lists
            break
    d = tmp_path_factory.mktemp("s")
    (d / "study.toml").write_text(_to_toml(data), encoding="utf-8")
    try:
        load_study(d)
    except StudyDefinitionError as exc:
        assert str(d / "study.toml") in str(exc)


def test_a_cell_stored_twice_is_refused_by_every_reader(tmp_path):
    """A responses.csv edited to hold one cell twice: ingest kept one rating silently and fit
    used 207 of 208 rows, while analyze refused it (re-check finding)."""
    import shutil

    from _paths import STUDIES

    d = tmp_path / "s1"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    lines = (d / "responses.csv").read_text().splitlines(keepends=True)
    first = lines[1].split(",")
    first[3] = "1" if first[3] != "1" else "2"
    lines.insert(8, ",".join(first))
    (d / "responses.csv").write_text("".join(lines))
    with pytest.raises(
        InputError,
        match=r"rows 2, 9: subject 'S01', profile 1, criterion 'sportiness' is stored more than once",
    ):
        load_study(d).load_responses()


def test_a_validation_link_to_the_study_itself_is_refused(tmp_path):
    """validation = "s1alias" with s1alias -> s1 loaded, and the study validated its own
    models on its own subjects (review finding)."""
    d = _write(tmp_path, BASE.replace('validation = "study1_validation"', 'validation = "alias"'))
    (tmp_path / "alias").symlink_to(d, target_is_directory=True)
    with pytest.raises(StudyDefinitionError, match="is this study's own folder"):
        load_study(d)


def test_default_missing_codes_inside_a_bipolar_scale_are_ratings(tmp_path):
    """The default codes "-9", "-1" would blank every -1 of a -3..3 scale: without an
    explicit missing_codes they are dropped from the codes where the scale holds them."""
    import re as _re

    text = _re.sub(r"missing_codes = \[[^\]]*\]\n", "", BASE)
    text = text.replace("min = 1", "min = -3").replace("max = 5", "max = 3")
    text = text.replace("high = [4, 5]", "high = [2, 3]")
    assert "missing_codes" not in text
    st = load_study(_write(tmp_path, text))
    assert st.ingest.missing_codes == ("", "-9")


def test_a_stale_factor_column_is_named_and_the_analysis_follows_study_toml(tmp_path):
    """Review: a hand-edited max_acceleration of 9.9 on profile 1 in responses.csv was
    accepted silently (the analysis uses study.toml's levels)."""
    import shutil

    import pandas as pd

    from psychodrive.analysis import analyze_study

    d = tmp_path / "s"
    shutil.copytree(STUDIES / "study1_acc_jerk", d)
    shutil.copytree(STUDIES / "study1_validation", tmp_path / "study1_validation")
    clean = analyze_study(load_study(d))
    assert not any("holds" in w for w in clean.metadata["warnings"])
    lines = (d / "responses.csv").read_text().splitlines()
    head = lines[0].split(",")
    k = head.index("max_acceleration")
    edited = 0
    for i, ln in enumerate(lines[1:], 1):
        cells = ln.split(",")
        if cells[1] == "1":
            cells[k] = "9.9"
            lines[i] = ",".join(cells)
            edited += 1
    (d / "responses.csv").write_text("\n".join(lines) + "\n")
    res = analyze_study(load_study(d))
    msg = [w for w in res.metadata["warnings"] if "column 'max_acceleration' holds 9.9" in w]
    assert len(msg) == 1 and "profile 1 where" in msg[0] and f"({edited} row(s))" in msg[0]
    pd.testing.assert_frame_equal(res.anova, clean.anova)  # study.toml's levels are used
    # ... and the report page shows the analysis's warnings (they were on stderr only)
    from psychodrive.analysis import run_analyze

    run_analyze(d, tmp_path / "r")
    page = (tmp_path / "r" / "index.html").read_text()
    assert "Warnings of the analysis" in page and "holds 9.9 for profile 1" in page
