"""Subjective and ecological scoring of simulated drive-offs (thesis 5.1.2, Tables 5.2 and 5.5).

The join of the two halves of the product: the simulator's drive-offs
(:func:`driveoff_sim.experiments.sweep`, metrics from the one metrics function
:func:`driveoff_sim.metrics.driveoff_metrics`) are scored with an objectivation
model set through psychodrive's loader and scorer
(:func:`psychodrive.models.load_model`, :func:`psychodrive.scoring.score_table`:
``p_<criterion>``, ``region``, ``extrapolated``) and joined with the ecological
criteria of the same drive-off: clutch heat, maximum clutch temperature, drive-off
fuel and electric energy, overall efficiency (Eq. 5.1) and, on request, the
SOC-neutral effective fuel saving of the EM support (Table 5.4, :mod:`driveoff_sim.fuel`).

* :func:`simulate_driveoffs` — the drive-off table (cached per process: the pipeline
  scores the same drive-offs with several models).
* :func:`join_scores` — drive-off table + model (+ fuel table) → the ``scores.csv`` table.
* :func:`findings` — the qualitative statements of thesis 5.1.2, checked on a scores table.
* :func:`build_scores_report` / :func:`score_driveoffs` — the ``scores.csv`` +
  ``index.html`` output of ``driveoff-sim score`` and of the pipeline's scoring step.
* :func:`rich_scores_tables` — the terminal tables.

Column contract of ``scores.csv`` (one row per drive-off):
``app_pct, em, max_acceleration_mps2, mean_jerk_mps3, response_time_ms``, then the
metric columns of any further model predictor (e.g. ``engine_speed_flare_rpm`` for a
study-3 model), one ``p_<criterion>`` per criterion of the model (published model:
``p_sportiness, p_jerkiness, p_comfort``), ``region, extrapolated, heat_J,
max_clutch_temperature_C, fuel_g, electric_energy_J, overall_efficiency_pct`` and, with
the fuel experiment, ``effective_fuel_saving_g``.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from markupsafe import Markup, escape

from psychodrive.errors import InputError, PsychodriveError

__all__ = [
    "EFFICIENCY_COLUMNS",
    "BASE_COLUMNS",
    "ECOLOGICAL_COLUMNS",
    "FUEL_COLUMN",
    "EM_MODES",
    "Finding",
    "em_modes",
    "score_columns",
    "simulate_driveoffs",
    "fuel_savings",
    "join_scores",
    "findings",
    "heat_reduction",
    "build_scores_report",
    "score_driveoffs",
    "rich_scores_tables",
    "ScoresPage",
    "mean_heat_reduction_pct",
    "tradeoff_map",
    "probability_tradeoffs",
]

#: Identification and dynamics columns that lead every scores table.
BASE_COLUMNS = (
    "app_pct",
    "em",
    "max_acceleration_mps2",
    "mean_jerk_mps3",
    "response_time_ms",
)
#: Ecological criteria of each drive-off (thesis Tables 5.3, 5.5; Eq. 5.1).
ECOLOGICAL_COLUMNS = (
    "heat_J",
    "max_clutch_temperature_C",
    "fuel_g",
    "electric_energy_J",
    "overall_efficiency_pct",
)
#: Engine and motor efficiency of each drive-off (Table 5.5), shown on the HTML page only.
EFFICIENCY_COLUMNS = ("ice_efficiency_pct", "em_efficiency_pct")
#: SOC-neutral effective fuel saving of the EM support (Table 5.4), with ``--with-fuel``.
FUEL_COLUMN = "effective_fuel_saving_g"
#: How the fuel-saving errors name what was asked for and how to go on without it; the
#: same words from the command line (``--with-fuel``) and the Python API (``with_fuel``).
_FUEL_WHAT = "fuel saving (driveoff-sim score --with-fuel, score.fuel_savings())"
_FUEL_WITHOUT = "score without it (no --with-fuel; score.score_driveoffs(..., with_fuel=False))"
#: ``--em`` choices → motor availability per run (``False`` = without EM).
EM_MODES: dict[str, tuple[bool, ...]] = {"off": (False,), "on": (True,), "both": (False, True)}

_EM_LABELS = {False: "without_em", True: "with_em"}
#: Stems of the figures a scores page may draw (``figures/<stem>.svg`` / ``.png``).
SCORE_FIGURES = ("driveoffs_on_regions", "probability_vs_heat_fuel")
#: Every file a scores folder may hold (the figures of an earlier run that this one does not
#: draw are removed; the command checks them all against its inputs).
SCORE_OUTPUTS = (
    "scores.csv",
    "index.html",
    *(f"figures/{n}.{ext}" for n in SCORE_FIGURES for ext in ("svg", "png")),
)
_UNITS = {
    "app_pct": "%",
    "max_acceleration_mps2": "m/s^2",
    "mean_jerk_mps3": "m/s^3",
    "response_time_ms": "ms",
    "engine_speed_plateau_rpm": "rpm",
    "engine_speed_flare_rpm": "rpm",
    "heat_J": "J",
    "max_clutch_temperature_C": "°C",
    "fuel_g": "g",
    "electric_energy_J": "J",
    "overall_efficiency_pct": "%",
    "ice_efficiency_pct": "%",
    "em_efficiency_pct": "%",
    FUEL_COLUMN: "g",
}
_LABELS = {
    "app_pct": "APP",
    "em": "EM",
    "max_acceleration_mps2": "Max. acc.",
    "mean_jerk_mps3": "Mean jerk",
    "response_time_ms": "Resp. time",
    "engine_speed_plateau_rpm": "Plateau",
    "engine_speed_flare_rpm": "Flare",
    "region": "Region",
    "extrapolated": "Extrap.",
    "heat_J": "Heat",
    "max_clutch_temperature_C": "Max. clutch temp.",
    "fuel_g": "Fuel",
    "electric_energy_J": "Electric energy",
    "overall_efficiency_pct": "η overall",
    "ice_efficiency_pct": "η ICE",
    "em_efficiency_pct": "η EM",
    FUEL_COLUMN: "Eff. fuel saving",
}
_DIGITS = {
    "app_pct": 0,
    "max_acceleration_mps2": 2,
    "mean_jerk_mps3": 2,
    "response_time_ms": 0,
    "engine_speed_plateau_rpm": 0,
    "engine_speed_flare_rpm": 0,
    "heat_J": 0,
    "max_clutch_temperature_C": 2,
    "fuel_g": 3,
    "electric_energy_J": 0,
    "overall_efficiency_pct": 2,
    "ice_efficiency_pct": 2,
    "em_efficiency_pct": 2,
    FUEL_COLUMN: 3,
}


def em_modes(em: str) -> tuple[bool, ...]:
    """Motor availability of the runs for an ``--em`` choice (``on``, ``off``, ``both``)."""
    try:
        return EM_MODES[str(em).lower()]
    except KeyError:
        raise PsychodriveError(
            f"--em {em!r}: expected on (motor available), off (motor disabled) or both"
        ) from None


def _model(model: Any) -> Any:
    from psychodrive.models import load_model

    return load_model(model)


def score_columns(model: Any, *, with_fuel: bool = False) -> list[str]:
    """Columns of the scores table for a model set, in order (see the module docstring).

    Parameters
    ----------
    model : ModelSet, "published" or path
        The objectivation model set.
    with_fuel : bool
        Append :data:`FUEL_COLUMN`.

    Returns
    -------
    list of str
    """
    m = _model(model)
    extra = [p.column for p in m.predictors if p.column not in BASE_COLUMNS]
    cols = [
        *BASE_COLUMNS,
        *dict.fromkeys(extra),
        *(f"p_{c}" for c in m.criterion_names),
        "region",
        "extrapolated",
        *ECOLOGICAL_COLUMNS,
    ]
    if with_fuel:
        cols.append(FUEL_COLUMN)
    return cols


# ------------------------------------------------------------------ simulation

_SIM_CACHE: dict[tuple, tuple[Any, pd.DataFrame]] = {}


def _vehicle(vehicle: Any) -> tuple[Any, Any]:
    """(Vehicle object, cache key) from ``None``, a path or a Vehicle."""
    from driveoff_sim.params import default_vehicle, load_vehicle

    if vehicle is None:
        return default_vehicle(), ("default",)
    if isinstance(vehicle, str | os.PathLike):
        path = Path(vehicle)
        if not path.is_file():
            raise InputError(f"vehicle file {path} does not exist")
        st = path.stat()
        return load_vehicle(path), ("file", str(path.resolve()), st.st_mtime_ns, st.st_size)
    return vehicle, ("object", id(vehicle))


def _check_apps(apps: Iterable[float]) -> tuple[float, ...]:
    # the drive-off simulator's one APP range (0.5 passed here and failed later as
    # "between 1 and 100 %"); the command line names it --app before this is reached
    from driveoff_sim.experiments import check_run_options

    out = []
    for a in apps:
        try:
            v = float(a)
        except (TypeError, ValueError):
            raise PsychodriveError(f"APP {a!r}: expected a pedal position in % (1-100)") from None
        check_run_options((v,))
        out.append(v)
    if not out:
        raise PsychodriveError("APPs: give at least one pedal position")
    if len(set(out)) != len(out):
        raise PsychodriveError(f"APPs {out}: each pedal position once")
    return tuple(out)


def simulate_driveoffs(
    apps: Iterable[float] = (10.0, 20.0, 30.0, 40.0, 50.0),
    em: str | Sequence[bool] = "both",
    vehicle: Any = None,
    *,
    dt: float = 1e-3,
    progress: bool = False,
) -> pd.DataFrame:
    """Simulate the drive-offs and return the ``driveoffs.csv`` table.

    Calls :func:`driveoff_sim.experiments.sweep` (metrics by
    :func:`driveoff_sim.metrics.driveoff_metrics`). Results are cached per process
    and input (APPs, modes, vehicle file contents, step size): the simulation is
    deterministic, and the pipeline scores the same drive-offs with several models.

    Parameters
    ----------
    apps : iterable of float
        Accelerator pedal positions [%].
    em : {"both", "on", "off"} or sequence of bool
        Motor availability of the runs.
    vehicle : Vehicle, path or None
        Vehicle parameters (default: the shipped vehicle file).
    dt : float
        Step size [s].
    progress : bool
        Show a rich progress bar while simulating.

    Returns
    -------
    DataFrame
        ``app_pct, em`` (``without_em``/``with_em``) and the drive-off metrics, one row
        per APP and mode (APPs in the order given, without EM first).
    """
    from driveoff_sim.experiments import sweep

    apps_t = _check_apps(apps)
    modes = em_modes(em) if isinstance(em, str) else tuple(bool(m) for m in em)
    veh, vkey = _vehicle(vehicle)
    key = (apps_t, modes, vkey, float(dt))
    hit = _SIM_CACHE.get(key)
    if hit is not None and (vkey[0] != "object" or hit[0] is veh):
        return hit[1].copy()
    table = sweep(apps_t, modes, veh, dt, progress=progress)
    if len(_SIM_CACHE) > 16:
        _SIM_CACHE.clear()
    _SIM_CACHE[key] = (veh, table)
    return table.copy()


def fuel_savings(
    apps: Iterable[float], vehicle: Any = None, *, progress: bool = False
) -> pd.DataFrame:
    """SOC-neutral effective fuel saving of the EM support per APP (Table 5.4).

    Runs the fuel-improvement experiment of :mod:`driveoff_sim.fuel`,
    ``fuel_improvement(apps=..., vehicle=...)`` (drive-off with and without EM
    followed by the same subsequent urban driving, each made charge-neutral by the
    shooting method), and takes its ``effective_fuel_saving_g`` column.

    Parameters
    ----------
    apps : iterable of float
        Pedal positions [%].
    vehicle : Vehicle, path or None
        Vehicle parameters.
    progress : bool
        Show a rich progress bar (one step per APP).

    Returns
    -------
    DataFrame
        ``app_pct, effective_fuel_saving_g`` [%, g].

    Raises
    ------
    PsychodriveError
        When the fuel experiment is not available in this installation or does not
        return the expected columns (no number is ever made up).
    """
    apps_t = _check_apps(apps)
    try:
        # import_module consults sys.modules, so the module that is installed (or a
        # stand-in) is the one used, whatever was imported earlier
        fuel_mod = importlib.import_module("driveoff_sim.fuel")
    except ImportError:
        raise PsychodriveError(
            f"{_FUEL_WHAT}: the SOC-neutral fuel-improvement experiment (driveoff_sim.fuel, "
            "'driveoff-sim fuel-improvement') is not available in this installation; "
            f"{_FUEL_WITHOUT}"
        ) from None
    fn = getattr(fuel_mod, "fuel_improvement", None)
    if fn is None:
        raise PsychodriveError(
            f"{_FUEL_WHAT}: driveoff_sim.fuel has no fuel_improvement() function; {_FUEL_WITHOUT}"
        )
    veh, _ = _vehicle(vehicle)
    if progress:
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task("SOC-neutral fuel experiment", total=len(apps_t))
            res = fn(apps=list(apps_t), vehicle=veh, progress=lambda _msg: bar.advance(task))
    else:
        res = fn(apps=list(apps_t), vehicle=veh)
    table = res if isinstance(res, pd.DataFrame) else getattr(res, "table", None)
    if not isinstance(table, pd.DataFrame) or not {"app_pct", FUEL_COLUMN} <= set(table.columns):
        raise PsychodriveError(
            f"{_FUEL_WHAT}: driveoff_sim.fuel.fuel_improvement() did not return a table with "
            f"columns app_pct, {FUEL_COLUMN}; {_FUEL_WITHOUT}"
        )
    return table[["app_pct", FUEL_COLUMN]].reset_index(drop=True)


# ------------------------------------------------------------------ the join


def join_scores(
    driveoffs: pd.DataFrame,
    model: Any = "published",
    fuel: pd.DataFrame | None = None,
    *,
    where: str = "drive-off table",
) -> pd.DataFrame:
    """Score drive-offs subjectively and join their ecological criteria.

    Parameters
    ----------
    driveoffs : DataFrame
        Drive-offs with ``app_pct`` [%], ``em`` (``with_em``/``without_em``, or bool),
        the model's predictor metric columns (e.g. ``max_acceleration_mps2`` [m/s^2],
        ``mean_jerk_mps3`` [m/s^3]) and :data:`ECOLOGICAL_COLUMNS`
        (``heat_J`` [J], ``max_clutch_temperature_C`` [°C], ``fuel_g`` [g],
        ``electric_energy_J`` [J], ``overall_efficiency_pct`` [%]).
    model : ModelSet, "published" or path
        The objectivation model set (:func:`psychodrive.models.load_model`).
    fuel : DataFrame, optional
        ``app_pct, effective_fuel_saving_g`` (from :func:`fuel_savings`): the saving is
        put on the ``with_em`` row of each APP; the ``without_em`` row is the reference
        of that saving and gets 0.

    Returns
    -------
    DataFrame
        Columns :func:`score_columns` in that order, rows in the input order.

    Raises
    ------
    InputError
        Missing columns (named), or a fuel table lacking an APP of the drive-offs.
    """
    from psychodrive.scoring import score_table

    m = _model(model)
    df = driveoffs.reset_index(drop=True).copy()
    if "em" in df.columns and df["em"].map(lambda v: isinstance(v, bool | np.bool_)).all():
        df["em"] = df["em"].map(lambda v: _EM_LABELS[bool(v)])
    cols = score_columns(m, with_fuel=fuel is not None)
    need = [
        c for c in cols if not (c.startswith("p_") or c in ("region", "extrapolated", FUEL_COLUMN))
    ]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise InputError(
            f"{where}: missing column(s) {missing} (expected the drive-off metrics of "
            f"driveoff_sim.metrics; columns are {list(df.columns)})"
        )
    bad_em = sorted(set(df["em"].astype(str)) - set(_EM_LABELS.values()))
    if bad_em:
        raise InputError(f"{where}: column 'em' has {bad_em}; expected with_em or without_em")
    scored = score_table(df, m, where=where)
    if fuel is not None:
        saving = dict(
            zip(fuel["app_pct"].astype(float), fuel[FUEL_COLUMN].astype(float), strict=True)
        )
        lacking = sorted({float(a) for a in df["app_pct"]} - set(saving))
        if lacking:
            raise InputError(f"fuel-improvement table: no row for APP {lacking} %")
        scored[FUEL_COLUMN] = [
            saving[float(a)] if e == "with_em" else 0.0
            for a, e in zip(scored["app_pct"], scored["em"], strict=True)
        ]
    return scored[cols]


# ------------------------------------------------------------------ findings


@dataclass(frozen=True)
class Finding:
    """A qualitative statement of thesis 5.1.2 checked on a scores table.

    Attributes
    ----------
    key : str
        Short identifier (``sportiness_rises_with_app``).
    statement : str
        The thesis statement.
    holds : bool or None
        Whether the scored drive-offs show it (``None``: not checkable here, e.g. a
        criterion the model lacks or a mode that was not simulated).
    detail : str
        The numbers behind the verdict.
    """

    key: str
    statement: str
    holds: bool | None
    detail: str


def _pair(scores: pd.DataFrame) -> pd.DataFrame | None:
    """Rows of APPs simulated with and without EM, indexed by (app_pct, em)."""
    s = scores.set_index(["app_pct", "em"]).sort_index()
    apps = [
        a
        for a in sorted(set(scores["app_pct"]))
        if (a, "with_em") in s.index and (a, "without_em") in s.index
    ]
    return s.loc[[(a, e) for a in apps for e in ("without_em", "with_em")]] if apps else None


def heat_reduction(scores: pd.DataFrame) -> pd.DataFrame:
    """Clutch heat reduction by the EM per APP (Table 5.3, Fig 5.4).

    Returns
    -------
    DataFrame
        ``app_pct, heat_without_em_J, heat_with_em_J, heat_reduction_pct,
        temperature_reduction_C`` for each APP simulated in both modes.
    """
    p = _pair(scores)
    rows = []
    if p is not None:
        for a in sorted({i[0] for i in p.index}):
            h0, h1 = (
                float(p.loc[(a, "without_em"), "heat_J"]),
                float(p.loc[(a, "with_em"), "heat_J"]),
            )
            t0 = float(p.loc[(a, "without_em"), "max_clutch_temperature_C"])
            t1 = float(p.loc[(a, "with_em"), "max_clutch_temperature_C"])
            rows.append(
                {
                    "app_pct": a,
                    "heat_without_em_J": h0,
                    "heat_with_em_J": h1,
                    "heat_reduction_pct": 100.0 * (h0 - h1) / h0 if h0 > 0 else math.nan,
                    "temperature_reduction_C": t0 - t1,
                }
            )
    return pd.DataFrame(
        rows,
        columns=[
            "app_pct",
            "heat_without_em_J",
            "heat_with_em_J",
            "heat_reduction_pct",
            "temperature_reduction_C",
        ],
    )


def mean_heat_reduction_pct(scores: pd.DataFrame) -> float:
    """Heat reduction by the EM pooled over the APPs [%] (not the mean of the per-APP ones).

    ``100 · (Σ heat_without − Σ heat_with) / Σ heat_without`` over the APPs simulated in
    both modes — the thesis's 83.82 % for Table 5.3 (Section 5.1.2). NaN without pairs.
    """
    hr = heat_reduction(scores)
    tot0 = float(hr["heat_without_em_J"].sum())
    if hr.empty or tot0 <= 0:
        return math.nan
    return 100.0 * (tot0 - float(hr["heat_with_em_J"].sum())) / tot0


def _fmt_pct(x: float, digits: int = 1) -> str:
    return f"{100 * x:.{digits}f} %"


def _distinct_digits(values: np.ndarray, lo: int = 1, hi: int = 4) -> int:
    """Fewest decimals (``lo``..``hi``) at which adjacent different values print differently."""
    for d in range(lo, hi + 1):
        shown = [f"{x:.{d}f}" for x in values]
        pairs = zip(shown, shown[1:], values, values[1:], strict=False)
        if all(a != b for a, b, x, y in pairs if x != y):
            return d
    return hi


def findings(scores: pd.DataFrame) -> list[Finding]:
    """The qualitative findings of thesis 5.1.2, checked on a scores table.

    1. Without EM, sportiness and jerkiness rise and comfort falls with the APP.
    2. The EM raises jerkiness and lowers comfort at 20 % and 50 % APP.
    3. The EM lowers the clutch heat at every APP.

    Parameters
    ----------
    scores : DataFrame
        A table of :func:`join_scores`.

    Returns
    -------
    list of Finding
    """
    out: list[Finding] = []
    without = scores[scores["em"] == "without_em"].sort_values("app_pct")
    for crit, rises in (("sportiness", True), ("jerkiness", True), ("comfort", False)):
        col = f"p_{crit}"
        verb = "rises" if rises else "falls"
        st = f"Without EM, {crit} {verb} with the APP"
        if col not in scores.columns or len(without) < 2:
            why = (
                f"the model has no {crit} criterion"
                if col not in scores.columns
                else "needs at least two APPs without EM"
            )
            out.append(Finding(f"{crit}_{verb}_with_app", st, None, f"not checkable here: {why}"))
            continue
        v = without[col].to_numpy(dtype=float)
        d = np.diff(v)
        holds = bool(np.all(d > 0) if rises else np.all(d < 0))
        # as many decimals as show every step ("falls" was backed by "87.4 %, 87.4 %" for a
        # fall of 0.009 pp; pages review)
        digits = _distinct_digits(100.0 * v)
        detail = ", ".join(
            f"{a:g} %: {_fmt_pct(p, digits)}" for a, p in zip(without["app_pct"], v, strict=True)
        )
        out.append(Finding(f"{crit}_{verb}_with_app", st, holds, detail))
    p = _pair(scores)
    for crit, up in (("jerkiness", True), ("comfort", False)):
        col = f"p_{crit}"
        st = f"The EM {'raises' if up else 'lowers'} {crit} at 20 % and 50 % APP"
        key = f"em_{'raises' if up else 'lowers'}_{crit}"
        apps = [] if p is None else [a for a in (20.0, 50.0) if (a, "with_em") in p.index]
        if col not in scores.columns or len(apps) < 2:
            why = (
                f"the model has no {crit} criterion"
                if col not in scores.columns
                else "needs 20 % and 50 % APP in both modes"
            )
            out.append(Finding(key, st, None, f"not checkable here: {why}"))
            continue
        parts, ok = [], True
        for a in apps:
            w0, w1 = float(p.loc[(a, "without_em"), col]), float(p.loc[(a, "with_em"), col])
            ok &= (w1 > w0) if up else (w1 < w0)
            parts.append(f"{a:g} %: {_fmt_pct(w0)} → {_fmt_pct(w1)}")
        out.append(Finding(key, st, bool(ok), "; ".join(parts)))
    hr = heat_reduction(scores)
    st = "The EM lowers the clutch heat at every APP"
    if hr.empty:
        out.append(Finding("em_lowers_heat", st, None, "not checkable here: needs both modes"))
    else:
        holds = bool((hr["heat_with_em_J"] < hr["heat_without_em_J"]).all())
        detail = ", ".join(
            f"{r.app_pct:g} %: {r.heat_without_em_J:.0f} → {r.heat_with_em_J:.0f} J"
            for r in hr.itertuples()
        )
        out.append(Finding("em_lowers_heat", st, holds, detail))
    return out


# ------------------------------------------------------------------ figures


def _map_bounds(model: Any, scores: pd.DataFrame) -> dict[str, tuple[float, float]]:
    """The model's default plotting box, widened to hold every drive-off (5 % margin)."""
    from psychodrive import regions

    bounds = dict(regions.default_bounds(model))
    for p in model.predictors:
        v = scores[p.column].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        lo, hi = bounds[p.name]
        if len(v):
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
        pad = 0.05 * (hi - lo)
        lo2 = lo - pad
        if lo >= 0 > lo2:
            lo2 = 0.0
        bounds[p.name] = (lo2, hi + pad)
    return bounds


