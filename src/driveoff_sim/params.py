"""Vehicle parameters: the TOML vehicle file, its validation, and the frozen parameter objects.

The shipped vehicle file ``data/mini_clubman_p25.toml`` holds every number of the model
and says, per key, whether it is from Table 4.1 of the thesis (``[T4.1]``), Appendix C,
the thesis text, or **reconstructed** (``[R]``). A user file given with ``--vehicle`` is
merged over the shipped file; every key is validated (unknown key, wrong type, wrong
shape, value out of its physical range → :class:`psychodrive.errors.InputError` naming
the file and key).

The numeric core never sees these objects: :func:`pack_params` flattens them into one
``float64`` array indexed by the ``P_*`` constants below (see :mod:`driveoff_sim.maps`
for the look-up tables).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, make_dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from psychodrive.errors import InputError, number_text

__all__ = [
    "MAPS_NOTICE",
    "MAPS_LABEL",
    "stamp_reconstructed",
    "stamped_png",
    "Vehicle",
    "DEFAULT_VEHICLE_FILE",
    "load_vehicle",
    "default_vehicle",
    "with_overrides",
    "pack_params",
    "PARAM_NAMES",
    "N_PARAMS",
]

#: The notice every simulator page carries (scoring and cycle pages).
MAPS_NOTICE = {
    "title": "Reconstructed simulator maps",
    "body": "The engine, motor, battery and drive-off-controller maps of the thesis are "
    "confidential; the simulator uses documented reconstructions (see the vehicle file). "
    "Dynamics and energies follow the thesis's trends, not its exact numbers.",
}

#: The short label every simulator figure and JSON summary carries (the page notice above
#: was on the HTML pages only; cycle review).
MAPS_LABEL = "reconstructed simulator maps (synthetic; see the vehicle file)"


def stamp_reconstructed(fig: Any) -> None:
    """Write :data:`MAPS_LABEL` small in the lower right corner of a figure."""
    from psychodrive._stamp import stamp

    stamp(fig, MAPS_LABEL)


def stamped_png(fig: Any, dpi: int) -> bytes:
    """A simulator figure as PNG bytes, stamped with :data:`MAPS_LABEL`; the figure is closed.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The laid-out figure.
    dpi : int
        Resolution [dots per inch].
    """
    import io

    import matplotlib.pyplot as plt

    stamp_reconstructed(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


DEFAULT_VEHICLE_FILE = "mini_clubman_p25.toml"

_SECTIONS = (
    "meta",
    "ice",
    "em",
    "battery",
    "transmission",
    "clutch",
    "vehicle",
    "tire",
    "controller",
)

# Range rules: key -> (low, high, low_inclusive). Keys not listed must be finite and > 0
# (scalars) or finite (arrays). Arrays are checked element-wise only where listed.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "efficiency": (0.0, 1.0, False),
    "fuel_density_g_per_l": (500.0, 1000.0, True),
    "fuel_carbon_mass_fraction": (0.3, 0.95, True),  # methanol 0.375 .. diesel 0.86, E0 0.866
    "initial_soc_pct": (0.0, 100.0, True),
    "min_soc_pct": (0.0, 100.0, True),
    "max_soc_pct": (0.0, 100.0, True),
    "target_soc_pct": (0.0, 100.0, True),
    "road_grade_pct": (-30.0, 30.0, True),
    # upper bounds of loss and damping coefficients, about 100x the shipped values (fuzz
    # review: 1e60 divided by zero, 1e308 failed an assertion, and an exponent-sign typo,
    # drag_c2 3.0e7 for 3.0e-7, ran to exit 0 with 3.4e11 g of fuel per drive-off)
    "damping_Nm_per_radps": (0.0, 1.0, True),
    "clutch_shaft_damping_Nm_per_radps": (0.0, 0.2, True),
    "differential_damping_Nm_per_radps": (0.0, 5.0, True),
    "drag_c0_Nm": (0.0, 200.0, True),
    "drag_c1_Nm_per_rpm": (0.0, 0.2, True),
    "drag_c2_Nm_per_rpm2": (0.0, 3.0e-5, True),
    "low_speed_scale_rpm": (0.0, 1.0e4, False),
    "low_speed_loss": (0.0, 0.99, True),  # 1.0 divided the fuel map by zero (review)
    "naturally_aspirated_torque_fraction": (0.0, 1.0, True),
    "enrichment_loss": (0.0, 0.99, True),
    "light_load_loss": (0.0, 0.8, True),  # above ~0.82 more torque would burn less fuel
    # the Gaussian must be wider than the fuel table's 7.3 N m torque step, and it is a
    # light-load term (1000 N m scaled the whole map)
    "light_load_scale_Nm": (10.0, 200.0, True),
    "enrichment_start": (0.0, 0.99, False),  # 1.0: a 0/0 load term (traceback, review)
    "indicated_efficiency_max": (0.0, 1.0, False),
    "copper_loss_W_per_Nm2": (0.0, 150.0, True),
    "iron_loss_W_per_radps": (0.0, 40.0, True),
    "windage_loss_W_per_radps2": (0.0, 0.05, True),
    "viscous_coefficient_N_s": (0.0, 5.0, True),
    "min_controlled_torque_Nm": (0.0, 1.0e4, False),
    # clutch cooling (Eqs. 4.30-4.32): areas, lengths and oil properties of a wet clutch
    "convection_area_engaged_m2": (0.0, 10.0, False),
    "convection_area_open_m2": (0.0, 10.0, False),
    "groove_flow_area_m2": (0.0, 0.1, False),
    "characteristic_length_m": (1.0e-4, 1.0, True),
    "oil_density_kg_m3": (500.0, 1500.0, True),
    "oil_kinematic_viscosity_m2_s": (1.0e-7, 1.0e-3, True),
    "oil_thermal_conductivity_W_mK": (0.01, 1.0, True),
    "rolling_a": (0.0, 0.1, True),
    "rolling_c_s_per_m": (0.0, 0.01, True),
    "mu_slip": (0.0, 2.0, False),
    "mu_max": (0.0, 2.0, False),
    "slip_at_mu_max": (1e-3, 1.0, True),  # tire slip at the peak: 0.1 % .. 100 %
    "asr_safety": (0.01, 10.0, True),  # 5e-324 divided by zero (fuzz review)
    "slip_stiffness_origin": (0.1, 1.0e4, True),
    "asr_time_constant_s": (1.0e-6, 1.0, True),
    "p2_traction": (0.0, 1.0e6, True),
    "p3_constraint": (0.0, 1.0e15, False),
    "p4_jerk": (0.0, 1.0e6, True),
    "clutch_torque_rate_Nm_per_s": (0.0, 1.0e5, False),
    "response_time_ms": (0.0, 5000.0, False),
    "engine_speed_deviation_limit_rpm": (0.0, 5000.0, False),
    "clutch_kp_Nm_per_radps": (0.0, 1.0e4, False),
    "governor_kp_Nm_per_radps": (0.0, 1.0e4, False),
    "ecms_min_reference_speed_mps": (0.0, 50.0, False),
    "p5_em_jerk": (0.0, 10.0, True),
    "hill_hold_s": (0.0, 10.0, True),
    "oil_temperature_C": (-40.0, 200.0, True),
    "ramp_gain": (0.0, 0.95, True),
    "map_app_pct": (0.0, 100.0, True),
    "torque_map_Nm": (0.0, 1000.0, True),
    "full_load_torque_Nm": (0.0, 1000.0, True),
    "cof_dynamic": (0.0, 1.0, False),
    "static_cof": (0.0, 1.0, False),
    "ocv_V": (0.0, 1000.0, False),
    "resistance_mohm": (0.0, 1.0e4, False),
    # geometry and aerodynamics of a road vehicle (catches unit slips such as cm for m)
    "dynamic_radius_m": (0.1, 1.0, True),
    "cog_height_m": (0.05, 2.0, True),
    "front_axle_to_cog_m": (0.1, 5.0, True),  # 5e-324 divided by zero (fuzz review)
    "rear_axle_to_cog_m": (0.1, 5.0, True),
    "frontal_area_m2": (0.0, 10.0, False),
    "drag_coefficient": (0.0, 2.0, False),
    "air_density_kg_m3": (0.0, 2.0, False),
    # a zero-velocity band, not a speed range (Eq. 4.8: "not chosen too large")
    "karnopp_threshold_radps": (0.0, 10.0, False),
    # a road vehicle: 1e30 kg ran, with heat_J -1.4e52 and 7.6e49 degC (bad-input audit)
    "mass_kg": (100.0, 1.0e5, True),  # 1e-30 kg ran a nonsense drive-off (audit)
    "ratios_incl_final_drive": (0.0, 100.0, False),
    # plausible ranges of a road vehicle's parts (vehicle-file review: 1e-9 kWh, 1e-6 V,
    # an LHV of 1e-9 J/g, a 0.1 mm wheel, an EM ratio of 1e6 all ran to exit 0)
    "fuel_lhv_J_per_g": (15000.0, 60000.0, True),  # methanol 20 kJ/g .. hydrogen-free fuels
    "capacity_kWh": (0.01, 200.0, True),
    "voltage_V": (6.0, 1000.0, True),
    "ocv_soc_pct": (0.0, 100.0, True),
    "resistance_soc_pct": (0.0, 100.0, True),
    "resistance_temperature_K": (150.0, 500.0, True),
    "temperature_K": (150.0, 500.0, True),
    "max_discharge_current_A": (1.0, 1.0e4, True),
    "max_charge_current_A": (1.0, 1.0e4, True),
    "em_ratio": (0.1, 50.0, True),
    "relaxation_length_m": (0.01, 10.0, True),  # 1 mm: tau below the 1 ms step at 2 m/s
    "relaxation_min_speed_mps": (0.01, 50.0, True),
    # time constants and thermal masses: 1e6 s or 1e-6 kg failed later as "car does not
    # move off" or a non-finite state, without naming the key (vehicle-file review)
    "torque_time_constant_s": (0.0, 5.0, False),  # [ice] and [em]
    "boost_time_constant_s": (0.0, 10.0, False),
    "hydraulic_time_constant_s": (0.0, 2.0, False),
    "steel_plate_mass_kg": (0.01, 50.0, True),
    "steel_heat_capacity_J_per_kgK": (100.0, 1.0e4, True),
    "oil_heat_capacity_J_per_kgK": (100.0, 1.0e4, True),
    "penalty_exponent": (1.0, 15.0, True),
    # upper bounds of a road vehicle's parts (review: a 1 GW motor standby loss, a 1000 s
    # EMS sample time and a 1e9 kg m2 wheel ran to exit 0); the lower bounds stay "> 0"
    "standby_loss_W": (0.0, 2000.0, True),
    "ecms_sample_time_s": (0.0, 1.0, False),
    "sample_time_s": (0.0, 0.1, False),
    "wheel_inertia_kgm2": (0.0, 100.0, False),
    "crankshaft_inertia_kgm2": (0.0, 10.0, False),
    "rotor_inertia_kgm2": (0.0, 10.0, False),
    "odd_shaft_inertia_kgm2": (0.0, 10.0, False),
    "even_shaft_inertia_kgm2": (0.0, 10.0, False),
    "differential_inertia_kgm2": (0.0, 10.0, False),
    "max_torque_Nm": (0.0, 3000.0, False),  # [ice] and [em]
    "max_speed_rpm": (0.0, 30000.0, False),  # [ice] and [em]
    "max_power_kW": (0.0, 1000.0, False),
    "idle_speed_rpm": (0.0, 3000.0, False),
    "max_transfer_torque_Nm": (0.0, 1.0e4, False),
    "oil_flow_l_per_min": (0.0, 1000.0, False),
    "odd_mean_radius_mm": (0.0, 500.0, False),
    "even_mean_radius_mm": (0.0, 500.0, False),
    "equivalence_factor": (0.0, 100.0, False),
}
#: Integer keys with an upper bound (the EM candidate grid is searched every EMS step).
_INTEGER_MAX = {"em_candidates": 1001, "odd_friction_surfaces": 40, "even_friction_surfaces": 40}
#: ... and a lower bound above 1 (a one-point EM torque grid divided by zero).
_INTEGER_MIN = {"em_candidates": 2}
_STRICTLY_DECREASING = {"ratios_incl_final_drive"}  # 1st gear has the largest ratio
_ODD_INTEGER = {"penalty_exponent"}  # a_p of Eq. 4.43: an odd power keeps the sign

_STRICTLY_INCREASING = {
    "full_load_speed_rpm",
    "ocv_soc_pct",
    "resistance_soc_pct",
    "resistance_temperature_K",
    "cof_slip_radps",
    "map_app_pct",
    "torque_map_speed_rpm",
}

# 1-D arrays that must have the same length as another key of the same section.
_SAME_LENGTH = {
    "full_load_torque_Nm": "full_load_speed_rpm",
    "ocv_V": "ocv_soc_pct",
    "cof_dynamic": "cof_slip_radps",
    "plateau_rpm": "map_app_pct",
    "ramp_gain": "map_app_pct",
    "torque_rate_Nm_per_s": "map_app_pct",
    "em_torque_rate_Nm_per_s": "map_app_pct",
}
# 2-D arrays: key -> (rows key, columns key)
_TABLES = {
    "resistance_mohm": ("resistance_soc_pct", "resistance_temperature_K"),
    "torque_map_Nm": ("map_app_pct", "torque_map_speed_rpm"),
}
_INTEGER_KEYS = {"odd_friction_surfaces", "even_friction_surfaces", "em_candidates"}
_STRING_KEYS = {"name", "description"}


def _read_toml(path: Path) -> dict[str, Any]:
    from psychodrive._read import read_utf8_text

    # (TOML forbids a byte-order mark, editors write one: it is dropped, not an error at 1:1)
    text = read_utf8_text(path, f"vehicle file {path}", "file", "TOML files are UTF-8")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"vehicle file {path}: not valid TOML ({exc})") from exc


def _default_raw() -> dict[str, Any]:
    ref = resources.files("driveoff_sim") / "data" / DEFAULT_VEHICLE_FILE
    return tomllib.loads(ref.read_text(encoding="utf-8"))


def _check_value(src: str, section: str, key: str, value: Any, default: Any) -> Any:
    where = f"vehicle file {src}: key [{section}] {key}"
    if key in _STRING_KEYS:
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(default, list):
        if not isinstance(value, list) or not value:
            raise InputError(f"{where}: expected a non-empty array, got {value!r}")
        # the entries of a 1-D array or the rows of a table (deeper nesting is numpy's error)
        flat = [y for x in value for y in (x if isinstance(x, list) else [x])]
        number = int | float | list
        odd = next((x for x in flat if isinstance(x, bool) or not isinstance(x, number)), None)
        if odd is not None:
            # numpy reads "14.736" and true as numbers (review: both ran to exit 0)
            raise InputError(f"{where}: expected an array of numbers, got the entry {odd!r}")
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: expected an array of numbers ({exc})") from exc
        if arr.ndim != np.asarray(default, dtype=float).ndim:
            raise InputError(
                f"{where}: expected a {np.asarray(default).ndim}-D array, got {arr.ndim}-D"
            )
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{where}: all entries must be finite numbers")
        if key in _RANGES:
            lo, hi, inc = _RANGES[key]
            bad = (arr < lo) | (arr > hi) if inc else (arr <= lo) | (arr > hi)
            if np.any(bad):
                raise InputError(f"{where}: entries must lie in {'[' if inc else '('}{lo}, {hi}]")
        if key in _STRICTLY_INCREASING and (arr.size < 2 or np.any(np.diff(arr) <= 0)):
            raise InputError(f"{where}: expected at least 2 strictly increasing values")
        if key in _STRICTLY_DECREASING and np.any(np.diff(arr) >= 0):
            raise InputError(
                f"{where}: expected strictly decreasing values (1st gear has the largest ratio)"
            )
        return tuple(map(tuple, arr.tolist())) if arr.ndim == 2 else tuple(arr.tolist())
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where}: expected a number, got {value!r}")
    if key in _INTEGER_KEYS:
        if not math.isfinite(value) or int(value) != value or value < 1:
            raise InputError(f"{where}: expected a positive integer, got {value!r}")
        if value > _INTEGER_MAX.get(key, math.inf):
            raise InputError(f"{where}: expected at most {_INTEGER_MAX[key]}, got {value!r}")
        if value < _INTEGER_MIN.get(key, 1):
            raise InputError(f"{where}: expected at least {_INTEGER_MIN[key]}, got {value!r}")
        return int(value)
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    lo, hi, inc = _RANGES.get(key, (0.0, math.inf, False))
    ok = (lo <= v <= hi) if inc else (lo < v <= hi)
    if not ok:
        lb = "[" if inc else "("
        raise InputError(
            f"{where}: value {number_text(v)} is not physical; expected a value in {lb}{lo}, {hi}]"
        )
    if key in _ODD_INTEGER and (v != int(v) or int(v) % 2 == 0):
        raise InputError(f"{where}: expected an odd integer, got {v:g}")
    return v


def _section_classes(raw: dict[str, Any]) -> dict[str, type]:
    classes = {}
    for sec in _SECTIONS:
        fields = []
        for key, val in raw[sec].items():
            if key in _STRING_KEYS:
                typ: Any = str
            elif isinstance(val, list):
                typ = tuple
            elif key in _INTEGER_KEYS:
                typ = int
            else:
                typ = float
            fields.append((key, typ))
        classes[sec] = make_dataclass(f"{sec.capitalize()}Params", fields, frozen=True)
    return classes


_DEFAULT_RAW = _default_raw()
_CLASSES = _section_classes(_DEFAULT_RAW)


@dataclass(frozen=True)
class Vehicle:
    """Frozen parameter set of the simulated vehicle (one frozen object per section).

    Attributes are the sections of the vehicle file: ``meta``, ``ice``, ``em``,
    ``battery``, ``transmission``, ``clutch``, ``vehicle``, ``tire``, ``controller``;
    each is a frozen dataclass whose fields are the file's keys (units in the names).
    """

    meta: Any
    ice: Any
    em: Any
    battery: Any
    transmission: Any
    clutch: Any
    vehicle: Any
    tire: Any
    controller: Any
    source: str = DEFAULT_VEHICLE_FILE

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (section → key → value), e.g. for writing a vehicle file."""
        out: dict[str, dict[str, Any]] = {}
        for sec in _SECTIONS:
            obj = getattr(self, sec)
            out[sec] = {
                k: (list(map(list, v)) if v and isinstance(v[0], tuple) else list(v))
                if isinstance(v, tuple)
                else v
                for k, v in obj.__dict__.items()
            }
        return out


