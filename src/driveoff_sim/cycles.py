"""Driving cycles: the shipped WLTC Class 3b, its urban slice, constant-acceleration upshift runs, user CSVs.

A cycle is a speed trace over time, sampled at arbitrary but strictly increasing
instants; the simulator interpolates it linearly, so the desired acceleration is
the slope of the current segment (thesis 4.4.2, ``a_des``).

The WLTC Class 3b trace ships as package data (``data/wltc_class3b.csv``, with its
provenance note ``data/wltc_class3b.README.md``). The *urban* slice used for the
fuel-improvement study (thesis 5.1.2, Fig. 5.6) is defined by :data:`URBAN_SLICE_S`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from psychodrive._read import read_csv_table
from psychodrive.errors import InputError
from psychodrive.errors import shown as shown_value

__all__ = [
    "ACC_RANGE_MPS2",
    "check_acceleration",
    "Cycle",
    "URBAN_SLICE_S",
    "MAX_GAP_S",
    "wltc3b",
    "urban",
    "constant_acceleration",
    "load_cycle_csv",
    "get_cycle",
    "cycle_from_arrays",
]

#: Urban slice of WLTC 3b [s]: inclusive start and end sample times (see data/wltc_class3b.README.md).
URBAN_SLICE_S: tuple[int, int] = (130, 310)
#: Largest admissible time step of a user cycle [s]; a longer step is reported as a gap.
MAX_GAP_S: float = 10.0
#: Smallest admissible time step of a cycle [s]: the simulator's fine step (1 ms).
MIN_STEP_S: float = 0.001
#: Largest admissible speed of a cycle [m/s] (250 km/h).
MAX_SPEED_MPS: float = 250.0 / 3.6
#: Largest admissible road grade magnitude [%].
MAX_GRADE_PCT: float = 30.0


@dataclass(frozen=True)
class Cycle:
    """A driving cycle.

    Attributes
    ----------
    name : str
        Short name (``wltc3b``, ``urban``, ``const_0.4``, or the CSV file stem).
    time_s : numpy.ndarray
        Sample instants [s], strictly increasing, starting at 0.
    speed_mps : numpy.ndarray
        Desired vehicle speed at the samples [m/s], non-negative.
    grade_pct : numpy.ndarray
        Road grade at the samples [%] (rise over run ×100), zero if not given.
    source : str
        Where the trace came from.
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_pct: np.ndarray
    source: str

    @property
    def duration_s(self) -> float:
        """Cycle duration [s]."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Distance of the linearly interpolated trace [m] (trapezoid rule)."""
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def drive_off_times_s(self) -> np.ndarray:
        """Instants at which the trace leaves standstill [s] (start of each drive-off)."""
        v = self.speed_mps
        idx = np.nonzero((v[1:] > 0.0) & (v[:-1] <= 0.0))[0]
        return self.time_s[idx]


def _num(x: float, digits: int = 12) -> str:
    """``x`` with enough significant digits that a value just past a limit shows it
    (``250.00001``, not ``250``), without the float noise of ``repr``."""
    return f"{float(x):.{digits}g}"


