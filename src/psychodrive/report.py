"""Self-contained HTML study reports (and the pipeline's summary page).

A report is a pure function of the result objects: :func:`build_study_report`
turns an :class:`~psychodrive.analysis.AnalysisResult` (plus, for studies with
predictors, the fitted objectivation model and the validation table) into a
:class:`Report` of sections, tables, figures and APA-style sentences;
:func:`render_html` renders it with the jinja2 templates shipped as package data
(``psychodrive/templates``); :func:`write_study_report` writes ``index.html``
and every figure as ``figures/<name>.svg`` and ``figures/<name>.png``.

The HTML is one file: CSS inline, figures embedded as SVG data URIs, no
scripts, no external resources, so it opens offline and prints cleanly. Every
number in a table cell carries the exact value it was formatted from in a
``data-v`` attribute (10 significant digits, as in the CSV tables), so tests and
readers can check the page against ``tables/*.csv``. Output is deterministic:
no timestamps, sorted inputs, deterministic figure bytes.
"""

from __future__ import annotations

import base64
import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape
from markupsafe import Markup, escape

from psychodrive import __version__, apa
from psychodrive._io import atomic_write_bytes, atomic_write_text, sha256_file
from psychodrive.apa import is_finite
from psychodrive.edt import same_bound
from psychodrive.figures import RenderedFigure, lower_name, pretty_name, pretty_unit

__all__ = [
    "SECTION_TITLES",
    "Column",
    "Cell",
    "Row",
    "Table",
    "FigureBlock",
    "ApaBlock",
    "Block",
    "Section",
    "Report",
    "build_study_report",
    "render_html",
    "write_report",
    "write_study_report",
    "build_analysis_report",
    "report_inputs",
    "model_from_coefficients",
    "FigureSink",
    "template_env",
    "num",
    "unit_cell",
    "pcell",
    "dfcell",
    "text",
    "coef",
    "coef_text",
    "badge",
    "effect_label",
    "group_starts",
    "predictors_text",
    "equation_text",
    "table_equation",
    "equation_list",
    "EDT_COLUMNS",
    "edt_rows",
]

#: Section ids and headings of a study report, in page order.
SECTION_TITLES: dict[str, str] = {
    "design": "Study design",
    "descriptives": "Descriptive statistics",
    "normality": "Normality (Shapiro–Wilk)",
    "sphericity": "Sphericity (Mauchly)",
    "manova": "Multivariate tests (RM MANOVA)",
    "anova": "Univariate repeated-measures ANOVA",
    "pairwise": "Pairwise comparisons (Bonferroni)",
    "edt": "Evaluation difference thresholds (EDT)",
    "objectivation": "Objectivation models",
    "validation": "Validation against held-out profiles",
    "files": "Files",
}


# ------------------------------------------------------------------ structures


@dataclass
class Column:
    """A table column: ``key`` (data column), header text, CSS class (``num``)."""

    key: str
    header: str
    cls: str = ""


@dataclass
class Cell:
    """A table cell: displayed text, the exact value (``data-v``), CSS class."""

    text: Any
    value: str | None = None
    cls: str = ""


@dataclass
class Row:
    """A table row."""

    cells: list[Cell]
    cls: str = ""


@dataclass
class Table:
    """A rendered table (``id`` is the ``data-table`` attribute)."""

    id: str
    caption: str
    columns: list[Column]
    rows: list[Row]
    note: str = ""


@dataclass
class FigureBlock:
    """A figure as embedded in the page (SVG data URI) with its file links."""

    name: str
    title: str
    caption: str
    number: int
    data_uri: str
    width: int
    height: int
    href_svg: str = ""
    href_png: str = ""


@dataclass
class ApaBlock:
    """A collapsible list of APA sentences: ``items`` are (label, sentence) pairs."""

    title: str
    items: list[tuple[str, Any]]
    open: bool = False


@dataclass
class Block:
    """One block of a section: ``kind`` in {table, figure, apa, h3, html}."""

    kind: str
    obj: Any


@dataclass
class Section:
    """A report section (``<section id=...>`` with an ``<h2>``)."""

    id: str
    title: str
    intro: Any = ""
    blocks: list[Block] = field(default_factory=list)


@dataclass
class Report:
    """A whole report page, ready to render."""

    title: str
    subtitle: str
    meta: str
    sections: list[Section]
    notices: list[dict[str, Any]] = field(default_factory=list)
    footer: Any = ""
    figures: list[RenderedFigure] = field(default_factory=list)
    #: (relative href, label) of pages above this one, shown first in the contents bar
    links: list[tuple[str, str]] = field(default_factory=list)


# ------------------------------------------------------------------ formatting


def _raw(x: Any) -> str | None:
    """The exact value of a cell as written to CSV (``%.10g`` for floats)."""
    if x is None:
        return None
    if isinstance(x, bool | np.bool_):
        return "true" if bool(x) else "false"
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        # as the CSV: a missing value is an empty field (pandas writes NaN as ""), inf "inf"
        return "" if math.isnan(float(x)) else f"{float(x):.10g}"
    if x is pd.NA:
        return None
    return str(x)


def num(x: Any, digits: int = 2, cls: str = "num") -> Cell:
    """A numeric cell with ``digits`` decimals."""
    return Cell(apa.fmt_num(x, digits) if is_finite(x) else "–", _raw(x), cls)


def unit_cell(x: Any, digits: int = 3, cls: str = "num") -> Cell:
    """A value bounded by one, printed without a leading zero."""
    return Cell(apa.fmt_unit_interval(x, digits) if is_finite(x) else "–", _raw(x), cls)


def pcell(p: Any, alpha: float | None = None, *, flag: bool = False) -> Cell:
    """A *p*-value cell; significant values are bold (or flagged in red if ``flag``)."""
    cls = "num"
    if alpha is not None and is_finite(p) and float(p) < alpha:
        cls += " flag" if flag else " sig"
    return Cell(apa.fmt_p_bare(p) if is_finite(p) else "–", _raw(p), cls)


def dfcell(x: Any) -> Cell:
    """A degrees-of-freedom cell."""
    return Cell(apa.fmt_df(x) if is_finite(x) else "–", _raw(x), "num")


def text(x: Any, cls: str = "") -> Cell:
    """A text cell (its raw value is the text)."""
    return Cell(x, _raw(x) if not isinstance(x, Markup) else None, cls)


def _level(v: Any) -> str:
    """A factor level without a spurious ``.0``; ``–`` when not finite."""
    return apa.fmt_level(v, missing="–")


def _unit(study: Any, name: str) -> str:
    """The printed unit of a factor or covariate of ``study``; ``""`` when it has none."""
    try:
        return pretty_unit(study.unit_of(name))
    except KeyError:
        return ""


def _label_with_unit(study: Any, name: str) -> str:
    """``Max acceleration [m/s²]``: the pretty name of a factor or covariate and its unit."""
    unit = _unit(study, name)
    return f"{pretty_name(name)} [{unit}]" if unit else pretty_name(name)


def predictors_text(study: Any) -> str:
    """The study's objectivation predictors with units: ``mean_jerk [m/s³], max_acceleration [m/s²]``."""
    return ", ".join(f"{p} [{pretty_unit(study.unit_of(p))}]" for p in study.predictors)


def group_starts(keys: Iterable[Any]) -> list[str]:
    """Row classes of a grouped table: ``group-start`` where the key changes from the row above."""
    k = list(keys)
    return ["group-start" if i and k[i] != k[i - 1] else "" for i in range(len(k))]


def _empty(df: Any) -> bool:
    return df is None or not isinstance(df, pd.DataFrame) or df.empty


def effect_label(effect: str) -> str:
    """A within effect as printed: ``max_acceleration:mean_jerk`` → ``Max acceleration × Mean jerk``."""
    return " × ".join(pretty_name(p) for p in str(effect).split(":"))


def _pct(x: Any, digits: int = 1) -> Cell:
    return Cell(f"{100 * float(x):.{digits}f} %" if is_finite(x) else "–", _raw(x), "num")


def badge(label: str, kind: str = "") -> Markup:
    """A coloured label (``kind`` in ``ok``, ``bad``, ``warn``: the CSS class)."""
    return Markup(f'<span class="badge {escape(kind)}">{escape(label)}</span>')


