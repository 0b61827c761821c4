"""Driving-cycle simulation with the hybrid forward/backward approach (thesis 4.1, 4.4, 4.5).

Phases and step sizes (multi-rate)
----------------------------------
* **Coarse phase** (clutch locked in a gear, or open at low speed / standstill): the
  backward model (:mod:`driveoff_sim.backward`, Eqs. 4.37–4.41) sets the wheel-torque
  request from the cycle, the shift logic (:mod:`driveoff_sim.shifting`) picks the gear,
  the extended (A-)ECMS (:mod:`driveoff_sim.aecms`) splits it between ICE and EM, and
  the rigid drivetrain is integrated with ``dt_coarse`` (default 0.5 s, a divisor of the
  1 Hz cycle grid). With the clutch locked and the tyre treated as rigid (no slip loss),
  nothing in this phase is faster than the step: the engine torque lag (PT1 ≈ 0.12 s)
  is taken as settled within the step.
* **Drive-off (launch) phase** (forward, ``dt_fine`` = 1 ms): every new standstill-to-motion
  and every re-acceleration below the first-gear lock-up speed starts a drive-off in
  first gear under the drive-off controller of 4.4.1 (target engine speed = plateau +
  ramp over the clutch output speed, desired ICE torque from APP and engine speed —
  maps of :mod:`driveoff_sim.maps`; clutch torque by the P-law of Eq. 4.36 with the
  500 N·m/s rate limiter and the hydraulic PT1); with the EM enabled the EMS chooses
  the EM share each 10 ms (C1 + C4 cost, Eqs. 4.42, 4.51), and a rising motor torque
  follows it at the APP's drivability gradient (``[controller] em_torque_rate_Nm_per_s``,
  as in the drive-off simulator). It ends at clutch lock-up, which needs first gear at
  or above :data:`LOCK_MIN_FRACTION` × idle speed (below it the clutch keeps slipping,
  as when creeping; the stall protection releases the clutch at once instead of at the
  comfort rate); after :data:`LAUNCH_FORCE_LOCK_S` the target engine speed becomes the
  clutch speed, so the slip closes under control and first gear locks from
  :data:`FORCE_LOCK_FRACTION` × idle (impulsively 3 s later if it has not). Where the
  cycle asks for braking (a negative wheel-torque request, e.g. a downhill creep) the
  driver brakes against the creep torque. Without lock-up (and not before
  :data:`LAUNCH_MIN_S`) it ends with the clutch opening when the cycle brakes over the
  next coarse step or the car has come to a standstill with the cycle, at the end of the
  cycle, or after :data:`LAUNCH_MAX_S` (a fixed pedal that cannot move the car ends
  unlocked after :data:`LAUNCH_FORCE_LOCK_S` if the car stands); ``driveoffs.locked_up``
  tells which. The coarse phase opens first gear again below :data:`OPEN_FRACTION` × idle.
  Inside a cycle the pedal follows the backward model: the APP is the one whose desired
  ICE torque equals the ICE-equivalent of the wheel-torque request (a fixed APP can be
  given instead, as in the drive-off studies).
* Start-stop (``CycleOptions.start_stop``, ours): the engine is switched off when the car
  has stopped with the cycle and the cycle stands :data:`START_STOP_MIN_OFF_S` beyond the
  step, stays off while the cycle stands (unless the battery needs standstill charging) and
  is restarted one coarse step before the cycle moves, at the restart fuel of
  :func:`_restart_fuel_g` (trace ``phase`` 5).
* In the coarse phase the EMS may also drive purely electrically with both clutches open
  and the engine idling ("EM drive", above first-gear lock-up speed, 2 s dwell per mode).
* **Upshift phase** (forward, 1 ms) for upshifts under traction: preparation
  (synchroniser), torque transfer (off-going clutch unloads, on-coming clutch slips
  and ramps up), speed adjustment (engine torque reduced until the engine reaches the
  new gear's speed), as in 5.2.2; the on-coming clutch's heat ``∫ T Δω dt`` is recorded
  per shift (the backward request, the motor and battery operating point and the engine
  limits are refreshed every 10 ms, the slip dynamics every 1 ms). Downshifts and
  upshifts without traction are resolved as an impulsive
  synchronisation of the engine inertia (plastic "collision" through the on-coming
  clutch, heat = the kinetic-energy loss ``½ m_v m_e/(m_v+m_e) Δv²``).

Assumptions of ours (not in the thesis) are named where they are made: the EM rides on
the even shaft in the even gear next below the engaged odd gear (or above it if the EM
would overspeed, or in neutral, standing, if both would); during an upshift the EM keeps the torque of the last EMS decision,
except that for an upshift *into an even gear* the even shaft is re-synchronised from
the EM's gear to the target gear in the preparation phase (EM unloaded), after which
the EM drives through the (longer) target gear, and that while the driver brakes the
coarse phase's EMS splits the request (preparation and torque transfer, engine on the
off-going gear) or the EM recuperates within its limits (speed adjustment); rotor and
shaft inertias are neglected against the vehicle mass (< 1 %); the tyre is rigid; in
EM-drive mode the engine idles.
Safeguards of ours: the adaptive λ is floored at :data:`LAMBDA_MIN_FRACTION` × λ0 with
anti-windup of ΣΔSOC; every EMS keeps the SOC window; the shift map (built on the flat) is
entered at the grade-equivalent acceleration ``a + g sin δ``; the integral part of Eq. 4.39
is limited to the time-of-arrival bound (anti-windup when the car cannot keep up).

Energy bookkeeping
------------------
Every step books fuel and battery (chemical) energy in, and every loss (engine,
clutch C1/C2, transmission, motor/inverter, battery, friction brake, rolling, aero)
plus the grade work, from power terms evaluated at the step mid-point so that the
kinetic-energy change of the integrated states balances them: the relative residual
of ``E_in = ΔKE + ΣE_loss + E_grade`` is reported as ``energy_balance_residual_pct``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np
import pandas as pd

from driveoff_sim import clutch_life
from driveoff_sim.aecms import (
    INFEASIBLE_COST,
    equivalence_factor,
    penalty,
    select_split,
    shaft_from_wheel,
    wheel_from_shaft,
)
from driveoff_sim.backward import control_accel, wheel_torque_request
from driveoff_sim.battery import battery_current
from driveoff_sim.clutch_life import cof_njit
from driveoff_sim.cycles import Cycle
from driveoff_sim.engine import fuel_above_drag
from driveoff_sim.maps import (
    M_COF,
    M_DRAG,
    M_EM_LOSS,
    M_EMRATE,
    M_FUEL,
    M_FULL_LOAD,
    M_OCV,
    M_PLATEAU,
    M_RAMP,
    M_RBATT,
    M_TDES,
    build_maps,
    interp1,
    interp2,
    interp2_at,
    locate_x,
)
from driveoff_sim.motor import (
    current_limited_em_torque,
    em_dc_power,
    em_torque_limit,
    loss_covering_torque,
)
from driveoff_sim.params import (
    P_AREA,
    P_BATT_TEMP_K,
    P_CD,
    P_CL_RATE,
    P_D_CS,
    P_DW_LIM,
    P_E_BATT_J,
    P_ECMS_AP,
    P_ETA_BATT,
    P_ETA_DCT,
    P_I_1,
    P_I_CHG_MAX,
    P_I_DIS_MAX,
    P_I_EM,
    P_J_DIFF,
    P_J_E,
    P_J_WHEEL,
    P_KP_CL,
    P_KP_GOV,
    P_LHV,
    P_MASS,
    P_N_EM_CAND,
    P_P2,
    P_P4,
    P_P5,
    P_P_EM_MAX,
    P_Q_BATT_AS,
    P_R_DYN,
    P_RHO_AIR,
    P_ROLL_A,
    P_ROLL_C,
    P_SOC_MAX,
    P_SOC_MIN,
    P_SOC_TARGET,
    P_T_CL_MAX,
    P_T_OIL_C,
    P_TAU_HYD,
    P_TAU_ICE,
    P_W_EM_MAX,
    P_W_ICE_MAX,
    P_W_IDLE,
    Vehicle,
    default_vehicle,
    pack_params,
)
from driveoff_sim.shifting import (
    PREP_S,
    SPEED_ADJUST_S,
    TORQUE_TRANSFER_S,
    WATCHDOG_S,
    braking_gear,
    build_shift_map,
    map_gear,
    shift_command,
)
from psychodrive.errors import PsychodriveError, number_text

__all__ = [
    "CycleOptions",
    "CycleResult",
    "simulate",
    "SUMMARY_KEYS",
    "TRACE_COLUMNS",
    "expected_recuperation_J",
    "plot_cycle_figures",
]


def _purge_stale_kernel_cache() -> None:
    """Drop numba's on-disk cache of the cycle kernels when the packed layouts changed.

    numba folds the module-level index constants (``P_*`` of :mod:`driveoff_sim.params`,
    ``M_*`` of :mod:`driveoff_sim.maps`) into the compiled code but keys its cache on
    the defining file only; a changed parameter layout would otherwise silently reuse
    stale machine code; likewise a changed callee in another module (our sibling modules,
    the map look-ups). The fingerprint is kept next to the cache files.
    """
    import hashlib
    import inspect
    from pathlib import Path

    from driveoff_sim import maps as _maps
    from driveoff_sim import params as _params

    here = Path(__file__).resolve().parent
    # numba does not invalidate a caller's cache when a callee in another module changes:
    # fingerprint the callees' sources (our sibling modules and the map look-ups) as well
    # (motor, battery, engine and blocks were missing: a changed motor or battery function
    # would have left the cycle kernels running its old machine code)
    callee_src = "".join(
        (here / f"{m}.py").read_text(encoding="utf-8")
        for m in (
            "aecms",
            "backward",
            "shifting",
            "clutch_life",
            "motor",
            "battery",
            "engine",
            "blocks",
            "controller",
        )
    )
    for f in (_maps.interp1, _maps.interp2, _maps._locate, _maps.locate_x, _maps.interp2_at):
        callee_src += inspect.getsource(getattr(f, "py_func", f))
    sig = repr(
        (
            _params.PARAM_NAMES,
            sorted(
                (k, v) for k, v in vars(_maps).items() if k.startswith("M_") and isinstance(v, int)
            ),
            hashlib.sha256(callee_src.encode()).hexdigest(),
        )
    )
    digest = hashlib.sha256(sig.encode()).hexdigest()[:16]
    cache_dir = Path(__file__).resolve().parent / "__pycache__"
    stamp = cache_dir / "cycle_kernels.layout"
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for stem in ("aecms", "shifting", "backward", "cycle_sim", "clutch_life"):
            for f in cache_dir.glob(f"{stem}.*.nb[ic]"):
                f.unlink(missing_ok=True)
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # read-only install: numba falls back to compiling in memory
        pass


_purge_stale_kernel_cache()

G = 9.81
RPM = math.pi / 30.0

# ---------------------------------------------------------------- cycle parameter vector
(
    C_DT,
    C_DTF,
    C_KP_BW,
    C_KI_BW,
    C_TAU_LP,
    C_DMIN,
    C_ATOA,
    C_LAM0,
    C_KP_LAM,
    C_KI_LAM,
    C_ADAPT,
    C_W_MIN_DRIVE,
    C_W_MAX_SHIFT,
    C_W_BRAKE_MIN,
    C_WATCHDOG,
    C_PREP,
    C_TT,
    C_SA,
    C_EM,
    C_APP_FIX,
    C_DO_EM,
    C_HEALTH,
    C_START_STOP,
    C_LOG_EVERY,
    C_N_CAND,
    C_KE,
    C_EBATT,
    C_EMDRIVE,
    C_KECAP,
    C_EOFF_LAUNCH,
    C_OVERRUN_CHARGE,
    N_C,
) = range(32)

# state vector
(
    S_T,
    S_V,
    S_X,
    S_WE,
    S_TICE,
    S_TEM,
    S_SOC,
    S_GEAR,
    S_MODE,
    S_DVIR,
    S_AFILT,
    S_ISOC,
    S_TGEAR,
    S_LAM,
    S_TBRAKE,
    S_TWREQ,
    S_EMGEAR,
    S_SOCDEV,
    S_PENDING,
    S_TMODE,
    S_CHG,
    N_S,
) = range(22)

# accumulators
(
    A_FUEL_G,
    A_E_FUEL,
    A_E_CHEM,
    A_L_ICE,
    A_L_CL1,
    A_L_CL2,
    A_L_TR,
    A_L_EM,
    A_L_BATT,
    A_L_BRAKE,
    A_L_ROLL,
    A_L_AERO,
    A_E_GRADE,
    A_DVABS,
    A_W_ICE_POS,
    A_E_MOT_IN,
    A_W_MOT_OUT,
    A_W_GEN_IN,
    A_E_GEN_OUT,
    A_CHG_REGEN,
    A_CHG_ICE,
    A_E_DC,
    A_N_SHIFT,
    A_HEAT_SHIFT,
    A_N_DRIVEOFF,
    A_HEAT_DRIVEOFF,
    A_T_FINE,
    A_FUEL_ENGINE_ELEC_DO,
    A_E_FUEL_POS,
    A_N_RESTART,
    A_FUEL_RESTART,
    A_T_ENGINE_OFF,
    A_N_GEAR_DECOUPLED,
    N_A,
) = range(34)

#: Speeds of the expected-recuperation table appended to the cycle parameters (0..N_REC-1 m/s).
N_REC = 71

MODE_OPEN = 0.0
MODE_LOCKED = 1.0
MODE_EMDRIVE = 2.0
#: Minimum time between changes of coupled / EM-drive mode [s].
MODE_DWELL_S = 2.0

# trace columns
TRACE_COLUMNS = (
    "time_s",
    "dt_s",
    "v_des_mps",
    "v_mps",
    "gear",
    "phase",
    "engine_speed_rpm",
    "engine_torque_Nm",
    "em_speed_rpm",
    "em_torque_Nm",
    "brake_torque_Nm",
    "soc_pct",
    "fuel_rate_gps",
    "equivalence_factor",
    "wheel_torque_request_Nm",
    "clutch_torque_Nm",
    "clutch1_heat_J",
    "clutch2_heat_J",
    "clutch1_engaged",
    "clutch2_engaged",
    "fuel_cum_g",
)
N_TR = len(TRACE_COLUMNS)
#: trace columns added after the run (not logged by the kernel)
TEMPERATURE_COLUMNS = ("clutch1_temperature_C", "clutch2_temperature_C")
PH_COARSE, PH_LAUNCH, PH_SHIFT, PH_DECOUPLED, PH_CHARGE, PH_ENGINE_OFF = (
    0.0,
    1.0,
    2.0,
    3.0,
    4.0,
    5.0,
)

#: Floor of the adaptive equivalence factor as a fraction of λ0 [-] (our addition).
LAMBDA_MIN_FRACTION = 0.1
#: Ceiling of the adaptive equivalence factor as a multiple of λ0 [-] (our addition; WLTC 3b
#: peaks at 2.0 λ0). The SOC error stops integrating upwards there: a long stop below the
#: target wound the integral up, and the next drive recharged the battery by 30 pp.
LAMBDA_MAX_FRACTION = 3.0

# event codes of the coarse phase
EV_END, EV_LAUNCH, EV_UPSHIFT = 0, 1, 2

# shift log columns: time, from, to, clutch, heat, kind (0 impulsive, 1 phased upshift)
SHIFT_COLUMNS = ("time_s", "from_gear", "to_gear", "clutch", "heat_J", "phased")
N_SH = len(SHIFT_COLUMNS)
# drive-off log columns
DO_COLUMNS = (
    "time_s",
    "app_pct",
    "em_support",
    "duration_s",
    "velocity_after_mps",
    "heat_J",
    "fuel_g",
    "electric_energy_J",
    "kinetic_energy_J",
    "engine_fuel_electric_part_g",
    "pure_electric",
    "loss_ice_J",
    "loss_clutch_J",
    "loss_transmission_J",
    "loss_em_J",
    "loss_battery_J",
    "loss_roll_aero_J",
    "locked_up",
    "velocity_start_mps",
    "from_standstill",
    "engine_kinetic_energy_J",
    "grade_energy_J",
    "loss_brake_J",
    "energy_residual_J",
)
#: Standstill charging (ours): with the car standing, the clutch open and the SOC below
#: the lower SOC limit, the engine charges the battery through clutch C2 with no even gear
#: engaged (the P2.5 motor sits on that input shaft) until the SOC is this far above the
#: limit or the car drives off [-] (the motor's no-load loss drained the battery of a long
#: idling stop below 0 %).
STANDSTILL_CHARGE_BAND = 0.02

#: Car speed below which a drive-off counts as starting from standstill [m/s]
#: (``driveoffs.from_standstill``; the rest are re-accelerations and creeps while rolling).
STANDSTILL_MPS = 0.01
N_DO = len(DO_COLUMNS)
#: The energy losses of the ledger (``energy`` keys) and their accumulators: one list for
#: the whole cycle's balance and each drive-off row's.
LOSS_NAMES = (
    "engine_J",
    "clutch_C1_J",
    "clutch_C2_J",
    "transmission_J",
    "motor_inverter_J",
    "battery_J",
    "friction_brake_J",
    "rolling_J",
    "aero_J",
)
#: ... the accumulators A_L_ICE ... A_L_AERO, which stand in LOSS_NAMES' order
LOSS_ACCUMULATORS = tuple(range(A_L_ICE, A_L_AERO + 1))

#: Longest drive-off (clutch slipping in first gear) of a cycle before it is cut [s];
#: creeping below first-gear idle speed keeps the clutch slipping until then (ours).
LAUNCH_MAX_S = 300.0
#: Drive-off time after which the target engine speed becomes the clutch speed, so that
#: the slip closes under control and first gear locks from :data:`FORCE_LOCK_FRACTION` x
#: idle (an electric crawl with the engine held at its plateau speed, a crawl at a fixed
#: APP, a crawl inside the hysteresis band) [s].
LAUNCH_FORCE_LOCK_S = 20.0
#: Shortest drive-off before it may end unlocked on a stop or a braking request [s]
#: (the coarse phase starts one over its own step, ``dt_coarse``).
LAUNCH_MIN_S = 0.5
#: First gear is locked from ``LOCK_MIN_FRACTION`` x idle speed and opened again by the
#: coarse phase below ``OPEN_FRACTION`` x idle (hysteresis; ours).
LOCK_MIN_FRACTION = 1.02
OPEN_FRACTION = 0.95
#: An upshift's speed adjustment ends when the engine is within this of the on-coming
#: shaft [rad/s] (it lands on it exactly; the residual is round-off).
SYNC_TOL_RADPS = 1e-6
#: After :data:`LAUNCH_FORCE_LOCK_S` the drive-off targets the clutch speed and locks from
#: this fraction of idle (inside the hysteresis band, so the coarse phase keeps it locked);
#: if the slip has not closed 3 s after that controlled closing began, first gear is
#: locked impulsively.
FORCE_LOCK_FRACTION = 0.97
#: With the clutch open and the cycle decelerating under traction, a drive-off (creeping
#: clutch) starts once the car is this far behind the cycle [m/s] (ours).
LAG_RELAUNCH_MPS = 0.1
#: Start-stop (ours): the engine is switched off at a stop only if the cycle stands at
#: least this long after the coarse step it is switched off in [s] (a restart costs the
#: idle fuel of ~0.7 s on the shipped map; 10 stops of 1 s cost 0.22 g more than idling).
START_STOP_MIN_OFF_S = 2.0


# ---------------------------------------------------------------- small physics helpers
@nb.njit(cache=True)
def _ratio(p: np.ndarray, gear: int) -> float:
    return p[P_I_1 + gear - 1]


@nb.njit(cache=True)
def _m_vehicle(p: np.ndarray) -> float:
    """Vehicle mass plus wheel and differential inertia reduced to the wheel [kg]."""
    r = p[P_R_DYN]
    return p[P_MASS] + (4.0 * p[P_J_WHEEL] + p[P_J_DIFF]) / (r * r)


@nb.njit(cache=True)
def _resist(v: float, grade: float, p: np.ndarray, moving: bool) -> tuple[float, float, float]:
    """Rolling (Eq. 4.16), aero (4.23) and grade (4.24) forces [N]."""
    m = p[P_MASS]
    if grade == 0.0:  # the common flat case without trigonometry
        cg, sg = 1.0, 0.0
    else:
        cg, sg = math.cos(grade), math.sin(grade)
    f_roll = (p[P_ROLL_A] + p[P_ROLL_C] * v) * m * G * cg if moving else 0.0
    f_aero = 0.5 * p[P_RHO_AIR] * p[P_AREA] * p[P_CD] * v * v
    f_grade = m * G * sg
    return f_roll, f_aero, f_grade


@nb.njit(cache=True)
def _cycle_moves_at(ct: np.ndarray, cv: np.ndarray, t: float) -> float:
    """First instant from ``t`` at which the cycle speed turns positive [s] (``t`` if it is
    positive at ``t``; infinity if the cycle stands to its end). Linear interpolation: the
    speed leaves zero at the last zero sample before a positive one."""
    n = ct.shape[0]
    k = np.searchsorted(ct, t, side="right") - 1
    if k < 0:
        k = 0
    if k >= n - 1:
        return math.inf if cv[n - 1] <= 0.0 else t
    if cv[k] > 0.0 or cv[k + 1] > 0.0:
        return t  # moving in this segment
    j = k + 1
    while j < n and cv[j] <= 0.0:
        j += 1
    if j >= n:
        return math.inf
    return ct[j - 1]


@nb.njit(cache=True)
def _cycle_at(ct: np.ndarray, cv: np.ndarray, cg: np.ndarray, t: float) -> tuple[float, float]:
    """Desired speed [m/s] and grade angle [rad] at t (linear interpolation)."""
    n = ct.size
    if t <= ct[0]:
        return cv[0], math.atan(cg[0] / 100.0)
    if t >= ct[n - 1]:
        return cv[n - 1], math.atan(cg[n - 1] / 100.0)
    k = np.searchsorted(ct, t, side="right") - 1
    f = (t - ct[k]) / (ct[k + 1] - ct[k])
    return cv[k] + f * (cv[k + 1] - cv[k]), math.atan((cg[k] + f * (cg[k + 1] - cg[k])) / 100.0)


@nb.njit(cache=True)
def _em_gear(gear: int, v: float, p: np.ndarray) -> int:
    """Even gear the EM drives through (assumption, see module docstring).

    With an odd gear driving, the even shaft is pre-selected into the neighbouring even
    gear below (or above) that keeps the motor below 95 % of its maximum speed, or into
    neutral, 0, where none does: the motor then stands (at 200 km/h in 7th it ran through
    6th at 13 489 rpm against its 12 000 rpm limit, unable to give torque, its no-load loss
    draining the battery to -110.8 % SOC; review). With an even gear driving, the motor
    turns with it.
    """
    if gear % 2 == 0:
        return gear
    lo = gear - 1 if gear > 1 else 2
    if _em_fits(lo, v, p):
        return lo
    hi = gear + 1 if gear < 7 else 6
    if _em_fits(hi, v, p):
        return hi
    return 0


@nb.njit(cache=True)
def _em_fits(g: int, v: float, p: np.ndarray) -> bool:
    """The motor turns below 95 % of its maximum speed through even gear ``g`` at ``v``."""
    return v / p[P_R_DYN] * _ratio(p, g) * p[P_I_EM] <= 0.95 * p[P_W_EM_MAX]


@nb.njit(cache=True)
def _em_ratio(emg: int, p: np.ndarray) -> float:
    """Motor-to-wheel ratio through even gear ``emg`` [-]; 0 in neutral (``emg`` 0)."""
    if emg <= 0:
        return 0.0
    return _ratio(p, emg) * p[P_I_EM]


@nb.njit(cache=True)
def _map_accel(a_des: float, grade: float) -> float:
    """Acceleration at which to enter the shift map (built on the flat): the one that asks
    the same wheel torque, i.e. plus the grade's g sin(delta) [m/s^2]."""
    return a_des + G * math.sin(grade)


