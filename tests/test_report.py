"""Study reports: content parsed back from the HTML equals the result tables; self-contained page."""

from __future__ import annotations

import base64
import dataclasses
import re
import shutil
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _paths import STUDIES
from psychodrive import apa, objectivation, report
from psychodrive.analysis import analyze_study, run_analyze
from psychodrive.study import load_study
from psychodrive.validation import validate_study


class _Page(HTMLParser):
    """Collects tables (cells with data-col / data-v / text), sections, images and links."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tables: dict[str, list[dict[str, tuple[str, str | None]]]] = {}
        self.sections: list[str] = []
        self.h2: list[str] = []
        self.images: list[dict[str, str]] = []
        self.figures: list[str] = []
        self.tags: list[tuple[str, dict]] = []
        self.text_parts: list[str] = []
        self._table: str | None = None
        self._row: dict | None = None
        self._cell: tuple[str, str | None] | None = None
        self._cell_text: list[str] = []
        self._in_h2 = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table" and "data-table" in a:
            self._table = a["data-table"]
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self._row = {}
        elif tag == "td" and self._row is not None:
            self._cell = (a.get("data-col", ""), a.get("data-v"))
            self._cell_text = []
        elif tag == "section" and "data-section" in a:
            self.sections.append(a["data-section"])
        elif tag == "h2":
            self._in_h2 = True
            self.h2.append("")
        elif tag == "img":
            self.images.append(a)
        elif tag == "figure" and "data-figure" in a:
            self.figures.append(a["data-figure"])

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            col, v = self._cell
            self._row[col] = ("".join(self._cell_text).strip(), v)
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._row:
                self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None
        elif tag == "h2":
            self._in_h2 = False

    def handle_data(self, data):
        self.text_parts.append(data)
        if self._cell is not None:
            self._cell_text.append(data)
        if self._in_h2:
            self.h2[-1] += data

    @property
    def text(self) -> str:
        return "".join(self.text_parts)


def _parse(html_text: str) -> _Page:
    page = _Page()
    page.feed(html_text)
    return page


@pytest.fixture(scope="module")
def study1():
    study = load_study(STUDIES / "study1_acc_jerk")
    result = analyze_study(study)
    fit = objectivation.fit_study(study)
    result = dataclasses.replace(
        result, extra={"logistic": fit.coefficients, "logistic_fit": fit.statistics}
    )
    val = validate_study(fit.model, load_study(STUDIES / "study1_validation"))
    rep = report.build_study_report(result, study, model=fit.model, validation=val)
    return study, result, fit, val, rep, _parse(report.render_html(rep))


def _num(text: str) -> float:
    return float(text.replace("−", "-").replace("%", "").strip())


def test_every_expected_section_is_present(study1):
    study, result, *_, page = study1
    expected = [
        "design",
        "descriptives",
        "normality",
        "sphericity",
        "manova",
        "anova",
        "pairwise",
        "edt",
        "objectivation",
        "validation",
        "files",
    ]
    assert page.sections == expected
    assert page.h2 == [report.SECTION_TITLES[s] for s in expected]


def test_anova_cells_are_the_result_numbers(study1):
    _, result, *_, page = study1
    rows = page.tables["anova"]
    assert len(rows) == len(result.anova) == 9
    for row, (_, r) in zip(rows, result.anova.iterrows(), strict=True):
        text_F, v_F = row["F"]
        assert v_F == f"{r['F']:.10g}"
        assert abs(_num(text_F) - r["F"]) <= 0.005 + 1e-12
        assert row["p"][0] == apa.fmt_p_bare(r["p"])
        assert abs(float(row["partial_eta_sq"][1]) - r["partial_eta_sq"]) <= 1e-9 * max(
            1, r["partial_eta_sq"]
        )
        assert row["df1"][0] == apa.fmt_df(r["df1"])


def test_anova_rows_give_the_df_of_the_reported_correction():
    """Rows reported Greenhouse-Geisser / Huynh-Feldt showed only the uncorrected df (an SPSS
    user reads the corrected df off the table; browser audit finding). Study 3 has both."""
    from psychodrive.analysis import analyze_study

    study = load_study(STUDIES / "study3_engine_speed")
    result = analyze_study(study)
    page = _parse(report.render_html(report.build_study_report(result, study)))
    sph = result.sphericity.set_index(["criterion", "effect"])
    rows = page.tables["anova"]
    kinds = set()
    for row, (_, r) in zip(rows, result.anova.iterrows(), strict=True):
        s = sph.loc[(r["criterion"], r["effect"])]
        corr = apa.sphericity_correction(s["p"], s["eps_gg"], alpha=study.alpha)
        kinds.add(corr)
        eps = {"none": 1.0, "gg": r["eps_gg"], "hf": r["eps_hf"]}[corr]
        assert float(row["df1_reported"][1]) == pytest.approx(r["df1"] * eps, rel=1e-9)
        assert float(row["df2_reported"][1]) == pytest.approx(r["df2"] * eps, rel=1e-9)
        # the same df as the APA sentence, e.g. F(1.65, 43.00)
        sentence = apa.anova_sentence(r, corr)
        assert f"({row['df1_reported'][0]}, {row['df2_reported'][0]})" in sentence
        assert row["correction"][0] in ("sphericity assumed", "Greenhouse–Geisser", "Huynh–Feldt")
    assert len(kinds) >= 2  # corrected and uncorrected rows


def test_descriptive_means_parse_back(study1):
    _, result, *_, page = study1
    rows = page.tables["descriptives"]
    assert len(rows) == 27
    got = {
        (row["criterion"][0].lower(), int(row["profile"][0])): _num(row["mean"][0]) for row in rows
    }
    for _, r in result.descriptives.iterrows():
        assert abs(got[(r["criterion"], int(r["profile"]))] - r["mean"]) <= 0.005 + 1e-12


def test_manova_wilks_highlighted_and_sentences(study1):
    _, result, *_, page = study1
    wilks = result.manova[result.manova["statistic"] == "wilks"]
    for _, r in wilks.iterrows():
        # the lead box prints the APA sentence of every Wilks test
        assert apa.manova_sentence(r) in page.text
    rows = page.tables["manova"]
    assert len(rows) == 12
    assert sum(1 for row in rows if row["statistic"][0] == "Wilks' lambda") == 3


def test_anova_sentence_uses_the_sphericity_rule(study1):
    study, result, *_, page = study1
    sph = result.sphericity.set_index(["criterion", "effect"])
    for _, r in result.anova.iterrows():
        s = sph.loc[(r["criterion"], r["effect"])]
        corr = apa.sphericity_correction(s["p"], s["eps_gg"], alpha=study.alpha)
        assert apa.anova_sentence(r, corr) in page.text


def test_region_a_text_says_how_much_of_it_is_extrapolated(study1):
    """The region-A sentence gave its span over the plotted box (jerk 1.00-6.26 m/s^3),
    which is mostly outside the fitted range (jerk 5-9 m/s^3; browser audit finding)."""
    from psychodrive import regions

    *_, fit, _val, _rep, page = study1
    m = fit.model
    box = regions.region_a(m)
    fitted = {p.name: tuple(p.range) for p in m.predictors}
    inner = regions.region_a(m, fitted)
    assert box.exists and inner.exists and inner.area < 0.5 * box.area
    # the fitted-range part lies inside the fitted range and inside the box's part
    for n, (lo, hi) in inner.ranges.items():
        assert fitted[n][0] - 1e-9 <= lo <= hi <= fitted[n][1] + 1e-9
        assert box.ranges[n][0] - 1e-9 <= lo and hi <= box.ranges[n][1] + 1e-9
    lo, hi = inner.ranges["mean_jerk"]
    assert f"Mean jerk {apa.fmt_num(lo)}–{apa.fmt_num(hi)}" in page.text
    share = 100.0 - 100.0 * inner.area / box.area
    assert f"the rest ({share:.0f} % of its area in the box) is extrapolated" in page.text


def test_edt_bounds_are_printed_like_the_levels(study1):
    """EDT bounds were printed with three decimals ("600.000" rpm, "20.000" %; browser
    audit finding); they are level spans and print like the levels."""
    _, result, *_, page = study1
    rows = page.tables["edt"]
    shown = 0
    for row in rows:
        for key in ("edt_lower", "edt_upper"):
            txt, raw = row[key]
            if raw not in ("", "nan", None):
                assert txt == apa.fmt_level(float(raw), missing="–")
                assert not txt.endswith(".000")
                shown += 1
    assert shown >= 4


def test_edt_table_matches_result_regions(study1):
    _, result, *_, page = study1
    rows = page.tables["edt"]
    shown = {row["text"][1] for row in rows}
    assert shown == set(result.edt["text"])
    # every region of the result is covered by exactly one displayed span
    spans = [tuple(float(x) for x in row["region"][1].split("..")) for row in rows]
    for _, r in result.edt.iterrows():
        inside = [
            s for s in spans if s[0] <= r["region_low"] + 1e-9 and r["region_high"] <= s[1] + 1e-9
        ]
        assert inside, r


def test_logistic_and_validation_numbers(study1):
    _, _, fit, val, _, page = study1
    rows = page.tables["logistic"]
    assert len(rows) == len(fit.coefficients)
    for row, (_, r) in zip(rows, fit.coefficients.iterrows(), strict=True):
        assert row["estimate"][1] == f"{r['estimate']:.10g}"
        assert abs(_num(row["estimate"][0]) - r["estimate"]) <= 0.0005 + 1e-12
        # every term's odds ratio, the intercept's too (SPSS's Exp(B); its cell was "–"
        # with data-v "–" while tables/logistic.csv holds the value, review)
        assert row["odds_ratio"][1] == f"{r['odds_ratio']:.10g}"
    vrows = page.tables["validation"]
    assert len(vrows) == len(val)
    for row, (_, r) in zip(vrows, val.iterrows(), strict=True):
        assert abs(_num(row["p_model"][0]) - 100 * r["p_model"]) <= 0.05 + 1e-9
        assert row["within_ci"][1] == ("true" if r["within_ci"] else "false")


def test_logistic_sentences_give_each_estimate_its_own_interval(study1):
    """The odds ratio is followed by its own interval (tables/logistic.csv's
    odds_ratio_ci_low/high), b by b's (review: b's interval stood after the OR, so comfort
    read "OR = 0.612, 95% CI [−0.652, −0.329]", a negative interval of an odds ratio)."""
    _, _, fit, _, _, page = study1
    text = " ".join(page.text.split())
    checked = 0
    for _, r in fit.coefficients.iterrows():
        b_ci = f"95% CI [{apa.fmt_sig(r['ci_low'])}, {apa.fmt_sig(r['ci_high'])}]"
        assert f"b = {apa.fmt_sig(r['estimate'])}, {b_ci}" in text
        if r["term"] != "intercept":
            lo, hi = apa.fmt_sig(r["odds_ratio_ci_low"]), apa.fmt_sig(r["odds_ratio_ci_high"])
            assert f"OR = {apa.fmt_sig(r['odds_ratio'])}, 95% CI [{lo}, {hi}]" in text
            assert r["odds_ratio_ci_low"] > 0.0
            checked += 1
    assert checked >= 4


def test_pairwise_intervals_are_labelled_with_the_study_s_level(tmp_path):
    """The pairwise table holds 1 − α intervals: at α = .01 the page says 99 % (it said
    95 % whatever α was, review)."""
    dst = tmp_path / "study2_response_time"
    shutil.copytree(STUDIES / "study2_response_time", dst)
    toml = dst / "study.toml"
    toml.write_text(toml.read_text().replace("alpha = 0.05", "alpha = 0.01"))
    study = load_study(dst)
    result = analyze_study(study)
    page = _parse(report.render_html(report.build_study_report(result, study, figures=False)))
    text = " ".join(page.text.split())
    assert "Bonferroni-adjusted 99 % confidence interval" in text
    assert "99% CI [" in text and "95% CI [" not in text
    pw = result.pairwise.iloc[0]
    assert f"99% CI [{apa.fmt_num(pw['ci_low'])}, {apa.fmt_num(pw['ci_high'])}]" in text


def test_manifest_hash_cell_carries_the_full_hash(study1):
    """Pages review: the sha256 cell's data-v held the 16-character prefix and "…", not
    the hash of manifest.json; the cell shows the prefix, data-v the full hash."""
    import json

    study, *_, page = study1
    files = json.loads((study.path / "manifest.json").read_text(encoding="utf-8"))["files"]
    rows = next(t for t in page.tables.values() if t and "sha256" in t[0])
    assert len(rows) == len(files)
    for row, f in zip(rows, files, strict=True):
        text, v = row["sha256"]
        assert v == f["sha256"] and len(v) == 64 and text == v[:16] + "…"


def test_page_is_self_contained(study1):
    *_, rep, page = study1
    html_text = report.render_html(rep)
    assert "<script" not in html_text.lower()
    assert "<link" not in html_text.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html_text, re.I)
    assert "@import" not in html_text and "url(" not in html_text
    assert len(page.images) == len(rep.figures) == 8
    for img in page.images:
        assert img["src"].startswith("data:image/svg+xml;base64,")
        svg = base64.b64decode(img["src"].split(",", 1)[1])
        assert b"<svg" in svg[:2000]
        assert b"http://" not in svg.replace(b"http://www.w3.org/", b"").replace(
            b"http://purl.org/", b""
        ).replace(b"http://creativecommons.org/", b"")
        assert img["alt"]


def test_synthetic_notice_only_for_synthetic_studies(study1):
    study, result, fit, val, _, _ = study1
    assert (
        "Reconstructed data"
        in _parse(report.render_html(report.build_study_report(result, study, figures=False))).text
    )
    real = dataclasses.replace(study, synthetic=False)
    assert (
        "Reconstructed data"
        not in _parse(
            report.render_html(report.build_study_report(result, real, figures=False))
        ).text
    )


def test_figures_of_a_synthetic_study_say_so_on_their_own(study1, figure_texts):
    """The pages were labelled, the figure files linked from them (pasted into slides on
    their own) were not (README review): each figure of a synthetic study is stamped, a
    measured study's are not."""
    study, result, *_ = study1
    seen = figure_texts
    report.build_study_report(result, study)
    assert seen and all(report.SYNTHETIC_FIGURE_STAMP in texts for texts in seen)
    seen.clear()
    report.build_study_report(result, dataclasses.replace(study, synthetic=False))
    assert seen and not any(report.SYNTHETIC_FIGURE_STAMP in texts for texts in seen)


