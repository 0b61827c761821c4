"""Reports rendered in headless Chromium: headings, figures, images load, no network request.

Runs the pipeline on the bundled studies into a temporary folder, opens every
study report and the summary page in Debian's ``chromium`` through Playwright
(``executable_path``; never a downloaded browser), records every request the
page makes and aborts anything that is not the page file itself or a
``data:`` URI.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from _paths import STUDIES
from psychodrive.report import SECTION_TITLES

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright (test extra) not installed"
)
if CHROMIUM is None:  # pragma: no cover - CI installs it (.ci/run)
    pytest.skip("Debian's chromium is not installed", allow_module_level=True)

ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

RM = ["design", "descriptives", "normality", "sphericity", "manova", "anova", "pairwise", "edt"]
EXPECTED = {
    "study1_acc_jerk": (
        [*RM, "objectivation", "validation", "files"],
        {
            "descriptives_sportiness",
            "descriptives_jerkiness",
            "descriptives_comfort",
            "pairwise_max_acceleration",
            "pairwise_mean_jerk",
            "characteristic_maps",
            "region_map",
            "validation",
        },
    ),
    "study2_response_time": (
        [*RM, "objectivation", "files"],
        {
            "descriptives_agility",
            "descriptives_sportiness",
            "descriptives_comfort",
            "pairwise_app",
            "pairwise_response_time",
            "characteristic_maps",
        },
    ),
    "study3_engine_speed": (
        [*RM, "objectivation", "files"],
        {
            "descriptives_sportiness",
            "descriptives_comfort",
            "descriptives_acceptability",
            "pairwise_engine_speed_plateau",
            "pairwise_engine_speed_flare",
            "characteristic_maps",
        },
    ),
    "study1_validation": (
        ["design", "descriptives", "files"],
        {"descriptives_sportiness", "descriptives_jerkiness", "descriptives_comfort"},
    ),
}
INDEX_SECTIONS = [
    "Studies",
    "Multivariate tests across studies (Wilks' Λ)",
    "Evaluation difference thresholds across studies",
]


@pytest.fixture(scope="module")
def reports(tmp_path_factory) -> Path:
    from psychodrive.pipeline import run_pipeline

    out = tmp_path_factory.mktemp("reports")
    res = run_pipeline(STUDIES, out, progress=False, scoring=False)
    assert res.ok, [(s.study, s.step, s.message) for s in res.failures]
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


def _open(browser, path: Path, shots: Path):
    """Load a page offline; return (page, requests, blocked, errors)."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 900}, service_workers="block")
    page = ctx.new_page()
    requests: list[str] = []
    blocked: list[str] = []
    errors: list[str] = []
    page_url = path.resolve().as_uri()

    def route(r):
        url = r.request.url
        if url == page_url or url.startswith("data:"):
            r.continue_()
        else:
            blocked.append(url)
            r.abort()

    page.route("**/*", route)
    page.on("request", lambda req: requests.append(req.url))
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    page.goto(page_url, wait_until="load")
    page.screenshot(path=str(shots / f"{path.parent.name}.png"), full_page=True)
    return ctx, page, requests, blocked, errors


def _images_ok(page) -> list[dict]:
    return page.evaluate(
        """() => [...document.images].map(i => ({src: i.src.slice(0, 40), ok: i.complete && i.naturalWidth > 0,
                                                w: i.naturalWidth, shown: i.getBoundingClientRect().width}))"""
    )


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_study_report_in_chromium(reports, browser, tmp_path, name):
    sections, figures = EXPECTED[name]
    ctx, page, requests, blocked, errors = _open(browser, reports / name / "index.html", tmp_path)
    try:
        headings = page.eval_on_selector_all(
            "section[data-section] > h2", "hs => hs.map(h => h.textContent.trim())"
        )
        assert headings == [SECTION_TITLES[s] for s in sections]
        ids = page.eval_on_selector_all("section[data-section]", "ss => ss.map(s => s.id)")
        assert ids == sections
        toc = page.eval_on_selector_all(
            "nav.toc li:not(.up) a", "as => as.map(a => a.getAttribute('href'))"
        )
        assert toc == [f"#{s}" for s in sections]
        up = page.eval_on_selector_all(
            "nav.toc li.up a", "as => as.map(a => a.getAttribute('href'))"
        )
        assert up == ["../index.html"]  # the pipeline's summary page
        shown = set(
            page.eval_on_selector_all("figure[data-figure]", "fs => fs.map(f => f.dataset.figure)")
        )
        assert shown == figures
        imgs = _images_ok(page)
        assert len(imgs) == len(figures)
        bad = [i for i in imgs if not i["ok"]]
        assert not bad, f"images failed to load: {bad}"
        assert all(i["src"].startswith("data:image/svg+xml") for i in imgs)
        assert all(i["shown"] > 200 for i in imgs), imgs
        for fig in figures:
            assert (reports / name / "figures" / f"{fig}.svg").is_file()
            assert (reports / name / "figures" / f"{fig}.png").is_file()
        assert not blocked, f"page tried to load {blocked}"
        assert all(u.startswith(("file://", "data:")) for u in requests), requests
        assert not errors, errors
        if name != "study1_validation":
            assert page.locator("table[data-table=anova] tbody tr").count() == 9
    finally:
        ctx.close()