@nb.njit(cache=True)
def _within_speed_limits(gear: int, v: float, p: np.ndarray) -> int:
    """``gear`` moved down or up until the engine neither lugs below idle nor over-revs."""
    r = p[P_R_DYN]
    while gear > 1 and v * _ratio(p, gear) / r < p[P_W_IDLE] * 1.02:
        gear -= 1
    while gear < 7 and v * _ratio(p, gear) / r > p[P_W_ICE_MAX] * 0.95:
        gear += 1
    return gear


@nb.njit(cache=True)
def _em_gear_open(v: float, p: np.ndarray) -> int:
    """Even gear of the EM with both clutches open: 2nd, or the lowest even gear that keeps
    the motor below 95 % of its maximum speed (rolling fast without traction), or neutral
    (0) where none does."""
    for g in (2, 4, 6):
        if _em_fits(g, v, p):
            return g
    return 0  # neutral: the motor stands (:func:`_em_gear`)


@nb.njit(cache=True)
def _battery_step(
    p_dc: float,
    dt: float,
    S: np.ndarray,
    A: np.ndarray,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    regen: float,
) -> None:
    """Book a DC load on the battery (Eqs. 4.4–4.6): current, SOC, chemical energy and loss.

    ``regen`` is the share of a charge booked as recuperation (the rest as ICE charging),
    :func:`_regen_share`.
    """
    if p_dc == 0.0:
        return
    soc = S[S_SOC]
    ocv = interp1(maps, moff[M_OCV], soc)
    r_b = interp2(maps, moff[M_RBATT], soc, p[P_BATT_TEMP_K])
    i_b = battery_current(p_dc, ocv, r_b, p[P_ETA_BATT])
    e_chem = ocv * i_b * dt
    A[A_E_CHEM] += e_chem
    A[A_L_BATT] += e_chem - p_dc * dt
    A[A_E_DC] += p_dc * dt
    if p_dc < 0.0:
        A[A_CHG_REGEN] += -p_dc * dt * regen
        A[A_CHG_ICE] += -p_dc * dt * (1.0 - regen)
    S[S_SOC] = soc - i_b * dt / p[P_Q_BATT_AS]
    dev = abs(S[S_SOC] - p[P_SOC_TARGET])
    if dev > S[S_SOCDEV]:
        S[S_SOCDEV] = dev


@nb.njit(cache=True)
def _em_step(
    t_em: float,
    w_em: float,
    dt: float,
    A: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    em_on: bool,
) -> float:
    """Motor losses and efficiency bookkeeping; returns the DC power [W]."""
    if not em_on:
        return 0.0
    p_dc = em_dc_power(maps, moff, w_em, t_em)
    p_m = t_em * w_em
    A[A_L_EM] += (p_dc - p_m) * dt
    if p_m > 0.0:
        A[A_E_MOT_IN] += p_dc * dt
        A[A_W_MOT_OUT] += p_m * dt
    elif p_m < 0.0:
        A[A_W_GEN_IN] += -p_m * dt
        A[A_E_GEN_OUT] += max(-p_dc, 0.0) * dt
    return p_dc


@nb.njit(cache=True)
def _soc_window_torque(
    t_em: float, soc: float, p: np.ndarray, maps: np.ndarray, moff: np.ndarray, w_em: float
) -> float:
    """The motor torque held into an upshift [N m] within the SOC window (C3).

    At or below the window's minimum it is at most the torque that generates the motor's
    own no-load loss at ``w_em`` [rad/s] (:func:`driveoff_sim.motor.loss_covering_torque`;
    zero torque drains that loss), at or above its maximum it does not charge (0).
    """
    if soc <= p[P_SOC_MIN]:
        return min(t_em, loss_covering_torque(maps, moff, w_em, em_torque_limit(maps, moff, w_em)))
    if soc >= p[P_SOC_MAX] and t_em < 0.0:
        return 0.0
    return t_em


@nb.njit(cache=True)
def _regen_share(braking: bool, p_brake_W: float, p_engine_W: float) -> float:
    """Share of a battery charge booked as recuperation [-].

    Under traction (``braking`` false) a charge is the engine's (load-point upshifting): 0.
    With a negative wheel request it is recuperation, 1, while the engine gives no positive
    power; where it does (``--overrun-charging``) the charge is split in proportion to the
    braking power at the wheels ``p_brake_W`` and the engine's positive power [W] (it was
    all booked as recuperation: 26 kJ of WLTC 3b, review).
    """
    if not braking:
        return 0.0
    if p_engine_W <= 0.0:
        return 1.0
    pb = max(p_brake_W, 0.0)
    return pb / (pb + p_engine_W)


@nb.njit(cache=True)
def _em_batt_book(
    t_em, w_em_mid, w_em_blk, p_dc_blk, i_b_blk, ocv_blk, h, S, A, p, em_on, regen
) -> None:
    """Motor and battery bookkeeping of a fine step from a 10 ms block's operating point.

    The motor loss and the battery current (``p_dc_blk``, ``i_b_blk`` at the block's speed
    ``w_em_blk``) are held over the block; the mechanical power is the step's own, so the
    DC power is ``T ω_step + P_loss,blk`` and the current scales with it.
    """
    if not em_on:
        return
    p_m = t_em * w_em_mid
    loss = p_dc_blk - t_em * w_em_blk
    A[A_L_EM] += loss * h
    if p_m > 0.0:
        A[A_E_MOT_IN] += (p_m + loss) * h
        A[A_W_MOT_OUT] += p_m * h
    elif p_m < 0.0:
        A[A_W_GEN_IN] += -p_m * h
        A[A_E_GEN_OUT] += max(-(p_m + loss), 0.0) * h
    p_dc = p_m + loss
    i_step = i_b_blk * (p_dc / p_dc_blk) if abs(p_dc_blk) > 1e-9 else 0.0
    e_chem = ocv_blk * i_step * h
    A[A_E_CHEM] += e_chem
    A[A_L_BATT] += e_chem - p_dc * h
    A[A_E_DC] += p_dc * h
    if p_dc < 0.0:
        A[A_CHG_REGEN] += -p_dc * h * regen
        A[A_CHG_ICE] += -p_dc * h * (1.0 - regen)
    S[S_SOC] -= i_step * h / p[P_Q_BATT_AS]


@nb.njit(cache=True)
def _log(TR: np.ndarray, ntr: int, row: np.ndarray, A: np.ndarray) -> int:
    """Append a trace row; its ``dt_s`` is the time since the previous row (the fine
    phases log every n-th step, so their last steps belong to the next row), with the
    clutches' cumulative friction heat and the cumulative fuel."""
    row[16] = A[A_L_CL1]
    row[17] = A[A_L_CL2]
    row[20] = A[A_FUEL_G]
    if ntr == 0 and row[1] > 0.0:
        row[12] = row[20] / row[1]  # the accumulators start at zero
    if ntr > 0 and ntr <= TR.shape[0]:
        # the fuel rate of a row is its mean over the row's interval (the fuel booked since
        # the previous row, lumps such as restarts and re-coupling spin-ups included), so the
        # trace integrates to fuel_g exactly (an instantaneous sample at the end of a 0.2 s
        # synchroniser preparation missed 0.14 g when the engine torque fell within it)
        dt_row = row[0] - TR[ntr - 1, 0]
        if dt_row > 0.0:
            row[12] = (row[20] - TR[ntr - 1, 20]) / dt_row
        # friction heat flows only through a pressed clutch: a clutch that took up heat since
        # the previous row was engaged in it (an impulsive synchronisation the same coarse
        # step undoes by decoupling leaves the mode "open")
        if row[16] > TR[ntr - 1, 16] + 1e-9:
            row[18] = 1.0
        if row[17] > TR[ntr - 1, 17] + 1e-9:
            row[19] = 1.0
    if ntr < TR.shape[0]:
        for j in range(N_TR):
            TR[ntr, j] = row[j]
        if ntr > 0:
            TR[ntr, 1] = row[0] - TR[ntr - 1, 0]
        return ntr + 1
    return ntr


@nb.njit(cache=True, inline="always")
def _fill_row(
    row, t, dt, v_des, v, gear, phase, w_e, t_ice, w_em, t_em, brake, soc, fuel, lam, t_wh, t_cl,
    c1, c2,
) -> None:  # fmt: skip
    """Fill the logged columns of a trace row (:data:`TRACE_COLUMNS`; the cumulative
    columns are :func:`_log`'s); speeds in rad/s, the SOC as a fraction."""
    row[0] = t
    row[1] = dt
    row[2] = v_des
    row[3] = v
    row[4] = gear
    row[5] = phase
    row[6] = w_e / RPM
    row[7] = t_ice
    row[8] = w_em / RPM
    row[9] = t_em
    row[10] = brake
    row[11] = 100.0 * soc
    row[12] = fuel
    row[13] = lam
    row[14] = t_wh
    row[15] = t_cl
    row[18] = c1
    row[19] = c2


@nb.njit(cache=True)
def _amend_last_row(TR: np.ndarray, ntr: int, S: np.ndarray, A: np.ndarray) -> None:
    """Book an instantaneous event at the end of a phase (the closing lock of an upshift or
    a drive-off, the engine restart before a drive-off's lock) into the phase's last row:
    the row is logged again (:func:`_log`: cumulative heat and fuel, mean fuel rate, a
    clutch that took up heat as engaged) with the car and engine speed after the event."""
    if ntr <= 0 or TR[ntr - 1, 0] != S[S_T]:
        return  # the phase's last row was not written (full buffer): nothing to amend
    row = TR[ntr - 1].copy()
    row[3] = S[S_V]
    row[6] = S[S_WE] / RPM
    _log(TR, ntr - 1, row, A)


@nb.njit(cache=True)
def _soc_ref(S: np.ndarray, cp: np.ndarray, p: np.ndarray) -> float:
    """SOC reference of the A-ECMS [-]: the target minus the energy the next stop is expected
    to recuperate from the present speed (table ``E_rec(v)`` at 1 m/s steps appended to ``cp``,
    see :func:`expected_recuperation_J`), as a share of the battery energy."""
    if cp[C_ADAPT] < 0.5 or cp[C_KE] <= 0.0:
        return p[P_SOC_TARGET]
    v = min(max(S[S_V], 0.0), N_REC - 1.001)
    k = int(v)
    f = v - k
    e = (1.0 - f) * cp[N_C + k] + f * cp[N_C + k + 1]
    return p[P_SOC_TARGET] - min(cp[C_KE] * e / cp[C_EBATT], cp[C_KECAP])


@nb.njit(cache=True)
def _lambda(S: np.ndarray, cp: np.ndarray, p: np.ndarray) -> float:
    """Equivalence factor of the step: constant (ECMS) or the PI law of Eq. 4.44, floored at
    :data:`LAMBDA_MIN_FRACTION` × λ0 (a non-positive λ makes discharging free or profitable,
    so the motor would drive against the friction brake)."""
    if cp[C_ADAPT] > 0.5:
        lam = equivalence_factor(
            cp[C_LAM0], cp[C_KP_LAM], cp[C_KI_LAM], _soc_ref(S, cp, p) - S[S_SOC], S[S_ISOC]
        )
        return min(max(lam, LAMBDA_MIN_FRACTION * cp[C_LAM0]), LAMBDA_MAX_FRACTION * cp[C_LAM0])
    return cp[C_LAM0]


@nb.njit(cache=True)
def _integrate_soc_error(S: np.ndarray, cp: np.ndarray, p: np.ndarray, soc_ref: float, h: float):
    """Σ ΔSOC·Δt of Eq. 4.45, with anti-windup: it does not integrate further down while λ
    sits on its floor, nor further up while it sits on its ceiling."""
    e = soc_ref - S[S_SOC]
    if cp[C_ADAPT] > 0.5 and e != 0.0:
        raw = equivalence_factor(cp[C_LAM0], cp[C_KP_LAM], cp[C_KI_LAM], e, S[S_ISOC])
        if e < 0.0 and raw <= LAMBDA_MIN_FRACTION * cp[C_LAM0]:
            return
        if e > 0.0 and raw >= LAMBDA_MAX_FRACTION * cp[C_LAM0]:
            return
    S[S_ISOC] += e * h


@nb.njit(cache=True)
def _backward(
    S: np.ndarray, cp: np.ndarray, p: np.ndarray, ct, cv, cg, dt: float, mass_eq: float
) -> tuple[float, float, float]:
    """Backward model for a step of dt: returns (wheel torque request, v_des(t), grade)."""
    t = S[S_T]
    v_des, grade = _cycle_at(ct, cv, cg, t)
    v_des_next, _ = _cycle_at(ct, cv, cg, t + dt)
    a_des = (v_des_next - v_des) / dt
    dv = v_des - S[S_V]
    S[S_DVIR] += dv * dt
    # anti-windup: the integral part k_I ∫Δv of Eq. 4.39 is limited to the time-of-arrival
    # bound (a car that cannot keep up, e.g. on a steep hill, would otherwise wind it up)
    d_max = cp[C_ATOA] / max(cp[C_KI_BW], 1e-9)
    if S[S_DVIR] > d_max:
        S[S_DVIR] = d_max
    elif S[S_DVIR] < -d_max:
        S[S_DVIR] = -d_max
    a_ctrl, filt = control_accel(
        a_des,
        dv,
        S[S_DVIR],
        S[S_AFILT],
        dt,
        cp[C_KP_BW],
        cp[C_KI_BW],
        cp[C_TAU_LP],
        cp[C_DMIN],
        cp[C_ATOA],
    )
    S[S_AFILT] = filt
    v_mid = 0.5 * (v_des + v_des_next)
    mu_roll = p[P_ROLL_A] + p[P_ROLL_C] * v_mid
    t_req = wheel_torque_request(
        a_ctrl,
        v_mid,
        grade,
        mass_eq,
        p[P_MASS],
        p[P_R_DYN],
        mu_roll,
        p[P_RHO_AIR],
        p[P_AREA],
        p[P_CD],
    )
    if v_des <= 0.0 and v_des_next <= 0.0 and S[S_V] < 0.05:
        # at standstill (cycle and car) the brake holds the car: no traction request
        t_req = min(t_req, 0.0)
    return t_req, v_des, grade