def _prettify_edt(txt: str, unit: str) -> str:
    """``> 0.5 and <= 1`` → ``> 0.5 and ≤ 1 m/s²`` (no unit on verbal results)."""
    t = str(txt).replace("<=", "≤").replace(">=", "≥")
    if any(ch.isdigit() for ch in t) and unit and not t.rstrip().endswith(unit):
        t = f"{t} {unit}"
    return t


# ------------------------------------------------------------------ figures


def _png_size(png: bytes) -> tuple[int, int]:
    """Pixel width and height from a PNG header (IHDR)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    w, h = struct.unpack(">II", png[16:24])
    return int(w), int(h)


def _figure_block(fig: RenderedFigure, number: int, href_dir: str | None) -> FigureBlock:
    w, h = _png_size(fig.png)
    # the PNG is rendered at 150 dpi; show at 100 px per inch (the figure's design size)
    width, height = round(w * 100 / 150), round(h * 100 / 150)
    uri = "data:image/svg+xml;base64," + base64.b64encode(fig.svg).decode("ascii")
    hs = f"{href_dir}/{fig.name}.svg" if href_dir else ""
    hp = f"{href_dir}/{fig.name}.png" if href_dir else ""
    return FigureBlock(fig.name, fig.title, fig.caption, number, uri, width, height, hs, hp)


#: The stamp of a figure built from a synthetic (reconstructed) study's ratings.
SYNTHETIC_FIGURE_STAMP = "synthetic (reconstructed) ratings, not the original responses"


class FigureSink:
    """Collects rendered figures of a report and numbers them in page order."""

    def __init__(
        self, make_figures: bool, href_dir: str | None = "figures", stamp: str = ""
    ) -> None:
        self.make = make_figures
        self.href_dir = href_dir
        #: written small in each figure's lower right corner (a figure of synthetic data
        #: says so on its own, pasted into slides without its page; README review)
        self.stamp = stamp
        self.figures: list[RenderedFigure] = []

    def add(self, build: Callable[[], Any], name: str, title: str, caption: str) -> Block | None:
        """Build (lazily) and render a figure; ``None`` when figures are switched off."""
        if not self.make:
            return None
        from psychodrive.figures import render

        fig = build()
        if self.stamp:
            from psychodrive._stamp import stamp

            stamp(fig, self.stamp)
        rendered = render(fig, name, title, caption)
        self.figures.append(rendered)
        return Block("figure", _figure_block(rendered, len(self.figures), self.href_dir))


# ------------------------------------------------------------------ accessors


def _get(result: Any, name: str) -> Any:
    return getattr(result, name, None)


def _extra(result: Any) -> dict:
    ex = _get(result, "extra")
    return ex if isinstance(ex, dict) else {}


def _metadata(result: Any) -> dict:
    md = _get(result, "metadata")
    return md if isinstance(md, dict) else {}


# ------------------------------------------------------------------ sections


def _n_text(desc: pd.DataFrame, crit: str, n: Any) -> str:
    """``n = 30``, or ``n = 28–30 per profile`` when the profiles' n differ (missing ratings)."""
    ns = desc.loc[desc["criterion"] == crit, "n"] if "n" in desc else pd.Series(dtype=float)
    if len(ns) and ns.min() != ns.max():
        return f"n = {int(ns.min())}–{int(ns.max())} per profile"
    return f"n = {int(ns.iloc[0]) if len(ns) else n}"


def _design_section(study: Any, result: Any) -> Section:
    md = _metadata(result)
    blocks: list[Block] = []
    n = _get(result, "n")
    excluded = list(_get(result, "excluded") or [])
    reasons = dict(_get(result, "exclusion_reasons") or {})
    incomplete = dict(md.get("incomplete_subjects") or {})
    responses = _get(result, "responses")
    n_total = None
    if isinstance(responses, pd.DataFrame) and "subject" in responses:
        n_total = int(responses["subject"].nunique())
    cards = [
        (
            "Subjects analysed",
            f"{n}" if n is not None else "–",
            f"of {n_total}" if n_total is not None else "",
        ),
        (
            ("Excluded", f"{len(excluded)}", "listwise" if excluded else "")
            if study.design == "factorial"
            else ("Incomplete", f"{len(incomplete)}", "kept: every rating used")
        ),
        ("Drive-off profiles", f"{len(study.profiles)}", study.design),
        ("Criteria", f"{len(study.criteria)}", f"scale {study.scale.min}–{study.scale.max}"),
        ("Significance level", f"α = {apa.fmt_unit_interval(study.alpha, 2)}", ""),
    ]
    html = ['<div class="cards">']
    for k, v, small in cards:
        html.append(
            f'<div class="card"><div class="k">{escape(k)}</div><div class="v">{escape(v)}'
            + (f" <small>{escape(small)}</small>" if small else "")
            + "</div></div>"
        )
    html.append("</div>")
    blocks.append(Block("html", Markup("".join(html))))

    facs = Table(
        "factors",
        "Factors (within subjects)" if study.design == "factorial" else "Factors of the profiles",
        [Column("factor", "Factor"), Column("unit", "Unit"), Column("levels", "Levels")],
        [
            Row(
                [
                    text(pretty_name(f.name)),
                    text(pretty_unit(f.unit)),
                    text(", ".join(_level(v) for v in f.levels)),
                ]
            )
            for f in study.factors
        ],
    )
    blocks.append(Block("table", facs))

    ptab = study.profile_table()
    cols = [Column("profile", "Profile", "num")]
    cols += [Column(c, _label_with_unit(study, c), "num") for c in ptab.columns[1:]]
    rows = [
        Row(
            [text(int(r["profile"]), "num")]
            + [
                Cell(_level(r[c]), _raw(r[c]), "num") if is_finite(r[c]) else text("–", "num")
                for c in ptab.columns[1:]
            ]
        )
        for _, r in ptab.iterrows()
    ]
    blocks.append(
        Block(
            "table",
            Table(
                "profiles",
                "Drive-off profiles",
                cols,
                rows,
                note=(
                    ", ".join(pretty_name(c) for c in study.covariate_names)
                    + (" is a covariate" if len(study.covariate_names) == 1 else " are covariates")
                    + ": a measured property of each profile (not a design factor), usable as an objectivation predictor."
                )
                if study.covariate_names
                else "",
            ),
        )
    )

    high = ", ".join(str(h) for h in study.scale.high)
    crit = Table(
        "criteria",
        "Rating criteria and scale anchors",
        [
            Column("criterion", "Criterion"),
            Column("low", f"Anchor {study.scale.min}"),
            Column("high", f"Anchor {study.scale.max}"),
            Column("rule", "Counted as high rating"),
        ],
        [
            Row([text(pretty_name(c.name)), text(c.low), text(c.high), text(high)])
            for c in study.criteria
        ],
    )
    blocks.append(Block("table", crit))

    blocks.append(Block("h3", {"id": "sample", "text": "Sample and exclusions"}))
    if excluded:
        blocks.append(
            Block(
                "table",
                Table(
                    "excluded",
                    "Excluded subjects (listwise: a subject missing any rating is excluded from all repeated-measures tests)",
                    [Column("subject", "Subject"), Column("reason", "Reason")],
                    [Row([text(s), text(reasons.get(s, "incomplete ratings"))]) for s in excluded],
                ),
            )
        )
    elif incomplete:
        blocks.append(
            Block(
                "table",
                Table(
                    "incomplete",
                    "Subjects with missing ratings (kept: this design has no repeated-measures "
                    "tests, so every available rating is used; the descriptives give each "
                    "profile's n)",
                    [Column("subject", "Subject"), Column("reason", "Missing")],
                    [Row([text(s), text(r)]) for s, r in incomplete.items()],
                ),
            )
        )
    else:
        blocks.append(
            Block(
                "html",
                Markup(
                    "<p>No subject was excluded: every subject rated every profile on every criterion.</p>"
                ),
            )
        )

    blocks.append(Block("h3", {"id": "provenance", "text": "Data provenance"}))
    prov: list[tuple[str, str]] = [("Study folder", study.path.name), ("Study title", study.title)]
    if study.responses_path.exists():
        prov.append(("responses.csv SHA-256", sha256_file(study.responses_path)))
    files, manifest_problem = _manifest_files(study)
    prov.append(("Synthetic (reconstructed) data", "yes" if study.synthetic else "no"))
    prov.append(
        ("psychodrive version", str(md.get("version", md.get("package_version", __version__))))
    )
    dl = "".join(f"<dt>{escape(k)}</dt><dd>{escape(v)}</dd>" for k, v in prov)
    blocks.append(Block("html", Markup(f'<dl class="kv">{dl}</dl>')))
    if files:
        keys = ["file", "sha256", "layout", "rows", "subjects", "missing", "ingested_at"]
        blocks.append(
            Block(
                "table",
                Table(
                    "manifest",
                    "Ingest manifest (manifest.json): every file merged into responses.csv",
                    [
                        Column(
                            k,
                            k.replace("_", " ").capitalize(),
                            "num" if k in ("rows", "subjects", "missing") else "",
                        )
                        for k in keys
                    ],
                    [
                        Row(
                            [
                                (
                                    text(
                                        str(f.get(k, "")),
                                        "num" if k in ("rows", "subjects", "missing") else "",
                                    )
                                    if k != "sha256"
                                    # the prefix shown, the full hash in data-v (it held the
                                    # prefix and "…", not manifest.json's value; pages review)
                                    else Cell(str(f.get(k, ""))[:16] + "…", str(f.get(k, "")))
                                )
                                for k in keys
                            ]
                        )
                        for f in files
                    ],
                ),
            )
        )
    elif manifest_problem:
        # a corrupted manifest is not "no manifest" (fuzz review)
        blocks.append(
            Block(
                "html",
                Markup("<p>The ingest manifest could not be read: {}</p>").format(manifest_problem),
            )
        )
    else:
        blocks.append(
            Block(
                "html",
                Markup(
                    "<p>No ingest manifest: the responses were not merged with <code>psychodrive ingest</code>.</p>"
                ),
            )
        )
    intro = study.description or ""
    return Section("design", SECTION_TITLES["design"], intro, blocks)


