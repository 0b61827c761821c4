"""The HTML page of a driving-cycle run (``driveoff-sim cycle`` → ``OUT/index.html``).

One self-contained page (the study reports' template, :mod:`psychodrive.report`): the key
figures of the requested run beside its comparison runs (and, for WLTC 3b, the thesis's
values of Tables 4.2/4.3 and Section 4.5.4), the energy balance, the drive-offs and the
upshifts per gear of the cycle, and Figs. 4.20–4.24 embedded.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from markupsafe import Markup, escape

__all__ = ["THESIS_WLTC3B", "build_cycle_page", "run_label"]

#: The thesis's WLTC 3b results (Table 4.2 Δv_ACA, Table 4.3 SOC, Section 4.5.4 mean
#: efficiencies), per run label of :func:`run_label`; ``tests`` check them against the
#: published tables.
THESIS_WLTC3B: dict[str, dict[str, float]] = {
    "hybrid, A-ECMS": {
        "dv_aca_mps": 0.04,
        "soc_start_pct": 50.0,
        "soc_end_pct": 50.02,
        "soc_max_deviation_pct": 9.3,
        "ice_mean_efficiency_pct": 31.6,
        "em_mean_efficiency_pct": 86.5,
    },
    "hybrid, ECMS": {
        "dv_aca_mps": 0.04,
        "soc_start_pct": 50.0,
        "soc_end_pct": 50.04,
        "soc_max_deviation_pct": 11.0,
    },
    "conventional": {"dv_aca_mps": 0.29},
}

#: (summary key, row label, digits, scale) of the key-figure table.
_ROWS: tuple[tuple[str, str, int, float], ...] = (
    ("distance_m", "distance [km]", 3, 1e-3),
    ("dv_aca_mps", "Δv_ACA [m/s]", 3, 1.0),
    ("fuel_g", "fuel [g]", 1, 1.0),
    ("fuel_l_per_100km", "fuel [l/100 km]", 2, 1.0),
    ("co2_g_per_km", "CO₂, tank-to-wheel [g/km]", 1, 1.0),
    ("soc_start_pct", "SOC start [%]", 2, 1.0),
    ("soc_end_pct", "SOC end [%]", 2, 1.0),
    ("soc_max_deviation_pct", "max SOC deviation [pp]", 2, 1.0),
    ("soc_rms_deviation_pct", "RMS SOC deviation [pp]", 2, 1.0),
    ("battery_energy_share_of_fuel_pct", "battery energy drawn, share of fuel energy [%]", 2, 1.0),
    ("ice_mean_efficiency_pct", "ICE mean efficiency, positive torque [%]", 1, 1.0),
    ("em_mean_efficiency_pct", "EM mean efficiency [%]", 1, 1.0),
    ("shifts", "shifts", 0, 1.0),
    ("clutch_heat_J", "clutch heat [kJ]", 1, 1e-3),
    ("clutch_heat_per_km_kJ", "clutch heat per km [kJ/km]", 2, 1.0),
    ("clutch1_max_temperature_C", "max plate temperature C1 [°C]", 1, 1.0),
    ("clutch2_max_temperature_C", "max plate temperature C2 [°C]", 1, 1.0),
    ("drive_offs", "drive-offs / of them from standstill", 0, 1.0),
    ("max_speed_error_mps", "max speed error [m/s]", 2, 1.0),
    ("time_outside_2kmh_s", "time outside ±2 km/h [s]", 1, 1.0),
    ("max_engine_speed_rpm", "max engine speed [rpm]", 0, 1.0),
    ("engine_off_s", "engine off by start-stop [s]", 1, 1.0),
    ("engine_restarts", "engine restarts", 0, 1.0),
    ("restart_fuel_g", "restart fuel [g]", 2, 1.0),
    ("lambda0", "λ0 (equivalence factor base)", 3, 1.0),
    ("shooting_iterations", "shooting runs", 0, 1.0),
    ("compute_time_s", "compute time [s] (a process's first run loads the kernels)", 2, 1.0),
)
#: rows shown only with start-stop, and rows without meaning in conventional mode
_START_STOP_ROWS = ("engine_off_s", "engine_restarts", "restart_fuel_g")
_HYBRID_ROWS = (
    "soc_start_pct",
    "soc_end_pct",
    "soc_max_deviation_pct",
    "soc_rms_deviation_pct",
    "battery_energy_share_of_fuel_pct",
    "em_mean_efficiency_pct",
    "lambda0",
)
#: |SOC end - SOC start| above which a run's fuel is not comparable [percentage points]
SOC_COMPARABLE_PP = 0.5
#: ... or whose battery's net energy exceeds this share of its fuel's energy [%]
SOC_COMPARABLE_SHARE_PCT = 1.0
#: WLTC class 3b phases (name, start, end) [s] (package data README)
WLTC3B_PHASES = (
    ("Low", 0.0, 589.0),
    ("Medium", 589.0, 1022.0),
    ("High", 1022.0, 1477.0),
    ("Extra-high", 1477.0, 1800.0),
)

_CAPTIONS = {
    "ice_operating_points_conventional": (
        "ICE operating points, conventional mode (Fig. 4.20)",
        "Time the engine spends at each speed and torque (blue) on its efficiency map, with the "
        "full-load curve; grey dots: overrun (drag torque). Idling with the clutch open and the "
        "engine off are left out.",
    ),
    "ice_operating_points_hybrid": (
        "ICE operating points, hybrid mode (Fig. 4.21)",
        "As Fig. 4.20 for the hybrid run: load-point shifting by the EMS moves the engine towards "
        "its efficient region.",
    ),
    "ice_distribution_hybrid_vs_conventional": (
        "ICE operating-point distribution (Fig. 4.22)",
        "Time at each engine torque and speed, hybrid against conventional.",
    ),
    "em_operating_points": (
        "EM operating points (Fig. 4.23)",
        "Time the motor spends at each speed and torque (driving above zero, generating below) "
        "within its torque and power limits; zero torque is not shown.",
    ),
    "speed_and_gear": (
        "Cycle following",
        "Desired (cycle) and simulated speed of the requested run, and its gear (0: the "
        "clutch open at standstill or below first-gear speed; in electric driving with the "
        "engine decoupled, the gear of the shift logic).",
    ),
    "clutch_temperature": (
        "Clutch plate temperatures",
        "Friction-plate temperature of C1 (odd gears) and C2 (even gears) of the requested "
        "run: the lumped thermal model of the drive-off simulator (Eq. 4.27, oil cooling of "
        "the engaged or open pack) fed with each clutch's friction heat; both start at the "
        "oil temperature.",
    ),
    "soc_ecms_vs_a_ecms": (
        "State of charge (Fig. 4.24)",
        "SOC over the cycle, adaptive against plain ECMS (the requested run alone with "
        "--no-compare).",
    ),
}


def run_label(summary: dict) -> str:
    """``hybrid, A-ECMS`` / ``hybrid, ECMS`` / ``conventional`` of a run's summary."""
    if summary.get("mode") == "conventional":
        return "conventional"
    return f"hybrid, {str(summary.get('strategy', '')).upper()}"