def _mode_style(em: str) -> dict[str, Any]:
    if em == "with_em":
        return {"marker": "o", "facecolor": "#1f5f99", "edgecolor": "black", "label": "with EM"}
    return {"marker": "s", "facecolor": "white", "edgecolor": "black", "label": "without EM"}


def tradeoff_map(model: Any, scores: pd.DataFrame) -> Any:
    """Drive-offs on the characteristic map: each APP with and without EM, region A shaded.

    The rating regions of the model (its 50 % boundaries, region A hatched, as
    thesis Fig 3.6, drawn by :func:`psychodrive.figures.region_map`) with every
    scored drive-off placed by its predictor values, an arrow from the drive-off
    without EM to the one with EM at the same APP.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from psychodrive import regions
    from psychodrive.figures import pretty_name, pretty_unit, region_map

    m = _model(model)
    bounds = _map_bounds(m, scores)
    (xn, yn) = m.predictor_names
    xg = np.linspace(*bounds[xn], 161)
    yg = np.linspace(*bounds[yn], 121)
    grid = regions.evaluate_grid(m, {yn: yg, xn: xg})
    probs = {c: grid[f"p_{c}"].to_numpy().reshape(len(yg), len(xg)) for c in m.criterion_names}
    poly = None
    if _has_region_a(m):
        ext = regions.region_a(m, bounds)
        poly = ext.vertices if ext.exists else None
    xc, yc = m.predictors[0].column, m.predictors[1].column
    fig = region_map(
        xg,
        yg,
        probs,
        poly,
        x_label=f"{pretty_name(xn)} [{pretty_unit(m.predictors[0].unit)}]",
        y_label=f"{pretty_name(yn)} [{pretty_unit(m.predictors[1].unit)}]",
    )
    ax = fig.axes[0]
    # the fitted range: outside it the model extrapolates
    r0, r1 = m.predictors[0].range, m.predictors[1].range
    if r0 is not None and r1 is not None:
        ax.add_patch(
            Rectangle(
                (r0[0], r1[0]),
                r0[1] - r0[0],
                r1[1] - r1[0],
                fill=False,
                linestyle=":",
                edgecolor="#555555",
                linewidth=1.2,
                zorder=2.5,
            )
        )
    s = scores.set_index(["app_pct", "em"])
    for a in sorted(set(scores["app_pct"])):
        if (a, "without_em") in s.index and (a, "with_em") in s.index:
            p0 = s.loc[(a, "without_em"), [xc, yc]].to_numpy(dtype=float)
            p1 = s.loc[(a, "with_em"), [xc, yc]].to_numpy(dtype=float)
            ax.annotate(
                "",
                xy=p1,
                xytext=p0,
                arrowprops={"arrowstyle": "->", "color": "#444444", "lw": 1.0},
                zorder=3,
            )
    placed: list[tuple[float, float, float, float]] = []  # label boxes [points]
    for em in ("without_em", "with_em"):
        sub = scores[scores["em"] == em]
        if sub.empty:
            continue
        st = _mode_style(em)
        ax.scatter(
            sub[xc],
            sub[yc],
            s=46,
            marker=st["marker"],
            facecolor=st["facecolor"],
            edgecolor=st["edgecolor"],
            linewidth=1.0,
            zorder=4,
            clip_on=False,  # drive-offs on the box edge (e.g. no flare) are drawn whole
        )
        # drive-offs that (nearly) coincide get one label ("30/40/50 %") instead of a pile,
        # and a label that would overlap one already placed moves up or down a line
        for x0, y0, apps in _label_groups(ax, sub, xc, yc):
            label = "/".join(f"{a:g}" for a in apps) + " %"
            base = _FIRST_LINE_ABOVE_PT if em == "with_em" else _FIRST_LINE_BELOW_PT
            dx, dy = _free_offset(
                ax, placed, (x0, y0), label, base, 1.0 if em == "with_em" else -1.0
            )
            colour = "#1f5f99" if em == "with_em" else "#333333"
            # a label moved away from its marker (labels stacked over a cluster of
            # drive-offs) gets a thin leader to it, so that it reads as whose it is
            leader = (
                {"arrowstyle": "-", "lw": 0.6, "color": colour, "shrinkA": 1.0, "shrinkB": 4.0}
                if min(abs(dy - _FIRST_LINE_ABOVE_PT), abs(dy - _FIRST_LINE_BELOW_PT)) > 1.0
                else None
            )
            ax.annotate(
                label,
                (x0, y0),
                xytext=(dx, dy),
                textcoords="offset points",
                va="bottom",  # the box _free_offset placed starts at the offset
                fontsize=8,
                color=colour,
                zorder=5,
                annotation_clip=False,
                arrowprops=leader,
            )
    handles = [
        Line2D(
            [],
            [],
            marker=_mode_style(e)["marker"],
            linestyle="none",
            markerfacecolor=_mode_style(e)["facecolor"],
            markeredgecolor="black",
            label=f"drive-off {_mode_style(e)['label']} (APP labelled)",
        )
        for e in ("without_em", "with_em")
        if (scores["em"] == e).any()
    ]
    handles.append(Line2D([], [], color="#555555", linestyle=":", label="fitted predictor range"))
    ax.legend(handles=handles, loc="upper right", fontsize=8, frameon=True, framealpha=0.9)
    ax.set_title(f"Drive-offs on the rating regions ({m.name} model)", loc="left")
    return fig


def _label_groups(
    ax: Any, sub: pd.DataFrame, xc: str, yc: str, px: float = 14.0, draw: bool = True
) -> list[tuple[float, float, list[float]]]:
    """Drive-offs of one mode grouped where their markers lie within ``px`` points of the
    group's first one on the plot; each group is labelled once with all its APPs [%].
    ``draw=False`` when the layout is fixed (no constrained layout): the autoscaled limits
    are then enough for the data-to-display transform."""
    ax.get_xlim(), ax.get_ylim()  # apply the pending autoscale
    if draw:
        # the layout a draw would solve (the axes' final place: data to display
        # coordinates), without rasterising the figure (a full draw cost 0.6 s of the
        # scoring figures; speed review)
        engine = ax.figure.get_layout_engine()
        if engine is not None:
            engine.execute(ax.figure)
    to_px = ax.transData.transform
    scale = ax.figure.dpi / 72.0
    groups: list[tuple[float, float, np.ndarray, list[float]]] = []
    for _, r in sub.sort_values("app_pct").iterrows():
        xy = (float(r[xc]), float(r[yc]))
        if not all(math.isfinite(v) for v in xy):
            continue
        d = to_px(xy)
        for g in groups:
            if float(np.hypot(*(d - g[2]))) <= px * scale:
                g[3].append(float(r["app_pct"]))
                break
        else:
            groups.append((xy[0], xy[1], d, [float(r["app_pct"])]))
    return [(x, y, apps) for x, y, _, apps in groups]


#: Offsets [points] of a label's first line above and below its marker (fontsize 8).
_FIRST_LINE_ABOVE_PT = 4.0
_FIRST_LINE_BELOW_PT = -11.0


def _free_offset(
    ax: Any,
    placed: list[tuple[float, float, float, float]],
    xy: tuple[float, float],
    label: str,
    dy: float,
    step: float,
) -> tuple[float, float]:
    """Label offset ``(dx, dy)`` [points]: ``dy`` from the given one on, one line (10 pt) at
    a time in the direction ``step``, at which the label's box meets none of ``placed`` and
    stays inside the axes (then added); failing that side, the other side of the marker is
    tried (a drive-off on the lower edge, e.g. no flare, is labelled above it, not on the
    ticks). ``dx`` puts the label right of the marker, or left of it at the right edge."""
    scale = ax.figure.dpi / 72.0
    x, y = ax.transData.transform(xy) / scale  # anchor in points
    bb = ax.get_window_extent()
    y_lo, y_hi = bb.y0 / scale, bb.y1 / scale
    w, h = 4.9 * len(label), 9.0  # fontsize 8
    # right of the marker, or left of it where the label would leave the axes on the right
    dx = 5.0 if x + 5.0 + w <= bb.x1 / scale else -5.0 - w
    # the first line on the other side of the marker
    other = _FIRST_LINE_ABOVE_PT if step < 0 else _FIRST_LINE_BELOW_PT
    cands = [dy + 10.0 * step * k for k in range(8)] + [other - 10.0 * step * k for k in range(8)]

    def box_at(d: float) -> tuple[float, float, float, float]:
        return (x + dx, y + d, x + dx + w, y + d + h)

    def free(b0: tuple[float, float, float, float]) -> bool:
        return (
            b0[1] >= y_lo - 0.5
            and b0[3] <= y_hi + 0.5
            and not any(
                b0[0] < b[2] and b[0] < b0[2] and b0[1] < b[3] and b[1] < b0[3] for b in placed
            )
        )

    chosen = next((d for d in cands if free(box_at(d))), dy)
    placed.append(box_at(chosen))
    return dx, chosen


def _tradeoff_criteria(model: Any) -> list[str]:
    names = list(model.criterion_names)
    pref = [c for c in ("sportiness", "comfort") if c in names]
    return pref if len(pref) == 2 else names[:2]


def probability_tradeoffs(model: Any, scores: pd.DataFrame) -> Any:
    """Subjective against ecological criteria: P(sportiness), P(comfort) vs heat and fuel.

    A 2 × 2 grid (rows: sportiness, comfort — or the model's first two criteria;
    columns: clutch heat [kJ], drive-off fuel [g]), one marker per drive-off, the two
    modes of the same APP joined by a line.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    from psychodrive.figures import CRITERION_COLOURS, apply_style, lower_name, pretty_name

    m = _model(model)
    apply_style()
    crits = _tradeoff_criteria(m)
    xs = (("heat_J", "Clutch heat [kJ]", 1e-3), ("fuel_g", "Drive-off fuel [g]", 1.0))
    height = 3.0 * len(crits) + 0.6
    fig, axes = plt.subplots(len(crits), 2, figsize=(8.6, height), squeeze=False)
    # a fixed layout (constrained layout would double the rendering time of this figure)
    fig.subplots_adjust(
        left=0.09, right=0.98, top=1 - 0.32 / height, bottom=0.95 / height, hspace=0.45, wspace=0.18
    )
    s = scores.set_index(["app_pct", "em"])
    apps = sorted(set(scores["app_pct"]))
    for i, crit in enumerate(crits):
        col = f"p_{crit}"
        for j, (xcol, xlabel, scale) in enumerate(xs):
            ax = axes[i][j]
            for a in apps:
                if (a, "without_em") in s.index and (a, "with_em") in s.index:
                    pts = s.loc[[(a, "without_em"), (a, "with_em")]]
                    ax.plot(
                        pts[xcol].to_numpy(dtype=float) * scale,
                        100 * pts[col].to_numpy(dtype=float),
                        color="#999999",
                        linewidth=0.9,
                        zorder=1,
                    )
            shown = {}
            for em in ("without_em", "with_em"):
                sub = scores[scores["em"] == em]
                if sub.empty:
                    continue
                st = _mode_style(em)
                ax.scatter(
                    sub[xcol].to_numpy(dtype=float) * scale,
                    100 * sub[col].to_numpy(dtype=float),
                    s=40,
                    marker=st["marker"],
                    facecolor=st["facecolor"],
                    edgecolor=st["edgecolor"],
                    zorder=3,
                    label=st["label"],
                )
                shown[em] = pd.DataFrame(
                    {
                        "app_pct": sub["app_pct"].to_numpy(dtype=float),
                        "x": sub[xcol].to_numpy(dtype=float) * scale,
                        "y": 100 * sub[col].to_numpy(dtype=float),
                    }
                )
            if not np.isfinite(scores[xcol].to_numpy(dtype=float)).any():
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", color="#777777")
                ax.set_xticks([])
            ax.set_ylim(-4, 104)
            ax.margins(x=0.1)  # room for the labels of the outermost drive-offs
            # coinciding drive-offs get one label ("40/50"); a label that would overlap one
            # already placed moves a line up or down (the 40 and 50 labels stacked into "4050")
            placed: list[tuple[float, float, float, float]] = []
            for em, pts in shown.items():
                for x0, y0, apps_here in _label_groups(ax, pts, "x", "y", draw=False):
                    label = "/".join(f"{a:g}" for a in apps_here)
                    up = em == "with_em"
                    dx, dy = _free_offset(
                        ax, placed, (x0, y0), label, 3.0 if up else -10.0, 1.0 if up else -1.0
                    )
                    ax.annotate(
                        label,
                        (x0, y0),
                        xytext=(dx, dy),
                        textcoords="offset points",
                        va="bottom",
                        fontsize=7.5,
                        color="#1f5f99" if up else "#555555",
                    )
            ax.set_xlabel(xlabel)
            if j == 0:
                ax.set_ylabel(f"P({lower_name(crit)} high) [%]")
            ax.set_title(
                f"{pretty_name(crit)} vs {xlabel.split(' [')[0].lower()}",
                loc="left",
                color=CRITERION_COLOURS.get(crit, "#333333"),
            )
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncols=2, fontsize=9, bbox_to_anchor=(0.5, 0.0))
    return fig


