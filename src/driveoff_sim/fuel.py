"""Charge-neutral fuel evaluation: the shooting method (4.4.3) and the fuel-improvement study (5.1.2).

Shooting
--------
:func:`soc_neutral` repeats a cycle run and adjusts one controller parameter until the
final SOC equals the initial SOC within ±0.05 percentage points, and the battery energy
that difference stands for is at most 0.5 % of the run's fuel energy, at least 500 J (which
binds for a large battery — 0.05 pp of the shipped 0.48 kWh is 0.86 kJ, of 200 kWh 360 kJ —
or a short run: with the shipped battery below 173 kJ of fuel, ≈ 4 g): the constant
equivalence factor λ0 for plain ECMS, the SOC target of Eqs. 4.43/4.45 for the A-ECMS
(its PI makes λ0 nearly irrelevant for the end value). The update is the secant method
with a bracketing fallback (regula falsi / bisection once the root is bracketed).

Fuel improvement (Table 5.4)
----------------------------
Per APP the drive-off is simulated with and without electric support by the drive-off
simulator (:func:`driveoff_sim.experiments.simulate_driveoff`, forward, 1 ms), from the
standstill at the start of the urban slice; the same subsequent driving follows in
hybrid mode (:func:`driveoff_sim.cycle_sim.simulate` started from the lock-up state, joining
the trace where the trace reaches the lock-up speed, :func:`speed_aligned_time`), each run
made SOC-neutral by shooting. Then, per APP:

- ``driveoff_fuel_saving_g`` = fuel of the drive-off without EM − with EM,
- ``electric_energy_J`` = battery chemical energy (open-circuit voltage × current) the EM
  drive-off used more than the other, up to the metrics' lock-up,
- ``recharge_fuel_g`` = the fuel the subsequent driving spends to put back the charge the
  EM drive-off took: the drive-off's SOC drop [pp] times the marginal charge cost of the
  subsequent driving [g/pp]. The marginal cost is the common slope of a joint charge
  regression (:func:`joint_charge_regression`) over every shooting and scan run of all
  scenarios. The thesis subtracts the two SOC-neutral totals instead; with our discrete
  gear/mode decisions single runs (and the scenarios' different lock-up states) carry
  jumps of several 0.1 g — as large as the effect — so the direct difference of the
  regression intercepts is reported alongside (``effective_fuel_saving_direct_g``),
- ``effective_fuel_saving_g`` = saving − recharge fuel,
- ``conversion_g_per_kJ`` = recharge fuel / electric energy,
- ``recharge_recuperation_J`` / ``recharge_ice_J``: battery charge energy (DC side) of the
  subsequent driving after the EM drive-off coming from recuperation (braking) and from
  ICE load-point upshifting (charging while driving) — the split of Fig. 5.7.

Start-stop (``start_stop=True``): for purely electric drive-offs the engine is off and
restarted at the end of the drive-off; the fuel it burnt in the drive-off is credited
and the restart is charged: crankshaft spun up at 300 rad/s² to the lock-up speed,
kinetic energy plus drag work, supplied at :data:`RESTART_EFFICIENCY` fuel efficiency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from driveoff_sim.cycle_sim import CycleOptions, CycleResult, simulate
from driveoff_sim.cycles import URBAN_SLICE_S, Cycle, urban
from driveoff_sim.params import Vehicle, default_vehicle
from psychodrive.errors import PsychodriveError, number_text

__all__ = [
    "SOC_TOL_PP",
    "SOC_ENERGY_TOL_PCT",
    "SOC_ENERGY_TOL_MIN_J",
    "soc_tolerance_pp",
    "soc_energy_J",
    "RESTART_ACCEL_RAD_S2",
    "RESTART_EFFICIENCY",
    "soc_neutral",
    "fuel_improvement",
    "FUEL_COLUMNS",
    "FuelImprovement",
    "plot_fuel_improvement",
    "restart_energy_J",
    "restart_fuel_g",
    "speed_aligned_time",
]

#: Tolerance of the SOC neutrality [percentage points].
SOC_TOL_PP = 0.05
#: Largest battery energy a SOC-neutral run may leave unbalanced, as a share of the chemical
#: energy of the fuel it burns [%] (ours: 0.05 pp of a 200 kWh battery is 360 kJ; on the
#: urban slice the "neutral" A-ECMS run kept 66 kJ = 2.1 % of its fuel energy and the ECMS
#: run 189 kJ ≈ 16 g of fuel against 82.5 g burnt).
SOC_ENERGY_TOL_PCT = 0.5
#: Floor of that energy tolerance [J], for a run that burns almost no fuel (below the
#: 864 J of 0.05 pp of the shipped battery, so it never widens the pp tolerance there).
SOC_ENERGY_TOL_MIN_J = 500.0
#: Crankshaft acceleration of an engine restart [rad/s^2] (thesis 5.1.2).
RESTART_ACCEL_RAD_S2 = 300.0
#: Fuel-to-crankshaft efficiency assumed for the restart energy [-] (our assumption).
RESTART_EFFICIENCY = 0.30

FUEL_COLUMNS = (
    "app_pct",
    "driveoff_fuel_saving_g",
    "electric_energy_J",
    "recharge_fuel_g",
    "recharge_recuperation_J",
    "recharge_ice_J",
    "effective_fuel_saving_g",
    "conversion_g_per_kJ",
)


def soc_tolerance_pp(
    capacity_kWh: float, fuel_chemical_J: float, tol_pp: float = SOC_TOL_PP
) -> float:
    """SOC tolerance of a charge-neutral run [percentage points].

    The smaller of ``tol_pp`` and the SOC change that stores
    :data:`SOC_ENERGY_TOL_PCT` of the run's fuel energy (at least
    :data:`SOC_ENERGY_TOL_MIN_J`) in the battery's nominal capacity.

    Parameters
    ----------
    capacity_kWh : float
        Battery capacity [kWh].
    fuel_chemical_J : float
        Chemical energy of the fuel the run burns [J].
    tol_pp : float
        SOC tolerance [percentage points].

    Returns
    -------
    float
        Tolerance [percentage points].
    """
    e_tol = max(SOC_ENERGY_TOL_PCT / 100.0 * abs(fuel_chemical_J), SOC_ENERGY_TOL_MIN_J)
    return min(tol_pp, 100.0 * e_tol / (capacity_kWh * 3.6e6))


def soc_energy_J(pp: float, capacity_kWh: float) -> float:
    """The battery energy a SOC change stands for in the nominal capacity [J].

    Parameters
    ----------
    pp : float
        SOC change [percentage points].
    capacity_kWh : float
        Battery capacity [kWh].
    """
    return pp / 100.0 * capacity_kWh * 3.6e6


def soc_neutral(
    cycle: Cycle,
    vehicle: Vehicle | None = None,
    options: CycleOptions | None = None,
    start_state: dict | None = None,
    tol_pp: float = SOC_TOL_PP,
    max_iter: int = 80,
    soc_reference_pct: float | None = None,
) -> CycleResult:
    """Run a cycle SOC-neutral by the shooting method.

    Parameters
    ----------
    cycle : Cycle
        Driving cycle.
    vehicle : Vehicle, optional
        Vehicle parameters.
    options : CycleOptions, optional
        Run options; ``strategy`` decides the shooting variable (ECMS: λ0, A-ECMS: SOC target).
    start_state : dict, optional
        See :func:`driveoff_sim.cycle_sim.simulate`.
    tol_pp : float
        |SOC_end − SOC_start| tolerance [percentage points]; a run is accepted within
        :func:`soc_tolerance_pp` of it (tighter for a large battery).
    max_iter : int
        Maximum number of cycle runs.
    soc_reference_pct : float, optional
        SOC the run must end at [%]; default its own start SOC. The fuel study passes the
        SOC before the drive-off (50 %), so that the drive-off's electric energy is put back.

    Returns
    -------
    CycleResult
        The SOC-neutral run; ``summary["shooting_iterations"]`` is the number of runs,
        ``summary["shooting_parameter"]``/``["shooting_value"]`` the tuned parameter and
        ``summary["soc_tolerance_pp"]`` the tolerance it met.

    Raises
    ------
    PsychodriveError
        If the iteration does not reach the tolerance within ``max_iter`` runs.
    """
    opt = options or CycleOptions()
    if opt.mode == "conventional":
        res = simulate(cycle, vehicle, opt, start_state)
        res.summary["shooting_iterations"] = 1
        return res
    if opt.strategy == "ecms":
        name, x0, step, lo_b, hi_b = "lambda0", opt.lambda0, 0.25, 0.2, 12.0
    else:
        base = 50.0 if opt.soc_target_pct is None else opt.soc_target_pct
        name, x0, step, lo_b, hi_b = "soc_target_pct", base, 1.0, 32.0, 68.0

    capacity_kWh = (vehicle or default_vehicle()).battery.capacity_kWh
    tols: list[float] = []

    def run(x: float) -> tuple[float, CycleResult]:
        r = simulate(cycle, vehicle, replace(opt, **{name: float(x)}), start_state)
        ref = r.summary["soc_start_pct"] if soc_reference_pct is None else soc_reference_pct
        tols.append(soc_tolerance_pp(capacity_kWh, r.energy["fuel_chemical_J"], tol_pp))
        return r.summary["soc_end_pct"] - ref, r

    # for ECMS a larger λ0 charges (f rises); for A-ECMS a higher target charges too
    xs: list[float] = []
    fs: list[float] = []

    fuels: list[float] = []
    times: list[float] = []

    def done(it: int, x: float, r: CycleResult) -> CycleResult:
        r.summary["shooting_iterations"] = it
        # the whole shooting, not only its last run
        r.summary["compute_time_s"] = float(sum(times))
        r.summary["shooting_parameter"] = name
        r.summary["shooting_value"] = x
        r.summary["soc_tolerance_pp"] = tols[-1]
        r.extra["shooting_runs"] = pd.DataFrame({name: xs, "soc_error_pp": fs, "fuel_g": fuels})
        return r

    it = 0

    def evaluate(x: float):
        nonlocal it
        it += 1
        f, r = run(x)
        xs.append(x)
        fs.append(f)
        fuels.append(r.summary["fuel_g"])
        times.append(r.summary["compute_time_s"])
        return f, r

    # phase A: secant steps until the root is bracketed
    x = float(x0)
    a = b = None  # bracket ends with f(a) < 0 < f(b)
    while it < max_iter:
        f, r = evaluate(x)
        if abs(f) <= tols[-1]:
            return done(it, x, r)
        if f < 0:
            a = x if a is None or fs[xs.index(a)] < f else a
        else:
            b = x if b is None or fs[xs.index(b)] > f else b
        if a is not None and b is not None:
            break
        if len(xs) >= 2 and fs[-1] != fs[-2]:
            x_new = xs[-1] - fs[-1] * (xs[-1] - xs[-2]) / (fs[-1] - fs[-2])
            x_new = min(max(x_new, xs[-1] - 4.0 * step), xs[-1] + 4.0 * step)
        else:
            x_new = x - math.copysign(step, f)
        x = float(min(max(x_new, lo_b), hi_b))
    # phase B: Illinois-style regula falsi alternating with bisection inside the bracket
    k = 0
    while a is not None and b is not None and it < max_iter - 6 and abs(b - a) > 1e-4 * step:
        fa, fb = fs[xs.index(a)], fs[xs.index(b)]
        x = a - fa * (b - a) / (fb - fa) if k % 2 == 0 else 0.5 * (a + b)
        k += 1
        f, r = evaluate(x)
        if abs(f) <= tols[-1]:
            return done(it, x, r)
        if f < 0:
            a = x
        else:
            b = x
    # phase C: the end SOC is piecewise continuous in the parameter (discrete gear and mode
    # decisions make small jumps); probe the neighbourhood of the best run
    # probe around the best run, widening the window as the probes fail
    centre = xs[int(np.argmin(np.abs(fs)))]
    n = 1
    while it < max_iter:
        # van der Corput points in centre ± w, w growing from 0.25 to 1 step
        q, den, m = 0.0, 1.0, n
        while m:
            den *= 2.0
            q += (m % 2) / den
            m //= 2
        width = step * min(0.25 + 0.05 * n, 1.0)
        n += 1
        x = float(min(max(centre + (q - 0.5) * 2.0 * width, lo_b), hi_b))
        f, r = evaluate(x)
        if abs(f) <= tols[-1]:
            return done(it, x, r)
    best = int(np.argmin(np.abs(fs)))
    raise PsychodriveError(
        f"shooting did not reach SOC neutrality within {max_iter} runs on cycle {cycle.name!r}: "
        f"best {name} = {xs[best]:.4g} leaves SOC {fs[best]:+.3f} percentage points off "
        f"(tolerance ±{tols[best]:.3g} pp{_energy_note(tols[best], tol_pp, capacity_kWh)})"
        f"{_jump_hint(name, xs, fs)}"
    )


def _energy_note(tol: float, tol_pp: float, capacity_kWh: float) -> str:
    """Why the tolerance is below ``tol_pp``: the battery energy it stands for."""
    if tol >= tol_pp:
        return ""
    e_J = soc_energy_J(tol, capacity_kWh)
    why = (
        f"the {SOC_ENERGY_TOL_MIN_J:g} J floor"
        if math.isclose(e_J, SOC_ENERGY_TOL_MIN_J, rel_tol=1e-9)
        else f"{SOC_ENERGY_TOL_PCT:g} % of the fuel's energy"
    )
    return f": {e_J / 1e3:.3g} kJ of the {capacity_kWh:g} kWh battery, {why}"


def _jump_hint(name: str, xs: list[float], fs: list[float]) -> str:
    """Where the end SOC error changes sign across the tolerance band between two runs
    closest in the shooting parameter: the jump of a discrete decision, said in the message."""
    order = np.argsort(xs)
    x = np.asarray(xs, dtype=float)[order]
    f = np.asarray(fs, dtype=float)[order]
    k = np.flatnonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)
    if not len(k):
        return ""
    j = int(k[np.argmin(x[k + 1] - x[k])])
    if name == "soc_target_pct":  # the A-ECMS
        # a mode switch one coarse step earlier or later moves the end SOC by one step of
        # charging (a 40 s drive-off cycle: 0.28 pp at 0.5 s, neutral at 0.2 s)
        advice = (
            "; a finer coarse step (`driveoff-sim cycle --dt-coarse 0.2`: the jump is about "
            "one coarse step of charging) or a neighbouring anticipation weight (`cycle "
            "--anticipation`, e.g. 0.90) usually converges, and `driveoff-sim compare` leaves "
            "such a weight out of its pairing"
        )
    else:  # the plain ECMS's lambda0: no calibration neighbourhood to step to
        advice = (
            "; the plain ECMS has no other shooting parameter: compare at equal charge "
            "with the A-ECMS (the default strategy)"
        )
    return (
        f"; the end SOC jumps from {f[j]:+.3f} to {f[j + 1]:+.3f} pp at {name} = {x[j]:.6g} "
        f"(within a step of {x[j + 1] - x[j]:.2g}: a discrete gear or mode decision){advice}"
    )


def _scan_runs(
    res: CycleResult, cycle, vehicle, opt, start, ref_pct, half_width: float, n: int
) -> pd.DataFrame:
    """Extra runs around the shot parameter value: (SOC error, fuel) pairs for the charge regression."""
    name = res.summary.get("shooting_parameter")
    if name is None:
        return pd.DataFrame(columns=["soc_error_pp", "fuel_g"])
    x0 = float(res.summary["shooting_value"])
    rows = []
    for d in np.linspace(-half_width, half_width, n):
        r = simulate(cycle, vehicle, replace(opt, **{name: x0 + float(d)}), start)
        rows.append(
            {"soc_error_pp": r.summary["soc_end_pct"] - ref_pct, "fuel_g": r.summary["fuel_g"]}
        )
    runs = res.extra["shooting_runs"][["soc_error_pp", "fuel_g"]]
    return pd.concat([runs, pd.DataFrame(rows)], ignore_index=True)


def joint_charge_regression(
    samples: list[pd.DataFrame], window_pp: float = 2.0
) -> tuple[np.ndarray, float]:
    """Fuel at SOC neutrality of several scenarios with a common marginal charge cost.

    Fits ``fuel_s = a_s + b ΔSOC`` (one intercept per scenario, one slope; least squares
    over the runs with |ΔSOC| ≤ ``window_pp``) — the SOC-correction regression of
    SAE J1711 applied jointly, so that the difference of the intercepts compares the
    scenarios at exactly equal battery charge and averages out the small jumps discrete
    gear and mode decisions put on single runs.

    Parameters
    ----------
    samples : list of DataFrame
        Per scenario, runs with ``soc_error_pp`` (end SOC minus the reference [pp]) and
        ``fuel_g`` [g].
    window_pp : float
        Only runs within ± this SOC error [pp] enter the fit.

    Returns
    -------
    tuple
        ``(a [g] per scenario, b [g per percentage point])``.
    """
    rows, cols, y = [], len(samples), []
    for k, df in enumerate(samples):
        near = df[df.soc_error_pp.abs() <= window_pp]
        for _, r in near.iterrows():
            e = np.zeros(cols + 1)
            e[k] = 1.0
            e[cols] = r.soc_error_pp
            rows.append(e)
            y.append(r.fuel_g)
    X = np.array(rows)
    coef, *_ = np.linalg.lstsq(X, np.array(y), rcond=None)
    return coef[:cols], float(coef[cols])


def restart_energy_J(
    w_sync_rad_s: float, vehicle: Vehicle, accel_rad_s2: float = RESTART_ACCEL_RAD_S2
) -> float:
    """Energy to spin the crankshaft from 0 to ``w_sync`` at constant acceleration [J].

    Kinetic energy ½ J ω² plus the work against the engine's drag torque (motored torque
    curve of the vehicle file) during the spin-up of ω/α seconds.

    Parameters
    ----------
    w_sync_rad_s : float
        Engine speed to reach [rad/s].
    vehicle : Vehicle
        Gives the crankshaft inertia [kg m²] and the drag-torque curve.
    accel_rad_s2 : float
        Constant spin-up acceleration [rad/s²] (thesis 5.1.2: 300).

    Returns
    -------
    float
        Mechanical energy of the restart [J].
    """
    from driveoff_sim.maps import ice_drag_torque

    j = vehicle.ice.crankshaft_inertia_kgm2
    w = np.linspace(0.0, w_sync_rad_s, 201)
    drag = -ice_drag_torque(vehicle, w * 30.0 / math.pi)  # positive magnitude [N m]
    # dt = dw / alpha: work = ∫ T_drag ω dt = ∫ T_drag ω dω / α
    work_drag = float(np.trapezoid(drag * w, w)) / accel_rad_s2
    return 0.5 * j * w_sync_rad_s**2 + work_drag


def restart_fuel_g(w_sync_rad_s: float, vehicle: Vehicle) -> float:
    """Fuel of one engine restart to ``w_sync`` [g]: :func:`restart_energy_J` supplied at
    :data:`RESTART_EFFICIENCY` (the start-stop credit here and ``cycle --start-stop``)."""
    e = restart_energy_J(w_sync_rad_s, vehicle)
    return e / (RESTART_EFFICIENCY * vehicle.ice.fuel_lhv_J_per_g)


#: Longest drive-off of the fuel study [s]; one that does not lock up by then is refused.
DRIVEOFF_T_END_S = 20.0


def _driveoff(app: float, em: bool, vehicle: Vehicle):
    from driveoff_sim.experiments import simulate_driveoff

    return simulate_driveoff(app, em, vehicle=vehicle, t_end=DRIVEOFF_T_END_S, t_after_sync=0.0)


def speed_aligned_time(cycle: Cycle, t_drive_off_s: float, v_mps: float) -> float:
    """First instant after the drive-off start at which the cycle reaches ``v_mps`` [s].

    The subsequent driving of the fuel study joins the cycle where the cycle's own
    speed equals the lock-up speed of the drive-off, so that the same subsequent driving
    (thesis 5.1.2, Fig. 5.6: drive-off, then the blue part of the slice) follows every
    drive-off, whatever its duration. Joining at ``t_do + duration`` instead would start
    a fixed-APP drive-off that is slower than the trace (10 % APP: 0.4 m/s² against the
    trace's ~1.2 m/s²) metres and m/s behind the virtual vehicle; the backward model's
    catch-up then costs a scenario-dependent amount of fuel (≈1.9 g in the 1.3 s by which
    the EM drive-off at 10 % APP is shorter) that has nothing to do with the charge.
    Linear interpolation between the 1 Hz samples; if the cycle never reaches the speed
    before it next stops, the drive-off's own end time is not known here and the
    instant of the cycle's speed maximum in that stretch is returned.
    """
    t = np.asarray(cycle.time_s, dtype=float)
    v = np.asarray(cycle.speed_mps, dtype=float)
    k0 = int(np.searchsorted(t, t_drive_off_s, side="left"))
    for k in range(max(k0, 1), t.size):
        if v[k] >= v_mps:
            if v[k] == v[k - 1]:
                return float(t[k])
            f = (v_mps - v[k - 1]) / (v[k] - v[k - 1])
            return float(t[k - 1] + min(max(f, 0.0), 1.0) * (t[k] - t[k - 1]))
        if v[k] <= 0.0 and k > k0 + 1:  # next stop before the speed was reached
            seg = slice(k0, k)
            return float(t[seg][int(np.argmax(v[seg]))])
    return float(t[-1])


def _start_from(do, t0: float, cycle: Cycle | None = None) -> dict:
    """Lock-up state of a drive-off as the start of the subsequent driving.

    With ``cycle`` the subsequent driving joins the trace where it reaches the lock-up
    speed (:func:`speed_aligned_time`); without, at ``t0`` + the drive-off duration.
    """
    from driveoff_sim import kernel as K

    x = do.state
    v = float(x[K.X_V])
    t_join = t0 + float(x[K.X_T]) if cycle is None else speed_aligned_time(cycle, t0, v)
    return {
        "time_s": t_join,
        "v_mps": v,
        "soc": float(x[K.X_SOC]),
        "distance_m": float(x[K.X_POS]),
        "gear": 1,
    }


def _ice_efficiency_pct(energy: dict) -> float:
    """Engine efficiency of a drive-off: engine work over fuel energy [%] (thesis 5.1.2
    quotes 10.37 % and 14.81 % for the drive-offs without EM at 10 % and 20 % APP)."""
    fuel_j = float(energy.get("fuel_J", 0.0))
    if fuel_j <= 0.0:
        return float("nan")
    return 100.0 * (fuel_j - float(energy["loss_engine_J"])) / fuel_j


@dataclass
class FuelImprovement:
    """Result of :func:`fuel_improvement`: ``table`` (one row per APP) and ``details``."""

    table: pd.DataFrame
    details: dict


def fuel_improvement(
    apps=(10, 20, 30, 40, 50),
    vehicle: Vehicle | None = None,
    options: CycleOptions | None = None,
    start_stop: bool = False,
    progress=None,
    n_scan: int = 9,
) -> FuelImprovement:
    """The fuel-improvement experiment of Table 5.4 on the urban slice.

    Parameters
    ----------
    apps : tuple of float
        Pedal positions of the drive-off [%].
    vehicle : Vehicle, optional
        Vehicle parameters.
    options : CycleOptions, optional
        Options of the subsequent (hybrid) driving.
    start_stop : bool
        Credit an engine that is off during purely electric drive-offs (see module docstring).
    progress : callable, optional
        Called with a short text after each APP.
    n_scan : int
        Extra runs per scenario around the SOC-neutral parameter for the joint charge
        regression (:func:`joint_charge_regression`); the subsequent-driving fuel of each
        scenario is its intercept at exact neutrality.

    Returns
    -------
    FuelImprovement
        ``table`` has :data:`FUEL_COLUMNS` plus totals, overall drive-off efficiencies
        and the start-stop credit; ``details`` holds per APP and mode the drive-off energy
        flows (Fig. 5.8) and the SOC-neutral cycle summaries.
    """
    veh = vehicle or default_vehicle()
    # subsequent driving with the engine coupled: recharge by recuperation and load-point
    # upshifting only (Fig. 5.7); electric-only driving phases would add mode-switch jumps
    opt = replace(options or CycleOptions(), mode="hybrid", em_drive=False)
    cyc = urban()
    t_do = float(cyc.drive_off_times_s()[0])  # drive-off instant in the slice
    ref = veh.battery.initial_soc_pct
    details: dict = {"urban_slice_s": URBAN_SLICE_S, "drive_off_time_s": t_do, "runs": {}}
    scen = []
    for app in apps:
        if not (0.0 < float(app) <= 100.0):
            raise PsychodriveError(f"--app: expected 0 < APP <= 100 %, got {number_text(app)}")
    # every drive-off first (milliseconds each): one that does not lock up is no drive-off
    # to compare, refused before the shootings (--app 1 ran and printed a saving, review)
    dos = {}
    for app in apps:
        for em in (False, True):
            do = _driveoff(float(app), em, veh)
            if math.isnan(do.metrics.get("duration_s", math.nan)):
                raise PsychodriveError(
                    f"--app {float(app):g}: the drive-off {'with' if em else 'without'} EM does "
                    f"not lock up within {DRIVEOFF_T_END_S:g} s (speed at the end "
                    f"{do.metrics.get('velocity_after_mps', math.nan):.2f} m/s): the fuel study "
                    "compares finished drive-offs; give a higher APP"
                )
            dos[(float(app), em)] = do
    for app in apps:
        app = float(app)
        per = {}
        for em in (False, True):
            do = dos[(app, em)]
            start = _start_from(do, t_do, cyc)
            # the end SOC has jumps of ~0.1 pp (discrete decisions), twice the tolerance:
            # the probing phase may need more runs than a whole cycle does (50 % APP: 62)
            res = soc_neutral(cyc, veh, opt, start_state=start, soc_reference_pct=ref, max_iter=160)
            samples = _scan_runs(res, cyc, veh, opt, start, ref, 1.5, n_scan)
            per[em] = (do, res, samples)
        scen.append((app, per))
        if progress is not None:
            progress(f"APP {app:g} %")
    # one marginal charge cost for the common subsequent driving, one intercept per scenario
    samples = [per[em][2] for _, per in scen for em in (False, True)]
    intercepts, b_pp = joint_charge_regression(samples)
    kj_per_pp = veh.battery.capacity_kWh * 3.6e6 / 100.0 / 1e3
    rows = []
    for k, (app, per) in enumerate(scen):
        (do0, r0, _), (do1, r1, _) = per[False], per[True]
        f_do0, f_do1 = do0.metrics["fuel_g"], do1.metrics["fuel_g"]
        e_el1 = do1.metrics["electric_energy_J"] - do0.metrics["electric_energy_J"]
        dsoc_pp = (
            r0.summary["soc_start_pct"] - r1.summary["soc_start_pct"]
        )  # charge the EM drive-off took
        recharge = b_pp * dsoc_pp
        saving = f_do0 - f_do1
        f_sub0, f_sub1 = intercepts[2 * k], intercepts[2 * k + 1]
        pure_electric = do1.metrics["heat_J"] <= 1e-6
        credit = 0.0
        if start_stop and pure_electric:
            from driveoff_sim import kernel as K

            w_sync = float(do1.state[K.X_WE])
            credit = f_do1 - restart_fuel_g(w_sync, veh)
        rows.append(
            {
                "app_pct": app,
                "driveoff_fuel_saving_g": saving,
                "electric_energy_J": e_el1,
                "recharge_fuel_g": recharge,
                "recharge_recuperation_J": r1.energy["battery_charge_recuperation_J"],
                "recharge_ice_J": r1.energy["battery_charge_ice_J"],
                "effective_fuel_saving_g": saving - recharge,
                "conversion_g_per_kJ": recharge / (e_el1 / 1e3) if e_el1 > 0 else float("nan"),
                "driveoff_fuel_without_em_g": f_do0,
                "driveoff_fuel_with_em_g": f_do1,
                "driveoff_soc_drop_pp": dsoc_pp,
                "marginal_charge_cost_g_per_pp": b_pp,
                "marginal_charge_cost_g_per_kJ": b_pp / kj_per_pp,
                "pure_electric": bool(pure_electric),
                "start_stop_credit_g": credit,
                "effective_fuel_saving_start_stop_g": saving - recharge + credit,
                "ice_efficiency_without_em_pct": _ice_efficiency_pct(do0.energy),
                "overall_efficiency_without_em_pct": do0.metrics["overall_efficiency_pct"],
                "overall_efficiency_with_em_pct": do1.metrics["overall_efficiency_pct"],
                "shooting_iterations_without_em": r0.summary["shooting_iterations"],
                "shooting_iterations_with_em": r1.summary["shooting_iterations"],
                "soc_end_without_em_pct": r0.summary["soc_end_pct"],
                "soc_end_with_em_pct": r1.summary["soc_end_pct"],
                "fuel_subsequent_without_em_g": f_sub0,
                "fuel_subsequent_with_em_g": f_sub1,
                "effective_fuel_saving_direct_g": (f_do0 + f_sub0) - (f_do1 + f_sub1),
                "fuel_total_without_em_single_run_g": f_do0 + r0.summary["fuel_g"],
                "fuel_total_with_em_single_run_g": f_do1 + r1.summary["fuel_g"],
            }
        )
        details["runs"][app] = {
            "without_em": {"energy": do0.energy, "metrics": do0.metrics, "cycle": r0.summary},
            "with_em": {"energy": do1.energy, "metrics": do1.metrics, "cycle": r1.summary},
        }
    details["marginal_charge_cost_g_per_pp"] = b_pp
    return FuelImprovement(pd.DataFrame(rows), details)


def plot_fuel_improvement(table: pd.DataFrame, details: dict, out_dir) -> list:
    """Figures of the fuel study: recharge split (Fig. 5.7), savings (Table 5.4), energy flows (Fig. 5.8)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    from psychodrive._io import atomic_write_bytes

    sns.set_theme(style="whitegrid")
    out = Path(out_dir)
    written = []

    def save(fig, name):
        from driveoff_sim.params import stamped_png

        fig.tight_layout()
        atomic_write_bytes(out / name, stamped_png(fig, 110))
        written.append(out / name)

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(table))
    ax[0].bar(x - 0.2, table["driveoff_fuel_saving_g"], 0.4, label="drive-off saving")
    ax[0].bar(x + 0.2, table["recharge_fuel_g"], 0.4, label="recharge fuel")
    ax[0].plot(x, table["effective_fuel_saving_g"], "ko-", label="effective saving")
    ax[0].axhline(0, color="k", lw=0.8)
    ax[0].set_xticks(x, [f"{a:g} %" for a in table["app_pct"]])
    ax[0].set_xlabel("APP")
    ax[0].set_ylabel("fuel [g]")
    ax[0].set_title("Fuel improvement, SOC-neutral (Table 5.4)")
    ax[0].legend(fontsize=8)
    ax[1].bar(x, table["recharge_recuperation_J"] / 1e3, label="recuperation")
    ax[1].bar(
        x,
        table["recharge_ice_J"] / 1e3,
        bottom=table["recharge_recuperation_J"] / 1e3,
        label="ICE load-point upshift",
    )
    # the gross charge of the whole subsequent driving (Fig. 5.7), beside the much smaller
    # energy the EM drive-off drew, which its SOC-neutral evaluation has to put back
    # on its own axis: 3-10 kJ sat on the x axis of the 0-470 kJ bars (cycle review)
    e_kj = table["electric_energy_J"].to_numpy(dtype=float) / 1e3
    ax_e = ax[1].twinx()
    ax_e.plot(x, e_kj, "kD", markersize=6, label="electric energy of the EM drive-off (right axis)")
    ax_e.set_ylim(0.0, 1.6 * max(float(np.nanmax(e_kj)) if len(e_kj) else 1.0, 1e-3))
    ax_e.set_ylabel("electric energy of the EM drive-off [kJ]")
    ax_e.grid(False)
    ax[1].set_xticks(x, [f"{a:g} %" for a in table["app_pct"]])
    ax[1].set_xlabel("APP")
    ax[1].set_ylabel("charge into the battery [kJ]")
    ax[1].set_title("Recharge in the subsequent driving (Fig. 5.7)")
    ax[1].margins(y=0.4)  # room above the tallest bar for the legend
    h1, l1 = ax[1].get_legend_handles_labels()
    h2, l2 = ax_e.get_legend_handles_labels()
    ax_e.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    save(fig, "fuel_improvement.png")

    # Fig. 5.8: energy inputs and outputs+losses per drive-off
    labels, inputs, outputs = [], [], []
    for app, d in details["runs"].items():
        for key, lab in (("without_em", "w/o EM"), ("with_em", "with EM")):
            e = d[key]["energy"]
            labels.append(f"{app:g} % {lab}")
            inputs.append(
                {
                    k: v
                    for k, v in e.items()
                    if k.startswith("E_in") or k in ("fuel_J", "electric_J")
                }
            )
            outputs.append(e)
    fig, ax = plt.subplots(1, 2, figsize=(12, 0.5 * len(labels) + 2))
    in_keys = sorted({k for e in outputs for k in e if _is_input(k)})
    out_keys = sorted({k for e in outputs for k in e if _is_output(k)})
    y = np.arange(len(labels))
    left = np.zeros(len(labels))
    for k in in_keys:
        vals = np.array([max(float(e.get(k, 0.0)), 0.0) for e in outputs]) / 1e3
        ax[0].barh(y, vals, left=left, label=_energy_label(k))
        left += vals
    ax[0].set_yticks(y, labels)
    ax[0].set_xlabel("energy input [kJ]")
    ax[0].set_title("(a) inputs")
    ax[0].legend(fontsize=7)
    left = np.zeros(len(labels))
    for k in out_keys:
        vals = np.array([max(float(e.get(k, 0.0)), 0.0) for e in outputs]) / 1e3
        ax[1].barh(y, vals, left=left, label=_energy_label(k))
        left += vals
    ax[1].set_yticks(y, labels)
    ax[1].set_xlabel("energy output and losses [kJ]")
    ax[1].set_title("(b) kinetic energy and losses (Fig. 5.8)")
    ax[1].legend(fontsize=7)
    save(fig, "driveoff_energy_flows.png")
    return written


#: Legend labels of the energy terms of a drive-off (Fig. 5.8).
ENERGY_LABELS = {
    "fuel_J": "fuel (chemical)",
    "electric_J": "electric (battery DC)",
    "kinetic_J": "kinetic energy",
    "potential_J": "potential energy",
    "loss_aero_J": "aerodynamic drag",
    "loss_batt_J": "battery loss",
    "loss_clutch_J": "clutch slip (heat)",
    "loss_crank_J": "crankshaft damping",
    "loss_em_J": "motor + inverter loss",
    "loss_engine_J": "engine loss",
    "loss_roll_J": "rolling resistance",
    "loss_tire_J": "tyre slip",
    "loss_trans_J": "transmission loss",
}


def _energy_label(key: str) -> str:
    """Readable legend label of an energy column (the column name if unknown)."""
    return ENERGY_LABELS.get(key, key.removesuffix("_J").replace("_", " "))


def _is_input(key: str) -> bool:
    k = key.lower()
    return (
        ("fuel" in k or "battery" in k or "chem" in k or "electric" in k)
        and "loss" not in k
        and "residual" not in k
    )


def _is_output(key: str) -> bool:
    k = key.lower()
    return ("loss" in k or "kinetic" in k) and "residual" not in k and "pct" not in k