@nb.njit(cache=True)
def _integrate_vehicle(
    S: np.ndarray,
    A: np.ndarray,
    p: np.ndarray,
    dt: float,
    m_eq: float,
    t_wh_drive: float,
    brake: float,
    grade: float,
) -> tuple[float, float, float]:
    """Advance the vehicle speed with a wheel drive torque and a brake torque (≤ 0).

    Returns (v_mid, v_new, brake_used); books brake, rolling, aero and grade work.
    """
    v = S[S_V]
    r = p[P_R_DYN]
    moving = v > 1e-6 or t_wh_drive / r > 0.0
    f_roll, f_aero, f_grade = _resist(v, grade, p, moving)
    f_drive = t_wh_drive / r
    f_brake = brake / r
    acc = (f_drive + f_brake - f_roll - f_aero - f_grade) / m_eq
    v_new = v + acc * dt
    if v_new < 0.0:
        # the brake (and rolling resistance) stop the car within the step: brake takes the rest
        v_new = 0.0
        f_brake = m_eq * (v_new - v) / dt - f_drive + f_roll + f_aero + f_grade
        if f_brake > 0.0:
            # the resistances alone stop the car before the end of the step (roll back is
            # not modelled: it is then held): their work is booked up to the stop only, and
            # the returned mid-step speed makes the callers' drive work cover that distance
            f_res = f_roll + f_aero + f_grade - f_drive
            t_stop = m_eq * v / f_res if f_res > 0.0 else dt
            v_mid = 0.5 * v * t_stop / dt
            A[A_L_ROLL] += f_roll * v_mid * dt
            A[A_L_AERO] += f_aero * v_mid * dt
            A[A_E_GRADE] += f_grade * v_mid * dt
            S[S_V] = 0.0
            S[S_X] += v_mid * dt
            return v_mid, 0.0, 0.0
    if v <= 1e-6 and f_drive <= f_roll + f_grade and v_new <= 1e-6:
        # at standstill: static friction and brake hold the vehicle
        v_new = 0.0
        f_roll = 0.0
        f_brake = 0.0
        f_aero = 0.0
        f_grade = 0.0
    v_mid = 0.5 * (v + v_new)
    A[A_L_BRAKE] += -f_brake * v_mid * dt
    A[A_L_ROLL] += f_roll * v_mid * dt
    A[A_L_AERO] += f_aero * v_mid * dt
    A[A_E_GRADE] += f_grade * v_mid * dt
    S[S_V] = v_new
    S[S_X] += v_mid * dt
    return v_mid, v_new, f_brake * r


@nb.njit(cache=True)
def _engine_to_idle(S: np.ndarray, A: np.ndarray, p: np.ndarray) -> None:
    """The engine is decoupled and returns to idle speed; the difference of its kinetic
    energy is booked as an engine loss (negative when it spins up from below idle)."""
    A[A_L_ICE] += 0.5 * p[P_J_E] * (S[S_WE] ** 2 - p[P_W_IDLE] ** 2)
    S[S_WE] = p[P_W_IDLE]


@nb.njit(cache=True)
def _engine_stop(S: np.ndarray, A: np.ndarray, p: np.ndarray) -> None:
    """Start-stop: the engine is switched off; its kinetic energy is lost in the engine."""
    A[A_L_ICE] += 0.5 * p[P_J_E] * S[S_WE] ** 2
    S[S_WE] = 0.0


@nb.njit(cache=True)
def _engine_restart(S: np.ndarray, A: np.ndarray, p: np.ndarray, f_restart: float) -> float:
    """Start-stop: the engine is restarted and spun up to idle on ``f_restart`` grams of
    fuel (the restart energy of :func:`driveoff_sim.fuel.restart_energy_J` at the restart
    efficiency); the part not stored as the crankshaft's kinetic energy is an engine loss.
    Returns the fuel [g]."""
    e = f_restart * p[P_LHV]
    A[A_FUEL_G] += f_restart
    A[A_E_FUEL] += e
    A[A_L_ICE] += e - 0.5 * p[P_J_E] * p[P_W_IDLE] ** 2
    A[A_FUEL_RESTART] += f_restart
    A[A_N_RESTART] += 1.0
    S[S_WE] = p[P_W_IDLE]
    return f_restart


# ---------------------------------------------------------------- impulsive synchronisation
@nb.njit(cache=True)
def _impulsive_sync(
    S: np.ndarray, A: np.ndarray, p: np.ndarray, new_gear: int, SH: np.ndarray, nsh: int
) -> int:
    """Engine locked into ``new_gear`` by the on-coming clutch: momentum exchange, heat booked."""
    r = p[P_R_DYN]
    i_new = _ratio(p, new_gear)
    m_v = _m_vehicle(p)
    m_e = p[P_J_E] * i_new * i_new / (r * r)
    v = S[S_V]
    v_e = S[S_WE] * r / i_new
    v_new = (m_v * v + m_e * v_e) / (m_v + m_e)
    ke_before = 0.5 * m_v * v * v + 0.5 * p[P_J_E] * S[S_WE] * S[S_WE]
    ke_after = 0.5 * (m_v + m_e) * v_new * v_new
    heat = max(ke_before - ke_after, 0.0)
    if new_gear % 2 == 1:
        A[A_L_CL1] += heat
    else:
        A[A_L_CL2] += heat
    A[A_HEAT_SHIFT] += heat
    A[A_N_SHIFT] += 1.0
    if nsh < SH.shape[0]:
        SH[nsh, 0] = S[S_T]
        SH[nsh, 1] = S[S_GEAR]
        SH[nsh, 2] = new_gear
        SH[nsh, 3] = 1.0 if new_gear % 2 == 1 else 2.0
        SH[nsh, 4] = heat
        SH[nsh, 5] = 0.0
        nsh += 1
    S[S_V] = v_new
    S[S_WE] = v_new * i_new / r
    S[S_GEAR] = new_gear
    S[S_TGEAR] = 0.0
    S[S_MODE] = MODE_LOCKED
    return nsh


# ---------------------------------------------------------------- coarse phase
@nb.njit(cache=True)
def _standstill_charge_torque(
    soc: float, p: np.ndarray, maps: np.ndarray, moff: np.ndarray
) -> float:
    """Motor torque of standstill charging [N m] (negative: generating).

    The motor turns at the engine's idle speed times its ratio; it generates at its
    maximum torque there, reduced (halving) until the battery's charge current limit
    and the engine's full-load torque at idle are kept.
    """
    w_em = p[P_W_IDLE] * p[P_I_EM]
    t_em = em_torque_limit(maps, moff, w_em)
    t_ice_max = 0.9 * interp1(maps, moff[M_FULL_LOAD], p[P_W_IDLE])
    ocv = interp1(maps, moff[M_OCV], soc)
    r_b = interp2(maps, moff[M_RBATT], soc, p[P_BATT_TEMP_K])
    for _ in range(20):
        p_dc = em_dc_power(maps, moff, w_em, -t_em)
        i_b = battery_current(p_dc, ocv, r_b, p[P_ETA_BATT])
        if i_b >= -p[P_I_CHG_MAX] and t_em * p[P_I_EM] / p[P_ETA_DCT] <= t_ice_max:
            break
        t_em *= 0.5
    return -t_em


@nb.njit(cache=True)
def _coarse(S, A, TR, ntr, SH, nsh, ct, cv, cg, t_end, cp, p, maps, moff, gmap, vg, ag):
    """Backward-driven coarse phase until the cycle ends, a drive-off or an upshift under traction.

    Modes: ``MODE_LOCKED`` (ICE coupled in the gear), ``MODE_EMDRIVE`` (both clutches open,
    engine idling, the EM drives through its even gear; the gear of the shift logic is
    kept as a virtual gear), ``MODE_OPEN`` (below first-gear lock-up speed or standstill).
    The EMS compares the cheapest coupled and decoupled splits each step; a change of
    mode needs the other one to be cheaper by a margin and :data:`MODE_DWELL_S` in the
    current mode. Re-coupling spins the engine up to the gear speed on its own fuel
    (kinetic energy at an assumed 30 % efficiency), speed-matched (no clutch heat).
    """
    dt = cp[C_DT]
    r = p[P_R_DYN]
    m_v = _m_vehicle(p)
    em_avail = cp[C_EM] > 0.5
    em_on = em_avail
    overrun_charge = cp[C_OVERRUN_CHARGE] > 0.5  # --overrun-charging
    w_idle = p[P_W_IDLE]
    row = np.zeros(N_TR)
    n_cand = int(cp[C_N_CAND])
    fuel_idle = interp2(maps, moff[M_FUEL], w_idle, 0.0)
    f_restart = cp[C_START_STOP]  # start-stop: restart fuel [g]; 0 = the engine idles at stops
    while S[S_T] < t_end - 1e-9:
        h = min(dt, t_end - S[S_T])
        gear = int(S[S_GEAR])
        mode = S[S_MODE]
        i_g = _ratio(p, gear)
        m_eq = m_v + (p[P_J_E] * i_g * i_g / (r * r) if mode == MODE_LOCKED else 0.0)
        dvir0 = S[S_DVIR]
        afilt0 = S[S_AFILT]
        t_req, v_des, grade = _backward(S, cp, p, ct, cv, cg, h, m_eq)
        v = S[S_V]
        v_des_next, _ = _cycle_at(ct, cv, cg, S[S_T] + h)
        # ---- events
        if mode == MODE_OPEN:
            # a drive-off starts when the cycle asks for traction and is not decelerating,
            # or (ours) when it asks for traction while decelerating and the car has fallen
            # behind (a gentle stop uphill: with the clutch open the grade stopped the car
            # up to 1.5 m/s short of the cycle)
            behind = v < v_des - LAG_RELAUNCH_MPS
            if t_req > 0.0 and v_des_next > 0.0 and (v_des_next >= v_des or behind):
                if S[S_WE] <= 0.0 and cp[C_EOFF_LAUNCH] <= 0.5:
                    # start-stop: normally restarted one step ahead (below); a drive-off the
                    # look-ahead did not see restarts here (with the electric launch the
                    # drive-off restarts the engine when it needs it)
                    _engine_restart(S, A, p, f_restart)
                if v * _ratio(p, 1) / r < LOCK_MIN_FRACTION * w_idle:
                    S[S_DVIR] = dvir0
                    S[S_AFILT] = afilt0
                    return EV_LAUNCH, ntr, nsh
                # rolling faster than first gear at idle (e.g. after rolling down a hill
                # without traction): no drive-off from first gear, the engine is coupled
                # into the shift-map gear (impulsive synchronisation from idle)
                a_est = (v_des_next - v_des) / h
                g_new = _within_speed_limits(
                    map_gear(gmap, vg, ag, v, _map_accel(a_est, grade)), v, p
                )
                if S[S_WE] <= 0.0:
                    # an engine that start-stop left off (a coast after an electric launch,
                    # a roll downhill) is restarted before it is coupled (review finding)
                    _engine_restart(S, A, p, f_restart)
                S[S_MODE] = MODE_LOCKED
                mode = MODE_LOCKED
                S[S_GEAR] = 0.0  # logged as an engagement from neutral
                nsh = _impulsive_sync(S, A, p, g_new, SH, nsh)
                S[S_TGEAR] = 0.0
                gear = g_new
                i_g = _ratio(p, gear)
                m_eq = m_v + p[P_J_E] * i_g * i_g / (r * r)
        else:
            w_e1 = v * _ratio(p, 1) / r
            # braking, the step's end decides too: a 0.5 s step from 1000 rpm in first gear
            # ended at 560-750 rpm, coupled with the fuel cut (cycle review: 5 such steps in
            # the conventional WLTC 3b); the clutch opens at the step whose end speed, the
            # cycle's, is too slow for first gear
            # under traction too: a car slowing uphill ended a 0.5 s step at 512 rpm in
            # first gear, coupled (engine 0.64 x idle; review)
            w_e1 = min(w_e1, max(v_des_next, 0.0) * _ratio(p, 1) / r)
            # the engine below idle in a locked higher gear (a firm stop outran the one-gear
            # downshifts: 0-300 rpm locked in 2nd-4th, review finding): under traction the
            # downshift skips gears, braking the clutch opens. Checked at the step's start
            # (and, braking, at its end in first gear).
            lugging = mode == MODE_LOCKED and gear > 1 and v * i_g / r < OPEN_FRACTION * w_idle
            if (gear == 1 and w_e1 < OPEN_FRACTION * w_idle) or (
                lugging and (t_req <= 0.0 or w_e1 < OPEN_FRACTION * w_idle)
            ):
                # too slow for first gear: open the clutch (engine to idle, its kinetic energy lost in the engine)
                _engine_to_idle(S, A, p)
                S[S_MODE] = MODE_OPEN
                mode = MODE_OPEN
                m_eq = m_v
            else:
                if t_req > 0.0:
                    a_est = (v_des_next - v_des) / h
                    desired = map_gear(gmap, vg, ag, v, _map_accel(a_est, grade))
                else:
                    desired = braking_gear(v, p[P_I_1 : P_I_1 + 7], r, cp[C_W_BRAKE_MIN])
                desired = _within_speed_limits(desired, v, p)
                forced = v * i_g / r < w_idle * 1.02 or v * i_g / r > p[P_W_ICE_MAX] * 0.95
                wd = 0.0 if forced else cp[C_WATCHDOG]
                # below idle the downshift goes straight to the gear that runs the engine
                new_gear = shift_command(gear, desired, S[S_TGEAR], wd, 6 if lugging else 1)
                if new_gear != gear:
                    if mode == MODE_EMDRIVE:
                        # engine decoupled: the gear changes without clutch work (not a
                        # shift; counted apart)
                        S[S_GEAR] = new_gear
                        A[A_N_GEAR_DECOUPLED] += 1.0
                        S[S_TGEAR] = 0.0
                    elif new_gear > gear and t_req > 0.0:
                        S[S_DVIR] = dvir0
                        S[S_AFILT] = afilt0
                        S[S_PENDING] = new_gear
                        return EV_UPSHIFT, ntr, nsh
                    else:
                        nsh = _impulsive_sync(S, A, p, new_gear, SH, nsh)
                    gear = new_gear
                    i_g = _ratio(p, gear)
                    m_eq = m_v + (p[P_J_E] * i_g * i_g / (r * r) if mode == MODE_LOCKED else 0.0)
        # ---- torque split
        v = S[S_V]
        w_wh = v / r
        emg = _em_gear_open(v, p) if mode == MODE_OPEN else _em_gear(gear, v, p)
        i_em = _em_ratio(emg, p)
        w_em = w_wh * i_em
        # the motor in neutral stands with its inverter off: no torque, no loss
        em_on = em_avail and emg > 0
        lam = _lambda(S, cp, p)
        soc_ref = _soc_ref(S, cp, p)
        charging = False
        engine_off = False
        if mode == MODE_OPEN:
            t_ice, t_em, brake, _c = select_split(
                t_req, v_des, i_g, i_em, w_idle, w_em, S[S_SOC], lam, S[S_TICE], em_on, False,
                p, maps, moff, n_cand, soc_ref, S[S_TEM], overrun_charge, h,
            )  # fmt: skip
            if em_on and v <= 1e-6 and t_req <= 0.0:
                lo = p[P_SOC_MIN]
                charging = S[S_SOC] < lo or (
                    S[S_CHG] > 0.5 and S[S_SOC] < lo + STANDSTILL_CHARGE_BAND
                )
            if charging:
                t_em = _standstill_charge_torque(S[S_SOC], p, maps, moff)
                w_em = w_idle * p[P_I_EM]
                # the engine turns the motor through C2 and the gear mesh of the motor
                t_ice = -t_em * p[P_I_EM] / p[P_ETA_DCT]
            if f_restart > 0.0 and not charging:
                # start-stop: off while the cycle stands through the next step's drive-off
                # check, so that it restarts one step ahead; switched off only when the car
                # has stopped and the cycle stands long enough for the stop to save fuel
                left = _cycle_moves_at(ct, cv, S[S_T]) - S[S_T]
                if S[S_WE] > 0.0:
                    engine_off = (
                        v <= STANDSTILL_MPS
                        and v_des <= 0.0
                        and left >= 2.0 * h
                        and left - h >= START_STOP_MIN_OFF_S
                    )
                else:  # once off, a creep while the cycle stands does not restart it
                    eol = cp[C_EOFF_LAUNCH] > 0.5
                    # with the electric launch it also stays off while the car coasts after
                    # a drive-off the driver left unlocked (no traction asked for)
                    engine_off = (v_des <= 0.0 and (left >= 2.0 * h or eol)) or (
                        eol and t_req <= 0.0
                    )
            if engine_off:
                if S[S_WE] > 0.0:
                    _engine_stop(S, A, p)
            elif S[S_WE] <= 0.0:
                _engine_restart(S, A, p, f_restart)
        else:
            w_g = w_wh * i_g
            ti1, te1, br1, c_cpl = select_split(
                t_req, v_des, i_g, i_em, w_g, w_em, S[S_SOC], lam, S[S_TICE], em_on, True,
                p, maps, moff, n_cand, soc_ref, S[S_TEM], overrun_charge, h,
            )  # fmt: skip
            c_dec = 1e300
            ti2, te2, br2 = 0.0, 0.0, 0.0
            if em_on and cp[C_EMDRIVE] > 0.5:
                ti2, te2, br2, c_dec = select_split(
                    t_req, v_des, i_g, i_em, w_g, w_em, S[S_SOC], lam, S[S_TICE], em_on, False,
                    p, maps, moff, n_cand, soc_ref, S[S_TEM], overrun_charge, h,
                )  # fmt: skip
                c_dec += fuel_idle * p[P_LHV]
            margin = 0.05 * abs(c_cpl) + 200.0
            dwell_ok = S[S_TMODE] >= MODE_DWELL_S
            if mode == MODE_LOCKED and dwell_ok and c_dec < c_cpl - margin:
                # decouple: the engine drops to idle, its kinetic energy is lost in the engine
                _engine_to_idle(S, A, p)
                S[S_MODE] = MODE_EMDRIVE
                S[S_TMODE] = 0.0
                mode = MODE_EMDRIVE
                m_eq = m_v
            elif mode == MODE_EMDRIVE and (
                (dwell_ok and c_cpl < c_dec - margin) or c_dec >= INFEASIBLE_COST
            ):
                # electric driving with no feasible split couples at once, dwell or not (the
                # check compared with 1e299, which the split's 1e12 never reached: a car at
                # the SOC minimum stood decoupled for a second with no traction)
                # re-couple: the engine spins itself up to the gear speed, speed-matched
                dke = 0.5 * p[P_J_E] * (w_g * w_g - S[S_WE] ** 2)
                if dke > 0.0:
                    f_g = dke / (0.30 * p[P_LHV])
                    A[A_FUEL_G] += f_g
                    A[A_E_FUEL] += f_g * p[P_LHV]
                    A[A_L_ICE] += f_g * p[P_LHV] - dke
                else:
                    A[A_L_ICE] += -dke
                S[S_WE] = w_g
                S[S_MODE] = MODE_LOCKED
                S[S_TMODE] = 0.0
                mode = MODE_LOCKED
                m_eq = m_v + p[P_J_E] * i_g * i_g / (r * r)
            if mode == MODE_LOCKED:
                t_ice, t_em, brake = ti1, te1, br1
            else:
                t_ice, t_em, brake = 0.0, te2, br2
        S[S_CHG] = 1.0 if charging else 0.0
        locked = mode == MODE_LOCKED
        t_wh_drive = (wheel_from_shaft(t_ice, i_g, p[P_ETA_DCT]) if locked else 0.0) + (
            0.0 if charging else wheel_from_shaft(t_em, i_em, p[P_ETA_DCT])
        )
        v_mid, v_new, brake_used = _integrate_vehicle(S, A, p, h, m_eq, t_wh_drive, brake, grade)
        w_wh_mid = v_mid / r
        # ---- engine
        if locked:
            w_e_mid = w_wh_mid * i_g
            t_drag = interp1(maps, moff[M_DRAG], w_e_mid)
            fuel = fuel_above_drag(maps, moff, w_e_mid, t_ice, t_drag)
            p_e = t_ice * w_e_mid
            A[A_L_TR] += p_e * h - wheel_from_shaft(t_ice, i_g, p[P_ETA_DCT]) * w_wh_mid * h
            S[S_WE] = v_new * i_g / r
        elif charging:
            w_e_mid = w_idle
            fuel = interp2(maps, moff[M_FUEL], w_idle, t_ice)
            p_e = t_ice * w_idle
            A[A_L_TR] += p_e * h + t_em * w_em * h  # the mesh loss (t_em < 0)
        elif engine_off:
            w_e_mid = 0.0
            t_ice = 0.0
            fuel = 0.0
            p_e = 0.0
            A[A_T_ENGINE_OFF] += h
        else:
            w_e_mid = w_idle
            t_ice = 0.0
            fuel = fuel_idle
            p_e = 0.0
        A[A_FUEL_G] += fuel * h
        A[A_E_FUEL] += fuel * p[P_LHV] * h
        A[A_L_ICE] += fuel * p[P_LHV] * h - p_e * h
        if p_e > 0.0:
            A[A_W_ICE_POS] += p_e * h
            A[A_E_FUEL_POS] += fuel * p[P_LHV] * h
        # ---- motor and battery
        w_em_mid = w_em if charging else w_wh_mid * i_em
        if em_on and not charging:
            A[A_L_TR] += (
                t_em * w_em_mid * h - wheel_from_shaft(t_em, i_em, p[P_ETA_DCT]) * w_wh_mid * h
            )
        p_dc = _em_step(t_em, w_em_mid, h, A, maps, moff, em_on)
        regen = _regen_share(t_req <= 0.0 and not charging, -t_req * w_wh_mid, p_e)
        _battery_step(p_dc, h, S, A, p, maps, moff, regen)
        # ---- bookkeeping
        v_des_end, _ = _cycle_at(ct, cv, cg, S[S_T] + h)
        A[A_DVABS] += 0.5 * (abs(v_des - v) + abs(v_des_end - v_new)) * h
        _integrate_soc_error(S, cp, p, _soc_ref(S, cp, p), h)
        S[S_T] += h
        S[S_TGEAR] += h
        S[S_TMODE] += h
        S[S_TICE] = t_ice
        S[S_TEM] = t_em
        S[S_LAM] = lam
        S[S_TBRAKE] = brake_used
        S[S_TWREQ] = t_req
        S[S_EMGEAR] = emg
        phase = (
            PH_COARSE
            if locked
            else (PH_CHARGE if charging else (PH_ENGINE_OFF if engine_off else PH_DECOUPLED))
        )
        odd = int(gear) % 2 == 1
        _fill_row(
            row, S[S_T], h, v_des_end, v_new, gear if mode != MODE_OPEN else 0.0, phase,
            w_e_mid, t_ice, w_em_mid, t_em, brake_used, S[S_SOC], fuel, lam,
            t_req, 0.0, 1.0 if locked and odd else 0.0,
            1.0 if (locked and not odd) or charging else 0.0,
        )  # fmt: skip
        ntr = _log(TR, ntr, row, A)
    return EV_END, ntr, nsh