# ------------------------------------------------------------------ report


def _unit(col: str) -> str:
    from psychodrive.figures import pretty_unit

    return pretty_unit(_UNITS.get(col, ""))


_TEXT_COLUMNS = ("em", "region", "extrapolated")


def _header(col: str) -> str:
    from psychodrive.figures import pretty_name
    from psychodrive.regions import criterion_label

    if col.startswith("p_"):
        return f"P({criterion_label(col[2:])}) [%]"
    u = _unit(col)
    base = _LABELS.get(col, pretty_name(col))
    return f"{base} [{u}]" if u else base


#: columns of the ecological half of the page's drive-off table (the rest is subjective)
_ECO_TABLE_COLUMNS = (*ECOLOGICAL_COLUMNS, *EFFICIENCY_COLUMNS, FUEL_COLUMN)


def _summary_table(scores: pd.DataFrame, model: Any, part: str = "subjective") -> Any:
    """Table 5.5-style summary per drive-off, in two halves that fit a page: ``part`` is
    ``"subjective"`` (dynamics, P(high rating), region; table ``scores``) or
    ``"ecological"`` (heat, temperature, fuel, energy, efficiencies; ``scores_ecological``).
    """
    from psychodrive.report import Cell, Column, Row, Table, num

    keys = ("app_pct", "em")
    eco = part == "ecological"
    cols = [c for c in scores.columns if c in keys or (c in _ECO_TABLE_COLUMNS) == eco]
    if eco:  # heat ... overall efficiency, the engine's and motor's, the effective saving
        cols = [*keys, *(c for c in _ECO_TABLE_COLUMNS if c in cols)]
    columns = [
        Column(c, "APP" if c == "app_pct" else _header(c), "" if c in _TEXT_COLUMNS else "num")
        for c in cols
    ]
    rows = []
    prev = None
    for _, r in scores.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if c.startswith("p_"):
                cells.append(Cell(f"{100 * float(v):.1f}", f"{float(v):.10g}", "num"))
            elif c == "em":
                cells.append(Cell("with" if v == "with_em" else "without", str(v)))
            elif c == "region":
                cls = "badge ok" if v == "A" else "badge"
                cells.append(Cell(Markup(f'<span class="{cls}">{escape(v)}</span>'), str(v)))
            elif c == "extrapolated":
                cells.append(
                    Cell(
                        Markup('<span class="badge warn">yes</span>') if bool(v) else "no",
                        "true" if bool(v) else "false",
                    )
                )
            elif c == "app_pct":
                cells.append(Cell(f"{float(v):g}\u00a0%", f"{float(v):.10g}", "num"))
            elif c == FUEL_COLUMN and r["em"] == "without_em":
                # the reference of the saving (0 in scores.csv), not a saving of its own
                cells.append(Cell("ref.", f"{float(v):.10g}", "num muted"))
            else:
                cells.append(num(v, _DIGITS.get(c, 2)))
        a = r["app_pct"]
        rows.append(Row(cells, "group-start" if prev is not None and a != prev else ""))
        prev = a
    if eco:
        note = (
            "Clutch heat and peak plate temperature of the drive-off, its fuel and electric "
            "energy, and the efficiencies of Eq. 5.1 (η ICE, η EM: the engine's and the motor's own)."
        )
        if FUEL_COLUMN in scores.columns:
            note += (
                " Eff. fuel saving: the SOC-neutral saving of the EM at that APP (Table 5.4), on the "
                "with-EM row; the without-EM row is its reference."
            )
        return Table(
            "scores_ecological",
            "Ecological evaluation of the simulated drive-offs (as thesis Tables 5.3 and 5.5)",
            columns,
            rows,
            note=note
            + " Exact values in scores.csv and the cells' data-v attributes; η ICE and η EM are"
            " not columns of scores.csv (its columns are fixed): `driveoff-sim driveoff` writes"
            " them to driveoffs.csv.",
        )
    regions = _region_note(model)
    return Table(
        "scores",
        "Subjective evaluation of the simulated drive-offs (as thesis Table 5.2)",
        columns,
        rows,
        note="P(…): probability of a high rating (4–5 of 5) from the objectivation model."
        + regions
        + " 'Extrapolated': the drive-off lies outside the predictor range the model was "
        "fitted on, so its probabilities are extrapolations. Exact values in scores.csv (data-v attributes).",
    )