def test_summary_page_in_chromium(reports, browser, tmp_path):
    ctx, page, requests, blocked, errors = _open(browser, reports / "index.html", tmp_path)
    try:
        headings = page.eval_on_selector_all(
            "section[data-section] > h2", "hs => hs.map(h => h.textContent.trim())"
        )
        assert headings[:3] == INDEX_SECTIONS
        assert "Objectivation models" in headings and "Scored drive-offs" in headings
        links = page.eval_on_selector_all(
            "table[data-table=studies] a", "as => as.map(a => a.getAttribute('href'))"
        )
        reports_linked = sorted(h for h in links if h.endswith("index.html"))
        assert reports_linked == sorted(f"{n}/index.html" for n in EXPECTED)
        for h in links:
            assert (reports / h).is_file(), h
        assert not _images_ok(page) or all(i["ok"] for i in _images_ok(page))
        assert not blocked and all(u.startswith(("file://", "data:")) for u in requests)
        assert not errors, errors
    finally:
        ctx.close()


@pytest.mark.parametrize("name", ["study1_acc_jerk", "study3_engine_speed", "index.html"])
def test_printed_pages_keep_every_table_column(reports, browser, name):
    """Wide tables scroll on screen (``overflow-x: auto``); printed, the right columns were
    cut off (e.g. LOSO AUC of the fit statistics; browser audit finding). In print media at
    A4 width every table fits the page."""
    path = reports / "index.html" if name == "index.html" else reports / name / "index.html"
    ctx = browser.new_context(viewport={"width": 794, "height": 1123}, service_workers="block")
    try:
        page = ctx.new_page()
        page.goto(path.resolve().as_uri(), wait_until="load")
        page.emulate_media(media="print")
        assert _print_problems(page) == {"over": [], "split": [], "collapsed": 0}
        page.emulate_media(media="screen")
        assert page.locator("table").count() > 3
    finally:
        ctx.close()


#: In print media: tables wider than the page (or clipped by their wrapper), numeric
#: cells broken over two lines (printed "559 / 6" for 5596 J, "−1 / 20. / 80"), and lists
#: of APA sentences that stay collapsed (printed as their headings only).
_PRINT_JS = """() => {
  const W = document.documentElement.clientWidth;
  const over = [...document.querySelectorAll('table')].filter(t =>
      t.getBoundingClientRect().right > W + 1
      || t.parentElement.scrollWidth > t.parentElement.clientWidth + 1)
    .map(t => t.dataset.table || t.className);
  const split = [];
  for (const td of document.querySelectorAll('td.num')) {
    const r = document.createRange();
    r.selectNodeContents(td);
    const tops = new Set([...r.getClientRects()].map(q => Math.round(q.top)));
    if (tops.size > 1) split.push(td.textContent.trim());
  }
  const collapsed = [...document.querySelectorAll('details.apa')].filter(d =>
      d.getBoundingClientRect().height < d.querySelector('summary').getBoundingClientRect().height + 10
    ).length;
  return {over, split: split.slice(0, 5), collapsed};
}"""


def _print_problems(page) -> dict:
    return page.evaluate(_PRINT_JS)


def test_printed_score_page_keeps_numbers_whole(browser, tmp_path):
    """driveoff-sim score's page printed its 17-column drive-off table with numbers broken
    inside cells (browser audit finding): the subjective and the ecological half are two
    tables now, and printed at A4 every number stays on one line."""
    from _clirun import run_sim

    out = tmp_path / "score"
    assert run_sim(["score", "--app", "10", "50", "--with-fuel", "--out", str(out)]) == 0
    ctx = browser.new_context(viewport={"width": 794, "height": 1123}, service_workers="block")
    try:
        page = ctx.new_page()
        page.goto((out / "index.html").resolve().as_uri(), wait_until="load")
        for t in ("scores", "scores_ecological", "em_effect"):
            assert page.locator(f"table[data-table={t}]").count() == 1, t
        page.emulate_media(media="print")
        assert _print_problems(page) == {"over": [], "split": [], "collapsed": 0}
    finally:
        ctx.close()