def test_profiles_design_has_only_design_and_descriptives():
    study = load_study(STUDIES / "study1_validation")
    result = analyze_study(study)
    html = report.render_html(report.build_study_report(result, study, figures=False))
    page = _parse(html)
    assert page.sections == ["design", "descriptives", "files"]
    assert len(page.tables["descriptives"]) == len(result.descriptives)
    # its footer claimed the MANOVA, EDTs and logistic models the page does not run
    footer = html.split("<footer", 1)[1]
    assert "MANOVA" not in footer and "Descriptive statistics" in footer


def test_run_analyze_writes_report_and_figures(tmp_path):
    out = tmp_path / "rep"
    run_analyze(STUDIES / "study3_engine_speed", out)
    page = _parse((out / "index.html").read_text(encoding="utf-8"))
    for name in page.figures:
        svg = (out / "figures" / f"{name}.svg").read_bytes()
        png = (out / "figures" / f"{name}.png").read_bytes()
        assert svg.lstrip().startswith(b"<?xml") and b"<svg" in svg
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"descriptives_sportiness", "pairwise_engine_speed_flare"} <= set(page.figures)
    # deterministic: a second run gives byte-identical page and figures
    first = {p.name: p.read_bytes() for p in (out / "figures").iterdir()}
    html1 = (out / "index.html").read_bytes()
    run_analyze(STUDIES / "study3_engine_speed", out)
    assert (out / "index.html").read_bytes() == html1
    assert {p.name: p.read_bytes() for p in (out / "figures").iterdir()} == first


