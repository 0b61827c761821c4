"""Rule-based DCT shift logic (thesis 4.4.3, Fig. 4.17) and the shift-phase timing of 5.2.2.

- **Shift map**: over a grid of vehicle speed and acceleration, the gear whose engine
  operating point (from the inverse longitudinal model, Eq. 4.41) has the best engine
  efficiency ``P / (ṁ H_u)``, among gears that keep the engine between a minimum
  driving speed and a maximum shift speed with a torque reserve (:func:`build_shift_map`).
- **Watchdog**: a new gear is commanded only after the engaged one has been used for
  1.2 s (Table 4.1 controller data; :func:`shift_command`).
- **Braking**: gear from speed thresholds only (:func:`braking_gear`).
- **Shift phases** (5.2.2): preparation (synchroniser of the target gear), torque
  transfer between the clutches, speed adjustment of the engine; the durations are
  :data:`PREP_S`, :data:`TORQUE_TRANSFER_S`, :data:`SPEED_ADJUST_S` (≈0.5 s each in
  Fig. 5.9). The phases themselves are integrated by :mod:`driveoff_sim.cycle_sim`,
  which records the clutch heat of each shift.

Odd gears run on clutch C1, even gears on C2 (Table 4.1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from driveoff_sim.backward import wheel_torque_request
from driveoff_sim.maps import M_FUEL, M_FULL_LOAD, interp1, interp2
from driveoff_sim.params import (
    P_AREA,
    P_CD,
    P_ETA_DCT,
    P_I_1,
    P_I_2,
    P_I_3,
    P_I_4,
    P_I_5,
    P_I_6,
    P_I_7,
    P_LHV,
    P_MASS,
    P_R_DYN,
    P_RHO_AIR,
    P_ROLL_A,
    P_ROLL_C,
    P_W_IDLE,
)

if TYPE_CHECKING:
    import pandas as pd

    from driveoff_sim.cycle_sim import CycleOptions, CycleResult
    from driveoff_sim.params import Vehicle

__all__ = [
    "WATCHDOG_S",
    "PREP_S",
    "TORQUE_TRANSFER_S",
    "SPEED_ADJUST_S",
    "build_shift_map",
    "map_gear",
    "braking_gear",
    "shift_command",
    "clutch_of_gear",
]

#: Minimum time in a gear before the next shift [s] (thesis 4.4.3).
WATCHDOG_S = 1.2
#: Preparation phase: synchroniser engages the target gear [s].
PREP_S = 0.2
#: Torque transfer from the off-going to the on-coming clutch [s] (Fig. 5.9: about 0.5 s).
TORQUE_TRANSFER_S = 0.5
#: Speed adjustment of the engine to the new gear [s] (Fig. 5.9: about 0.5 s).
SPEED_ADJUST_S = 0.5


def clutch_of_gear(gear: int) -> int:
    """Clutch of a gear: 1 (C1) for odd gears, 2 (C2) for even gears."""
    return 1 if gear % 2 == 1 else 2


def build_shift_map(
    v_grid: np.ndarray,
    a_grid: np.ndarray,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    w_min_drive: float,
    w_max_shift: float,
    torque_reserve: float = 0.9,
) -> np.ndarray:
    """Gear-shift map from the engine efficiency in each gear (Fig. 4.17).

    For every (speed, acceleration) cell the wheel torque follows from the inverse
    longitudinal model (Eq. 4.41, no grade); in each gear the engine operating point is
    ``ω = v i_g / r_dyn``, ``T = T_wheel / (i_g η)`` and its efficiency ``T ω / (ṁ H_u)``.

    Parameters
    ----------
    v_grid, a_grid : numpy.ndarray
        Vehicle speed [m/s] and acceleration [m/s^2] grids.
    p, maps, moff : numpy.ndarray
        Packed parameters and maps (:mod:`driveoff_sim.params`, :mod:`driveoff_sim.maps`).
    w_min_drive : float
        Lowest engine speed in gears ≥ 2 while driving [rad/s].
    w_max_shift : float
        Highest engine speed before an upshift is forced [rad/s].
    torque_reserve : float
        Fraction of the full-load torque a gear may use [-].

    Returns
    -------
    numpy.ndarray
        ``gear[i_v, i_a]`` (1-based, int64): the most efficient feasible gear; if none is
        feasible, the lowest gear within the speed limit; when coasting (no positive
        engine torque) the highest gear above ``w_min_drive``.
    """
    ratios = np.array([p[P_I_1], p[P_I_2], p[P_I_3], p[P_I_4], p[P_I_5], p[P_I_6], p[P_I_7]])
    r_dyn, mass, eta_tr, lhv = p[P_R_DYN], p[P_MASS], p[P_ETA_DCT], p[P_LHV]
    nv, na, ng = v_grid.size, a_grid.size, ratios.size
    out = np.ones((nv, na), dtype=np.int64)
    for iv, v in enumerate(v_grid):
        w_wheel = v / r_dyn
        mu_roll = p[P_ROLL_A] + p[P_ROLL_C] * v
        for ia, a in enumerate(a_grid):
            t_wh = wheel_torque_request(
                a, v, 0.0, mass, mass, r_dyn, mu_roll, p[P_RHO_AIR], p[P_AREA], p[P_CD]
            )
            best_g, best_eta = 0, -1.0
            coast_g = 1
            low_g = 0
            for g in range(ng):
                w = w_wheel * ratios[g]
                if w > w_max_shift:
                    continue
                if low_g == 0:
                    low_g = g + 1
                if g > 0 and w < w_min_drive:
                    continue
                coast_g = g + 1
                if t_wh <= 0.0:
                    continue
                t_e = t_wh / (ratios[g] * eta_tr)
                w_eval = max(w, p[P_W_IDLE])
                if t_e > torque_reserve * interp1(maps, moff[M_FULL_LOAD], w_eval):
                    continue
                fuel = interp2(maps, moff[M_FUEL], w_eval, t_e)
                eta = t_e * w_eval / (fuel * lhv) if fuel > 0 else 0.0
                if eta > best_eta:
                    best_eta, best_g = eta, g + 1
            if t_wh <= 0.0:
                out[iv, ia] = coast_g
            elif best_g > 0:
                out[iv, ia] = best_g
            else:
                out[iv, ia] = max(low_g, 1)
    return out


@nb.njit(cache=True)
def map_gear(
    gear_map: np.ndarray, v_grid: np.ndarray, a_grid: np.ndarray, v: float, a: float
) -> int:
    """Look up the shift map at the nearest grid cell (gear maps are not interpolated)."""
    iv = int(np.argmin(np.abs(v_grid - v)))
    ia = int(np.argmin(np.abs(a_grid - a)))
    return int(gear_map[iv, ia])


@nb.njit(cache=True)
def braking_gear(v: float, ratios: np.ndarray, r_dyn: float, w_brake_min: float) -> int:
    """Gear while braking from speed thresholds: the highest gear with engine speed ≥ ``w_brake_min``.

    The threshold speed of gear g is ``w_brake_min r_dyn / i_g``; below the first-gear
    threshold gear 1 is kept (the clutch opens at low speed).
    """
    w_wheel = v / r_dyn
    g_sel = 1
    for g in range(ratios.size):
        if w_wheel * ratios[g] >= w_brake_min:
            g_sel = g + 1
    return g_sel


@nb.njit(cache=True)
def shift_command(
    current: int, desired: int, time_in_gear_s: float, watchdog_s: float, max_step: int
) -> int:
    """Gear to command: ``desired`` (at most ``max_step`` gears away) once the watchdog has expired."""
    if desired == current or time_in_gear_s < watchdog_s:
        return current
    if desired > current + max_step:
        return current + max_step
    if desired < current - max_step:
        return current - max_step
    return desired


def upshift_study(
    acc_mps2: float = 0.4,
    v_end_mps: float = 30.0,
    vehicle: Vehicle | None = None,
    soc_start_pct: float | None = None,
    options: CycleOptions | None = None,
) -> tuple[pd.DataFrame, dict[bool, CycleResult]]:
    """Heat of the sequential upshifts of a constant-acceleration run with and without EM (5.2.2).

    The run (:func:`driveoff_sim.cycles.constant_acceleration`) is simulated in
    conventional operation (motor off) and in hybrid operation (A-ECMS); for each phased
    upshift into gears 2–7 the heat of the on-coming clutch (C1 for odd, C2 for even
    gears) is taken. If a gear is reached more than once, the first upshift into it counts.

    Parameters
    ----------
    acc_mps2 : float
        Constant acceleration of the run [m/s²] (0.4 ≈ 10 % APP; 0.7 for the
        load-point-upshifting case).
    v_end_mps : float
        Speed at which the run ends [m/s].
    vehicle : Vehicle, optional
        Default: the shipped vehicle.
    soc_start_pct : float, optional
        Start SOC of the run with the motor [%] (default the vehicle's; above the A-ECMS
        target the motor drives, below it charges); the run without it starts at the
        vehicle's.
    options : CycleOptions, optional
        Base options of both runs (the mode is set per run).

    Returns
    -------
    pandas.DataFrame
        Columns ``gear, heat_without_em_J, heat_with_em_J`` (NaN where the run had no such
        upshift) plus ``clutch``, ``em_torque_with_em_Nm`` (EM torque at the shift) and the
        shift times.
    """
    from dataclasses import replace

    import pandas as pd

    from driveoff_sim.cycle_sim import CycleOptions, simulate
    from driveoff_sim.cycles import constant_acceleration

    cyc = constant_acceleration(acc_mps2, v_end_mps)
    base = options or CycleOptions()
    res = {}
    for em in (False, True):
        opt = replace(
            base,
            mode="hybrid" if em else "conventional",
            soc_start_pct=soc_start_pct if em else None,
            em_drive=False,  # the engine drives through every gear (no electric-only phases)
        )
        res[em] = simulate(cyc, vehicle, opt)
    rows = []
    for g in range(2, 8):
        row = {"gear": g, "clutch": "C1" if g % 2 else "C2"}
        for em, key in ((False, "without_em"), (True, "with_em")):
            sh = res[em].shifts
            hit = sh[(sh.to_gear == g) & (sh.from_gear == g - 1) & (sh.phased == 1)]
            row[f"heat_{key}_J"] = float(hit.heat_J.iloc[0]) if len(hit) else float("nan")
            row[f"time_{key}_s"] = float(hit.time_s.iloc[0]) if len(hit) else float("nan")
            if em and len(hit):
                tr = res[em].trace
                k = int(np.searchsorted(tr.time_s.to_numpy(), hit.time_s.iloc[0]))
                row["em_torque_with_em_Nm"] = float(tr.em_torque_Nm.iloc[min(k, len(tr) - 1)])
        rows.append(row)
    cols = [
        "gear",
        "heat_without_em_J",
        "heat_with_em_J",
        "clutch",
        "em_torque_with_em_Nm",
        "time_without_em_s",
        "time_with_em_s",
    ]
    return pd.DataFrame(rows).reindex(columns=cols), res