def _fmt(x: Any, digits: int, scale: float) -> str:
    try:
        v = float(x) * scale
    except (TypeError, ValueError):
        return "—"
    if v != v:  # NaN
        return "—"
    if round(v, digits) == 0.0:
        v = 0.0  # no "-0.00"
    # as the study reports (apa.fmt_num): a real minus sign, no thousands separators
    return (f"{v:.{digits}f}" if digits else f"{round(v):d}").replace("-", "−")


def _num(x: Any, digits: int, scale: float = 1.0, exact: bool = True) -> Any:
    """A numeric cell: ``x × scale`` to ``digits`` decimals, with the exact unscaled value
    (``data-v``) unless ``exact`` is false (a derived share or ratio)."""
    from psychodrive.report import Cell, _raw

    return Cell(_fmt(x, digits, scale), _raw(float(x)) if exact else None, "num")


def _key_table(runs: Sequence[tuple[str, dict]], thesis: dict | None) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    cols = [Column("quantity", "")]
    cols += [
        Column(f"run{i}", escape(label + (" †" if soc_off(s) else "")), "num")
        for i, (label, s) in enumerate(runs)
    ]
    rows = []
    for key, name, digits, scale in _ROWS:
        if key in _START_STOP_ROWS and not any(s.get("start_stop") for _, s in runs):
            continue
        cells = [Cell(name)]
        for label, s in runs:
            text: Any = _fmt(s.get(key), digits, scale)
            if key in _HYBRID_ROWS and s.get("mode") == "conventional":
                text = "—"
            if key == "drive_offs" and key in s:
                # "/", not brackets: the table's brackets hold thesis values (pages review)
                text = f"{int(s['drive_offs'])} / {int(s.get('drive_offs_from_standstill', 0))}"
            ref = (thesis or {}).get(label, {}).get(key)
            raw = s.get(key)
            value = f"{float(raw):.10g}" if isinstance(raw, int | float) and text != "—" else None
            if ref is not None:
                text = Markup(f'{escape(text)} <span class="ref">({ref:g})</span>')
            cells.append(Cell(text, value, "num"))
        rows.append(Row(cells))
    note = (
        "Thesis values in brackets: Table 4.2 (Δv_ACA), Table 4.3 (SOC) and Section 4.5.4 "
        "(mean efficiencies); the thesis reports no fuel consumption for WLTC 3b."
        if thesis
        else ""
    )
    return Table("key_figures", "Key figures of the runs", cols, rows, note)


