"""Compiled integration kernel of the drive-off: state layout, one plant step, controller, loop.

State vector ``x`` (float64, length :data:`N_STATE`), indices ``X_*``:

=====================  ===============================================================
``X_T``                time [s]
``X_V``, ``X_POS``     vehicle speed [m/s], distance [m]
``X_WW``               front-axle (driven wheel) speed [rad/s]
``X_WE``               engine (crankshaft = C1 input plate) speed [rad/s]
``X_FTR``              dynamic traction force of the front axle (Eq. 4.21) [N]
``X_TICE``/``X_TEM``   actual engine / motor torque [N m]
``X_FCL``              actual actuator force of clutch C1 [N]
``X_TCL_DES``          rate-limited desired clutch torque (Eq. 4.36) [N m]
``X_LOCK``             1 when C1 sticks (Karnopp), else 0
``X_SOC``              state of charge [-]
``X_TSURF``            clutch friction-surface temperature [degC]
``X_VBATT``/``X_IBATT``  battery terminal voltage [V], current [A]
``X_ACC``              vehicle acceleration of the last step [m/s^2]
``X_TFRIC``            torque transmitted by C1 in the last step [N m]
``X_TICE_CMD`` ...     commands of the controller (ICE torque, EM torque, C1 force)
``X_SYNC``/``X_T_SYNC``  drive-off finished (lock-up or synchronisation) and its time
``X_E_*``/``X_L_*``    energy accumulators [J] (inputs and every loss, see below)
``X_TBOOST``           boosted part of the engine torque (turbo lag state) [N m]
``X_ALPHA``            clutch heat-transfer coefficient, computed on the first step from
                       the parameters and cached (set 0 after changing the oil flow) [W/(m^2 K)]
``X_SNAP_*``           energies and speeds at the end of the drive-off (:func:`mark_sync`)
``X_HOLD``             1 while the hill-start assist's brake holds the car (ours, opt-in)
=====================  ===============================================================

Allocate states with :func:`initial_state` (length :data:`N_STATE`): the compiled code
does not bounds-check, and indices are append-only across versions.

Energy accounting: all powers of a step are evaluated with the *mid-step* velocities,
which makes the discrete energy identity of every degree of freedom exact; the balance
``E_fuel + E_batt = dE_kin + sum(losses) + E_grade`` therefore closes to round-off and
checks that every loss path is accounted for (Fig. 5.8).

The plant step (:func:`plant_step`) knows nothing of the controller: it reads the
commands ``X_TICE_CMD``, ``X_TEM_CMD``, ``X_FCL_CMD`` from the state and advances the
physics by ``dt``. Clutch C1 carries the gear ``i_odd``; C2 is open; the EM drives the
even shaft with the preselected gear ``i_even`` (Eq. 4.14). :func:`driveoff_control`
is the drive-off controller + ECMS; :func:`run_driveoff` is the loop.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from driveoff_sim.battery import (
    battery_current,
    battery_voltage,
    internal_resistance,
    open_circuit_voltage,
    soc_step,
)
from driveoff_sim.blocks import clip, pt1_step, rate_limit, smooth_sign
from driveoff_sim.clutch import (
    cof,
    convective_heat_flow,
    friction_heat_flow,
    heat_transfer_coefficient,
    in_karnopp_band,
    lock_speed,
    slip_friction_torque,
    static_torque,
    surface_temperature_step,
)
from driveoff_sim.controller import (
    clutch_torque_p_law,
    desired_drive_torque,
    ecms_split,
    target_engine_speed,
)
from driveoff_sim.engine import (
    crankshaft_acceleration,
    fuel_flow,
    turbo_torque_step,
)
from driveoff_sim.maps import M_EMRATE, M_RAMP, M_TRATE, interp1
from driveoff_sim.motor import current_limited_em_torque, em_loss, em_torque_limit
from driveoff_sim.params import (
    P_AREA,
    P_AREA_CONV_CLOSED,
    P_AREA_CONV_OPEN,
    P_BATT_TEMP_K,
    P_C_FRIC,
    P_C_OIL,
    P_CD,
    P_CL_RATE,
    P_COG_H,
    P_D_CLU,
    P_D_CS,
    P_D_DIFF,
    P_DW_LIM,
    P_ECMS_LAMBDA,
    P_EM_ENABLED,
    P_ETA_ASR,
    P_ETA_BATT,
    P_ETA_DCT,
    P_GRADE_RAD,
    P_GROOVE_AREA,
    P_HILL_HOLD_S,
    P_I_CHG_MAX,
    P_I_DIS_MAX,
    P_I_EM,
    P_J_DIFF,
    P_J_E,
    P_J_EM,
    P_J_EVEN,
    P_J_ODD,
    P_J_WHEEL,
    P_K_OIL,
    P_KARNOPP_DW,
    P_KP_CL,
    P_KP_GOV,
    P_L_CHAR,
    P_L_RELAX,
    P_LF,
    P_LHV,
    P_LR,
    P_M_FRIC,
    P_MASS,
    P_MF_B,
    P_MF_C,
    P_MF_D,
    P_MF_E,
    P_MU_S,
    P_MU_VIS,
    P_NA_FRACTION,
    P_NU_OIL,
    P_OIL_FLOW_M3S,
    P_Q_BATT_AS,
    P_R_DYN,
    P_R_ODD,
    P_RHO_AIR,
    P_RHO_OIL,
    P_ROLL_A,
    P_ROLL_C,
    P_SLIP_STIFF,
    P_T_CL_MAX,
    P_T_CL_MIN,
    P_T_OIL_C,
    P_TAU_ASR,
    P_TAU_BOOST,
    P_TAU_EM,
    P_TAU_HYD,
    P_TAU_ICE,
    P_TS_ECMS,
    P_V_RELAX_MIN,
    P_W_IDLE,
    P_Z_ODD,
)
from driveoff_sim.tire import (
    asr_margin_velocity,
    asr_slip,
    magic_formula,
    relaxation_time_constant,
    rolling_coefficient,
    rolling_torque,
    traction_force_step,
    wheel_acceleration,
)
from driveoff_sim.transmission import dct_drag_torque, dct_output_torque, gearbox_input_power
from driveoff_sim.vehicle import (
    aero_force,
    front_axle_load,
    grade_force,
    rear_axle_load,
    vehicle_acceleration,
)

STATE_NAMES = (
    "t",
    "v",
    "pos",
    "ww",
    "we",
    "ftr",
    "tice",
    "tem",
    "fcl",
    "tcl_des",
    "lock",
    "soc",
    "tsurf",
    "vbatt",
    "ibatt",
    "acc",
    "tfric",
    "tice_cmd",
    "tem_cmd",
    "fcl_cmd",
    "sync",
    "t_sync",
    "next_ecms",
    "wdes",
    "treq",
    "mode",
    "tice_share",
    "fuel_g",
    "e_fuel",
    "e_batt",
    "l_engine",
    "l_crank",
    "l_clutch",
    "l_trans",
    "l_em",
    "l_batt",
    "l_tire",
    "l_roll",
    "l_aero",
    "e_grade",
    "q_out",
    "slip",
    "app",
    "pdc",
    "fuel_rate",
    "wdes_dot",
    "qin",
    "pbatt",
    "tboost",
    "alpha",
    "snap_e_fuel",
    "snap_e_batt",
    "snap_fuel_g",
    "snap_l_engine",
    "snap_l_crank",
    "snap_l_clutch",
    "snap_l_trans",
    "snap_l_em",
    "snap_l_batt",
    "snap_l_tire",
    "snap_l_roll",
    "snap_l_aero",
    "snap_e_grade",
    "snap_q_out",
    "snap_v",
    "snap_ww",
    "snap_we",
    "tem_ecms",
    "hold",
)
N_STATE = len(STATE_NAMES)
X_T = 0
X_V = 1
X_POS = 2
X_WW = 3
X_WE = 4
X_FTR = 5
X_TICE = 6
X_TEM = 7
X_FCL = 8
X_TCL_DES = 9
X_LOCK = 10
X_SOC = 11
X_TSURF = 12
X_VBATT = 13
X_IBATT = 14
X_ACC = 15
X_TFRIC = 16
X_TICE_CMD = 17
X_TEM_CMD = 18
X_FCL_CMD = 19
X_SYNC = 20
X_T_SYNC = 21
X_NEXT_ECMS = 22
X_WDES = 23
X_TREQ = 24
X_MODE = 25
X_TICE_SHARE = 26
X_FUEL_G = 27
X_E_FUEL = 28
X_E_BATT = 29
X_L_ENGINE = 30
X_L_CRANK = 31
X_L_CLUTCH = 32
X_L_TRANS = 33
X_L_EM = 34
X_L_BATT = 35
X_L_TIRE = 36
X_L_ROLL = 37
X_L_AERO = 38
X_E_GRADE = 39
X_Q_OUT = 40
X_SLIP = 41
X_APP = 42
X_PDC = 43
X_FUEL_RATE = 44
X_WDES_DOT = 45
X_QIN = 46
X_PBATT = 47
X_TBOOST = 48
X_ALPHA = 49
X_SNAP_E_FUEL = 50
X_SNAP_E_BATT = 51
X_SNAP_FUEL_G = 52
X_SNAP_L_ENGINE = 53
X_SNAP_L_CRANK = 54
X_SNAP_L_CLUTCH = 55
X_SNAP_L_TRANS = 56
X_SNAP_L_EM = 57
X_SNAP_L_BATT = 58
X_SNAP_L_TIRE = 59
X_SNAP_L_ROLL = 60
X_SNAP_L_AERO = 61
X_SNAP_E_GRADE = 62
X_SNAP_Q_OUT = 63
X_SNAP_V = 64
X_SNAP_WW = 65
X_SNAP_WE = 66
X_TEM_ECMS = 67
X_HOLD = 68

#: Loss accumulators, in the order of the energy-balance table.
LOSS_NAMES = (
    "l_engine",
    "l_crank",
    "l_clutch",
    "l_trans",
    "l_em",
    "l_batt",
    "l_tire",
    "l_roll",
    "l_aero",
)

TRACE_NAMES = (
    "time_s",
    "app_pct",
    "speed_mps",
    "acceleration_mps2",
    "engine_speed_rpm",
    "clutch_speed_rpm",
    "em_speed_rpm",
    "target_engine_speed_rpm",
    "engine_torque_Nm",
    "em_torque_Nm",
    "clutch_torque_Nm",
    "clutch_torque_demand_Nm",
    "clutch_temperature_C",
    "soc_pct",
    "fuel_flow_gps",
    "battery_power_W",
    "battery_current_A",
    "battery_voltage_V",
    "traction_force_N",
    "tire_slip",
    "clutch_locked",
    "mode",
    "clutch_heat_flow_W",
    "distance_m",
)
N_TRACE = len(TRACE_NAMES)

MODE_TRACTION = 0.0  # clutch slips and carries ICE torque
MODE_ELECTRIC = 1.0  # clutch open, EM drives, engine follows the target speed
MODE_LOCKED = 2.0  # drive-off finished, clutch closed

#: Actuator force below which the clutch counts as disengaged (no drag torque) [N].
F_DISENGAGED = 1.0

STATUS_OK = 0
STATUS_NONFINITE = 1

__all__ = [
    "STATE_NAMES",
    "N_STATE",
    "TRACE_NAMES",
    "N_TRACE",
    "LOSS_NAMES",
    "initial_state",
    "wheel_side_inertia",
    "effective_mass",
    "kinetic_energy",
    "plant_step",
    "driveoff_control",
    "run_driveoff",
    "record",
    "mark_sync",
    "SNAPSHOT_SOURCES",
] + [f"X_{_n.upper()}" for _n in STATE_NAMES]

RPM_PER_RADPS = 30.0 / math.pi


@nb.njit(cache=True)
def wheel_side_inertia(p: np.ndarray, i_odd: float, i_even: float) -> float:
    """Inertia of the driven-axle DOF [kg m^2]: 2 wheels, differential, both shafts, EM rotor."""
    i_em = p[P_I_EM]
    return (
        2.0 * p[P_J_WHEEL]
        + p[P_J_DIFF]
        + p[P_J_ODD] * i_odd * i_odd
        + p[P_J_EVEN] * i_even * i_even
        + p[P_J_EM] * (i_em * i_even) ** 2
    )


@nb.njit(cache=True)
def effective_mass(p: np.ndarray) -> float:
    """Vehicle mass plus the reduced inertia of the rear (non-driven) wheels [kg]."""
    r = p[P_R_DYN]
    return p[P_MASS] + 2.0 * p[P_J_WHEEL] / (r * r)


@nb.njit(cache=True)
def kinetic_energy(x: np.ndarray, p: np.ndarray, i_odd: float, i_even: float) -> float:
    """Kinetic energy of vehicle and rotating parts [J] (engine, driveline, wheels)."""
    jw = wheel_side_inertia(p, i_odd, i_even)
    return 0.5 * (effective_mass(p) * x[X_V] ** 2 + jw * x[X_WW] ** 2 + p[P_J_E] * x[X_WE] ** 2)


def initial_state(
    p: np.ndarray, maps: np.ndarray, moff: np.ndarray, soc: float | None = None
) -> np.ndarray:
    """State at standstill: engine idling, clutch open, oil-temperature clutch, SOC from the file."""
    from driveoff_sim.params import P_SOC0

    x = np.zeros(N_STATE)
    x[X_WE] = p[P_W_IDLE]
    x[X_SOC] = p[P_SOC0] if soc is None else soc
    x[X_TSURF] = p[P_T_OIL_C]
    x[X_T_SYNC] = -1.0
    x[X_VBATT] = float(open_circuit_voltage(maps, moff, x[X_SOC]))
    x[X_WDES] = p[P_W_IDLE]
    # idle torque balances the crankshaft damping
    x[X_TICE] = p[P_D_CS] * p[P_W_IDLE]
    x[X_TICE_CMD] = x[X_TICE]
    # hill-start assist ([controller] hill_hold_s > 0): the brake holds the car from the start
    x[X_HOLD] = 1.0 if p[P_HILL_HOLD_S] > 0.0 else 0.0
    return x


@nb.njit(cache=True)
def plant_step(
    x: np.ndarray,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    i_odd: float,
    i_even: float,
    dt: float,
) -> None:
    """Advance the plant by one step ``dt`` [s] in place (semi-implicit Euler).

    Uses the commands ``x[X_TICE_CMD]``, ``x[X_TEM_CMD]``, ``x[X_FCL_CMD]``; ``i_odd`` is the
    ratio (incl. final drive) of the gear on clutch C1, ``i_even`` that of the even gear
    the EM drives through. Updates speeds, torques, clutch state (Karnopp), tire force,
    battery, clutch temperature and all energy accumulators.
    """
    r = p[P_R_DYN]
    m = p[P_MASS]
    m_eff = effective_mass(p)
    je = p[P_J_E]
    d_cs = p[P_D_CS]
    eta = p[P_ETA_DCT]
    i_em = p[P_I_EM]
    jw = wheel_side_inertia(p, i_odd, i_even)
    r_m = p[P_R_ODD]
    z = p[P_Z_ODD]

    we = x[X_WE]
    ww = x[X_WW]
    v = x[X_V]
    w_em = i_em * i_even * ww

    # --- actuators ------------------------------------------------------------------
    t_ice, t_boost = turbo_torque_step(
        maps,
        moff,
        x[X_TICE],
        x[X_TBOOST],
        x[X_TICE_CMD],
        we,
        p[P_TAU_ICE],
        p[P_TAU_BOOST],
        p[P_NA_FRACTION],
        dt,
    )
    x[X_TBOOST] = t_boost
    if p[P_EM_ENABLED] > 0.5:
        tlim = em_torque_limit(maps, moff, w_em)
        t_em = clip(
            pt1_step(x[X_TEM], clip(x[X_TEM_CMD], -tlim, tlim), p[P_TAU_EM], dt), -tlim, tlim
        )
        t_em = current_limited_em_torque(
            maps,
            moff,
            t_em,
            w_em,
            open_circuit_voltage(maps, moff, x[X_SOC]),
            internal_resistance(maps, moff, x[X_SOC], p[P_BATT_TEMP_K]),
            p[P_ETA_BATT],
            p[P_I_DIS_MAX],
            p[P_I_CHG_MAX],
        )
    else:
        t_em = 0.0
    f_cl = pt1_step(x[X_FCL], x[X_FCL_CMD], p[P_TAU_HYD], dt)
    if f_cl < 0.0:
        f_cl = 0.0

    # --- road loads and tire ----------------------------------------------------------
    f_aero = aero_force(p[P_RHO_AIR], p[P_AREA], p[P_CD], v)
    f_grade = grade_force(m, p[P_GRADE_RAD])
    fz_f = 2.0 * front_axle_load(m, p[P_LF], p[P_LR], p[P_COG_H], p[P_GRADE_RAD], f_aero, x[X_ACC])
    fz_r = 2.0 * rear_axle_load(m, p[P_LF], p[P_LR], p[P_COG_H], p[P_GRADE_RAD], f_aero, x[X_ACC])
    mu_r = rolling_coefficient(p[P_ROLL_A], p[P_ROLL_C], v)
    t_roll = rolling_torque(mu_r, fz_f, r) * smooth_sign(r * ww, 0.01)
    f_roll_r = mu_r * fz_r * smooth_sign(v, 0.01)
    f_tr = x[X_FTR]
    d_clu = p[P_D_CLU]
    d_diff = p[P_D_DIFF]
    ww0 = ww  # the DCT drag is taken at the speed of the start of the step (also after lock-up)
    d_wheel = dct_drag_torque(d_clu, d_diff, i_odd, i_even, ww0)

    # --- clutch C1 (Karnopp) and drivetrain ------------------------------------------
    w_out = i_odd * ww
    dw = we - w_out
    t_stat = static_torque(r_m, z, p[P_MU_S], f_cl)
    locked = x[X_LOCK] > 0.5
    e_loss_lock = 0.0
    if (not locked) and in_karnopp_band(dw, p[P_KARNOPP_DW]) and f_cl >= F_DISENGAGED:
        # would the stuck clutch hold? (required torque of Eq. 4.11 against T_Stat)
        t_out, ef = dct_output_torque(
            t_ice - d_cs * we, 0.0, t_em, i_odd, i_even, i_em, eta, d_clu, d_diff, ww0
        )
        jt = jw + ef * je * i_odd * i_odd
        a_w = wheel_acceleration(t_out, 0.0, t_roll, r, f_tr, jt)
        t_req = t_ice - d_cs * we - je * i_odd * a_w
        if abs(t_req) <= t_stat:
            j_out = jw / (i_odd * i_odd)
            w_l = lock_speed(je, we, j_out, w_out)
            e_loss_lock = (
                0.5 * (je * we * we + j_out * w_out * w_out) - 0.5 * (je + j_out) * w_l * w_l
            )
            we = w_l
            ww = w_l / i_odd
            w_out = w_l
            dw = 0.0
            w_em = i_em * i_even * ww
            locked = True
    t_fric = 0.0
    a_e = 0.0
    if locked:
        # stuck clutch: w_ICE = w_Cl (Eq. 4.2), engine and clutch output share one inertia
        t_out, ef = dct_output_torque(
            t_ice - d_cs * we, 0.0, t_em, i_odd, i_even, i_em, eta, d_clu, d_diff, ww0
        )
        jt = jw + ef * je * i_odd * i_odd
        a_w = wheel_acceleration(t_out, 0.0, t_roll, r, f_tr, jt)
        t_fric = t_ice - d_cs * we - je * i_odd * a_w
        if abs(t_fric) > t_stat:
            locked = False  # break-away: slip with the dynamic torque in the required direction
            s = 1.0 if t_fric > 0.0 else -1.0
            t_fric = s * r_m * z * cof(maps, moff, 0.0) * f_cl
        else:
            a_e = i_odd * a_w
    if not locked:
        if t_fric == 0.0:
            if in_karnopp_band(dw, p[P_KARNOPP_DW]) and f_cl >= F_DISENGAGED:
                # inside the band but not holding: transmit the dynamic torque in the
                # direction the stuck clutch would have needed
                t_out, ef = dct_output_torque(
                    t_ice - d_cs * we, 0.0, t_em, i_odd, i_even, i_em, eta, d_clu, d_diff, ww0
                )
                jt = jw + ef * je * i_odd * i_odd
                a_w0 = wheel_acceleration(t_out, 0.0, t_roll, r, f_tr, jt)
                t_need = t_ice - d_cs * we - je * i_odd * a_w0
                s = 1.0 if t_need > 0.0 else -1.0
                t_fric = s * r_m * z * cof(maps, moff, dw) * f_cl + p[P_MU_VIS] * dw * r_m
            elif f_cl >= F_DISENGAGED:
                t_fric = slip_friction_torque(r_m, z, cof(maps, moff, dw), f_cl, dw, p[P_MU_VIS])
            # else: disengaged clutch, T_Fric = 0 (4.2.2)
        a_e = crankshaft_acceleration(t_ice, t_fric, we, je, d_cs)
        t_out, ef = dct_output_torque(
            t_fric, 0.0, t_em, i_odd, i_even, i_em, eta, d_clu, d_diff, ww0
        )
        a_w = wheel_acceleration(t_out, 0.0, t_roll, r, f_tr, jw)
    acc = vehicle_acceleration(m_eff, f_tr, f_aero, f_grade, f_roll_r)
    held = False
    if x[X_HOLD] > 0.5:
        # hill-start assist (ours): the brake holds wheels and car at standstill until the
        # drive torque at the wheels climbs the grade or the hold time is over (released
        # for good); while held no part moves on the wheel side, so the brake does no work
        # and the tyre carries the grade force
        if t_out >= r * f_grade or x[X_T] >= p[P_HILL_HOLD_S]:
            x[X_HOLD] = 0.0
        else:
            held = True
            a_w = 0.0
            acc = 0.0

    # --- integrate (velocities) --------------------------------------------------------
    ww1 = ww + a_w * dt
    v1 = v + acc * dt
    we1 = i_odd * ww1 if locked else we + a_e * dt
    ww_m = 0.5 * (ww + ww1)
    we_m = 0.5 * (we + we1)
    v_m = 0.5 * (v + v1)
    w_em_m = i_em * i_even * ww_m

    # --- energies ------------------------------------------------------------------
    fuel_rate = fuel_flow(maps, moff, we, t_ice)
    e_fuel = fuel_rate * p[P_LHV] * dt
    x[X_FUEL_G] += fuel_rate * dt
    x[X_E_FUEL] += e_fuel
    x[X_L_ENGINE] += e_fuel - t_ice * we_m * dt
    x[X_L_CRANK] += d_cs * we * we_m * dt
    dw_m = we_m - i_odd * ww_m
    q_in = friction_heat_flow(t_fric, dw_m) if not locked else 0.0  # Eq. 4.28
    x[X_L_CLUTCH] += q_in * dt + e_loss_lock
    p_gear = gearbox_input_power(t_fric, 0.0, t_em, i_odd, i_even, i_em, ww_m)
    x[X_L_TRANS] += p_gear * (1.0 - ef) * dt + d_wheel * ww_m * dt
    x[X_L_TIRE] += f_tr * (r * ww_m - v_m) * dt
    x[X_L_ROLL] += (t_roll * ww_m + f_roll_r * v_m) * dt
    x[X_L_AERO] += f_aero * v_m * dt
    x[X_E_GRADE] += f_grade * v_m * dt

    # --- motor and battery ----------------------------------------------------------
    if p[P_EM_ENABLED] > 0.5:
        loss_em = em_loss(maps, moff, w_em_m, t_em)
        p_dc = t_em * w_em_m + loss_em  # = em_dc_power(...)
        x[X_L_EM] += loss_em * dt
        v_oc = open_circuit_voltage(maps, moff, x[X_SOC])
        r_b = internal_resistance(maps, moff, x[X_SOC], p[P_BATT_TEMP_K])
        cur = battery_current(p_dc, v_oc, r_b, p[P_ETA_BATT])
        x[X_E_BATT] += v_oc * cur * dt
        x[X_L_BATT] += (v_oc * cur - p_dc) * dt
        x[X_SOC] = soc_step(x[X_SOC], cur, p[P_Q_BATT_AS], dt)
        x[X_IBATT] = cur
        x[X_VBATT] = battery_voltage(v_oc, r_b, cur)
        x[X_PDC] = p_dc
        x[X_PBATT] = v_oc * cur
    else:
        x[X_PDC] = 0.0
        x[X_PBATT] = 0.0
        x[X_IBATT] = 0.0

    # --- clutch thermal model (Eqs. 4.27-4.32) --------------------------------------
    alpha = x[X_ALPHA]
    if alpha <= 0.0:  # depends on parameters only: computed once per run
        alpha = heat_transfer_coefficient(
            p[P_OIL_FLOW_M3S],
            p[P_GROOVE_AREA],
            p[P_L_CHAR],
            p[P_NU_OIL],
            p[P_RHO_OIL],
            p[P_C_OIL],
            p[P_K_OIL],
        )
        x[X_ALPHA] = alpha
    area = p[P_AREA_CONV_CLOSED] if f_cl >= F_DISENGAGED else p[P_AREA_CONV_OPEN]
    q_out = convective_heat_flow(area, x[X_TSURF], p[P_T_OIL_C], alpha)
    q_tot = q_in + e_loss_lock / dt
    x[X_TSURF] = surface_temperature_step(x[X_TSURF], q_tot, q_out, p[P_M_FRIC], p[P_C_FRIC], dt)
    x[X_Q_OUT] += q_out * dt

    # --- tire force (Eq. 4.21) with the new velocities --------------------------------
    v_marg = asr_margin_velocity(p[P_TAU_ASR], p[P_SLIP_STIFF] * fz_f, r, 2.0 * p[P_J_WHEEL], m)
    slip = asr_slip(r, ww1, v1, p[P_ETA_ASR], v_marg)
    f_static = magic_formula(slip, p[P_MF_B], p[P_MF_C], p[P_MF_D], p[P_MF_E]) * fz_f
    tau_t = relaxation_time_constant(p[P_L_RELAX], r, ww1, p[P_V_RELAX_MIN])
    x[X_FTR] = f_grade if held else traction_force_step(f_tr, f_static, tau_t, dt)

    # --- write back ------------------------------------------------------------------
    x[X_T] += dt
    x[X_POS] += v_m * dt
    x[X_V] = v1
    x[X_WW] = ww1
    x[X_WE] = we1
    x[X_TICE] = t_ice
    x[X_TEM] = t_em
    x[X_FCL] = f_cl
    x[X_LOCK] = 1.0 if locked else 0.0
    x[X_ACC] = acc
    x[X_TFRIC] = t_fric
    x[X_SLIP] = slip
    x[X_FUEL_RATE] = fuel_rate
    x[X_QIN] = q_tot


#: States copied at the end of the drive-off (lock-up/synchronisation), in the order of
#: the ``snap_*`` states: the drive-off energy balance is taken from them.
SNAPSHOT_SOURCES = (
    "e_fuel",
    "e_batt",
    "fuel_g",
    "l_engine",
    "l_crank",
    "l_clutch",
    "l_trans",
    "l_em",
    "l_batt",
    "l_tire",
    "l_roll",
    "l_aero",
    "e_grade",
    "q_out",
    "v",
    "ww",
    "we",
)


@nb.njit(cache=True)
def mark_sync(x: np.ndarray) -> None:
    """Mark the end of the drive-off: set ``X_SYNC``/``X_T_SYNC`` and snapshot the energies."""
    x[X_SYNC] = 1.0
    x[X_T_SYNC] = x[X_T]
    x[X_SNAP_E_FUEL] = x[X_E_FUEL]
    x[X_SNAP_E_BATT] = x[X_E_BATT]
    x[X_SNAP_FUEL_G] = x[X_FUEL_G]
    x[X_SNAP_L_ENGINE] = x[X_L_ENGINE]
    x[X_SNAP_L_CRANK] = x[X_L_CRANK]
    x[X_SNAP_L_CLUTCH] = x[X_L_CLUTCH]
    x[X_SNAP_L_TRANS] = x[X_L_TRANS]
    x[X_SNAP_L_EM] = x[X_L_EM]
    x[X_SNAP_L_BATT] = x[X_L_BATT]
    x[X_SNAP_L_TIRE] = x[X_L_TIRE]
    x[X_SNAP_L_ROLL] = x[X_L_ROLL]
    x[X_SNAP_L_AERO] = x[X_L_AERO]
    x[X_SNAP_E_GRADE] = x[X_E_GRADE]
    x[X_SNAP_Q_OUT] = x[X_Q_OUT]
    x[X_SNAP_V] = x[X_V]
    x[X_SNAP_WW] = x[X_WW]
    x[X_SNAP_WE] = x[X_WE]


@nb.njit(cache=True)
def driveoff_control(
    x: np.ndarray,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    app: float,
    i_odd: float,
    i_even: float,
    dt: float,
) -> None:
    """Drive-off controller (4.4.1) with the ECMS split (4.4.3); writes the commands into ``x``.

    Modes: *traction* (the ICE share is positive: the clutch regulates the engine speed
    by Eq. 4.36), *electric* (the ECMS gives the whole request to the EM: the clutch
    stays open and an idle-type governor makes the engine follow the same target speed,
    as in Fig. 5.2), *locked* (after lock-up/synchronisation: clutch closed at full
    capacity, torques from the ECMS).
    """
    je = p[P_J_E]
    d_cs = p[P_D_CS]
    r = p[P_R_DYN]
    we = x[X_WE]
    ww = x[X_WW]
    w_out = i_odd * ww
    x[X_APP] = app
    w_des = target_engine_speed(maps, moff, app, w_out, p[P_W_IDLE])
    # feed-forward target acceleration, from the ramp gain and the last wheel acceleration
    k_ramp = interp1(maps, moff[M_RAMP], app) if app > 0.0 else 0.0
    w_des_dot = k_ramp * i_odd * x[X_ACC] / r
    t_req = desired_drive_torque(maps, moff, app, we)
    x[X_WDES] = w_des
    x[X_WDES_DOT] = w_des_dot
    x[X_TREQ] = t_req
    # --- energy management --------------------------------------------------------
    if p[P_EM_ENABLED] > 0.5:
        if x[X_T] >= x[X_NEXT_ECMS] - 1e-12:
            t_min = 0.0 if (x[X_LOCK] > 0.5 or x[X_SYNC] > 0.5) else p[P_T_CL_MIN]
            t_share, t_em = ecms_split(
                p,
                maps,
                moff,
                t_req,
                we,
                ww,
                x[X_V],
                x[X_SOC],
                x[X_TICE],
                i_odd,
                i_even,
                p[P_ECMS_LAMBDA],
                t_min,
                x[X_TEM_ECMS],
            )
            x[X_TICE_SHARE] = t_share
            x[X_TEM_ECMS] = t_em
            x[X_NEXT_ECMS] += p[P_TS_ECMS]
        t_share = x[X_TICE_SHARE]
        # motor torque build-up: a rising motoring torque follows the ECMS decision at
        # most at the drivability gradient of the APP (like the ICE's); falling or
        # generating torque follows at once
        t_em_tgt = x[X_TEM_ECMS]
        t_em_prev = x[X_TEM_CMD]
        if t_em_tgt > t_em_prev and t_em_tgt > 0.0:
            em_rate = interp1(maps, moff[M_EMRATE], app)
            x[X_TEM_CMD] = rate_limit(max(t_em_prev, 0.0), t_em_tgt, em_rate, dt)
        else:
            x[X_TEM_CMD] = t_em_tgt
    else:
        t_share = t_req
        x[X_TICE_SHARE] = t_req
        x[X_TEM_ECMS] = 0.0
        x[X_TEM_CMD] = 0.0
    # --- modes -------------------------------------------------------------------
    locked = x[X_LOCK] > 0.5
    dw = we - w_out
    t_ff = je * w_des_dot + d_cs * we
    t_cl_max = p[P_T_CL_MAX]
    t_rate = interp1(maps, moff[M_TRATE], app)
    t_prev = x[X_TICE_CMD]
    if locked or x[X_SYNC] > 0.5:
        if locked and x[X_SYNC] < 0.5:
            mark_sync(x)
        x[X_MODE] = 2.0
        t_c = t_share if locked else max(t_share, t_ff + p[P_KP_GOV] * (w_des - we))
        x[X_TICE_CMD] = rate_limit(t_prev, t_c, t_rate, dt) if t_c > t_prev else t_c
        target = t_cl_max
    elif app > 0.0 and dw <= p[P_KARNOPP_DW] and w_out > 0.0:
        # the output plate has reached the engine speed: drive-off synchronised; the
        # clutch closes without slip (electric drive-offs end here, 2.1)
        mark_sync(x)
        x[X_MODE] = 2.0
        t_c = max(t_share, t_ff + p[P_KP_GOV] * (w_des - we))
        x[X_TICE_CMD] = rate_limit(t_prev, t_c, t_rate, dt) if t_c > t_prev else t_c
        target = t_cl_max
    elif t_share <= 0.0 and app > 0.0 and p[P_EM_ENABLED] > 0.5:
        x[X_MODE] = 1.0
        x[X_TICE_CMD] = max(t_ff + p[P_KP_GOV] * (w_des - we), 0.0)
        target = 0.0
    elif app <= 0.0:
        x[X_MODE] = 0.0
        x[X_TICE_CMD] = max(t_ff + p[P_KP_GOV] * (w_des - we), 0.0)
        target = 0.0
    else:
        x[X_MODE] = 0.0
        t_c = max(t_share, t_ff)
        x[X_TICE_CMD] = rate_limit(t_prev, t_c, t_rate, dt) if t_c > t_prev else t_c
        target = clutch_torque_p_law(x[X_TICE], je, w_des_dot, w_des, we, p[P_KP_CL], p[P_DW_LIM])
        target = clip(target, 0.0, t_cl_max)
    t_cl = rate_limit(x[X_TCL_DES], target, p[P_CL_RATE], dt)
    x[X_TCL_DES] = t_cl
    mu = cof(maps, moff, dw)
    x[X_FCL_CMD] = t_cl / (p[P_R_ODD] * p[P_Z_ODD] * mu)


@nb.njit(cache=True)
def record(x: np.ndarray, p: np.ndarray, i_odd: float, i_even: float, row: np.ndarray) -> None:
    """Write the trace row (columns :data:`TRACE_NAMES`) of the current state."""
    row[0] = x[X_T]
    row[1] = x[X_APP]
    row[2] = x[X_V]
    row[3] = x[X_ACC]
    row[4] = x[X_WE] * RPM_PER_RADPS
    row[5] = i_odd * x[X_WW] * RPM_PER_RADPS
    row[6] = p[P_I_EM] * i_even * x[X_WW] * RPM_PER_RADPS
    row[7] = x[X_WDES] * RPM_PER_RADPS
    row[8] = x[X_TICE]
    row[9] = x[X_TEM]
    row[10] = x[X_TFRIC]
    row[11] = x[X_TCL_DES]
    row[12] = x[X_TSURF]
    row[13] = x[X_SOC] * 100.0
    row[14] = x[X_FUEL_RATE]
    row[15] = x[X_PBATT]
    row[16] = x[X_IBATT]
    row[17] = x[X_VBATT]
    row[18] = x[X_FTR]
    row[19] = x[X_SLIP]
    row[20] = x[X_LOCK]
    row[21] = x[X_MODE]
    row[22] = x[X_QIN]
    row[23] = x[X_POS]


@nb.njit(cache=True)
def _finite(x: np.ndarray) -> int:
    for k in range(x.size):
        if not math.isfinite(x[k]):
            return k
    return -1


@nb.njit(cache=True)
def run_driveoff(
    x: np.ndarray,
    p: np.ndarray,
    maps: np.ndarray,
    moff: np.ndarray,
    app: float,
    app_after: float,
    t_app_after: float,
    i_odd: float,
    i_even: float,
    dt: float,
    t_end: float,
    t_after_sync: float,
    trace: np.ndarray,
) -> tuple[int, int, int]:
    """Run the drive-off loop in place: pedal step to ``app`` [%] at t = 0.

    After synchronisation the pedal goes to ``app_after`` once ``t_app_after`` [s] have
    passed since it (negative ``app_after`` keeps ``app``). The run stops at ``t_end`` [s]
    or ``t_after_sync`` [s] after synchronisation. ``trace`` (rows x :data:`N_TRACE`)
    receives the initial row and one row per step.

    Returns
    -------
    tuple of int
        (rows written, status, index of the first non-finite state or -1).
    """
    n = int(round(t_end / dt))
    if n > trace.shape[0] - 1:
        n = trace.shape[0] - 1
    x[X_APP] = app
    record(x, p, i_odd, i_even, trace[0])
    for k in range(n):
        a = app
        if x[X_SYNC] > 0.5 and app_after >= 0.0 and x[X_T] >= x[X_T_SYNC] + t_app_after:
            a = app_after
        driveoff_control(x, p, maps, moff, a, i_odd, i_even, dt)
        plant_step(x, p, maps, moff, i_odd, i_even, dt)
        record(x, p, i_odd, i_even, trace[k + 1])
        if not (
            math.isfinite(x[X_V])
            and math.isfinite(x[X_WW])
            and math.isfinite(x[X_WE])
            and math.isfinite(x[X_FTR])
            and math.isfinite(x[X_TSURF])
        ) or (k % 64 == 0 and _finite(x) >= 0):
            return k + 2, STATUS_NONFINITE, max(_finite(x), 0)
        if x[X_SYNC] > 0.5 and x[X_T] >= x[X_T_SYNC] + t_after_sync - 1e-12:
            return k + 2, STATUS_OK, -1
    return n + 1, STATUS_OK, -1