def _em_effect_table(scores: pd.DataFrame, model: Any) -> Any | None:
    from psychodrive.report import Cell, Column, Row, Table, num

    p = _pair(scores)
    if p is None:
        return None
    crits = list(model.criterion_names)
    hr = heat_reduction(scores).set_index("app_pct")
    columns = [Column("app_pct", "APP", "num")]
    columns += [Column(f"d_p_{c}", f"Δ P({c}) [pp]", "num") for c in crits]
    columns += [
        Column("heat_reduction_pct", "Heat reduction [%]", "num"),
        Column("temperature_reduction_C", "Max. temperature reduction [°C]", "num"),
        Column("d_fuel_g", "Δ drive-off fuel [g]", "num"),
        Column("electric_energy_J", "Electric energy with EM [J]", "num"),
        Column("d_efficiency_pp", "Δ overall efficiency [pp]", "num"),
    ]
    has_fuel = FUEL_COLUMN in scores.columns
    if has_fuel:
        columns.append(Column(FUEL_COLUMN, "Effective fuel saving [g]", "num"))
    rows = []
    for a in sorted({i[0] for i in p.index}):
        w0, w1 = p.loc[(a, "without_em")], p.loc[(a, "with_em")]
        cells = [Cell(f"{a:g} %", f"{a:g}", "num")]  # data-v the APP itself, as elsewhere
        cells += [num(100 * (float(w1[f"p_{c}"]) - float(w0[f"p_{c}"])), 1) for c in crits]
        cells += [
            num(hr.loc[a, "heat_reduction_pct"], 1),
            num(hr.loc[a, "temperature_reduction_C"], 2),
            num(float(w1["fuel_g"]) - float(w0["fuel_g"]), 3),
            num(float(w1["electric_energy_J"]), 0),
            num(float(w1["overall_efficiency_pct"]) - float(w0["overall_efficiency_pct"]), 2),
        ]
        if has_fuel:
            cells.append(num(float(w1[FUEL_COLUMN]), 3))
        rows.append(Row(cells))
    return Table(
        "em_effect",
        "Effect of the EM support per APP (with EM minus without EM)",
        columns,
        rows,
        note="pp = percentage points. Drive-off fuel alone does not count the fuel needed to recharge the battery; "
        + (
            "the SOC-neutral effective saving (Table 5.4, last column) does."
            if has_fuel
            else "the SOC-neutral effective saving (Table 5.4) does (driveoff-sim score --with-fuel)."
        ),
    )