def soc_off(s: dict) -> bool:
    """A hybrid run's fuel is not at equal charge: it ends more than
    :data:`SOC_COMPARABLE_PP` from its start SOC, or its battery gave or took more than
    :data:`SOC_COMPARABLE_SHARE_PCT` of its fuel's energy (a large battery: 0.009 pp of
    200 kWh was 2.1 % on the urban slice).

    Parameters
    ----------
    s : dict
        A cycle run's summary.

    Returns
    -------
    bool
        True if the run's fuel is not comparable at equal charge.
    """
    if s.get("mode") == "conventional":
        return False
    d, share = charge_offset(s)
    share = 0.0 if not math.isfinite(share) else abs(share)
    return abs(d) > SOC_COMPARABLE_PP or share > SOC_COMPARABLE_SHARE_PCT


def charge_offset(s: dict) -> tuple[float, float]:
    """How far a run ends from equal charge.

    Parameters
    ----------
    s : dict
        A cycle run's summary.

    Returns
    -------
    tuple of float
        SOC end − start [percentage points] and ``battery_energy_share_of_fuel_pct`` [%]
        (positive: the battery gave energy; NaN where the run burnt no fuel or the
        summary lacks it).
    """
    d = float(s.get("soc_end_pct", 0.0)) - float(s.get("soc_start_pct", 0.0))
    share = s.get("battery_energy_share_of_fuel_pct")
    return d, float("nan") if share is None else float(share)


def _settings_table(s: dict, soc_neutral: bool) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    conv = s.get("mode") == "conventional"
    health = s.get("clutch_health")
    items = [
        ("mode", s.get("mode")),
        ("energy management", "—" if conv else str(s.get("strategy")).upper()),
        ("λ0 (equivalence factor base)", "—" if conv else f"{s.get('lambda0'):.4g}"),
        ("SOC-neutral shooting (--soc-neutral)", "yes" if soc_neutral else "no"),
        ("start-stop (--start-stop)", "yes" if s.get("start_stop") else "no"),
        ("electric launch (--electric-launch)", "yes" if s.get("electric_launch") else "no"),
        (
            "engine charging in overrun (--overrun-charging)",
            "—" if conv else ("yes" if s.get("overrun_charging") else "no (engine ≤ 0 N·m)"),
        ),
        ("coarse step (--dt-coarse)", f"{s.get('dt_coarse_s'):g} s"),
        ("slip-phase step (--dt-fine)", f"{s.get('dt_fine_s'):g} s"),
        (
            "clutch health (--clutch-health)",
            "fresh-clutch CoF map" if health is None else f"{health:g} E/E_life",
        ),
        ("fuel density for l/100 km", f"{s.get('fuel_density_g_per_l'):g} g/l"),
        (
            f"CO₂ per gram of fuel (carbon mass fraction {s.get('fuel_carbon_mass_fraction', float('nan')):g})",
            f"{s.get('co2_per_fuel_g_per_g', float('nan')):.3f} g/g",
        ),
        ("engine speed limit", f"{s.get('engine_max_speed_rpm'):.0f} rpm"),
    ]
    return Table(
        "settings",
        "Settings of the requested run",
        [Column("setting", ""), Column("value", "")],
        [Row([Cell(a), Cell(escape(str(b)))]) for a, b in items],
    )


