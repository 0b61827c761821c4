"""Reconstructed characteristic maps, packed as one flat array for the compiled kernel.

The thesis maps (engine torque and fuel LUTs Fig. 4.2/4.3, motor efficiency Fig. 4.4,
battery Fig. 4.5, drive-off controller Fig. 5.1) are confidential. The replacements
are built here from the documented parametric forms of the vehicle file
(:mod:`driveoff_sim.params`) and tabulated on grids, so that the kernel only ever
interpolates tables — exactly as a LUT-based Simulink model does.

Flat layout
-----------
All maps live in one ``float64`` array ``maps``; ``moff`` (``int64``) holds the offset of
each map, indexed by the ``M_*`` constants:

* 1-D map at offset ``o``: ``maps[o] = n`` (``-n`` when the grid is equidistant, which
  lets the look-up compute the index instead of searching), grid ``maps[o+1 : o+1+n]``, values
  ``maps[o+1+n : o+1+2n]``.
* 2-D map at offset ``o``: ``maps[o] = nx``, ``maps[o+1] = ny``, grid x
  ``maps[o+2 : o+2+nx]``, grid y ``maps[o+2+nx : o+2+nx+ny]``, values row-major
  (x outer) ``maps[o+2+nx+ny : o+2+nx+ny+nx*ny]``.

Look-ups: :func:`interp1` and :func:`interp2` (njit, linear, clamped at the grid ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

import driveoff_sim._jitcache  # noqa: F401  (drops stale numba caches first)
from driveoff_sim.params import RPM, Vehicle, motored_drag_Nm

__all__ = [
    "MapSet",
    "build_maps",
    "interp1",
    "interp2",
    "locate_x",
    "interp2_at",
    "M_FULL_LOAD",
    "M_DRAG",
    "M_FUEL",
    "M_EM_LOSS",
    "M_EM_TMAX",
    "M_OCV",
    "M_RBATT",
    "M_COF",
    "M_TDES",
    "M_PLATEAU",
    "M_RAMP",
    "M_TRATE",
    "M_EMRATE",
    "N_MAPS",
    "ice_drag_torque",
    "fuel_flow_formula",
    "em_loss_formula",
    "bsfc_g_per_kWh",
]

M_FULL_LOAD = 0  # engine full-load torque [N m] over engine speed [rad/s]
M_DRAG = 1  # engine drag torque (negative) [N m] over engine speed [rad/s]
M_FUEL = 2  # fuel flow [g/s] over (engine speed [rad/s], engine torque [N m])
M_EM_LOSS = 3  # motor+inverter loss [W] over (motor speed [rad/s], |torque| [N m])
M_EM_TMAX = 4  # motor torque limit [N m] over motor speed [rad/s]
M_OCV = 5  # battery open-circuit voltage [V] over SOC [-]
M_RBATT = 6  # battery resistance [ohm] over (SOC [-], temperature [K])
M_COF = 7  # dynamic clutch CoF [-] over sliding speed [rad/s]
M_TDES = 8  # drive-off desired ICE torque [N m] over (APP [%], engine speed [rad/s])
M_PLATEAU = 9  # drive-off target engine speed plateau [rad/s] over APP [%]
M_RAMP = 10  # drive-off ramp gain [-] of target speed on clutch output speed, over APP [%]
M_TRATE = 11  # drive-off ICE torque build-up rate [N m/s] over APP [%]
M_EMRATE = 12  # drive-off motor torque build-up rate [N m/s] over APP [%]
N_MAPS = 13


@nb.njit(cache=True, inline="always")
def _locate(maps: np.ndarray, g0: int, n: int, x: float, uniform: bool) -> tuple[int, float]:
    """Index i and weight w so that x = (1-w) g[i] + w g[i+1], clamped."""
    if x <= maps[g0]:
        return 0, 0.0
    if x >= maps[g0 + n - 1]:
        return n - 2, 1.0
    if uniform:
        x0 = maps[g0]
        h = (maps[g0 + n - 1] - x0) / (n - 1)
        i = int((x - x0) / h)
        if i > n - 2:
            i = n - 2
        return i, (x - (x0 + i * h)) / h
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if maps[g0 + mid] <= x:
            lo = mid
        else:
            hi = mid
    x0 = maps[g0 + lo]
    return lo, (x - x0) / (maps[g0 + lo + 1] - x0)


@nb.njit(cache=True)
def interp1(maps: np.ndarray, off: int, x: float) -> float:
    """Linear interpolation in the 1-D map at offset ``off`` (clamped at the ends).

    Parameters
    ----------
    maps : numpy.ndarray
        Flat map array (see module docstring).
    off : int
        Offset of the map (``moff[M_*]``).
    x : float
        Abscissa [unit of the map grid].

    Returns
    -------
    float
        Interpolated value.
    """
    n = int(maps[off])
    uni = n < 0
    if uni:
        n = -n
    i, w = _locate(maps, off + 1, n, x, uni)
    v0 = off + 1 + n
    return (1.0 - w) * maps[v0 + i] + w * maps[v0 + i + 1]


@nb.njit(cache=True)
def interp2(maps: np.ndarray, off: int, x: float, y: float) -> float:
    """Bilinear interpolation in the 2-D map at offset ``off`` (clamped at the ends).

    Parameters
    ----------
    maps : numpy.ndarray
        Flat map array.
    off : int
        Offset of the map.
    x, y : float
        Coordinates on the first (row) and second (column) grid.

    Returns
    -------
    float
        Interpolated value.
    """
    nx = int(maps[off])
    ny = int(maps[off + 1])
    ux = nx < 0
    uy = ny < 0
    if ux:
        nx = -nx
    if uy:
        ny = -ny
    gx = off + 2
    gy = gx + nx
    v0 = gy + ny
    i, wx = _locate(maps, gx, nx, x, ux)
    j, wy = _locate(maps, gy, ny, y, uy)
    a = maps[v0 + i * ny + j]
    b = maps[v0 + i * ny + j + 1]
    c = maps[v0 + (i + 1) * ny + j]
    d = maps[v0 + (i + 1) * ny + j + 1]
    return (1.0 - wx) * ((1.0 - wy) * a + wy * b) + wx * ((1.0 - wy) * c + wy * d)


@nb.njit(cache=True)
def locate_x(maps: np.ndarray, off: int, x: float) -> tuple[int, float]:
    """Row index and weight of ``x`` in the 2-D map at ``off`` (for repeated look-ups at one x)."""
    nx = int(maps[off])
    ux = nx < 0
    if ux:
        nx = -nx
    return _locate(maps, off + 2, nx, x, ux)


@nb.njit(cache=True)
def interp2_at(maps: np.ndarray, off: int, i: int, wx: float, y: float) -> float:
    """Bilinear look-up in the 2-D map at ``off`` with the row located by :func:`locate_x`."""
    nx = int(maps[off])
    ny = int(maps[off + 1])
    if nx < 0:
        nx = -nx
    uy = ny < 0
    if uy:
        ny = -ny
    gy = off + 2 + nx
    v0 = gy + ny
    j, wy = _locate(maps, gy, ny, y, uy)
    a = maps[v0 + i * ny + j]
    b = maps[v0 + i * ny + j + 1]
    c = maps[v0 + (i + 1) * ny + j]
    d = maps[v0 + (i + 1) * ny + j + 1]
    return (1.0 - wx) * ((1.0 - wy) * a + wy * b) + wx * ((1.0 - wy) * c + wy * d)


# ------------------------------------------------------------------ parametric forms
def ice_drag_torque(v: Vehicle, speed_rpm: np.ndarray) -> np.ndarray:
    """Motored (fuel cut) engine torque T_drag(n) = -(c0 + c1 n + c2 n^2) [N m]."""
    ice = v.ice
    n = np.asarray(speed_rpm, dtype=float)
    return -motored_drag_Nm(ice.drag_c0_Nm, ice.drag_c1_Nm_per_rpm, ice.drag_c2_Nm_per_rpm2, n)


def _full_load(v: Vehicle, speed_rpm: np.ndarray) -> np.ndarray:
    return np.interp(speed_rpm, v.ice.full_load_speed_rpm, v.ice.full_load_torque_Nm)


def fuel_flow_formula(v: Vehicle, speed_rpm: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
    """Reconstructed fuel flow of the SI engine [g/s] (Willans form, see the vehicle file).

    ``m_dot = max(T - T_drag(n), 0) * w / (eta_i(n, T) * LHV)``: the indicated work covers
    the brake torque plus friction and pumping (the drag torque); the indicated
    efficiency falls at low speed (heat losses), at light indicated torque ``T - T_drag``
    (throttling, residual gas, idle spark reserve: ``1 - L exp(-(T_ind/T_L)^2)``) and near
    full load (enrichment).
    """
    ice = v.ice
    n = np.asarray(speed_rpm, dtype=float)
    t = np.asarray(torque_Nm, dtype=float)
    w = n * RPM
    t_full = np.maximum(_full_load(v, n), 1.0)
    load = np.clip(t / t_full, 0.0, 1.0)
    eta = ice.indicated_efficiency_max * (
        1.0
        - ice.low_speed_loss
        * np.exp(-np.maximum(n - ice.idle_speed_rpm, 0.0) / ice.low_speed_scale_rpm)
    )
    t_ind = np.maximum(t - ice_drag_torque(v, n), 0.0)
    eta = eta * (1.0 - ice.light_load_loss * np.exp(-((t_ind / ice.light_load_scale_Nm) ** 2)))
    eta = eta * (
        1.0
        - ice.enrichment_loss
        * np.maximum(load - ice.enrichment_start, 0.0)
        / (1.0 - ice.enrichment_start)
    )
    return t_ind * w / (eta * ice.fuel_lhv_J_per_g)


def _fuel_table(v: Vehicle, n_f: np.ndarray, t_f: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Fuel table whose bilinear interpolant is zero on the drag line [g/s].

    The formula is zero at and below the drag torque; on a torque grid that does not pass
    through the drag line, the cell holding it interpolated between 0 and the next node's
    flow, so the table burned up to ~0.07 g/s more than the formula just above drag. The
    node below the drag line gets the linear extrapolation of the cell's upper node instead
    (a negative value, never read below drag: fuel is cut there, and lookups clamp at 0).
    So does the node below it: between two speed rows whose drag lines lie in neighbouring
    cells the bilinear interpolant mixes both rows, and with one extrapolated node it stayed
    up to 0.003 g/s above the formula there (review); with two, 0.0002 g/s.
    """
    z = z.copy()
    t_drag = ice_drag_torque(v, n_f)
    for i, td in enumerate(t_drag):
        j = int(np.searchsorted(t_f, td, side="left")) - 1  # t_f[j] < td <= t_f[j + 1]
        if 0 <= j < t_f.size - 1 and z[i, j + 1] > 0.0:
            slope = z[i, j + 1] / (t_f[j + 1] - td)
            for jj in (j, j - 1):
                if jj >= 0:
                    z[i, jj] = slope * (t_f[jj] - td)
    return z