def magic_formula_factors(
    mu_max: float, mu_slip: float, stiffness: float, slip_m: float
) -> tuple[float, float, float, float]:
    """Magic Formula factors B, C, D, E from the curve features (thesis Appendix C).

    Parameters
    ----------
    mu_max : float
        Peak friction coefficient D [-].
    mu_slip : float
        Friction coefficient at full slip [-].
    stiffness : float
        Slope d mu / d lambda at zero slip [-].
    slip_m : float
        Slip at the peak [-].

    Returns
    -------
    tuple of float
        (B, C, D, E).
    """
    d = mu_max
    c = 1.0 + abs(1.0 - 2.0 / math.pi * math.asin(mu_slip / d))
    b = stiffness / (c * d)
    den = b * slip_m - math.atan(b * slip_m)
    num = b * slip_m - math.tan(math.pi / (2.0 * c))
    # a vanishing B*slip (a stiffness of 1e-245 underflows the cubic b s - atan(b s)) has
    # no finite curvature: E -> -inf, which the vehicle-file check reports by key
    e = num / den if den != 0.0 else math.copysign(math.inf, num) * math.copysign(1.0, den)
    return b, c, d, e


def motored_drag_Nm(c0: float, c1: float, c2: float, speed_rpm: Any) -> Any:
    """Drag torque of the motored engine, c0 + c1 n + c2 n^2 [N m] at ``speed_rpm`` [rpm]
    (``[ice] drag_c0_Nm``, ``drag_c1_Nm_per_rpm``, ``drag_c2_Nm_per_rpm2``; a magnitude)."""
    return c0 + c1 * speed_rpm + c2 * speed_rpm * speed_rpm