# ---------------------------------------------------------------- drive-off (launch) phase
@nb.njit(cache=True)
def _clutch_cof_factor(
    slip: float, cp: np.ndarray, maps: np.ndarray, moff: np.ndarray, pa, pb, pc
) -> float:
    """Ratio of the aged to the fresh CoF at this slip (1 for the fresh clutch)."""
    if cp[C_HEALTH] < 0.0:
        return 1.0
    fresh = interp1(maps, moff[M_COF], abs(slip))
    return cof_njit(slip, pa, pb, pc, cp[C_HEALTH]) / fresh


@nb.njit(cache=True)
def _app_for_torque(maps: np.ndarray, moff: np.ndarray, t_req: float, w_e: float) -> float:
    """APP [%] (1..60) whose desired ICE torque at engine speed w_e equals t_req.

    At a fixed engine speed the bilinear map is piecewise linear in the APP between its
    grid nodes, so the crossing is found exactly by walking the nodes (it was a 30-step
    bisection, 32 map look-ups per 10 ms block).
    """
    lo, hi = 1.0, 60.0
    off = moff[M_TDES]
    f0 = interp2(maps, off, lo, w_e)
    if f0 >= t_req:
        return lo
    if interp2(maps, off, hi, w_e) <= t_req:
        return hi
    nx = abs(int(maps[off]))
    gx = off + 2
    a0 = lo
    for i in range(nx + 1):
        a1 = maps[gx + i] if i < nx else hi
        if a1 <= a0:
            continue
        if a1 > hi:
            a1 = hi
        f1 = interp2(maps, off, a1, w_e)
        if f1 >= t_req:  # f0 < t_req <= f1 here, so f1 > f0
            return a0 + (a1 - a0) * (t_req - f0) / (f1 - f0)
        a0, f0 = a1, f1
        if a1 >= hi:
            break
    return hi


@nb.njit(cache=True)
def _launch(
    S, A, TR, ntr, DO, ndo, app_fixed, em_drive, ct, cv, cg, t_end, cp, p, maps, moff, pa, pb, pc
):
    """Forward drive-off in first gear under the drive-off controller (4.4.1) until lock-up
    or an unlocked end (see the module docstring).

    With ``app_fixed > 0`` the pedal is fixed (drive-off studies); otherwise the APP
    follows the backward model: the ICE-equivalent torque of the wheel-torque request
    is turned into the APP of the drive-off torque map (the "driver" of the cycle).
    """
    dt = cp[C_DTF]
    r = p[P_R_DYN]
    m_v = _m_vehicle(p)
    i1 = _ratio(p, 1)
    emg = 2
    i_em = _em_ratio(emg, p)
    eta = p[P_ETA_DCT]
    j_e = p[P_J_E]
    w_idle = p[P_W_IDLE]
    em_on = cp[C_EM] > 0.5
    use_em = em_on and em_drive
    app = app_fixed if app_fixed > 0.0 else 10.0
    app_sum = 0.0
    plateau = interp1(maps, moff[M_PLATEAU], app)
    ramp = interp1(maps, moff[M_RAMP], app)
    tau_e = p[P_TAU_ICE]
    a_e = 1.0 - math.exp(-dt / tau_e)
    a_h = 1.0 - math.exp(-dt / p[P_TAU_HYD])
    rate = p[P_CL_RATE] * dt
    n_ecms = max(int(round(0.01 / dt)), 1)
    n_log = max(int(cp[C_LOG_EVERY]), 1)
    # snapshot for the drive-off record
    a0 = A.copy()
    t0 = S[S_T]
    v0 = S[S_V]
    we0 = S[S_WE]
    # start-stop electric launch: the engine stays off while the EM alone drives
    eoff = cp[C_EOFF_LAUNCH] > 0.5 and use_em and S[S_WE] <= 0.0
    if not eoff and (S[S_MODE] != MODE_OPEN or S[S_WE] < w_idle):
        S[S_WE] = max(S[S_WE], w_idle)
    w_e = S[S_WE]
    t_e = max(S[S_TICE], 0.0)
    t_cl = 0.0
    t_cl_cmd = 0.0
    t_em = 0.0
    t_em_tgt = 0.0
    t_ice_cmd = 0.0
    w_e_prev = w_e
    a_prev = 0.0
    t_wh_bw = 0.0
    v_des_blk = 0.0
    a_des_blk = 0.0
    grade = 0.0
    t_blk = S[S_T]
    soc_ref = 0.0
    w_em_blk = 0.0
    p_dc_blk = 0.0
    ocv_blk = 0.0
    i_b_blk = 0.0
    t_full = 0.0
    t_drag = 0.0
    electric = False
    ever_clutch = False
    row = np.zeros(N_TR)
    k = 0
    lam = _lambda(S, cp, p)
    p_soc = penalty(S[S_SOC], _soc_ref(S, cp, p), p[P_SOC_MIN], p[P_SOC_MAX], p[P_ECMS_AP])
    fuel_elec = 0.0
    n_cand = int(p[P_N_EM_CAND])
    locked = False
    moved = False
    t_force0 = -1.0  # start of the controlled closing after LAUNCH_FORCE_LOCK_S
    v_des_ahead = 0.0
    t_last_log = S[S_T]
    while not locked:
        v = S[S_V]
        w_co = v * i1 / r
        w_em = v * i_em / r
        # the backward model runs on at 10 ms (it also integrates the distance to the virtual vehicle)
        if k % n_ecms == 0:
            blk = n_ecms * dt
            t_wh_bw, v_des_blk, grade = _backward(S, cp, p, ct, cv, cg, blk, m_v)
            v_des_nx, _ = _cycle_at(ct, cv, cg, S[S_T] + blk)
            a_des_blk = (v_des_nx - v_des_blk) / blk
            t_blk = S[S_T]
            # the cycle one coarse step ahead: the look-ahead of the coarse phase's start
            v_des_ahead, _ = _cycle_at(ct, cv, cg, S[S_T] + cp[C_DT])
            soc_ref = _soc_ref(S, cp, p)
            # the equivalence factor and the SOC penalty follow the SOC every block (they
            # were frozen at the drive-off's start)
            lam = _lambda(S, cp, p)
            p_soc = penalty(S[S_SOC], soc_ref, p[P_SOC_MIN], p[P_SOC_MAX], p[P_ECMS_AP])
        v_des = v_des_blk + a_des_blk * (S[S_T] - t_blk)
        # ---- EMS every 10 ms: EM share of the drive torque (C1 + C4)
        if k % n_ecms == 0:
            # an engine that is off is judged at the speed it would run at
            w_eval = max(plateau + ramp * w_co, w_idle) if eoff else w_e
            if app_fixed > 0.0:
                t_req = interp2(maps, moff[M_TDES], app, w_eval)
            else:
                t_req = max(shaft_from_wheel(max(t_wh_bw, 0.0), i1, eta), 0.0)
                app = _app_for_torque(maps, moff, t_req, w_eval)
                plateau = interp1(maps, moff[M_PLATEAU], app)
                ramp = interp1(maps, moff[M_RAMP], app)
            if use_em:
                t_hi = em_torque_limit(maps, moff, w_em)
                ocv = interp1(maps, moff[M_OCV], S[S_SOC])
                r_b = interp2(maps, moff[M_RBATT], S[S_SOC], p[P_BATT_TEMP_K])
                best = 1e300
                k_eq = i_em / i1
                # the speeds are the same for every candidate: locate the map rows once
                i_f, w_f = locate_x(maps, moff[M_FUEL], w_eval)
                i_m, w_m = locate_x(maps, moff[M_EM_LOSS], abs(w_em))
                # C4 penalises the change against the previous block's engine command
                # (not against the best candidate so far)
                t_ice_prev_blk = t_ice_cmd
                # C5 (our extension) against the previous block's motor decision
                t_em_prev_blk = t_em_tgt
                p5w = p[P_P5] * abs(w_em)
                for c in range(n_cand):
                    t_em_c = t_hi * c / (n_cand - 1) if n_cand > 1 else 0.0
                    t_ice_c = max(t_req - t_em_c * k_eq, 0.0)
                    fuel_c = max(interp2_at(maps, moff[M_FUEL], i_f, w_f, t_ice_c), 0.0)
                    if eoff and t_ice_c <= 1e-9:
                        fuel_c = 0.0  # the engine stays off (a restart is judged only by fuel rate)
                    pdc = 0.0
                    if t_em_c > 0.0:
                        pdc = t_em_c * w_em + interp2_at(maps, moff[M_EM_LOSS], i_m, w_m, t_em_c)
                    i_b = battery_current(pdc, ocv, r_b, p[P_ETA_BATT])
                    if i_b > p[P_I_DIS_MAX] or (pdc > 0.0 and S[S_SOC] <= p[P_SOC_MIN]):
                        continue  # C3: current limit and SOC window
                    cost = (
                        fuel_c * p[P_LHV]
                        + p_soc * lam * pdc / p[P_ETA_BATT]
                        + p[P_P4] * abs(t_ice_c - t_ice_prev_blk) * w_eval
                        + p5w * abs(t_em_c - t_em_prev_blk)
                    )
                    if cost < best:
                        best = cost
                        t_em_tgt = t_em_c
                        t_ice_cmd = t_ice_c
                # motor torque build-up as in the drive-off simulator: a rising motoring
                # torque follows the EMS decision at most at the APP's drivability gradient
                # (held over the 10 ms block, so that the block's loss and current fit it);
                # a falling torque follows at once
                if t_em_tgt > t_em and t_em_tgt > 0.0:
                    em_rate = interp1(maps, moff[M_EMRATE], app)
                    t_em = min(t_em_tgt, max(t_em, 0.0) + em_rate * n_ecms * dt)
                else:
                    t_em = t_em_tgt
            else:
                t_em = 0.0
                t_ice_cmd = t_req
            electric = use_em and t_ice_cmd <= 1e-9
            if eoff and not electric:
                # the EMS asks for engine torque: restart (to idle; the spin-up fuel lump)
                _engine_restart(S, A, p, cp[C_START_STOP])
                eoff = False
                w_e = S[S_WE]
                w_e_prev = w_e
                t_e = 0.0
            # motor, battery and engine limits at this block's operating point
            w_em_blk = w_em
            p_dc_blk = em_dc_power(maps, moff, w_em_blk, t_em) if em_on else 0.0
            ocv_blk = interp1(maps, moff[M_OCV], S[S_SOC])
            r_blk = interp2(maps, moff[M_RBATT], S[S_SOC], p[P_BATT_TEMP_K])
            i_b_blk = battery_current(p_dc_blk, ocv_blk, r_blk, p[P_ETA_BATT])
            t_full = interp1(maps, moff[M_FULL_LOAD], w_e)
            t_drag = interp1(maps, moff[M_DRAG], w_e)
        app_sum += app
        # past the force-lock time the target is the clutch speed: the slip closes under
        # control instead of by an impulsive lock (a 0.15 m/s speed step in 1 ms)
        forcing = S[S_T] - t0 > LAUNCH_FORCE_LOCK_S and w_co >= FORCE_LOCK_FRACTION * w_idle
        if forcing and t_force0 < 0.0:
            t_force0 = S[S_T]
        w_des = w_co if forcing else plateau + ramp * w_co
        # ---- clutch (Eq. 4.36) or, purely electric, engine speed governor with the clutch open
        dw_dt = (w_e - w_e_prev) / dt
        stall = False
        err = w_des - w_e
        if err > p[P_DW_LIM]:
            err = p[P_DW_LIM]
        elif err < -p[P_DW_LIM]:
            err = -p[P_DW_LIM]
        if electric:
            # clutch open; the engine follows the same target speed (plateau + ramp) by a governor
            t_cl_des = 0.0
            w_des_dot = ramp * i1 / r * a_prev
            t_cmd = p[P_KP_GOV] * err + p[P_D_CS] * w_e + j_e * w_des_dot
        else:
            ever_clutch = True
            t_cl_des = t_e - j_e * dw_dt - p[P_KP_CL] * err
            # stall protection: never pull the engine below 90 % of idle. The horizon
            # covers the hydraulic lag, and the clutch is then released at once rather
            # than at the comfort rate of Eq. 4.36 (ours: with the rate-limited release
            # a strong launch pulled the engine to 470 rpm and locked it there)
            t_cap = t_e + j_e * (w_e - 0.9 * w_idle) / max(0.05, 2.0 * p[P_TAU_HYD])
            if t_cl_des >= t_cap:
                t_cl_des = t_cap
                stall = True
            t_cmd = t_ice_cmd
            # idle speed control under a low request (creeping, a request that fell to
            # zero): the engine is held at idle and carries the clutch load (ours; the
            # engine used to sag to 550 rpm on its drag with the clutch slipping)
            if w_e < w_idle:
                t_gov = p[P_KP_GOV] * (w_idle - w_e) + p[P_D_CS] * w_e + t_cl
                if t_gov > t_cmd:
                    t_cmd = t_gov
        if t_cl_des < 0.0:
            t_cl_des = 0.0
        dcl = t_cl_des - t_cl_cmd
        if dcl > rate:
            dcl = rate
        elif dcl < -rate and not stall:
            dcl = -rate
        t_cl_cmd = min(t_cl_cmd + dcl, p[P_T_CL_MAX])
        t_cl += a_h * (t_cl_cmd - t_cl)
        # engine torque PT1 within its limits (limits of the 10 ms block)
        t_cmd = min(max(t_cmd, t_drag), t_full)
        t_e += a_e * (t_cmd - t_e)
        if eoff:
            t_e = 0.0  # the engine is off (start-stop electric launch)
        # ---- dynamics
        slip = w_e - w_co
        t_fric = t_cl * _clutch_cof_factor(slip, cp, maps, moff, pa, pb, pc) if slip > 0.0 else 0.0
        w_e_prev = w_e
        w_e_new = 0.0 if eoff else w_e + dt * (t_e - t_fric - p[P_D_CS] * w_e) / j_e
        t_wh = wheel_from_shaft(t_fric, i1, eta) + wheel_from_shaft(t_em, i_em, eta)
        # the driver brakes against the creep torque where the cycle asks to slow down
        # (ours; a mild downhill creep ran 0.8 m/s ahead of the cycle without a brake)
        brake_cmd = 0.0
        if app_fixed <= 0.0 and t_wh_bw < 0.0:
            brake_cmd = min(t_wh_bw - t_wh, 0.0)
        v_mid, v_new, brake_used = _integrate_vehicle(S, A, p, dt, m_v, t_wh, brake_cmd, grade)
        if v_new > 0.05:
            moved = True
        a_prev = (v_new - v) / dt
        w_e_mid = 0.5 * (w_e + w_e_new)
        w_co_mid = v_mid * i1 / r
        w_em_mid = v_mid * i_em / r
        # ---- energy
        fuel = 0.0 if eoff else fuel_above_drag(maps, moff, w_e_mid, t_e, t_drag)
        if eoff:
            A[A_T_ENGINE_OFF] += dt
        A[A_FUEL_G] += fuel * dt
        A[A_E_FUEL] += fuel * p[P_LHV] * dt
        A[A_L_ICE] += fuel * p[P_LHV] * dt - t_e * w_e_mid * dt + p[P_D_CS] * w_e * w_e_mid * dt
        if t_e > 0.0:
            A[A_W_ICE_POS] += t_e * w_e_mid * dt
            A[A_E_FUEL_POS] += fuel * p[P_LHV] * dt
        if electric:
            fuel_elec += fuel * dt
        A[A_L_CL1] += t_fric * (w_e_mid - w_co_mid) * dt
        A[A_L_TR] += t_fric * w_co_mid * dt - wheel_from_shaft(t_fric, i1, eta) * v_mid / r * dt
        if em_on:
            A[A_L_TR] += t_em * w_em_mid * dt - wheel_from_shaft(t_em, i_em, eta) * v_mid / r * dt
        _em_batt_book(t_em, w_em_mid, w_em_blk, p_dc_blk, i_b_blk, ocv_blk, dt, S, A, p, em_on, 0.0)
        v_des_end = v_des + a_des_blk * dt
        A[A_DVABS] += 0.5 * (abs(v_des - v) + abs(v_des_end - v_new)) * dt
        _integrate_soc_error(S, cp, p, soc_ref, dt)
        S[S_T] += dt
        w_e = w_e_new
        S[S_WE] = w_e
        k += 1
        # ---- lock-up (Karnopp: the slip changes sign), only where first gear can run
        # the engine (at or above the speed below which the coarse phase opens the
        # clutch again; a lock below idle used to stall and restart as a new drive-off)
        w_co_new = v_new * i1 / r
        can_lock = w_co_new >= LOCK_MIN_FRACTION * w_idle
        can_force = w_co_new >= FORCE_LOCK_FRACTION * w_idle
        if (
            w_e <= w_co_new
            and (can_lock or (forcing and can_force))
            and (t_fric > 0.0 or electric or v_new > 0.5)
        ):
            locked = True
        elapsed = S[S_T] - t0
        stop = False
        if t_force0 >= 0.0 and S[S_T] - t_force0 > 3.0 and can_force:
            locked = True  # the controlled closing did not finish: lock impulsively
        elif app_fixed > 0.0 and elapsed > LAUNCH_FORCE_LOCK_S and v_new < 0.05:
            stop = (
                True  # a fixed pedal that cannot move the car (steep hill): no lock at standstill
            )
        elif S[S_T] >= t_end - 1e-9 or elapsed > LAUNCH_MAX_S:
            stop = True  # the cycle ends (or the creep lasts too long) with the clutch slipping
        elif app_fixed <= 0.0 and elapsed >= LAUNCH_MIN_S:
            if t_wh_bw < 0.0 and v_des_ahead < v_des_blk and v_new >= v_des_blk:
                # the cycle brakes before lock-up and the car is not behind it: the
                # driver lifts off, the clutch opens (behind, the creep goes on)
                stop = True
            if moved and v_new <= 1e-9 and v_des_blk <= 0.0:
                stop = True  # car and cycle at standstill (a stop without braking, uphill)
        # every n-th step and the last one is logged, so the drive-off's rows hold all its
        # time, fuel and heat (its last steps went to the next row, e.g. an engine-off row)
        if k % n_log == 0 or stop or locked:
            t_wh_log = wheel_from_shaft(t_ice_cmd, i1, eta) + wheel_from_shaft(t_em, i_em, eta)
            _fill_row(
                row, S[S_T], S[S_T] - t_last_log, v_des_end, v_new, 1.0, PH_LAUNCH, w_e, t_e,
                w_em_mid, t_em, brake_used, S[S_SOC], fuel, lam, t_wh_log, t_fric,
                1.0 if t_cl > 0.0 else 0.0, 0.0,  # C1 (open in the electric part)
            )  # fmt: skip
            t_last_log = S[S_T]
            ntr = _log(TR, ntr, row, A)
        if stop:
            break
    if locked and eoff:
        # first gear can take the engine: it is restarted (to idle) before the clutch closes
        _engine_restart(S, A, p, cp[C_START_STOP])
        eoff = False
    if locked:
        # close the clutch: momentum exchange for any residual speed difference
        A_cl_before = A[A_L_CL1]
        nsh_dummy = np.zeros((1, N_SH))
        S[S_GEAR] = 1.0
        _impulsive_sync(S, A, p, 1, nsh_dummy, 1)  # not logged as a shift
        _amend_last_row(TR, ntr, S, A)
        A[A_N_SHIFT] -= 1.0
        lock_heat = A[A_L_CL1] - A_cl_before
        A[A_HEAT_SHIFT] -= lock_heat
        S[S_MODE] = MODE_LOCKED
        S[S_TICE] = t_e
    else:
        # clutch open in first gear; the engine returns to idle (its kinetic energy
        # difference is lost in the engine, as when the coarse phase opens the clutch)
        S[S_GEAR] = 1.0
        S[S_MODE] = MODE_OPEN
        if S[S_T] < t_end - 1e-9 and not eoff:
            _engine_to_idle(S, A, p)
        S[S_TICE] = 0.0
    S[S_TEM] = t_em
    S[S_TGEAR] = 0.0
    A[A_N_DRIVEOFF] += 1.0
    heat = A[A_L_CL1] - a0[A_L_CL1]
    A[A_HEAT_DRIVEOFF] += heat
    A[A_T_FINE] += S[S_T] - t0
    if electric:
        A[A_FUEL_ENGINE_ELEC_DO] += fuel_elec
    if ndo < DO.shape[0]:
        v_end = S[S_V]
        DO[ndo, 0] = t0
        DO[ndo, 1] = app_sum / max(k, 1)
        DO[ndo, 2] = 1.0 if use_em else 0.0
        DO[ndo, 3] = S[S_T] - t0
        DO[ndo, 4] = v_end
        DO[ndo, 5] = heat
        DO[ndo, 6] = A[A_FUEL_G] - a0[A_FUEL_G]
        # the battery's chemical energy, as the drive-off table's (it was the DC energy, so
        # loss_battery_J was not part of it), and the gain of kinetic energy (it was
        # 1/2 m v^2 at the end: -133 kJ off for a drive-off that began rolling; review)
        DO[ndo, 7] = A[A_E_CHEM] - a0[A_E_CHEM]
        DO[ndo, 8] = 0.5 * m_v * (v_end * v_end - v0 * v0)
        DO[ndo, 9] = fuel_elec
        DO[ndo, 10] = 1.0 if (use_em and not ever_clutch) else 0.0
        DO[ndo, 11] = A[A_L_ICE] - a0[A_L_ICE]
        DO[ndo, 12] = heat
        DO[ndo, 13] = A[A_L_TR] - a0[A_L_TR]
        DO[ndo, 14] = A[A_L_EM] - a0[A_L_EM]
        DO[ndo, 15] = A[A_L_BATT] - a0[A_L_BATT]
        DO[ndo, 16] = (A[A_L_ROLL] - a0[A_L_ROLL]) + (A[A_L_AERO] - a0[A_L_AERO])
        DO[ndo, 17] = 1.0 if locked else 0.0
        DO[ndo, 18] = v0
        DO[ndo, 19] = 1.0 if v0 < STANDSTILL_MPS else 0.0
        # the rest of the drive-off's energy balance: the engine's rotational energy from
        # its start speed to lock-up, the work against the grade, the friction brake and
        # what is left (fuel + electric = the kinetic, engine and grade energy + losses)
        DO[ndo, 20] = 0.5 * p[P_J_E] * (S[S_WE] * S[S_WE] - we0 * we0)
        DO[ndo, 21] = A[A_E_GRADE] - a0[A_E_GRADE]
        DO[ndo, 22] = A[A_L_BRAKE] - a0[A_L_BRAKE]
        e_in = (A[A_E_FUEL] - a0[A_E_FUEL]) + DO[ndo, 7]
        e_out = DO[ndo, 8] + DO[ndo, 20] + DO[ndo, 21]
        for q in LOSS_ACCUMULATORS:  # the friction brake's included
            e_out += A[q] - a0[q]
        DO[ndo, 23] = e_in - e_out
        ndo += 1
    return ntr, ndo


