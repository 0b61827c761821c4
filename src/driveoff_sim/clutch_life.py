"""Clutch ageing: the CoF degradation model of thesis 4.3.2 and the lifetime-share calculator of 5.2.1.

Degradation model (Eq. 4.35)
----------------------------
The reinforced coefficient of friction ``mu* = mu * K`` (``K = r_m * z``, Eq. 4.33) is
quadratic in the sliding speed ``dw`` [rad/s] with coefficients that are fifth-order
polynomials of the cumulative dissipated energy ``E``::

    mu*(dw, E) = a(E) dw^2 + b(E) dw + c(E),   a, b, c = 5th-order polynomials of E

The thesis fitted the polynomials to an anonymised, normalised endurance experiment
and does not print them. **They are reconstructed here**: the polynomials are written
in the *health state* ``x = E / E_life`` (0 = new, 1 = end of life) and fitted by least
squares to a documented target shape (:data:`TARGET_NODES`) that has the published
features: the CoF slope (Eq. 4.34: mean CoF in the 40–60 rad/s band minus that in the
0–20 rad/s band, divided by the band-centre distance of 40 rad/s) *rises during run-in,
then falls, and turns negative at about 80 % of the lifetime energy* (Fig. 4.12).
The model is written for the plain CoF ``mu`` (``mu* = K mu``); static CoF about 0.115.

Lifetime energy ``E_life`` = heat per km (15.35 kJ/km, 5.2.1) × design mileage.
The design mileage is not in the thesis; :data:`LIFETIME_KM` = 250 000 km is our assumption.

Lifetime share (5.2.1)
----------------------
The share of drive-off heat in the clutch's lifetime heat is
``n_driveoff_per_km * Q_driveoff / q_km``; with the published 10 kJ per drive-off and
15.35 kJ/km, the published 9.62 % implies one drive-off every 6.77 km.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from psychodrive.errors import InputError

__all__ = [
    "HEAT_PER_KM_J",
    "HEAT_PER_DRIVEOFF_J",
    "DRIVEOFF_SHARE_PCT",
    "LIFETIME_KM",
    "HIGH_BAND_RAD_S",
    "LOW_BAND_RAD_S",
    "TARGET_NODES",
    "P_A",
    "P_B",
    "P_C",
    "cof",
    "reinforced_cof",
    "cof_slope",
    "coefficients",
    "fit_coefficients",
    "lifetime_energy_J",
    "health_from_energy",
    "LifetimeShare",
    "lifetime_share",
    "RulEstimate",
    "remaining_useful_life",
    "zero_crossing_health",
]

#: Mean clutch heat per km in the endurance experiment [J/km] (thesis 5.2.1).
HEAT_PER_KM_J = 15.35e3
#: Mean heat of one drive-off [J] (thesis 5.2.1, "about 10 kJ").
HEAT_PER_DRIVEOFF_J = 10.0e3
#: Share of the drive-offs in the lifetime heat [%] (thesis 5.2.1).
DRIVEOFF_SHARE_PCT = 9.62
#: Design mileage of the clutch [km] (our assumption; the thesis gives none).
LIFETIME_KM = 250_000.0
#: Sliding-speed bands of the CoF-slope estimate, Eq. 4.34 [rad/s].
HIGH_BAND_RAD_S = (40.0, 60.0)
LOW_BAND_RAD_S = (0.0, 20.0)

#: Target shape the polynomials are fitted to: health state x, and at x the static CoF c,
#: the curvature a [1/(rad/s)^2] and the band difference dmu = mean mu(40..60) - mean mu(0..20).
#: Run-in to x = 0.1 raises dmu, then it falls through zero at x = 0.8 (Fig. 4.12).
TARGET_NODES: dict[str, tuple[float, ...]] = {
    "x": (0.0, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.00),
    "c": (0.112, 0.116, 0.118, 0.119, 0.120, 0.121, 0.122, 0.1225, 0.123),
    "a": (-1.5e-6, -1.5e-6, -1.5e-6, -1.6e-6, -1.7e-6, -1.8e-6, -1.9e-6, -1.95e-6, -2.0e-6),
    "dmu": (0.010, 0.0145, 0.016, 0.0150, 0.0110, 0.0060, 0.0, -0.0032, -0.0065),
}


def _band_means(lo: float, hi: float) -> tuple[float, float]:
    """Mean of dw and dw^2 over a uniform band [lo, hi]."""
    m1 = 0.5 * (lo + hi)
    m2 = (hi**3 - lo**3) / (3.0 * (hi - lo))
    return m1, m2


def fit_coefficients(
    nodes: dict[str, tuple[float, ...]] = TARGET_NODES, n_dense: int = 201
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit the fifth-order polynomials a(x), b(x), c(x) of Eq. 4.35 to a target shape.

    The target is interpolated monotonically (PCHIP) through the nodes, sampled at
    ``n_dense`` health states and fitted by least squares; ``b`` follows from the
    band difference: ``dmu = a (m2_H - m2_L) + b (m1_H - m1_L)``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(p_a, p_b, p_c)``, each 6 coefficients, highest power first (``np.polyval`` order).
    """
    from scipy.interpolate import PchipInterpolator

    x = np.asarray(nodes["x"], float)
    xs = np.linspace(0.0, 1.0, n_dense)
    a = PchipInterpolator(x, nodes["a"])(xs)
    c = PchipInterpolator(x, nodes["c"])(xs)
    dmu = PchipInterpolator(x, nodes["dmu"])(xs)
    m1h, m2h = _band_means(*HIGH_BAND_RAD_S)
    m1l, m2l = _band_means(*LOW_BAND_RAD_S)
    b = (dmu - a * (m2h - m2l)) / (m1h - m1l)
    return np.polyfit(xs, a, 5), np.polyfit(xs, b, 5), np.polyfit(xs, c, 5)