def test_excluded_subject_is_listed_with_reason(tmp_path):
    src = STUDIES / "study2_response_time"
    dst = tmp_path / "study2_response_time"
    shutil.copytree(src, dst)
    resp = pd.read_csv(dst / "responses.csv", dtype=str, keep_default_na=False)
    victim = resp["subject"].iloc[0]
    resp.loc[resp.index[3], "rating"] = ""
    resp.to_csv(dst / "responses.csv", index=False, lineterminator="\n")
    study = load_study(dst)
    result = analyze_study(study)
    assert victim in result.excluded
    page = _parse(report.render_html(report.build_study_report(result, study, figures=False)))
    rows = page.tables["excluded"]
    assert [r["subject"][0] for r in rows] == list(result.excluded)
    assert rows[0]["reason"][0] == result.exclusion_reasons[victim]
    assert f"n = {result.n}" in page.text


def test_figures_label_every_axis_with_a_unit():
    import matplotlib.pyplot as plt

    from psychodrive import figures
    from psychodrive.models import load_model
    from psychodrive.regions import evaluate_grid, region_a

    study = load_study(STUDIES / "study1_acc_jerk")
    result = analyze_study(study)
    model = load_model("published")
    x, y = np.linspace(2, 10, 21), np.linspace(2, 4, 11)
    grid = evaluate_grid(model, {"max_acceleration": y, "mean_jerk": x})
    probs = {c: grid[f"p_{c}"].to_numpy().reshape(len(y), len(x)) for c in model.criterion_names}
    figs = [
        figures.descriptives_bars(
            result.descriptives,
            study.profile_table(),
            "comfort",
            factors=[(f.name, f.unit) for f in study.factors],
            scale=(1, 5),
            anchors=("uncomfortable", "comfortable"),
        ),
        figures.significance_matrix(
            result.pairwise, "mean_jerk", "m/s^3", (5, 7, 9), study.criterion_names
        ),
        figures.characteristic_maps(
            x, y, probs, x_label="Mean jerk [m/s³]", y_label="Max acceleration [m/s²]"
        ),
        figures.region_map(
            x,
            y,
            probs,
            region_a(model, {"mean_jerk": (2, 10), "max_acceleration": (2, 4)}).vertices,
            x_label="Mean jerk [m/s³]",
            y_label="Max acceleration [m/s²]",
        ),
    ]
    for fig in figs:
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                if label:
                    assert re.search(r"\[[^\]]+\]", label), label
            if ax.get_label() == "<colorbar>":
                continue
            assert ax.get_xlabel(), "every plot axis has an x label"
        plt.close(fig)