# ---------------------------------------------------------------- phased upshift
@nb.njit(cache=True)
def _upshift(S, A, TR, ntr, SH, nsh, g_to, ct, cv, cg, cp, p, maps, moff, pa, pb, pc):
    """Power-on upshift: preparation, torque transfer, speed adjustment (5.2.2), 1 ms steps."""
    dt = cp[C_DTF]
    r = p[P_R_DYN]
    m_v = _m_vehicle(p)
    eta = p[P_ETA_DCT]
    j_e = p[P_J_E]
    g_from = int(S[S_GEAR])
    i_f = _ratio(p, g_from)
    i_t = _ratio(p, g_to)
    em_on = cp[C_EM] > 0.5
    emg = _em_gear(g_from, S[S_V], p)
    i_em_from = _em_ratio(emg, p)  # 0: the even shaft in neutral, the motor stands
    # EM torque held from the last EMS decision. For an upshift into an even gear the even
    # shaft is re-synchronised from the EM's gear to the target gear in the preparation
    # phase: the EM is unloaded there and drives through the target gear afterwards.
    resync = g_to % 2 == 0 and emg != g_to
    i_em_to = _em_ratio(g_to, p) if g_to % 2 == 0 else i_em_from
    t_em_hold = S[S_TEM] if em_on else 0.0
    if em_on:
        t_em_hold = _soc_window_torque(t_em_hold, S[S_SOC], p, maps, moff, S[S_V] * i_em_from / r)
    t_em = t_em_hold
    i_em = i_em_from
    lam = S[S_LAM]
    n_log = max(int(cp[C_LOG_EVERY]), 1)
    heat = 0.0
    t_prep, t_tt, t_sa = cp[C_PREP], cp[C_TT], cp[C_SA]
    t0 = S[S_T]
    w_e = S[S_V] * i_f / r
    row = np.zeros(N_TR)
    k = 0
    phase = 0  # 0 prep, 1 torque transfer, 2 speed adjustment
    done = False
    # slow quantities (backward request, limits, motor and battery operating point) are
    # refreshed every 10 ms; the clutch slip dynamics run at dt
    n_slow = max(int(round(0.01 / dt)), 1)
    dt_slow = n_slow * dt
    t_req = 0.0
    v_des = 0.0
    a_des_blk = 0.0
    grade = 0.0
    t_full = 0.0
    t_drag = 0.0
    t_wh_em = 0.0
    p_dc = 0.0
    i_b = 0.0
    ocv = 0.0
    t_next_slow = S[S_T] - 1.0
    soc_ref = 0.0
    t_last_log = S[S_T]
    t_e = 0.0
    t_on = 0.0
    fuel = 0.0
    w_em_mid = 0.0
    brake_used = 0.0
    aborted = False
    # phase clock of its own: S[S_T] - t0 loses the 1e-12 s resolution the phase
    # boundaries need once t > 2^15 s (the preparation step then stopped advancing)
    tau = 0.0
    while not done:
        v = S[S_V]
        if tau < t_prep - 1e-12:
            phase = 0
            h = min(dt_slow, t_prep - tau)  # no slip in the preparation: 10 ms steps
        elif tau < t_prep + t_tt - 1e-12:
            phase = 1
            h = dt
        else:
            phase = 2
            h = dt
        if S[S_T] >= t_next_slow - 1e-12 or phase == 0:
            blk = max(h, dt_slow)
            m_eq_bw = m_v + j_e * (i_f * i_f if phase < 2 else i_t * i_t) / (r * r)
            t_req, v_des, grade = _backward(S, cp, p, ct, cv, cg, blk, m_eq_bw)
            v_des_next, _ = _cycle_at(ct, cv, cg, S[S_T] + blk)
            a_des_blk = (v_des_next - v_des) / blk
            t_next_slow = S[S_T] + blk
            i_em = i_em_from if phase == 0 else i_em_to
            unloaded = phase == 0 and resync
            w_em_blk = v * i_em / r
            t_em_max = em_torque_limit(maps, moff, w_em_blk)
            if abs(w_em_blk) > p[P_W_EM_MAX] or i_em == 0.0:
                t_em_max = 0.0
            t_em = 0.0 if unloaded else min(max(t_em_hold, -t_em_max), t_em_max)
            if em_on and not unloaded and t_em_max > 0.0:
                # each block, not only at the shift's start; a torque cut at the window's
                # edge stays cut for the rest of the shift (the SOC creeping back over the
                # minimum gave one 10 ms block of the held motoring torque: 0.34 pp of a
                # 10 Wh battery)
                t_win = _soc_window_torque(t_em, S[S_SOC], p, maps, moff, w_em_blk)
                if t_win != t_em:
                    t_em_hold = 0.0
                t_em = t_win
            ocv = interp1(maps, moff[M_OCV], S[S_SOC])
            r_b = interp2(maps, moff[M_RBATT], S[S_SOC], p[P_BATT_TEMP_K])
            t_full = interp1(maps, moff[M_FULL_LOAD], max(w_e, p[P_W_IDLE]))
            t_drag = interp1(maps, moff[M_DRAG], w_e)
            t_e_brake = 0.0
            if t_req < 0.0 and phase < 2:
                # overrun (coasting or braking) before the speed adjustment, the engine still
                # on the off-going gear: the coarse phase's EMS splits the request between the
                # engine (fuel-cut at drag or fuelled between drag and zero) and the motor in
                # its gear (none while its shaft is re-synchronised); the friction brake takes
                # the rest (it took all of it: 13 kJ in WLTC 3b's shifts, the engine fuelled
                # at 0 N m, 0.84 g)
                t_e_brake, t_em, _b, _c = select_split(
                    t_req, v_des, i_f, i_em, w_e, abs(w_em_blk), S[S_SOC], lam,
                    S[S_TICE], em_on and not unloaded and t_em_max > 0.0, True,
                    p, maps, moff, int(cp[C_N_CAND]), _soc_ref(S, cp, p), t_em_hold,
                    cp[C_OVERRUN_CHARGE] > 0.5, blk,
                )  # fmt: skip
            elif t_req < 0.0 and not unloaded:
                # braking in the speed adjustment (the engine follows the on-coming shaft):
                # the motor recuperates what its torque, the battery current and the SOC
                # window allow, the friction brake takes the rest
                t_em = max(shaft_from_wheel(t_req, i_em, eta), -t_em_max)
                if not em_on or S[S_SOC] >= p[P_SOC_MAX]:
                    t_em = 0.0
            if em_on:
                t_em = current_limited_em_torque(
                    maps,
                    moff,
                    t_em,
                    w_em_blk,
                    ocv,
                    r_b,
                    p[P_ETA_BATT],
                    p[P_I_DIS_MAX],
                    p[P_I_CHG_MAX],
                )
            t_wh_em = wheel_from_shaft(t_em, i_em, eta)
            p_dc = em_dc_power(maps, moff, w_em_blk, t_em) if em_on and i_em > 0.0 else 0.0
            i_b = battery_current(p_dc, ocv, r_b, p[P_ETA_BATT])
            soc_ref = _soc_ref(S, cp, p)
        v_des_now = v_des + a_des_blk * (S[S_T] - (t_next_slow - max(h, dt_slow)))
        w_on = v * i_t / r
        if phase < 2:
            if t_req < 0.0:
                t_e = min(max(t_e_brake, t_drag), t_full)
            else:
                t_e = min(max(shaft_from_wheel(max(t_req - t_wh_em, 0.0), i_f, eta), 0.0), t_full)
            frac = 0.0 if phase == 0 else (tau - t_prep) / t_tt
            t_on_dem = min(max(shaft_from_wheel(max(t_req - t_wh_em, 0.0), i_t, eta), 0.0), t_full)
            slip = w_e - w_on
            t_on = (
                frac * t_on_dem * _clutch_cof_factor(slip, cp, maps, moff, pa, pb, pc)
                if phase == 1
                else 0.0
            )
            if t_on > max(t_e, 0.0):
                t_on = max(t_e, 0.0)
            t_off = t_e - t_on
            t_wh = wheel_from_shaft(t_off, i_f, eta) + wheel_from_shaft(t_on, i_t, eta) + t_wh_em
            # the driver brakes while the gearbox shifts: a braking request is the friction
            # brake's (it coasted: -1050 N m asked, none given, then -2.6 m/s2 to catch up)
            brake = min(t_req - t_wh, 0.0) if t_req < 0.0 else 0.0
            v_mid, v_new, brake_used = _integrate_vehicle(
                S, A, p, h, m_v + j_e * i_f * i_f / (r * r), t_wh, brake, grade
            )
            w_e_mid = v_mid * i_f / r
            w_on_mid = v_mid * i_t / r
            w_e_new = v_new * i_f / r
            loss_tr = (
                t_off * w_e_mid
                - wheel_from_shaft(t_off, i_f, eta) * v_mid / r
                + t_on * w_on_mid
                - wheel_from_shaft(t_on, i_t, eta) * v_mid / r
            )
        else:
            t_on = min(max(shaft_from_wheel(max(t_req - t_wh_em, 0.0), i_t, eta), 0.0), t_full)
            t_left = max(t_prep + t_tt + t_sa - tau, 0.05)
            slip = w_e - w_on
            t_on = t_on * _clutch_cof_factor(slip, cp, maps, moff, pa, pb, pc)
            t_wh = wheel_from_shaft(t_on, i_t, eta) + t_wh_em
            brake = min(t_req - t_wh, 0.0) if t_req < 0.0 else 0.0
            # the engine does not act on the wheels here, so the vehicle step comes first
            v_mid, v_new, brake_used = _integrate_vehicle(S, A, p, h, m_v, t_wh, brake, grade)
            t_e = t_on - j_e * slip / t_left + p[P_D_CS] * w_e
            w_on_new = v_new * i_t / r
            if w_e + h * (t_e - t_on - p[P_D_CS] * w_e) / j_e < w_on_new:
                # the engine lands on the on-coming shaft at the step's end (it fell below it
                # within the step: a negative slip at mid-step booked negative friction heat)
                t_e = t_on + p[P_D_CS] * w_e + j_e * (w_on_new - w_e) / h
            t_e = min(max(t_e, t_drag), t_full)
            w_e_new = w_e + h * (t_e - t_on - p[P_D_CS] * w_e) / j_e
            w_e_mid = 0.5 * (w_e + w_e_new)
            w_on_mid = v_mid * i_t / r
            loss_tr = t_on * w_on_mid - wheel_from_shaft(t_on, i_t, eta) * v_mid / r
            A[A_L_ICE] += p[P_D_CS] * w_e * w_e_mid * h
        q = t_on * (w_e_mid - w_on_mid) * h
        heat += q
        if g_to % 2 == 1:
            A[A_L_CL1] += q
        else:
            A[A_L_CL2] += q
        A[A_L_TR] += loss_tr * h
        fuel = fuel_above_drag(maps, moff, w_e_mid, t_e, t_drag)
        A[A_FUEL_G] += fuel * h
        A[A_E_FUEL] += fuel * p[P_LHV] * h
        A[A_L_ICE] += fuel * p[P_LHV] * h - t_e * w_e_mid * h
        if t_e > 0.0:
            A[A_W_ICE_POS] += t_e * w_e_mid * h
            A[A_E_FUEL_POS] += fuel * p[P_LHV] * h
        w_em_mid = v_mid * i_em / r
        if em_on:
            A[A_L_TR] += t_em * w_em_mid * h - wheel_from_shaft(t_em, i_em, eta) * v_mid / r * h
        # a charge in overrun is recuperation (it was booked as engine charging: 21.5 kJ of
        # WLTC 3b, review), pro rata with positive engine power; else the held
        # load-point-upshifting torque's; a zero request counts as overrun, as in the coarse
        # step (a charge with no engine power then comes from the car's kinetic energy)
        regen = _regen_share(t_req <= 0.0, -t_req * v_mid / r, t_e * w_e_mid)
        _em_batt_book(
            t_em, w_em_mid, w_em_blk, p_dc, i_b, ocv, h, S, A, p, em_on and i_em > 0.0, regen
        )
        v_des_end = v_des_now + a_des_blk * h
        A[A_DVABS] += 0.5 * (abs(v_des_now - v) + abs(v_des_end - v_new)) * h
        _integrate_soc_error(S, cp, p, soc_ref, h)
        S[S_T] += h
        tau += h
        w_e = w_e_new
        S[S_WE] = w_e
        k += 1
        if phase == 2 and w_e <= v_new * i_t / r + SYNC_TOL_RADPS:
            done = True
        if tau > t_prep + t_tt + 3.0 * t_sa:
            done = True
        if t_req <= 0.0 and v_new * i_f / r < OPEN_FRACTION * p[P_W_IDLE]:
            # braked below idle even in the gear shifted from (a stop within the shift): the
            # shift is abandoned and the clutches open; locking the target gear onto the
            # stopped wheels pulled the engine to 36-83 rpm and pushed the car off
            done = True
            aborted = True
        # every n-th step and the last one is logged (the shift's rows hold all its fuel)
        if k % n_log == 0 or done:
            # the off-going clutch is pressed until the torque has passed (preparation and
            # torque transfer), the on-coming one from the torque transfer on
            off_odd = g_from % 2 == 1
            c_off = 1.0 if phase < 2 else 0.0
            c_on = 1.0 if phase >= 1 else 0.0
            _fill_row(
                row, S[S_T], S[S_T] - t_last_log, v_des_end, v_new,
                g_from if phase < 2 else g_to, PH_SHIFT, w_e, t_e, w_em_mid, t_em, brake_used,
                S[S_SOC], fuel, lam, t_req, t_on, c_off if off_odd else c_on,
                c_on if off_odd else c_off,
            )  # fmt: skip
            t_last_log = S[S_T]
            ntr = _log(TR, ntr, row, A)
    if aborted:
        # both clutches open, the engine returns to idle (its kinetic energy difference is an
        # engine loss), the gearbox stays in the gear shifted from
        S[S_GEAR] = g_from
        _engine_to_idle(S, A, p)
        _amend_last_row(TR, ntr, S, A)
    else:
        # lock the on-coming clutch (any residual slip: momentum exchange, heat to the shift)
        before = A[A_L_CL1] + A[A_L_CL2]
        S[S_GEAR] = g_from
        dummy = np.zeros((1, N_SH))
        _impulsive_sync(S, A, p, g_to, dummy, 1)
        _amend_last_row(TR, ntr, S, A)
        A[A_N_SHIFT] -= 1.0
        extra = A[A_L_CL1] + A[A_L_CL2] - before
        A[A_HEAT_SHIFT] -= extra
        heat += extra
    A[A_HEAT_SHIFT] += heat
    A[A_N_SHIFT] += 1.0
    A[A_T_FINE] += S[S_T] - t0
    if nsh < SH.shape[0]:
        SH[nsh, 0] = t0
        SH[nsh, 1] = g_from
        SH[nsh, 2] = g_to
        SH[nsh, 3] = 1.0 if g_to % 2 == 1 else 2.0
        SH[nsh, 4] = heat
        SH[nsh, 5] = 1.0
        nsh += 1
    S[S_TICE] = 0.0 if aborted else t_e
    # the motor torque the shift ended with (cut when braking, unloaded in a resync, current-
    # or ratio-limited) is the previous torque of the next decision (C5)
    S[S_TEM] = t_em
    S[S_TGEAR] = 0.0
    S[S_MODE] = MODE_OPEN if aborted else MODE_LOCKED
    return ntr, nsh


