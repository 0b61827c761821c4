"""Electric machine with inverter: torque limit, losses and DC power (thesis 4.2.1).

The motor current of Eq. (4.3), ``I_EM = T w / (V eta^sign(T))``, enters the battery model
(Eq. 4.4) only as the DC power ``V_EM I_EM = T w + P_loss`` (:func:`em_dc_power`), so the
battery current is computed from that power directly
(:func:`driveoff_sim.battery.battery_current`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from driveoff_sim.battery import battery_current
from driveoff_sim.maps import M_EM_LOSS, M_EM_TMAX, interp1, interp2

__all__ = [
    "em_torque_limit",
    "em_loss",
    "em_dc_power",
    "em_efficiency",
    "current_limited_em_torque",
    "loss_covering_torque",
    "LOSS_COVER_FACTOR",
    "LOSS_COVER_MIN_RADPS",
]

#: Share of its own loss a motor covers by generating at the SOC window's minimum [-]
#: (:func:`loss_covering_torque`; a little more than all, so that the SOC creeps back up
#: rather than down over a step whose speed changes).
LOSS_COVER_FACTOR = 1.05
#: Slowest motor speed [rad/s] at which :func:`loss_covering_torque` generates the loss
#: (below it the torque needed runs up against the limit; the standing car charges through
#: the engine instead, ``cycle_sim.STANDSTILL_CHARGE_BAND``).
LOSS_COVER_MIN_RADPS = 10.0


@nb.njit(cache=True)
def em_torque_limit(maps: np.ndarray, moff: np.ndarray, w_em: float) -> float:
    """Torque limit min(T_max, P_max/w), 0 beyond the maximum speed [N m] at |w_em| [rad/s]."""
    return interp1(maps, moff[M_EM_TMAX], abs(w_em))


@nb.njit(cache=True)
def em_loss(maps: np.ndarray, moff: np.ndarray, w_em: float, t_em: float) -> float:
    """Motor+inverter power loss [W] at speed [rad/s] and torque [N m] (map of Fig. 4.4)."""
    return interp2(maps, moff[M_EM_LOSS], abs(w_em), abs(t_em))


@nb.njit(cache=True)
def em_dc_power(maps: np.ndarray, moff: np.ndarray, w_em: float, t_em: float) -> float:
    """Inverter DC power ``T w + P_loss`` [W] (positive = motoring, drawn from the battery)."""
    return t_em * w_em + em_loss(maps, moff, w_em, t_em)


@nb.njit(cache=True)
def em_efficiency(maps: np.ndarray, moff: np.ndarray, w_em: float, t_em: float) -> float:
    """Combined motor+inverter efficiency eta_EM [-] (Eq. 4.3's eta; 0 where no work is done)."""
    pm = t_em * w_em
    pd = em_dc_power(maps, moff, w_em, t_em)
    if pm > 0.0:
        return pm / pd
    if pm < 0.0 and pd < 0.0:
        return pd / pm
    return 0.0


@nb.njit(cache=True)
def current_limited_em_torque(
    maps: np.ndarray,
    moff: np.ndarray,
    t_em: float,
    w_em: float,
    ocv_V: float,
    r_ohm: float,
    eta_batt: float,
    i_dis_max: float,
    i_chg_max: float,
) -> float:
    """EM torque [N m] reduced so that the battery current stays within ``-i_chg_max …
    i_dis_max`` [A] (the inverter derating on the BMS limits, C3 of Eq. 4.50).

    Used by the drive-off plant and by a cycle's upshifts. The drive-off ECMS holds its
    decision for a sample period while the motor speeds up (its torque drew up to 1.3 % over
    the limit before the next decision; an ECMS that ignored the internal resistance drew
    425 A against 350 A), and an upshift holds the last EMS torque while the motor speeds
    up or moves to the target gear's ratio (376 A). Bisection on
    :func:`driveoff_sim.battery.battery_current` of :func:`em_dc_power`, monotonic in the
    torque."""
    cur = battery_current(em_dc_power(maps, moff, w_em, t_em), ocv_V, r_ohm, eta_batt)
    if -i_chg_max <= cur <= i_dis_max:
        return t_em
    lim = i_dis_max if cur > 0.0 else -i_chg_max
    lo = 0.0
    hi = t_em
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        c = battery_current(em_dc_power(maps, moff, w_em, mid), ocv_V, r_ohm, eta_batt)
        if (c > lim) == (lim > 0.0):
            hi = mid
        else:
            lo = mid
    return lo


@nb.njit(cache=True)
def loss_covering_torque(maps: np.ndarray, moff: np.ndarray, w_em: float, t_max: float) -> float:
    """Generating torque [N m] whose power covers the motor's own loss (DC power ≤ 0).

    A spinning motor at zero torque draws its no-load loss (standby, iron, windage) from
    the battery. At the SOC window's minimum the energy management makes it generate that
    loss instead, ``T w = -LOSS_COVER_FACTOR P_loss(w, T)`` (the drivetrain pays it), so
    the battery is not drained below the window (a 10 Wh battery left its 30–70 % window
    down to 27.1 % through the no-load loss alone, review).

    Parameters
    ----------
    maps, moff : numpy.ndarray
        Flat maps (:func:`driveoff_sim.maps.build_maps`).
    w_em : float
        Motor speed [rad/s].
    t_max : float
        Torque limit at that speed [N m] (:func:`em_torque_limit`).

    Returns
    -------
    float
        The torque [N m] (opposite in sign to ``w_em``), or 0 below
        :data:`LOSS_COVER_MIN_RADPS`, where no torque within the limit covers the loss or
        where it has not converged.
    """
    w = abs(w_em)
    if w < LOSS_COVER_MIN_RADPS or t_max <= 0.0:
        return 0.0
    # fixed point T = f P_loss(w, T) / w from T = 0: the iterates rise monotonically to the
    # smallest solution; where there is none (the copper loss of the torque outgrows what
    # it generates: below ~15 rad/s for the shipped motor) they pass the limit
    t = 0.0
    converged = False
    for _ in range(60):
        t_new = LOSS_COVER_FACTOR * em_loss(maps, moff, w, t) / w
        if t_new > t_max:
            return 0.0
        if abs(t_new - t) <= 1e-9 * (1.0 + t_new):
            t = t_new
            converged = True
            break
        t = t_new
    if not converged:  # near the speed below which there is no solution (diff review)
        return 0.0
    t = -t if w_em > 0.0 else t
    if em_dc_power(maps, moff, w_em, t) > 0.0:
        return 0.0
    return t