def test_pretty_units():
    from psychodrive.figures import axis_label, pretty_unit

    assert pretty_unit("m/s^2") == "m/s²"
    assert pretty_unit("m/s^3") == "m/s³"
    assert pretty_unit("s^-1") == "s⁻¹"
    assert axis_label("app", "%") == "APP [%]"
    assert axis_label("rating", "") == "Rating [–]"


def test_element_ids_are_unique_and_toc_targets_exist(study1):
    *_, page = study1
    ids = [a["id"] for _, a in page.tags if "id" in a]
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
    targets = [
        a["href"][1:] for t, a in page.tags if t == "a" and a.get("href", "").startswith("#")
    ]
    assert targets and set(targets) <= set(ids)


def test_not_estimable_manova_is_said_not_printed_as_nan(study1):
    study, result, *_ = study1
    mv = result.manova.copy()
    rows = mv["effect"] == mv["effect"].iloc[-1]
    mv.loc[rows, ["value", "F", "df2", "p", "partial_eta_sq"]] = float("nan")
    mv.loc[rows, "note"] = "not estimable: 12 transformed variables >= n"
    bad = dataclasses.replace(result, manova=mv)
    page = _parse(report.render_html(report.build_study_report(bad, study, figures=False)))
    assert not re.search(r"\bnan\b", " ".join(page.text_parts), re.I)
    assert "not estimable (too few subjects" in page.text
    shown = [r for r in page.tables["manova"] if r["note"][0]]
    assert len(shown) == 4 and all(r["F"][0] == "–" for r in shown)