def _mode_table(s: dict) -> Any:
    from driveoff_sim.cycle_sim import MODES
    from psychodrive.report import Cell, Column, Row, Table

    t = s.get("time_in_mode_s", {})
    total = sum(t.values()) or 1.0
    rows = [
        Row(
            [
                Cell(desc),
                _num(t.get(k, 0.0), 1),
                _num(100.0 * t.get(k, 0.0) / total, 1, exact=False),
            ]
        )
        for k, desc in MODES
        if t.get(k, 0.0) > 0.0
    ]
    return Table(
        "modes",
        "Time per operating mode of the requested run",
        [Column("mode", ""), Column("s", "time [s]", "num"), Column("pct", "share [%]", "num")],
        rows,
        "Gear changes while the clutches are open (electric driving, coasting) move no clutch "
        "and are not counted as shifts.",
    )


def _phase_table(main: Any) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    tr = main.trace
    t_end = tr.time_s.to_numpy()
    mid = t_end - 0.5 * tr.dt_s.to_numpy()  # each row covers (t - dt, t]
    dens = float(main.summary.get("fuel_density_g_per_l", 745.0))
    co2 = float(main.summary.get("co2_per_fuel_g_per_g", float("nan")))
    carbon = float(main.summary.get("fuel_carbon_mass_fraction", float("nan")))
    conv = main.summary.get("mode") == "conventional"
    soc_prev = float(main.summary.get("soc_start_pct", float("nan")))
    # distance per row by the trapezoid rule: v_mps is the speed at the row's end (the
    # end speed alone read each phase 0.05-0.23 % short; review: 23.249 of 23.266 km)
    v = tr.v_mps.to_numpy(dtype=float)
    v_prev = np.concatenate(([0.0], v[:-1]))
    row_dist = 0.5 * (v + v_prev) * tr.dt_s.to_numpy(dtype=float)
    rows = []
    for name, a, b in WLTC3B_PHASES:
        m = (mid > a) & (mid <= b)
        fuel = float((tr.fuel_rate_gps[m] * tr.dt_s[m]).sum())
        dist = float(row_dist[m].sum())
        lpk = fuel / dens / (dist / 1e5) if dist > 0 else float("nan")
        soc_end = float(tr.soc_pct[m].iloc[-1]) if m.any() else float("nan")
        d_soc = Cell("—", None, "num") if conv else _num(soc_end - soc_prev, 2, exact=False)
        soc_prev = soc_end
        rows.append(
            Row(
                [
                    Cell(f"{name} ({a:.0f}–{b:.0f} s)"),
                    _num(dist, 3, 1e-3),
                    _num(fuel, 1),
                    _num(lpk, 2, exact=False),
                    _num(fuel * co2 / (dist / 1e3) if dist > 0 else float("nan"), 1, exact=False),
                    d_soc,
                ]
            )
        )
    return Table(
        "phases",
        "Fuel and CO₂ per WLTC phase of the requested run",
        [
            Column("phase", "phase"),
            Column("km", "distance [km]", "num"),
            Column("g", "fuel [g]", "num"),
            Column("l100", "fuel [l/100 km]", "num"),
            Column("co2", "CO₂ [g/km]", "num"),
            Column("dsoc", "SOC change [pp]", "num"),
        ],
        rows,
        "From the trace (fuel rate × step); the phases add up to the summary fuel. "
        "The phase values are not corrected for the battery's charge: a phase that charges the "
        "battery (SOC change > 0) carries fuel that a later phase spends electrically, so only "
        "the whole charge-neutral cycle compares runs. Tank-to-wheel CO₂ of the vehicle "
        f"file's fuel (carbon mass fraction {carbon:g}), hot start (oil and engine warm).",
    )


