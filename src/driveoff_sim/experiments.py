"""Experiment layer (the "chain"): drive-off runs, APP sweeps and the oil-flow cooling study.

* :func:`simulate_driveoff` — one drive-off (pedal step at t = 0) → :class:`DriveoffResult`
  with the trace table, the metrics of :func:`driveoff_sim.metrics.driveoff_metrics` and
  the energy balance.
* :func:`sweep` — the ``driveoffs.csv`` table (Tables 5.1/5.3): one row per APP and mode.
* :func:`cooling_study` — Fig. 5.5: clutch temperature for several oil flow rates,
  with and without EM, drive-off followed by a short first-gear drive.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from driveoff_sim import kernel as K
from driveoff_sim.maps import MapSet, build_maps
from driveoff_sim.metrics import METRIC_NAMES, driveoff_metrics
from driveoff_sim.params import (
    OverrideError,
    Vehicle,
    default_vehicle,
    pack_params,
    with_overrides,
)
from psychodrive.errors import InputError, PsychodriveError, number_text

__all__ = [
    "DriveoffResult",
    "simulate_driveoff",
    "sweep",
    "check_run_options",
    "cooling_study",
    "energy_balance",
    "energy_balance_driveoff",
    "energy_table",
    "EM_LABELS",
    "DEFAULT_APPS",
]

EM_LABELS = {True: "with_em", False: "without_em"}
DEFAULT_APPS = (10.0, 20.0, 30.0, 40.0, 50.0)

_CACHE: dict[tuple[int, bool], tuple[Vehicle, np.ndarray, MapSet]] = {}


def _prepared(vehicle: Vehicle, em: bool) -> tuple[np.ndarray, MapSet]:
    key = (id(vehicle), em)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not vehicle:
        maps = None
        other = _CACHE.get((id(vehicle), not em))
        if other is not None and other[0] is vehicle:
            maps = other[2]
        hit = (vehicle, pack_params(vehicle, em), maps or build_maps(vehicle))
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = hit
    return hit[1], hit[2]


@dataclass(frozen=True)
class DriveoffResult:
    """Result of one drive-off.

    Attributes
    ----------
    app_pct : float
        Pedal position [%].
    em : bool
        Whether the motor was available.
    trace : pandas.DataFrame
        Time series, columns :data:`driveoff_sim.kernel.TRACE_NAMES`.
    metrics : dict
        Drive-off metrics (:data:`driveoff_sim.metrics.METRIC_NAMES`).
    energy : dict
        Energy balance over the whole run [J] (see :func:`energy_balance`).
    energy_driveoff : dict
        Energy balance of the drive-off alone, pedal step to lock-up [J].
    sync_time_s : float
        Time of lock-up/synchronisation in the simulator [s] (NaN if not reached).
    """

    app_pct: float
    em: bool
    trace: pd.DataFrame
    metrics: dict[str, float]
    energy: dict[str, float]
    energy_driveoff: dict[str, float]
    sync_time_s: float
    state: np.ndarray = field(repr=False)


def energy_balance(
    x: np.ndarray, x0: np.ndarray, p: np.ndarray, i_odd: float, i_even: float
) -> dict[str, float]:
    """Energy balance of a run from the kernel accumulators [J].

    ``fuel_J + electric_J = kinetic_J + potential_J + sum(losses)``; ``residual_pct`` is
    the mismatch relative to the energy input (Fig. 5.8).

    Parameters
    ----------
    x, x0 : numpy.ndarray
        Kernel state vectors at the end and at the start of the run.
    p : numpy.ndarray
        Kernel parameter vector of the vehicle.
    i_odd, i_even : float
        Gear ratios [-] engaged on the odd and even shaft (for the rotating masses'
        kinetic energy).

    Returns
    -------
    dict
        ``fuel_J, electric_J, kinetic_J, potential_J``, ``loss_*_J`` per loss,
        ``residual_J`` and ``residual_pct`` [%].
    """
    ke = float(K.kinetic_energy(x, p, i_odd, i_even) - K.kinetic_energy(x0, p, i_odd, i_even))
    out = {
        "fuel_J": float(x[K.X_E_FUEL]),
        "electric_J": float(x[K.X_E_BATT]),
        "kinetic_J": ke,
        "potential_J": float(x[K.X_E_GRADE]),
    }
    for name in K.LOSS_NAMES:
        out[name.replace("l_", "loss_") + "_J"] = float(x[getattr(K, f"X_{name.upper()}")])
    e_in = out["fuel_J"] + out["electric_J"]
    e_out = (
        ke + out["potential_J"] + sum(out[n.replace("l_", "loss_") + "_J"] for n in K.LOSS_NAMES)
    )
    out["residual_J"] = e_in - e_out
    out["residual_pct"] = 100.0 * (e_in - e_out) / e_in if e_in != 0 else math.nan
    return out


def energy_balance_driveoff(
    x: np.ndarray, x0: np.ndarray, p: np.ndarray, i_odd: float, i_even: float
) -> dict[str, float]:
    """Energy balance of the drive-off alone (pedal step to lock-up/synchronisation) [J].

    Same keys as :func:`energy_balance`, from the ``X_SNAP_*`` states the kernel stores
    when the drive-off ends. A drive-off that never locks up is the whole run, as its
    metrics are (the window was all NaN: an empty ``driveoff`` row in ``energy.csv``).
    """
    if x[K.X_SYNC] < 0.5:
        return energy_balance(x, x0, p, i_odd, i_even)
    xs = x.copy()
    for name in K.SNAPSHOT_SOURCES:
        xs[getattr(K, f"X_{name.upper()}")] = x[getattr(K, f"X_SNAP_{name.upper()}")]
    return energy_balance(xs, x0, p, i_odd, i_even)


#: Longest simulated time of one drive-off run [s] (its 1 ms trace is kept in memory).
MAX_T_END_S = 600.0
#: Most steps of one drive-off run (its trace is kept in memory: ~60 bytes per step and
#: column group).
MAX_STEPS = 2_000_000


def _named(name: str, value: float, unit: str) -> str:
    """``--dt 0.005 s`` for an option, ``step size dt = 0.005 s`` for a quantity; 12
    significant digits (``:g`` showed 100.0000001 % as 100 %, inside its own range)."""
    sep = " " if name.startswith("--") else " = "
    return f"{name}{sep}{float(value):.12g} {unit}"


def _check_app(app_pct: float, name: str = "APP") -> float:
    a = float(app_pct)
    # below 1 % the pedal does not drive off (1e-9 % ran: duration NaN, speed 1e-43 m/s)
    if not math.isfinite(a) or a < 1.0 or a > 100.0:
        raise PsychodriveError(
            f"{_named(name, a, '%')}: expected a pedal position between 1 and 100 % (the "
            "drive-off maps start at 1 %)"
        )
    return a


def check_run_options(
    apps: Iterable[float] = (),
    dt: float | None = None,
    t_end: float | None = None,
    *,
    names: dict[str, str] | None = None,
) -> None:
    """Check pedal positions, step size and duration of drive-off runs before simulating.

    Parameters
    ----------
    apps : iterable of float
        Pedal positions [%], each in 1..100.
    dt : float, optional
        Step size [s], 1e-5..0.002.
    t_end : float, optional
        Simulated time [s], (0, 600], at most 2e6 steps of ``dt``.
    names : dict, optional
        How messages name the quantities (``{"app": "--app", "dt": "--dt", "t_end":
        "--t-end"}`` for a command line); default ``APP``, ``step size dt``, ``t_end``.

    Raises
    ------
    PsychodriveError
        Naming the quantity, the value and the range expected.
    """
    n = {"app": "APP", "dt": "step size dt", "t_end": "t_end", **(names or {})}
    for a in apps:
        _check_app(a, n["app"])
    if dt is not None and not (1e-5 <= dt <= 2e-3):
        raise PsychodriveError(
            f"{_named(n['dt'], dt, 's')}: expected 1e-5 <= dt <= 0.002 s (coarser steps do not "
            "resolve the tire/driveline dynamics; finer ones only take longer)"
        )
    if t_end is not None:
        if not (0.0 < t_end <= MAX_T_END_S):
            # 1e9 s tried to allocate 175 TiB of trace (bad-input audit)
            raise PsychodriveError(
                f"{_named(n['t_end'], t_end, 's')}: expected a duration in (0, "
                f"{MAX_T_END_S:g}] s (a drive-off, not a cycle: use driveoff-sim cycle for long "
                "runs)"
            )
        # counted as the run counts them (600 s / 0.0003 s is 2000000.0000000002)
        steps = round(t_end / dt) if dt is not None else 0
        if steps > MAX_STEPS:
            # --t-end 600 --dt 1e-5 (60 M steps) took 23.6 GB of trace (audit)
            raise PsychodriveError(
                f"{n['t_end']} / {n['dt']} = {t_end:.12g} s / {dt:.12g} s = {steps} steps: at "
                f"most {MAX_STEPS} steps per run (shorten {n['t_end']} or use a coarser "
                f"{n['dt']})"
            )


def simulate_driveoff(
    app_pct: float,
    em: bool,
    vehicle: Vehicle | None = None,
    dt: float = 1e-3,
    t_end: float = 10.0,
    t_after_sync: float = 1.0,
    app_after_pct: float | None = None,
    t_app_after: float = 0.5,
) -> DriveoffResult:
    """Simulate one drive-off from standstill with a pedal step at t = 0.

    Parameters
    ----------
    app_pct : float
        Accelerator pedal position [%], 0-100.
    em : bool
        ``True``: hybrid operation (ECMS may use the motor); ``False``: motor disabled.
    vehicle : Vehicle, optional
        Parameters; default the shipped vehicle.
    dt : float
        Step size [s] (0 < dt <= 2 ms).
    t_end : float
        Maximum simulated time [s].
    t_after_sync : float
        Time simulated after lock-up/synchronisation [s].
    app_after_pct : float, optional
        Pedal position ``t_app_after`` seconds after synchronisation (default: unchanged).
    t_app_after : float
        See ``app_after_pct`` [s].

    Returns
    -------
    DriveoffResult

    Raises
    ------
    PsychodriveError
        APP outside 0-100 %, bad step size, or a state turning non-finite (the message
        names the time and the state).
    """
    app = _check_app(app_pct)
    check_run_options((), dt, t_end)
    after = -1.0 if app_after_pct is None else _check_app(app_after_pct)
    v = vehicle or default_vehicle()
    lo, hi = v.controller.map_app_pct[0], v.controller.map_app_pct[-1]
    for a in (app, after):
        if a >= 0.0 and not lo - 1e-9 <= a <= hi + 1e-9:
            # the maps are clamped at their ends: a map from 40 % ran --app 10 with the
            # 40 % torques and failed as "car does not move off" (vehicle-file review)
            raise PsychodriveError(
                f"APP {a:g} %: outside the drive-off maps of vehicle file {v.source} "
                f"([controller] map_app_pct {lo:g}..{hi:g} %)"
            )
    p, ms = _prepared(v, bool(em))
    ratios = v.transmission.ratios_incl_final_drive
    i_odd, i_even = float(ratios[0]), float(ratios[1])
    x = K.initial_state(p, ms.maps, ms.moff)
    x0 = x.copy()
    n = int(round(t_end / dt))
    trace = np.empty((n + 1, K.N_TRACE))
    rows, status, bad = K.run_driveoff(
        x,
        p,
        ms.maps,
        ms.moff,
        app,
        after,
        t_app_after,
        i_odd,
        i_even,
        dt,
        t_end,
        t_after_sync,
        trace,
    )
    if status != K.STATUS_OK:
        raise PsychodriveError(
            f"simulation of APP {app:g} % ({EM_LABELS[bool(em)]}) became unstable at "
            f"t = {x[K.X_T]:.4f} s: state '{K.STATE_NAMES[bad]}' is not finite "
            f"(try a smaller --dt or check the vehicle file)"
        )
    df = pd.DataFrame(trace[:rows], columns=list(K.TRACE_NAMES), copy=False)
    try:
        met = driveoff_metrics(
            df,
            vehicle_mass_kg=v.vehicle.mass_kg,
            fuel_lhv_J_per_g=v.ice.fuel_lhv_J_per_g,
            pedal_threshold_pct=0.5 * app,  # the pedal step is at t = 0 by construction
        )
    except InputError as exc:
        raise PsychodriveError(
            f"APP {app:g} % ({EM_LABELS[bool(em)]}): no drive-off to evaluate -- the car does "
            f"not move off within {t_end:g} s ({exc})"
        ) from None
    ts = float(x[K.X_T_SYNC]) if x[K.X_SYNC] > 0.5 else math.nan
    return DriveoffResult(
        app_pct=app,
        em=bool(em),
        trace=df,
        metrics=met,
        energy=energy_balance(x, x0, p, i_odd, i_even),
        energy_driveoff=energy_balance_driveoff(x, x0, p, i_odd, i_even),
        sync_time_s=ts,
        state=x,
    )


def sweep(
    apps: Iterable[float] = DEFAULT_APPS,
    modes: Sequence[bool] = (False, True),
    vehicle: Vehicle | None = None,
    dt: float = 1e-3,
    progress: bool = False,
    keep_traces: bool = False,
) -> pd.DataFrame | tuple[pd.DataFrame, list[DriveoffResult]]:
    """APP sweep: the ``driveoffs.csv`` table (columns ``app_pct, em`` + metrics).

    Parameters
    ----------
    apps : iterable of float
        Pedal positions [%].
    modes : sequence of bool
        Motor availability per run (``False`` → ``without_em``, ``True`` → ``with_em``).
    vehicle : Vehicle, optional
        Parameters.
    dt : float
        Step size [s].
    progress : bool
        Show a rich progress bar.
    keep_traces : bool
        Also return the list of :class:`DriveoffResult`.

    Returns
    -------
    DataFrame, or (DataFrame, list of DriveoffResult) with ``keep_traces``.
    """
    apps = [_check_app(a) for a in apps]
    jobs = [(a, m) for a in apps for m in modes]
    results: list[DriveoffResult] = []
    if progress:
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task("drive-offs", total=len(jobs))
            for a, m in jobs:
                results.append(simulate_driveoff(a, m, vehicle, dt))
                bar.advance(task)
    else:
        results = [simulate_driveoff(a, m, vehicle, dt) for a, m in jobs]
    rows = [{"app_pct": r.app_pct, "em": EM_LABELS[r.em], **r.metrics} for r in results]
    table = pd.DataFrame(rows, columns=["app_pct", "em", *METRIC_NAMES])
    return (table, results) if keep_traces else table


def energy_table(results: Sequence[DriveoffResult]) -> pd.DataFrame:
    """Energy inputs, outputs and losses per run [J] (the quantities of Fig. 5.8).

    Two rows per run: ``window = "driveoff"`` (pedal step to the kernel's lock-up, the
    clutch sticking) and ``window = "run"`` (the whole simulated time); columns ``app_pct,
    em, window, window_end_s`` then the keys of :func:`energy_balance`. The drive-off
    window ends a few ms after the metrics' ``duration_s`` (engine and clutch speeds within
    10 rpm; 4-37 ms for the shipped car), so its fuel and electric energy are up to ~1 %
    above the metrics' (physics review: both were labelled "pedal step to lock-up").
    """
    rows = []
    for r in results:
        t_run = float(r.state[K.X_T])
        t_do = r.sync_time_s if math.isfinite(r.sync_time_s) else t_run
        for window, e, t_w in (("driveoff", r.energy_driveoff, t_do), ("run", r.energy, t_run)):
            rows.append(
                {
                    "app_pct": r.app_pct,
                    "em": EM_LABELS[r.em],
                    "window": window,
                    "window_end_s": t_w,
                    **e,
                }
            )
    return pd.DataFrame(rows)


def cooling_study(
    app_pct: float = 50.0,
    flows_l_per_min: Iterable[float] = (0.5, 1.0, 3.0, 5.0),
    vehicle: Vehicle | None = None,
    dt: float = 1e-3,
    t_end: float = 8.0,
    app_after_pct: float = 20.0,
    names: dict[str, str] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Oil-flow study of Fig. 5.5: drive-off, then a short first-gear drive.

    After lock-up the pedal eases to ``app_after_pct`` (0.5 s after synchronisation) and
    the car drives on in first gear until ``t_end``. ``names`` names the options in
    messages (see :func:`check_run_options`; key ``flow`` for the oil flows).

    Parameters
    ----------
    app_pct : float
        Accelerator pedal position of the drive-off [%].
    flows_l_per_min : iterable of float
        Clutch cooling-oil flows to compare [l/min].
    vehicle : Vehicle, optional
        Default: the shipped vehicle.
    dt : float
        Integration step [s].
    t_end : float
        Simulated time of each run [s].
    app_after_pct : float
        Pedal position after lock-up [%].
    names : dict, optional
        Option names for messages.

    Returns
    -------
    (summary, curves) : tuple of DataFrame
        ``summary``: ``oil_flow_l_per_min, em, heat_J, max_clutch_temperature_C,
        time_of_max_s, end_temperature_C, cooling_drop_C, duration_s`` (the drive-off's
        duration to lock-up [s], NaN if it did not lock up within ``t_end``); ``curves``: ``oil_flow_l_per_min,
        em, time_s, clutch_temperature_C`` (every 10 ms).
    """
    v0 = vehicle or default_vehicle()
    rows, curves = [], []
    # every option and flow is checked before the first simulation
    check_run_options((app_pct,), dt, t_end, names=names)
    flow_name = (names or {}).get("flow", "oil flow")
    variants = []
    for flow in flows_l_per_min:
        f = float(flow)
        if not (math.isfinite(f) and f > 0.0):
            raise PsychodriveError(f"{flow_name} {f:g} l/min: expected a positive flow rate")
        try:
            variants.append((f, with_overrides(v0, clutch={"oil_flow_l_per_min": f})))
        except OverrideError as exc:
            raise PsychodriveError(
                f"{flow_name} {number_text(f)} l/min: outside what the clutch cooling model covers "
                f"({exc.detail})"
            ) from exc
    for f, v in variants:
        for em in (False, True):
            r = simulate_driveoff(
                app_pct, em, v, dt, t_end=t_end, t_after_sync=t_end, app_after_pct=app_after_pct
            )
            tr = r.trace
            temp = tr["clutch_temperature_C"].to_numpy()
            k = int(np.argmax(temp))
            rows.append(
                {
                    "oil_flow_l_per_min": f,
                    "em": EM_LABELS[em],
                    "heat_J": r.metrics["heat_J"],
                    "max_clutch_temperature_C": float(temp[k]),
                    "time_of_max_s": float(tr["time_s"].iloc[k]),
                    "end_temperature_C": float(temp[-1]),
                    "cooling_drop_C": float(temp[k] - temp[-1]),
                    # NaN: no lock-up within t_end (a --t-end 0.5 run reported half the
                    # heat and no cooling without a word, review)
                    "duration_s": float(r.metrics.get("duration_s", math.nan)),
                }
            )
            step = max(1, int(round(0.01 / dt)))
            sub = tr.iloc[::step]
            curves.append(
                pd.DataFrame(
                    {
                        "oil_flow_l_per_min": f,
                        "em": EM_LABELS[em],
                        "time_s": sub["time_s"].to_numpy(),
                        "clutch_temperature_C": sub["clutch_temperature_C"].to_numpy(),
                    }
                )
            )
    return pd.DataFrame(rows), pd.concat(curves, ignore_index=True)