#: Reconstructed coefficients p_a1..p_a6, p_b1..p_b6, p_c1..p_c6 of Eq. 4.35 (x = E/E_life):
#: :func:`fit_coefficients` of :data:`TARGET_NODES`, stored (fitting at import pulled in
#: scipy.interpolate, 0.4 s of every cycle command; speed review; a test refits them).
P_A = np.array(
    [
        4.658043994925868e-06,
        -1.219593288017152e-05,
        1.1338281453898972e-05,
        -4.339744684081551e-06,
        3.9987044701370994e-08,
        -1.490251558531532e-06,
    ]
)
P_B = np.array(
    [
        0.006850981512547089,
        -0.019511194208279663,
        0.02086257511809282,
        -0.010591361366004127,
        0.0019905815712537795,
        0.0003664977911240209,
    ]
)
P_C = np.array(
    [
        0.21248682737548422,
        -0.6093275119834884,
        0.6525639594592009,
        -0.32031858435714067,
        0.07520596474172976,
        0.11270945764508153,
    ]
)


def lifetime_energy_J(
    lifetime_km: float = LIFETIME_KM, heat_per_km_J: float = HEAT_PER_KM_J
) -> float:
    """Lifetime dissipated energy of the clutch [J] = heat per km [J/km] × mileage [km]."""
    return float(lifetime_km * heat_per_km_J)


def health_from_energy(energy_J: float, lifetime_J: float | None = None) -> float:
    """Health state x = E / E_life [-] from the cumulative dissipated energy [J]."""
    e_life = lifetime_energy_J() if lifetime_J is None else lifetime_J
    return float(energy_J / e_life)


