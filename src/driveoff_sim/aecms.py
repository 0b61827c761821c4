"""Energy management: extended (A-)ECMS torque split (thesis 4.4.3, Eqs. 4.42–4.51).

Each control step the requested wheel torque is split between ICE and EM by
evaluating a discrete grid of EM-torque candidates; each EM candidate fixes the ICE
candidate (Eq. 4.46) and the cheapest combination of

``C = C1 + p2 C2 + p3 C3 + p4 C4``  (Eq. 4.47)

wins: C1 fuel power + penalised equivalent electric power (4.42, 4.43), C2 traction
power error when the ICE saturates (4.48), C3 hard constraints on speeds, torques and
battery current (4.49–4.50) and the SOC window (no discharging at SOC_min, no charging at
SOC_max; a motoring candidate while the friction brake holds is dominated and skipped),
C4 engine-torque jerk (4.51), and (our extension, off at weight 0) C5 the motor-torque change
against the previous step, a hysteresis between motor and engine. In the adaptive variant (A-ECMS) the equivalence factor
follows a PI law on the SOC deviation (4.44–4.45); plain ECMS keeps it constant.

Maps and parameters are the flat arrays of :mod:`driveoff_sim.maps` and
:func:`driveoff_sim.params.pack_params`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from driveoff_sim.battery import battery_current
from driveoff_sim.controller import soc_penalty
from driveoff_sim.maps import (
    M_DRAG,
    M_EM_LOSS,
    M_FUEL,
    M_FULL_LOAD,
    M_OCV,
    M_RBATT,
    interp2_at,
    locate_x,
)
from driveoff_sim.maps import interp1 as map_interp1
from driveoff_sim.maps import interp2 as map_interp2
from driveoff_sim.motor import em_dc_power, em_torque_limit, loss_covering_torque
from driveoff_sim.params import (
    P_BATT_TEMP_K,
    P_ECMS_AP,
    P_ETA_BATT,
    P_ETA_DCT,
    P_I_CHG_MAX,
    P_I_DIS_MAX,
    P_LHV,
    P_P2,
    P_P4,
    P_P5,
    P_Q_BATT_AS,
    P_R_DYN,
    P_SOC_MAX,
    P_SOC_MIN,
    P_SOC_TARGET,
    P_W_EM_MAX,
)

__all__ = [
    "penalty",
    "c1_cost",
    "equivalence_factor",
    "battery_current",
    "em_electric_power",
    "em_dc_power",
    "wheel_from_shaft",
    "shaft_from_wheel",
    "select_split",
]

#: Cost given to a candidate that violates a hard constraint (C3 = 1 times p3) [W].
INFEASIBLE_COST = 1.0e12


#: SOC penalty p(SOC) of Eq. 4.43: the drive-off controller's function
#: (:func:`driveoff_sim.controller.soc_penalty`), not a copy of it (the two copies were
#: floored at 0 one at a time).
penalty = soc_penalty


@nb.njit(cache=True)
def c1_cost(
    fuel_gps: float,
    h_fuel_J_per_g: float,
    p_soc: float,
    lam: float,
    p_em_W: float,
    eta_em: float,
    eta_batt: float,
) -> float:
    """Instantaneous equivalent cost C1 (Eq. 4.42) [W].

    ``ṁ_fuel H_u + p(SOC) λ P_EM / (η_EM η_batt)^sign(P_EM)``.
    """
    eta = eta_em * eta_batt
    if p_em_W >= 0.0:
        e = p_em_W / eta
    else:
        e = p_em_W * eta
    return fuel_gps * h_fuel_J_per_g + p_soc * lam * e


@nb.njit(cache=True)
def equivalence_factor(lam0: float, kp: float, ki: float, dsoc: float, int_dsoc: float) -> float:
    """A-ECMS equivalence factor λ = λ0 + k_P ΔSOC + k_I ΣΔSOC (Eqs. 4.44–4.45).

    ``dsoc`` = SOC_target − SOC [-]; ``int_dsoc`` is the running sum ΣΔSOC·Δt/1 s, which
    equals the thesis' plain sum at 1 s control steps and keeps k_I independent of the step.
    """
    return lam0 + kp * dsoc + ki * int_dsoc


@nb.njit(cache=True)
def em_electric_power(t_em: float, w_em: float, eta_em: float) -> float:
    """DC power of motor + inverter (Eq. 4.3 × V) [W]: motoring T ω / η, generating T ω η."""
    p = t_em * w_em
    if p >= 0.0:
        return p / eta_em
    return p * eta_em


@nb.njit(cache=True)
def wheel_from_shaft(t_shaft: float, ratio: float, eta: float) -> float:
    """Wheel torque from a shaft torque through a ratio with efficiency η (η on the power-flow side) [N·m]."""
    if t_shaft >= 0.0:
        return eta * ratio * t_shaft
    return ratio * t_shaft / eta


@nb.njit(cache=True)
def shaft_from_wheel(t_wheel: float, ratio: float, eta: float) -> float:
    """Inverse of :func:`wheel_from_shaft` [N·m]."""
    if t_wheel >= 0.0:
        return t_wheel / (eta * ratio)
    return t_wheel * eta / ratio


@nb.njit(cache=True)
def select_split(
    t_wh_req: float,
    v_des: float,
    i_gear: float,
    i_em_path: float,
    w_ice: float,
    w_em: float,
    soc: float,
    lam: float,
    t_ice_prev: float,
    em_enabled: bool,
    ice_connected: bool,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    n_cand: int,
    soc_target: float = -1.0,
    t_em_prev: float = 0.0,
    overrun_charge: bool = False,
    h_step: float = 0.0,
) -> tuple[float, float, float, float]:
    """Choose the ICE/EM torque pair of least extended-ECMS cost (Eqs. 4.46–4.51).

    Parameters
    ----------
    t_wh_req : float
        Requested wheel torque (both wheels) from the backward model [N·m].
    v_des : float
        Desired speed [m/s] (for C2, Eq. 4.48).
    i_gear, i_em_path : float
        Overall ratio engine→wheel in the engaged gear, and EM→wheel
        (``i_EM`` × ratio of the gear engaged on the even shaft) [-].
    w_ice, w_em : float
        Engine and motor speeds [rad/s].
    soc : float
        State of charge [-].
    lam : float
        Equivalence factor λ [-] (constant for ECMS, from :func:`equivalence_factor` for A-ECMS).
    t_ice_prev : float
        Engine torque of the previous control step [N·m] (C4).
    em_enabled : bool
        Motor available (``False`` = conventional operation).
    ice_connected : bool
        Engine coupled to the wheels (clutch locked in a gear).
    p, maps, moff : numpy.ndarray
        Parameter vector (:func:`driveoff_sim.params.pack_params`) and flat maps
        (:func:`driveoff_sim.maps.build_maps`).
    n_cand : int
        Number of EM torque candidates (plus "EM idle": zero torque, or at the SOC
        window's minimum the torque that generates the motor's own no-load loss,
        :func:`driveoff_sim.motor.loss_covering_torque`).
    soc_target : float
        SOC reference of the penalty (Eq. 4.43) [-]; negative = the vehicle's target.
    t_em_prev : float
        EM torque of the previous step [N·m]: C5 = ``|T_EM - T_EM(t-1)| w_EM``, the
        motor-torque change cost of our extension (weight ``[controller] p5_em_jerk``).
    overrun_charge : bool
        ``False`` (default): with a negative wheel request (``t_wh_req < 0``: overrun,
        i.e. coasting or braking) the coupled engine gives no positive torque. It is
        fuel-cut at drag, or fuelled between drag and zero where its drag alone would brake
        harder than asked, and the motor recuperates. ``True``: the plain cost may also run
        the engine above zero to charge the battery through the generating motor in overrun
        (load-point upshifting in overrun).
    h_step : float
        Length of the step the split is held for [s]; > 0: a candidate whose battery
        current would take the SOC across the window's edge within the step is skipped
        (a 10 Wh battery left its 30–70 % window for 17.5 % in one 0.5 s step, review);
        0: only the SOC at the step's start is checked.

    Returns
    -------
    tuple of float
        ``(T_ICE, T_EM, T_brake_wheel, cost)`` [N·m, N·m, N·m (≤ 0), W]. The wheel torque
        the drives cannot absorb while braking goes to the friction brake (no penalty);
        a traction shortfall is penalised by C2. In overrun the ICE is fuel-cut at its
        drag torque. Between drag and zero torque the engine is fuelled (map value).
    """
    eta_tr = p[P_ETA_DCT]
    eta_b = p[P_ETA_BATT]
    r_dyn = p[P_R_DYN]
    tgt = p[P_SOC_TARGET] if soc_target < 0.0 else soc_target
    p_soc = penalty(soc, tgt, p[P_SOC_MIN], p[P_SOC_MAX], p[P_ECMS_AP])
    em_ok = em_enabled and abs(w_em) <= p[P_W_EM_MAX]
    t_em_hi = em_torque_limit(maps, moff, w_em) if em_ok else 0.0
    if ice_connected:
        t_ice_hi = map_interp1(maps, moff[M_FULL_LOAD], w_ice)
        t_ice_lo = map_interp1(maps, moff[M_DRAG], w_ice)
    else:
        t_ice_hi = 0.0
        t_ice_lo = 0.0
    ocv = map_interp1(maps, moff[M_OCV], soc)
    r_b = map_interp2(maps, moff[M_RBATT], soc, p[P_BATT_TEMP_K])
    # the speeds are the same for every candidate: locate the map rows once
    i_f, w_f = locate_x(maps, moff[M_FUEL], w_ice)
    i_m, w_m = locate_x(maps, moff[M_EM_LOSS], abs(w_em))
    # "EM idle" is zero torque, but at the SOC window's minimum (or reaching it within the
    # step) the motor generates its own no-load loss instead of draining it from the battery
    # (decoupled, where that does not brake the car harder than asked)
    t_idle = 0.0
    if em_ok:
        p_idle = interp2_at(maps, moff[M_EM_LOSS], i_m, w_m, 0.0)
        if p_idle > 0.0:
            i_idle = battery_current(p_idle, ocv, r_b, eta_b)
            if soc - i_idle * max(h_step, 0.0) / p[P_Q_BATT_AS] < p[P_SOC_MIN] or (
                soc <= p[P_SOC_MIN]
            ):
                t_cover = loss_covering_torque(maps, moff, w_em, t_em_hi)
                if (
                    ice_connected
                    or wheel_from_shaft(t_cover, i_em_path, eta_tr) >= min(t_wh_req, 0.0) - 1e-9
                ):
                    t_idle = t_cover
    best_cost = 1e300
    best_ice = 0.0
    best_em = 0.0
    best_brake = 0.0
    n = n_cand if (em_ok and n_cand > 1) else 1
    # grid candidates, "EM idle", and (EM available) the exact candidate that meets the
    # request with the engine decoupled or fuel-cut at its drag torque (a grid step is
    # ~34 N m at the wheel; without it the brake took the overshoot of electric driving)
    n_extra = 1 if n > 1 else 0
    for k in range(n + 1 + n_extra):
        if k == n or n == 1:
            t_em = t_idle
        elif k == n + 1:
            rest_em = t_wh_req
            if ice_connected:
                rest_em = t_wh_req - wheel_from_shaft(t_ice_lo, i_gear, eta_tr)
            t_em = shaft_from_wheel(rest_em, i_em_path, eta_tr)
            t_em = min(max(t_em, -t_em_hi), t_em_hi)
        else:
            t_em = -t_em_hi + 2.0 * t_em_hi * k / (n - 1)
            if t_em == 0.0:
                t_em = t_idle  # the grid's middle (odd n) is "EM idle" too
        if t_em == 0.0 and t_wh_req > 0.0 and not ice_connected:
            # decoupled with traction asked, an idle motor is no split: the engine couples
            # (the car stood decoupled with no traction for the mode dwell, up to 1.5 s,
            # where the SOC window left the motor nothing to give; review)
            continue
        t_wh_em = wheel_from_shaft(t_em, i_em_path, eta_tr)
        rest = t_wh_req - t_wh_em
        brake = 0.0
        fuel = 0.0
        if ice_connected:
            t_ice = shaft_from_wheel(rest, i_gear, eta_tr)
            if k == n + 1 and abs(t_em) < t_em_hi:
                # the exact candidate puts the engine at its drag torque by construction:
                # fuel cut, no brake (not left to rounding around t_ice_lo)
                t_ice = t_ice_lo
            if t_ice <= t_ice_lo + 1e-9:
                t_ice = t_ice_lo
                brake = min(rest - wheel_from_shaft(t_ice, i_gear, eta_tr), 0.0)
                if brake > -1e-9:
                    brake = 0.0
            else:
                if t_ice > t_ice_hi:
                    t_ice = t_ice_hi
                # the table reaches zero on the drag line (clamped: a hair below it
                # between two speed rows)
                fuel = max(interp2_at(maps, moff[M_FUEL], i_f, w_f, t_ice), 0.0)
            if (
                t_ice > 0.0
                and t_wh_req < 0.0
                and not overrun_charge
                and (t_em != t_idle or t_idle == 0.0)
            ):
                # no engine charging in overrun (coasting or braking); the motor covering its
                # own loss at the SOC minimum is not charging (light coasting otherwise left
                # no split at all)
                continue
            t_wh_ice = wheel_from_shaft(t_ice, i_gear, eta_tr)
        else:
            if t_wh_em < min(t_wh_req, 0.0) - 1e-9:
                # decoupled, a generating motor would brake the car harder than asked (or
                # against a traction request): at λ = 3 λ0 the cost chose -1.9 N m with
                # +50 N m of traction asked, and -19 N m at λ = 9 (review)
                continue
            t_ice = 0.0
            t_wh_ice = 0.0
            if rest < -1e-9:
                brake = rest
        shortfall = t_wh_req - (t_wh_ice + t_wh_em + brake)
        p_dc = 0.0
        if em_ok:
            # the spinning motor's no-load loss (standby, iron, windage) is booked at zero
            # torque too, so it is part of every candidate's cost, as in the drive-off EMS
            p_dc = t_em * w_em + interp2_at(maps, moff[M_EM_LOSS], i_m, w_m, abs(t_em))
        if t_em != 0.0:
            i_b = battery_current(p_dc, ocv, r_b, eta_b)
            if i_b > p[P_I_DIS_MAX] or i_b < -p[P_I_CHG_MAX]:
                continue  # C3: hard constraint (Eq. 4.50)
            if (soc <= p[P_SOC_MIN] and p_dc > 0.0) or (soc >= p[P_SOC_MAX] and p_dc < 0.0):
                continue  # C3: SOC window (min/max SOC), as in the drive-off controller
            if h_step > 0.0:
                soc_end = soc - i_b * h_step / p[P_Q_BATT_AS]
                if (p_dc > 0.0 and soc_end < p[P_SOC_MIN]) or (
                    p_dc < 0.0 and soc_end > p[P_SOC_MAX]
                ):
                    continue  # C3 over the step: it would leave the window before the next
            if t_em > 0.0 and brake < 0.0:
                continue  # motoring against the friction brake is dominated
        e_el = p_dc / eta_b if p_dc >= 0.0 else p_dc * eta_b
        c1 = fuel * p[P_LHV] + p_soc * lam * e_el
        c2 = shortfall * v_des / r_dyn if shortfall > 0.0 else 0.0
        c4 = abs(t_ice - t_ice_prev) * w_ice
        c5 = abs(t_em - t_em_prev) * abs(w_em)
        cost = c1 + p[P_P2] * c2 + p[P_P4] * c4 + p[P_P5] * c5
        if cost < best_cost:
            best_cost = cost
            best_ice = t_ice
            best_em = t_em
            best_brake = brake
    if best_cost >= 1e300:
        best_cost = INFEASIBLE_COST
    return best_ice, best_em, best_brake, best_cost
