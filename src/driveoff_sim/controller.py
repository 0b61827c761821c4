"""Drive-off controller (thesis 4.4.1) and the extended ECMS cost (4.4.3, Eqs. 4.42-4.51).

Drive-off controller
--------------------
* Target engine speed (reconstructed map of Fig. 5.1): a step from idle to the
  APP-dependent plateau, then a ramp with the clutch output speed,
  ``w_des = max(w_plateau(APP) + k(APP) w_out, w_idle)``; lock-up follows where the
  output speed meets the target, ``w_out = w_plateau / (1 - k)``.
* Desired drive torque ``T_des(APP, w_ICE)`` from the torque map.
* Clutch torque by the P-law of Eq. (4.36),
  ``T_Cl,des = T_ICE,act - J_ICE dw_des/dt - k_P sat(w_des - w_ICE)`` with the speed error
  saturated at the 250 rpm EDT and a 500 N m/s rate limiter. The engine acceleration
  term is the *target* acceleration (feed-forward); with the measured acceleration the
  law turns into a pure integrator whose gain depends on the step size.

ECMS
----
The requested torque is split between the ICE and the EM by minimising
``C = C1 + p2 C2 + p3 C3 + p4 C4`` over a discrete candidate space: a grid of EM torques
(plus the "EM only" and "ICE only" operating modes of Eq. 4.46), each combined with the
ICE torques at which the cost changes slope along the ICE axis -- the torque completing
the request (C2 = 0), the previous torque (C4 = 0), zero, and the stationary points of
the cost between them (C4 is piecewise linear, C2 quadratic). As the fuel map is
near-linear (Willans) in torque, this reduced set finds the optimum of the full
ICE x EM grid up to the curvature of the fuel map, at a fraction of the cost (against a
150-400 point ICE grid on random operating points: within 0.2 % of the grid minimum in
99 % of the cases, at most 3.5 % above it). The equivalence factor is constant here;
the adaptive A-ECMS of Eq. (4.44) belongs to the cycle simulation.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from driveoff_sim.battery import battery_current, internal_resistance, open_circuit_voltage
from driveoff_sim.blocks import clip
from driveoff_sim.engine import drag_torque, fuel_flow, full_load_torque
from driveoff_sim.maps import (
    M_EM_LOSS,
    M_FUEL,
    M_PLATEAU,
    M_RAMP,
    M_TDES,
    interp1,
    interp2,
    interp2_at,
    locate_x,
)
from driveoff_sim.motor import current_limited_em_torque, em_dc_power, em_torque_limit
from driveoff_sim.params import (
    P_BATT_TEMP_K,
    P_ECMS_AP,
    P_ETA_BATT,
    P_I_CHG_MAX,
    P_I_DIS_MAX,
    P_I_EM,
    P_LHV,
    P_N_EM_CAND,
    P_P2,
    P_P3,
    P_P4,
    P_P5,
    P_R_DYN,
    P_SOC_MAX,
    P_SOC_MIN,
    P_SOC_TARGET,
    P_V_REF_MIN,
)

#: Power scale of the quadratic traction-power cost C2 = dP^2 / scale [W].
C2_POWER_SCALE_W = 1000.0

__all__ = [
    "C2_POWER_SCALE_W",
    "target_engine_speed",
    "desired_drive_torque",
    "clutch_torque_p_law",
    "soc_penalty",
    "ecms_cost",
    "ecms_split",
]


@nb.njit(cache=True)
def target_engine_speed(
    maps: np.ndarray, moff: np.ndarray, app: float, w_out: float, w_idle: float
) -> float:
    """Target engine speed of the drive-off controller [rad/s] (plateau + ramp, Fig. 5.1).

    Parameters
    ----------
    app : float
        Accelerator pedal position [%].
    w_out : float
        Clutch output plate speed [rad/s].
    w_idle : float
        Idle speed [rad/s] (target without pedal).
    """
    if app <= 0.0:
        return w_idle
    w = interp1(maps, moff[M_PLATEAU], app) + interp1(maps, moff[M_RAMP], app) * max(w_out, 0.0)
    return max(w, w_idle)


@nb.njit(cache=True)
def desired_drive_torque(maps: np.ndarray, moff: np.ndarray, app: float, w_ice: float) -> float:
    """Desired drive torque T_des(APP [%], w_ICE [rad/s]) of the drive-off map [N m] (Fig. 5.1)."""
    t = interp2(maps, moff[M_TDES], app, w_ice)
    return t if t > 0.0 else 0.0


@nb.njit(cache=True)
def clutch_torque_p_law(
    t_ice_act: float,
    j_ice: float,
    w_des_dot: float,
    w_des: float,
    w_ice: float,
    kp: float,
    dw_lim: float,
) -> float:
    """Desired clutch torque, Eq. (4.36) [N m] (before saturation and rate limit).

    ``T_ICE,act - J_ICE dw_des/dt - k_P sat(w_des - w_ICE, +-dw_lim)``; speeds [rad/s],
    ``kp`` [N m s/rad], ``dw_lim`` the EDT of the engine speed deviation [rad/s].
    """
    err = clip(w_des - w_ice, -dw_lim, dw_lim)
    return t_ice_act - j_ice * w_des_dot - kp * err


@nb.njit(cache=True)
def soc_penalty(soc: float, soc_target: float, soc_min: float, soc_max: float, a_p: float) -> float:
    """SOC penalty p(SOC), Eq. (4.43): 1 - ((SOC - SOC_t) / ((SOC_max - SOC_min)/2))^a_p [-].

    ``a_p`` should be an odd integer so that p < 1 above the target (discharging cheap)
    and p > 1 below it (electric energy expensive). p is floored at 0: with a target below
    the window's middle (the A-ECMS reference lowered for the recuperation expected ahead,
    or a ``[controller] target_soc_pct`` of 35 %) it turned negative inside the window, so
    a charge cost more than none and on a long descent the friction brake took the energy
    the motor could have recuperated (at 62.7 % SOC with a 70 % maximum, 3.9 MJ on 5 km at
    -8 %; physics review). The cycle EMS uses it as :data:`driveoff_sim.aecms.penalty`.
    """
    x = (soc - soc_target) / (0.5 * (soc_max - soc_min))
    s = 1.0 if x >= 0.0 else -1.0
    return max(1.0 - s * abs(x) ** a_p, 0.0)


@nb.njit(cache=True)
def ecms_cost(
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    t_ice: float,
    t_em: float,
    w_ice: float,
    w_em: float,
    t_wh_des: float,
    i_gear: float,
    i_even: float,
    v_ref: float,
    soc: float,
    t_ice_prev: float,
    lam: float,
    t_ice_max: float,
    t_em_max: float,
    t_em_prev: float = 0.0,
) -> float:
    """Extended ECMS cost C = C1 + p2 C2 + p3 C3 + p4 C4 + p5 C5 of one candidate (Eqs. 4.42-4.51) [W].

    * C1 (4.42): fuel power ``m_fuel h_fuel`` plus the SOC-penalised (4.43) equivalent
      electric power ``p(SOC) lambda P_DC / eta_batt^sign`` (P_DC includes the EM losses).
    * C2 (4.48): squared traction power error ``dP^2 / 1 kW`` with
      ``dP = (T_wh,des - T_ICE i_gear - T_EM i_even i_EM) v / r`` (Eq. 4.48 is signed; the
      square makes large torque deficits dear and small ones cheap).
    * C3 (4.49-4.50): 1 when a limit is violated (torques, battery current, SOC window).
    * C4 (4.51): engine torque jerk ``|T_ICE - T_ICE(t-1)| w_ICE``.
    * C5 (ours, not in the thesis): motor torque change ``|T_EM - T_EM(t-1)| w_EM``, a
      hysteresis between motor and engine (``t_em_prev`` = the previous decision).
    """
    i_em = p[P_I_EM]
    eta_b = p[P_ETA_BATT]
    p_dc = em_dc_power(maps, moff, w_em, t_em)
    p_chem = p_dc / eta_b if p_dc >= 0.0 else p_dc * eta_b
    pen = soc_penalty(soc, p[P_SOC_TARGET], p[P_SOC_MIN], p[P_SOC_MAX], p[P_ECMS_AP])
    c1 = fuel_flow(maps, moff, w_ice, t_ice) * p[P_LHV] + pen * lam * p_chem
    dp = (t_wh_des - t_ice * i_gear - t_em * i_even * i_em) * v_ref / p[P_R_DYN]
    c2 = dp * dp / C2_POWER_SCALE_W
    c3 = 0.0
    v_oc = open_circuit_voltage(maps, moff, soc)
    # the plant's current (Eqs. 4.4-4.5 with the internal resistance): P/V_oc passed 342 A
    # where the battery gave 425 A against the 350 A limit (physics review)
    cur = battery_current(p_dc, v_oc, internal_resistance(maps, moff, soc, p[P_BATT_TEMP_K]), eta_b)
    if cur > p[P_I_DIS_MAX] or cur < -p[P_I_CHG_MAX]:
        c3 = 1.0
    if abs(t_em) > t_em_max + 1e-9 or t_ice > t_ice_max + 1e-9:
        c3 = 1.0
    if (soc <= p[P_SOC_MIN] and p_dc > 0.0) or (soc >= p[P_SOC_MAX] and p_dc < 0.0):
        c3 = 1.0
    c4 = abs(t_ice - t_ice_prev) * w_ice
    c5 = abs(t_em - t_em_prev) * abs(w_em)
    return c1 + p[P_P2] * c2 + p[P_P3] * c3 + p[P_P4] * c4 + p[P_P5] * c5


@nb.njit(cache=True, inline="always")
def _fuel_at(
    maps: np.ndarray, moff: np.ndarray, fi: int, fw: float, t_drag: float, t: float
) -> float:
    """:func:`driveoff_sim.engine.fuel_flow` with the engine-speed row already located."""
    if t <= t_drag:
        return 0.0
    f = interp2_at(maps, moff[M_FUEL], fi, fw, t)
    return f if f > 0.0 else 0.0


@nb.njit(cache=True)
def ecms_split(
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    t_req: float,
    w_ice: float,
    w_wheel: float,
    v: float,
    soc: float,
    t_ice_prev: float,
    i_gear: float,
    i_even: float,
    lam: float,
    t_ice_min: float = 0.0,
    t_em_prev: float = 0.0,
) -> tuple[float, float]:
    """Torque split (T_ICE, T_EM) minimising :func:`ecms_cost` over the candidate grid [N m].

    Parameters
    ----------
    t_req : float
        Requested drive torque at the crankshaft/clutch [N m] (Eq. 4.46 in ICE units).
    w_ice, w_wheel : float
        Engine and wheel speed [rad/s].
    v : float
        Vehicle speed [m/s]: the reference speed of the traction power error C2 (Eq. 4.48
        uses the desired speed, which in the drive-off is the actual one), floored at
        ``[controller] ecms_min_reference_speed_mps``. Near standstill a missing torque
        costs little traction power, so the ECMS starts with the cheap EM and adds the
        ICE (whose fuel burns partly in the slipping clutch) once the car is rolling.
    soc : float
        State of charge [-].
    t_ice_prev : float
        ICE torque of the previous step [N m] (C4).
    i_gear, i_even : float
        Ratios (incl. final drive) of the gear on the driving clutch and of the even
        gear carrying the EM.
    lam : float
        Equivalence factor [-].
    t_ice_min : float
        Smallest ICE share a slipping clutch can control [N m]: shares in
        ``(0, t_ice_min)`` violate C3 (0 while the clutch is closed).
    t_em_prev : float
        EM torque of the previous decision [N m]: C5, the motor-torque change cost
        ``p5 |T_EM - T_EM(t-1)| w_EM`` (our extension; ``[controller] p5_em_jerk``).

    Returns
    -------
    tuple of float
        ICE torque share and EM torque.
    """
    i_em = p[P_I_EM]
    w_em = i_em * i_even * w_wheel
    t_em_max = em_torque_limit(maps, moff, w_em)
    t_ice_max = full_load_torque(maps, moff, w_ice)
    ratio = i_em * i_even / i_gear
    t_wh_des = t_req * i_gear
    v_ref = max(abs(v), p[P_V_REF_MIN])
    n = int(p[P_N_EM_CAND])
    r = p[P_R_DYN]
    lhv = p[P_LHV]
    eta_b = p[P_ETA_BATT]
    p2 = p[P_P2]
    p4 = p[P_P4]
    p5w = p[P_P5] * abs(w_em)
    # candidate-independent parts of the cost (hoisted out of the loops)
    pen = soc_penalty(soc, p[P_SOC_TARGET], p[P_SOC_MIN], p[P_SOC_MAX], p[P_ECMS_AP])
    v_oc = open_circuit_voltage(maps, moff, soc)
    r_b = internal_resistance(maps, moff, soc, p[P_BATT_TEMP_K])
    # the engine and motor speeds are fixed within one decision: locate them once
    t_drag = drag_torque(maps, moff, w_ice)
    fi, fw = locate_x(maps, moff[M_FUEL], w_ice)
    ei, ew = locate_x(maps, moff[M_EM_LOSS], abs(w_em))
    f_zero = _fuel_at(maps, moff, fi, fw, t_drag, 0.0)
    t_prev_c = clip(t_ice_prev, 0.0, t_ice_max)
    f_prev = _fuel_at(maps, moff, fi, fw, t_drag, t_prev_c)
    kk = i_gear * v_ref / r
    curv = 2.0 * p2 * kk * kk / C2_POWER_SCALE_W
    # the cost may leave part of the request to the motor near standstill (C2 is small
    # there), but never more than the motor can give: the delivered torque is at least the
    # request less the motor's feasible motoring torque (its limit within the discharge
    # current, none at the SOC minimum). A motor that cannot help left the engine at the
    # ~5 N m C4 held while the request was 20.5 N m, and the hybrid at 30 % SOC (or with a
    # 1 N m motor) did not lock up at 10-20 % APP where the car without it did (review)
    em_cap = 0.0
    if soc > p[P_SOC_MIN] and t_em_max > 0.0:
        em_cap = current_limited_em_torque(
            maps, moff, t_em_max, w_em, v_oc, r_b, eta_b, p[P_I_DIS_MAX], p[P_I_CHG_MAX]
        )
    t_deliver_min = t_req - em_cap * ratio
    best = np.inf
    best_ice = t_req
    best_em = 0.0
    for k in range(n + 2):
        if k < n:
            t_em = -t_em_max + 2.0 * t_em_max * k / (n - 1)
        elif k == n:
            t_em = clip(t_req / ratio, -t_em_max, t_em_max)  # EM only (4.46)
        else:
            t_em = 0.0  # ICE only
        # EM part of C1 and C3
        p_dc = t_em * w_em + interp2_at(maps, moff[M_EM_LOSS], ei, ew, abs(t_em))  # em_dc_power
        p_chem = p_dc / eta_b if p_dc >= 0.0 else p_dc * eta_b
        c_em = pen * lam * p_chem + p5w * abs(t_em - t_em_prev)
        cur = battery_current(p_dc, v_oc, r_b, eta_b)
        if (
            cur > p[P_I_DIS_MAX]
            or cur < -p[P_I_CHG_MAX]
            or (t_em != 0.0 and soc <= p[P_SOC_MIN] and p_dc > 0.0)
            or (t_em != 0.0 and soc >= p[P_SOC_MAX] and p_dc < 0.0)
        ):
            # C3; the idle motor's no-load loss at zero torque is not a discharge the EMS
            # chooses (counted as one, every candidate paid p3 at the SOC minimum, so the
            # motor motored on at 29.9 % while the engine stayed at ~1.7 N m; review)
            c_em += p[P_P3]
        t_rem = clip(t_req - t_em * ratio, 0.0, t_ice_max)
        f_rem = _fuel_at(maps, moff, fi, fw, t_drag, t_rem)
        s_fuel = (f_rem - f_zero) * lhv / t_rem if t_rem > 0.0 else 0.0
        wh_rest = t_wh_des - t_em * i_even * i_em
        t_floor = clip(t_deliver_min - t_em * ratio, 0.0, t_rem)
        # ICE candidates for this EM torque: completing the request (C2 = 0), keeping the
        # last torque (C4 = 0), zero, the stationary points of C1 + p2 C2 + p4 C4 on
        # either side of the last torque (C2 is quadratic, C1 and C4 piecewise linear),
        # and the least torque that keeps the delivery floor
        for j in range(6):
            if j == 0:
                t_ice = t_rem
                f = f_rem
            elif j == 1:
                t_ice = t_prev_c
                f = f_prev
            elif j == 2:
                t_ice = 0.0
                f = f_zero
            elif j == 5:
                if t_floor <= 0.0:
                    continue
                t_ice = t_floor
                f = _fuel_at(maps, moff, fi, fw, t_drag, t_ice)
            else:
                if curv <= 0.0:
                    continue
                sg = 1.0 if j == 3 else -1.0
                t_ice = t_rem - (s_fuel + sg * p4 * w_ice) / curv
                if t_ice <= 0.0 or t_ice >= t_rem:
                    continue
                f = _fuel_at(maps, moff, fi, fw, t_drag, t_ice)
            if 0.0 < t_ice < t_ice_min:
                continue  # C3: below the controllable clutch torque
            if t_ice < t_floor - 1e-9:
                continue  # less than the request the motor cannot make up
            dp = (wh_rest - t_ice * i_gear) * v_ref / r
            c = (
                f * lhv
                + c_em
                + p2 * dp * dp / C2_POWER_SCALE_W
                + p4 * abs(t_ice - t_ice_prev) * w_ice
            )
            if c < best:
                best = c
                best_ice = t_ice
                best_em = t_em
    return best_ice, best_em
