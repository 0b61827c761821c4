"""Drive-off metrics: ONE function for simulated and measured drive-offs (thesis 2.1, 5.1).

:func:`driveoff_metrics` takes a time series (``time_s`` and ``acceleration_mps2`` at
least) and returns the metrics of the common contract (:data:`METRIC_NAMES`).

Definitions
-----------
* **Pedal step** ``t0``: first sample where ``app_pct`` exceeds ``pedal_threshold_pct``;
  without a pedal column, the first sample of the trace.
* **End of the drive-off** ``t_end``: clutch lock-up (thesis 2.1), i.e. the first sample
  after ``t0`` where the clutch output plate speed ``clutch_speed_rpm`` comes within
  ``sync_tolerance_rpm`` of ``engine_speed_rpm`` (and is above 50 rpm). For a
  purely electric drive-off the clutch stays open and the same criterion marks the
  moment the engine *would* synchronise: the output plate, driven by the wheels, has
  reached the engine speed that the controller keeps on the drive-off target — so both
  drive-offs end at equal vehicle kinematics. Without speed columns the end is unknown:
  ``duration_s`` is NaN and the whole trace is the window.
* **Window**: ``[t0, t_end]``; every other metric is evaluated on it.
* ``max_acceleration_mps2``: first local maximum of the acceleration, smoothed by a
  centred 50 ms moving average, whose prominence is at least 5 % of the acceleration
  range of the window and :data:`NOISE_PROMINENCE` standard deviations of the noise left
  in the smoothed signal (so numerical or sensor ripple and noise do not count); if there
  is none, the largest smoothed acceleration of the window. A measured, noisy signal can
  be low-pass filtered first (``lowpass_hz``, :func:`lowpass`). The value reported is the raw
  maximum within the 50 ms around that point.
* ``mean_jerk_mps3``: slope of the least-squares line of acceleration over time through
  the samples between the first crossings of 15 % and 85 % of the maximum (raw signal,
  before the maximum).
* ``response_time_ms``: from ``t0`` to the first (interpolated) crossing of 15 % of the
  maximum acceleration.
* ``velocity_after_mps``: speed at ``t_end`` (``speed_mps``, else the integrated
  acceleration).
* ``engine_speed_plateau_rpm`` / ``engine_speed_flare_rpm``: if the engine speed has a
  local maximum (prominence >= 20 rpm) in the window, the flare is that maximum minus the
  lowest speed after it (the plateau it falls back to); otherwise the plateau is the
  speed at the knee of the initial rise (where its rate first drops below 25 % of the peak
  rate) and the flare is 0.
* torques: maximum engine and motor torque, time-mean clutch torque over the window.
* ``heat_J``: integral of clutch torque x slip speed (Eq. 4.28) over the window;
  ``max_clutch_temperature_C``: maximum of ``clutch_temperature_C`` in the window.
* ``fuel_g``, ``electric_energy_J``: integrals of ``fuel_flow_gps`` and
  ``battery_power_W`` (chemical power drawn from the battery, positive = discharge).
* ``overall_efficiency_pct`` (Eq. 5.1): vehicle kinetic energy at ``t_end`` over the
  chemical plus (positive) electric energy in.
* ``ice_efficiency_pct``: positive engine work (torque x engine speed) over the fuel
  energy of the window (thesis 5.1.2: 10.37 % / 14.81 % without EM at 10 / 20 % APP).
* ``em_efficiency_pct``: motoring work of the EM (torque x ``em_speed_rpm``, positive
  part) over the electric energy drawn from the battery in the window, i.e. battery to
  shaft (thesis 5.1.2: about 74-75 % in the electric drive-offs); NaN without motoring.

Metrics whose columns are missing are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from psychodrive.errors import InputError

__all__ = [
    "METRIC_NAMES",
    "driveoff_metrics",
    "read_trace_csv",
    "REQUIRED_COLUMNS",
    "OPTIONAL_COLUMNS",
    "METRIC_NEEDS",
    "NOISE_PROMINENCE",
    "NOISE_NOTE_FRACTION",
    "acceleration_noise",
    "lowpass",
    "noise_note",
]

METRIC_NAMES = (
    "max_acceleration_mps2",
    "mean_jerk_mps3",
    "response_time_ms",
    "duration_s",
    "velocity_after_mps",
    "engine_speed_plateau_rpm",
    "engine_speed_flare_rpm",
    "max_engine_torque_Nm",
    "max_em_torque_Nm",
    "mean_clutch_torque_Nm",
    "heat_J",
    "max_clutch_temperature_C",
    "fuel_g",
    "electric_energy_J",
    "overall_efficiency_pct",
    "ice_efficiency_pct",
    "em_efficiency_pct",
)
REQUIRED_COLUMNS = ("time_s", "acceleration_mps2")
#: Longest time from the pedal step to the first sample after it for which an acceleration
#: already at the 15 % level counts as the car's own roll (downhill), the 15/85 % levels
#: then being those of the rise from it [s]: no driveline torque builds up that fast (a
#: 200 Hz trace's 0.0050000000000000044 s step counts; quick review).
BASELINE_MAX_S = 0.005
#: The optional columns each metric needs (a metric is NaN without them).
METRIC_NEEDS: dict[str, tuple[str, ...]] = {
    "duration_s": ("engine_speed_rpm", "clutch_speed_rpm"),
    "engine_speed_plateau_rpm": ("engine_speed_rpm",),
    "engine_speed_flare_rpm": ("engine_speed_rpm",),
    "max_engine_torque_Nm": ("engine_torque_Nm",),
    "max_em_torque_Nm": ("em_torque_Nm",),
    "mean_clutch_torque_Nm": ("clutch_torque_Nm",),
    "heat_J": ("clutch_torque_Nm", "engine_speed_rpm", "clutch_speed_rpm"),
    "max_clutch_temperature_C": ("clutch_temperature_C",),
    "fuel_g": ("fuel_flow_gps",),
    "electric_energy_J": ("battery_power_W",),
    "overall_efficiency_pct": ("fuel_flow_gps",),
    "ice_efficiency_pct": ("fuel_flow_gps", "engine_torque_Nm", "engine_speed_rpm"),
    "em_efficiency_pct": ("em_torque_Nm", "em_speed_rpm", "battery_power_W"),
}
OPTIONAL_COLUMNS = (
    "app_pct",
    "speed_mps",
    "engine_speed_rpm",
    "clutch_speed_rpm",
    "engine_torque_Nm",
    "em_torque_Nm",
    "em_speed_rpm",
    "clutch_torque_Nm",
    "clutch_temperature_C",
    "fuel_flow_gps",
    "battery_power_W",
)
RPM = math.pi / 30.0
#: Plausible range and unit of each trace column (a measured drive-off of a road vehicle;
#: generous, to catch unit slips and corrupted cells, not to judge the car).
TRACE_BOUNDS: dict[str, tuple[float, float, str]] = {
    # absolute clocks are fine (a logger's Unix time, 1.7e9 s; diff review)
    "time_s": (-1.0e12, 1.0e12, "s"),
    "acceleration_mps2": (-100.0, 100.0, "m/s^2"),
    "app_pct": (-10.0, 110.0, "%"),
    "speed_mps": (-150.0, 150.0, "m/s"),
    "engine_speed_rpm": (-5.0e4, 5.0e4, "rpm"),
    "clutch_speed_rpm": (-5.0e4, 5.0e4, "rpm"),
    "em_speed_rpm": (-1.0e5, 1.0e5, "rpm"),
    "engine_torque_Nm": (-1.0e4, 1.0e4, "N m"),
    "em_torque_Nm": (-1.0e4, 1.0e4, "N m"),
    "clutch_torque_Nm": (-1.0e4, 1.0e4, "N m"),
    "clutch_temperature_C": (-100.0, 2000.0, "degC"),
    "fuel_flow_gps": (-1.0e3, 1.0e3, "g/s"),
    "battery_power_W": (-1.0e7, 1.0e7, "W"),
}
#: A local maximum of the smoothed acceleration must stand out by this many standard
#: deviations of its noise (the raw sample noise over the square root of the smoothing
#: window's samples) besides 5 % of the range: a 100 Hz trace with a 0.05 m/s^2
#: accelerometer noise made a noise peak before the rise the "first maximum" (20 % APP:
#: 0.17 instead of 1.10 m/s^2, mean jerk NaN; 4 sigma still 1 run in 4, 6 none of 30).
NOISE_PROMINENCE = 6.0
#: ``driveoff-sim metrics`` notes the noise when it exceeds this share of the maximum
#: acceleration (the raw maximum and the 15 % crossing are biased by it).
NOISE_NOTE_FRACTION = 0.02
#: Standard deviation of white noise after :func:`lowpass`, per unit input and per
#: sqrt(f_c / f_s) (measured: 1.29-1.33 for f_c / f_s from 0.002 to 0.2).
LOWPASS_NOISE_GAIN = 1.3
#: Width of the moving average before the first-maximum search [s].
SMOOTH_S = 0.05


def _smoothing_samples(step_s: float, smooth_s: float = SMOOTH_S) -> int:
    """Samples of the ``smooth_s`` moving average at the median sample step ``step_s``."""
    return max(1, int(round(smooth_s / step_s)))


def acceleration_noise(acc: np.ndarray, n_smooth: int) -> float:
    """Standard deviation of the sample noise of a signal [its unit].

    Robust estimate from the residual of the centred ``n_smooth``-sample moving average:
    white noise of standard deviation σ leaves a residual of σ √(1 − 1/n); the median
    absolute deviation (× 1.4826) ignores the few samples where the signal itself bends
    within the window (a peak). A smooth signal (a simulated trace at 1 ms) gives ~0, and
    so does a trace too coarse to tell noise from signal (one sample per window).

    Parameters
    ----------
    acc : numpy.ndarray
        Samples of the signal (e.g. acceleration [m/s²]).
    n_smooth : int
        Samples of the moving average.

    Returns
    -------
    float
        σ estimate [unit of ``acc``]; 0 for ``n_smooth`` < 3 or fewer than 3 samples.
    """
    a = np.asarray(acc, dtype=float)
    if n_smooth < 3 or a.size < 3:
        return 0.0
    r = a - _moving_average(a, n_smooth)
    mad = float(np.median(np.abs(r - np.median(r))))
    return 1.4826 * mad / math.sqrt(1.0 - 1.0 / n_smooth)


def noise_note(trace: pd.DataFrame, max_acceleration_mps2: float, source: str) -> str:
    """A note for a trace whose acceleration noise biases the metrics, or ``""``.

    Parameters
    ----------
    trace : DataFrame
        With ``time_s`` [s] and ``acceleration_mps2`` [m/s²].
    max_acceleration_mps2 : float
        The trace's maximum acceleration metric [m/s²].
    source : str
        The file, named in the note.

    Returns
    -------
    str
        Empty when the noise is below :data:`NOISE_NOTE_FRACTION` of the maximum.
    """
    t = np.asarray(trace["time_s"], dtype=float)
    a = np.asarray(trace["acceleration_mps2"], dtype=float)
    if t.size < 3 or not math.isfinite(max_acceleration_mps2) or max_acceleration_mps2 <= 0:
        return ""
    sigma = acceleration_noise(a, _smoothing_samples(float(np.median(np.diff(t)))))
    if sigma <= NOISE_NOTE_FRACTION * max_acceleration_mps2:
        return ""
    return (
        f"note: {source}: acceleration_mps2 has a sample noise of σ ≈ {sigma:.3g} m/s² "
        f"({100.0 * sigma / max_acceleration_mps2:.1f} % of its maximum): the maximum, the "
        "15 %/85 % crossings and the mean jerk are read from the signal and biased by it; "
        "--lowpass-hz 10 filters it first (README: metrics)"
    )


def lowpass(t: np.ndarray, y: np.ndarray, cutoff_hz: float, *, source: str = "trace") -> np.ndarray:
    """Zero-phase low-pass filter of a sampled signal (2nd-order Butterworth, forward and back).

    The filter runs at the median sample rate; a trace with uneven steps is interpolated
    onto that even grid and back.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times [s], increasing.
    y : numpy.ndarray
        Samples (e.g. acceleration [m/s²]).
    cutoff_hz : float
        Cut-off frequency [Hz], below half the sample rate.
    source : str
        Named in error messages.

    Returns
    -------
    numpy.ndarray
        The filtered samples at ``t``.

    Raises
    ------
    InputError
        A cut-off that is not positive or not below half the sample rate, or fewer than
        10 samples.
    """
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size < 10:
        raise InputError(f"{source}: --lowpass-hz needs at least 10 samples, got {t.size}")
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < 0.5 * fs):
        raise InputError(
            f"--lowpass-hz {cutoff_hz:g}: expected a cut-off in (0, {0.5 * fs:.6g}) Hz, below "
            f"half the sample rate of {source} ({fs:.6g} Hz)"
        )
    sos = butter(2, cutoff_hz, fs=fs, output="sos")
    even = np.allclose(np.diff(t), dt, rtol=1e-3, atol=1e-9)
    tg = t if even else np.arange(t[0], t[-1] + 0.5 * dt, dt)
    yg = y if even else np.interp(tg, t, y)
    yf = sosfiltfilt(sos, yg, padlen=min(3 * (2 * len(sos) + 1), yg.size - 1))
    return yf if even else np.interp(t, tg, yf)


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _moving_average(y: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples, shrinking at the ends."""
    if n <= 1:
        return y.copy()
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(y.size)
    lo = np.maximum(i - n // 2, 0)
    hi = np.minimum(i - n // 2 + n, y.size)
    return (c[hi] - c[lo]) / (hi - lo)


def first_peak(y: np.ndarray, prominence: float) -> int:
    """Index of the first local maximum of ``y`` with at least ``prominence``, or -1.

    Prominence as in ``scipy.signal.find_peaks``: the height of the peak above the higher
    of the two lowest points between it and the nearest higher sample on either side (or
    the end of the signal). A flat top counts at its middle sample (rounded down).
    """
    n = y.size
    if n < 3:
        return -1
    d = np.diff(y)
    # candidate tops: rise into the sample, then a fall (after an optional flat stretch)
    nz = np.nonzero(d)[0]
    if nz.size < 2:
        return -1
    sgn = np.sign(d[nz])
    tops = nz[1:][(sgn[:-1] > 0) & (sgn[1:] < 0)]  # index of the first falling step
    for k in tops:
        # first index of the flat top that ends at k
        i = int(nz[np.searchsorted(nz, k) - 1]) + 1
        h = y[i]
        left = np.nonzero(y[:i] > h)[0]
        lmin = y[(left[-1] + 1 if left.size else 0) : i + 1].min()
        right = np.nonzero(y[k + 1 :] > h)[0]
        rmin = y[k : (k + 1 + right[0]) if right.size else n].min()
        if h - max(lmin, rmin) >= prominence:
            return (i + int(k)) // 2  # middle of a flat top, as scipy.signal.find_peaks
    return -1


def _crossing(t: np.ndarray, a: np.ndarray, level: float) -> tuple[float, int]:
    """First interpolated time where ``a`` reaches ``level`` and the index of that sample."""
    idx = np.nonzero(a >= level)[0]
    if idx.size == 0:
        return math.nan, -1
    i = int(idx[0])
    if i == 0:
        return float(t[0]), 0
    a0, a1 = a[i - 1], a[i]
    w = (level - a0) / (a1 - a0) if a1 != a0 else 1.0
    return float(t[i - 1] + w * (t[i] - t[i - 1])), i


def _plain(value: Any) -> Any:
    """A numpy scalar as the Python value (for error messages: ``inf``, not ``np.float64(inf)``)."""
    return value.item() if isinstance(value, np.generic) else value


def _validate(df: pd.DataFrame, source: str) -> dict[str, np.ndarray]:
    for col in REQUIRED_COLUMNS:
        if col not in df.columns:
            hint = ""
            if len(df.columns) == 1 and any(c in str(df.columns[0]) for c in ";\t"):
                hint = " (the header looks semicolon- or tab-separated; expected commas)"
            raise InputError(
                f"{source}: missing column '{col}'; a drive-off trace needs at least "
                f"{', '.join(REQUIRED_COLUMNS)}{hint}"
            )
    from psychodrive._read import file_row

    cols: dict[str, np.ndarray] = {}
    for col in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS):
        if col not in df.columns:
            continue
        ser = df[col]
        if pd.api.types.is_numeric_dtype(ser.dtype) and not pd.api.types.is_bool_dtype(ser.dtype):
            vals = ser.to_numpy(dtype=float)
        else:
            vals = pd.to_numeric(ser, errors="coerce").to_numpy(dtype=float)
        bad = np.nonzero(~np.isfinite(vals))[0]
        if bad.size:
            row = file_row(df, int(bad[0]))  # file line (blank lines, multi-line fields)
            raw = df[col].iloc[bad[0]]
            got = "an empty or NaN cell" if pd.isna(raw) else repr(_plain(raw))
            raise InputError(
                f"{source}: column '{col}', row {row}: expected a finite number, got {got}"
            )
        lo, hi, unit = TRACE_BOUNDS[col]
        out = np.nonzero((vals < lo) | (vals > hi))[0]
        if out.size:
            # 1e308 rpm gave heat_J inf and an overflow warning, exit 0 (fuzz review)
            row = file_row(df, int(out[0]))
            raise InputError(
                f"{source}: column '{col}', row {row}: {vals[out[0]]:.6g} {unit} is outside the "
                f"plausible range {lo:g}..{hi:g} {unit}"
            )
        cols[col] = vals
    t = cols["time_s"]
    if t.size < 5:
        raise InputError(f"{source}: a drive-off trace needs at least 5 samples, got {t.size}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        # the file line (blank lines and multi-line fields counted), as for a bad cell
        row = file_row(df, int(np.nonzero(dt <= 0)[0][0]) + 1)
        raise InputError(f"{source}: column 'time_s', row {row}: time must increase strictly")
    step = float(np.median(dt))
    # a relative tolerance: a 100 kHz trace at t = 5 s has a median step of 9.9999999996e-06
    if not MIN_MEDIAN_STEP_S * (1.0 - 1e-6) <= step <= MAX_MEDIAN_STEP_S * (1.0 + 1e-6):
        # times in ms (or µs) gave a 1590 s drive-off or a 1.3e7 % efficiency (review)
        raise InputError(
            f"{source}: column 'time_s': the median sample step is {step:.3g} s, expected "
            f"{MIN_MEDIAN_STEP_S:g} to {MAX_MEDIAN_STEP_S:g} s; are the times in seconds?"
        )
    return cols


#: Bounds of the median sample step of a trace [s]: a drive-off's jerk needs samples at
#: most 0.5 s apart, and below 10 µs the times are rather in another unit.
MIN_MEDIAN_STEP_S = 1e-5
MAX_MEDIAN_STEP_S = 0.5


def driveoff_metrics(
    trace: pd.DataFrame | Mapping[str, Any],
    *,
    vehicle_mass_kg: float | None = None,
    fuel_lhv_J_per_g: float | None = None,
    sync_tolerance_rpm: float = 10.0,
    pedal_threshold_pct: float = 1.0,
    smooth_s: float = SMOOTH_S,
    lowpass_hz: float | None = None,
    source: str = "trace",
) -> dict[str, float]:
    """Drive-off metrics of a time series (definitions in the module docstring).

    Parameters
    ----------
    trace : DataFrame or mapping of columns
        ``time_s`` [s] and ``acceleration_mps2`` [m/s^2]; optional ``app_pct`` [%],
        ``speed_mps``, ``engine_speed_rpm``, ``clutch_speed_rpm`` [rpm], ``engine_torque_Nm``,
        ``em_torque_Nm``, ``clutch_torque_Nm`` [N m], ``clutch_temperature_C`` [degC],
        ``fuel_flow_gps`` [g/s], ``battery_power_W`` [W].
    vehicle_mass_kg : float, optional
        Mass for the kinetic energy of Eq. 5.1 [kg]; default the shipped vehicle's.
    fuel_lhv_J_per_g : float, optional
        Lower heating value [J/g]; default the shipped vehicle's.
    sync_tolerance_rpm : float
        Speed difference counted as lock-up/synchronisation [rpm].
    pedal_threshold_pct : float
        Pedal position that marks the pedal step [%].
    smooth_s : float
        Width of the centred moving average applied to the acceleration before its first
        local maximum is searched [s] (the value, the 15 %/85 % crossings and the jerk
        use the signal itself).
    lowpass_hz : float, optional
        Filter the acceleration first with :func:`lowpass` at this cut-off [Hz] (for a
        measured, noisy signal; a simulated trace needs none).
    source : str
        Name used in error messages (file name).

    Returns
    -------
    dict
        ``{name: value}`` for every name of :data:`METRIC_NAMES` (NaN when the
        needed columns are absent).

    Raises
    ------
    InputError
        Missing required columns, non-numeric or non-finite values, non-increasing
        time, too few samples, no acceleration response.
    """
    df = trace if isinstance(trace, pd.DataFrame) else pd.DataFrame(dict(trace))
    cols = _validate(df, source)
    if vehicle_mass_kg is None or fuel_lhv_J_per_g is None:
        from driveoff_sim.params import default_vehicle

        v = default_vehicle()
        vehicle_mass_kg = v.vehicle.mass_kg if vehicle_mass_kg is None else vehicle_mass_kg
        fuel_lhv_J_per_g = v.ice.fuel_lhv_J_per_g if fuel_lhv_J_per_g is None else fuel_lhv_J_per_g
    t = cols["time_s"]
    acc = cols["acceleration_mps2"]
    acc_raw = acc
    if lowpass_hz is not None:
        acc = lowpass(t, acc, float(lowpass_hz), source=source)
    nan = math.nan
    out = dict.fromkeys(METRIC_NAMES, nan)

    # pedal step
    i0 = 0
    if "app_pct" in cols:
        on = np.nonzero(cols["app_pct"] > pedal_threshold_pct)[0]
        if on.size == 0:
            raise InputError(
                f"{source}: column 'app_pct' never exceeds {pedal_threshold_pct} %: no pedal step"
            )
        i0 = int(on[0])
    t0 = t[i0]
    # end of drive-off
    i_end = t.size - 1
    have_speeds = "engine_speed_rpm" in cols and "clutch_speed_rpm" in cols
    if have_speeds:
        ne, nc = cols["engine_speed_rpm"], cols["clutch_speed_rpm"]
        ok = (np.abs(ne - nc) <= sync_tolerance_rpm) & (nc > 50.0)
        ok[: i0 + 1] = False
        hit = np.nonzero(ok)[0]
        if hit.size:
            i_end = int(hit[0])
            out["duration_s"] = float(t[i_end] - t0)
    sl = slice(i0, i_end + 1)
    tw, aw = t[sl], acc[sl]
    if tw.size < 3:
        raise InputError(f"{source}: the drive-off window has fewer than 3 samples")
    if aw.max() <= 0.0:
        raise InputError(
            f"{source}: column 'acceleration_mps2' never becomes positive after the pedal step"
        )
    # centred moving average over smooth_s: ripple (numerical or sensor) must not count
    # as a local maximum (the smoothed signal only selects the peak)
    step = float(np.median(np.diff(tw)))
    n_sm = _smoothing_samples(step, smooth_s)
    asm = _moving_average(aw, n_sm)
    a_range = float(asm.max() - asm.min())
    # the noise left in the smoothed signal: the moving average's 1/sqrt(n), or the
    # filter's (white noise through the forward-backward 2nd-order Butterworth keeps
    # 1.29 sqrt(f_c / f_s) of its standard deviation; the filtered noise is too smooth
    # for the estimate, so it is taken from the signal before the filter)
    if lowpass_hz is None:
        noise = acceleration_noise(aw, n_sm) / math.sqrt(n_sm)
    else:
        gain = LOWPASS_NOISE_GAIN * math.sqrt(float(lowpass_hz) * step)
        noise = acceleration_noise(acc_raw[sl], n_sm) * min(gain, 1.0 / math.sqrt(n_sm))
    ipk = first_peak(asm, max(0.05 * a_range, NOISE_PROMINENCE * noise, 1e-3))
    if ipk < 0 or asm[ipk] <= 0.0:  # a local maximum below zero is no acceleration peak
        ipk = int(np.argmax(asm))
    # the value: the raw maximum within the smoothing window around the smoothed peak
    h = n_sm // 2
    amax = float(aw[max(ipk - h, 0) : ipk + h + 1].max())
    out["max_acceleration_mps2"] = amax
    jpk = max(ipk - h, 0) + int(np.argmax(aw[max(ipk - h, 0) : ipk + h + 1]))
    # the 15 %/85 % levels of the rise to the peak; where the car already accelerates at
    # the first sample after the pedal step at the 15 % level (a downhill roll from the
    # step: no driveline responds within one step), the rise is measured from that
    # acceleration, not from 0 (the step itself gave a response time of a fraction of
    # one step and a mean jerk of the step over dt: 2783 m/s^3 at 1 ms, 27 831 at 0.1 ms
    # at -30 % grade, physics review)
    # (within BASELINE_MAX_S of the step, so a coarsely sampled trace whose first sample
    # already holds the driveline's rise keeps the levels from 0: at 0.1 s sampling a flat
    # drive-off's response time moved from 90 to 175 ms; diff review)
    base, j0 = 0.0, 0
    if jpk >= 2 and aw[1] >= 0.15 * amax and tw[1] - tw[0] <= BASELINE_MAX_S * (1.0 + 1e-6):
        base, j0 = float(aw[1]), 1
    lo, hi = base + 0.15 * (amax - base), base + 0.85 * (amax - base)
    t15, i15 = _crossing(tw[j0 : jpk + 1], aw[j0 : jpk + 1], lo)
    t85, i85 = _crossing(tw[j0 : jpk + 1], aw[j0 : jpk + 1], hi)
    i15, i85 = (i15 + j0 if i15 >= 0 else i15), (i85 + j0 if i85 >= 0 else i85)
    out["response_time_ms"] = (t15 - t0) * 1e3
    if i15 >= 0 and i85 - i15 >= 1:
        tt = tw[i15 : i85 + 1]
        aa = aw[i15 : i85 + 1]
        tc = tt - tt.mean()
        slope = float(np.dot(tc, aa - aa.mean()) / np.dot(tc, tc))  # least-squares slope
    elif t85 > t15:
        slope = 0.7 * (amax - base) / (t85 - t15)
    else:
        slope = nan
    out["mean_jerk_mps3"] = float(slope)
    if "speed_mps" in cols:
        v_end = float(cols["speed_mps"][i_end])
    else:
        v_end = float(np.sum(0.5 * (acc[1 : i_end + 1] + acc[:i_end]) * np.diff(t[: i_end + 1])))
    out["velocity_after_mps"] = v_end
    if "engine_speed_rpm" in cols:
        nw = cols["engine_speed_rpm"][sl]
        j = first_peak(nw, 20.0)
        if 0 <= j < nw.size - 1:
            low = float(nw[j:].min())
            out["engine_speed_plateau_rpm"] = low
            out["engine_speed_flare_rpm"] = float(nw[j] - low)
        else:
            rate = np.gradient(nw, tw)
            jr = int(np.argmax(rate))
            knee = np.nonzero(rate[jr:] < 0.25 * rate[jr])[0]
            j = jr + int(knee[0]) if knee.size else nw.size - 1
            out["engine_speed_plateau_rpm"] = float(nw[j])
            out["engine_speed_flare_rpm"] = 0.0
    if "engine_torque_Nm" in cols:
        out["max_engine_torque_Nm"] = float(cols["engine_torque_Nm"][sl].max())
    if "em_torque_Nm" in cols:
        out["max_em_torque_Nm"] = float(cols["em_torque_Nm"][sl].max())
    span = float(tw[-1] - tw[0])
    if "clutch_torque_Nm" in cols:
        tq = cols["clutch_torque_Nm"][sl]
        out["mean_clutch_torque_Nm"] = _trapz(tq, tw) / span if span > 0 else float(tq[0])
        if have_speeds:
            slip = (cols["engine_speed_rpm"][sl] - cols["clutch_speed_rpm"][sl]) * RPM
            out["heat_J"] = _trapz(tq * slip, tw)
    if "clutch_temperature_C" in cols:
        out["max_clutch_temperature_C"] = float(cols["clutch_temperature_C"][sl].max())
    if "fuel_flow_gps" in cols:
        out["fuel_g"] = _trapz(cols["fuel_flow_gps"][sl], tw)
    if "battery_power_W" in cols:
        out["electric_energy_J"] = _trapz(cols["battery_power_W"][sl], tw)
    if "fuel_flow_gps" in cols:
        e_el = out["electric_energy_J"] if "battery_power_W" in cols else 0.0
        e_in = out["fuel_g"] * fuel_lhv_J_per_g + max(e_el, 0.0)
        if e_in > 0:
            out["overall_efficiency_pct"] = 100.0 * 0.5 * vehicle_mass_kg * v_end**2 / e_in
        if "engine_torque_Nm" in cols and "engine_speed_rpm" in cols:
            e_fuel = out["fuel_g"] * fuel_lhv_J_per_g
            p_ice = np.maximum(
                cols["engine_torque_Nm"][sl] * cols["engine_speed_rpm"][sl] * RPM, 0.0
            )
            if e_fuel > 0:
                out["ice_efficiency_pct"] = 100.0 * _trapz(p_ice, tw) / e_fuel
    if {"em_torque_Nm", "em_speed_rpm", "battery_power_W"} <= set(cols):
        p_em = np.maximum(cols["em_torque_Nm"][sl] * cols["em_speed_rpm"][sl] * RPM, 0.0)
        w_em = _trapz(p_em, tw)
        e_drawn = _trapz(np.maximum(cols["battery_power_W"][sl], 0.0), tw)
        if w_em > 0 and e_drawn > 0:
            out["em_efficiency_pct"] = 100.0 * w_em / e_drawn
    return out


def read_trace_csv(path: str) -> pd.DataFrame:
    """Read a measured drive-off trace CSV with a clear error when it cannot be parsed."""
    from psychodrive._read import read_csv_table

    return read_csv_table(path, "trace file", number_columns=(*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS))