def _energy_table(energy: dict) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    names = {
        "fuel_chemical_J": "fuel (chemical)",
        "battery_chemical_J": "battery (chemical, net; negative: charged)",
        "kinetic_energy_change_J": "kinetic energy change",
        "grade_work_J": "grade work (negative: downhill)",
        "engine_J": "engine loss",
        "clutch_C1_J": "clutch C1",
        "clutch_C2_J": "clutch C2",
        "transmission_J": "transmission",
        "motor_inverter_J": "motor and inverter",
        "battery_J": "battery loss",
        "friction_brake_J": "friction brake",
        "rolling_J": "rolling resistance",
        "aero_J": "aerodynamic drag",
        "residual_J": "residual (in − out)",
    }
    total_in = abs(energy.get("fuel_chemical_J", 0.0)) + abs(energy.get("battery_chemical_J", 0.0))
    rows = []
    for key, label in names.items():
        if key not in energy:
            continue
        v = float(energy[key])
        share = 100.0 * v / total_in if total_in > 0 else float("nan")
        rows.append(
            Row(
                [
                    Cell(label),
                    _num(v, 1, 1e-3),
                    _num(share, 2, exact=False),
                ],
                "" if key not in ("fuel_chemical_J", "battery_chemical_J") else "source",
            )
        )
    res = energy.get("energy_balance_residual_pct", float("nan"))
    return Table(
        "energy",
        "Energy balance of the requested run",
        [
            Column("item", ""),
            Column("kJ", "energy [kJ]", "num"),
            Column("pct", "[% of |fuel| + |battery|]", "num"),
        ],
        rows,
        f"E_fuel + E_battery = ΔE_kin + Σ losses + E_grade; relative residual {res:.2g} %. "
        "The battery's chemical energy is ∫ V_oc·I dt: charge and discharge happen at different "
        "open-circuit voltages, so its net sign can differ from that of the SOC change (a run "
        "ending slightly above its start SOC can still show a small net discharge).",
    )


def _driveoff_table(d: pd.DataFrame) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    cols = [
        ("time_s", "start [s]", 1, 1.0),
        ("app_pct", "APP [%]", 1, 1.0),
        ("duration_s", "duration [s]", 2, 1.0),
        ("velocity_after_mps", "speed after [m/s]", 2, 1.0),
        ("heat_J", "clutch heat [J]", 0, 1.0),
        ("max_temperature_C", "max C1 temperature [°C]", 1, 1.0),
        ("fuel_g", "fuel [g]", 2, 1.0),
        ("electric_energy_J", "electric [kJ]", 2, 1e-3),
    ]
    rows = []
    for _, r in d.iterrows():
        cells = [_num(r[k], dg, sc) for k, _, dg, sc in cols]
        flags = []
        if int(r["pure_electric"]):
            flags.append("pure electric")
        elif int(r["em_support"]):
            flags.append("EM support")
        if not int(r["locked_up"]):
            flags.append("not locked up")
        if not int(r["from_standstill"]):
            flags.append("while rolling")
        cells.append(Cell(", ".join(flags) or "—"))
        rows.append(Row(cells))
    return Table(
        "driveoffs",
        "Drive-offs of the requested run",
        [Column(k, h, "num") for k, h, _, _ in cols] + [Column("kind", "kind")],
        rows,
        "Every standstill-to-motion of the cycle (and a re-acceleration while rolling with the "
        "clutch open); exact values in driveoffs.csv.",
    )


def _shift_table(sh: pd.DataFrame) -> Any:
    from psychodrive.report import Cell, Column, Row, Table

    up = sh[sh.to_gear > sh.from_gear]
    rows = []
    for g in range(1, 8):
        into = up[up.to_gear == g]
        down = sh[(sh.to_gear == g) & (sh.to_gear < sh.from_gear)]
        if not len(into) and not len(down):
            continue
        phased = into[into.phased == 1]
        rows.append(
            Row(
                [
                    Cell(str(g), None, "num"),
                    Cell("C1" if g % 2 else "C2"),
                    Cell(str(len(into)), None, "num"),
                    Cell(str(len(phased)), None, "num"),
                    _num(into.heat_J.sum(), 2, 1e-3, exact=False),
                    Cell(
                        _fmt(phased.heat_J.mean() if len(phased) else float("nan"), 0, 1.0),
                        None,
                        "num",
                    ),
                    Cell(str(len(down)), None, "num"),
                    _num(down.heat_J.sum(), 2, 1e-3, exact=False),
                    _num(
                        pd.concat([into, down]).max_temperature_C.max()
                        if "max_temperature_C" in sh
                        else float("nan"),
                        1,
                        exact=False,
                    ),
                ]
            )
        )
    return Table(
        "shifts",
        "Shifts per gear of the requested run",
        [
            Column("gear", "into gear", "num"),
            Column("clutch", "clutch"),
            Column("up", "upshifts", "num"),
            Column("phased", "of them power-on", "num"),
            Column("up_heat", "upshift heat [kJ]", "num"),
            Column("mean", "mean power-on heat [J]", "num"),
            Column("down", "downshifts", "num"),
            Column("down_heat", "downshift heat [kJ]", "num"),
            Column("tmax", "max plate temperature [°C]", "num"),
        ],
        rows,
        "Power-on upshifts run the three phases of 5.2.2 (heat ∫T·Δω dt of the on-coming clutch); "
        "the others are impulsive synchronisations (heat = the kinetic-energy loss). Engagements "
        "from neutral count as upshifts into their gear. Max plate temperature: the hottest "
        "moment of the gear's clutch in any shift into the gear (shifts.csv max_temperature_C).",
    )