# ---------------------------------------------------------------- Python front door
def _aecms(opt: CycleOptions) -> bool:
    """The run is under the A-ECMS (hybrid mode, adaptive strategy)."""
    return opt.mode == "hybrid" and opt.strategy == "a-ecms"


@dataclass(frozen=True)
class CycleOptions:
    """Settings of a cycle run (defaults are the documented calibration).

    Attributes
    ----------
    mode : str
        ``hybrid`` or ``conventional`` (motor off).
    strategy : str
        ``a-ecms`` (adaptive equivalence factor, Eq. 4.44) or ``ecms`` (constant).
    dt_coarse_s, dt_fine_s : float
        Step of the coarse (locked) phase and of the slipping phases [s].
    lambda0 : float
        Base equivalence factor λ0 [-].
    kp_lambda, ki_lambda : float
        A-ECMS PI gains on the SOC deviation [-], [1/s].
    kp_bw, ki_bw : float
        Backward-model PI gains (Eq. 4.39) [1/s], [1/s^2].
    tau_lp_s : float
        Low-pass time constant of the correction acceleration [s].
    driveoff_app_pct : float or None
        Fixed APP for every drive-off; ``None`` derives it from the cycle.
    driveoff_em : bool
        Electric support during drive-offs (only in hybrid mode).
    clutch_health : float or None
        Health state E/E_life of the clutch for the CoF (:mod:`driveoff_sim.clutch_life`);
        ``None`` uses the vehicle's fresh-clutch CoF map.
    soc_start_pct : float or None
        Initial SOC [%]; ``None`` uses the vehicle file (50 %).
    soc_target_pct : float or None
        SOC target of Eqs. 4.43/4.45 [%] (``None``: the vehicle file, 50 %); the shooting
        method of the A-ECMS iterates on it.
    recuperation_anticipation : float
        A-ECMS only: weight w of the SOC-reference offset. While moving, the reference of
        Eqs. 4.43/4.45 is lowered by w times the energy the next stop is expected to
        recuperate (:func:`expected_recuperation_J`) — our extension, so that the SOC comes
        back to its target when the car stops. 0 = the plain Eq. 4.45.
    recuperation_cap_pct : float
        Upper limit of that offset [percentage points]. The defaults w = 0.92 and 10.2 pp were
        calibrated once on WLTC 3b (end SOC without shooting, SOC excursion); with the
        engine map's light-load loss on (``[ice] light_load_loss = 0.3``) 9.2 pp ends
        WLTC 3b charge-neutral.
    regen_decel_mps2, regen_efficiency : float
        Deceleration [m/s^2] and wheel-to-battery efficiency [-] of that expectation.
    em_drive : bool
        Allow electric driving with the engine decoupled and idling above the
        first-gear lock-up speed (hybrid only).
    p2_traction : float
        Weight of the traction-power error C2 in the cycle [-] (the drive-off file value
        is for the drive-off; in the cycle a shortfall must cost more than its fuel).
    em_candidates : int
        Size of the EM-torque candidate grid of the coarse-phase EMS [-]. The drive-off
        EMS keeps the vehicle file's ``[controller] em_candidates`` (17), as the drive-off
        simulator does, so that a cycle's drive-offs are those of ``driveoff``.
    start_stop : bool
        Switch the engine off at stops of the cycle that last :data:`START_STOP_MIN_OFF_S`
        beyond the step (standstill charging keeps it running) and restart it one coarse
        step before the cycle moves, at the fuel of :func:`_restart_fuel_g`; ``False``: the
        engine idles at stops.
    electric_launch : bool
        With ``start_stop`` (ignored in conventional mode and without drive-off EM): the
        engine stays off into a drive-off while the EM alone drives it and is restarted (to
        idle, at the same restart fuel) when the EMS first asks for engine torque or first
        gear could lock; ``False`` (default): restarted one step before every drive-off, so
        that the engine idles through the drive-off's electric part.
    overrun_charging : bool
        Hybrid only. ``False`` (default): with a negative wheel request (overrun: coasting
        or braking) the coupled engine gives no positive torque. It is fuel-cut at drag, or
        fuelled only to lessen its drag, and the motor alone recharges by recuperating.
        ``True``: the EMS of the coarse phase and of the braking split within upshifts may
        also run the engine above zero torque in overrun, to charge the battery through the
        generating motor (the plain extended-ECMS cost of Eqs. 4.46–4.51, as every run had it
        before this option); that charge is booked in proportion to the braking and the
        engine power as recuperation and ICE charging (:func:`_regen_share`).
    """

    mode: str = "hybrid"
    strategy: str = "a-ecms"
    dt_coarse_s: float = 0.5
    dt_fine_s: float = 0.001
    lambda0: float = 2.2
    kp_lambda: float = 40.0
    ki_lambda: float = 0.05
    kp_bw: float = 0.6
    ki_bw: float = 0.05
    tau_lp_s: float = 0.3
    toa_dmin_m: float = 0.05
    toa_max_mps2: float = 1.0
    w_min_drive_rpm: float = 1100.0
    w_max_shift_rpm: float = 4500.0
    w_brake_min_rpm: float = 1000.0
    watchdog_s: float = WATCHDOG_S
    prep_s: float = PREP_S
    torque_transfer_s: float = TORQUE_TRANSFER_S
    speed_adjust_s: float = SPEED_ADJUST_S
    driveoff_app_pct: float | None = None
    driveoff_em: bool = True
    clutch_health: float | None = None
    soc_start_pct: float | None = None
    log_every_fine: int = 20
    em_candidates: int = 41
    p2_traction: float = 20.0
    recuperation_anticipation: float = 0.92
    recuperation_cap_pct: float = 10.2
    soc_target_pct: float | None = None
    regen_decel_mps2: float = 1.0
    regen_efficiency: float = 0.8
    em_drive: bool = True
    start_stop: bool = False
    electric_launch: bool = False
    overrun_charging: bool = False

    def validate(self, names: dict[str, str] | None = None) -> None:
        """Raise :class:`PsychodriveError` for an invalid option.

        Parameters
        ----------
        names : dict, optional
            How to name a field in the message (e.g. ``{"dt_fine_s": "--dt-fine"}`` for a
            command-line option); default: the field name.
        """
        nm = dict(names or {})

        def name(key: str) -> str:
            return nm.get(key, key)

        if self.mode not in ("hybrid", "conventional"):
            raise PsychodriveError(
                f"--mode: expected 'hybrid' or 'conventional', got {self.mode!r}"
            )
        if self.strategy not in ("a-ecms", "ecms"):
            raise PsychodriveError(
                f"--strategy: expected 'a-ecms' or 'ecms', got {self.strategy!r}"
            )
        if not (0.01 <= self.dt_coarse_s <= 1.0):
            raise PsychodriveError(
                f"{name('dt_coarse_s')}: expected 0.01..1 s, got {self.dt_coarse_s}"
            )
        if not (1e-4 <= self.dt_fine_s <= 0.01):
            raise PsychodriveError(
                f"{name('dt_fine_s')}: expected 0.0001..0.01 s (0.1..10 ms), got {self.dt_fine_s} s"
            )
        if self.driveoff_app_pct is not None and not (1.0 <= self.driveoff_app_pct <= 100.0):
            raise PsychodriveError(
                f"{name('driveoff_app_pct')}: expected 1 <= APP <= 100 % (the drive-off maps start at 1 %), got {self.driveoff_app_pct}"
            )
        if self.clutch_health is not None and not (0.0 <= self.clutch_health <= 1.2):
            raise PsychodriveError(
                f"{name('clutch_health')}: expected 0..1.2 (E/E_life), got {self.clutch_health}"
            )
        if self.soc_start_pct is not None and not (0.0 < self.soc_start_pct < 100.0):
            # the vehicle's own SOC window is checked by simulate() (a fixed 30..70 % here
            # refused a default inside a 40..90 % window, review)
            raise PsychodriveError(
                f"{name('soc_start_pct')}: expected a SOC in (0, 100) %, got {self.soc_start_pct}"
            )
        if not (0.2 <= self.lambda0 <= 12.0):  # the shooting's bracket of lambda0
            raise PsychodriveError(
                f"{name('lambda0')}: expected 0.2..12, got {number_text(self.lambda0)}"
            )
        if not (0.0 <= self.recuperation_cap_pct <= 50.0):
            raise PsychodriveError(
                f"{name('recuperation_cap_pct')}: expected 0..50 percentage points, got "
                f"{self.recuperation_cap_pct:g}"
            )
        if not (0.0 <= self.recuperation_anticipation <= 2.0):
            raise PsychodriveError(
                f"{name('recuperation_anticipation')}: expected a weight 0..2, got "
                f"{number_text(self.recuperation_anticipation)}"
            )
        if self.electric_launch and not self.start_stop:
            raise PsychodriveError(
                f"{name('electric_launch')}: needs {name('start_stop')} (the engine is off "
                "into a drive-off only where start-stop switched it off)"
            )


SUMMARY_KEYS = (
    "distance_m",
    "dv_aca_mps",
    "fuel_g",
    "fuel_l_per_100km",
    "soc_start_pct",
    "soc_end_pct",
    "soc_max_deviation_pct",
    "ice_mean_efficiency_pct",
    "em_mean_efficiency_pct",
    "shifts",
    "clutch_heat_J",
    "shooting_iterations",
    "compute_time_s",
)

#: Further summary keys a comparison run carries in ``summary.json`` (the page shows them).
COMPARISON_EXTRA_KEYS = (
    "soc_rms_deviation_pct",
    "battery_energy_share_of_fuel_pct",
    "clutch_heat_per_km_kJ",
    "overrun_charging",
    "drive_offs",
    "drive_offs_from_standstill",
    "max_speed_error_mps",
    "time_outside_2kmh_s",
    "max_engine_speed_rpm",
    "clutch1_max_temperature_C",
    "clutch2_max_temperature_C",
    "co2_g",
    "co2_g_per_km",
    "lambda0",
    "recuperation_anticipation",
    "recuperation_cap_pct",
    "mode",
    "strategy",
)

#: Molar masses of CO2 and carbon [g/mol]: a fuel of carbon mass fraction w burnt completely
#: emits ``w × 44.009/12.011`` g CO2 per g (w: the vehicle file's ``[ice]
#: fuel_carbon_mass_fraction``; the shipped E0 petrol's 0.866 gives 3.173 g/g, 2.36 kg/l).
M_CO2_G_PER_MOL = 44.009
M_C_G_PER_MOL = 12.011


def co2_per_fuel_g_per_g(vehicle: Vehicle) -> float:
    """Tank-to-wheel CO2 per gram of fuel burnt completely [g/g] (the vehicle file's
    carbon mass fraction × M_CO2/M_C)."""
    return vehicle.ice.fuel_carbon_mass_fraction * M_CO2_G_PER_MOL / M_C_G_PER_MOL


#: Half-width of the speed band of the WLTP speed-trace tolerance, ±2 km/h [m/s].
SPEED_BAND_MPS = 2.0 / 3.6
#: Margin beyond the SOC window before ``soc_outside_window_s`` counts a sample [pp]
#: (the last step before a cut may cross the edge by a little).
SOC_WINDOW_TOL_PP = 0.1
#: Operating modes of :func:`time_in_mode` (name, description).
MODES = (
    ("coupled", "engine coupled in a gear (driving, overrun or braking)"),
    ("drive_off", "drive-off phase (clutch slipping to lock-up)"),
    ("upshift", "power-on upshift (clutch slipping)"),
    ("decoupled_moving", "clutches open while moving (electric driving or coasting)"),
    ("idle_standstill", "standing with the engine idling"),
    ("standstill_charging", "standing, the engine charging the battery"),
    ("engine_off", "engine off by start-stop (standing; also coasting after an electric launch)"),
)


def time_in_mode(trace: pd.DataFrame) -> dict[str, float]:
    """Time of a cycle run in each operating mode of :data:`MODES` [s] (from the trace's
    ``phase`` and speed; the times add up to the simulated time: the cycle's duration, plus
    an upshift completed past its end)."""
    ph = trace.phase.to_numpy()
    moving = trace.v_mps.to_numpy() > STANDSTILL_MPS
    dt = trace.dt_s.to_numpy()
    masks = {
        "coupled": ph == PH_COARSE,
        "drive_off": ph == PH_LAUNCH,
        "upshift": ph == PH_SHIFT,
        "decoupled_moving": (ph == PH_DECOUPLED) & moving,
        "idle_standstill": (ph == PH_DECOUPLED) & ~moving,
        "standstill_charging": ph == PH_CHARGE,
        "engine_off": ph == PH_ENGINE_OFF,
    }
    return {k: float(dt[m].sum()) for k, m in masks.items()}


@dataclass
class CycleResult:
    """Outcome of :func:`simulate`."""

    summary: dict
    trace: pd.DataFrame
    shifts: pd.DataFrame
    driveoffs: pd.DataFrame
    energy: dict
    options: CycleOptions
    cycle: Cycle
    extra: dict = field(default_factory=dict)


def expected_recuperation_J(
    v_mps: np.ndarray, p: np.ndarray, decel_mps2: float, efficiency: float
) -> np.ndarray:
    """Battery energy a stop from speed v is expected to recuperate [J].

    Braking at a constant ``decel_mps2``: the road loads (rolling, aero) take their share,
    the rest is braking power, of which the motor takes at most its rated power; the
    battery receives ``efficiency`` of it. ``E(v) = η ∫ min((m a − F_road(u)) u, P_max) du / a``.
    """
    u = np.linspace(0.0, float(np.max(v_mps)), 2001)
    m = float(_m_vehicle(p))
    f_road = (p[P_ROLL_A] + p[P_ROLL_C] * u) * p[P_MASS] * G + 0.5 * p[P_RHO_AIR] * p[P_AREA] * p[
        P_CD
    ] * u * u
    p_brake = np.clip((m * decel_mps2 - f_road) * u, 0.0, p[P_P_EM_MAX])
    e = (
        np.concatenate([[0.0], np.cumsum(0.5 * (p_brake[1:] + p_brake[:-1]) * np.diff(u))])
        / decel_mps2
    )
    return efficiency * np.interp(v_mps, u, e)