def _model_block(model: Any, model_file: tuple[str, str] | None = None) -> Any:
    from psychodrive.figures import pretty_name, pretty_unit
    from psychodrive.report import _coef

    items = []
    for c in model.criteria:
        z = _coef(c.intercept) + "".join(
            f" {'−' if b < 0 else '+'} {_coef(abs(b))}·{p}"
            for b, p in zip(c.slopes, model.predictor_names, strict=True)
        )
        items.append(
            f'<li><b>{escape(pretty_name(c.criterion))}</b>: <span class="equation">z = {escape(z)}</span></li>'
        )
    preds = "; ".join(
        f"{p.name} → column {p.column} [{pretty_unit(p.unit)}]"
        + (
            f", fitted on {p.range[0]:g}–{p.range[1]:g}"
            if p.range is not None
            else ", fitted range unknown"
        )
        for p in model.predictors
    )
    if model_file is not None:
        href, digest = model_file
        src = Markup(f'<a href="{escape(href)}">{escape(Path(href).name)}</a>, sha256 ') + Markup(
            f'<code data-sha256="{escape(digest)}">{escape(digest[:16])}…</code>'
        )
    elif model.source == "builtin":
        src = "built in"
    else:
        src = Path(model.source).name
    return Markup(
        f"<p><b>Model</b> {escape(model.name)} ({escape(model.kind)}; source: {escape(src)}"
        + (
            "; thesis Eqs 3.1–3.3, fitted on the original ratings of study 1, not on the "
            "bundled reconstruction"
            if model.source == "builtin" and model.name == "published"
            else (f"; fitted on study {escape(model.study)}" if model.study else "")
        )
        + f"). Predictors: {escape(preds)}. P(high) = 1 / (1 + e<sup>−z</sup>):</p>"
        + f'<ul class="apa">{"".join(items)}</ul>'
    )


