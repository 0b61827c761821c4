"""End to end: ``psychodrive pipeline`` on the bundled studies into a temporary folder.

The whole chain — questionnaires → statistics and EDTs → objectivation models →
simulated drive-offs scored subjectively and ecologically — must leave every report,
table and model file in place, mutually consistent, and the drive-off scoring must
have used the model the pipeline itself fitted on study 1 (issue 9).
"""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from _clirun import run_cli
from _paths import STUDIES
from psychodrive._io import sha256_file
from psychodrive.models import load_model
from psychodrive.study import find_studies, load_study

TABLES = ("descriptives", "normality", "sphericity", "anova", "manova", "pairwise", "edt")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    studies = root / "studies"
    shutil.copytree(STUDIES, studies)
    out = root / "reports"
    status = run_cli(["pipeline", "--studies", str(studies), "--out", str(out), "--quiet"])
    return status, studies, out


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src") and v:
                self.links.append(v)


def test_pipeline_succeeds_on_every_bundled_study(run):
    status, studies, out = run
    assert status == 0
    s = _summary(out)
    names = sorted(d.name for d in find_studies(studies))
    assert [st["name"] for st in s["studies"]] == names and len(names) >= 4
    assert s["failures"] == []
    assert all(st["ok"] for st in s["studies"])
    assert (out / "index.html").is_file()


def test_every_study_has_its_report_tables_and_model(run):
    _, studies, out = run
    s = {st["name"]: st for st in _summary(out)["studies"]}
    for d in find_studies(studies):
        study = load_study(d)
        sd = out / study.name
        assert (sd / "index.html").is_file(), study.name
        assert (sd / "results.json").is_file(), study.name
        for t in TABLES:
            df = pd.read_csv(sd / "tables" / f"{t}.csv")
            assert len(df.columns) > 1, (study.name, t)
        if s[study.name]["model"] is not None:
            path = out / s[study.name]["model"]
            m = load_model(path)
            assert m.study == study.name
            assert m.predictor_names == tuple(study.predictors)
            # the coefficient table of the analysis is the model file's
            coefs = pd.read_csv(sd / "tables" / "logistic.csv")
            for c in m.criteria:
                est = coefs[coefs["criterion"] == c.criterion].set_index("term")["estimate"]
                np.testing.assert_allclose(
                    [est["intercept"], *(est[p] for p in m.predictor_names)],
                    c.coefficients,
                    rtol=1e-8,
                )
    # study 1 is fitted and validated against its held-out profiles
    assert s["study1_acc_jerk"]["model"] == "study1_acc_jerk/models/objectivation.json"
    val = pd.read_csv(out / "study1_acc_jerk" / "tables" / "validation.csv")
    assert len(val) == 9  # 3 profiles x 3 criteria


def test_no_page_links_to_a_missing_file_and_nothing_external(run):
    _, _, out = run
    pages = sorted(out.rglob("*.html"))
    assert len(pages) >= 9
    for page in pages:
        text = page.read_text(encoding="utf-8")
        assert "http://" not in text.replace("http://www.w3.org", "")
        p = _Links()
        p.feed(text)
        for link in p.links:
            if link.startswith(("#", "data:")):
                continue
            target = (page.parent / link.split("#", 1)[0]).resolve()
            assert target.exists(), (page.relative_to(out), link)


def test_the_summary_links_every_report_and_both_scorings(run):
    _, _, out = run
    s = _summary(out)
    html = (out / "index.html").read_text(encoding="utf-8")
    for st in s["studies"]:
        assert f'href="{st["report"]}"' in html
    runs = s["scoring"]["runs"]
    assert s["scoring"]["status"] == "done"
    assert {"published", "study1_acc_jerk"} <= set(runs)
    for label, r in runs.items():
        assert r["ok"], (label, r["error"])
        assert f'href="{r["dir"]}/index.html"' in html
        assert (out / r["dir"] / "scores.csv").is_file()
        assert (out / r["dir"] / "index.html").is_file()
    # the summary sets the fitted study-1 model beside the published one, with the
    # scores.csv numbers of both (data-v holds the exact fractions)
    table = html.split('data-table="scores-study1_acc_jerk"', 1)[1].split("</table>", 1)[0]
    for label in ("study1_acc_jerk", "published"):
        csv = pd.read_csv(out / runs[label]["dir"] / "scores.csv")
        for c in ("p_sportiness", "p_comfort"):
            vals = re.findall(rf'data-col="{c}:{label}" data-v="([^"]+)"', table)
            np.testing.assert_allclose([float(v) for v in vals], csv[c], rtol=1e-8)


def test_scoring_used_the_model_the_pipeline_fitted(run):
    from driveoff_sim.score import join_scores, score_columns, simulate_driveoffs

    _, _, out = run
    model_path = out / "study1_acc_jerk" / "models" / "objectivation.json"
    fitted = load_model(model_path)
    got = pd.read_csv(out / "scoring" / "study1_acc_jerk" / "scores.csv")
    pub = pd.read_csv(out / "scoring" / "published" / "scores.csv")
    assert list(got.columns) == score_columns(fitted)
    assert list(pub.columns) == score_columns("published")
    assert len(got) == len(pub) == 10  # APP 10-50 %, with and without EM
    # same simulated drive-offs under both models
    for c in ("app_pct", "em", "max_acceleration_mps2", "mean_jerk_mps3", "heat_J", "fuel_g"):
        assert list(got[c]) == list(pub[c]), c
    # recompute: the fitted model's probabilities, not the published ones
    expect = join_scores(simulate_driveoffs(), fitted)
    for c in ("p_sportiness", "p_jerkiness", "p_comfort"):
        np.testing.assert_allclose(got[c], expect[c], rtol=1e-8)
    assert list(got["region"]) == list(expect["region"])
    diff = max(float(np.max(np.abs(got[c] - pub[c]))) for c in ("p_sportiness", "p_comfort"))
    assert diff > 1e-3  # the two models are different models
    # the page names that very file (relative link + SHA-256)
    page = (out / "scoring" / "study1_acc_jerk" / "index.html").read_text(encoding="utf-8")
    assert f'data-sha256="{sha256_file(model_path)}"' in page
    assert 'href="../../study1_acc_jerk/models/objectivation.json"' in page
    # and sets it beside the published model on the same drive-offs
    assert 'data-table="comparison"' in page


def test_every_report_links_back_to_the_summary_and_scorings_to_their_study(run):
    """Study and scoring pages had no way back to reports/index.html, and a scoring page
    did not link the study report its model came from (browser audit finding)."""
    _, _, out = run
    s = _summary(out)
    index = (out / "index.html").resolve()

    def up_links(page: Path) -> list[Path]:
        hrefs = re.findall(r'<a href="([^"]+)" data-link="up">', page.read_text("utf-8"))
        return [(page.parent / h).resolve() for h in hrefs]

    for st in s["studies"]:
        assert up_links(out / st["report"]) == [index], st["name"]
    for label, r in s["scoring"]["runs"].items():
        got = up_links(out / r["dir"] / "index.html")
        assert got[0] == index
        if label == "published":
            assert len(got) == 1
        else:
            assert got[1:] == [(out / label / "index.html").resolve()]
            assert got[1].is_file()