def build_cycle_page(
    main: Any,
    comparisons: Sequence[Any],
    figures: Sequence[tuple[str, bytes]],
    *,
    vehicle_label: str = "shipped vehicle (mini_clubman_p25.toml)",
    notes: Sequence[str] = (),
    soc_neutral: bool = False,
) -> str:
    """The HTML text of a cycle run's page.

    Parameters
    ----------
    main : CycleResult
        The requested run (its trace, shifts, drive-offs and energy are shown).
    comparisons : sequence of CycleResult
        The comparison runs (key figures only).
    figures : sequence of (str, bytes)
        File name and PNG bytes of each figure written beside the page.
    vehicle_label : str
        Which vehicle was simulated (shown in the header).
    notes : sequence of str
        Warnings of the run (e.g. a comparison that is not SOC-neutral).
    soc_neutral : bool
        The runs were made SOC-neutral by the shooting method (shown in the settings).

    Returns
    -------
    str
        A self-contained HTML document (figures embedded as data URIs).
    """
    from psychodrive import __version__
    from psychodrive.report import Block, FigureBlock, Report, Section, _png_size, render_html

    s = main.summary
    runs = [(run_label(s), s)] + [(run_label(c.summary), c.summary) for c in comparisons]
    thesis = THESIS_WLTC3B if s.get("cycle") == "wltc3b" else None
    lead = (
        "The requested run first, then the runs it is compared with (same cycle, vehicle and "
        "steps; the other energy management and the other mode)."
        if comparisons
        else "The requested run (no comparison runs: --no-compare)."
    )
    blocks = [Block("table", _key_table(runs, thesis))]
    if s.get("cycle") == "wltc3b" and len(main.trace):
        blocks.append(Block("table", _phase_table(main)))
    blocks += [Block("table", _mode_table(s)), Block("table", _settings_table(s, soc_neutral))]
    sections = [
        Section("summary", "Key figures", lead, blocks),
        Section(
            "energy",
            "Energy balance",
            "Where the fuel and battery energy of the requested run went.",
            [Block("table", _energy_table(main.energy))],
        ),
    ]
    if len(main.driveoffs):
        sections.append(
            Section(
                "driveoffs",
                "Drive-offs",
                "Each drive-off of the cycle, simulated forward at 1 ms under the drive-off "
                "controller.",
                [Block("table", _driveoff_table(main.driveoffs))],
            )
        )
    if len(main.shifts):
        sections.append(
            Section("shifts", "Shifts", "", [Block("table", _shift_table(main.shifts))])
        )
    fblocks = []
    for k, (fname, png) in enumerate(figures, start=1):
        stem = fname.rsplit(".", 1)[0]
        title, caption = _CAPTIONS.get(stem, (stem.replace("_", " "), ""))
        caption = f"{title}. {caption}" if caption else title
        w, h = _png_size(png)
        uri = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
        # rendered at 110 dpi; shown at 100 px per inch
        fblocks.append(
            Block(
                "figure",
                FigureBlock(
                    stem,
                    title,
                    caption,
                    k,
                    uri,
                    round(w * 100 / 110),
                    round(h * 100 / 110),
                    "",
                    fname,
                ),
            )
        )
    if fblocks:
        sections.append(
            Section(
                "figures",
                "Operating points and SOC",
                "Figs. 4.20–4.24 of the thesis for this run, how closely it follows the cycle and "
                "its clutch plate temperatures.",
                fblocks,
            )
        )
    files = [
        f'<li><a href="{n}">{n}</a> — {d}</li>'
        for n, d in (
            ("summary.json", "every key figure, the energy balance and the comparison runs"),
            ("trace.csv", "the time series of the requested run"),
            ("shifts.csv", "every shift with its heat and peak plate temperature"),
            ("driveoffs.csv", "every drive-off with its energy flows"),
        )
    ]
    files += [f'<li><a href="{escape(n)}">{escape(n)}</a></li>' for n, _ in figures]
    sections.append(
        Section("files", "Files", "", [Block("html", Markup(f"<ul>{''.join(files)}</ul>"))])
    )
    from driveoff_sim.params import MAPS_NOTICE

    notices = [dict(MAPS_NOTICE)]
    if s.get("start_stop"):
        n = int(s["engine_restarts"])
        times = "once" if n == 1 else f"{n} times"
        notices.append(
            {
                "title": "Start-stop",
                "body": f"The engine was off {s['engine_off_s']:.1f} s "
                + (
                    "at standstill and in the electric part of the drive-offs (electric launch)"
                    if s.get("electric_launch")
                    else "at standstill"
                )
                + f" and restarted {times} ({s['restart_fuel_g']:.2f} g of fuel).",
            }
        )
    for n in notes:
        notices.append({"title": "Comparison", "body": n})
    off = [(label, r) for label, r in runs if soc_off(r)]
    if off:

        def why(r: dict) -> str:
            d, share = charge_offset(r)
            e = (
                f", its battery {'gave' if share > 0 else 'took'} {abs(share):.2f} % of "
                "its fuel's energy"
                if math.isfinite(share)
                else ""
            )
            return f"SOC {d:+.3g} pp{e}"  # 3 digits: a large battery is off at 0.00x pp

        # one item per run with what put it off (the labels hold commas: "hybrid, A-ECMS,
        # hybrid, ECMS" read as four runs; pages review)
        listed = "; ".join(f"{label} ({why(r)})" for label, r in off)  # escaped by the page
        notices.append(
            {
                "title": "Fuel at unequal battery charge",
                "body": f"Marked †: {listed}. A run more than {SOC_COMPARABLE_PP:g} percentage "
                f"points off its start SOC, or whose battery gave or took more than "
                f"{SOC_COMPARABLE_SHARE_PCT:g} % of its fuel's energy, has fuel that is not "
                "comparable with the other runs' (the battery did part of the work, or stored "
                "fuel energy). Run with --soc-neutral to compare fuel at equal charge.",
            }
        )
    if s.get("dv_aca_mps", 0.0) > 0.5 or s.get("time_outside_2kmh_s", 0.0) > 1.0:
        notices.append(
            {
                "title": "The car could not follow the cycle",
                "body": f"Δv_ACA {s['dv_aca_mps']:.2f} m/s, up to {s['max_speed_error_mps']:.1f} "
                f"m/s off, {s['time_outside_2kmh_s']:.1f} s outside ±2 km/h of the cycle; compare "
                "v_des_mps and v_mps in trace.csv.",
            }
        )
    if s.get("engine_overspeed_s", 0.0) > 0.0:
        notices.append(
            {
                "title": "Engine overspeed",
                "body": f"The engine ran above its {s['engine_max_speed_rpm']:.0f} rpm limit for "
                f"{s['engine_overspeed_s']:.1f} s (up to {s['max_engine_speed_rpm']:.0f} rpm): "
                "the cycle asks for more acceleration than the car has in its gears.",
            }
        )
    if s.get("em_overspeed_s", 0.0) > 0.0:
        notices.append(
            {
                "title": "Motor overspeed",
                "body": f"The motor ran above its {s['em_max_speed_rpm']:.0f} rpm limit for "
                f"{s['em_overspeed_s']:.1f} s (up to {s['max_em_speed_rpm']:.0f} rpm), turning "
                "with an even gear; it gives no torque there.",
            }
        )
    duration = float(main.cycle.time_s[-1] - main.cycle.time_s[0])
    report = Report(
        title=f"Driving cycle {s.get('cycle')} — {run_label(s)}",
        subtitle="The 48 V P2.5 mild hybrid on a driving cycle (hybrid forward/backward approach, thesis 4.4)",
        meta=f"driven {s['distance_m'] / 1e3:.3f} km of the cycle's "
        f"{s.get('cycle_distance_m', s['distance_m']) / 1e3:.3f} km in {duration:.0f} s · "
        f"{vehicle_label} · "
        f"driveoff-sim {__version__}",
        sections=sections,
        notices=notices,
        footer=Markup("Generated by <b>driveoff-sim cycle</b> ") + escape(__version__) + ".",
    )
    return render_html(report)