def _has_region_a(model: Any) -> bool:
    """Whether the model has the criteria of region A (sporty, comfortable, not jerky)."""
    from psychodrive.regions import REGION_A_RULE

    return all(c in model.criterion_names for c in REGION_A_RULE)


def _region_note(model: Any) -> str:
    """How the table's region column is to be read for this model."""
    from psychodrive.regions import REGION_A_RULE

    if _has_region_a(model):
        return (
            " Region A = sporty, comfortable and not jerky; any other region is named by the "
            "criteria rated high (P ≥ 50 %), e.g. sporty+jerky, or 'none'."
        )
    lacks = " and ".join(c for c in REGION_A_RULE if c not in model.criterion_names)
    return (
        " Region: the criteria rated high (P ≥ 50 %), e.g. sporty+comfortable, or 'none' (this "
        f"model has no {lacks} criterion, so there is no region A)."
    )


def _cards(scores: pd.DataFrame, model: Any) -> Any:
    cards = [("Drive-offs", f"{len(scores)}", "")]
    if _has_region_a(model):
        n_a = int((scores["region"] == "A").sum())
        cards.append(("In region A", f"{n_a}", f"of {len(scores)}"))
    n_x = int(scores["extrapolated"].astype(bool).sum())
    cards.append(("Extrapolated", f"{n_x}", f"of {len(scores)}"))
    red = mean_heat_reduction_pct(scores)
    if math.isfinite(red):
        # pooled, as the thesis's 83.82 %: not the mean of the per-APP reductions
        cards.append(
            (
                "Heat reduction by EM",
                f"{red:.1f} %",
                "1 − Σ heat with EM / Σ without, over the APPs",
            )
        )
    eff = scores["overall_efficiency_pct"].astype(float)
    if eff.notna().any():
        best = scores.loc[eff.idxmax()]
        em_lab = "with EM" if best["em"] == "with_em" else "without EM"
        cards.append(
            (
                "Best overall efficiency",
                f"{float(best['overall_efficiency_pct']):.1f} %",
                f"{best['app_pct']:g} % APP {em_lab}",
            )
        )
    html = "".join(
        f'<div class="card"><div class="k">{escape(k)}</div><div class="v">{escape(v)}'
        + (f" <small>{escape(s)}</small>" if s else "")
        + "</div></div>"
        for k, v, s in cards
    )
    return Markup(f'<div class="cards">{html}</div>')


def _thesis_like(model: Any) -> bool:
    """The model rates sportiness, jerkiness and comfort from mean jerk and max acceleration."""
    crits = {c.criterion for c in model.criteria}
    preds = {p.column for p in model.predictors}
    return {"sportiness", "jerkiness", "comfort"} <= crits and preds == {
        "mean_jerk_mps3",
        "max_acceleration_mps2",
    }


def _findings_block(scores: pd.DataFrame) -> Any:
    items = []
    for f in findings(scores):
        badge = (
            '<span class="badge">not checkable</span>'
            if f.holds is None
            else (
                '<span class="badge ok">holds</span>'
                if f.holds
                else '<span class="badge bad">does not hold</span>'
            )
        )
        items.append(
            f'<li data-finding="{escape(f.key)}" data-holds="{escape(str(f.holds).lower())}">{badge} '
            f'{escape(f.statement)} <span class="who">({escape(f.detail)})</span></li>'
        )
    return Markup(f'<ul class="apa findings">{"".join(items)}</ul>')