def coefficients(health: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a(x) [1/(rad/s)^2], b(x) [1/(rad/s)], c(x) [-] of Eq. 4.35 at health state x."""
    h = np.asarray(health, float)
    return np.polyval(P_A, h), np.polyval(P_B, h), np.polyval(P_C, h)


def cof(slip_rad_s: float | np.ndarray, health: float | np.ndarray) -> np.ndarray:
    """Plain CoF mu(dw, x) of the degraded clutch (Eq. 4.35 divided by K) [-].

    Parameters
    ----------
    slip_rad_s : array_like
        Sliding speed |dw| [rad/s] (the model is even in the sign of slip).
    health : array_like
        Health state x = E/E_life [-], 0 = new.
    """
    a, b, c = coefficients(health)
    w = np.abs(np.asarray(slip_rad_s, float))
    return a * w * w + b * w + c


def reinforced_cof(slip_rad_s, health, radius_m: float, surfaces: int) -> np.ndarray:
    """Reinforced CoF mu* = mu K, K = r_m z (Eq. 4.33) [m]."""
    return cof(slip_rad_s, health) * radius_m * surfaces


def cof_slope(health: float | np.ndarray) -> np.ndarray:
    """CoF slope of Eq. 4.34 [1/(rad/s)]: band-mean difference over the band-centre distance."""
    a, b, _ = coefficients(health)
    m1h, m2h = _band_means(*HIGH_BAND_RAD_S)
    m1l, m2l = _band_means(*LOW_BAND_RAD_S)
    return (a * (m2h - m2l) + b * (m1h - m1l)) / (m1h - m1l)


def zero_crossing_health() -> float:
    """Health state at which the CoF slope turns negative (after its run-in peak)."""
    from scipy.optimize import brentq

    xs = np.linspace(0.0, 1.2, 1201)
    s = cof_slope(xs)
    k = int(np.argmax(s))
    idx = np.nonzero(s[k:] < 0.0)[0]
    if idx.size == 0:
        raise ValueError("the CoF slope of the model never turns negative")
    j = k + idx[0]
    return float(brentq(cof_slope, xs[j - 1], xs[j]))


@nb.njit(cache=True)
def cof_njit(
    slip_rad_s: float, pa: np.ndarray, pb: np.ndarray, pc: np.ndarray, health: float
) -> float:
    """Compiled CoF of Eq. 4.35 (Horner); the coefficient arrays are :data:`P_A` etc. [-]."""
    a = 0.0
    b = 0.0
    c = 0.0
    for i in range(6):
        a = a * health + pa[i]
        b = b * health + pb[i]
        c = c * health + pc[i]
    w = abs(slip_rad_s)
    return a * w * w + b * w + c


@dataclass(frozen=True)
class LifetimeShare:
    """Result of :func:`lifetime_share` (all energies in J)."""

    drive_offs_per_km: float
    heat_per_km_J: float
    heat_per_driveoff_J: float
    driveoff_share_pct: float
    lifetime_km: float
    lifetime_years: float
    lifetime_energy_J: float
    lifetime_drive_offs: float
    em_heat_reduction_pct: float
    heat_share_saved_pct: float
    life_extension_pct: float

    def as_dict(self) -> dict[str, float]:
        """Plain dict for JSON output."""
        return dict(self.__dict__)


def lifetime_share(
    km_per_year: float = 15_000.0,
    drive_offs_per_day: float | None = None,
    days_per_year: float = 365.0,
    drive_offs_per_km: float | None = None,
    heat_per_driveoff_J: float = HEAT_PER_DRIVEOFF_J,
    heat_per_km_J: float = HEAT_PER_KM_J,
    lifetime_km: float = LIFETIME_KM,
    em_heat_reduction_pct: float = 100.0,
) -> LifetimeShare:
    """Share of drive-off heat in the clutch's lifetime heat, for a user's mileage and habits (5.2.1).

    Parameters
    ----------
    km_per_year : float
        Annual mileage [km/a].
    drive_offs_per_day : float, optional
        Drive-offs per day [1/d]; converted with ``days_per_year`` and ``km_per_year``.
    drive_offs_per_km : float, optional
        Drive-offs per km [1/km]; default is the frequency implied by the thesis
        (9.62 % × 15.35 kJ/km / 10 kJ = 0.148 per km). Give one of the two at most.
    heat_per_driveoff_J : float
        Heat of one drive-off [J] (thesis: about 10 kJ; or a simulated value).
    heat_per_km_J : float
        Heat per km in typical driving, drive-offs included [J/km] (thesis: 15.35 kJ/km).
    lifetime_km : float
        Design mileage [km].
    em_heat_reduction_pct : float
        Reduction of the drive-off heat by electric support [%] (100 = purely electric).

    Returns
    -------
    LifetimeShare
        ``life_extension_pct`` is the lifetime gain from lowering the heat per km:
        ``1 / (1 - share × reduction) - 1``; ``heat_share_saved_pct`` is share × reduction
        (the thesis quotes the latter, 9.62 %, as the "potential maximum lifetime enhancement").
    """
    for name, val, lo in (
        ("km_per_year", km_per_year, 0.0),
        ("heat_per_driveoff_J", heat_per_driveoff_J, 0.0),
        ("heat_per_km_J", heat_per_km_J, 0.0),
        ("lifetime_km", lifetime_km, 0.0),
    ):
        if not (math.isfinite(val) and val > lo):
            raise InputError(f"{name}: expected a positive number, got {val}")
    if not (0.0 <= em_heat_reduction_pct <= 100.0):
        raise InputError(f"em_heat_reduction_pct: expected 0..100, got {em_heat_reduction_pct}")
    if drive_offs_per_day is not None and drive_offs_per_km is not None:
        raise InputError("give drive-offs per day or per km, not both")
    if drive_offs_per_day is not None:
        if not (drive_offs_per_day >= 0.0 and math.isfinite(drive_offs_per_day)):
            raise InputError(f"drive_offs_per_day: expected >= 0, got {drive_offs_per_day}")
        n_km = drive_offs_per_day * days_per_year / km_per_year
    elif drive_offs_per_km is not None:
        if not (drive_offs_per_km >= 0.0 and math.isfinite(drive_offs_per_km)):
            raise InputError(f"drive_offs_per_km: expected >= 0, got {drive_offs_per_km}")
        n_km = drive_offs_per_km
    else:
        n_km = DRIVEOFF_SHARE_PCT / 100.0 * HEAT_PER_KM_J / HEAT_PER_DRIVEOFF_J
    q_do_km = n_km * heat_per_driveoff_J
    if q_do_km >= heat_per_km_J:
        # equal: the shifts would heat the clutch not at all, and a full EM reduction made
        # the lifetime infinite (a ZeroDivisionError traceback, review)
        what = "exceeds" if q_do_km > heat_per_km_J else "equals"
        raise InputError(
            f"drive-off heat per km ({q_do_km / 1e3:.4g} kJ/km) {what} the total heat per km "
            f"({heat_per_km_J / 1e3:.4g} kJ/km): the gear shifts heat the clutch too, so the "
            "drive-offs' share must stay below 100 %; check the drive-off frequency and heats"
        )
    share = q_do_km / heat_per_km_J
    saved = share * em_heat_reduction_pct / 100.0
    return LifetimeShare(
        drive_offs_per_km=n_km,
        heat_per_km_J=heat_per_km_J,
        heat_per_driveoff_J=heat_per_driveoff_J,
        driveoff_share_pct=100.0 * share,
        lifetime_km=lifetime_km,
        lifetime_years=lifetime_km / km_per_year,
        lifetime_energy_J=lifetime_km * heat_per_km_J,
        lifetime_drive_offs=lifetime_km * n_km,
        em_heat_reduction_pct=em_heat_reduction_pct,
        heat_share_saved_pct=100.0 * saved,
        life_extension_pct=100.0 * (1.0 / (1.0 - saved) - 1.0),
    )


@dataclass(frozen=True)
class RulEstimate:
    """Remaining-useful-life estimate (energies in J, distances in km)."""

    health: float
    lifetime_energy_J: float
    remaining_energy_J: float
    remaining_km: float
    phase: str

    def as_dict(self) -> dict[str, float | str]:
        """Plain dict for JSON output."""
        return dict(self.__dict__)


def remaining_useful_life(
    slope_per_rad_s: float,
    energy_J: float,
    heat_per_km_J: float = HEAT_PER_KM_J,
    lifetime_km: float = LIFETIME_KM,
) -> RulEstimate:
    """Extrapolate the remaining useful life from a measured CoF slope and energy (4.3.2).

    The measured slope (Eq. 4.34, [1/(rad/s)]) is located on the falling branch of the
    model's slope curve, giving the health state x; this clutch's own lifetime energy is
    then ``E / x`` and the remaining energy ``E / x - E`` (the clutch is assumed to keep
    ageing at its past rate per joule). Beyond the model range (x > 1) the remaining life
    is 0. A slope above the run-in peak is ambiguous (still running in): the nominal
    lifetime energy is used instead.

    Parameters
    ----------
    slope_per_rad_s : float
        Measured CoF slope [1/(rad/s)].
    energy_J : float
        Cumulative dissipated energy so far [J], > 0.
    heat_per_km_J : float
        Expected future heat per km [J/km], to express the remainder in km.
    lifetime_km : float
        Design mileage [km]: with ``heat_per_km_J`` the nominal lifetime energy used on the
        (ambiguous) run-in branch.
    """
    from scipy.optimize import brentq

    if not (math.isfinite(energy_J) and energy_J > 0.0):
        raise InputError(f"energy: expected a positive cumulative energy in J, got {energy_J}")
    if not math.isfinite(slope_per_rad_s):
        raise InputError(f"slope: expected a finite number, got {slope_per_rad_s}")
    xs = np.linspace(0.0, 1.0, 1001)
    s = cof_slope(xs)
    k = int(np.argmax(s))
    if slope_per_rad_s >= s[k]:
        e_life = lifetime_energy_J(lifetime_km=lifetime_km, heat_per_km_J=heat_per_km_J)
        x = energy_J / e_life
        phase = "run-in"
    elif slope_per_rad_s <= s[-1]:
        x = 1.0
        e_life = energy_J
        phase = "end of life"
    else:
        x = float(brentq(lambda h: float(cof_slope(h)) - slope_per_rad_s, xs[k], 1.0))
        e_life = energy_J / x
        phase = "degrading" if slope_per_rad_s >= 0 else "degrading, negative slope"
    rem = max(e_life - energy_J, 0.0)
    return RulEstimate(
        health=x,
        lifetime_energy_J=e_life,
        remaining_energy_J=rem,
        remaining_km=rem / heat_per_km_J,
        phase=phase,
    )


def plot_degradation(path) -> None:
    """Write the characteristic diagram (Fig. 4.14) and the CoF-slope curve (Fig. 4.12) as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    from psychodrive._io import atomic_write_bytes

    sns.set_theme(style="whitegrid")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    w = np.linspace(0.0, 60.0, 61)
    pal = sns.color_palette("viridis", 6)
    for i, x in enumerate(np.linspace(0.0, 1.0, 6)):
        ax1.plot(w, cof(w, x), color=pal[i], label=f"E/E_life = {x:.1f}")
    ax1.set_xlabel("sliding speed Δω [rad/s]")
    ax1.set_ylabel("CoF μ [-]")
    ax1.set_title("CoF over sliding speed per health state (Eq. 4.35)")
    ax1.legend(fontsize=8)
    xs = np.linspace(0.0, 1.0, 201)
    ax2.plot(100 * xs, cof_slope(xs) * 1e4, color="C3")
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.axvline(100 * zero_crossing_health(), color="k", ls="--", lw=0.8)
    ax2.set_xlabel("cumulative dissipated energy [% of lifetime]")
    ax2.set_ylabel("CoF slope [1e-4 per rad/s]")
    ax2.set_title("CoF slope (Eq. 4.34), reconstructed")
    fig.tight_layout()
    from driveoff_sim.params import stamped_png

    atomic_write_bytes(path, stamped_png(fig, 110))
