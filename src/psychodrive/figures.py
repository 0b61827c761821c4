"""Report figures: descriptive bar charts, significance matrices, characteristic maps.

Every function takes result tables (the documented columns of
:mod:`psychodrive.analysis` and :mod:`psychodrive.objectivation`) or plain arrays
and returns a matplotlib :class:`~matplotlib.figure.Figure`; :func:`render`
turns a figure into deterministic SVG and PNG bytes and closes it. Nothing here
reads or writes files.

Figures follow the thesis (chapter 3): mean rating per drive-off profile with
±1 SD whiskers (Figs 3.2–3.4, 3.7–3.12), the characteristic maps of the
objectivation models with their 50 % boundary (Fig 3.5) and the division of
the predictor plane into rating regions with region A shaded (Fig 3.6). Every
axis carries its unit in brackets; rating axes carry the scale and anchors.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch, Polygon  # noqa: E402

from psychodrive.apa import fmt_level, fmt_p_bare  # noqa: E402

__all__ = [
    "RenderedFigure",
    "apply_style",
    "pretty_unit",
    "pretty_name",
    "axis_label",
    "render",
    "descriptives_bars",
    "significance_matrix",
    "characteristic_maps",
    "region_map",
    "validation_plot",
]

#: Colours of the criteria in maps (thesis Fig 3.6: sportiness red, jerkiness green,
#: comfort blue); other criteria take the colour-blind palette in order.
CRITERION_COLOURS = {"sportiness": "#c0392b", "jerkiness": "#27864a", "comfort": "#2c6fbb"}

_PNG_DPI = 150
_SIG_COLOURS = ("#08306b", "#2171b5", "#6baed6", "#eeeeee")

_ACRONYMS = {"app": "APP", "em": "EM", "soc": "SOC", "ice": "ICE", "rpm": "rpm"}
_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


@dataclass(frozen=True)
class RenderedFigure:
    """A figure rendered to bytes, with the text the report shows beside it.

    Attributes
    ----------
    name : str
        File stem under ``figures/`` (``descriptives_sportiness``).
    title : str
        Short title (used as the image's alt text).
    caption : str
        Figure caption printed under the image.
    svg : bytes
        SVG document (deterministic: no date, fixed ids).
    png : bytes
        PNG image at 150 dpi.
    """

    name: str
    title: str
    caption: str
    svg: bytes
    png: bytes


_STYLE_APPLIED = False


def apply_style() -> None:
    """Set the seaborn/matplotlib style of all report figures (idempotent)."""
    global _STYLE_APPLIED
    if _STYLE_APPLIED:
        return
    sns.set_theme(context="paper", style="whitegrid", palette="colorblind", font_scale=1.15)
    matplotlib.rcParams.update(
        {
            "svg.hashsalt": "psychodrive",  # deterministic clip-path/glyph ids
            "svg.fonttype": "path",  # self-contained SVG: no font needed to view it
            "figure.dpi": 100,
            "axes.titleweight": "bold",
            "axes.titlesize": 12,
            "axes.labelsize": 11,
            "axes.edgecolor": "#444444",
            "grid.color": "#dddddd",
            "legend.frameon": False,
            "font.family": "DejaVu Sans",
        }
    )
    _STYLE_APPLIED = True


def pretty_unit(unit: str) -> str:
    """Typeset a unit written in ASCII: ``m/s^2`` → ``m/s²``, ``s^-1`` → ``s⁻¹``."""
    out = []
    i = 0
    while i < len(unit):
        if unit[i] == "^":
            j = i + 1
            while j < len(unit) and (unit[j].isdigit() or (unit[j] == "-" and j == i + 1)):
                j += 1
            out.append(unit[i + 1 : j].translate(_SUPERSCRIPTS))
            i = j
        else:
            out.append(unit[i])
            i += 1
    return "".join(out)


def pretty_name(name: str) -> str:
    """Human-readable factor/criterion name: ``max_acceleration`` → ``Max acceleration``."""
    words = [_ACRONYMS.get(w, w) for w in name.split("_")]
    if words and words[0] == name.split("_")[0]:
        words[0] = words[0][:1].upper() + words[0][1:]
    return " ".join(words)


def lower_name(name: str) -> str:
    """:func:`pretty_name` for use inside a sentence: ``response_time`` → ``response time``,
    acronyms kept (``app`` → ``APP``, not ``app``)."""
    words = [_ACRONYMS.get(w, w) for w in name.split("_")]
    return " ".join(words)


def axis_label(name: str, unit: str) -> str:
    """Axis label with the unit in brackets (``[–]`` for dimensionless quantities)."""
    return f"{pretty_name(name)} [{pretty_unit(unit) or '–'}]"


def render(fig: Figure, name: str, title: str, caption: str) -> RenderedFigure:
    """Render ``fig`` to SVG and PNG bytes and close it.

    Output is deterministic for a given matplotlib version: the SVG carries no
    date and hash-salted ids, the PNG no software tag.
    """
    svg_buf = io.BytesIO()
    fig.savefig(svg_buf, format="svg", metadata={"Date": None, "Creator": None})
    # the layout (constrained) is solved by the first save; freeze it for the second
    # (positions are figure-relative, so they hold at any dpi) - halves the layout cost
    fig.set_layout_engine("none")
    png_buf = io.BytesIO()
    fig.savefig(png_buf, format="png", dpi=_PNG_DPI, metadata={"Software": None})
    plt.close(fig)
    return RenderedFigure(name, title, caption, svg_buf.getvalue(), png_buf.getvalue())


# ------------------------------------------------------------------ descriptives


def descriptives_bars(
    descriptives: pd.DataFrame,
    profiles: pd.DataFrame,
    criterion: str,
    *,
    factors: Sequence[tuple[str, str]],
    scale: tuple[int, int],
    anchors: tuple[str, str],
    title: str | None = None,
    group: bool = True,
) -> Figure:
    """Bar chart of the mean rating per drive-off profile with ±1 SD whiskers.

    Bars rise from the scale's lowest point (from 0 on a scale that spans 0, e.g. -3..3),
    so a bar's length is the mean's distance above "lowest rating".

    Parameters
    ----------
    descriptives : DataFrame
        Columns ``criterion, profile, n, mean, sd`` (one row per criterion × profile).
    profiles : DataFrame
        ``profile`` plus one column per factor (the study's profile table).
    criterion : str
        Criterion to plot.
    factors : sequence of (name, unit)
        Factors whose levels label each profile (tick labels, in this order).
    scale : (int, int)
        Rating scale ``(min, max)`` [points].
    anchors : (str, str)
        Low and high anchor words of the criterion.
    title : str, optional
        Axes title; defaults to the criterion name.
    group : bool
        Colour the bars by the fastest-varying factor and separate the blocks of
        the slower one (factorial designs); ``False``: one colour, no separators.

    Returns
    -------
    matplotlib.figure.Figure
        Bars coloured by the level of the fastest-varying factor along the profile
        order, with faint separators between blocks of the slower factor.
    """
    apply_style()
    d = descriptives[descriptives["criterion"] == criterion].merge(
        profiles, on="profile", how="left"
    )
    d = d.sort_values("profile").reset_index(drop=True)
    if d.empty:
        raise ValueError(f"no descriptives for criterion {criterion!r}")
    x = np.arange(len(d))
    names = [f for f, _ in factors if f in d.columns]
    # colour by the factor that changes between neighbouring profiles most often
    colour_by = None
    if names and group:
        changes = {f: int((d[f].diff().fillna(0) != 0).sum()) for f in names}
        colour_by = max(names, key=lambda f: (changes[f], -names.index(f)))
    palette = sns.color_palette("colorblind", 8)
    if colour_by is not None:
        levels = sorted(pd.unique(d[colour_by]))
        colours = [palette[levels.index(v) % len(palette)] for v in d[colour_by]]
    else:
        levels, colours = [], [palette[0]] * len(d)

    lo, hi = scale
    # a bar's length is the distance from the scale's lowest point (a mean of 1 on a 1-5
    # scale is no bar); on a bipolar scale (-3..3) bars start at its neutral 0
    base = 0 if lo <= 0 <= hi else lo
    width = max(6.4, 0.62 * len(d) + 3.6)
    fig, ax = plt.subplots(figsize=(width, 3.9), layout="constrained")
    ax.bar(
        x,
        d["mean"] - base,
        bottom=base,
        width=0.68,
        color=colours,
        edgecolor="#333333",
        linewidth=0.6,
        zorder=2,
    )
    ax.errorbar(
        x,
        d["mean"],
        yerr=d["sd"].fillna(0),
        fmt="none",
        ecolor="black",
        elinewidth=1.1,
        capsize=4,
        zorder=3,
    )
    # separators between blocks of the slow factor(s)
    others = [f for f in names if f != colour_by]
    if others and colour_by is not None:
        block = d[others].astype(float).to_numpy()
        for i in range(1, len(d)):
            if not np.array_equal(block[i], block[i - 1]):
                ax.axvline(i - 0.5, color="#999999", linewidth=0.8, linestyle=(0, (3, 3)), zorder=1)

    # whiskers reaching past the scale's ends are cut at the axis
    ax.set_ylim(lo, hi + 0.75 * max(1, (hi - lo) // 10))
    # anchors on the end ticks keep the axis label short enough for any anchor words; a
    # long scale (0-100) gets a tick every 2, 5, 10, ... points
    step = next(s for s in (1, 2, 5, 10, 20, 25, 50, 100) if (hi - lo) / s <= 10)
    ticks = list(range(lo, hi + 1, step))
    if ticks[-1] != hi:
        ticks.append(hi)
    ylabels = [str(v) for v in ticks]
    ylabels[0] = f"{lo} {anchors[0]}"
    ylabels[-1] = f"{hi} {anchors[1]}"
    ax.set_yticks(ticks, ylabels)
    ax.set_ylabel("Mean rating [scale points]")
    tick = []
    for _, row in d.iterrows():
        lines = [f"{int(row['profile'])}"] + [fmt_level(row[f]) for f in names]
        tick.append("\n".join(lines))
    ax.set_xticks(x, tick)
    ax.set_xlim(-0.6, len(d) - 0.4)
    ax.set_xlabel("Drive-off profile [no.] and its factor levels")
    ax.grid(axis="x", visible=False)
    ax.set_title(title or pretty_name(criterion), loc="left")
    if colour_by is not None and len(levels) > 1:
        unit = dict(factors).get(colour_by, "")
        handles = [
            Patch(
                facecolor=palette[i % len(palette)],
                edgecolor="#333333",
                label=f"{fmt_level(v)} {pretty_unit(unit)}",
            )
            for i, v in enumerate(levels)
        ]
        colours_key = ax.legend(
            handles=handles,
            title=pretty_name(colour_by),
            loc="upper left",
            bbox_to_anchor=(1.0, 1.0),
            fontsize=9,
            title_fontsize=9,
            alignment="left",
        )
        ax.add_artist(colours_key)
    # the tick-label key is the axes' own legend, so the layout makes room for it
    # (it is the wider of the two)
    blank = matplotlib.lines.Line2D([], [], linestyle="none")
    key_rows = ["profile no."] + [
        f"{pretty_name(f)} [{pretty_unit(u)}]" for f, u in factors if f in names
    ]
    ax.legend(
        handles=[blank] * (len(key_rows) + 1),
        labels=[f"line {k + 1}: {t}" for k, t in enumerate(key_rows)] + ["whiskers: ±1 SD"],
        title="Tick labels",
        loc="lower left",
        bbox_to_anchor=(1.0, 0.0),
        handlelength=0,
        handletextpad=0,
        fontsize=8.5,
        title_fontsize=9,
        alignment="left",
    )
    return fig


# ------------------------------------------------------------ pairwise matrix


def significance_matrix(
    pairwise: pd.DataFrame,
    factor: str,
    unit: str,
    levels: Sequence[float],
    criteria: Sequence[str],
    *,
    alpha: float = 0.05,
) -> Figure:
    """Matrix of Bonferroni-adjusted pairwise p values, one panel per criterion.

    Parameters
    ----------
    pairwise : DataFrame
        Columns ``criterion, factor, level_a, level_b, mean_diff, p_bonf``.
    factor, unit : str
        The factor whose levels are compared, and its unit.
    levels : sequence of float
        The factor's levels (axis order).
    criteria : sequence of str
        Criteria, one panel each.
    alpha : float
        Significance level [-].

    Returns
    -------
    matplotlib.figure.Figure
        Lower-triangle cells coloured by significance class and annotated with
        *p* (Bonferroni) and the mean difference (row level − column level).
    """
    apply_style()
    levels = [float(v) for v in levels]
    k = len(levels)
    pw = pairwise[pairwise["factor"] == factor]
    cmap = ListedColormap(list(_SIG_COLOURS))
    bounds = [0.0, 0.001, 0.01, alpha, 1.0 + 1e-9]
    if alpha <= 0.01:
        bounds = [0.0, min(0.001, alpha / 10), alpha / 2, alpha, 1.0 + 1e-9]
    norm = BoundaryNorm(bounds, cmap.N)
    panel = 1.05 + 0.62 * k
    fig, axes = _panel_row(len(criteria), (panel * len(criteria) + 1.4, panel + 0.45))
    labels = [fmt_level(v) for v in levels]
    for ax, crit in zip(axes, criteria, strict=True):
        mat = np.full((k, k), np.nan)
        diff = np.full((k, k), np.nan)
        for _, r in pw[pw["criterion"] == crit].iterrows():
            ia = _index_of(levels, r["level_a"])
            ib = _index_of(levels, r["level_b"])
            if ia is None or ib is None:
                continue
            i, j = max(ia, ib), min(ia, ib)
            mat[i, j] = r["p_bonf"]
            # difference of the row (higher) level minus the column (lower) level
            diff[i, j] = r["mean_diff"] if ia == i else -r["mean_diff"]
        masked = np.ma.masked_invalid(mat)
        ax.pcolormesh(masked, cmap=cmap, norm=norm, edgecolors="white", linewidth=2)
        for i in range(k):
            for j in range(k):
                if np.isfinite(mat[i, j]):
                    p = mat[i, j]
                    dark = p < bounds[2]
                    ptxt = fmt_p_bare(p)  # as in the tables: <.001, .032, >.999
                    d = diff[i, j] if abs(diff[i, j]) >= 0.005 else 0.0  # no "−0.00"
                    ax.text(
                        j + 0.5,
                        i + 0.5,
                        f"p {ptxt if ptxt[0] in '<>' else '= ' + ptxt}\nΔ {d:+z.2f}".replace(
                            "-", "−"
                        ).replace("+0.00", "0.00"),
                        ha="center",
                        va="center",
                        fontsize=8,
                        color="white" if dark else "#222222",
                        fontweight="bold" if p < alpha else "normal",
                    )
        ax.set_xlim(0, k)
        ax.set_ylim(k, 0)
        ax.set_xticks(np.arange(k) + 0.5, labels)
        ax.set_yticks(np.arange(k) + 0.5, labels)
        ax.set_aspect("equal")
        ax.grid(False)
        ax.set_title(pretty_name(crit), loc="left")
        ax.set_xlabel(axis_label(factor, unit))
        ax.set_ylabel(axis_label(factor, unit))
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)

    # the labels follow the bins actually used (for alpha <= .01 the bins are scaled to it)
    def _bound(b: float) -> str:  # .001, .0025, .000001: no leading zero, never empty
        return np.format_float_positional(b, precision=4, fractional=False, trim="-").removeprefix(
            "0"
        )

    bin_labels = [f"p < {_bound(b)}" for b in bounds[1:4]] + [f"n.s. (p ≥ {_bound(alpha)})"]
    handles = [
        Patch(facecolor=c, edgecolor="#999999", label=lab)
        for c, lab in zip(_SIG_COLOURS, bin_labels, strict=True)
    ]
    fig.legend(
        handles=handles,
        title="Bonferroni p",
        loc="outside right center",
        fontsize=9,
        title_fontsize=9,
    )
    return fig


def _index_of(levels: Sequence[float], value: float) -> int | None:
    for i, v in enumerate(levels):
        if abs(float(value) - v) <= 1e-9 * max(1.0, abs(v)):
            return i
    return None


# ------------------------------------------------------- characteristic maps


def _panel_row(
    n: int, figsize: tuple[float, float], *, sharey: bool = False
) -> tuple[Figure, np.ndarray]:
    """A figure of ``n`` panels side by side (constrained layout) and its row of axes.

    ``figsize`` is the whole figure's (width, height) [in].
    """
    fig, axes = plt.subplots(
        1, n, figsize=figsize, layout="constrained", squeeze=False, sharey=sharey
    )
    return fig, axes[0]


def _profile_points(
    ax: Axes, points: pd.DataFrame, columns: tuple[str, str], size: float, **kwargs: object
) -> None:
    """Overlay the study's profiles (white circles) on a predictor-plane panel.

    ``size`` is the marker area [pt²]; ``kwargs`` go to :meth:`~matplotlib.axes.Axes.scatter`.
    Profiles on the panel's edge (e.g. no flare) are drawn whole, not cut in half.
    """
    # unclipped, so only the profiles inside the panel (1 % tolerance) are drawn: a model
    # file without fitted ranges gets a default box the profiles may lie outside of
    xs = points[columns[0]].to_numpy(dtype=float)
    ys = points[columns[1]].to_numpy(dtype=float)
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    tx, ty = 0.01 * (x1 - x0), 0.01 * (y1 - y0)
    inside = (xs >= x0 - tx) & (xs <= x1 + tx) & (ys >= y0 - ty) & (ys <= y1 + ty)
    kwargs.setdefault("clip_on", False)
    ax.scatter(
        xs[inside],
        ys[inside],
        s=size,
        facecolor="white",
        edgecolor="black",
        linewidth=0.8,
        zorder=3,
        **kwargs,
    )


def _label_spot(
    cs: Any,
    x: np.ndarray,
    y: np.ndarray,
    points: pd.DataFrame,
    columns: tuple[str, str],
) -> tuple[float, float] | None:
    """A point of the contour ``cs`` for its label: inside the middle 80 % of the panel and
    as far as possible from the profile points (distances in panel fractions); ``None``
    when the contour has no vertex there."""
    segs = [np.asarray(sg) for sg in cs.allsegs[0] if len(sg)]
    if not segs:
        return None
    v = np.concatenate(segs)
    span = np.array([x.max() - x.min(), y.max() - y.min()], dtype=float)
    span[span == 0] = 1.0
    lo = np.array([x.min(), y.min()], dtype=float)
    f = (v - lo) / span
    ok = ((f > 0.1) & (f < 0.9)).all(axis=1)
    if not ok.any():
        return None
    f, v = f[ok], v[ok]
    pts = points[list(columns)].to_numpy(dtype=float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return None
    fp = (pts - lo) / span
    fp = fp[((fp >= -0.01) & (fp <= 1.01)).all(axis=1)]  # the profiles drawn on the panel
    if not len(fp):
        return None
    d = np.sqrt(((f[:, None, :] - fp[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    k = int(np.argmax(d))
    return float(v[k, 0]), float(v[k, 1])


def _criterion_colour(name: str, i: int) -> str:
    if name in CRITERION_COLOURS:
        return CRITERION_COLOURS[name]
    return matplotlib.colors.to_hex(sns.color_palette("colorblind", 10)[(i + 3) % 10])


def characteristic_maps(
    x: np.ndarray,
    y: np.ndarray,
    probabilities: Mapping[str, np.ndarray],
    *,
    x_label: str,
    y_label: str,
    points: pd.DataFrame | None = None,
    point_columns: tuple[str, str] | None = None,
) -> Figure:
    """Characteristic map of each criterion: P(high rating) over the predictor plane.

    Parameters
    ----------
    x, y : ndarray
        1-D grids of the two predictors (``x`` along the horizontal axis).
    probabilities : mapping
        Criterion → array ``(len(y), len(x))`` of P(high rating) [0–1].
    x_label, y_label : str
        Axis labels with units.
    points : DataFrame, optional
        Design points to overlay (e.g. the study's profiles).
    point_columns : (str, str), optional
        Columns of ``points`` holding the x and y values.

    Returns
    -------
    matplotlib.figure.Figure
        One filled-contour panel per criterion (10 % bands), the 50 % boundary as a
        bold dashed line, a shared colour bar in percent.
    """
    apply_style()
    crits = list(probabilities)
    fig, axes = _panel_row(len(crits), (3.5 * len(crits) + 1.2, 3.7), sharey=True)
    levels = np.linspace(0, 100, 11)
    cf = None
    for i, (ax, crit) in enumerate(zip(axes, crits, strict=True)):
        P = 100 * np.asarray(probabilities[crit], dtype=float)
        cf = ax.contourf(x, y, P, levels=levels, cmap="RdYlBu_r", vmin=0, vmax=100)
        cf.set_rasterized(True)  # keeps the SVG small; lines and text stay vector
        if np.nanmin(P) < 50 < np.nanmax(P):
            cs = ax.contour(x, y, P, levels=[50], colors="black", linewidths=1.8, linestyles="--")
            spot = None
            if points is not None and point_columns is not None:
                spot = _label_spot(cs, x, y, points, point_columns)
            if spot is None:
                ax.clabel(cs, fmt="50 %%", fontsize=8, inline=True)
            else:  # away from the profile circles (the label sat on one)
                ax.clabel(cs, fmt="50 %%", fontsize=8, inline=True, manual=[spot])
        elif np.isfinite(P).any():  # no boundary to draw: say which side the panel is on
            side = "<" if np.nanmax(P) <= 50 else ">"
            ax.text(
                0.03,
                0.04,
                f"P {side} 50 % everywhere here",
                transform=ax.transAxes,
                fontsize=8,
                bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.6", "alpha": 0.9},
            )
        if points is not None and point_columns is not None:
            _profile_points(ax, points, point_columns, 22, label="study profiles")
        ax.set_title(
            f"P({lower_name(crit)} rating high)",
            loc="left",
            color=_criterion_colour(crit, i),
        )
        ax.set_xlabel(x_label)
        if i == 0:
            ax.set_ylabel(y_label)
        ax.grid(False)
    cbar = fig.colorbar(cf, ax=axes.tolist(), shrink=0.92, pad=0.02)
    cbar.set_label("Probability of a high rating [%]")
    return fig


def region_map(
    x: np.ndarray,
    y: np.ndarray,
    probabilities: Mapping[str, np.ndarray],
    region_a: np.ndarray | None,
    *,
    x_label: str,
    y_label: str,
    region_label: str = "A: sporty, comfortable, not jerky",
    points: pd.DataFrame | None = None,
    point_columns: tuple[str, str] | None = None,
) -> Figure:
    """Division of the predictor plane by the 50 % boundaries, region A shaded (Fig 3.6).

    Parameters
    ----------
    x, y : ndarray
        1-D predictor grids.
    probabilities : mapping
        Criterion → ``(len(y), len(x))`` array of P(high rating) [0–1].
    region_a : ndarray or None
        Vertices ``(m, 2)`` (x, y) of the region-A polygon, e.g. from
        :func:`psychodrive.regions.region_a`; nothing drawn when ``None`` or empty.
    x_label, y_label : str
        Axis labels with units.
    region_label : str
        Legend text of region A.
    points, point_columns
        Optional design points to overlay.

    Returns
    -------
    matplotlib.figure.Figure
        Each criterion's 50 % boundary in its colour with a light tint on its
        high-rating side; region A hatched and labelled.
    """
    apply_style()
    fig, ax = plt.subplots(figsize=(7.0, 5.0), layout="constrained")
    handles = []
    for i, (crit, prob) in enumerate(probabilities.items()):
        P = np.asarray(prob, dtype=float)
        colour = _criterion_colour(crit, i)
        if np.nanmax(P) >= 0.5:
            tint = ax.contourf(x, y, P, levels=[0.5, 1.0 + 1e-9], colors=[colour], alpha=0.08)
            tint.set_rasterized(True)
        name = lower_name(crit)
        if np.nanmin(P) < 0.5 < np.nanmax(P):
            ax.contour(x, y, P, levels=[0.5], colors=[colour], linewidths=2.0)
            label = f"P({name}) = 50 %"
        else:  # no boundary in the plotted box: say which side the box is on
            label = f"P({name}) {'≥' if np.nanmin(P) >= 0.5 else '<'} 50 % everywhere here"
        handles.append(
            matplotlib.lines.Line2D(
                [],
                [],
                color=colour,
                linewidth=2,
                linestyle="-" if "everywhere" not in label else (0, (1, 2)),
                label=label,
            )
        )
    if region_a is not None and len(region_a) >= 3:
        poly = np.asarray(region_a, dtype=float)
        ax.add_patch(
            Polygon(
                poly,
                closed=True,
                facecolor="#f1c40f",
                alpha=0.55,
                edgecolor="#7a6000",
                hatch="//",
                zorder=2,
            )
        )
        cx, cy = poly.mean(axis=0)
        ax.text(
            cx,
            cy,
            "A",
            fontsize=16,
            fontweight="bold",
            ha="center",
            va="center",
            color="#333333",
            zorder=4,
        )
        handles.append(
            Patch(
                facecolor="#f1c40f", alpha=0.55, hatch="//", edgecolor="#333333", label=region_label
            )
        )
    if points is not None and point_columns is not None:
        _profile_points(ax, points, point_columns, 24)
        handles.append(
            matplotlib.lines.Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                markerfacecolor="white",
                markeredgecolor="black",
                label="study profiles",
            )
        )
    ax.set_xlim(float(np.min(x)), float(np.max(x)))
    ax.set_ylim(float(np.min(y)), float(np.max(y)))
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=9)
    ax.set_title("Rating regions", loc="left")
    return fig


# -------------------------------------------------------------- validation


def validation_plot(table: pd.DataFrame, criteria: Sequence[str]) -> Figure:
    """Observed share of high ratings (Wilson 95 % CI) against the model prediction.

    Parameters
    ----------
    table : DataFrame
        Columns ``profile, criterion, p_observed, ci_low, ci_high, p_model``
        (fractions 0–1).
    criteria : sequence of str
        Criteria, one panel each.

    Returns
    -------
    matplotlib.figure.Figure
    """
    apply_style()
    fig, axes = _panel_row(len(criteria), (3.1 * len(criteria) + 0.6, 3.3), sharey=True)
    for i, (ax, crit) in enumerate(zip(axes, criteria, strict=True)):
        t = table[table["criterion"] == crit].sort_values("profile")
        xs = np.arange(len(t))
        obs = 100 * t["p_observed"].to_numpy(dtype=float)
        lo = 100 * t["ci_low"].to_numpy(dtype=float)
        hi = 100 * t["ci_high"].to_numpy(dtype=float)
        ax.errorbar(
            xs,
            obs,
            yerr=[obs - lo, hi - obs],
            fmt="o",
            color="#333333",
            capsize=4,
            label="observed (Wilson 95 % CI)",
        )
        ax.scatter(  # beside its interval, so that a diamond never hides a whisker cap
            xs + 0.2,
            100 * t["p_model"].to_numpy(dtype=float),
            marker="D",
            s=36,
            color=_criterion_colour(crit, i),
            zorder=3,
        )
        ax.set_xticks(xs, [str(int(p)) for p in t["profile"]])
        ax.set_xlim(-0.5, len(t) - 0.5)
        ax.set_ylim(-3, 103)
        ax.set_xlabel("Validation profile [no.]")
        if i == 0:
            ax.set_ylabel("Share of high ratings [%]")
        ax.set_title(pretty_name(crit), loc="left")
    handles, labels = axes[0].get_legend_handles_labels()
    # the model's diamonds take each panel's colour: a neutral one stands for them all
    handles.append(matplotlib.lines.Line2D([], [], marker="D", ls="", ms=6, color="0.45"))
    labels.append("model (in the panel's colour)")
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=9)
    return fig