def test_external_resource_would_be_caught(browser, tmp_path):
    """The network check can fail: a page with an external image is flagged."""
    page_file = tmp_path / "bad" / "index.html"
    page_file.parent.mkdir()
    page_file.write_text(
        '<html><body><h2>x</h2><img src="http://example.invalid/a.png"></body></html>'
    )
    ctx, page, requests, blocked, errors = _open(browser, page_file, tmp_path)
    try:
        assert blocked == ["http://example.invalid/a.png"]
        assert not all(i["ok"] for i in _images_ok(page))
    finally:
        ctx.close()


def test_cycle_page_in_chromium(browser, tmp_path):
    """driveoff-sim cycle's index.html: sections, the seven figures load from data URIs,
    nothing is fetched, and printed at A4 every table keeps its columns."""
    from _clirun import run_sim

    out = tmp_path / "cycle"
    assert run_sim(["cycle", "urban", "--out", str(out)]) == 0
    ctx, page, requests, blocked, errors = _open(browser, out / "index.html", tmp_path)
    try:
        ids = page.eval_on_selector_all("section[data-section]", "ss => ss.map(s => s.id)")
        assert ids == ["summary", "energy", "driveoffs", "shifts", "figures", "files"]
        imgs = _images_ok(page)
        assert len(imgs) == 7 and all(i["ok"] for i in imgs), imgs
        assert all(i["src"].startswith("data:image/png") for i in imgs)
        assert all(i["shown"] > 200 for i in imgs), imgs
        assert not blocked and all(u.startswith(("file://", "data:")) for u in requests)
        assert not errors, errors
        assert page.locator("table[data-table=key_figures] thead th").count() == 4
        page.emulate_media(media="print")
        page.set_viewport_size({"width": 794, "height": 1123})
        assert _print_problems(page) == {"over": [], "split": [], "collapsed": 0}
    finally:
        ctx.close()


def test_a_table_wider_than_the_screen_fades_where_columns_are_scrolled_away(reports, browser):
    """Wide tables scrolled with no visible cue below ~1100 px (visual review): a wrapper
    that overflows fades at the side with hidden columns; a table that fits, and the
    printed page, are not masked."""
    ctx = browser.new_context(viewport={"width": 900, "height": 900}, service_workers="block")
    try:
        page = ctx.new_page()
        page.goto((reports / "study1_acc_jerk" / "index.html").resolve().as_uri())
        js = """w => [w.scrollWidth > w.clientWidth + 1,
                      getComputedStyle(w).getPropertyValue('--fade-l'),
                      getComputedStyle(w).getPropertyValue('--fade-r')]"""
        wraps = page.locator(".table-wrap")
        states = [wraps.nth(i).evaluate(js) for i in range(wraps.count())]
        over = [i for i, s in enumerate(states) if s[0]]
        assert over and len(over) < len(states)
        assert all(s[1:] == ["0px", "0px"] for s in states if not s[0])
        w = wraps.nth(over[0])
        assert w.evaluate(js)[1:] == ["0px", "36px"]  # more columns to the right
        w.evaluate("e => { e.scrollLeft = (e.scrollWidth - e.clientWidth) / 2; }")
        page.wait_for_timeout(50)
        assert w.evaluate(js)[1:] == ["36px", "36px"]
        w.evaluate("e => { e.scrollLeft = e.scrollWidth; }")
        page.wait_for_timeout(50)
        assert w.evaluate(js)[1:] == ["36px", "0px"]
        page.emulate_media(media="print")
        assert w.evaluate("e => getComputedStyle(e).maskImage") == "none"
    finally:
        ctx.close()


def test_on_a_phone_figures_and_sentences_keep_a_readable_size(reports, browser):
    """Browser review at 400 px: figures shrank until their axis labels were ~4 px high and
    the summary's APA column was 61 px wide (sentences broke word by word). Figures now
    keep 600 px and scroll sideways; the sentence column keeps 16em."""
    ctx = browser.new_context(viewport={"width": 400, "height": 900}, service_workers="block")
    try:
        page = ctx.new_page()
        page.goto((reports / "study1_acc_jerk" / "index.html").resolve().as_uri())
        shown = page.evaluate(
            "() => [...document.querySelectorAll('figure.fig img')]"
            ".map(i => i.getBoundingClientRect().width)"
        )
        assert shown and min(shown) >= 590, shown
        page.goto((reports / "index.html").resolve().as_uri())
        apa = page.evaluate(
            "() => [...document.querySelectorAll('td.prose')]"
            ".map(c => c.getBoundingClientRect().width)"
        )
        assert apa and min(apa) >= 200, apa
        page.set_viewport_size({"width": 1280, "height": 900})
        shown = page.evaluate(
            "() => [...document.querySelectorAll('figure.fig img')]"
            ".map(i => [i.getBoundingClientRect().width, i.naturalWidth])"
        )
        assert all(w <= nat + 0.5 for w, nat in shown)  # the desktop layout is unchanged
    finally:
        ctx.close()
