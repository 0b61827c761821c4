"""Figures of the drive-off simulation: speeds/torques (Figs. 5.2-5.3) and cooling (Fig. 5.5).

Every function returns ``{suffix: bytes}`` for PNG and SVG so the caller writes the files
atomically (nothing is written here).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from driveoff_sim.experiments import EM_LABELS, DriveoffResult  # noqa: E402

__all__ = ["driveoff_figure", "cooling_figure"]

_TITLE = {False: "without EM", True: "with EM"}


def _render(fig: plt.Figure) -> dict[str, bytes]:
    from driveoff_sim.params import stamp_reconstructed

    stamp_reconstructed(fig)
    out = {}
    for fmt in ("png", "svg"):
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=100)
        out[fmt] = buf.getvalue()
    plt.close(fig)
    return out


def driveoff_figure(
    results: Sequence[DriveoffResult], title: str, em_limit_Nm: float | None = None
) -> dict[str, bytes]:
    """Speed and torque diagrams, without/with EM (columns), one colour per APP (Figs. 5.2/5.3).

    Top row: engine (solid) and clutch-output (dashed) speed [rpm]; bottom row: ICE
    (solid), clutch (dashed) and EM (dotted) torque [N·m]; each curve up to one second
    after the end of its drive-off (marked by a dot on the engine speed). The style is the
    study reports' (:func:`psychodrive.figures.apply_style`).

    Parameters
    ----------
    results : sequence of DriveoffResult
        The drive-offs (one per APP and mode).
    title : str
        First line of the figure title.
    em_limit_Nm : float, optional
        The EM's torque limit [N·m]: drawn as a grey line on the with-EM torque panel and
        labelled with the APPs whose EM torque lies on it (their dotted curves coincide
        there).
    """
    from psychodrive.figures import apply_style

    apply_style()
    apps = sorted({r.app_pct for r in results})
    modes = sorted({r.em for r in results})
    # shared axes per row: the modes side by side compare at one scale
    fig, axes = plt.subplots(
        2, len(modes), figsize=(5.4 * len(modes), 7.0), squeeze=False, sharex=True, sharey="row"
    )
    for j, em in enumerate(modes):
        ax_s, ax_t = axes[0, j], axes[1, j]
        at_limit: list[float] = []
        for k, app in enumerate(apps):
            r = next((x for x in results if x.app_pct == app and x.em == em), None)
            if r is None:
                continue
            color = f"C{k % 10}"
            tr = r.trace
            end = r.metrics["duration_s"]
            t_max = (end + 1.0) if end == end else float(tr["time_s"].iloc[-1])
            tr = tr[tr["time_s"] <= t_max]
            tr = tr.iloc[:: max(1, len(tr) // 600)]  # ~600 points per curve are plenty
            t = tr["time_s"]
            ax_s.plot(t, tr["engine_speed_rpm"], color=color, label=f"APP {app:g} %")
            ax_s.plot(t, tr["clutch_speed_rpm"], color=color, ls="--")
            if end == end:
                ax_s.plot(
                    [end],
                    [float(np.interp(end, t, tr["engine_speed_rpm"]))],
                    "o",
                    color=color,
                    ms=4,
                )
            ax_t.plot(t, tr["engine_torque_Nm"], color=color)
            ax_t.plot(t, tr["clutch_torque_Nm"], color=color, ls="--")
            if em:
                ax_t.plot(t, tr["em_torque_Nm"], color=color, ls=":")
                during = tr["em_torque_Nm"][t <= (end if end == end else t_max)]
                if em_limit_Nm is not None and (during >= em_limit_Nm - 0.05).mean() > 0.25:
                    at_limit.append(app)
        if em and em_limit_Nm is not None:
            ax_t.axhline(em_limit_Nm, color="0.55", lw=0.8, zorder=0)
            on = f": APP {', '.join(f'{a:g}' for a in at_limit)} % on it" if at_limit else ""
            # a legend entry, not a label on the line: the curves crowd the line
            limit = plt.Line2D([], [], color="0.55", lw=0.8)
            ax_t.legend(
                [limit], [f"EM limit {em_limit_Nm:g} N·m{on}"], fontsize=8, loc="upper left"
            )
        ax_s.set_title(_TITLE[em], fontsize=10)
        ax_s.set_ylabel("speed [rpm]")
        ax_t.set_ylabel("torque [N·m]")
        ax_t.set_xlabel("time [s]")
        for ax in (ax_s, ax_t):
            ax.grid(alpha=0.3)
        ax_s.legend(fontsize=8, loc="lower right")
    fig.suptitle(
        f"{title}\nspeeds: engine solid, clutch output dashed (dot = end of drive-off); "
        "torques: ICE solid, clutch dashed, EM dotted",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.08, right=0.98, top=0.89, bottom=0.08, wspace=0.22, hspace=0.18)
    return _render(fig)


def cooling_figure(curves: pd.DataFrame, app_pct: float) -> dict[str, bytes]:
    """Clutch temperature over time per oil flow, without (blue) and with (green) EM (Fig. 5.5)."""
    from psychodrive.figures import apply_style

    apply_style()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    flows = sorted(curves["oil_flow_l_per_min"].unique())
    cmaps = {EM_LABELS[False]: plt.get_cmap("Blues"), EM_LABELS[True]: plt.get_cmap("Greens")}
    for k, flow in enumerate(flows):
        shade = 0.45 + 0.5 * (k + 1) / len(flows)
        for em_label, cmap in cmaps.items():
            c = curves[(curves["oil_flow_l_per_min"] == flow) & (curves["em"] == em_label)]
            ax.plot(
                c["time_s"],
                c["clutch_temperature_C"],
                color=cmap(shade),
                label=f"{flow:g} l/min, {em_label.replace('_', ' ').replace(' em', ' EM')}",
            )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("clutch surface temperature [°C]")
    ax.set_title(f"Cooling at reduced oil flow, APP {app_pct:g} % (cf. Fig. 5.5)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.12)
    return _render(fig)