def cycle_from_arrays(
    name: str,
    time_s: np.ndarray,
    speed_mps: np.ndarray,
    grade_pct: np.ndarray | None = None,
    source: str = "arrays",
    first_row: int = 1,
    speed_column: str = "speed",
    speed_unit_factor: float = 1.0,
    row_numbers: np.ndarray | None = None,
) -> Cycle:
    """Validate arrays and build a :class:`Cycle` (time shifted to start at 0).

    ``first_row`` is the row number reported for sample 0, or ``row_numbers`` gives every
    sample's row (the CSV reader passes the file's line numbers: header = row 1, blank
    lines skipped but counted); ``speed_column`` and ``speed_unit_factor`` name the speed
    column and convert m/s back to its unit in messages (3.6 for ``speed_kmh``).

    Parameters
    ----------
    name : str
        Cycle name (used in outputs and messages).
    time_s : array of float
        Sample times [s], strictly increasing, gaps at most :data:`MAX_GAP_S`.
    speed_mps : array of float
        Desired vehicle speed [m/s], non-negative.
    grade_pct : array of float, optional
        Road grade [%] (positive uphill); default level road.
    source : str
        What the arrays came from, named in messages (a file path for CSVs).
    first_row, row_numbers, speed_column, speed_unit_factor
        How messages name a sample (see above).

    Returns
    -------
    Cycle
        Time from 0 s, speed [m/s] and grade [%].

    Raises
    ------
    InputError
        On non-finite values, non-increasing time, gaps longer than :data:`MAX_GAP_S`,
        negative or implausible speeds, or implausible grades; the message names the
        sample (row) at fault.
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    g = np.zeros_like(t) if grade_pct is None else np.asarray(grade_pct, dtype=float)
    where = source
    rows = None if row_numbers is None else np.asarray(row_numbers)

    def row(i: int) -> int:
        return int(rows[i]) if rows is not None and i < rows.size else int(i + first_row)

    if t.ndim != 1 or t.shape != v.shape or t.shape != g.shape:
        raise InputError(f"{where}: time, speed and grade must be 1-D arrays of equal length")
    if t.size < 2:
        raise InputError(f"{where}: a cycle needs at least 2 samples, got {t.size}")
    for arr, col in ((t, "time_s"), (v, speed_column), (g, "grade_pct")):
        bad = np.nonzero(~np.isfinite(arr))[0]
        if bad.size:
            raise InputError(f"{where}: row {row(bad[0])}, column {col}: expected a finite number")
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0.0)[0]
    if bad.size:
        i = bad[0] + 1
        raise InputError(
            f"{where}: row {row(i)}, column time_s: time must increase strictly "
            f"(got {t[i]:g} s after {t[i - 1]:g} s)"
        )
    bad = np.nonzero(dt > MAX_GAP_S)[0]
    if bad.size:
        i = bad[0] + 1
        raise InputError(
            f"{where}: row {row(i)}, column time_s: gap of {_num(dt[i - 1])} s after "
            f"t = {_num(t[i - 1])} s (expected steps of at most {MAX_GAP_S:g} s)"
        )
    bad = np.nonzero(dt < MIN_STEP_S * (1.0 - 1e-9))[0]
    if bad.size:
        i = bad[0] + 1
        raise InputError(
            f"{where}: row {row(i)}, column time_s: step of {_num(dt[i - 1])} s after "
            f"t = {_num(t[i - 1])} s (expected steps of at least {MIN_STEP_S:g} s, the "
            "simulator's step; are the times in seconds?)"
        )
    unit = "km/h" if speed_unit_factor == 3.6 else "m/s"
    bad = np.nonzero(v < 0.0)[0]
    if bad.size:
        raise InputError(
            f"{where}: row {row(bad[0])}, column {speed_column}: expected a non-negative "
            f"speed, got {_num(v[bad[0]] * speed_unit_factor)}"
        )
    bad = np.nonzero(v > MAX_SPEED_MPS)[0]
    if bad.size:
        raise InputError(
            f"{where}: row {row(bad[0])}, column {speed_column}: "
            f"{_num(v[bad[0]] * speed_unit_factor)} {unit} exceeds "
            f"{_num(MAX_SPEED_MPS * speed_unit_factor, 3)} {unit}"
            + ("" if unit == "km/h" else f" ({MAX_SPEED_MPS * 3.6:g} km/h)")
        )
    bad = np.nonzero(np.abs(g) > MAX_GRADE_PCT)[0]
    if bad.size:
        raise InputError(
            f"{where}: row {row(bad[0])}, column grade_pct: {_num(g[bad[0]])} % outside "
            f"±{MAX_GRADE_PCT:g} %"
        )
    return Cycle(name=name, time_s=t - t[0], speed_mps=v.copy(), grade_pct=g.copy(), source=source)


def _packaged_wltc() -> pd.DataFrame:
    ref = resources.files("driveoff_sim") / "data" / "wltc_class3b.csv"
    with ref.open("r", encoding="utf-8") as fh:
        return pd.read_csv(fh)


def wltc3b() -> Cycle:
    """The WLTC Class 3b cycle (1800 s, 23.266 km, 1 Hz), from package data."""
    df = _packaged_wltc()
    return cycle_from_arrays(
        "wltc3b",
        df["time_s"].to_numpy(float),
        df["speed_kmh"].to_numpy(float) / 3.6,
        source="package data wltc_class3b.csv",
    )


def urban() -> Cycle:
    """The urban slice of WLTC 3b used by the fuel study: t = 130 … 310 s, shifted to 0 (about 1.5 km).

    Starts at standstill 8 s before a drive-off and follows the low-speed driving with
    several decelerations (thesis 5.1.2, Fig. 5.6; the exact slice is our definition).
    """
    full = wltc3b()
    t0, t1 = URBAN_SLICE_S
    mask = (full.time_s >= t0) & (full.time_s <= t1)
    return cycle_from_arrays(
        "urban",
        full.time_s[mask],
        full.speed_mps[mask],
        source=f"WLTC 3b t = {t0}..{t1} s",
    )


#: Accelerations of a constant-acceleration run [m/s^2]: at least 0.05 (30 m/s in 600 s;
#: 1e-6 ran out of memory asking 127 GiB; options review).
ACC_RANGE_MPS2 = (0.05, 5.0)


def check_acceleration(acc_mps2: float, option: str = "--acc") -> None:
    """Refuse an acceleration outside :data:`ACC_RANGE_MPS2`, naming ``option``.

    Raises
    ------
    InputError
        The value is not finite or outside the range.
    """
    lo, hi = ACC_RANGE_MPS2
    if not (math.isfinite(acc_mps2) and lo <= acc_mps2 <= hi):
        raise InputError(
            f"{option}: expected an acceleration in [{lo:g}, {hi:g}] m/s^2, got {acc_mps2!r}"
        )


def constant_acceleration(
    acc_mps2: float = 0.4,
    v_end_mps: float = 30.0,
    standstill_s: float = 1.0,
    hold_s: float = 2.0,
    dt_s: float = 0.1,
) -> Cycle:
    """Constant-acceleration run from standstill to ``v_end_mps`` (upshift study, thesis 5.2.2).

    Parameters
    ----------
    acc_mps2 : float
        Acceleration [m/s^2], in (0, 5].
    v_end_mps : float
        End speed [m/s], in (0, 70].
    standstill_s : float
        Standstill before the ramp [s].
    hold_s : float
        Constant-speed hold after the ramp [s].
    dt_s : float
        Sample spacing [s].
    """
    check_acceleration(acc_mps2)
    if not (0.0 < v_end_mps <= 70.0):
        raise InputError(f"end speed: expected (0, 70] m/s, got {v_end_mps}")
    t_ramp = v_end_mps / acc_mps2
    t = np.arange(0.0, standstill_s + t_ramp + hold_s + 0.5 * dt_s, dt_s)
    v = np.clip((t - standstill_s) * acc_mps2, 0.0, v_end_mps)
    return cycle_from_arrays(
        f"const_{acc_mps2:g}", t, v, source=f"constant {acc_mps2:g} m/s^2 to {v_end_mps:g} m/s"
    )


#: The columns a cycle CSV may have; others are ignored, except near misses of these.
CYCLE_COLUMNS: tuple[str, ...] = ("time_s", "speed_kmh", "speed_mps", "grade_pct")


def _names_a_grade(low: str) -> bool:
    """``grade``, ``slope_pct``, ``road_grade_deg``: a road grade under another name or unit
    (a word for grade, optionally after ``road`` and before a unit); ``grade_source`` or
    ``downhill_grade_pct`` are other columns."""
    words = [w for w in low.split("_") if w]
    if words[:1] == ["road"]:
        words = words[1:]
    units = {"pct", "percent", "%", "deg", "degree", "degrees", "rad"}
    return (
        bool(words)
        and words[0] in {"grade", "slope", "gradient", "incline", "steigung"}
        and set(words[1:]) <= units
    )


def _check_cycle_columns(path: Path, cols: list[str]) -> None:
    """Refuse columns that nearly name a cycle column: ``Grade_pct``, ``grade`` or
    ``slope_pct`` was ignored, so the road was flat."""
    for c in cols:
        name = str(c).strip()
        if name in CYCLE_COLUMNS:
            continue
        low = name.lower().replace(" ", "_").replace("-", "_")
        near = low if low in CYCLE_COLUMNS else None
        if near is None and _names_a_grade(low):
            near = "grade_pct"
        if near is not None and near not in cols:
            extra = " (road grade in %, rise over run x 100)" if near == "grade_pct" else ""
            raise InputError(
                f"{path}: column {name!r}: expected the name {near}{extra}; column names are "
                f"exact (cycle columns: {', '.join(CYCLE_COLUMNS)}; others are ignored)"
            )


#: Decimals a cycle CSV's time stamps are read to (1 ns; the smallest step is 1 ms).
TIME_DECIMALS = 9
#: Speeds of a cycle CSV below this are read as standstill [m/s] (float noise).
STANDSTILL_NOISE_MPS = 1e-9


def load_cycle_csv(path: str | Path) -> Cycle:
    """Read a user cycle CSV: ``time_s`` and ``speed_kmh`` or ``speed_mps``, optional ``grade_pct``.

    Parameters
    ----------
    path : str or Path
        The CSV file; ``time_s`` [s], ``speed_kmh`` [km/h] or ``speed_mps`` [m/s],
        ``grade_pct`` [%] (optional, default 0).

    Returns
    -------
    Cycle
        Named after the file's stem, time from 0 s, speed in m/s.

    Raises
    ------
    InputError
        Missing file or columns, empty or non-numeric cells, non-increasing time, gaps,
        negative speeds; the message names the file, row (the file's line: the header is
        row 1, as in ``psychodrive ingest``) and column, with values in the file's units.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; expected a cycle CSV file")
    if not path.is_file():
        raise InputError(f"{path}: cycle file not found")
    # the checked reader: ragged rows, repeated or ';'-separated headers, encodings, huge
    # cells are named with their file line; cells stay text so that errors quote them
    df = read_csv_table(
        path,
        "cycle file",
        number_columns=("time_s", "speed_kmh", "speed_mps", "grade_pct"),
        dtype=str,
        keep_default_na=False,
    )
    cols = list(df.columns)
    lines_all = np.asarray(df.attrs.get("lines", range(2, 2 + len(df))), dtype=int)
    # rows of empty fields (",,") are skipped, the others keep their file line
    keep = ~(df.apply(lambda c: c.str.strip()).eq("").all(axis=1)).to_numpy()
    lines = lines_all[keep]
    df = df[keep].reset_index(drop=True)
    _check_cycle_columns(path, cols)
    if "time_s" not in cols:
        raise InputError(
            f"{path}: missing column time_s (columns found: {', '.join(cols) or 'none'})"
        )
    has_kmh, has_mps = "speed_kmh" in cols, "speed_mps" in cols
    if has_kmh == has_mps:
        raise InputError(
            f"{path}: expected exactly one of the columns speed_kmh or speed_mps "
            f"(columns found: {', '.join(cols)})"
        )
    speed_col = "speed_kmh" if has_kmh else "speed_mps"
    use = ["time_s", speed_col] + (["grade_pct"] if "grade_pct" in cols else [])
    values: dict[str, np.ndarray] = {}
    for col in use:
        raw = df[col].str.strip()
        num = pd.to_numeric(raw, errors="coerce")
        bad = np.nonzero(num.isna().to_numpy())[0]
        if bad.size:
            r = int(bad[0])
            shown = raw.iloc[r]
            what = "an empty cell" if shown == "" else shown_value(shown)
            raise InputError(
                f"{path}: row {int(lines[r])}, column {col}: expected a number, got {what}"
            )
        values[col] = num.to_numpy(float)
    speed = values[speed_col] / (3.6 if has_kmh else 1.0)
    # floating-point noise of a generated file (times from a cumulative sum of 0.001 s
    # written with 17 digits: 1.9999999999999996 for 2) moved a drive-off one coarse step
    # earlier (the interpolated speed at 2.0 s was 4e-13 m/s) and the fuel by 2.5 %
    # (review): times are read to the nanosecond and speeds below 1 nm/s are standstill
    time_s = np.round(values["time_s"], TIME_DECIMALS)
    speed = np.where(np.abs(speed) < STANDSTILL_NOISE_MPS, 0.0, speed)
    return cycle_from_arrays(
        path.stem,
        time_s,
        speed,
        values.get("grade_pct"),
        source=str(path),
        row_numbers=lines,
        speed_column=speed_col,
        speed_unit_factor=3.6 if has_kmh else 1.0,
    )


#: The shipped cycles' names on the command line (WLTC 3b's three spellings, then urban).
CYCLE_NAMES = ("wltc3b", "wltc", "wltc_class3b", "urban")


def get_cycle(spec: str) -> Cycle:
    """Resolve a CLI cycle argument: ``wltc3b``, ``urban``, or a CSV path.

    Parameters
    ----------
    spec : str
        ``wltc3b`` (the shipped WLTC Class 3b trace), ``urban`` (its urban slice for the
        fuel study) or the path of a cycle CSV (see :func:`load_cycle_csv`).

    Returns
    -------
    Cycle

    Raises
    ------
    InputError
        An unknown name, or a CSV that :func:`load_cycle_csv` refuses.
    """
    key = spec.strip().lower()
    if not key:
        raise InputError("cycle '': expected 'wltc3b', 'urban' or the path of a CSV file")
    if key in CYCLE_NAMES[:3]:
        return wltc3b()
    if key == "urban":
        return urban()
    p = Path(spec)
    if p.suffix.lower() == ".csv" or p.exists():
        return load_cycle_csv(p)
    raise InputError(f"cycle {spec!r}: expected 'wltc3b', 'urban' or the path of a CSV file")