def bsfc_g_per_kWh(v: Vehicle, speed_rpm: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
    """Brake-specific fuel consumption of the reconstructed engine [g/kWh] (Fig. 4.3)."""
    n = np.asarray(speed_rpm, dtype=float)
    t = np.asarray(torque_Nm, dtype=float)
    p_kw = t * n * RPM / 1e3
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p_kw > 0, fuel_flow_formula(v, n, t) * 3600.0 / p_kw, np.nan)


def em_loss_formula(v: Vehicle, speed_radps: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
    """Motor+inverter loss [W]: copper k T^2, iron k w, windage k w^2, standby (Fig. 4.4 stand-in)."""
    em = v.em
    w = np.abs(np.asarray(speed_radps, dtype=float))
    t = np.abs(np.asarray(torque_Nm, dtype=float))
    return (
        em.copper_loss_W_per_Nm2 * t * t
        + em.iron_loss_W_per_radps * w
        + em.windage_loss_W_per_radps2 * w * w
        + em.standby_loss_W
    )


@dataclass(frozen=True)
class MapSet:
    """Flat map array and offsets (``maps``, ``moff``); see the module docstring."""

    maps: np.ndarray
    moff: np.ndarray


def build_maps(v: Vehicle) -> MapSet:
    """Tabulate every map of the vehicle on its grid and pack them flat.

    Parameters
    ----------
    v : Vehicle
        Vehicle parameters.

    Returns
    -------
    MapSet
        ``maps`` (float64) and ``moff`` (int64, indexed by ``M_*``).
    """
    parts: list[np.ndarray] = []
    offs = np.zeros(N_MAPS, dtype=np.int64)
    pos = 0

    def code(x: np.ndarray) -> float:
        # grid size; negative marks an equidistant grid (direct index, no search)
        d = np.diff(x)
        uniform = x.size > 2 and bool(np.all(np.abs(d - d.mean()) <= 1e-9 * np.abs(d.mean())))
        return -float(x.size) if uniform else float(x.size)

    def add1(k: int, x: np.ndarray, y: np.ndarray) -> None:
        nonlocal pos
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        blk = np.concatenate([[code(x)], x, y])
        offs[k] = pos
        parts.append(blk)
        pos += blk.size

    def add2(k: int, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
        nonlocal pos
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        z = np.asarray(z, float).reshape(x.size, y.size)
        blk = np.concatenate([[code(x), code(y)], x, y, z.ravel()])
        offs[k] = pos
        parts.append(blk)
        pos += blk.size

    ice = v.ice
    fl_n = np.asarray(ice.full_load_speed_rpm)
    add1(M_FULL_LOAD, fl_n * RPM, ice.full_load_torque_Nm)
    n_grid = np.linspace(0.0, ice.max_speed_rpm * 1.05, 80)
    add1(M_DRAG, n_grid * RPM, ice_drag_torque(v, n_grid))
    # fuel map: speed x torque grid
    n_f = np.linspace(500.0, ice.max_speed_rpm, 57)
    t_f = np.linspace(-80.0, ice.max_torque_Nm, 60)
    nn, tt = np.meshgrid(n_f, t_f, indexing="ij")
    add2(M_FUEL, n_f * RPM, t_f, _fuel_table(v, n_f, t_f, fuel_flow_formula(v, nn, tt)))
    # motor loss map and torque limit
    em = v.em
    w_em = np.linspace(0.0, em.max_speed_rpm * RPM, 61)
    t_em = np.linspace(0.0, em.max_torque_Nm, 26)
    ww, tq = np.meshgrid(w_em, t_em, indexing="ij")
    add2(M_EM_LOSS, w_em, t_em, em_loss_formula(v, ww, tq))
    w_lim = np.linspace(0.0, em.max_speed_rpm * RPM * 1.02, 409)  # 0.25 % of max speed apart
    with np.errstate(divide="ignore"):
        t_lim = np.minimum(em.max_torque_Nm, em.max_power_kW * 1e3 / np.maximum(w_lim, 1e-9))
    t_lim[w_lim > em.max_speed_rpm * RPM * (1 + 1e-12)] = 0.0
    add1(M_EM_TMAX, w_lim, t_lim)
    bat = v.battery
    add1(M_OCV, np.asarray(bat.ocv_soc_pct) / 100.0, bat.ocv_V)
    add2(
        M_RBATT,
        np.asarray(bat.resistance_soc_pct) / 100.0,
        bat.resistance_temperature_K,
        np.asarray(bat.resistance_mohm) / 1e3,
    )
    cl = v.clutch
    add1(M_COF, cl.cof_slip_radps, cl.cof_dynamic)
    ctl = v.controller
    add2(
        M_TDES,
        ctl.map_app_pct,
        np.asarray(ctl.torque_map_speed_rpm) * RPM,
        np.asarray(ctl.torque_map_Nm),
    )
    add1(M_PLATEAU, ctl.map_app_pct, np.asarray(ctl.plateau_rpm) * RPM)
    add1(M_RAMP, ctl.map_app_pct, ctl.ramp_gain)
    add1(M_TRATE, ctl.map_app_pct, ctl.torque_rate_Nm_per_s)
    add1(M_EMRATE, ctl.map_app_pct, ctl.em_torque_rate_Nm_per_s)
    maps = np.concatenate(parts)
    assert math.isfinite(float(maps.sum()))
    return MapSet(maps=maps, moff=offs)