def _comparison_table(scores: pd.DataFrame, reference: pd.DataFrame, ref_name: str) -> Any:
    """Both models side by side on the same drive-offs (criteria they share)."""
    from psychodrive.regions import criterion_label
    from psychodrive.report import Cell, Column, Row, Table, text

    crits = [c for c in scores.columns if c.startswith("p_") and c in reference.columns]
    columns = [Column("app_pct", "APP", "num"), Column("em", "EM")]
    for c in crits:
        lab = criterion_label(c[2:])
        columns += [
            Column(c, Markup(f"P({escape(lab)})<br>this [%]"), "num"),
            Column(f"{c}_ref", Markup(f"P({escape(lab)})<br>{escape(ref_name)} [%]"), "num"),
        ]
    columns += [
        Column("region", Markup("Region<br>this")),
        Column("region_ref", Markup(f"Region<br>{escape(ref_name)}")),
    ]
    rows = []
    for (_, r), (_, q) in zip(scores.iterrows(), reference.iterrows(), strict=True):
        cells = [
            Cell(f"{r['app_pct']:g} %", f"{r['app_pct']:g}", "num"),
            text("with" if r["em"] == "with_em" else "without"),
        ]
        for c in crits:
            cells += [
                Cell(f"{100 * float(r[c]):.1f}", f"{float(r[c]):.10g}", "num"),
                Cell(f"{100 * float(q[c]):.1f}", f"{float(q[c]):.10g}", "num"),
            ]
        cells += [text(str(r["region"])), text(str(q["region"]))]
        rows.append(Row(cells))
    return Table(
        "comparison",
        f"This model against the {ref_name} model (thesis Eqs. 3.1-3.3) on the same drive-offs",
        columns,
        rows,
    )


@dataclass(frozen=True)
class ScoresPage:
    """A rendered scores page: the HTML text and the figures it embeds."""

    html: str
    figures: list[Any]


def build_scores_report(
    scores: pd.DataFrame,
    model: Any,
    *,
    vehicle_label: str = "shipped vehicle (mini_clubman_p25.toml)",
    reference: pd.DataFrame | None = None,
    model_file: tuple[str, str] | None = None,
    make_figures: bool = True,
    driveoffs: pd.DataFrame | None = None,
    links: list[tuple[str, str]] | None = None,
) -> ScoresPage:
    """Build the ``index.html`` of a scoring run (rendered with ``scores.html.j2``).

    Parameters
    ----------
    scores : DataFrame
        Output of :func:`join_scores`.
    model : ModelSet, "published" or path
        The model the scores were computed with.
    vehicle_label : str
        Which vehicle was simulated (shown in the header).
    reference : DataFrame, optional
        The same drive-offs scored with the published model (shown side by side when
        ``model`` is another model with the same criteria).
    model_file : (str, str), optional
        Link (relative to the page) and SHA-256 of the model file used.
    make_figures : bool
        Render the trade-off figures.
    driveoffs : DataFrame, optional
        The scored drive-off table, row for row; its :data:`EFFICIENCY_COLUMNS`
        (ICE and EM efficiency [%], Table 5.5) join the summary table of the page
        (not ``scores.csv``, whose columns are fixed).
    links : list of (str, str), optional
        ``(href, label)`` of pages above this one, shown first in the contents bar.

    Returns
    -------
    ScoresPage
    """
    from driveoff_sim.params import MAPS_LABEL
    from psychodrive import __version__
    from psychodrive.report import Block, Section, _env, _FigureSink

    m = _model(model)
    # the figures plot simulated drive-offs (and a model fitted to synthetic ratings): each
    # says so on its own, as the simulator's figures do (README review)
    stamp = MAPS_LABEL + (
        "; model fitted to synthetic ratings" if getattr(m, "synthetic_data", False) else ""
    )
    figs = _FigureSink(make_figures, "figures", stamp=stamp)
    sections = []
    shown = scores
    if driveoffs is not None:
        extra = [c for c in EFFICIENCY_COLUMNS if c in driveoffs.columns]
        if extra and len(driveoffs) == len(scores):
            shown = scores.copy()
            for c in extra:
                shown[c] = driveoffs[c].to_numpy(dtype=float)
    blocks = [
        Block("html", _cards(scores, m)),
        Block("table", _summary_table(shown, m)),
        Block("table", _summary_table(shown, m, "ecological")),
    ]
    eff = _em_effect_table(scores, m)
    if eff is not None:
        blocks.append(Block("table", eff))
    sections.append(
        Section(
            "summary",
            "Subjective and ecological evaluation",
            "Each simulated drive-off scored with the objectivation model (probability of a high rating per criterion, "
            "rating region) beside its ecological cost: clutch heat and temperature, drive-off fuel and electric "
            "energy, overall efficiency (Eq. 5.1).",
            blocks,
        )
    )
    sections.append(
        Section(
            "findings",
            "Thesis findings (5.1.2) on these drive-offs",
            "The qualitative statements of the thesis's subjective and ecological evaluation, checked on the "
            "drive-offs above."
            + (
                ""
                if _thesis_like(m)
                else " The thesis made them with its study-1 model (sportiness, jerkiness and comfort from "
                "mean jerk and maximum acceleration); this model has other criteria or predictors, so a verdict "
                "here says how its view of the drive-offs differs, not whether the thesis holds."
            ),
            [Block("html", _findings_block(scores))],
        )
    )
    fblocks = []
    if len(m.predictors) == 2:
        blk = figs.add(
            lambda: tradeoff_map(m, scores),
            "driveoffs_on_regions",
            "Simulated drive-offs on the rating regions",
            "Each APP with (filled circles) and without EM (open squares) placed on the model's rating regions "
            "(50 % boundaries, as thesis Fig 3.6); arrows go from the drive-off without to the one with EM"
            + (
                "; region A (hatched) is sporty, comfortable and not jerky."
                if _has_region_a(m)
                else " (this model has no region A)."
            )
            + " The dotted box is the predictor range the model was fitted on: drive-offs outside it are "
            "extrapolations.",
        )
        if blk:
            fblocks.append(blk)
    else:
        fblocks.append(
            Block(
                "html",
                Markup("<p>The rating-region map is drawn for two-predictor models only.</p>"),
            )
        )
    crits = _tradeoff_criteria(m)
    blk = figs.add(
        lambda: probability_tradeoffs(m, scores),
        "probability_vs_heat_fuel",
        "Subjective against ecological criteria",
        f"Probability of a high {crits[0]} and {crits[-1]} rating against the clutch heat and the drive-off fuel of "
        "each drive-off (APP labelled); the two modes of one APP are joined by a line.",
    )
    if blk:
        fblocks.append(blk)
    sections.append(
        Section(
            "tradeoffs",
            "Trade-offs",
            "Where the drive-offs lie on the characteristic map, and what their subjective quality costs.",
            fblocks,
        )
    )
    mblocks = [Block("html", _model_block(m, model_file))]
    if reference is not None:
        mblocks.append(Block("table", _comparison_table(scores, reference, "published")))
    sections.append(
        Section(
            "model", "Objectivation model", "The model the probabilities above come from.", mblocks
        )
    )
    files = ['<li><a href="scores.csv">scores.csv</a> — the table above, exact values</li>']
    files += [
        f'<li><a href="figures/{escape(f.name)}.svg">figures/{escape(f.name)}.svg</a> · '
        f'<a href="figures/{escape(f.name)}.png">PNG</a></li>'
        for f in figs.figures
    ]
    sections.append(
        Section("files", "Files", "", [Block("html", Markup(f"<ul>{''.join(files)}</ul>"))])
    )
    from driveoff_sim.params import MAPS_NOTICE

    notices = [dict(MAPS_NOTICE)]
    if getattr(m, "synthetic_data", False):
        notices.insert(
            0,
            {
                "title": "Synthetic data",
                "body": f"The {m.name} model was fitted on SYNTHETIC ratings"
                + (f" (study {m.study})" if m.study else "")
                + ": generated to reproduce the published findings, not measured on test "
                "subjects. Its probabilities show what the reconstructed study implies.",
            },
        )
    n_x = int(scores["extrapolated"].astype(bool).sum())
    if n_x:
        notices.append(
            {
                "title": "Extrapolation",
                "body": f"{n_x} of {len(scores)} drive-offs lie outside the predictor range the model was fitted on; "
                "their probabilities extrapolate the model (the thesis's own validation showed large errors there).",
            }
        )
    tpl = _env().get_template("scores.html.j2")
    html = tpl.render(
        title=f"Scored drive-offs — {m.name} model",
        subtitle="Simulated drive-offs of the 48 V P2.5 mild hybrid, evaluated subjectively and ecologically",
        meta=f"{len(scores)} drive-offs · {vehicle_label} · model {m.name} · psychodrive {__version__}",
        sections=sections,
        notices=notices,
        footer=Markup("Generated by <b>driveoff-sim score</b> ") + escape(__version__) + ".",
        links=list(links or []),
        version=__version__,
    )
    return ScoresPage(html, list(figs.figures))