def _check_cross_keys(merged: dict[str, dict[str, Any]], src: str) -> None:
    """Keys that bound one another (vehicle-file review: each ran to exit 0 with nonsense)."""
    ice, bat, cl = merged["ice"], merged["battery"], merged["clutch"]
    ctl = merged["controller"]
    if not ice["idle_speed_rpm"] < ice["max_speed_rpm"]:
        raise InputError(
            f"vehicle file {src}: key [ice] idle_speed_rpm = {ice['idle_speed_rpm']:g} must lie "
            f"below [ice] max_speed_rpm = {ice['max_speed_rpm']:g}"
        )
    if max(ctl["plateau_rpm"]) >= ice["max_speed_rpm"]:
        raise InputError(
            f"vehicle file {src}: key [controller] plateau_rpm: {max(ctl['plateau_rpm']):g} rpm "
            f"is not below [ice] max_speed_rpm = {ice['max_speed_rpm']:g}"
        )
    lo, hi = min(bat["ocv_V"]), max(bat["ocv_V"])
    if not lo <= bat["voltage_V"] <= hi:
        raise InputError(
            f"vehicle file {src}: key [battery] voltage_V = {bat['voltage_V']:g} V: the nominal "
            f"voltage must lie within the open-circuit voltages of [battery] ocv_V "
            f"({lo:g}..{hi:g} V)"
        )
    if not bat["min_soc_pct"] <= bat["initial_soc_pct"] <= bat["max_soc_pct"]:
        raise InputError(
            f"vehicle file {src}: key [battery] initial_soc_pct = {bat['initial_soc_pct']:g} must "
            f"lie in the SOC window [battery] min_soc_pct..max_soc_pct "
            f"({bat['min_soc_pct']:g}..{bat['max_soc_pct']:g} %)"
        )
    if not cl["min_controlled_torque_Nm"] < cl["max_transfer_torque_Nm"]:
        raise InputError(
            f"vehicle file {src}: key [clutch] min_controlled_torque_Nm = "
            f"{cl['min_controlled_torque_Nm']:g} must lie below [clutch] max_transfer_torque_Nm "
            f"= {cl['max_transfer_torque_Nm']:g}"
        )
    n = ice["max_speed_rpm"]
    drag = motored_drag_Nm(
        ice["drag_c0_Nm"], ice["drag_c1_Nm_per_rpm"], ice["drag_c2_Nm_per_rpm2"], n
    )
    if not drag < ice["max_torque_Nm"]:
        # drag_c0 = 14000 ran, 142 g of fuel for one drive-off (fuzz review)
        raise InputError(
            f"vehicle file {src}: key [ice] drag_c0_Nm, drag_c1_Nm_per_rpm, drag_c2_Nm_per_rpm2: "
            f"the motored drag at [ice] max_speed_rpm = {n:g} is {drag:.4g} N m, not below "
            f"[ice] max_torque_Nm = {ice['max_torque_Nm']:g}"
        )
    if cl["static_cof"] < cl["cof_dynamic"][0]:
        raise InputError(
            f"vehicle file {src}: key [clutch] static_cof = {cl['static_cof']:g} is below the "
            f"sliding CoF at zero slip ([clutch] cof_dynamic[0] = {cl['cof_dynamic'][0]:g}); a "
            "locked clutch holds at least what it transmits sliding"
        )


