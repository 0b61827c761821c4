"""Internal-combustion engine: torque limits, fuel flow and crankshaft dynamics (thesis 4.2.1)."""

from __future__ import annotations

import numba as nb
import numpy as np

from driveoff_sim.blocks import clip, pt1_step
from driveoff_sim.maps import M_DRAG, M_FUEL, M_FULL_LOAD, interp1, interp2

__all__ = [
    "full_load_torque",
    "drag_torque",
    "turbo_torque_step",
    "fuel_flow",
    "fuel_above_drag",
    "crankshaft_acceleration",
]


@nb.njit(cache=True)
def full_load_torque(maps: np.ndarray, moff: np.ndarray, w_ice: float) -> float:
    """Full-load torque T_ICE,max(w) of the engine LUT (Fig. 4.2) [N m] at speed ``w_ice`` [rad/s]."""
    return interp1(maps, moff[M_FULL_LOAD], w_ice)


@nb.njit(cache=True)
def drag_torque(maps: np.ndarray, moff: np.ndarray, w_ice: float) -> float:
    """Drag torque (motored, fuel cut; negative) of the engine LUT [N m] at ``w_ice`` [rad/s]."""
    return interp1(maps, moff[M_DRAG], w_ice)


@nb.njit(cache=True)
def turbo_torque_step(
    maps: np.ndarray,
    moff: np.ndarray,
    t_act: float,
    t_boost: float,
    t_cmd: float,
    w_ice: float,
    tau_na: float,
    tau_boost: float,
    na_fraction: float,
    dt: float,
) -> tuple[float, float]:
    """Actual torque of a turbocharged SI engine after one step (reconstructed dynamics, 4.2.1).

    The command (saturated by the LUT limits) is split at the naturally aspirated torque
    ``na_fraction * T_full(w)``: the part below it follows with the intake-manifold time
    constant ``tau_na``, the boosted part above it with the turbocharger time constant
    ``tau_boost`` (turbo lag). A single PT1 of the saturated command is the special case
    ``tau_boost = tau_na`` (equal up to round-off).

    Parameters
    ----------
    t_act, t_boost : float
        Actual total torque and its boosted part at the start of the step [N m].
    t_cmd : float
        Commanded torque [N m].
    w_ice : float
        Engine speed [rad/s].
    tau_na, tau_boost : float
        Time constants [s].
    na_fraction : float
        Naturally aspirated share of the full-load torque [-].
    dt : float
        Step [s].

    Returns
    -------
    tuple of float
        (actual torque, boosted part) at the end of the step [N m].
    """
    lo = drag_torque(maps, moff, w_ice)
    hi = full_load_torque(maps, moff, w_ice)
    if hi < lo:
        hi = lo
    cmd = clip(t_cmd, lo, hi)
    t_na_max = na_fraction * hi
    na_cmd = cmd if cmd < t_na_max else t_na_max
    boost_cmd = cmd - na_cmd
    t_na = pt1_step(t_act - t_boost, na_cmd, tau_na, dt)
    t_b = pt1_step(t_boost, boost_cmd, tau_boost, dt)
    t = clip(t_na + t_b, lo, hi)
    return t, t_b


@nb.njit(cache=True)
def fuel_flow(maps: np.ndarray, moff: np.ndarray, w_ice: float, t_ice: float) -> float:
    """Fuel mass flow m_fuel of the engine LUT (Fig. 4.2) [g/s] at (w [rad/s], T [N m]).

    Zero at or below the drag torque (fuel cut in overrun).
    """
    return fuel_above_drag(maps, moff, w_ice, t_ice, drag_torque(maps, moff, w_ice), 0.0)


@nb.njit(cache=True)
def fuel_above_drag(
    maps: np.ndarray,
    moff: np.ndarray,
    w_ice: float,
    t_ice: float,
    t_drag: float,
    tol: float = 1e-9,
) -> float:
    """:func:`fuel_flow` with the drag torque ``t_drag`` [N m] already at hand [g/s].

    Zero up to ``t_drag + tol`` (fuel cut); above it the table, clamped at 0 (its nodes below
    the drag line hold negative extrapolations, so between two speed rows the interpolant
    can dip a hair below zero just above drag).
    """
    if t_ice <= t_drag + tol:
        return 0.0
    f = interp2(maps, moff[M_FUEL], w_ice, t_ice)
    return f if f > 0.0 else 0.0


@nb.njit(cache=True)
def crankshaft_acceleration(
    t_ice: float, t_clutch: float, w_ice: float, j_cs: float, d_cs: float
) -> float:
    """Crankshaft acceleration, Eq. (4.1): ``J dw/dt = T_ICE - T_Cl - D w`` [rad/s^2].

    Parameters
    ----------
    t_ice, t_clutch : float
        Engine torque and clutch feedback torque [N m].
    w_ice : float
        Engine speed [rad/s].
    j_cs : float
        Crankshaft inertia [kg m^2].
    d_cs : float
        Viscous damping [N m s/rad].
    """
    return (t_ice - t_clutch - d_cs * w_ice) / j_cs