def _manifest_files(study: Any) -> tuple[list[dict], str]:
    """The files of the study's ingest manifest (none when it is missing or unreadable) and
    why it could not be read (``""`` when it could, or is absent)."""
    from psychodrive.errors import InputError
    from psychodrive.ingest import read_manifest

    try:
        return read_manifest(study)["files"], ""
    except (InputError, OSError) as exc:
        return [], str(exc).replace(str(study.manifest_path), "manifest.json")


def _descriptives_section(study: Any, result: Any, figs: FigureSink) -> Section:
    desc = _get(result, "descriptives")
    ptab = study.profile_table()
    blocks: list[Block] = []
    factors = [(f.name, f.unit) for f in study.factors]
    anchors = {c.name: (c.low, c.high) for c in study.criteria}
    crits = [c for c in study.criterion_names if c in set(desc["criterion"])]
    lo, hi = study.scale.min, study.scale.max
    base_text = "0" if lo <= 0 <= hi else f"the scale's lowest point, {lo}"
    for crit in crits:
        from psychodrive.figures import descriptives_bars

        blk = figs.add(
            lambda crit=crit: descriptives_bars(
                desc,
                ptab,
                crit,
                factors=factors,
                scale=(study.scale.min, study.scale.max),
                anchors=anchors.get(crit, ("low", "high")),
                title=f"{pretty_name(crit)}: mean rating per drive-off",
                group=study.design == "factorial",
            ),
            f"descriptives_{crit}",
            f"Mean {crit} rating per drive-off profile",
            f"Descriptive statistics of the {crit} ratings: mean rating per drive-off profile "
            f"(bars from {base_text}), whiskers ±1 SD "
            f"({_n_text(desc, crit, _get(result, 'n'))}). Tick labels give the profile number and "
            "its factor levels.",
        )
        if blk:
            blocks.append(blk)
    d = desc.merge(ptab[["profile", *study.factor_names]], on="profile", how="left")
    order = {c: i for i, c in enumerate(study.criterion_names)}
    d = d.assign(_o=d["criterion"].map(order)).sort_values(["_o", "profile"])
    cols = [Column("criterion", "Criterion"), Column("profile", "Profile", "num")]
    cols += [
        Column(f, f"{pretty_name(f)} [{pretty_unit(study.unit_of(f))}]", "num")
        for f in study.factor_names
    ]
    cols += [
        Column(k, h, "num")
        for k, h in (("n", "n"), ("mean", "M"), ("sd", "SD"), ("sem", "SEM"), ("median", "Mdn"))
    ]
    rows = []
    for (_, r), group in zip(d.iterrows(), group_starts(d["criterion"]), strict=True):
        cells = [text(pretty_name(r["criterion"])), text(int(r["profile"]), "num")]
        cells += [text(_level(r[f]), "num") for f in study.factor_names]
        cells += [
            text(int(r["n"]), "num"),
            num(r["mean"]),
            num(r["sd"]),
            num(r["sem"]),
            num(r["median"], 1),
        ]
        rows.append(Row(cells, group))
    blocks.append(
        Block(
            "table",
            Table("descriptives", "Descriptive statistics per criterion and profile", cols, rows),
        )
    )
    return Section(
        "descriptives",
        SECTION_TITLES["descriptives"],
        f"Ratings on the {study.scale.min}–{study.scale.max} scale of the {_get(result, 'n')} analysed subjects.",
        blocks,
    )


def _normality_section(study: Any, result: Any) -> Section:
    nt = _get(result, "normality")
    alpha = study.alpha
    crits = [c for c in study.criterion_names if c in set(nt["criterion"])]
    cols = [Column("profile", "Profile", "num")]
    for c in crits:
        cols += [
            Column(f"W_{c}", f"{pretty_name(c)} W", "num"),
            Column(f"p_{c}", f"{pretty_name(c)} p", "num"),
        ]
    rows = []
    for prof in sorted(pd.unique(nt["profile"])):
        cells = [text(int(prof), "num")]
        for c in crits:
            r = nt[(nt["profile"] == prof) & (nt["criterion"] == c)]
            if r.empty:
                cells += [text("–", "num"), text("–", "num")]
            else:
                cells += [unit_cell(r["W"].iloc[0], 3), pcell(r["p"].iloc[0], alpha, flag=True)]
        rows.append(Row(cells))
    p = nt["p"].to_numpy(dtype=float)
    n_flag = int(np.sum(np.isfinite(p) & (p < alpha)))
    n_nan = int(np.sum(~np.isfinite(p)))
    intro = (
        f"Shapiro–Wilk test of each criterion × profile cell; {n_flag} of {len(nt)} cells deviate from normality "
        f"at α = {apa.fmt_unit_interval(alpha, 2)} (red)"
        + (f", {n_nan} cells are constant (not testable)" if n_nan else "")
        + ". Repeated-measures ANOVA is robust against moderate violations (thesis 3.1.2)."
    )
    items = [
        (
            f"{pretty_name(r['criterion'])}, profile {int(r['profile'])}",
            apa.shapiro_sentence(r, html=True),
        )
        for _, r in nt.iterrows()
    ]
    return Section(
        "normality",
        SECTION_TITLES["normality"],
        intro,
        [
            Block("table", Table("normality", "Shapiro–Wilk W and p per profile", cols, rows)),
            Block("apa", ApaBlock("APA-style results", items)),
        ],
    )


def _corrections(study: Any, result: Any) -> dict[tuple[str, str], str]:
    sph = _get(result, "sphericity")
    out: dict[tuple[str, str], str] = {}
    if _empty(sph):
        return out
    for _, r in sph.iterrows():
        out[(r["criterion"], r["effect"])] = apa.sphericity_correction(
            r["p"], r["eps_gg"], alpha=study.alpha
        )
    return out