def _cycle_params(opt: CycleOptions, p: np.ndarray, restart_fuel_g: float = 0.0) -> np.ndarray:
    cp = np.zeros(N_C + N_REC)
    cp[N_C:] = expected_recuperation_J(
        np.arange(N_REC, dtype=float), p, opt.regen_decel_mps2, opt.regen_efficiency
    )
    cp[C_DT] = opt.dt_coarse_s
    cp[C_DTF] = opt.dt_fine_s
    cp[C_KP_BW] = opt.kp_bw
    cp[C_KI_BW] = opt.ki_bw
    cp[C_TAU_LP] = opt.tau_lp_s
    cp[C_DMIN] = opt.toa_dmin_m
    cp[C_ATOA] = opt.toa_max_mps2
    cp[C_LAM0] = opt.lambda0
    cp[C_KP_LAM] = opt.kp_lambda
    cp[C_KI_LAM] = opt.ki_lambda
    cp[C_ADAPT] = 1.0 if opt.strategy == "a-ecms" else 0.0
    cp[C_W_MIN_DRIVE] = opt.w_min_drive_rpm * RPM
    cp[C_W_MAX_SHIFT] = opt.w_max_shift_rpm * RPM
    cp[C_W_BRAKE_MIN] = opt.w_brake_min_rpm * RPM
    cp[C_WATCHDOG] = opt.watchdog_s
    cp[C_PREP] = opt.prep_s
    cp[C_TT] = opt.torque_transfer_s
    cp[C_SA] = opt.speed_adjust_s
    cp[C_EM] = 1.0 if opt.mode == "hybrid" else 0.0
    cp[C_APP_FIX] = -1.0 if opt.driveoff_app_pct is None else opt.driveoff_app_pct
    cp[C_DO_EM] = 1.0 if opt.driveoff_em else 0.0
    cp[C_HEALTH] = -1.0 if opt.clutch_health is None else opt.clutch_health
    cp[C_LOG_EVERY] = max(int(round(opt.log_every_fine * 1e-3 / opt.dt_fine_s)), 1)
    cp[C_N_CAND] = opt.em_candidates
    cp[C_KE] = opt.recuperation_anticipation
    cp[C_KECAP] = opt.recuperation_cap_pct / 100.0
    cp[C_EMDRIVE] = 1.0 if opt.em_drive else 0.0
    # the nominal energy of the pack (it was Q x 48 V whatever the vehicle's voltage_V:
    # a 24 V pack's energy was doubled; vehicle-file review)
    cp[C_EBATT] = p[P_E_BATT_J]
    cp[C_START_STOP] = restart_fuel_g  # 0 without start-stop (simulate passes it)
    cp[C_EOFF_LAUNCH] = 1.0 if restart_fuel_g > 0.0 and _electric_launch(opt) else 0.0
    cp[C_OVERRUN_CHARGE] = 1.0 if opt.overrun_charging else 0.0
    return cp


def _electric_launch(opt: CycleOptions) -> bool:
    """The run launches with the engine off (``electric_launch`` in effect)."""
    return bool(opt.electric_launch and opt.start_stop and opt.mode == "hybrid" and opt.driveoff_em)


_SHIFT_MAP_CACHE: dict = {}
#: Vehicles whose maps and shift maps are kept (the most recently used).
_CACHE_SIZE = 16


def _cached(cache: dict, vehicle: Vehicle, key: tuple, build):
    """``build()`` for ``vehicle`` and ``key``, kept in ``cache``.

    The entry holds the vehicle itself and is used only for that very object: keyed by
    ``id(vehicle)`` alone, a vehicle freed after its run left its maps to the next vehicle
    that got the same id (a loop over two vehicle files ran the second with the first's
    parameters; review). Holding it keeps its id unique while cached; the oldest entries
    are dropped beyond :data:`_CACHE_SIZE`.
    """
    k = (id(vehicle), *key)
    hit = cache.get(k)
    if hit is not None and hit[0] is vehicle:
        cache[k] = cache.pop(k)  # most recently used last
        return hit[1]
    value = build()
    cache[k] = (vehicle, value)
    while len(cache) > _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return value


def _shift_map(vehicle: Vehicle, p, maps, moff, opt: CycleOptions):
    def build():
        vg = np.arange(0.0, 45.01, 0.5)
        ag = np.arange(-1.5, 2.51, 0.1)
        gm = build_shift_map(
            vg, ag, p, maps, moff, opt.w_min_drive_rpm * RPM, opt.w_max_shift_rpm * RPM
        )
        return (gm, vg, ag)

    return _cached(_SHIFT_MAP_CACHE, vehicle, (opt.w_min_drive_rpm, opt.w_max_shift_rpm), build)


_MAPS_CACHE: dict = {}


def _vehicle_arrays(vehicle: Vehicle, em_enabled: bool):
    def build():
        ms = build_maps(vehicle)
        return (pack_params(vehicle, em_enabled=em_enabled), ms.maps, ms.moff)

    return _cached(_MAPS_CACHE, vehicle, (em_enabled,), build)


def simulate(
    cycle: Cycle,
    vehicle: Vehicle | None = None,
    options: CycleOptions | None = None,
    start_state: dict | None = None,
) -> CycleResult:
    """Run a driving cycle with the hybrid forward/backward approach.

    Parameters
    ----------
    cycle : Cycle
        Driving cycle (:mod:`driveoff_sim.cycles`).
    vehicle : Vehicle, optional
        Vehicle parameters; default the shipped vehicle.
    options : CycleOptions, optional
        Mode, strategy, step sizes and calibration.
    start_state : dict, optional
        Continue from a state instead of the cycle start, e.g. the end of a drive-off
        simulated by :mod:`driveoff_sim.experiments`: keys ``time_s``, ``v_mps``,
        ``engine_speed_radps``, ``soc`` [-], ``distance_m``, ``gear`` (clutch locked).

    Returns
    -------
    CycleResult
        Summary (keys :data:`SUMMARY_KEYS` and more), trace, shift and drive-off tables,
        energy balance.
    """
    opt = options or CycleOptions()
    opt.validate()
    veh = vehicle or default_vehicle()
    t_wall = time.perf_counter()
    em = opt.mode == "hybrid"
    p, maps, moff = _vehicle_arrays(veh, em)
    p = p.copy()
    # traction shortfall must cost more than the fuel it saves (C2 weight, Eq. 4.47)
    p[P_P2] = opt.p2_traction
    if opt.soc_target_pct is not None:
        p[P_SOC_TARGET] = opt.soc_target_pct / 100.0
    if opt.soc_start_pct is not None:
        lo, hi = veh.battery.min_soc_pct, veh.battery.max_soc_pct
        if not lo <= opt.soc_start_pct <= hi:
            raise PsychodriveError(
                f"soc_start_pct: expected a SOC in the vehicle's window {lo:g}..{hi:g} % "
                f"([battery] min_soc_pct..max_soc_pct), got {opt.soc_start_pct:g}"
            )
        p_soc0 = opt.soc_start_pct / 100.0
    else:
        p_soc0 = veh.battery.initial_soc_pct / 100.0
    cp = _cycle_params(opt, p, _restart_fuel_g(veh) if opt.start_stop else 0.0)
    gm, vg, ag = _shift_map(veh, p, maps, moff, opt)
    ct = np.ascontiguousarray(cycle.time_s, dtype=float)
    cv = np.ascontiguousarray(cycle.speed_mps, dtype=float)
    # the vehicle file's road grade (a drive-off scenario key) adds to the cycle's grade
    cg = np.ascontiguousarray(cycle.grade_pct + veh.vehicle.road_grade_pct, dtype=float)
    if veh.vehicle.road_grade_pct != 0.0 and np.abs(cg).max() > 30.0:
        k = int(np.argmax(np.abs(cg)))
        raise PsychodriveError(
            f"road grade: the vehicle file's road_grade_pct = {veh.vehicle.road_grade_pct:g} % plus "
            f"the grade of cycle {cycle.source} reaches {cg[k]:.12g} % at t = {ct[k]:.12g} s "
            "(expected within ±30 %)"
        )
    t_end = float(ct[-1])
    S = np.zeros(N_S)
    A = np.zeros(N_A)
    S[S_SOC] = p_soc0
    S[S_GEAR] = 1.0
    S[S_MODE] = MODE_OPEN
    S[S_WE] = p[P_W_IDLE]
    S[S_V] = cv[0]
    S[S_LAM] = opt.lambda0
    n_rows = int(t_end / opt.dt_coarse_s) + int(t_end / (opt.log_every_fine * 1e-3)) // 2 + 2000
    TR = np.zeros((n_rows, N_TR))
    SH = np.zeros((2000, N_SH))
    DO = np.zeros((500, N_DO))
    ntr = nsh = ndo = 0
    pa, pb, pc = clutch_life.P_A, clutch_life.P_B, clutch_life.P_C
    if cv[0] > 0.0:
        # a cycle starting in motion starts locked in the gear the engine can run in, and
        # not in an even gear that would overspeed the motor riding on it (at 50 km/h 2nd
        # ran it at 12 099 rpm for 3.4 s against 12 000; review)
        g = 1
        while g < 7 and (
            cv[0] * _ratio(p, g) / p[P_R_DYN] > 0.6 * p[P_W_ICE_MAX]
            or (g % 2 == 0 and not _em_fits(g, cv[0], p))
        ):
            g += 1
        S[S_GEAR] = g
        w_e = cv[0] * _ratio(p, g) / p[P_R_DYN]
        S[S_MODE] = MODE_LOCKED if w_e > p[P_W_IDLE] else MODE_OPEN
        if S[S_MODE] == MODE_LOCKED:
            S[S_WE] = w_e
    r = p[P_R_DYN]
    if start_state is not None:
        S[S_T] = float(start_state["time_s"])
        S[S_V] = float(start_state["v_mps"])
        S[S_SOC] = float(start_state["soc"])
        S[S_X] = float(start_state.get("distance_m", 0.0))
        S[S_GEAR] = float(start_state.get("gear", 1))
        S[S_MODE] = MODE_LOCKED
        S[S_WE] = S[S_V] * p[P_I_1 + int(S[S_GEAR]) - 1] / r
        p_soc0 = S[S_SOC]
    x0 = S[S_X]
    ke0 = 0.5 * float(_m_vehicle(p)) * S[S_V] ** 2 + 0.5 * p[P_J_E] * S[S_WE] ** 2
    guard = 0
    rows_per_s_fine = 1.0 / (opt.log_every_fine * 1e-3)
    while S[S_T] < t_end - 1e-9:
        guard += 1
        if guard > 1_000_000:
            raise PsychodriveError("cycle simulation did not advance (internal event loop)")
        # the kernels write into fixed buffers: make room for the longest next phase (a
        # coarse phase to the end, or a drive-off of up to LAUNCH_MAX_S / an upshift logged
        # at the fine rate)
        left = max(t_end - S[S_T], 0.0)
        TR = _room(
            TR,
            ntr,
            int(left / opt.dt_coarse_s)
            + int((min(left, LAUNCH_MAX_S) + 5.0) * rows_per_s_fine)
            + 16,
        )
        SH = _room(SH, nsh, int(left / 1.0) + 16)
        DO = _room(DO, ndo, 4)
        ev, ntr, nsh = _coarse(
            S, A, TR, ntr, SH, nsh, ct, cv, cg, t_end, cp, p, maps, moff, gm, vg, ag
        )
        if not np.all(np.isfinite(S)):
            bad = [i for i in range(N_S) if not math.isfinite(S[i])]
            raise PsychodriveError(
                f"cycle simulation: state became non-finite at t = {S[S_T]:.3f} s (state index {bad})"
            )
        if ev == EV_END:
            break
        if ev == EV_LAUNCH:
            app = -1.0 if opt.driveoff_app_pct is None else float(opt.driveoff_app_pct)
            ntr, ndo = _launch(
                S,
                A,
                TR,
                ntr,
                DO,
                ndo,
                app,
                bool(opt.driveoff_em and em),
                ct,
                cv,
                cg,
                t_end,
                cp,
                p,
                maps,
                moff,
                pa,
                pb,
                pc,
            )
        elif ev == EV_UPSHIFT:
            ntr, nsh = _upshift(
                S, A, TR, ntr, SH, nsh, int(S[S_PENDING]), ct, cv, cg, cp, p, maps, moff, pa, pb, pc
            )
    compute_s = time.perf_counter() - t_wall
    t_start = float(start_state["time_s"]) if start_state is not None else float(ct[0])
    return _collect(
        cycle, opt, p, S, A, TR[:ntr], SH[:nsh], DO[:ndo], p_soc0, ke0, compute_s, t_start, x0, veh
    )


def _restart_fuel_g(vehicle: Vehicle) -> float:
    """Fuel of one start-stop restart [g]: the crankshaft spun up to idle at
    :data:`driveoff_sim.fuel.RESTART_ACCEL_RAD_S2` (thesis 5.1.2), kinetic energy plus drag
    work, at :data:`driveoff_sim.fuel.RESTART_EFFICIENCY` (the credit of
    ``fuel-improvement --start-stop`` uses the same)."""
    from driveoff_sim.fuel import restart_fuel_g

    return restart_fuel_g(vehicle.ice.idle_speed_rpm * RPM, vehicle)


def _room(buf: np.ndarray, used: int, need: int) -> np.ndarray:
    """``buf`` with at least ``need`` free rows after ``used`` (grown geometrically)."""
    if buf.shape[0] - used >= need:
        return buf
    grown = np.zeros((max(2 * buf.shape[0], used + need), buf.shape[1]))
    grown[:used] = buf[:used]
    return grown


def clutch_temperatures(trace: pd.DataFrame, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plate temperatures of C1 and C2 over a cycle trace [deg C] (Eq. 4.27, ours in cycles).

    The drive-off model's lumped thermal model (4.3.1: plate mass, oil flow, engaged and
    open convection areas of the vehicle file) fed with each clutch's friction heat between
    the trace rows and solved exactly per row (:func:`driveoff_sim.clutch.lumped_temperature`);
    both start at the oil temperature. C2 uses C1's plate data: Table 4.1 gives
    ``z r_m`` = 559 mm for the even and 555 mm for the odd clutch, so at equal radial
    width their plate packs have the same friction area and mass within 1 %. The
    temperature does not act back on the cycle (the CoF map does not depend on it).
    """
    return _plate_temperatures(
        trace.dt_s.to_numpy(dtype=float),
        *(
            (trace[f"clutch{k}_heat_J"].to_numpy(), trace[f"clutch{k}_engaged"].to_numpy())
            for k in (1, 2)
        ),
        p,
    )


def _plate_temperatures(
    dt: np.ndarray,
    c1: tuple[np.ndarray, np.ndarray],
    c2: tuple[np.ndarray, np.ndarray],
    p: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clutch_temperatures` on the columns: step sizes [s] and per clutch its
    (heat [J], engaged 0/1) per row."""
    from driveoff_sim import params as K
    from driveoff_sim.clutch import heat_transfer_coefficient, lumped_temperature

    alpha = heat_transfer_coefficient(
        p[K.P_OIL_FLOW_M3S],
        p[K.P_GROOVE_AREA],
        p[K.P_L_CHAR],
        p[K.P_NU_OIL],
        p[K.P_RHO_OIL],
        p[K.P_C_OIL],
        p[K.P_K_OIL],
    )
    args = (
        float(p[K.P_T_OIL_C]),
        float(p[K.P_T_OIL_C]),
        float(p[K.P_M_FRIC] * p[K.P_C_FRIC]),
        float(p[K.P_AREA_CONV_CLOSED]),
        float(p[K.P_AREA_CONV_OPEN]),
        float(alpha),
    )
    dt = np.asarray(dt, dtype=float)
    t1, t2 = (
        lumped_temperature(
            dt, np.asarray(heat, dtype=float), np.asarray(engaged, dtype=float), *args
        )
        for heat, engaged in (c1, c2)
    )
    return t1, t2


#: Longest window after a shift's start in which its clutch's peak temperature is sought [s]
#: (a power-on upshift slips for about 1 s; the window also ends at the next event).
EVENT_PEAK_WINDOW_S = 5.0