def _build(raw: dict[str, Any], src: str) -> Vehicle:
    for sec, val in raw.items():
        if sec in _SECTIONS:
            continue
        if isinstance(val, list) and val and all(isinstance(t, dict) for t in val):
            raise InputError(
                f"vehicle file {src}: unknown section [[{sec}]]; expected one of "
                f"{', '.join(_SECTIONS)} (single [section] tables)"
            )
        if not isinstance(val, dict):
            # "mass_kg = 1750" above every header was reported as an unknown section
            owners = [s for s in _SECTIONS if sec in _DEFAULT_RAW[s]]
            hint = (
                f"; it belongs in {' or '.join(f'[{o}]' for o in owners)} (write it below "
                "that section's header line)"
                if owners
                else f"; keys belong in one of the sections {', '.join(_SECTIONS)}"
            )
            raise InputError(f"vehicle file {src}: key {sec} stands outside any section{hint}")
        raise InputError(
            f"vehicle file {src}: unknown section [{sec}]; expected one of {', '.join(_SECTIONS)}"
        )
    merged: dict[str, dict[str, Any]] = {}
    for sec in _SECTIONS:
        user = raw.get(sec, {})
        if not isinstance(user, dict):
            raise InputError(f"vehicle file {src}: [{sec}] must be a table")
        vals = {}
        for key, default in _DEFAULT_RAW[sec].items():
            value = user.get(key, default)
            vals[key] = _check_value(
                src if key in user else DEFAULT_VEHICLE_FILE, sec, key, value, default
            )
        for key in user:
            if key not in _DEFAULT_RAW[sec]:
                raise InputError(
                    f"vehicle file {src}: unknown key [{sec}] {key}; "
                    f"expected one of {', '.join(_DEFAULT_RAW[sec])}"
                )
        merged[sec] = vals
    # cross-key shapes
    for sec, vals in merged.items():
        for key, ref in _SAME_LENGTH.items():
            if key in vals and len(vals[key]) != len(vals[ref]):
                raise InputError(
                    f"vehicle file {src}: key [{sec}] {key} has {len(vals[key])} entries; "
                    f"expected {len(vals[ref])} (one per entry of {ref})"
                )
        for key, (rk, ck) in _TABLES.items():
            if key in vals:
                tab = vals[key]
                if len(tab) != len(vals[rk]) or any(len(r) != len(vals[ck]) for r in tab):
                    raise InputError(
                        f"vehicle file {src}: key [{sec}] {key} must be a "
                        f"{len(vals[rk])}x{len(vals[ck])} table (rows {rk}, columns {ck})"
                    )
    if len(merged["transmission"]["ratios_incl_final_drive"]) != 7:
        raise InputError(
            f"vehicle file {src}: key [transmission] ratios_incl_final_drive: expected 7 ratios"
        )
    b = merged["battery"]
    c = merged["controller"]
    if not b["min_soc_pct"] < c["target_soc_pct"] < b["max_soc_pct"]:
        raise InputError(
            f"vehicle file {src}: key [controller] target_soc_pct must lie between "
            "[battery] min_soc_pct and max_soc_pct"
        )
    if abs(max(merged["ice"]["full_load_torque_Nm"]) - merged["ice"]["max_torque_Nm"]) > 1e-9:
        raise InputError(
            f"vehicle file {src}: key [ice] full_load_torque_Nm: its maximum must equal "
            "[ice] max_torque_Nm"
        )
    _check_cross_keys(merged, src)
    cl = merged["clutch"]
    nu = cl["oil_kinematic_viscosity_m2_s"]
    re_oil = cl["oil_flow_l_per_min"] / 60e3 / cl["groove_flow_area_m2"]
    re_oil *= cl["characteristic_length_m"] / nu
    pr_oil = nu * cl["oil_density_kg_m3"] * cl["oil_heat_capacity_J_per_kgK"]
    pr_oil /= cl["oil_thermal_conductivity_W_mK"]
    if not (10.0 < re_oil < 1e7 and 0.6 < pr_oil < 2000.0):
        raise InputError(
            f"vehicle file {src}: keys [clutch] oil_flow_l_per_min, groove_flow_area_m2, "
            f"characteristic_length_m and the oil data give Re = {re_oil:.3g}, "
            f"Pr = {pr_oil:.3g}; the Nusselt correlation of Eqs. 4.30-4.32 holds for "
            "10 < Re < 1e7 and 0.6 < Pr < 2000"
        )
    tire = merged["tire"]
    if not tire["mu_slip"] < tire["mu_max"]:
        raise InputError(
            f"vehicle file {src}: key [tire] mu_max = {tire['mu_max']:g} must exceed "
            f"[tire] mu_slip = {tire['mu_slip']:g} (the Magic Formula peak lies above the "
            "full-slip friction, Appendix C)"
        )
    _, _, _, e_mf = magic_formula_factors(
        tire["mu_max"], tire["mu_slip"], tire["slip_stiffness_origin"], tire["slip_at_mu_max"]
    )
    if not (math.isfinite(e_mf) and e_mf <= 1.0):
        raise InputError(
            f"vehicle file {src}: keys [tire] mu_max, mu_slip, slip_stiffness_origin, "
            f"slip_at_mu_max give the Magic Formula curvature E = {e_mf:.6g}; expected "
            "E <= 1 (otherwise the curve has no peak at slip_at_mu_max)"
        )
    objs = {sec: _CLASSES[sec](**merged[sec]) for sec in _SECTIONS}
    return Vehicle(**objs, source=src)