@pytest.fixture(scope="module")
def study3():
    study = load_study(STUDIES / "study3_engine_speed")
    return study, analyze_study(study)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_non_finite_values_never_reach_the_page(study3, data):
    """Whatever cells are NaN/inf (constant data, not-estimable tests), the page says '–' or
    'not estimable' and renders; numbers that are finite still appear."""
    study, result = study3
    changed = {}
    for name in ("anova", "sphericity", "pairwise", "normality", "descriptives"):
        df = getattr(result, name).copy()
        num_cols = [c for c in df.columns if df[c].dtype.kind == "f"]
        mask = data.draw(
            st.lists(
                st.booleans(), min_size=len(df) * len(num_cols), max_size=len(df) * len(num_cols)
            )
        )
        vals = df[num_cols].to_numpy(copy=True)
        bad = np.array(mask, dtype=bool).reshape(vals.shape)
        vals[bad] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        df[num_cols] = vals
        changed[name] = df
    bad_result = dataclasses.replace(result, **changed)
    page = _parse(report.render_html(report.build_study_report(bad_result, study, figures=False)))
    words = " ".join(page.text_parts)
    assert not re.search(r"\b(nan|inf)\b", words, re.I)
    assert len(page.tables["anova"]) == len(result.anova)


def test_significance_matrix_prints_p_as_the_tables_do():
    """The matrix printed "p = 1" where the tables print ">.999", and "Δ −0.00" (browser
    audit finding): its cells use the tables' p format and no negative zero."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from psychodrive import figures

    rows = []
    for a, b, p, d in ((5, 7, 1.0, -0.001), (5, 9, 0.0004, 1.2), (7, 9, 0.0321, 0.5)):
        rows.append(
            {
                "criterion": "comfort",
                "factor": "mean_jerk",
                "level_a": a,
                "level_b": b,
                "mean_diff": d,
                "p_bonf": p,
                "p_unc": p,
            }
        )
    fig = figures.significance_matrix(
        pd.DataFrame(rows), "mean_jerk", "m/s^3", (5, 7, 9), ["comfort"]
    )
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    plt.close(fig)
    assert any(t.startswith("p >.999") for t in texts), texts
    assert any(t.startswith("p <.001") for t in texts)
    assert any(t.startswith("p = .032") for t in texts)
    assert not any("p = 1" in t or "−0.00" in t for t in texts), texts
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["p < .001", "p < .01", "p < .05", "n.s. (p ≥ .05)"]
    # the legend names the bins used: for alpha <= .01 they are scaled to alpha (the
    # legend said ".001/.01" for bins at .001/.005 at alpha = .01; visual review)
    fig = figures.significance_matrix(
        pd.DataFrame(rows), "mean_jerk", "m/s^3", (5, 7, 9), ["comfort"], alpha=0.01
    )
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    plt.close(fig)
    assert legend == ["p < .001", "p < .005", "p < .01", "n.s. (p ≥ .01)"]
    fig = figures.significance_matrix(  # tiny alpha: the labels were "p < " (review)
        pd.DataFrame(rows), "mean_jerk", "m/s^3", (5, 7, 9), ["comfort"], alpha=1e-6
    )
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    plt.close(fig)
    assert legend == ["p < .0000001", "p < .0000005", "p < .000001", "n.s. (p ≥ .000001)"]


def test_names_inside_sentences_keep_acronyms():
    from psychodrive import figures

    assert figures.lower_name("app") == "APP"
    assert figures.lower_name("response_time") == "response time"
    assert figures.lower_name("em_torque") == "EM torque"


@pytest.mark.parametrize(("lo", "hi", "n_ticks"), [(1, 5, 5), (-3, 3, 7), (0, 100, 11), (1, 7, 7)])
def test_rating_axis_of_long_and_bipolar_scales(lo, hi, n_ticks):
    """A 0..100 scale got 101 tick labels (10 000 hung the report); a -3..3 scale was cut
    at 0 (the axis started there)."""
    import matplotlib.pyplot as plt

    from psychodrive import figures

    study = load_study(STUDIES / "study1_acc_jerk")
    result = analyze_study(study)
    fig = figures.descriptives_bars(
        result.descriptives,
        study.profile_table(),
        "comfort",
        factors=[(f.name, f.unit) for f in study.factors],
        scale=(lo, hi),
        anchors=("uncomfortable", "comfortable"),
    )
    ax = fig.axes[0]
    ticks = ax.get_yticks()
    assert len(ticks) == n_ticks and ticks[0] == lo and ticks[-1] == hi
    assert ax.get_ylim()[0] == lo and ax.get_ylim()[1] > hi
    # bars rise from the scale's lowest point, or from a bipolar scale's 0
    base = 0 if lo <= 0 else lo
    bars = ax.patches[: len(result.descriptives.query("criterion == 'comfort'"))]
    means = result.descriptives.query("criterion == 'comfort'").sort_values("profile")["mean"]
    assert [b.get_y() for b in bars] == [base] * len(bars)
    np.testing.assert_allclose([b.get_y() + b.get_height() for b in bars], means)
    plt.close(fig)


def test_missing_cells_carry_the_csv_s_empty_value(study1):
    """Cells shown as "–" carried data-v="nan", which the notes call the exact (CSV) value;
    the CSV has an empty field there (visual review)."""
    _, result, *_, page = study1
    missing = [
        (txt, raw)
        for rows in page.tables.values()
        for row in rows
        for txt, raw in row.values()
        if txt == "–"
    ]
    assert missing  # study 1 has undefined cells (e.g. the EDTs of a non-significant pair)
    assert all(raw in ("", None) for _, raw in missing), [m for m in missing if m[1]][:3]
    assert any(raw == "" for _, raw in missing)
    assert report._raw(float("nan")) == "" and report._raw(float("inf")) == "inf"


def test_the_50_percent_label_keeps_off_the_profile_circles():
    """Study 2's characteristic maps put the "50 %" contour label on a profile circle
    (visual review): the label now sits where the contour is farthest from the profiles."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from psychodrive import figures

    x = np.linspace(0, 3, 121)
    y = np.linspace(0, 1400, 101)
    X, Y = np.meshgrid(x, y)
    probs = {"agility": 1 / (1 + np.exp(-(X * 400 - Y + 200) / 100))}  # 50 % through (1.5, 800)
    pts = pd.DataFrame(
        [(a, r) for a in (1.0, 1.5, 2.0) for r in (250.0, 550.0, 850.0)], columns=["a", "r"]
    )
    fig = figures.characteristic_maps(
        x, y, probs, x_label="a", y_label="r", points=pts, point_columns=("a", "r")
    )
    fig.canvas.draw()
    ax = fig.axes[0]
    (label,) = [t for t in ax.texts if "50" in t.get_text()]
    bb = label.get_window_extent(fig.canvas.get_renderer())
    centre = np.array([(bb.x0 + bb.x1) / 2, (bb.y0 + bb.y1) / 2])
    dist = np.hypot(*(ax.transData.transform(pts.to_numpy()) - centre).T).min()
    plt.close(fig)
    assert dist > 40.0  # display px; the label is ~30 × 25 px, a circle ~8 px across


