"""Wet dual clutch: Karnopp stick/slip friction (Eqs. 4.7-4.11) and thermal model (Eqs. 4.27-4.32).

The CoF comes from a map over sliding speed (fresh clutch, ``[clutch] cof_*`` of the
vehicle file); the degradation model of 4.3.2 (:mod:`driveoff_sim.clutch_life`) can
replace it with the CoF of a chosen health state.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from driveoff_sim.maps import M_COF, interp1

__all__ = [
    "cof",
    "static_torque",
    "slip_friction_torque",
    "stick_friction_torque",
    "in_karnopp_band",
    "lock_speed",
    "reynolds_number",
    "prandtl_number",
    "nusselt_mixed",
    "heat_transfer_coefficient",
    "friction_heat_flow",
    "convective_heat_flow",
    "surface_temperature_step",
    "lumped_temperature",
]


@nb.njit(cache=True)
def cof(maps: np.ndarray, moff: np.ndarray, dw: float) -> float:
    """Dynamic coefficient of friction mu(|dw|) of the CoF map [-] (sliding speed [rad/s])."""
    return interp1(maps, moff[M_COF], abs(dw))


@nb.njit(cache=True, inline="always")
def static_torque(r_m: float, z: float, mu_s: float, force: float) -> float:
    """Static (break-away) torque, Eq. (4.7): T_Stat = r_m z mu_s F [N m]."""
    return r_m * z * mu_s * force


@nb.njit(cache=True, inline="always")
def slip_friction_torque(
    r_m: float, z: float, mu: float, force: float, dw: float, mu_vis: float
) -> float:
    """Friction torque while slipping, Eq. (4.10) [N m].

    ``T = r_m z mu F sign(dw) + mu_vis dw r_m`` with the sliding speed ``dw = w_in - w_out``
    [rad/s], the actuator force F [N] and the viscous coefficient mu_vis [N s/rad].
    """
    s = 1.0 if dw > 0.0 else (-1.0 if dw < 0.0 else 0.0)
    return r_m * z * mu * force * s + mu_vis * dw * r_m


@nb.njit(cache=True, inline="always")
def stick_friction_torque(j_in: float, j_out: float, t_in: float, t_out: float) -> float:
    """Torque transmitted by a stuck clutch, first term of Eq. (4.11) [N m].

    ``(J_in T_out + J_out T_in) / (J_in + J_out)`` with the input/output inertias
    [kg m^2] and the torques acting on either side (T_in driving the input,
    T_out loading the output, both [N m]); the caller compares it with T_Stat.
    """
    return (j_in * t_out + j_out * t_in) / (j_in + j_out)


@nb.njit(cache=True, inline="always")
def in_karnopp_band(dw: float, threshold: float) -> bool:
    """Karnopp zero-velocity band, Eq. (4.8): ``|dw| < threshold`` counts as ``dw = 0``."""
    return abs(dw) < threshold


@nb.njit(cache=True, inline="always")
def lock_speed(j_in: float, w_in: float, j_out: float, w_out: float) -> float:
    """Common speed after lock-up by conservation of angular momentum [rad/s]."""
    return (j_in * w_in + j_out * w_out) / (j_in + j_out)


# ------------------------------------------------------------------------ thermal model
@nb.njit(cache=True, inline="always")
def reynolds_number(flow_m3s: float, flow_area_m2: float, length_m: float, nu_m2s: float) -> float:
    """Reynolds number of the oil in the grooves: Re = u L / nu with u = Q / A [-]."""
    return flow_m3s / flow_area_m2 * length_m / nu_m2s


@nb.njit(cache=True, inline="always")
def prandtl_number(nu_m2s: float, rho: float, cp: float, k: float) -> float:
    """Prandtl number Pr = nu rho c_p / k of the friction oil [-]."""
    return nu_m2s * rho * cp / k


@nb.njit(cache=True)
def nusselt_mixed(re: float, pr: float) -> float:
    """Nusselt number for mixed laminar/turbulent forced convection, Eqs. (4.30)-(4.32) [-].

    Valid for 10 < Re < 1e7 and 0.6 < Pr < 2000 (VDI heat atlas).
    """
    nu_lam = 0.664 * math.sqrt(re) * pr ** (1.0 / 3.0)
    nu_turb = 0.037 * re**0.8 * pr / (1.0 + 2.443 * re**-0.1 * (pr ** (2.0 / 3.0) - 1.0))
    return math.sqrt(nu_lam * nu_lam + nu_turb * nu_turb)


@nb.njit(cache=True)
def heat_transfer_coefficient(
    flow_m3s: float,
    flow_area_m2: float,
    length_m: float,
    nu_m2s: float,
    rho: float,
    cp: float,
    k: float,
) -> float:
    """Heat-transfer coefficient alpha_T = Nu k / L [W/(m^2 K)] of the oil flow (4.3.1)."""
    if flow_m3s <= 0.0:
        return 0.0
    re = reynolds_number(flow_m3s, flow_area_m2, length_m, nu_m2s)
    pr = prandtl_number(nu_m2s, rho, cp, k)
    return nusselt_mixed(re, pr) * k / length_m


@nb.njit(cache=True, inline="always")
def friction_heat_flow(t_fric: float, dw: float) -> float:
    """Incoming heat flow, Eq. (4.28): Q_in = T_Fric dw [W]."""
    return t_fric * dw


@nb.njit(cache=True, inline="always")
def convective_heat_flow(area_m2: float, t_surf: float, t_oil: float, alpha: float) -> float:
    """Cooling heat flow, Eq. (4.29): Q_out = A_T (T_surf - T_oil) alpha_T [W]."""
    return area_m2 * (t_surf - t_oil) * alpha


@nb.njit(cache=True, inline="always")
def surface_temperature_step(
    t_surf: float, q_in: float, q_out: float, m: float, c: float, dt: float
) -> float:
    """Explicit step of Eq. (4.27): dT/dt = (Q_in - Q_out) / (m c) [same unit as t_surf]."""
    return t_surf + (q_in - q_out) * dt / (m * c)


@nb.njit(cache=True)
def lumped_temperature(
    dt_s: np.ndarray,
    heat_cum_J: np.ndarray,
    engaged: np.ndarray,
    t_start_C: float,
    t_oil_C: float,
    heat_capacity_J_per_K: float,
    area_engaged_m2: float,
    area_open_m2: float,
    alpha_W_per_m2K: float,
) -> np.ndarray:
    """Friction-plate temperature of Eq. (4.27) over a sampled heat record [deg C].

    Row ``i`` covers the ``dt_s[i]`` seconds before it; in that interval the clutch takes up
    ``heat_cum_J[i] - heat_cum_J[i-1]`` of friction heat at a constant rate and is cooled by
    the oil through the engaged or open convection area (``engaged[i]``). The linear ODE
    ``m c dT/dt = q - A alpha (T - T_oil)`` is solved exactly over each interval, so coarse
    steps of a cycle cost no accuracy (the drive-off kernel steps it explicitly at 1 ms).

    Parameters
    ----------
    dt_s : ndarray
        Interval of each row [s].
    heat_cum_J : ndarray
        Cumulative friction heat of the clutch at each row [J].
    engaged : ndarray
        1 where the clutch is pressed (engaged convection area), else 0.
    t_start_C, t_oil_C : float
        Plate temperature at the start and oil temperature [deg C].
    heat_capacity_J_per_K : float
        ``m_Fric c_Fric`` of the plate pack [J/K].
    area_engaged_m2, area_open_m2 : float
        Convection areas engaged and open [m^2].
    alpha_W_per_m2K : float
        Heat-transfer coefficient of the oil flow [W/(m^2 K)].

    Returns
    -------
    ndarray
        Plate temperature at each row [deg C].
    """
    n = dt_s.shape[0]
    out = np.empty(n)
    temp = t_start_C
    prev = 0.0
    for i in range(n):
        dq = heat_cum_J[i] - prev
        prev = heat_cum_J[i]
        dt = dt_s[i]
        k = (area_engaged_m2 if engaged[i] > 0.5 else area_open_m2) * alpha_W_per_m2K
        if dt <= 0.0 or k <= 0.0:
            temp += dq / heat_capacity_J_per_K
        else:
            e = math.exp(-dt * k / heat_capacity_J_per_K)
            temp = t_oil_C + (temp - t_oil_C) * e + dq / dt / k * (1.0 - e)
        out[i] = temp
    return out