def default_vehicle() -> Vehicle:
    """The shipped vehicle (``data/mini_clubman_p25.toml``)."""
    return _DEFAULT


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle file merged over the shipped defaults, validating every key.

    Parameters
    ----------
    path : str or Path, optional
        TOML vehicle file; ``None`` returns the shipped vehicle.

    Returns
    -------
    Vehicle
        Frozen parameter object.

    Raises
    ------
    InputError
        Unreadable file, unknown section or key, wrong type/shape, non-physical value.
    """
    if path is None:
        return _DEFAULT
    path = Path(path)
    return _build(_read_toml(path), str(path))


def with_overrides(base: Vehicle, /, **sections: dict[str, Any]) -> Vehicle:
    """A copy of ``base`` with some keys replaced, validated like a file.

    Example: ``with_overrides(v, clutch={"oil_flow_l_per_min": 1.0})``.

    Raises
    ------
    OverrideError
        An unknown section or a value the vehicle-file checks refuse (``detail`` holds the
        check's message without the vehicle-file prefix).
    """
    vehicle = base
    raw = vehicle.to_dict()
    for sec, upd in sections.items():
        if sec not in raw:
            raise OverrideError(f"override: unknown section [{sec}]", f"unknown section [{sec}]")
        raw[sec] = {**raw[sec], **upd}
    label = f"{vehicle.source} (with overrides)"
    try:
        return _build(raw, label)
    except InputError as exc:
        # every check of _build names the source as "vehicle file <label>: "
        msg = str(exc)
        raise OverrideError(msg, msg.removeprefix(f"vehicle file {label}: ")) from exc


class OverrideError(InputError):
    """An override :func:`with_overrides` refuses.

    ``str(exc)`` names the vehicle file like any vehicle-file error; ``exc.detail`` is the
    check's own message (key, value, expected range) for callers that name the option the
    value came from.
    """

    def __init__(self, message: str, detail: str) -> None:
        super().__init__(message)
        self.detail = detail


_DEFAULT = _build(_DEFAULT_RAW, DEFAULT_VEHICLE_FILE)

# ---------------------------------------------------------------------------------------
# Flat parameter vector for the compiled kernel. Index constants are module globals so
# that numba folds them into the compiled code.
PARAM_NAMES = (
    "mass",  # vehicle mass [kg]
    "cog_h",
    "lf",
    "lr",
    "rho_air",
    "area",
    "cd",
    "grade_rad",
    "r_dyn",
    "j_wheel",  # per wheel [kg m^2]
    "roll_a",
    "roll_c",
    "j_e",
    "d_cs",
    "w_idle",
    "w_ice_max",
    "tau_ice",
    "lhv",
    "j_em",
    "tau_em",
    "t_em_max",
    "p_em_max",
    "w_em_max",
    "q_batt_As",
    "eta_batt",
    "batt_temp_K",
    "i_dis_max",
    "i_chg_max",
    "soc_min",
    "soc_max",
    "i_1",
    "i_2",
    "i_3",
    "i_4",
    "i_5",
    "i_6",
    "i_7",
    "i_em",
    "eta_dct",
    "j_odd",
    "j_even",
    "j_diff",
    "d_clu",
    "d_diff",
    "r_odd",
    "r_even",
    "z_odd",
    "z_even",
    "mu_s",
    "mu_vis",
    "karnopp_dw",
    "tau_hyd",
    "t_cl_max",
    "t_cl_min",
    "m_fric",
    "c_fric",
    "c_oil",
    "t_oil_C",
    "oil_flow_m3s",
    "area_conv_closed",
    "area_conv_open",
    "groove_area",
    "l_char",
    "rho_oil",
    "nu_oil",
    "k_oil",
    "mf_B",
    "mf_C",
    "mf_D",
    "mf_E",
    "slip_stiff",
    "l_relax",
    "v_relax_min",
    "tau_asr",
    "eta_asr",
    "cl_rate",
    "dw_lim",
    "ts_ctrl",
    "kp_cl",
    "kp_gov",
    "ecms_lambda",
    "ecms_ap",
    "soc_target",
    "p2",
    "p3",
    "p4",
    "n_em_cand",
    "ts_ecms",
    "em_enabled",  # 1.0 = motor available, 0.0 = conventional operation
    "soc0",
    # appended after the first release: indices are append-only (numba caches fold them)
    "tau_boost",
    "na_fraction",
    "v_ref_min",
    "e_batt_J",  # nominal battery energy (capacity at the nominal voltage) [J]
    "p5",  # weight of the motor-torque change cost C5 (our extension of Eq. 4.47)
    "hill_hold_s",  # longest hill-start-assist hold after the pedal step [s] (0 = off)
)
N_PARAMS = len(PARAM_NAMES)
P_MASS = 0
P_COG_H = 1
P_LF = 2
P_LR = 3
P_RHO_AIR = 4
P_AREA = 5
P_CD = 6
P_GRADE_RAD = 7
P_R_DYN = 8
P_J_WHEEL = 9
P_ROLL_A = 10
P_ROLL_C = 11
P_J_E = 12
P_D_CS = 13
P_W_IDLE = 14
P_W_ICE_MAX = 15
P_TAU_ICE = 16
P_LHV = 17
P_J_EM = 18
P_TAU_EM = 19
P_T_EM_MAX = 20
P_P_EM_MAX = 21
P_W_EM_MAX = 22
P_Q_BATT_AS = 23
P_ETA_BATT = 24
P_BATT_TEMP_K = 25
P_I_DIS_MAX = 26
P_I_CHG_MAX = 27
P_SOC_MIN = 28
P_SOC_MAX = 29
P_I_1 = 30
P_I_2 = 31
P_I_3 = 32
P_I_4 = 33
P_I_5 = 34
P_I_6 = 35
P_I_7 = 36
P_I_EM = 37
P_ETA_DCT = 38
P_J_ODD = 39
P_J_EVEN = 40
P_J_DIFF = 41
P_D_CLU = 42
P_D_DIFF = 43
P_R_ODD = 44
P_R_EVEN = 45
P_Z_ODD = 46
P_Z_EVEN = 47
P_MU_S = 48
P_MU_VIS = 49
P_KARNOPP_DW = 50
P_TAU_HYD = 51
P_T_CL_MAX = 52
P_T_CL_MIN = 53
P_M_FRIC = 54
P_C_FRIC = 55
P_C_OIL = 56
P_T_OIL_C = 57
P_OIL_FLOW_M3S = 58
P_AREA_CONV_CLOSED = 59
P_AREA_CONV_OPEN = 60
P_GROOVE_AREA = 61
P_L_CHAR = 62
P_RHO_OIL = 63
P_NU_OIL = 64
P_K_OIL = 65
P_MF_B = 66
P_MF_C = 67
P_MF_D = 68
P_MF_E = 69
P_SLIP_STIFF = 70
P_L_RELAX = 71
P_V_RELAX_MIN = 72
P_TAU_ASR = 73
P_ETA_ASR = 74
P_CL_RATE = 75
P_DW_LIM = 76
P_TS_CTRL = 77
P_KP_CL = 78
P_KP_GOV = 79
P_ECMS_LAMBDA = 80
P_ECMS_AP = 81
P_SOC_TARGET = 82
P_P2 = 83
P_P3 = 84
P_P4 = 85
P_N_EM_CAND = 86
P_TS_ECMS = 87
P_EM_ENABLED = 88
P_SOC0 = 89
P_TAU_BOOST = 90
P_NA_FRACTION = 91
P_V_REF_MIN = 92
P_E_BATT_J = 93
P_P5 = 94
P_HILL_HOLD_S = 95
__all__ += [f"P_{_n.upper()}" for _n in PARAM_NAMES]

RPM = math.pi / 30.0


def pack_params(v: Vehicle, em_enabled: bool = True) -> np.ndarray:
    """Flatten a :class:`Vehicle` into the kernel's parameter vector (SI units).

    Parameters
    ----------
    v : Vehicle
        Parameter object.
    em_enabled : bool
        ``False`` disables the motor (conventional operation).

    Returns
    -------
    numpy.ndarray
        ``float64`` array of length :data:`N_PARAMS`, indexed by the ``P_*`` constants.
    """
    ice, em, bat, tr, cl, veh, tire, ctl = (
        v.ice,
        v.em,
        v.battery,
        v.transmission,
        v.clutch,
        v.vehicle,
        v.tire,
        v.controller,
    )
    mf_b, mf_c, mf_d, mf_e = magic_formula_factors(
        tire.mu_max, tire.mu_slip, tire.slip_stiffness_origin, tire.slip_at_mu_max
    )
    vals = {
        "mass": veh.mass_kg,
        "cog_h": veh.cog_height_m,
        "lf": veh.front_axle_to_cog_m,
        "lr": veh.rear_axle_to_cog_m,
        "rho_air": veh.air_density_kg_m3,
        "area": veh.frontal_area_m2,
        "cd": veh.drag_coefficient,
        "grade_rad": math.atan(veh.road_grade_pct / 100.0),
        "r_dyn": veh.dynamic_radius_m,
        "j_wheel": veh.wheel_inertia_kgm2,
        "roll_a": veh.rolling_a,
        "roll_c": veh.rolling_c_s_per_m,
        "j_e": ice.crankshaft_inertia_kgm2,
        "d_cs": ice.damping_Nm_per_radps,
        "w_idle": ice.idle_speed_rpm * RPM,
        "w_ice_max": ice.max_speed_rpm * RPM,
        "tau_ice": ice.torque_time_constant_s,
        "tau_boost": ice.boost_time_constant_s,
        "na_fraction": ice.naturally_aspirated_torque_fraction,
        "v_ref_min": ctl.ecms_min_reference_speed_mps,
        "e_batt_J": bat.capacity_kWh * 3.6e6,
        "lhv": ice.fuel_lhv_J_per_g,
        "j_em": em.rotor_inertia_kgm2,
        "tau_em": em.torque_time_constant_s,
        "t_em_max": em.max_torque_Nm,
        "p_em_max": em.max_power_kW * 1e3,
        "w_em_max": em.max_speed_rpm * RPM,
        "q_batt_As": bat.capacity_kWh * 3.6e6 / bat.voltage_V,
        "eta_batt": bat.efficiency,
        "batt_temp_K": bat.temperature_K,
        "i_dis_max": bat.max_discharge_current_A,
        "i_chg_max": bat.max_charge_current_A,
        "soc_min": bat.min_soc_pct / 100.0,
        "soc_max": bat.max_soc_pct / 100.0,
        "i_em": tr.em_ratio,
        "eta_dct": tr.efficiency,
        "j_odd": tr.odd_shaft_inertia_kgm2,
        "j_even": tr.even_shaft_inertia_kgm2,
        "j_diff": tr.differential_inertia_kgm2,
        "d_clu": tr.clutch_shaft_damping_Nm_per_radps,
        "d_diff": tr.differential_damping_Nm_per_radps,
        "r_odd": cl.odd_mean_radius_mm / 1e3,
        "r_even": cl.even_mean_radius_mm / 1e3,
        "z_odd": float(cl.odd_friction_surfaces),
        "z_even": float(cl.even_friction_surfaces),
        "mu_s": cl.static_cof,
        "mu_vis": cl.viscous_coefficient_N_s,
        "karnopp_dw": cl.karnopp_threshold_radps,
        "tau_hyd": cl.hydraulic_time_constant_s,
        "t_cl_max": cl.max_transfer_torque_Nm,
        "t_cl_min": cl.min_controlled_torque_Nm,
        "m_fric": cl.steel_plate_mass_kg,
        "c_fric": cl.steel_heat_capacity_J_per_kgK,
        "c_oil": cl.oil_heat_capacity_J_per_kgK,
        "t_oil_C": cl.oil_temperature_C,
        "oil_flow_m3s": cl.oil_flow_l_per_min / 60e3,
        "area_conv_closed": cl.convection_area_engaged_m2,
        "area_conv_open": cl.convection_area_open_m2,
        "groove_area": cl.groove_flow_area_m2,
        "l_char": cl.characteristic_length_m,
        "rho_oil": cl.oil_density_kg_m3,
        "nu_oil": cl.oil_kinematic_viscosity_m2_s,
        "k_oil": cl.oil_thermal_conductivity_W_mK,
        "mf_B": mf_b,
        "mf_C": mf_c,
        "mf_D": mf_d,
        "mf_E": mf_e,
        "slip_stiff": tire.slip_stiffness_origin,
        "l_relax": tire.relaxation_length_m,
        "v_relax_min": tire.relaxation_min_speed_mps,
        "tau_asr": tire.asr_time_constant_s,
        "eta_asr": tire.asr_safety,
        "cl_rate": ctl.clutch_torque_rate_Nm_per_s,
        "dw_lim": ctl.engine_speed_deviation_limit_rpm * RPM,
        "ts_ctrl": ctl.sample_time_s,
        "kp_cl": ctl.clutch_kp_Nm_per_radps,
        "kp_gov": ctl.governor_kp_Nm_per_radps,
        "ecms_lambda": ctl.equivalence_factor,
        "ecms_ap": ctl.penalty_exponent,
        "soc_target": ctl.target_soc_pct / 100.0,
        "p2": ctl.p2_traction,
        "p3": ctl.p3_constraint,
        "p4": ctl.p4_jerk,
        "p5": ctl.p5_em_jerk,
        "hill_hold_s": ctl.hill_hold_s,
        "n_em_cand": float(ctl.em_candidates),
        "ts_ecms": ctl.ecms_sample_time_s,
        "em_enabled": 1.0 if em_enabled else 0.0,
        "soc0": bat.initial_soc_pct / 100.0,
    }
    for k, r in enumerate(tr.ratios_incl_final_drive):
        vals[f"i_{k + 1}"] = r
    p = np.empty(N_PARAMS)
    for i, name in enumerate(PARAM_NAMES):
        p[i] = vals[name]
    return p