def test_characteristic_map_without_a_boundary_says_which_side():
    """Browser review: the caption promised a dashed 50 % line that study 3's sportiness
    panel (P < 50 % throughout) did not have; such a panel now names its side."""
    import matplotlib.pyplot as plt

    from psychodrive import figures

    x = np.linspace(0, 3, 31)
    y = np.linspace(0, 100, 21)
    X, Y = np.meshgrid(x, y)
    probs = {
        "sportiness": 0.1 + 0.2 * X / 3,  # 10 .. 30 %
        "comfort": 0.6 + 0.3 * Y / 100,  # 60 .. 90 %
        "jerkiness": X / 3,  # 0 .. 100 %: a boundary
    }
    fig = figures.characteristic_maps(x, y, probs, x_label="a", y_label="j")
    notes = [[t.get_text() for t in ax.texts] for ax in fig.axes[:3]]
    lines = [len(ax.collections) for ax in fig.axes[:3]]
    plt.close(fig)
    assert notes[0] == ["P < 50 % everywhere here"]
    assert notes[1] == ["P > 50 % everywhere here"]
    assert "P < 50 % everywhere here" not in notes[2] and "P > 50 % everywhere here" not in notes[2]
    assert lines[2] > lines[0]  # the contour line set of the boundary


def test_validation_plot_model_beside_its_interval_and_in_the_legend():
    """Browser review: the legend showed one red diamond for the model while the panels'
    diamonds were green and blue, and a diamond sat on a whisker cap (71.9 % on 73.5 %)."""
    import matplotlib.pyplot as plt

    from psychodrive import figures

    rows = [
        (c, p, 0.6, 0.45, 0.735, 0.719)
        for c in ("sportiness", "jerkiness", "comfort")
        for p in (1, 2, 3)
    ]
    tab = pd.DataFrame(
        rows, columns=["criterion", "profile", "p_observed", "ci_low", "ci_high", "p_model"]
    )
    fig = figures.validation_plot(tab, ["sportiness", "jerkiness", "comfort"])
    leg = fig.legends[0]
    texts = [t.get_text() for t in leg.get_texts()]
    assert texts == ["observed (Wilson 95 % CI)", "model (in the panel's colour)"]
    ax = fig.axes[0]
    (diamonds,) = [c for c in ax.collections if c.get_offsets().shape == (3, 2)]
    x = diamonds.get_offsets()[:, 0]
    plt.close(fig)
    np.testing.assert_allclose(x, [0.2, 1.2, 2.2])  # beside the observed points at 0, 1, 2