def score_driveoffs(
    model: Any = "published",
    out_dir: str | os.PathLike[str] | None = None,
    *,
    apps: Iterable[float] = (10.0, 20.0, 30.0, 40.0, 50.0),
    em: str = "both",
    vehicle: Any = None,
    with_fuel: bool = False,
    driveoffs: pd.DataFrame | None = None,
    dt: float = 1e-3,
    progress: bool = False,
    figures: bool = True,
    links: list[tuple[str, str]] | None = None,
) -> pd.DataFrame:
    """Simulate, score and (optionally) write a scoring run: ``scores.csv`` + ``index.html``.

    The pipeline's scoring step calls ``score_driveoffs(model, out_dir)``.

    Parameters
    ----------
    model : ModelSet, "published" or path
        Objectivation model set (built-in ``published`` or a ``psychodrive fit`` file).
    out_dir : path-like, optional
        Where to write ``scores.csv``, ``index.html`` and ``figures/``; nothing is
        written when ``None``. The folder is checked before any simulation, everything
        is computed before the first file is written, and the files are moved in
        together (``index.html`` last); figures of an earlier run that this one does
        not draw are removed, other files are kept.
    apps : iterable of float
        Pedal positions [%].
    em : {"both", "on", "off"}
        Motor availability.
    vehicle : Vehicle, path or None
        Vehicle parameters (default the shipped vehicle).
    with_fuel : bool
        Add the SOC-neutral ``effective_fuel_saving_g`` (:func:`fuel_savings`).
    driveoffs : DataFrame, optional
        A drive-off table to score instead of simulating (columns as
        ``driveoffs.csv``), e.g. measured drive-offs or Table 5.1.
    dt : float
        Simulation step [s].
    progress : bool
        Rich progress bar while simulating.
    figures : bool
        Render and write the figures.
    links : list of (str, str), optional
        ``(href, label)`` of pages above the report (the pipeline's summary page and the
        model's study report), shown first in the contents bar.

    Returns
    -------
    DataFrame
        The scores table (:func:`join_scores`).
    """
    from psychodrive._io import (
        StagedOutputs,
        atomic_write_bytes,
        atomic_write_csv,
        atomic_write_text,
        check_out_outputs,
    )

    m = _model(model)
    modes = em_modes(em)
    if out_dir is not None:
        check_out_outputs(out_dir, ("scores.csv", "index.html"))  # before the simulations
    fuel = None
    if with_fuel:
        if modes != EM_MODES["both"]:
            raise PsychodriveError(
                "--with-fuel compares each APP with and without EM: use --em both"
            )
        fuel = fuel_savings(apps, vehicle, progress=progress)
    if driveoffs is None:
        table = simulate_driveoffs(apps, modes, vehicle, dt=dt, progress=progress)
        where = "simulated drive-offs"
    else:
        table = driveoffs
        where = "drive-off table"
    scores = join_scores(table, m, fuel, where=where)
    if out_dir is None:
        return scores
    reference = None
    if m.source != "builtin" or m.name != "published":
        pub = _model("published")
        if all(p.column in scores.columns for p in pub.predictors):
            reference = join_scores(table, pub, where=where)
    vlabel = (
        "shipped vehicle (mini_clubman_p25.toml)"
        if vehicle is None
        else (
            f"vehicle {Path(vehicle).name}"
            if isinstance(vehicle, str | os.PathLike)
            else "custom vehicle"
        )
    )
    if driveoffs is not None:
        vlabel = "given drive-off table"
    out = Path(out_dir)
    model_file = None
    if m.source not in ("", "builtin") and Path(m.source).is_file():
        from psychodrive._io import sha256_file

        # relative, so that the page is the same wherever the output tree lies
        href = Path(os.path.relpath(Path(m.source).resolve(), out.resolve())).as_posix()
        model_file = (href, sha256_file(m.source))
    page = build_scores_report(
        scores,
        m,
        vehicle_label=vlabel,
        reference=reference,
        model_file=model_file,
        make_figures=figures,
        driveoffs=table.reset_index(drop=True),
        links=links,
    )
    # all-or-nothing, index.html last; the figures of an earlier run that this one does not
    # draw (a one-predictor model has no region map) are removed, a user's files are kept
    with StagedOutputs(out, SCORE_OUTPUTS, last=("index.html",)) as stage:
        for f in page.figures:
            atomic_write_bytes(stage / "figures" / f"{f.name}.svg", f.svg)
            atomic_write_bytes(stage / "figures" / f"{f.name}.png", f.png)
        atomic_write_csv(stage / "scores.csv", scores)
        atomic_write_text(stage / "index.html", page.html)
    return scores


# ------------------------------------------------------------------ terminal


#: Short labels of a high rating in the terminal table (fits 80 columns).
_TERMINAL_LABELS = {"comfort": "comf.", "acceptability": "accept."}


def rich_scores_tables(scores: pd.DataFrame, title: str = "Scored drive-offs") -> list[Any]:
    """Rich tables of a scores table for the terminal: subjective, then ecological.

    Two tables of at most ~10 columns each, so that both read on an 80-column
    terminal; probabilities in percent, one section per APP.

    Returns
    -------
    list of rich.table.Table
    """
    from rich.markup import escape as rich_escape

    from driveoff_sim._terminal import number_cell, terminal_table
    from psychodrive.regions import criterion_label

    short = {
        "app_pct": "APP\n[%]",
        "em": "EM",
        "max_acceleration_mps2": "a_max\n[m/s²]",
        "mean_jerk_mps3": "jerk\n[m/s³]",
        "response_time_ms": "t_resp\n[ms]",
        "engine_speed_plateau_rpm": "plateau\n[rpm]",
        "engine_speed_flare_rpm": "flare\n[rpm]",
        "region": "region",
        "extrapolated": "extrap.",
        "heat_J": "heat\n[J]",
        "max_clutch_temperature_C": "T_clutch,max\n[°C]",
        "fuel_g": "fuel\n[g]",
        "electric_energy_J": "E_electric\n[J]",
        "overall_efficiency_pct": "η_overall\n[%]",
        FUEL_COLUMN: "effective fuel\nsaving [g]",
    }
    eco = [c for c in scores.columns if c in ECOLOGICAL_COLUMNS or c == FUEL_COLUMN]
    subj = [c for c in scores.columns if c not in eco]

    def head(c: str) -> str:
        if c.startswith("p_"):
            return f"P({_TERMINAL_LABELS.get(c[2:], criterion_label(c[2:]))})\n[%]"
        return short.get(c, c)

    def cell(c: str, v: Any) -> str:
        if c.startswith("p_"):
            return f"{100 * float(v):.1f}"
        if c == "em":
            return "[blue]with[/]" if v == "with_em" else "w/o"
        if c == "region":
            return f"[bold green]{v}[/]" if v == "A" else rich_escape(str(v))
        if c == "extrapolated":
            return "[yellow]yes[/]" if bool(v) else "no"
        return number_cell(v, _DIGITS.get(c, 2))

    return [
        terminal_table(
            scores,
            [(c, head(c)) for c in cols],
            f"{title}: {part}",
            cell,
            group="app_pct",
            padding=(0, 0),
        )
        for cols, part in ((subj, "subjective"), (["app_pct", "em", *eco], "ecological"))
    ]