def _event_temperatures(trace: pd.DataFrame, shifts: pd.DataFrame, driveoffs: pd.DataFrame) -> None:
    """Peak plate temperature of each event's clutch (``max_temperature_C``, in place).

    A shift's window runs from its start to the next shift or drive-off (at most
    :data:`EVENT_PEAK_WINDOW_S`); a drive-off's (clutch C1) to its end plus 0.5 s. The plate
    is hottest where its friction heat stops, inside that window.
    """
    t = trace.time_s.to_numpy()
    # each clutch's temperatures with a -inf sentinel, so that a window ending at the last
    # row is a valid reduceat index
    temps = {
        k: np.append(trace[f"clutch{k}_temperature_C"].to_numpy(dtype=float), -np.inf)
        for k in (1, 2)
    }
    starts = np.sort(np.concatenate([shifts.time_s.to_numpy(), driveoffs.time_s.to_numpy()]))

    def peaks(clutch: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """max of clutch k's temperature over the rows a <= t <= b (at least one row),
        vectorised: one reduceat over interleaved window bounds per clutch."""
        i = np.searchsorted(t, a, side="left")
        j = np.searchsorted(t, b, side="right")
        j = np.maximum(j, np.minimum(i + 1, t.size))
        out = np.full(a.size, np.nan)
        for k in (1, 2):
            sel = (clutch == k) & (j > i)
            if sel.any():
                bounds = np.column_stack([i[sel], j[sel]]).ravel()
                out[sel] = np.maximum.reduceat(temps[k], bounds)[::2]
        return out

    ts = shifts.time_s.to_numpy(dtype=float)
    nxt = np.append(starts, np.inf)[np.searchsorted(starts, ts, side="right")]
    shifts["max_temperature_C"] = peaks(
        shifts.clutch.to_numpy(), ts, np.minimum(nxt, ts + EVENT_PEAK_WINDOW_S)
    )
    td = driveoffs.time_s.to_numpy(dtype=float)
    driveoffs["max_temperature_C"] = peaks(
        np.ones(td.size, dtype=int), td, td + driveoffs.duration_s.to_numpy(dtype=float) + 0.5
    )


#: Shift heats below this are the round-off of a shift without clutch load [J].
SHIFT_HEAT_ROUNDOFF_J = 1e-6


def _collect(
    cycle, opt, p, S, A, TR, SH, DO, soc0, ke0, compute_s, t_start, x0, veh
) -> CycleResult:
    # the frames are built once from their columns (int columns as ints; setting them
    # one by one on a built frame cost ~5 ms of a ~65 ms WLTC run)
    col = {name: TR[:, k] for k, name in enumerate(TRACE_COLUMNS)}
    for c in ("clutch1_engaged", "clutch2_engaged"):
        col[c] = col[c].astype(int)
    t1, t2 = _plate_temperatures(
        col["dt_s"],
        (col["clutch1_heat_J"], col["clutch1_engaged"]),
        (col["clutch2_heat_J"], col["clutch2_engaged"]),
        p,
    )
    col[TEMPERATURE_COLUMNS[0]] = t1
    col[TEMPERATURE_COLUMNS[1]] = t2
    if opt.mode != "hybrid":
        # no energy management without the motor: the λ the loop kept computing is not one
        # (a conventional trace showed the A-ECMS law of the shipped anticipation weight)
        col["equivalence_factor"] = np.full(len(col["time_s"]), np.nan)
    trace = pd.DataFrame(col)
    sh = {name: SH[:, k] for k, name in enumerate(SHIFT_COLUMNS)}
    for c in ("from_gear", "to_gear", "clutch", "phased"):
        sh[c] = sh[c].astype(int)
    # a shift the EM carried leaves round-off (1.5e-11 J): shown as such in upshifts.csv
    sh["heat_J"] = np.where(np.abs(sh["heat_J"]) < SHIFT_HEAT_ROUNDOFF_J, 0.0, sh["heat_J"])
    shifts = pd.DataFrame(sh)
    do = {name: DO[:, k] for k, name in enumerate(DO_COLUMNS)}
    for c in ("em_support", "pure_electric", "locked_up", "from_standstill"):
        do[c] = do[c].astype(int)
    driveoffs = pd.DataFrame(do)
    _event_temperatures(trace, shifts, driveoffs)
    ke_end = 0.5 * float(_m_vehicle(p)) * S[S_V] ** 2 + 0.5 * p[P_J_E] * S[S_WE] ** 2
    losses = {name: A[q] for name, q in zip(LOSS_NAMES, LOSS_ACCUMULATORS, strict=True)}
    e_in = A[A_E_FUEL] + A[A_E_CHEM]
    e_out = (ke_end - ke0) + sum(losses.values()) + A[A_E_GRADE]
    # the engine's kinetic energy at idle in the open state is part of ke
    residual_pct = 100.0 * (e_in - e_out) / max(abs(A[A_E_FUEL]) + abs(A[A_E_CHEM]), 1.0)
    energy = {
        "fuel_chemical_J": A[A_E_FUEL],
        "battery_chemical_J": A[A_E_CHEM],
        "kinetic_energy_change_J": ke_end - ke0,
        "grade_work_J": A[A_E_GRADE],
        **losses,
        "residual_J": e_in - e_out,
        "energy_balance_residual_pct": residual_pct,
        "battery_charge_recuperation_J": A[A_CHG_REGEN],
        "battery_charge_ice_J": A[A_CHG_ICE],
    }
    dist = S[S_X]
    fuel_g = A[A_FUEL_G]
    mot_in = A[A_E_MOT_IN] + A[A_W_GEN_IN]
    em_eff = 100.0 * (A[A_W_MOT_OUT] + A[A_E_GEN_OUT]) / mot_in if mot_in > 0 else float("nan")
    # mean ICE efficiency while it delivers positive torque (work / fuel energy of those steps);
    # idling and overrun are excluded (they have no useful work), see the README
    ice_eff = 100.0 * A[A_W_ICE_POS] / A[A_E_FUEL_POS] if A[A_E_FUEL_POS] > 0 else float("nan")
    ice_eff_all = 100.0 * A[A_W_ICE_POS] / A[A_E_FUEL] if A[A_E_FUEL] > 0 else float("nan")
    # an upshift under way at the cycle's end is completed past it (<= ~2 s): the error
    # integral then covers the simulated span, so it is averaged over that span
    duration = max(float(cycle.time_s[-1] - t_start), float(S[S_T] - t_start))
    dts = col["dt_s"]
    soc_dev = col["soc_pct"] - 100.0 * soc0
    err = np.abs(col["v_mps"] - col["v_des_mps"])
    w_max_rpm = float(p[P_W_ICE_MAX]) / RPM
    summary = {
        "cycle": cycle.name,
        "mode": opt.mode,
        # no energy management without the motor (review: the conventional comparison
        # carried "a-ecms" and lambda0 2.2)
        "strategy": opt.strategy if opt.mode == "hybrid" else None,
        "distance_m": dist - x0,
        "cycle_distance_m": cycle.distance_m,
        "dv_aca_mps": A[A_DVABS] / duration,
        "fuel_g": fuel_g,
        "fuel_l_per_100km": fuel_g / veh.ice.fuel_density_g_per_l / ((dist - x0) / 1e5)
        if dist - x0 > 0
        else float("nan"),
        # tank-to-wheel CO2 of the fuel burnt (complete combustion; the vehicle file's carbon)
        "co2_g": fuel_g * co2_per_fuel_g_per_g(veh),
        "co2_g_per_km": fuel_g * co2_per_fuel_g_per_g(veh) / ((dist - x0) / 1e3)
        if dist - x0 > 0
        else float("nan"),
        "soc_start_pct": 100.0 * soc0,
        "soc_end_pct": 100.0 * S[S_SOC],
        # deviation from the start SOC, over the logged samples (coarse steps, 20 ms in fine phases)
        "soc_max_deviation_pct": float(np.max(np.abs(soc_dev))) if len(trace) else 0.0,
        # the battery's net chemical energy against the fuel's (positive: discharged; a
        # SOC-neutral run keeps it within 0.5 %, see driveoff_sim.fuel.soc_tolerance_pp)
        "battery_energy_share_of_fuel_pct": 100.0 * A[A_E_CHEM] / A[A_E_FUEL]
        if A[A_E_FUEL] > 0
        else float("nan"),
        "soc_rms_deviation_pct": float(
            np.sqrt(np.sum(dts * soc_dev**2) / max(float(dts.sum()), 1e-9))
        )
        if len(trace)
        else 0.0,
        "ice_mean_efficiency_pct": ice_eff,
        "ice_efficiency_incl_idle_pct": ice_eff_all,
        "em_mean_efficiency_pct": em_eff,
        "shifts": int(A[A_N_SHIFT]),
        "decoupled_gear_changes": int(A[A_N_GEAR_DECOUPLED]),
        "clutch_heat_J": A[A_L_CL1] + A[A_L_CL2],
        "clutch_heat_per_km_kJ": (A[A_L_CL1] + A[A_L_CL2]) / max(dist - x0, 1.0),
        "clutch_heat_shifts_J": A[A_HEAT_SHIFT],
        "clutch_heat_driveoffs_J": A[A_HEAT_DRIVEOFF],
        "drive_offs": int(A[A_N_DRIVEOFF]),
        "drive_offs_from_standstill": int(driveoffs["from_standstill"].sum()),
        "shooting_iterations": 0,
        "lambda0": opt.lambda0 if opt.mode == "hybrid" else float("nan"),
        # the A-ECMS's recuperation anticipation (ours): weight and cap of the SOC offset
        "recuperation_anticipation": opt.recuperation_anticipation if _aecms(opt) else None,
        "recuperation_cap_pct": opt.recuperation_cap_pct if _aecms(opt) else None,
        "energy_balance_residual_pct": residual_pct,
        "fine_step_time_s": A[A_T_FINE],
        "compute_time_s": compute_s,
        "engine_fuel_in_electric_driveoffs_g": A[A_FUEL_ENGINE_ELEC_DO],
        "start_stop": bool(opt.start_stop),
        "electric_launch": _electric_launch(opt),
        "overrun_charging": bool(opt.overrun_charging and opt.mode == "hybrid"),
        "engine_restarts": int(A[A_N_RESTART]),
        "engine_off_s": A[A_T_ENGINE_OFF],
        "restart_fuel_g": A[A_FUEL_RESTART],
        # cycle following beyond the average: the largest speed error and the time outside
        # the ±2 km/h band of the WLTP speed tolerance (logged samples)
        "max_speed_error_mps": float(err.max()) if len(trace) else 0.0,
        "time_outside_2kmh_s": float(dts[err > SPEED_BAND_MPS].sum()),
        "max_engine_speed_rpm": float(col["engine_speed_rpm"].max()) if len(trace) else 0.0,
        # plate temperatures (lumped model of 4.3.1 fed with each clutch's heat; ours)
        "clutch1_max_temperature_C": float(t1.max()) if len(trace) else float(p[P_T_OIL_C]),
        "clutch2_max_temperature_C": float(t2.max()) if len(trace) else float(p[P_T_OIL_C]),
        "engine_overspeed_s": float(dts[col["engine_speed_rpm"] > w_max_rpm].sum()),
        "engine_max_speed_rpm": w_max_rpm,
        # the motor turns with an even driving gear: above its limit it gives no torque
        # (an odd gear leaves the even shaft in neutral where no even gear keeps it below)
        "max_em_speed_rpm": float(np.abs(col["em_speed_rpm"]).max()) if len(trace) else 0.0,
        "em_overspeed_s": float(
            dts[np.abs(col["em_speed_rpm"]) > float(p[P_W_EM_MAX]) / RPM * (1.0 + 1e-9)].sum()
        ),
        "em_max_speed_rpm": round(float(p[P_W_EM_MAX]) / RPM, 6),
        # the SOC window (the EMS keeps it; a very small battery leaves it through the
        # spinning motor's no-load loss and the last step before a cut)
        "soc_min_pct": float(col["soc_pct"].min()) if len(trace) else 100.0 * soc0,
        "soc_max_pct": float(col["soc_pct"].max()) if len(trace) else 100.0 * soc0,
        "soc_outside_window_s": float(
            dts[
                (col["soc_pct"] < veh.battery.min_soc_pct - SOC_WINDOW_TOL_PP)
                | (col["soc_pct"] > veh.battery.max_soc_pct + SOC_WINDOW_TOL_PP)
            ].sum()
        ),
        "time_in_mode_s": time_in_mode(trace),
        "dt_coarse_s": opt.dt_coarse_s,
        "dt_fine_s": opt.dt_fine_s,
        "clutch_health": opt.clutch_health,
        "fuel_density_g_per_l": veh.ice.fuel_density_g_per_l,
        "fuel_carbon_mass_fraction": veh.ice.fuel_carbon_mass_fraction,
        "co2_per_fuel_g_per_g": co2_per_fuel_g_per_g(veh),
    }
    return CycleResult(summary, trace, shifts, driveoffs, energy, opt, cycle)


# ---------------------------------------------------------------- figures (Figs. 4.20-4.24)
def _ice_efficiency_grid(vehicle: Vehicle):
    p, maps, moff = _vehicle_arrays(vehicle, True)
    n = np.linspace(800.0, 6000.0, 80)
    t = np.linspace(5.0, 349.0, 80)
    eff = np.full((t.size, n.size), np.nan)
    for j, nn in enumerate(n):
        w = nn * RPM
        t_full = interp1(maps, moff[M_FULL_LOAD], w)
        for i, tt in enumerate(t):
            if tt <= t_full:
                f = interp2(maps, moff[M_FUEL], w, tt)
                eff[i, j] = 100.0 * tt * w / (f * p[P_LHV]) if f > 0 else np.nan
    full = np.array([interp1(maps, moff[M_FULL_LOAD], nn * RPM) for nn in n])
    return n, t, eff, full


def plot_cycle_figures(results: dict, out_dir, vehicle: Vehicle | None = None) -> list:
    """Operating-point figures (Figs. 4.20–4.23), the SOC plot (Fig. 4.24) and the
    requested run's cycle following (``speed_and_gear.png``) and clutch plate temperatures
    (``clutch_temperature.png``; the requested run is the first of ``results``).

    Parameters
    ----------
    results : dict
        Label → :class:`CycleResult`; labels ``hybrid``, ``conventional``, ``ecms``,
        ``a-ecms`` are used when present.
    out_dir : path-like
        Output folder.
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    from psychodrive._io import atomic_write_bytes

    sns.set_theme(style="whitegrid")
    out = Path(out_dir)
    veh = vehicle or default_vehicle()
    written = []

    def save(fig, name):
        from driveoff_sim.params import stamped_png

        fig.tight_layout()
        # 110 dpi gave ~9 px text on the page
        atomic_write_bytes(out / name, stamped_png(fig, 150))
        written.append(out / name)

    from matplotlib.colors import ListedColormap

    # the time histograms start at a visible blue / red: the lightest cells of the plain
    # maps vanished against the yellow of the efficiency map
    blues = ListedColormap(plt.cm.Blues(np.linspace(0.35, 1.0, 256)))
    reds = ListedColormap(plt.cm.Reds(np.linspace(0.3, 1.0, 256)))
    n, t, eff, full = _ice_efficiency_grid(veh)
    for label, fname in (
        ("conventional", "ice_operating_points_conventional.png"),
        ("hybrid", "ice_operating_points_hybrid.png"),
    ):
        if label not in results:
            continue
        tr = results[label].trace
        on = tr[(tr.engine_torque_Nm > 0) & ~tr.phase.isin((PH_DECOUPLED, PH_ENGINE_OFF))]
        fig, ax = plt.subplots(figsize=(7, 5))
        cs = ax.contourf(n, t, eff, levels=np.arange(0, 40, 2.5), cmap="viridis", alpha=0.8)
        fig.colorbar(cs, ax=ax, label="ICE efficiency [%]")
        ax.plot(n, full, "k", lw=1.5)
        *_, img = ax.hist2d(
            on.engine_speed_rpm,
            on.engine_torque_Nm,
            bins=[40, 35],
            weights=on.dt_s,
            cmin=1.0,
            cmap=blues,
            alpha=0.9,
        )
        fig.colorbar(img, ax=ax, label="time at the operating point [s]", pad=0.04)
        neg = tr[(tr.engine_torque_Nm < 0) & ~tr.phase.isin((PH_DECOUPLED, PH_ENGINE_OFF))]
        ax.scatter(neg.engine_speed_rpm, neg.engine_torque_Nm, s=2, c="0.4", label="overrun (drag)")
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel("engine torque [N·m]")
        ax.set_ylim(-60, 360)
        ax.set_title(
            f"ICE operating points, {label} mode (Fig. {'4.20' if label == 'conventional' else '4.21'})"
        )
        ax.legend(loc="lower right", fontsize=8)  # upper right hid the full-load curve
        save(fig, fname)
    if "hybrid" in results and "conventional" in results:
        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        for label, color in (("conventional", "C0"), ("hybrid", "C3")):
            tr = results[label].trace
            on = tr[~tr.phase.isin((PH_DECOUPLED, PH_ENGINE_OFF))]
            # outlines, not translucent bars (their overlap was a third colour)
            ax[0].hist(
                on.engine_torque_Nm,
                bins=np.arange(-60, 360, 10),
                weights=on.dt_s,
                histtype="step",
                linewidth=1.6,
                color=color,
                label=label,
            )
            ax[1].hist(
                on.engine_speed_rpm,
                bins=np.arange(500, 5000, 100),
                weights=on.dt_s,
                histtype="step",
                linewidth=1.6,
                color=color,
                label=label,
            )
        ax[0].set_xlabel("engine torque [N·m]")
        ax[1].set_xlabel("engine speed [rpm]")
        for a in ax:
            a.set_ylabel("time [s]")
            a.legend()
        fig.suptitle("ICE operating-point distribution, hybrid vs conventional (Fig. 4.22)")
        save(fig, "ice_distribution_hybrid_vs_conventional.png")
    if "hybrid" in results:
        tr = results["hybrid"].trace
        # the motor idling (zero torque: standstill, EM off) is left out; it dominated the
        # colour scale and hid the driving and recuperation points
        act = tr[tr.em_torque_Nm.abs() > 0.05]
        fig, ax = plt.subplots(figsize=(7.5, 5))
        t_max = veh.em.max_torque_Nm
        if len(act):
            *_, img = ax.hist2d(
                act.em_speed_rpm,
                act.em_torque_Nm,
                bins=[np.linspace(0.0, 12000.0, 49), np.linspace(-1.1 * t_max, 1.1 * t_max, 27)],
                weights=act.dt_s,
                cmin=0.5,
                cmap=reds,
            )
            fig.colorbar(img, ax=ax, label="time at the operating point [s]", pad=0.01)
        w = np.linspace(1.0, 12000.0, 200)
        t_lim = np.minimum(t_max, veh.em.max_power_kW * 1e3 / (w * RPM))
        ax.plot(w, t_lim, "k", w, -t_lim, "k", lw=1.2)
        ax.set_ylim(-1.15 * t_max, 1.15 * t_max)
        ax.set_xlabel("EM speed [rpm]")
        ax.set_ylabel("EM torque [N·m]")
        ax.set_title("EM operating points, hybrid mode (Fig. 4.23; |T| < 0.05 N·m not shown)")
        save(fig, "em_operating_points.png")
    # the requested run's cycle following: desired and simulated speed, gear and phase
    main = next(iter(results.values()))
    tr = main.trace
    fig, ax = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True, height_ratios=(2, 1))
    ax[0].plot(tr.time_s, tr.v_des_mps * 3.6, color="0.55", lw=2.2, label="cycle")
    ax[0].plot(tr.time_s, tr.v_mps * 3.6, color="C3", lw=0.9, label="simulated")
    ax[0].set_ylabel("speed [km/h]")
    ax[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax[0].set_title(
        f"{main.cycle.name}: cycle following ({main.summary['mode']}, "
        f"Δv_ACA {main.summary['dv_aca_mps']:.3f} m/s)"
    )
    ax[1].step(tr.time_s, tr.gear, where="post", color="C0", lw=0.9)
    ax[1].set_yticks(range(0, 8))
    ax[1].set_ylabel("gear (0 open)")
    ax[1].set_xlabel("time [s]")
    save(fig, "speed_and_gear.png")
    # the requested run's clutch plate temperatures (ours: the drive-off thermal model)
    fig, ax = plt.subplots(figsize=(11, 3.6))
    for k, col in ((1, "C1"), (2, "C2")):
        name = f"clutch{k}_temperature_C"
        ax.plot(
            tr.time_s,
            tr[name],
            color=f"C{k - 1}",
            lw=0.9,
            label=f"{col} (max {tr[name].max():.1f} °C)",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("plate temperature [°C]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_title(f"{main.cycle.name}: clutch plate temperatures ({main.summary['mode']})")
    save(fig, "clutch_temperature.png")
    soc_runs = [(k, results[k]) for k in ("a-ecms", "ecms") if k in results]
    if soc_runs:  # (no SOC figure for a conventional run alone: its SOC does not move)
        fig, ax = plt.subplots(figsize=(9, 4))
        for k, res in soc_runs:
            tr = res.trace
            ax.plot(tr.time_s, tr.soc_pct, label=k.upper())
        ax.set_xlabel("time [s]")
        ax.set_ylabel("SOC [%]")
        ax.set_title(
            "SOC, ECMS vs A-ECMS (Fig. 4.24)"
            if len(soc_runs) > 1
            else f"SOC, {soc_runs[0][0].upper()} (Fig. 4.24)"
        )
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # off the traces
        save(fig, "soc_ecms_vs_a_ecms.png")
    return written