_CORR_SHORT = {"none": "none (sphericity assumed)", "gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}


def _sphericity_section(study: Any, result: Any) -> Section:
    sph = _get(result, "sphericity")
    corr = _corrections(study, result)
    cols = [
        Column("criterion", "Criterion"),
        Column("effect", "Effect"),
        Column("W", "Mauchly W", "num"),
        Column("chi2", "χ²", "num"),
        Column("df", "df", "num"),
        Column("p", "p", "num"),
        Column("eps_gg", "ε GG", "num"),
        Column("eps_hf", "ε HF", "num"),
        Column("eps_lb", "ε lower bound", "num"),
        Column("correction", "Correction applied"),
    ]
    rows = []
    for (_, r), group in zip(sph.iterrows(), group_starts(sph["criterion"]), strict=True):
        c = corr[(r["criterion"], r["effect"])]
        rows.append(
            Row(
                [
                    text(pretty_name(r["criterion"])),
                    text(effect_label(r["effect"])),
                    unit_cell(r["W"], 3),
                    num(r["chi2"]),
                    dfcell(r["df"]),
                    pcell(r["p"], study.alpha, flag=True),
                    unit_cell(r["eps_gg"], 3),
                    unit_cell(r["eps_hf"], 3),
                    unit_cell(r["eps_lb"], 3),
                    text(_CORR_SHORT[c]),
                ],
                group,
            )
        )
    items = [
        (
            f"{pretty_name(r['criterion'])}, {effect_label(r['effect'])}",
            apa.mauchly_sentence(r, html=True),
        )
        for _, r in sph.iterrows()
    ]
    intro = Markup(
        "Mauchly's test of sphericity per criterion and within-subject effect. Rule applied to the ANOVA: "
        "sphericity assumed when Mauchly's test is not significant (two-level effects are always spherical); "
        "otherwise Greenhouse–Geisser when ε<sub>GG</sub> ≤ .75 and Huynh–Feldt when ε<sub>GG</sub> &gt; .75 "
        "(Girden, 1992); Greenhouse–Geisser, the conservative test, where too few subjects leave "
        "Mauchly's test undefined."
    )
    return Section(
        "sphericity",
        SECTION_TITLES["sphericity"],
        intro,
        [
            Block("table", Table("sphericity", "Mauchly's test and ε estimates", cols, rows)),
            Block("apa", ApaBlock("APA-style results", items)),
        ],
    )


_STAT_NAMES = {
    "pillai": "Pillai's trace",
    "wilks": "Wilks' lambda",
    "hotelling": "Hotelling–Lawley trace",
    "roy": "Roy's largest root",
}


def _manova_section(study: Any, result: Any) -> Section:
    mv = _get(result, "manova")
    cols = [
        Column("effect", "Effect"),
        Column("statistic", "Statistic"),
        Column("value", "Value", "num"),
        Column("F", "F", "num"),
        Column("df1", "df1", "num"),
        Column("df2", "df2", "num"),
        Column("p", "p", "num"),
        Column("partial_eta_sq", "ηp²", "num"),
    ]
    has_note = "note" in mv.columns
    if has_note:
        cols.append(Column("note", "Note"))
    rows = []
    for (_, r), group in zip(mv.iterrows(), group_starts(mv["effect"]), strict=True):
        cells = [
            text(effect_label(r["effect"])),
            text(_STAT_NAMES.get(str(r["statistic"]), str(r["statistic"]))),
            num(r["value"], 3),
            num(r["F"], 2),
            dfcell(r["df1"]),
            dfcell(r["df2"]),
            pcell(r["p"], study.alpha),
            unit_cell(r["partial_eta_sq"], 3),
        ]
        if has_note:
            note = r["note"]
            cells.append(
                text(
                    ""
                    if note is None or (isinstance(note, float) and math.isnan(note))
                    else str(note),
                    "muted",
                )
            )
        cls = "hl" if str(r["statistic"]) == "wilks" else ""
        if group:
            cls = f"{cls} {group}".strip()
        rows.append(Row(cells, cls))
    wilks = mv[mv["statistic"] == "wilks"]
    lead = [
        Markup(f"<b>{escape(effect_label(r['effect']))}</b>: ") + apa.manova_sentence(r, html=True)
        for _, r in wilks.iterrows()
    ]
    items = [
        (
            f"{effect_label(r['effect'])}, {_STAT_NAMES.get(str(r['statistic']), r['statistic'])}",
            apa.manova_sentence(r, html=True),
        )
        for _, r in mv.iterrows()
    ]
    crit_txt = ", ".join(pretty_name(c) for c in study.criterion_names)
    intro = (
        f"Doubly-multivariate repeated-measures MANOVA over all criteria jointly ({crit_txt}); "
        "Wilks' Λ (highlighted) is the statistic the thesis reports (Tables 3.3, 3.12, 3.17)."
    )
    blocks = [
        Block(
            "html", Markup('<div class="apa-lead">') + Markup("<br>").join(lead) + Markup("</div>")
        ),
        Block("table", Table("manova", "Multivariate tests", cols, rows)),
        Block("apa", ApaBlock("APA-style results (all four statistics)", items)),
    ]
    return Section("manova", SECTION_TITLES["manova"], intro, blocks)


def _anova_section(study: Any, result: Any) -> Section:
    av = _get(result, "anova")
    if "correction" not in av.columns:
        # a table built without the reported test (analysis.analyze_study adds it): the
        # same function derives it, so that one rule decides the report and anova.csv
        from psychodrive.analysis import with_reported_test

        av = with_reported_test(av, _get(result, "sphericity"), study.alpha)
    cols = [
        Column("criterion", "Criterion"),
        Column("effect", "Effect"),
        Column("ss", "SS", "num"),
        Column("df1", "df1", "num"),
        Column("df2", "df2", "num"),
        Column("ms", "MS", "num"),
        Column("F", "F", "num"),
        Column("p", "p (sph. assumed)", "num"),
        Column("p_gg", "p GG", "num"),
        Column("p_hf", "p HF", "num"),
        Column("eps_gg", "ε GG", "num"),
        Column("eps_hf", "ε HF", "num"),
        Column("partial_eta_sq", "ηp²", "num"),
        Column("correction", "Reported"),
        Column("df1_reported", "df1 (reported)", "num"),
        Column("df2_reported", "df2 (reported)", "num"),
    ]
    rows = []
    items = []
    for (_, r), group in zip(av.iterrows(), group_starts(av["criterion"]), strict=True):
        # the reported test of the analysis table (analysis.with_reported_test)
        c = r["correction"]
        reported = {"none": "p", "gg": "p_gg", "hf": "p_hf"}[c]
        cells = [
            text(pretty_name(r["criterion"])),
            text(effect_label(r["effect"])),
            num(r["ss"], 3),
            dfcell(r["df1"]),
            dfcell(r["df2"]),
            num(r["ms"], 3),
            num(r["F"], 2),
        ]
        for key in ("p", "p_gg", "p_hf"):
            cell = pcell(r[key], study.alpha)
            if key != reported:
                cell.cls = cell.cls.replace(" sig", "") + " muted"
            cells.append(cell)
        cells += [
            unit_cell(r["eps_gg"], 3),
            unit_cell(r["eps_hf"], 3),
            unit_cell(r["partial_eta_sq"], 3),
            text("sphericity assumed" if c == "none" else _CORR_SHORT[c]),
            # the df of the reported test, ε-scaled under a correction (SPSS's GG / HF rows)
            dfcell(r["df1_reported"]),
            dfcell(r["df2_reported"]),
        ]
        rows.append(Row(cells, group))
        items.append(
            (
                f"{pretty_name(r['criterion'])}, {effect_label(r['effect'])}",
                apa.anova_sentence(r, c, html=True),
            )
        )
    intro = (
        "Two-way repeated-measures ANOVA (type III) per criterion. The p value of the correction the sphericity "
        "rule selects is the one reported (bold when significant); the other p columns are shown greyed for "
        "reference. df1 and "
        "df2 are those of the sphericity-assumed test; the last two columns give the df of the reported test "
        "(multiplied by ε under a Greenhouse–Geisser or Huynh–Feldt correction)."
    )
    return Section(
        "anova",
        SECTION_TITLES["anova"],
        intro,
        [
            Block("table", Table("anova", "Univariate tests", cols, rows)),
            Block("apa", ApaBlock("APA-style results", items, open=True)),
        ],
    )


def _pairwise_section(study: Any, result: Any, figs: FigureSink) -> Section:
    pw = _get(result, "pairwise")
    blocks: list[Block] = []
    crits = [c for c in study.criterion_names if c in set(pw["criterion"])]
    for f in study.factors:
        if f.name not in set(pw["factor"]):
            continue
        from psychodrive.figures import significance_matrix

        blocks.append(
            Block(
                "h3",
                {
                    "id": f"pairwise-{f.name}",
                    "text": f"{pretty_name(f.name)} [{pretty_unit(f.unit)}]",
                },
            )
        )
        blk = figs.add(
            lambda f=f: significance_matrix(pw, f.name, f.unit, f.levels, crits, alpha=study.alpha),
            f"pairwise_{f.name}",
            f"Pairwise comparisons of {f.name} levels",
            f"Significance matrix of the Bonferroni-adjusted pairwise comparisons between the levels of "
            f"{lower_name(f.name)} (marginal means over the other factor); cells give p and the mean "
            "rating difference Δ (row level − column level).",
        )
        if blk:
            blocks.append(blk)
        sub = pw[pw["factor"] == f.name]
        unit = pretty_unit(f.unit)
        cols = [
            Column("criterion", "Criterion"),
            Column("level_a", f"Level a [{unit}]", "num"),
            Column("level_b", f"Level b [{unit}]", "num"),
            Column("mean_diff", "Mean diff. (a − b)", "num"),
            Column("se", "SE", "num"),
            Column("t", "t", "num"),
            Column("df", "df", "num"),
            Column("p_unc", "p (uncorr.)", "num"),
            Column("p_bonf", "p (Bonferroni)", "num"),
            Column("ci_low", "CI low", "num"),
            Column("ci_high", "CI high", "num"),
        ]
        rows = []
        for (_, r), group in zip(sub.iterrows(), group_starts(sub["criterion"]), strict=True):
            rows.append(
                Row(
                    [
                        text(pretty_name(r["criterion"])),
                        text(_level(r["level_a"]), "num"),
                        text(_level(r["level_b"]), "num"),
                        num(r["mean_diff"], 3),
                        num(r["se"], 3),
                        num(r["t"], 2),
                        dfcell(r["df"]),
                        pcell(r["p_unc"]),
                        pcell(r["p_bonf"], study.alpha),
                        num(r["ci_low"], 3),
                        num(r["ci_high"], 3),
                    ],
                    group,
                )
            )
        blocks.append(
            Block(
                "table",
                Table(
                    f"pairwise-{f.name}",
                    f"Pairwise comparisons of {lower_name(f.name)}",
                    cols,
                    rows,
                    note=(
                        f"CI: Bonferroni-adjusted {apa.ci_label(study.alpha).replace('%', ' %')}"
                        " confidence interval of the mean difference."
                    ),
                ),
            )
        )
        items = [
            (
                pretty_name(r["criterion"]),
                apa.pairwise_sentence(r, unit, html=True, alpha=study.alpha),
            )
            for _, r in sub.iterrows()
        ]
        blocks.append(Block("apa", ApaBlock("APA-style results", items)))
    return Section(
        "pairwise",
        SECTION_TITLES["pairwise"],
        "Paired t-tests on each subject's marginal means, df = n − 1, Bonferroni-adjusted within each criterion and factor "
        "(SPSS EMMEANS … COMPARE ADJ(BONFERRONI)).",
        blocks,
    )


def edt_rows(edt: pd.DataFrame, study: Any) -> list[Row]:
    """Rows of an EDT table (:data:`EDT_COLUMNS`) of ``edt``, as thesis Table 3.20.

    Rows are ordered by factor and criterion as the study declares them; adjacent
    regions with the same result are merged (``between all levels``).
    """
    rows: list[Row] = []
    order = {f.name: i for i, f in enumerate(study.factors)}
    corder = {c: i for i, c in enumerate(study.criterion_names)}
    e = edt.assign(
        _f=edt["factor"].map(order).fillna(99), _c=edt["criterion"].map(corder).fillna(99)
    )
    e = e.sort_values(["_f", "_c", "region_low"], kind="stable")
    prev_f = None
    for (fac, crit), g in e.groupby(["factor", "criterion"], sort=False):
        unit = _unit(study, fac)
        # merge adjacent regions with the same result (Table 3.20: "between all levels")
        spans: list[list[Any]] = []
        for _, r in g.iterrows():
            if (
                spans
                and spans[-1][2] == r["text"]
                and same_bound(spans[-1][3], r["edt_lower"])
                and same_bound(spans[-1][4], r["edt_upper"])
            ):
                spans[-1][1] = r["region_high"]
            else:
                spans.append(
                    [r["region_low"], r["region_high"], r["text"], r["edt_lower"], r["edt_upper"]]
                )
        levels_all = len(spans) == 1 and len(g) > 1
        for k, (lo, hi, txt, el, eu) in enumerate(spans):
            region = (
                "between all levels"
                if levels_all or len(g) == 1 and len(spans) == 1 and _is_full(study, fac, lo, hi)
                else f"{_level(lo)}–{_level(hi)} {unit}".strip()
            )
            cells = [
                text(pretty_name(fac) if k == 0 else ""),
                text(pretty_name(crit) if k == 0 else ""),
                Cell(region, f"{_raw(lo)}..{_raw(hi)}"),
                Cell(_prettify_edt(txt, unit), str(txt)),
                # the bounds are level spans: printed like the levels (600, not 600.000)
                Cell(_level(el), _raw(el), "num"),
                Cell(_level(eu), _raw(eu), "num"),
            ]
            rows.append(
                Row(cells, "group-start" if k == 0 and prev_f is not None and prev_f != fac else "")
            )
        prev_f = fac
    return rows


def _is_full(study: Any, fac: str, lo: Any, hi: Any) -> bool:
    try:
        lv = study.factor(fac).levels
    except KeyError:
        return False
    return same_bound(lo, lv[0]) and same_bound(hi, lv[-1])


EDT_COLUMNS = [
    Column("factor", "Factor"),
    Column("criterion", "Criterion"),
    Column("region", "Stimulus region"),
    Column("text", "EDT"),
    Column("edt_lower", "Lower bound (EDT >)", "num"),
    Column("edt_upper", "Upper bound (EDT ≤)", "num"),
]


def _edt_section(study: Any, result: Any) -> Section:
    edt = _get(result, "edt")
    rows = edt_rows(edt, study)
    intro = (
        "The evaluation difference threshold (EDT) is the stimulus change needed for a significantly different "
        "evaluation. In each region between adjacent levels it is bounded below by the largest non-significant "
        "level span and above by the smallest significant one (thesis Table 3.20)."
    )
    return Section(
        "edt",
        SECTION_TITLES["edt"],
        intro,
        [
            Block(
                "table",
                Table(
                    "edt",
                    "EDT ranges (as Table 3.20)",
                    EDT_COLUMNS,
                    rows,
                    note="Bounds in the factor's unit; – means unbounded. Where no pair of levels differs "
                    "significantly, the EDT exceeds the widest span tested: that span is its lower bound.",
                ),
            )
        ],
    )


# ------------------------------------------------------------ objectivation


def model_from_coefficients(coefficients: pd.DataFrame, study: Any, name: str | None = None) -> Any:
    """Rebuild a :class:`~psychodrive.models.ModelSet` from ``tables/logistic.csv`` rows.

    Used when a report is rendered from tables without the fitted model object;
    predictor ranges are taken from the study's profile table.
    """
    from psychodrive.models import CriterionModel, ModelSet, Predictor, metric_column_for

    preds = list(study.predictors)
    ptab = study.profile_table()
    predictors = tuple(
        Predictor(
            p,
            study.unit_of(p),
            metric_column_for(p),
            (float(ptab[p].min()), float(ptab[p].max())) if p in ptab else None,
        )
        for p in preds
    )
    crits = []
    for crit in [c for c in study.criterion_names if c in set(coefficients["criterion"])]:
        g = coefficients[coefficients["criterion"] == crit].set_index("term")["estimate"]
        crits.append(CriterionModel(crit, float(g["intercept"]), tuple(float(g[p]) for p in preds)))
    return ModelSet(
        name or study.name,
        "binary",
        predictors,
        tuple(crits),
        study=study.name,
        scale=(study.scale.min, study.scale.max),
        high=tuple(study.scale.high),
    )


def coef_text(x: Any, digits: int = 4) -> str:
    """A coefficient with ``digits`` significant digits (slopes per rpm are small); ``–`` if missing."""
    return apa.fmt_sig(x, digits) if is_finite(x) else "–"


#: Former private name of :func:`coef_text` (imported by ``driveoff_sim.score``).
_coef = coef_text


def coef(x: Any, digits: int = 4) -> Cell:
    """A coefficient cell (significant digits, see :func:`coef_text`)."""
    return Cell(coef_text(x, digits), _raw(x), "num")


def equation_text(intercept: Any, slopes: Iterable[Any], predictors: Iterable[str]) -> str:
    """The linear predictor of a logistic model as text: ``−1.234 + 0.5·mean_jerk − …``.

    Parameters
    ----------
    intercept : float
        Intercept of ``z``.
    slopes : iterable of float
        Slope per predictor [1/unit of the predictor].
    predictors : iterable of str
        Predictor names, in the order of ``slopes``.
    """
    parts = [coef_text(intercept)]
    for b, p in zip(slopes, predictors, strict=True):
        b = float(b)
        parts.append(f" {'−' if b < 0 else '+'} {coef_text(abs(b))}·{p}")
    return "".join(parts)


def table_equation(coefs: pd.DataFrame, crit: str, preds: Sequence[str]) -> str:
    """:func:`equation_text` of criterion ``crit`` from ``tables/logistic.csv`` rows."""
    g = coefs[coefs["criterion"] == crit].set_index("term")["estimate"]
    return equation_text(g.get("intercept"), [g.get(p, math.nan) for p in preds], preds)


def equation_list(equations: Iterable[tuple[str, str]]) -> Markup:
    """An HTML list of ``criterion: z = …`` lines from (criterion, equation text) pairs."""
    items = "".join(
        f'<li><b>{escape(pretty_name(c))}</b>: <span class="equation">z = {escape(z)}</span></li>'
        for c, z in equations
    )
    return Markup(f'<ul class="apa">{items}</ul>')


def _objectivation_section(study: Any, result: Any, model: Any, figs: FigureSink) -> Section:
    ex = _extra(result)
    coefs = ex.get("logistic")
    fit = ex.get("logistic_fit")
    preds = list(study.predictors)
    blocks: list[Block] = []
    high = ", ".join(str(h) for h in study.scale.high)
    units = {p: pretty_unit(study.unit_of(p)) for p in preds}
    pred_txt = predictors_text(study)
    intro = Markup(
        f"Binary logistic regression per criterion (thesis Eq. 2.2): ratings {escape(high)} count as high (1), the "
        f"others as low (0); P(high) = 1 / (1 + e<sup>−z</sup>) with z linear in the predictors {escape(pred_txt)}. "
        "Standard errors are clustered by subject (repeated measures); z, p and the 95 % CIs use them. "
        "The last two columns are SPSS's Wald test (ordinary SE, χ² on 1 df), which treats the "
        "rows as independent: compare them with SPSS's <i>Variables in the Equation</i>."
    )
    eqs = equation_list(
        (c, table_equation(coefs, c, preds))
        for c in study.criterion_names
        if c in set(coefs["criterion"])
    )
    blocks.append(Block("html", eqs))
    cols = [
        Column("criterion", "Criterion"),
        Column("term", "Term"),
        Column("estimate", "b", "num"),
        Column("se", "SE", "num"),
        Column("se_cluster", "SE (clustered)", "num"),
        Column("z", "z", "num"),
        Column("p", "p", "num"),
        Column("ci_low", "95 % CI low", "num"),
        Column("ci_high", "95 % CI high", "num"),
    ]
    has_or = "odds_ratio" in coefs.columns
    if has_or:
        cols.append(Column("odds_ratio", "Odds ratio", "num"))
    has_wald = "wald" in coefs.columns
    if has_wald:
        cols += [
            Column("wald", "Wald (SPSS, SE)", "num"),
            Column("p_wald", "p (SPSS)", "num"),
        ]
    rows = []
    for (_, r), group in zip(coefs.iterrows(), group_starts(coefs["criterion"]), strict=True):
        term = str(r["term"])
        cells = [
            text(pretty_name(r["criterion"])),
            text(term if term == "intercept" else f"{term} [{units.get(term, '')}]"),
            coef(r["estimate"]),
            coef(r["se"], 3),
            coef(r["se_cluster"], 3),
            num(r["z"], 2),
            pcell(r["p"], study.alpha),
            coef(r["ci_low"]),
            coef(r["ci_high"]),
        ]
        if has_or:
            # the intercept's too, as SPSS's Exp(B) of the constant (a "–" cell carried
            # data-v "–" while tables/logistic.csv holds the value, review)
            cells.append(coef(r["odds_ratio"]))
        if has_wald:
            cells += [num(r["wald"], 2), pcell(r["p_wald"], study.alpha)]
        rows.append(Row(cells, group))
    blocks.append(
        Block(
            "table",
            Table("logistic", "Coefficients (slopes per unit of the predictor)", cols, rows),
        )
    )
    if not _empty(fit):
        fit_cols = [c for c in fit.columns if c != "criterion"]
        digits = {
            "n_rows": 0,
            "n_subjects": 0,
            "n_high": 0,
            "log_likelihood": 2,
            "null_log_likelihood": 2,
            "aic": 1,
            "bic": 1,
            "neg2_log_likelihood": 2,
            "hosmer_lemeshow_chi2": 2,
            "hosmer_lemeshow_df": 0,
            "hosmer_lemeshow_groups": 0,
        }
        labels = {
            "kind": "Kind",
            "n_rows": "Rows",
            "n_subjects": "Subjects",
            "n_high": "High",
            "log_likelihood": "log L",
            "null_log_likelihood": "log L₀",
            "mcfadden_r2": "McFadden R²",
            "neg2_log_likelihood": "−2 log L",
            "cox_snell_r2": "Cox & Snell R²",
            "nagelkerke_r2": "Nagelkerke R²",
            "sensitivity": "Sensitivity",
            "specificity": "Specificity",
            "hosmer_lemeshow_chi2": "HL χ²",
            "hosmer_lemeshow_df": "HL df",
            "hosmer_lemeshow_p": "HL p",
            "hosmer_lemeshow_groups": "HL groups",
            "aic": "AIC",
            "bic": "BIC",
            "auc": "AUC",
            "brier": "Brier",
            "accuracy": "Accuracy",
            "cv_log_loss": "LOSO log-loss",
            "cv_auc": "LOSO AUC",
            "separation": "Separation",
            "converged": "Converged",
        }
        # one column per criterion, one row per statistic (as SPSS's model summary): the
        # 26 statistics side by side overflowed the page when printed
        crits = [str(c) for c in fit["criterion"]]
        cols2 = [Column("statistic", "Statistic")] + [
            Column(c, pretty_name(c), "num") for c in crits
        ]
        rows2 = []
        starts = {
            "log_likelihood",
            "aic",
            "auc",
            "hosmer_lemeshow_chi2",
            "cv_log_loss",
            "separation",
        }
        for c in fit_cols:
            group = "group-start" if c in starts and c != fit_cols[0] else ""
            cells = [text(labels.get(c, c))]
            for v in fit[c]:
                if isinstance(v, bool | np.bool_) or isinstance(v, str):
                    cells.append(text(v if isinstance(v, str) else ("yes" if v else "no"), "num"))
                else:
                    cells.append(num(v, digits.get(c, 3)))
            rows2.append(Row(cells, group))
        blocks.append(
            Block(
                "table",
                Table(
                    "logistic_fit",
                    "Fit statistics",
                    cols2,
                    rows2,
                    note="LOSO: leave-one-subject-out cross-validation (out-of-sample quality). AUC, and accuracy, sensitivity "
                    "and specificity at P = 0.5 (SPSS's classification table), in sample. HL: Hosmer–Lemeshow test on "
                    "the deciles of risk (one group per profile when there are at most 10); it assumes independent "
                    "ratings, so with repeated ratings of the same subjects it rejects too often.",
                ),
            )
        )
    items = [
        (pretty_name(r["criterion"]), apa.logistic_sentence(r, html=True))
        for _, r in coefs.iterrows()
    ]
    blocks.append(Block("apa", ApaBlock("APA-style results", items)))
    warnings = ex.get("objectivation_warnings") or []
    if warnings:
        blocks.append(
            Block(
                "html",
                Markup('<div class="error-box">')
                + Markup("<br>").join(escape(w) for w in warnings)
                + Markup("</div>"),
            )
        )

    if model is not None and len(model.predictors) == 2:
        from psychodrive import regions
        from psychodrive.figures import characteristic_maps, region_map

        bounds = regions.default_bounds(model)
        (xn, yn) = model.predictor_names
        xg = np.linspace(*bounds[xn], 121)
        yg = np.linspace(*bounds[yn], 101)
        grid = regions.evaluate_grid(model, {yn: yg, xn: xg})
        probs = {
            c: grid[f"p_{c}"].to_numpy().reshape(len(yg), len(xg)) for c in model.criterion_names
        }
        xl = f"{pretty_name(xn)} [{pretty_unit(model.predictors[0].unit)}]"
        yl = f"{pretty_name(yn)} [{pretty_unit(model.predictors[1].unit)}]"
        ptab = study.profile_table()
        pts = ptab if xn in ptab and yn in ptab else None
        blocks.append(Block("h3", {"id": "maps", "text": "Characteristic maps"}))
        blk = figs.add(
            lambda: characteristic_maps(
                xg, yg, probs, x_label=xl, y_label=yl, points=pts, point_columns=(xn, yn)
            ),
            "characteristic_maps",
            "Characteristic maps of the objectivation models",
            "Characteristic maps (as thesis Fig 3.5): probability of a high rating over the predictor plane; the dashed "
            "line is the 50 % boundary (a panel without one is below or above 50 % throughout, as its note says), "
            "circles are the study's profiles. The plotted box extends the fitted range by "
            "its width on each side: values outside the circles' range are extrapolations.",
        )
        if blk:
            blocks.append(blk)
        if all(c in model.criterion_names for c in regions.REGION_A_RULE):
            ext = regions.region_a(model, bounds)
            blocks.append(Block("h3", {"id": "regions", "text": "Rating regions and region A"}))

            def _ranges(e: Any) -> str:
                return "; ".join(
                    f"{pretty_name(n)} {apa.fmt_num(e.ranges[n][0])}–{apa.fmt_num(e.ranges[n][1])} {pretty_unit(model.predictors[i].unit)}"
                    for i, n in enumerate(e.predictors)
                )

            if ext.exists:
                msg = (
                    "Region A (sporty, comfortable and not jerky) exists within the plotted box: "
                    f"{_ranges(ext)}."
                )
                fitted = {
                    pr.name: tuple(pr.range)
                    for pr in model.predictors
                    if pr.range is not None and pr.range[1] > pr.range[0]
                }
                if len(fitted) == len(model.predictors):
                    inner = regions.region_a(model, fitted)
                    if not inner.exists:
                        msg += " All of it lies outside the fitted range (extrapolation)."
                    elif inner.area < 0.999 * ext.area:
                        share = 100.0 * inner.area / ext.area
                        msg += (
                            f" Within the fitted range (the profiles' levels) it spans {_ranges(inner)}; "
                            f"the rest ({100.0 - share:.0f} % of its area in the box) is extrapolated."
                        )
            else:
                msg = "Region A (sporty, comfortable and not jerky) does not exist within the plotted box."
            blocks.append(Block("html", Markup(f"<p>{escape(msg)}</p>")))
            blk = figs.add(
                lambda: region_map(
                    xg,
                    yg,
                    probs,
                    ext.vertices if ext.exists else None,
                    x_label=xl,
                    y_label=yl,
                    points=pts,
                    point_columns=(xn, yn),
                ),
                "region_map",
                "Division of the predictor plane into rating regions",
                "Division of the drive-off evaluation (as thesis Fig 3.6): 50 % boundaries of each criterion, light tint "
                "on the high-rating side; region A (hatched) is sporty, comfortable and not jerky, the recommended "
                "calibration region for a sporty yet comfortable drive-off.",
            )
            if blk:
                blocks.append(blk)
    elif model is not None:
        blocks.append(
            Block(
                "html",
                Markup("<p>Characteristic maps are drawn for two-predictor models only.</p>"),
            )
        )
    return Section("objectivation", SECTION_TITLES["objectivation"], intro, blocks)


def _validation_section(
    study: Any, result: Any, validation: pd.DataFrame, figs: FigureSink
) -> Section:
    v = validation
    from psychodrive.figures import validation_plot
    from psychodrive.validation import VALIDATION_COLUMNS

    preds = [c for c in v.columns if c not in VALIDATION_COLUMNS]
    blocks: list[Block] = []

    crits = [c for c in study.criterion_names if c in set(v["criterion"])] or list(
        pd.unique(v["criterion"])
    )
    blk = figs.add(
        lambda: validation_plot(v, crits),
        "validation",
        "Validation of the objectivation models",
        "Observed share of high ratings per validation profile with its Wilson 95 % interval, and the model "
        "prediction (as thesis Table 3.8).",
    )
    if blk:
        blocks.append(blk)
    cols = [Column("profile", "Profile", "num")]
    cols += [Column(p, _label_with_unit(study, p), "num") for p in preds]
    cols += [
        Column("criterion", "Criterion"),
        Column("n", "n", "num"),
        Column("n_high", "High", "num"),
        Column("p_observed", "P_E (observed)", "num"),
        Column("ci", "Wilson 95 % CI", "num"),
        Column("p_model", "P_R (model)", "num"),
        Column("within_ci", "P_R in CI"),
        Column("extrapolated", "Extrapolated"),
    ]
    rows = []
    items = []
    for (_, r), group in zip(v.iterrows(), group_starts(v["profile"]), strict=True):
        cells = [text(int(r["profile"]), "num")] + [text(_level(r[p]), "num") for p in preds]
        cells += [
            text(pretty_name(r["criterion"])),
            text(int(r["n"]), "num"),
            text(int(r["n_high"]), "num"),
            _pct(r["p_observed"]),
            Cell(
                f"[{100 * float(r['ci_low']):.1f}, {100 * float(r['ci_high']):.1f}] %",
                f"{_raw(r['ci_low'])}..{_raw(r['ci_high'])}",
                "num",
            ),
            _pct(r["p_model"]),
            Cell(
                badge("yes", "ok") if bool(r["within_ci"]) else badge("no", "bad"),
                _raw(bool(r["within_ci"])),
            ),
            Cell(
                badge("yes", "warn") if bool(r["extrapolated"]) else "no",
                _raw(bool(r["extrapolated"])),
            ),
        ]
        rows.append(Row(cells, group))
        items.append(
            (
                f"Profile {int(r['profile'])}, {pretty_name(r['criterion'])}",
                apa.validation_sentence(
                    r["p_observed"], r["ci_low"], r["ci_high"], r["p_model"], int(r["n"]), html=True
                ),
            )
        )
    n_in = int(v["within_ci"].sum())
    blocks.append(
        Block(
            "table",
            Table(
                "validation",
                "Observed and predicted shares of high ratings",
                cols,
                rows,
                note=f"{n_in} of {len(v)} predictions lie inside the Wilson 95 % interval of the observed share. "
                "Extrapolated: the profile lies outside the predictor range the model was fitted on.",
            ),
        )
    )
    blocks.append(Block("apa", ApaBlock("Results as sentences", items)))
    vname = study.validation or "validation study"
    return Section(
        "validation",
        SECTION_TITLES["validation"],
        f"The fitted models are applied to the held-out profiles of {vname} (thesis Table 3.8).",
        blocks,
    )


def _files_section(
    study: Any,
    result: Any,
    figures: list[RenderedFigure],
    tables: Iterable[str],
    extra_files: Sequence[str],
) -> Section:
    items = []
    for t in tables:
        items.append(f'<li><a href="tables/{escape(t)}.csv">tables/{escape(t)}.csv</a></li>')
    for f in extra_files:
        items.append(f'<li><a href="{escape(f)}">{escape(f)}</a></li>')
    for fig in figures:
        items.append(
            f'<li>{escape(fig.title)}: <a href="figures/{escape(fig.name)}.svg">figures/{escape(fig.name)}.svg</a>, '
            f'<a href="figures/{escape(fig.name)}.png">.png</a></li>'
        )
    return Section(
        "files",
        SECTION_TITLES["files"],
        "Every table and figure of this report as a file (relative to this page).",
        [Block("html", Markup('<ul class="apa">' + "".join(items) + "</ul>"))],
    )


# ------------------------------------------------------------------ assembly


def build_study_report(
    result: Any,
    study: Any,
    *,
    model: Any = None,
    validation: pd.DataFrame | None = None,
    figures: bool = True,
    extra_files: Sequence[str] = (),
) -> Report:
    """Assemble the report of one study from its result objects.

    Parameters
    ----------
    result : psychodrive.analysis.AnalysisResult
        Tables ``descriptives, normality, sphericity, anova, manova, pairwise, edt``
        (``None`` or empty for designs without them), ``n``, ``excluded``,
        ``exclusion_reasons``, ``metadata`` and ``extra`` (``logistic``,
        ``logistic_fit``, optionally ``validation`` and ``model``).
    study : psychodrive.study.Study
        The study definition.
    model : psychodrive.models.ModelSet, optional
        Fitted objectivation model (for the characteristic maps); rebuilt from
        ``extra['logistic']`` when not given.
    validation : DataFrame, optional
        Validation table (:func:`psychodrive.validation.validate_model`);
        defaults to ``extra['validation']``.
    figures : bool
        Render figures (switch off for fast table-only checks).
    extra_files : sequence of str
        Further files to list in the Files section (paths relative to the report).

    Returns
    -------
    Report
    """
    ex = _extra(result)
    figs = FigureSink(figures, stamp=SYNTHETIC_FIGURE_STAMP if study.synthetic else "")
    sections = [_design_section(study, result)]
    if not _empty(_get(result, "descriptives")):
        sections.append(_descriptives_section(study, result, figs))
    if not _empty(_get(result, "normality")):
        sections.append(_normality_section(study, result))
    if not _empty(_get(result, "sphericity")):
        sections.append(_sphericity_section(study, result))
    if not _empty(_get(result, "manova")):
        sections.append(_manova_section(study, result))
    if not _empty(_get(result, "anova")):
        sections.append(_anova_section(study, result))
    if not _empty(_get(result, "pairwise")):
        sections.append(_pairwise_section(study, result, figs))
    if not _empty(_get(result, "edt")):
        sections.append(_edt_section(study, result))
    coefs = ex.get("logistic")
    if not _empty(coefs):
        if model is None:
            model = ex.get("model")
        if model is None and study.predictors:
            model = model_from_coefficients(coefs, study)
        sections.append(_objectivation_section(study, result, model, figs))
    if validation is None:
        validation = ex.get("validation")
    if not _empty(validation):
        sections.append(_validation_section(study, result, validation, figs))
    from psychodrive.analysis import TABLE_NAMES

    tables = [t for t in TABLE_NAMES if not _empty(_get(result, t))]
    tables += [t for t in ("logistic", "logistic_fit") if not _empty(ex.get(t))]
    if not _empty(validation):
        tables.append("validation")
    sections.append(
        _files_section(study, result, figs.figures, tables, ["results.json", *extra_files])
    )

    notices = []
    if study.synthetic:
        notices.append(
            {
                "title": "Reconstructed data — not the original questionnaires",
                "body": Markup(
                    "This study is marked <code>synthetic = true</code>: its ratings were generated by psychodrive's "
                    "seeded latent-variable model (<code>psychodrive synth</code>) to match the summary statistics "
                    "published in the thesis, because the raw questionnaires were never published. The analysis is "
                    "real; the subjects are not. Do not cite these numbers as empirical findings."
                ),
            }
        )
    # the analysis's own warnings (Mauchly undefined, an undefined RM ANOVA, a stale level
    # column of responses.csv, ...) went to stderr and results.json only, not the page
    # (review); the objectivation warnings have their section
    shown = set(ex.get("objectivation_warnings") or [])
    warns = [w for w in (_metadata(result).get("warnings") or []) if w not in shown]
    if warns:
        notices.append(
            {
                "title": "Warnings of the analysis",
                "body": Markup("<br>").join(escape(str(w)) for w in warns),
            }
        )
    n = _get(result, "n")
    meta = f"Study folder {study.path.name} · n = {n} · α = {study.alpha:g} · psychodrive {__version__}"
    return Report(
        title=study.title,
        subtitle=(
            "Repeated-measures analysis report"
            if study.design == "factorial"
            else "Descriptive report (profiles design: no repeated-measures tests)"
        )
        + f" · {len(study.criteria)} criteria · {len(study.profiles)} drive-off profiles",
        meta=meta,
        sections=sections,
        notices=notices,
        footer=Markup("Generated by <b>psychodrive</b> ")
        + escape(__version__)
        + (
            ". Statistics: RM MANOVA/ANOVA with Mauchly's test and GG/HF corrections, Bonferroni pairwise "
            "comparisons, EDT extraction and logistic objectivation as in the thesis, chapter 3."
            if study.design == "factorial"
            else ". Descriptive statistics of a profiles design (thesis chapter 3); the models it "
            "validates are fitted on their own study."
        ),
        figures=figs.figures,
    )


_ENV: Environment | None = None


def template_env() -> Environment:
    """The jinja2 environment of the report templates (``psychodrive/templates``), built once."""
    global _ENV
    if _ENV is None:
        _ENV = Environment(
            loader=PackageLoader("psychodrive", "templates"),
            autoescape=select_autoescape(["html", "j2", "html.j2"]),
            undefined=StrictUndefined,
            trim_blocks=False,
            lstrip_blocks=False,
            keep_trailing_newline=True,
        )
    return _ENV


#: Former private names (imported by ``driveoff_sim.score``).
_env = template_env
_FigureSink = FigureSink


def render_html(report: Report) -> str:
    """Render a :class:`Report` to one self-contained HTML document."""
    tpl = template_env().get_template("report.html.j2")
    return tpl.render(
        title=report.title,
        subtitle=report.subtitle,
        meta=report.meta,
        sections=report.sections,
        notices=report.notices,
        footer=report.footer,
        links=report.links,
        version=__version__,
    )


def write_report(report: Report, out_dir: str | Path, *, page: str = "index.html") -> Path:
    """Write ``out_dir/<page>`` and every figure as ``out_dir/figures/<name>.{svg,png}``.

    Figures are written first and the page last, each atomically, so a page never
    refers to a figure file that is not there.
    """
    out = Path(out_dir)
    for fig in report.figures:
        atomic_write_bytes(out / "figures" / f"{fig.name}.svg", fig.svg)
        atomic_write_bytes(out / "figures" / f"{fig.name}.png", fig.png)
    return atomic_write_text(out / page, render_html(report))


def write_study_report(
    result: Any,
    study: Any,
    out_dir: str | Path,
    *,
    model: Any = None,
    validation: pd.DataFrame | None = None,
    extra_files: Sequence[str] = (),
) -> Path:
    """Build and write a study report: ``out_dir/index.html`` and ``out_dir/figures/``.

    Returns
    -------
    pathlib.Path
        The written ``index.html``.
    """
    rep = build_study_report(
        result, study, model=model, validation=validation, extra_files=extra_files
    )
    return write_report(rep, out_dir)


def report_inputs(
    result: Any, study: Any, out_dir: str | Path
) -> tuple[Any, pd.DataFrame | None, list[str]]:
    """Find the objectivation model and validation table a study report shows.

    The model is the model file ``out_dir/models/objectivation.json`` when it
    belongs to this study (the one ``psychodrive fit`` / the pipeline wrote),
    otherwise it is rebuilt from the ``logistic`` table of the result. The
    validation table is ``result.extra['validation']`` when present; otherwise,
    for a study that names a validation study (a sibling folder), it is computed
    with :func:`psychodrive.validation.validate_study`.

    Returns
    -------
    model : ModelSet or None
    validation : DataFrame or None
    notes : list of str
        Problems met (shown in the report instead of failing it).
    """
    from psychodrive.errors import PsychodriveError

    ex = _extra(result)
    notes: list[str] = []
    model = None
    model_file = Path(out_dir) / "models" / "objectivation.json"
    if model_file.exists():
        from psychodrive.models import load_model

        try:
            m = load_model(model_file)
            if m.study == study.name and tuple(m.predictor_names) == tuple(study.predictors):
                model = m
        except PsychodriveError as exc:
            notes.append(f"model file not used: {exc}")
    if model is None and not _empty(ex.get("logistic")) and study.predictors:
        model = model_from_coefficients(ex["logistic"], study)
    validation = ex.get("validation")
    if _empty(validation) and study.validation and model is not None:
        vdir = study.path.parent / study.validation
        try:
            import warnings

            from psychodrive.study import load_study
            from psychodrive.validation import validate_study

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                validation = validate_study(model, load_study(vdir))
            notes.extend(str(w.message) for w in caught)
        except PsychodriveError as exc:
            notes.append(f"validation against {study.validation} failed: {exc}")
            validation = None
    return model, (None if _empty(validation) else validation), notes


def build_analysis_report(
    result: Any, study: Any, out_dir: str | Path
) -> tuple[Report, dict[str, pd.DataFrame]]:
    """Build (in memory, writing nothing) the ``psychodrive analyze`` report of ``out_dir``.

    Uses :func:`report_inputs`. Returns the report and the tables it adds to
    ``tables/`` (a validation table computed here, not already in ``result.extra``);
    :func:`psychodrive.analysis.run_analyze` writes both.
    """
    out = Path(out_dir)
    model, validation, notes = report_inputs(result, study, out)
    tables: dict[str, pd.DataFrame] = {}
    if validation is not None and _empty(_extra(result).get("validation")):
        tables["validation"] = validation
    extra_files = []
    if (out / "models" / "objectivation.json").exists():
        extra_files.append("models/objectivation.json")
    rep = build_study_report(
        result, study, model=model, validation=validation, extra_files=extra_files
    )
    for note in notes:
        rep.notices.append({"title": "Note", "body": note})
    return rep, tables
