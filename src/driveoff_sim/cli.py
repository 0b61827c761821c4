"""The ``driveoff-sim`` command line (simulator of the P2.5 mild-hybrid drive-off)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from driveoff_sim import __version__
from driveoff_sim.params import MAPS_LABEL
from psychodrive._cli import make_app, run_app
from psychodrive._io import written_summary
from psychodrive._read import is_number
from psychodrive.errors import PsychodriveError, number_text, written_alike

app = make_app(
    "driveoff-sim",
    __version__,
    help="Simulate drive-offs and driving cycles of the 48 V P2.5 mild hybrid and score them.",
    root_doc="driveoff-sim: drive-off and cycle simulation of a 48 V P2.5 mild hybrid.",
)
console = Console()
err_console = Console(stderr=True)


# === driveoff / metrics / cooling (drive-off simulation) ===

_EXTRA = {"allow_extra_args": True, "ignore_unknown_options": True}


def _terminal_table(
    df: Any, columns: list[tuple[str, str, int]], title: str, group: str | None = None
) -> Any:
    """:func:`driveoff_sim._terminal.terminal_table` with ``(column, header, decimals)``
    per column; ``em`` reads "with" / "w/o"."""
    from driveoff_sim._terminal import number_cell, terminal_table

    digits = {c: d for c, _, d in columns}

    def cell(c: str, v: Any) -> str:
        if c == "em":
            return "with" if str(v) in ("with_em", "True", "1") else "w/o"
        text = number_cell(v, digits[c])
        if c in ("app_pct", "oil_flow_l_per_min") and text != "–":
            # as given: APP 12.5 and 12.4 % both showed "12", a 0.02 l/min flow "0.0" (review)
            return f"{float(v):g}"
        return text

    return terminal_table(df, [(c, h) for c, h, _ in columns], title, cell, group=group)


def _numbers(
    first: list[str] | None, extra: list[str], option: str, default: tuple[float, ...]
) -> list[float]:
    """Values of a multi-value option: ``--app 10 20 30`` (click sees the tail as extra args).

    A repeated value is an error (``--app 30 30`` would run and write 30 % twice).

    Extra arguments without the option, and unknown options (which click passes on as
    extra arguments here), are errors instead of silently becoming values.
    """
    # where a stray value stands first: "cooling --app 30 40" said "values go after
    # --flow", as if 40 were an oil flow (review)
    _extras_follow(option, extra)
    if extra and not first:
        raise PsychodriveError(
            f"unexpected argument(s) {' '.join(map(str, extra))}; values go after {option}"
        )
    raw = list(first or []) + list(extra)
    if not raw:
        return list(default)
    vals = []
    for tok in raw:
        for part in str(tok).replace(",", " ").split():
            try:
                vals.append(float(part))
            except ValueError:
                if part.startswith("--"):
                    if first and tok is first[0]:
                        # "--app --out x": click took --out as --app's first value
                        raise PsychodriveError(
                            f"{option} needs at least one value (got the option {part} "
                            "right after it)"
                        ) from None
                    raise PsychodriveError(
                        f"no such option {part!r} (or {option} is missing its values)"
                    ) from None
                raise PsychodriveError(f"{option}: expected numbers, got {part!r}") from None
    if not vals:  # --app "" or "," (ran nothing, or failed in a regression)
        raise PsychodriveError(
            f"{option}: expected at least one number, got {' '.join(map(repr, raw))}"
        )
    dupes = sorted({v for v in vals if vals.count(v) > 1})
    if dupes:
        shown = " ".join(f"{v:g}" for v in dupes)
        raise PsychodriveError(f"{option} {shown}: each value once (given more than once)")
    # values are named by 6 significant digits (traces/app30_without_em.csv, the tables):
    # 30 and 30.000001 wrote one trace over the other (vehicle-file review)
    alike = written_alike(vals, "g")
    if alike:
        text = min(alike)
        which = alike[text]
        raise PsychodriveError(
            f"{option}: {' and '.join(map(repr, which))} are both written as {text} (file and "
            "table names keep 6 significant digits); give values that differ there"
        )
    return vals


#: Plate temperature above which ``cycle`` warns [°C] (a wet clutch's friction lining
#: stands roughly 300-350 °C; the lumped thermal model has no limit of its own).
CLUTCH_TEMPERATURE_WARN_C = 350.0


def _cycle_first(cycle: str, extra: list[str]) -> None:
    """A CYCLE given after a multi-value option is an error saying so.

    In ``compare --weights 0.9 0.92 urban`` click takes 0.9 for ``--weights``, 0.92 for
    CYCLE and passes ``urban`` on as an extra value, which read "--weights: expected
    numbers, got 'urban'". When CYCLE is a number and an extra value names a cycle (a
    shipped name or a CSV file), the error says where CYCLE goes.
    """
    try:
        float(cycle)
    except ValueError:
        return
    from driveoff_sim.cycles import CYCLE_NAMES

    for tok in extra:
        t = str(tok)
        if t.strip().lower() in CYCLE_NAMES or t.lower().endswith(".csv"):
            raise PsychodriveError(
                f"CYCLE {t!r} stands after a multi-value option, which took {cycle!r} as the "
                f"cycle; give CYCLE right after the command (e.g. compare {t} --variant ... "
                "--weights ...)"
            )


def _extras_follow(option: str, extra: list[str]) -> None:
    """Every extra value must be a value of ``option`` on the command line.

    click hands the values after the first of ``--app 10 20 30`` on as extra arguments,
    without saying which option they followed: in ``cooling --app 30 40 --flow 1`` the
    stray 40 (``--app`` takes one value there) became an oil flow of 40 l/min. The command
    line is walked by position with each option's arity (flags take none, the others one,
    ``option`` any number); a value no option takes is an error naming where it stands.
    Unknown options are left to :func:`_numbers` ("no such option").
    """
    try:  # typer >= 0.23 vendors click as typer._click
        from typer._click.globals import get_current_context
    except ImportError:  # pragma: no cover - older typer on top of click
        from click import get_current_context

    from psychodrive import _cli

    argv = _cli.LAST_ARGV
    ctx = get_current_context(silent=True)
    if ctx is None or not argv or not extra or ctx.info_name not in argv:
        return
    arity: dict[str, int] = {}
    for prm in ctx.command.params:
        if getattr(prm, "param_type_name", "") == "option":
            flag = bool(getattr(prm, "is_flag", False) or getattr(prm, "count", False))
            n = 0 if flag else max(int(prm.nargs), 1)
            for name in (*prm.opts, *prm.secondary_opts):
                arity[name] = n
    toks = argv[argv.index(ctx.info_name) + 1 :]
    # the command's positional arguments (e.g. compare's CYCLE) are not stray values
    positional = [
        str(ctx.params.get(prm.name))
        for prm in ctx.command.params
        if getattr(prm, "param_type_name", "") == "argument"
    ]
    k, in_list, prev = 0, False, None
    while k < len(toks):
        t = toks[k]
        if t == "--":
            break
        if not in_list and t in positional:
            positional.remove(t)
            k += 1
            continue
        if t.startswith("-") and t not in ("-",) and not is_number(t):
            name, eq, _ = t.partition("=")
            if name == option:
                in_list, prev = True, name
                k += 1
                continue
            in_list = False
            n = arity.get(name)
            if n is None:  # unknown option: reported by _numbers
                return
            prev = name
            k += 1 + (0 if eq else n)
            continue
        if not in_list:
            where = (
                f"after {prev}: {prev} takes {'no value' if arity.get(prev) == 0 else 'one value'}"
                if prev
                else "before any option"
            )
            raise PsychodriveError(
                f"unexpected value {t} {where} (only {option} takes several values)"
            )
        k += 1


#: How the drive-off commands' messages name their options.
_RUN_OPTION_NAMES = {"app": "--app", "dt": "--dt", "t_end": "--t-end", "flow": "--flow"}


def _em_modes(em: str) -> list[bool]:
    table = {"on": [True], "off": [False], "both": [False, True]}
    if em not in table:
        raise PsychodriveError(
            f"--em {em!r}: expected on (motor available), off (motor disabled) or both"
        )
    return table[em]


def _trace_table(trace, dt: float):
    step = max(1, int(round(0.01 / dt)))
    return trace.iloc[::step].reset_index(drop=True)


@app.command(
    "driveoff",
    context_settings=_EXTRA,
    short_help="Simulate drive-offs with and without EM (thesis 5.1).",
)
def driveoff_cmd(
    ctx: typer.Context,
    app_pct: Annotated[
        list[str] | None,
        typer.Option("--app", help="Pedal positions in % (default: --app 10 20 30 40 50)."),
    ] = None,
    em: Annotated[str, typer.Option(help="Electric support: on, off or both.")] = "both",
    vehicle: Annotated[
        str | None, typer.Option(help="Vehicle TOML file (merged over the shipped one).")
    ] = None,
    dt: Annotated[float, typer.Option(help="Step size in s (1e-5 <= dt <= 0.002).")] = 1e-3,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/driveoff",
) -> None:
    """Simulate drive-offs (thesis 5.1): driveoffs.csv, energy.csv, traces/*.csv, Figs. 5.2-5.3."""
    from pathlib import Path

    from driveoff_sim.experiments import check_run_options, energy_table, sweep
    from driveoff_sim.params import load_vehicle
    from driveoff_sim.plots import driveoff_figure
    from psychodrive._io import atomic_write_bytes, atomic_write_csv

    apps = _numbers(app_pct, ctx.args, "--app", (10.0, 20.0, 30.0, 40.0, 50.0))
    check_run_options(apps, dt, names=_RUN_OPTION_NAMES)
    # the traces it will write are inputs' names too (a vehicle file saved as
    # traces/app20_with_em.csv was replaced by that trace, exit 0; options review)
    traces = tuple(_trace_name(a, m) for a in apps for m in _em_modes(em))
    _check_out_dir(
        out,
        (*DRIVEOFF_TABLES, *traces),
        inputs=(vehicle,),
        command="driveoff-sim driveoff",
        sure=DRIVEOFF_TABLES,
    )
    veh = load_vehicle(vehicle)
    table, results = sweep(apps, _em_modes(em), veh, dt, progress=True, keep_traces=True)
    files: dict[str, object] = {"driveoffs.csv": table, "energy.csv": energy_table(results)}
    for r in results:
        files[_trace_name(r.app_pct, r.em)] = _trace_table(r.trace, dt)
    low = [r for r in results if r.app_pct <= 20.0]
    high = [r for r in results if r.app_pct > 20.0]
    figs = {}
    if low:
        figs["fig_5_2_driveoffs"] = driveoff_figure(
            low, "Drive-offs at low APP (cf. Fig. 5.2)", veh.em.max_torque_Nm
        )
    if high:
        figs["fig_5_3_driveoffs"] = driveoff_figure(
            high, "Drive-offs at higher APP (cf. Fig. 5.3)", veh.em.max_torque_Nm
        )
    root = Path(out)
    owned = (
        *DRIVEOFF_TABLES,
        *(
            f"{stem}.{fmt}"
            for stem in ("fig_5_2_driveoffs", "fig_5_3_driveoffs")
            for fmt in ("png", "svg")
        ),
    )
    # traces/app<APP>_<with|without>_em.csv of an earlier run; other files there are kept
    trace_names = r"traces/app[0-9]+(\.[0-9]+)?_(with|without)_em\.csv"
    staged = _staged(root, owned, owned_patterns=(trace_names,), keep=(vehicle,))
    with staged as stage:
        for name, df in files.items():
            atomic_write_csv(stage / name, df)
        for stem, blobs in figs.items():
            for fmt, data in blobs.items():
                atomic_write_bytes(stage / f"{stem}.{fmt}", data)
    cols = [
        ("app_pct", "APP\n[%]", 0),
        ("em", "EM", 0),
        ("max_acceleration_mps2", "a_max\n[m/s²]", 2),
        ("mean_jerk_mps3", "jerk\n[m/s³]", 2),
        ("duration_s", "duration\n[s]", 2),
        ("heat_J", "heat\n[J]", 0),
        ("max_clutch_temperature_C", "T_max\n[°C]", 1),
        ("fuel_g", "fuel\n[g]", 3),
        ("electric_energy_J", "E_el\n[J]", 0),
    ]
    cols = [c for c in cols if c[0] in table.columns]
    console.print(_terminal_table(table, cols, "Drive-offs (driveoffs.csv)", group="app_pct"))
    for note in _unfinished_driveoffs(results, veh):
        err_console.print(f"warning: {note}", highlight=False, soft_wrap=True)
    console.print(written_summary(root, staged.written), highlight=False)


def _trace_name(app_pct: float, em: bool) -> str:
    """The file ``driveoff`` writes a drive-off's trace to, inside ``--out``."""
    from driveoff_sim.experiments import EM_LABELS

    return f"traces/app{app_pct:g}_{EM_LABELS[em]}.csv"


def _years(y: float) -> str:
    """A lifetime in years: one decimal, three significant digits below a year (100 km
    showed "0.0 years", 30 million km "2e+03")."""
    return f"{y:.1f}" if y >= 1.0 else f"{y:.3g}"


#: Speed after a lock-up below which the car did not drive off (wheels spinning) [m/s];
#: `driveoff` and `score` warn about such drive-offs.
_STANDING_MPS = 0.05


def _unfinished_driveoffs(results, veh) -> list[str]:
    """Why a drive-off has no duration: it did not lock up within the simulated time (a
    12 % grade at 20 % APP: the table showed '–' and 51 kJ of heat without comment)."""
    import math

    import numpy as np

    notes = []
    for r in results:
        dur = r.metrics.get("duration_s", math.nan)
        v_after = r.metrics.get("velocity_after_mps", math.nan)
        if not math.isnan(dur) and v_after < _STANDING_MPS:
            # the clutch closed but the car stands (wheel spin: the vehicle-file review's
            # 1e-12 kg m^2 inertias reported a 0.054 s drive-off at 5e-6 m/s, exit 0)
            notes.append(
                f"APP {r.app_pct:g} % {'with' if r.em else 'without'} EM: the clutch locked up "
                f"after {dur:.2f} s with the car at {v_after:.3f} m/s: it did not drive off "
                "(wheels spinning or the vehicle file's inertias, radius or axle loads "
                "implausible); its metrics are not those of a drive-off"
            )
            continue
        if not math.isnan(dur):
            # the car moves, but the wheels spin beyond the tyre's friction peak (the
            # README's example vehicle at 50 % APP: slip 193 % at lock-up, a_max 4.74 m/s²,
            # without a word; review)
            slip = r.trace.tire_slip.to_numpy()
            if len(slip) and slip.max() > veh.tire.slip_at_mu_max:
                k = int(np.argmax(slip))
                notes.append(
                    f"APP {r.app_pct:g} % {'with' if r.em else 'without'} EM: the wheels spin, "
                    f"tyre slip up to {100.0 * slip[k]:.0f} % at "
                    f"{float(r.trace.time_s.iloc[k]):.2f} s (the friction peak is at "
                    f"{100.0 * veh.tire.slip_at_mu_max:g} %, \\[tire] slip_at_mu_max): the drive "
                    "torque exceeds what the tyres transmit; its metrics describe a wheel-spin "
                    "launch"
                )
            continue
        v = r.trace.speed_mps.to_numpy()
        back = max(-float(v.min()), 0.0)
        grade = veh.vehicle.road_grade_pct
        why = (
            f"; the pedal's drive torque may not climb the vehicle file's {grade:g} % grade"
            if grade > 0.0
            else ""
        )
        notes.append(
            f"APP {r.app_pct:g} % {'with' if r.em else 'without'} EM: no lock-up within the "
            f"{float(r.trace.time_s.iloc[-1]):.1f} s simulated (speed at the end "
            f"{float(v[-1]):.2f} m/s"
            + (f", rolled back up to {back:.2f} m/s" if back > 0.01 else "")
            + f"){why}; its metrics cover the whole run"
        )
    return notes


@app.command("metrics", short_help="Drive-off metrics of a measured or simulated trace.")
def metrics_cmd(
    trace_csv: Annotated[
        str,
        typer.Argument(
            metavar="TRACE_CSV", help="Drive-off trace CSV (time_s, acceleration_mps2, ...)."
        ),
    ],
    mass_kg: Annotated[
        float | None, typer.Option("--mass-kg", help="Vehicle mass for Eq. 5.1 in kg.")
    ] = None,
    sync_tolerance_rpm: Annotated[
        float, typer.Option(help="Lock-up speed tolerance in rpm.")
    ] = 10.0,
    lowpass_hz: Annotated[
        float | None,
        typer.Option(
            "--lowpass-hz",
            help="Filter a measured acceleration first: zero-phase 2nd-order Butterworth "
            "low-pass at this cut-off in Hz (e.g. 10).",
        ),
    ] = None,
    out: Annotated[
        str | None,
        typer.Option(
            help="Also write the metrics here: FILE.json (an object) or FILE.csv (one row, "
            "scorable with psychodrive score)."
        ),
    ] = None,
) -> None:
    """Drive-off metrics of a measured (or simulated) trace, with the simulator's definitions."""
    import math

    from driveoff_sim.metrics import METRIC_NAMES, driveoff_metrics, read_trace_csv
    from psychodrive._io import atomic_write_csv, atomic_write_json, check_out_file

    # a road vehicle, as the vehicle file's [vehicle] mass_kg (999999 kg gave an overall
    # efficiency of 13151 %; options review)
    if mass_kg is not None and not (100.0 <= mass_kg <= 1e5):
        raise PsychodriveError(
            f"--mass-kg: expected a vehicle mass in [100, 1e5] kg, got {number_text(mass_kg)}"
        )
    # at least 1 Hz: a drive-off's rise takes a fraction of a second to a few seconds (0.01
    # Hz flattened it and the trace was blamed: "never becomes positive"; options review)
    if lowpass_hz is not None and not (math.isfinite(lowpass_hz) and lowpass_hz >= 1.0):
        raise PsychodriveError(
            f"--lowpass-hz: expected a cut-off of at least 1 Hz (below half the sample rate), "
            f"got {number_text(lowpass_hz)}"
        )
    if not (0 < sync_tolerance_rpm < 10000):
        raise PsychodriveError(
            f"--sync-tolerance-rpm: expected a positive speed difference below 10000 rpm, "
            f"got {sync_tolerance_rpm}"
        )
    if out:
        if Path(out).suffix.lower() not in (".json", ".csv"):
            raise PsychodriveError(
                f"--out {out}: expected a .json file (the metrics as an object) or a .csv "
                "file (one row, as psychodrive score reads it)"
            )
        check_out_file(
            out,
            "--out",
            inputs=(trace_csv,),
            expect_columns=tuple(METRIC_NAMES),
            exact_columns=True,
            command="driveoff-sim metrics",
        )
    df = read_trace_csv(trace_csv)
    met = driveoff_metrics(
        df,
        vehicle_mass_kg=mass_kg,
        sync_tolerance_rpm=sync_tolerance_rpm,
        lowpass_hz=lowpass_hz,
        source=trace_csv,
    )
    for k, v in met.items():
        console.print(f"{k:28s} {v:.6g}")
    from driveoff_sim.metrics import METRIC_NEEDS

    # say which NaN metrics lack a column (a NaN with all its columns present, e.g. the EM
    # efficiency of a drive-off without EM, is a value, not a missing input)
    lacking = {
        k: [c for c in METRIC_NEEDS.get(k, ()) if c not in df.columns]
        for k, v in met.items()
        if v != v
    }
    lacking = {k: cs for k, cs in lacking.items() if cs}
    if lacking:
        absent = sorted({c for cs in lacking.values() for c in cs})
        err_console.print(
            f"note: {trace_csv} has no column(s) {', '.join(absent)}; "
            f"{', '.join(lacking)} are NaN without them (see README: metrics)"
        )
    if lowpass_hz is None:
        from driveoff_sim.metrics import noise_note

        note = noise_note(df, met["max_acceleration_mps2"], trace_csv)
        if note:
            err_console.print(note, highlight=False)
    no_lockup = met["duration_s"] != met["duration_s"]  # NaN
    if no_lockup and {"engine_speed_rpm", "clutch_speed_rpm"} <= set(df.columns):
        err_console.print(
            f"note: {trace_csv}: clutch_speed_rpm never comes within {sync_tolerance_rpm:g} rpm "
            "of engine_speed_rpm: no lock-up, duration_s is NaN and the whole trace is the "
            "drive-off window"
        )
    if out and Path(out).suffix.lower() == ".csv":
        import pandas as pd

        atomic_write_csv(out, pd.DataFrame([met]))
    elif out:
        atomic_write_json(out, met)
    if out:  # on stderr: stdout is the metrics listing (every other command says it too)
        err_console.print(f"wrote {out}", highlight=False, soft_wrap=True)


@app.command(
    "cooling",
    context_settings=_EXTRA,
    short_help="Oil-flow cooling study of the clutch (thesis Fig. 5.5).",
)
def cooling_cmd(
    ctx: typer.Context,
    app_pct: Annotated[float, typer.Option("--app", help="Pedal position in %.")] = 50.0,
    flow: Annotated[
        list[str] | None, typer.Option(help="Oil flow rates in l/min (default: --flow 0.5 1 3 5).")
    ] = None,
    vehicle: Annotated[str | None, typer.Option(help="Vehicle TOML file.")] = None,
    dt: Annotated[float, typer.Option(help="Step size in s (1e-5 <= dt <= 0.002).")] = 1e-3,
    t_end: Annotated[
        float, typer.Option("--t-end", help="Simulated time in s (at most 600).")
    ] = 8.0,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/cooling",
) -> None:
    """Oil-flow cooling study (Fig. 5.5): cooling.csv, cooling_curves.csv, fig_5_5_cooling."""
    from pathlib import Path

    from driveoff_sim.experiments import cooling_study
    from driveoff_sim.params import load_vehicle
    from driveoff_sim.plots import cooling_figure
    from psychodrive._io import atomic_write_bytes, atomic_write_csv

    flows = _numbers(flow, ctx.args, "--flow", (0.5, 1.0, 3.0, 5.0))
    _check_out_dir(
        out,
        sure=COOLING_OUTPUTS,
    )
    summary, curves = cooling_study(
        app_pct, flows, load_vehicle(vehicle), dt, t_end=t_end, names=_RUN_OPTION_NAMES
    )
    fig = cooling_figure(curves, app_pct)
    root = Path(out)
    staged = _staged(root, COOLING_OUTPUTS)
    with staged as stage:
        atomic_write_csv(stage / "cooling.csv", summary)
        atomic_write_csv(stage / "cooling_curves.csv", curves)
        for fmt, data in fig.items():
            atomic_write_bytes(stage / f"fig_5_5_cooling.{fmt}", data)
    cols = [
        ("oil_flow_l_per_min", "oil flow\n[l/min]", 1),
        ("em", "EM", 0),
        ("heat_J", "heat\n[J]", 0),
        ("max_clutch_temperature_C", "T_max\n[°C]", 2),
        ("time_of_max_s", "at\n[s]", 3),
        ("end_temperature_C", "T_end\n[°C]", 2),
        ("cooling_drop_C", "drop\n[°C]", 2),
    ]
    cols = [c for c in cols if c[0] in summary.columns]
    title = f"Oil-flow cooling at {app_pct:g} % APP (cooling.csv)"
    console.print(_terminal_table(summary, cols, title, group="oil_flow_l_per_min"))
    for row in summary[summary["duration_s"].isna()].itertuples():
        err_console.print(
            f"warning: oil flow {row.oil_flow_l_per_min:g} l/min {str(row.em).replace('_em', ' EM')}"
            f": no lock-up within the {t_end:g} s simulated (--t-end): heat and temperatures "
            "are those of the run so far, not of a finished drive-off and its cooling",
            highlight=False,
            soft_wrap=True,
        )
    console.print(written_summary(root, staged.written), highlight=False)


# === cycle / fuel-improvement / upshift / clutch-life (cycles) ===


@app.command("clutch-life", short_help="Clutch ageing: lifetime heat share, remaining useful life.")
def clutch_life_cmd(
    km_per_year: Annotated[float, typer.Option(help="Annual mileage [km].")] = 15_000.0,
    drive_offs_per_day: Annotated[
        float | None, typer.Option(help="Drive-offs per day (alternative to --drive-offs-per-km).")
    ] = None,
    drive_offs_per_km: Annotated[
        float | None,
        typer.Option(help="Drive-offs per km (default: 0.148, implied by the thesis' 9.62 %)."),
    ] = None,
    heat_per_driveoff_kj: Annotated[
        float, typer.Option("--heat-per-driveoff-kj", help="Heat of one drive-off [kJ].")
    ] = 10.0,
    heat_per_km_kj: Annotated[
        float,
        typer.Option("--heat-per-km-kj", help="Clutch heat per km, drive-offs included [kJ/km]."),
    ] = 15.35,
    lifetime_km: Annotated[
        float, typer.Option(help="Design mileage of the clutch [km].")
    ] = 250_000.0,
    em_heat_reduction: Annotated[
        float, typer.Option(help="Drive-off heat reduction by the EM [%] (100 = purely electric).")
    ] = 100.0,
    slope: Annotated[
        float | None,
        typer.Option(help="Measured CoF slope (Eq. 4.34) [1/(rad/s)] for the RUL estimate."),
    ] = None,
    energy_kj: Annotated[
        float | None,
        typer.Option(
            "--energy-kj", help="Cumulative dissipated clutch energy so far [kJ] (with --slope)."
        ),
    ] = None,
    out: Annotated[
        str | None, typer.Option(help="Write clutch_life.json and the CoF figure here.")
    ] = None,
) -> None:
    """Clutch ageing: lifetime share of drive-off heat (5.2.1) and remaining useful life (4.3.2)."""
    import math

    from driveoff_sim import clutch_life as cl
    from psychodrive._io import atomic_write_json

    # options are checked here, in the units the user typed
    # upper bounds far beyond any road vehicle (review: --km-per-year 1e-300 printed a
    # 300-digit lifetime, 1e308 printed 0.0 years, --slope 1e300 ran)
    for opt_name, val, lo, hi, strict in (
        ("--km-per-year", km_per_year, 1.0, 1e6, False),
        ("--heat-per-driveoff-kj", heat_per_driveoff_kj, 0.0, 1e4, True),
        ("--heat-per-km-kj", heat_per_km_kj, 0.0, 1e4, True),
        ("--lifetime-km", lifetime_km, 100.0, 1e8, False),
        ("--em-heat-reduction", em_heat_reduction, 0.0, 100.0, False),
        ("--drive-offs-per-day", drive_offs_per_day, 0.0, 1e4, False),
        ("--drive-offs-per-km", drive_offs_per_km, 0.0, 100.0, False),
        ("--energy-kj", energy_kj, 0.0, 1e9, True),
        ("--slope", slope, -1e-2, 1e-2, False),
    ):
        if val is None:
            continue
        ok = math.isfinite(val) and (val > lo if strict else val >= lo) and val <= hi
        if not ok:
            rng = f"{'>' if strict else '>='} {lo:g}" + (
                "" if hi == math.inf else f" and <= {hi:g}"
            )
            if opt_name == "--slope":
                rng = "a CoF slope in [-0.01, 0.01] 1/(rad/s) (the model's lie within ±4e-4)"
            raise PsychodriveError(f"{opt_name}: expected {rng}, got {number_text(val)}")
    if out is not None:
        _check_out_dir(out, sure=CLUTCH_LIFE_OUTPUTS)

    share = cl.lifetime_share(
        km_per_year=km_per_year,
        drive_offs_per_day=drive_offs_per_day,
        drive_offs_per_km=drive_offs_per_km,
        heat_per_driveoff_J=heat_per_driveoff_kj * 1e3,
        heat_per_km_J=heat_per_km_kj * 1e3,
        lifetime_km=lifetime_km,
        em_heat_reduction_pct=em_heat_reduction,
    )
    result: dict = {
        "lifetime_share": share.as_dict(),
        "cof_slope_zero_crossing_pct": 100 * cl.zero_crossing_health(),
    }
    if (slope is None) != (energy_kj is None):
        raise PsychodriveError("--slope and --energy-kj go together (both or neither)")
    if slope is not None and energy_kj is not None:
        result["remaining_useful_life"] = cl.remaining_useful_life(
            slope, energy_kj * 1e3, heat_per_km_J=heat_per_km_kj * 1e3, lifetime_km=lifetime_km
        ).as_dict()
    console.print(f"drive-offs per km        {share.drive_offs_per_km:.4f}")
    console.print(f"drive-off share of heat  {share.driveoff_share_pct:.2f} %")
    console.print(
        f"lifetime                 {_years(share.lifetime_years)} years, {share.lifetime_drive_offs:.0f} drive-offs, {share.lifetime_energy_J / 1e9:.3f} GJ"
    )
    console.print(
        f"heat saved by the EM     {share.heat_share_saved_pct:.2f} % -> lifetime +{share.life_extension_pct:.2f} %"
    )
    if "remaining_useful_life" in result:
        r = result["remaining_useful_life"]
        console.print(
            f"health {100 * r['health']:.1f} % of lifetime ({r['phase']}); remaining "
            f"{r['remaining_energy_J'] / 1e6:.4g} MJ ≈ {r['remaining_km']:.0f} km"
        )
        ratio = r["lifetime_energy_J"] / share.lifetime_energy_J
        if r["phase"].startswith("degrading") and not (1 / 3 <= ratio <= 3):
            console.print(
                f"[yellow]warning:[/] the slope and energy imply a lifetime energy of "
                f"{r['lifetime_energy_J'] / 1e9:.4g} GJ, {ratio:.3g} x the nominal "
                f"{share.lifetime_energy_J / 1e9:.4g} GJ (--lifetime-km x --heat-per-km-kj): "
                "check that --energy-kj is in kJ and --slope in 1/(rad/s)",
                highlight=False,
            )
    if out is not None:
        from pathlib import Path

        out_dir = Path(out)
        staged = _staged(out_dir, CLUTCH_LIFE_OUTPUTS)
        with staged as stage:
            atomic_write_json(stage / "clutch_life.json", {**result, "maps": MAPS_LABEL})
            cl.plot_degradation(stage / "clutch_cof_degradation.png")
        console.print(written_summary(out_dir, staged.written), highlight=False)


#: Every file ``driveoff-sim cycle`` may write (a run removes the ones it did not produce,
#: so that a folder never mixes two runs).
#: Files each command writes into ``--out`` on every run: checked before the simulation
#: (a read-only one is refused) and handed to the staged writer as the command's own.
DRIVEOFF_TABLES = ("driveoffs.csv", "energy.csv")  # and traces/, the figures of the APPs run
COOLING_OUTPUTS = (
    "cooling.csv",
    "cooling_curves.csv",
    "fig_5_5_cooling.png",
    "fig_5_5_cooling.svg",
)
CLUTCH_LIFE_OUTPUTS = ("clutch_life.json", "clutch_cof_degradation.png")
FUEL_OUTPUTS = (
    "fuel_improvement.csv",
    "fuel_improvement_details.csv",
    "fuel_improvement.json",
    "fuel_improvement.png",
    "driveoff_energy_flows.png",
)
UPSHIFT_OUTPUTS = ("upshifts.csv", "load_point_upshift.csv")
#: the cycle files written on every run (the figures of a comparison may be absent)
CYCLE_ALWAYS = (
    "summary.json",
    "trace.csv",
    "shifts.csv",
    "driveoffs.csv",
    "index.html",
    "speed_and_gear.png",
    "clutch_temperature.png",
)
CYCLE_OUTPUTS = (
    "summary.json",
    "index.html",
    "trace.csv",
    "shifts.csv",
    "driveoffs.csv",
    "ice_operating_points_conventional.png",
    "ice_operating_points_hybrid.png",
    "ice_distribution_hybrid_vs_conventional.png",
    "em_operating_points.png",
    "soc_ecms_vs_a_ecms.png",
    "speed_and_gear.png",
    "clutch_temperature.png",
)


def _check_out_dir(
    out_dir, owned: tuple[str, ...] = (), inputs=(), command=None, sure: tuple[str, ...] = ()
) -> None:
    """Fail before any work if ``--out`` cannot be a folder, a file it will hold is a folder,
    one is an input of the command (``inputs``) or a study's stored file, the folder holds
    another command's outputs that ``command`` would overwrite, or a file the command always
    writes (``sure``) is read-only (found only after the simulation before)."""
    from pathlib import Path

    from psychodrive._io import check_foreign_outputs, check_out_outputs, check_replaceable

    check_out_outputs(out_dir, owned, tuple(i for i in inputs if i is not None))
    if command is not None:
        check_foreign_outputs(out_dir, command)
    check_replaceable([Path(out_dir) / n for n in sure])


def _staged(out_dir, owned: tuple[str, ...], owned_patterns: tuple[str, ...] = (), keep=()):
    """The command's outputs, written all-or-nothing (:class:`psychodrive._io.StagedOutputs`)."""
    from psychodrive._io import StagedOutputs

    keep = tuple(k for k in keep if k is not None)
    return StagedOutputs(
        out_dir, owned, owned_patterns, last=("index.html", "summary.json"), keep=keep
    )


def _vehicle_label(vehicle: str | None) -> str:
    """How a page names the simulated vehicle."""
    from pathlib import Path

    return (
        "shipped vehicle (mini_clubman_p25.toml)"
        if vehicle is None
        else f"vehicle {Path(vehicle).name}"
    )


def _cycle_vehicle(vehicle: str | None):
    from driveoff_sim.params import load_vehicle

    return load_vehicle(vehicle)


@app.command("cycle", short_help="Drive a cycle (wltc3b, urban or a CSV) under the EMS.")
def cycle_cmd(
    ctx: typer.Context,
    cycle: Annotated[
        str,
        typer.Argument(
            metavar="CYCLE",
            help="'wltc3b', 'urban', or a CSV file (time_s, speed_kmh|speed_mps[, grade_pct]).",
        ),
    ],
    mode: Annotated[str, typer.Option(help="hybrid or conventional (motor off).")] = "hybrid",
    strategy: Annotated[
        str, typer.Option(help="a-ecms (adaptive) or ecms (constant equivalence factor).")
    ] = "a-ecms",
    soc_neutral: Annotated[
        bool,
        typer.Option(
            "--soc-neutral", help="Shooting method: final SOC = initial SOC within ±0.05 pp."
        ),
    ] = False,
    vehicle: Annotated[
        str | None, typer.Option(help="Vehicle TOML file (default: the shipped vehicle).")
    ] = None,
    clutch_health: Annotated[
        float | None,
        typer.Option(help="Clutch health state E/E_life for the CoF (default: fresh-clutch map)."),
    ] = None,
    dt_coarse: Annotated[
        float, typer.Option(help="Step of the locked phases [s] (0.01..1).")
    ] = 0.5,
    dt_fine: Annotated[
        float, typer.Option(help="Step while a clutch slips [s] (0.0001..0.01).")
    ] = 1e-3,
    compare: Annotated[
        bool,
        typer.Option(
            "--compare/--no-compare",
            help="Also run the other mode and strategy for Figs. 4.22 and 4.24.",
        ),
    ] = True,
    start_stop: Annotated[
        bool,
        typer.Option(
            "--start-stop",
            help="Engine off while the car stands with the cycle, restarted before it moves "
            "(every run, comparisons included).",
        ),
    ] = False,
    electric_launch: Annotated[
        bool,
        typer.Option(
            "--electric-launch",
            help="With --start-stop in hybrid mode: the engine stays off into a drive-off while "
            "the EM alone drives it and restarts when the engine is needed.",
        ),
    ] = False,
    overrun_charging: Annotated[
        bool,
        typer.Option(
            "--overrun-charging",
            help="Hybrid: let the EMS run the engine above zero torque to charge the battery "
            "in overrun, i.e. with a negative wheel request (coasting or braking; default: the "
            "engine is fuel-cut or only lessens its drag, the motor alone recuperates).",
        ),
    ] = False,
    lambda0: Annotated[
        float | None,
        typer.Option(
            "--lambda0",
            help="Base equivalence factor of the EMS (0.2..12; the plain ECMS's constant one; "
            "default 2.2).",
        ),
    ] = None,
    recuperation_cap: Annotated[
        float | None,
        typer.Option(
            "--recuperation-cap",
            help="A-ECMS: cap of the SOC-reference offset for the recuperation expected at the "
            "next stop [percentage points] (0..50; default 10.2, calibrated on WLTC 3b).",
        ),
    ] = None,
    anticipation: Annotated[
        float | None,
        typer.Option(
            "--anticipation",
            help="A-ECMS: weight of that offset (0..2; 0 = the plain Eq. 4.45; default 0.92).",
        ),
    ] = None,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/cycle",
) -> None:
    """Drive a cycle with the hybrid forward/backward approach: OUT/summary.json, OUT/trace.csv,
    OUT/shifts.csv, OUT/driveoffs.csv, the figures of Figs. 4.20-4.24 and the page OUT/index.html."""
    import math
    from dataclasses import replace
    from pathlib import Path

    from driveoff_sim import cycle_sim
    from driveoff_sim.cycle_report import build_cycle_page, charge_offset, soc_off
    from driveoff_sim.cycles import get_cycle
    from driveoff_sim.fuel import soc_energy_J
    from driveoff_sim.fuel import soc_neutral as shoot
    from psychodrive._io import atomic_write_csv, atomic_write_json, atomic_write_text

    out_dir = Path(out)
    _check_out_dir(
        out_dir,
        CYCLE_OUTPUTS,
        inputs=(cycle, vehicle),
        command="driveoff-sim cycle",
        sure=CYCLE_ALWAYS,
    )
    cyc = get_cycle(cycle)
    veh = _cycle_vehicle(vehicle)
    opt = cycle_sim.CycleOptions(
        mode=mode,
        strategy=strategy,
        dt_coarse_s=dt_coarse,
        dt_fine_s=dt_fine,
        clutch_health=clutch_health,
        start_stop=start_stop,
        electric_launch=electric_launch,
        overrun_charging=overrun_charging,
        **{
            k: v
            for k, v in (
                ("lambda0", lambda0),
                ("recuperation_cap_pct", recuperation_cap),
                ("recuperation_anticipation", anticipation),
            )
            if v is not None
        },
    )
    opt.validate(
        names={
            "lambda0": "--lambda0",
            "recuperation_cap_pct": "--recuperation-cap",
            "recuperation_anticipation": "--anticipation",
            "dt_coarse_s": "--dt-coarse",
            "dt_fine_s": "--dt-fine",
            "clutch_health": "--clutch-health",
            "electric_launch": "--electric-launch",
            "start_stop": "--start-stop",
        }
    )
    if overrun_charging and mode == "conventional":
        raise PsychodriveError(
            "--overrun-charging: needs --mode hybrid (a conventional car has no motor to "
            "charge through)"
        )
    if electric_launch and mode == "conventional":
        raise PsychodriveError(
            "--electric-launch: needs --mode hybrid (a conventional car has no motor to launch on)"
        )

    def run(o):
        return shoot(cyc, veh, o) if soc_neutral else cycle_sim.simulate(cyc, veh, o)

    # a --strategy given, not its default (named below when no hybrid run uses it)
    strategy_given = getattr(ctx.get_parameter_source("strategy"), "name", "") == "COMMANDLINE"

    notes: list[str] = []

    def run_comparison(label: str, o):
        # a comparison the user did not ask for must not sink the requested run: if its
        # shooting fails, the plain run is shown and the summary says so
        try:
            return run(o)
        except PsychodriveError as exc:
            if not soc_neutral:
                raise
            plain = cycle_sim.simulate(cyc, veh, o)
            ps = plain.summary
            notes.append(
                f"comparison '{label}' is not SOC-neutral: {exc}; shown instead is its plain run "
                f"(λ0 = {ps['lambda0']:g}, SOC {ps['soc_start_pct']:.2f} → {ps['soc_end_pct']:.2f} %)"
            )
            return plain

    with console.status(f"simulating {cyc.name} ({mode}, {strategy})"):
        main_res = run(opt)
        runs = {mode: main_res, strategy: main_res} if mode == "hybrid" else {mode: main_res}
        if compare:
            other_mode = "conventional" if mode == "hybrid" else "hybrid"
            runs[other_mode] = run_comparison(other_mode, replace(opt, mode=other_mode))
            if mode == "hybrid":
                other = "ecms" if strategy == "a-ecms" else "a-ecms"
                runs[other] = run_comparison(other, replace(opt, strategy=other))
    # an EMS option that no run of this command uses is said (it was ignored silently)
    aecms_runs = [r for r in runs.values() if r.summary.get("recuperation_cap_pct") is not None]
    hybrid_runs = [r for r in runs.values() if r.summary.get("mode") == "hybrid"]
    for given, opt_name, used in (
        (recuperation_cap, "--recuperation-cap", aecms_runs),
        (anticipation, "--anticipation", aecms_runs),
        (lambda0, "--lambda0", hybrid_runs),
    ):
        if given is not None and not used:
            what = "A-ECMS" if opt_name != "--lambda0" else "hybrid"
            notes.append(f"{opt_name} {given:g}: no {what} run in this command uses it")
    if strategy_given and not hybrid_runs:
        notes.append(f"--strategy {strategy}: no hybrid run in this command uses it")
    if soc_neutral and not hybrid_runs:
        notes.append(
            "--soc-neutral: no hybrid run in this command uses it (the conventional car does "
            "not use its battery: its SOC stays at the start value)"
        )
    summary = dict(main_res.summary)
    summary["energy"] = main_res.energy
    if compare:
        # every number the page shows of a comparison run is in the summary too
        keys = (
            cycle_sim.SUMMARY_KEYS
            + cycle_sim.COMPARISON_EXTRA_KEYS
            + (("engine_restarts", "engine_off_s", "restart_fuel_g") if start_stop else ())
        )
        summary["comparison"] = {
            k: {kk: r.summary[kk] for kk in keys} for k, r in runs.items() if r is not main_res
        }
    if notes:
        summary["comparison_notes"] = notes
    staged = _staged(out_dir, CYCLE_OUTPUTS)
    with staged as stage:
        atomic_write_csv(stage / "trace.csv", main_res.trace)
        atomic_write_csv(stage / "shifts.csv", main_res.shifts)
        atomic_write_csv(stage / "driveoffs.csv", main_res.driveoffs)
        figs = cycle_sim.plot_cycle_figures(runs, stage, veh)
        comparisons = list({id(r): r for r in runs.values() if r is not main_res}.values())
        page = build_cycle_page(
            main_res,
            comparisons,
            [(f.name, f.read_bytes()) for f in figs],
            vehicle_label=_vehicle_label(vehicle),
            notes=notes,
            soc_neutral=soc_neutral,
        )
        atomic_write_text(stage / "index.html", page)
        atomic_write_json(stage / "summary.json", {**summary, "maps": MAPS_LABEL})
    for n in notes:
        err_console.print(f"warning: {n}", highlight=False, soft_wrap=True)
    s = main_res.summary
    if s["dv_aca_mps"] > 0.5 or s["time_outside_2kmh_s"] > 1.0:
        # the average alone missed a 12.7 m/s lag of 18 s in a long cruise (UX audit)
        err_console.print(
            f"warning: the car could not follow the cycle (Δv_ACA {s['dv_aca_mps']:.2f} m/s, up "
            f"to {s['max_speed_error_mps']:.1f} m/s off, {s['time_outside_2kmh_s']:.1f} s outside "
            "±2 km/h; see trace.csv v_des_mps vs v_mps)",
            highlight=False,
            soft_wrap=True,
        )
    if s["soc_outside_window_s"] > 0.0:
        # the EMS keeps the window over each step, the idle motor generates its own loss at
        # the minimum; a very small battery still crosses an edge within one step (10 Wh:
        # 14.6-83.1 % before the step-ahead check, 27.1-70.2 % with it, 29.5-70.2 % with
        # the loss covered; review)
        err_console.print(
            f"warning: the SOC left its window {veh.battery.min_soc_pct:g}–"
            f"{veh.battery.max_soc_pct:g} % for {s['soc_outside_window_s']:.1f} s (range "
            f"{s['soc_min_pct']:.2f}–{s['soc_max_pct']:.2f} %): the EMS keeps the motor "
            "within the window over each coarse step and 10 ms upshift block, but a small "
            "\\[battery] capacity_kWh or a narrow window moves across an edge within one",
            highlight=False,
            soft_wrap=True,
        )
    if soc_off(s):
        # the page marks such a run; a 200 kWh battery ended urban 0.009 pp high with
        # 66 kJ, 2.1 % of the fuel's energy, and nothing said so (review)
        d_pp, share = charge_offset(s)
        err_console.print(
            f"warning: fuel_g is not at equal charge: the SOC ended {d_pp:+.3f} pp off its "
            f"start, {soc_energy_J(d_pp, veh.battery.capacity_kWh) / 1e3:+.1f} kJ in the "
            f"{veh.battery.capacity_kWh:g} kWh battery"
            + (
                f" ({-share:+.2f} % of the fuel's energy)"
                if math.isfinite(share)
                else " (no fuel burnt)"
            )
            + "; --soc-neutral runs the shooting method",
            highlight=False,
            soft_wrap=True,
        )
    t_clutch = max(s["clutch1_max_temperature_C"], s["clutch2_max_temperature_C"])
    if t_clutch > CLUTCH_TEMPERATURE_WARN_C:
        # a 100 t car reached 3391 degC without a word (review); the lumped model has no
        # material limit, the friction lining of a wet clutch stands roughly 300-350 degC
        err_console.print(
            f"warning: a clutch plate reached {t_clutch:.0f} °C, beyond the "
            f"{CLUTCH_TEMPERATURE_WARN_C:.0f} °C a wet clutch's friction lining stands (the "
            "model has no material limit; see clutch_temperature.png and the vehicle file)",
            highlight=False,
            soft_wrap=True,
        )
    if s["engine_overspeed_s"] > 0.0:
        err_console.print(
            f"warning: the engine ran above its {s['engine_max_speed_rpm']:.0f} rpm limit for "
            f"{s['engine_overspeed_s']:.1f} s (up to {s['max_engine_speed_rpm']:.0f} rpm)",
            highlight=False,
            soft_wrap=True,
        )
    if s["em_overspeed_s"] > 0.0:
        err_console.print(
            f"warning: the motor ran above its {s['em_max_speed_rpm']:.0f} rpm limit for "
            f"{s['em_overspeed_s']:.1f} s (up to {s['max_em_speed_rpm']:.0f} rpm), turning with "
            "an even gear, unable to give torque there",
            highlight=False,
            soft_wrap=True,
        )

    def finite(x) -> bool:
        return x is not None and math.isfinite(x)

    if finite(s["fuel_l_per_100km"]) and finite(s["co2_g_per_km"]) and s["distance_m"] >= 1.0:
        per_km = f"{s['fuel_l_per_100km']:.2f} l/100 km ({s['co2_g_per_km']:.0f} g CO₂/km)"
    elif s["distance_m"] <= 0.0:
        per_km = "n/a per km (the car did not move)"
    else:
        # 1.4 mm driven printed 43703.75 l/100 km (review); summary.json keeps the numbers
        per_km = f"n/a per km (the car moved {s['distance_m']:.3g} m)"
    console.print(
        f"{cyc.name}: {s['distance_m'] / 1e3:.3f} km, Δv_ACA {s['dv_aca_mps']:.3f} m/s, "
        f"fuel {s['fuel_g']:.1f} g = {per_km}, SOC {s['soc_start_pct']:.2f} → "
        f"{s['soc_end_pct']:.2f} % (max dev. {s['soc_max_deviation_pct']:.2f} pp), "
        f"{s['shifts']} shifts, clutch heat {s['clutch_heat_J'] / 1e3:.1f} kJ, "
        + (
            f"{s['shooting_iterations']} shooting runs, "
            if soc_neutral and mode == "hybrid"
            else ""
        )
        + f"{s['compute_time_s'] * 1e3:.0f} ms",
        highlight=False,
        soft_wrap=True,
    )
    if start_stop:
        n = s["engine_restarts"]
        console.print(
            f"start-stop: engine off {s['engine_off_s']:.1f} s, {n} restart{'' if n == 1 else 's'} "
            f"({s['restart_fuel_g']:.2f} g)",
            highlight=False,
        )
    console.print(written_summary(out_dir, staged.written), highlight=False)


COMPARE_OUTPUTS = (
    "comparison.csv",
    "comparison_runs.csv",
    "comparison_pairs.csv",
    "comparison.json",
    "comparison.png",
)


@app.command(
    "compare",
    context_settings={"allow_extra_args": True, "ignore_unknown_options": False},
    short_help="Compare cycle variants at equal charge over a calibration neighbourhood.",
)
def compare_cmd(
    ctx: typer.Context,
    cycle: Annotated[
        str,
        typer.Argument(metavar="CYCLE", help="wltc3b, urban or the path of a cycle CSV."),
    ],
    variant: Annotated[
        list[str],
        typer.Option(
            "--variant",
            help="NAME:key=value,... (twice or more; the first is the reference). Keys: "
            "vehicle (a TOML file), mode, strategy, start_stop, electric_launch, "
            "overrun_charging, driveoff_em, em_drive (yes/no), clutch_health, lambda0, "
            "recuperation_cap_pct.",
        ),
    ],
    weights: Annotated[
        list[str] | None,
        typer.Option(
            "--weights",
            help="A-ECMS anticipation weights of the neighbourhood, e.g. --weights 0.9 0.92 "
            "0.94 (default 0.90 0.91 0.92 0.93 0.94).",
        ),
    ] = None,
    vehicle: Annotated[
        str | None,
        typer.Option(help="Vehicle TOML file of every variant that sets no vehicle= of its own."),
    ] = None,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/compare",
) -> None:
    """Run each variant SOC-neutral at each weight and pair the runs of equal weight:
    OUT/comparison.csv (savings against the first variant: mean, SD, range, verdict),
    OUT/comparison_runs.csv, OUT/comparison_pairs.csv, OUT/comparison.json and
    OUT/comparison.png."""
    import math
    import time
    from pathlib import Path

    import pandas as pd
    from rich.progress import Progress

    from driveoff_sim import compare
    from driveoff_sim.cycle_sim import CycleOptions
    from driveoff_sim.cycles import get_cycle
    from psychodrive._io import atomic_write_csv, atomic_write_json

    _cycle_first(cycle, list(ctx.args))
    ws = _numbers(weights, list(ctx.args), "--weights", compare.DEFAULT_WEIGHTS)
    variants = [
        compare.parse_variant(v, f"--variant {k + 1}", vehicle) for k, v in enumerate(variant)
    ]
    for k, v in enumerate(variants):
        if v.ignored:
            err_console.print(
                f"warning: --variant {k + 1} {v.name}: {', '.join(v.ignored)} has no effect "
                "with its other settings",
                highlight=False,
                soft_wrap=True,
            )
    cyc = get_cycle(cycle)
    vehicles = compare.load_vehicles(variants)
    out_dir = Path(out)
    _check_out_dir(
        out_dir,
        COMPARE_OUTPUTS,
        inputs=(cycle, *(v.vehicle for v in variants)),
        command="driveoff-sim compare",
        sure=COMPARE_OUTPUTS,
    )
    n_runs = sum(len(compare.run_weights(v, ws)) for v in variants)
    t0 = time.perf_counter()
    with Progress(console=console, transient=True) as prog:
        task = prog.add_task("SOC-neutral runs", total=n_runs)
        res = compare.compare_variants(
            cyc, variants, ws, vehicles, progress=lambda _m: prog.advance(task)
        )
    staged = _staged(out_dir, COMPARE_OUTPUTS)
    with staged as stage:
        atomic_write_csv(stage / "comparison.csv", res.table)
        atomic_write_csv(stage / "comparison_runs.csv", res.runs)
        atomic_write_csv(stage / "comparison_pairs.csv", res.pairs)
        compare.plot_comparison(res, stage)
        atomic_write_json(
            stage / "comparison.json",
            {
                "cycle": cyc.name,
                "reference": variants[0].name,
                "weights": list(res.weights),
                "calibrated_weight": CycleOptions().recuperation_anticipation,
                "variants": res.table.to_dict(orient="records"),
                "notes": res.runs[res.runs.note != ""][["variant", "anticipation", "note"]].to_dict(
                    orient="records"
                ),
                "compute_time_s": time.perf_counter() - t0,
                "maps": MAPS_LABEL,
            },
        )
    from rich.markup import escape

    from driveoff_sim._terminal import number_cell, terminal_table

    def _signed(v: float) -> str:
        return f"{v:+z.2f}" if math.isfinite(v) else "–"

    t = res.table
    dash = ["—"]
    shown = pd.DataFrame(
        {
            "variant": t.variant,
            "pairs": ["—"] + [str(v) for v in t.pairs[1:]],
            "fuel": [number_cell(v, 2) for v in t.fuel_mean_g],
            "saving": dash + [_signed(v) for v in t.saving_mean_g[1:]],
            "saving_sd": dash + [number_cell(v, 2) for v in t.saving_sd_g[1:]],
            "lo": dash + [_signed(v) for v in t.saving_min_g[1:]],
            "hi": dash + [_signed(v) for v in t.saving_max_g[1:]],
            "verdict": t.verdict,
        }
    )
    console.print(
        terminal_table(
            shown,
            [
                ("variant", "variant"),
                ("pairs", "pairs"),
                ("fuel", "fuel\n[g]"),
                ("saving", "saving\n[g]"),
                ("saving_sd", "SD\n[g]"),
                ("lo", "min\n[g]"),
                ("hi", "max\n[g]"),
                ("verdict", "verdict"),
            ],
            f"{cyc.name} at equal charge, w = {' '.join(f'{w:g}' for w in res.weights)}; "
            f"saving against {variants[0].name}",
            lambda _c, v: escape(str(v)),
            left=("variant", "verdict"),
        )
    )
    if (res.table.runs.iloc[1:] != res.table.pairs.iloc[1:]).any():
        # 69.07 - 68.42 g of the fuel column is not the +0.49 g saving of 4 pairs (review)
        console.print(
            "(fuel: the mean of each variant's own SOC-neutral runs; saving: the mean of its "
            "paired differences, which leave out the runs without a partner)",
            highlight=False,
            soft_wrap=True,
        )
    console.print(f"({MAPS_LABEL})", highlight=False)
    for r in res.runs[res.runs.note != ""].itertuples():
        at = "" if math.isnan(r.anticipation) else f" at w = {r.anticipation:g}"
        err_console.print(
            f"warning: {r.variant}{at} left out of the pairing: {r.note}",
            highlight=False,
            soft_wrap=True,
        )
    for r in res.table[res.table.verdict == "no pair"].itertuples():
        err_console.print(
            f"warning: {r.variant}: no weight at which it and {variants[0].name} both ran "
            "SOC-neutral (statistics empty)",
            highlight=False,
            soft_wrap=True,
        )
    console.print(written_summary(out_dir, staged.written), highlight=False)


@app.command(
    "fuel-improvement",
    context_settings={"allow_extra_args": True, "ignore_unknown_options": False},
    short_help="Fuel benefit of EM drive-offs at equal SOC (Table 5.4).",
)
def fuel_improvement_cmd(
    ctx: typer.Context,
    app_pct: Annotated[
        list[str] | None,
        typer.Option("--app", help="Pedal positions in %, e.g. --app 10 20 30 40 50 (default)."),
    ] = None,
    start_stop: Annotated[
        bool,
        typer.Option(
            "--start-stop", help="Credit an engine that is off during electric drive-offs."
        ),
    ] = False,
    vehicle: Annotated[str | None, typer.Option(help="Vehicle TOML file.")] = None,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/fuel-improvement",
) -> None:
    """Fuel benefit of electric drive-off support at equal battery charge (Table 5.4):
    OUT/fuel_improvement.csv, OUT/fuel_improvement.json and the figures of Figs. 5.7-5.8."""
    import time
    from pathlib import Path

    from rich.progress import Progress

    from driveoff_sim import fuel
    from psychodrive._io import atomic_write_csv, atomic_write_json

    apps = _score_apps(app_pct, list(ctx.args))
    for a in apps:
        if not (1.0 <= a <= 100.0):
            raise PsychodriveError(
                f"--app {number_text(a)}: expected a pedal position in [1, 100] %"
            )
    out_dir = Path(out)
    _check_out_dir(out_dir, sure=FUEL_OUTPUTS)
    veh = _cycle_vehicle(vehicle)
    t0 = time.perf_counter()
    with Progress(console=console, transient=True) as prog:
        task = prog.add_task("fuel improvement", total=len(apps))
        res = fuel.fuel_improvement(
            tuple(apps), veh, start_stop=start_stop, progress=lambda _m: prog.advance(task)
        )
    table = res.table
    # with --start-stop the credited figures join the columns (and the printout)
    ss_cols = ["start_stop_credit_g", "effective_fuel_saving_start_stop_g"] if start_stop else []
    staged = _staged(out_dir, FUEL_OUTPUTS)
    with staged as stage:
        atomic_write_csv(stage / "fuel_improvement.csv", table[[*fuel.FUEL_COLUMNS, *ss_cols]])
        atomic_write_csv(stage / "fuel_improvement_details.csv", table)
        fuel.plot_fuel_improvement(table, res.details, stage)
        atomic_write_json(
            stage / "fuel_improvement.json",
            {"compute_time_s": time.perf_counter() - t0, **res.details, "maps": MAPS_LABEL},
        )
    for _, r in table.iterrows():
        line = (
            f"APP {r.app_pct:4g} %: drive-off saving {r.driveoff_fuel_saving_g:6.2f} g, electric "
            f"{r.electric_energy_J / 1e3:6.2f} kJ, recharge {r.recharge_fuel_g:6.2f} g → effective "
            f"{r.effective_fuel_saving_g:+z6.2f} g ({r.conversion_g_per_kJ:.3f} g/kJ)"
        )
        if start_stop:
            line += f"; with start-stop {r.effective_fuel_saving_start_stop_g:+z6.2f} g"
        console.print(line, highlight=False)
    console.print(written_summary(out_dir, staged.written), highlight=False)


#: EM torque held into a shift below which the EM charges (load-point upshifting) [N m].
_EM_CHARGING_NM = -1.0


@app.command("upshift", short_help="Clutch heat of upshifts with and without EM (Table 5.6).")
def upshift_cmd(
    acc: Annotated[float, typer.Option(help="Constant acceleration of the run [m/s^2].")] = 0.4,
    soc_start: Annotated[
        float | None,
        typer.Option(
            help="Start SOC of the EM run [%] (above the target: the EM drives; default 10 pp "
            "above the vehicle's target SOC, within its window: 60 % for the shipped one)."
        ),
    ] = None,
    lpu_acc: Annotated[
        float, typer.Option(help="Acceleration of the load-point-upshifting case [m/s^2].")
    ] = 0.7,
    lpu_soc_start: Annotated[
        float | None,
        typer.Option(
            help="Start SOC of the load-point-upshifting case [%] (below target: charging; "
            "default 5 pp below the vehicle's target SOC, within its window: 45 %)."
        ),
    ] = None,
    vehicle: Annotated[str | None, typer.Option(help="Vehicle TOML file.")] = None,
    out: Annotated[str, typer.Option(help="Output folder.")] = "reports/upshift",
) -> None:
    """Clutch heat of sequential upshifts with and without EM (Table 5.6) and the
    load-point-upshifting case: OUT/upshifts.csv, OUT/load_point_upshift.csv."""
    import math
    from pathlib import Path

    from driveoff_sim.shifting import upshift_study
    from psychodrive._io import atomic_write_csv

    out_dir = Path(out)
    _check_out_dir(out_dir, sure=UPSHIFT_OUTPUTS)
    from driveoff_sim.cycles import check_acceleration

    for opt_name, val in (("--acc", acc), ("--lpu-acc", lpu_acc)):
        check_acceleration(val, opt_name)
    veh = _cycle_vehicle(vehicle)
    # the SOC window of the vehicle (it was a fixed 30..70 %, whatever the vehicle file said)
    s_lo, s_hi = veh.battery.min_soc_pct, veh.battery.max_soc_pct
    target = veh.controller.target_soc_pct
    # defaults relative to the vehicle's target (fixed 60 / 45 % refused a 45..55 % window
    # the user never asked about; code review)
    if soc_start is None:
        soc_start = min(target + 10.0, s_hi)
    if lpu_soc_start is None:
        lpu_soc_start = max(target - 5.0, s_lo)
    for opt_name, val in (("--soc-start", soc_start), ("--lpu-soc-start", lpu_soc_start)):
        if not (math.isfinite(val) and s_lo <= val <= s_hi):
            raise PsychodriveError(
                f"{opt_name}: expected a SOC in the vehicle's window {s_lo:g}..{s_hi:g} % "
                f"([battery] min_soc_pct..max_soc_pct), got {number_text(val)}"
            )
    with console.status("simulating upshift runs"):
        tab, res = upshift_study(acc, vehicle=veh, soc_start_pct=soc_start)
        lpu, lpu_res = upshift_study(lpu_acc, vehicle=veh, soc_start_pct=lpu_soc_start)
    staged = _staged(out_dir, UPSHIFT_OUTPUTS)
    with staged as stage:
        atomic_write_csv(stage / "upshifts.csv", tab)
        atomic_write_csv(stage / "load_point_upshift.csv", lpu)

    def missing_line(r, runs_of, prefix=""):
        missing = [
            (em, label)
            for em, label, heat in (
                (False, "without EM", r.heat_without_em_J),
                (True, "with EM", r.heat_with_em_J),
            )
            if math.isnan(heat)
        ]
        if not missing:
            return None
        why = "; ".join(
            f"{label}: highest gear reached {int(runs_of[em].trace.gear.max())}, "
            f"Δv_ACA {runs_of[em].summary['dv_aca_mps']:.2f} m/s"
            for em, label in missing
        )
        runs = " and ".join(label for _, label in missing)
        return (
            f"{prefix}into gear {int(r.gear)} ({r.clutch}): no power-on upshift from gear "
            f"{int(r.gear) - 1} into this gear in the run {runs} ({why}) -- NaN in the table"
        )

    for _, r in tab.iterrows():
        line = missing_line(r, res)
        if line is None:
            line = (
                f"into gear {int(r.gear)} ({r.clutch}): {r.heat_without_em_J:7.1f} J without EM, "
                f"{r.heat_with_em_J:7.1f} J with EM"
            )
        console.print(line, highlight=False)
    # the settings used (the SOC defaults follow the vehicle's target) and the
    # load-point-upshifting case, which was only in its CSV (walkthrough review)
    console.print(
        f"settings: {acc:g} m/s², EM run from {soc_start:g} % SOC (target {target:g} %); "
        f"load-point upshifting {lpu_acc:g} m/s² from {lpu_soc_start:g} % SOC",
        highlight=False,
        soft_wrap=True,
    )
    # the with-EM column is load-point downshifting only where the EM drives into the
    # shift; a start SOC at or below the target let it charge (9461 J vs 2667 J into 3rd
    # at --soc-start 30, unnamed; review)
    charging = [int(r.gear) for _, r in tab.iterrows() if r.em_torque_with_em_Nm < _EM_CHARGING_NM]
    if charging:
        err_console.print(
            f"warning: --soc-start {soc_start:g} %: the EM charges into the shifts into gear(s) "
            f"{', '.join(map(str, charging))} (load-point upshifting, not the EM driving): "
            f"start above the target SOC {target:g} % for load-point downshifting",
            highlight=False,
            soft_wrap=True,
        )
    shown = 0
    for _, r in lpu.iterrows():
        line = missing_line(r, lpu_res, prefix="load-point upshifting run: ")
        if line is not None:  # gears 5-7 were NaN without a word at --lpu-acc 4 (review)
            console.print(line, highlight=False)
            continue
        if not r.em_torque_with_em_Nm < _EM_CHARGING_NM or not r.heat_without_em_J > 0.0:
            continue  # only the shifts with the EM charging are load-point upshifting
        shown += 1
        console.print(
            f"load-point upshifting into gear {int(r.gear)} ({r.clutch}): "
            f"{r.heat_without_em_J:.0f} → {r.heat_with_em_J:.0f} J "
            f"(×{r.heat_with_em_J / r.heat_without_em_J:.1f}, EM {r.em_torque_with_em_Nm:.1f} N·m)",
            highlight=False,
        )
    if not shown:
        err_console.print(
            f"warning: load-point upshifting run ({lpu_acc:g} m/s² from {lpu_soc_start:g} % "
            "SOC): the EM charges into no upshift, so the run shows no load-point upshifting; "
            f"start below the target SOC {target:g} % (--lpu-soc-start)",
            highlight=False,
            soft_wrap=True,
        )
    console.print(written_summary(out_dir, staged.written), highlight=False)


# === score (subjective + ecological scoring) ===


def _score_apps(option: list[str] | None, extra: list[str]) -> list[float]:
    """APPs of ``--app 10 20 30`` / ``--app 10 --app 20`` / ``--app 10,20`` (parsed by
    :func:`_numbers`); a stray value without ``--app`` is an error (default APP 10-50 %)."""
    if extra and not option:
        raise PsychodriveError(f"unexpected argument(s) {extra}; pedal positions go after --app")
    return _numbers(option, extra, "--app", (10.0, 20.0, 30.0, 40.0, 50.0))


@app.command(
    "score",
    context_settings={"allow_extra_args": True, "ignore_unknown_options": False},
    short_help="Simulate drive-offs and score them subjectively and ecologically.",
)
def score_cmd(
    ctx: typer.Context,
    model: Annotated[
        str,
        typer.Option(
            help="Objectivation model: 'published' (built in) or a psychodrive fit model file."
        ),
    ] = "published",
    app_pct: Annotated[
        list[str] | None,
        typer.Option(
            "--app", help="Pedal positions in %, e.g. --app 10 20 30 40 50 (the default)."
        ),
    ] = None,
    em: Annotated[str, typer.Option(help="Electric support: on, off or both.")] = "both",
    vehicle: Annotated[
        str | None, typer.Option(help="Vehicle TOML file (default: the shipped vehicle).")
    ] = None,
    with_fuel: Annotated[
        bool,
        typer.Option(
            "--with-fuel", help="Add the SOC-neutral effective fuel saving of the EM (Table 5.4)."
        ),
    ] = False,
    out: Annotated[
        str | None,
        typer.Option(
            help="Output folder for scores.csv and index.html (default: reports/driveoff-score/"
            "MODEL-NAME; the pipeline's own scoring is in reports/scoring/)."
        ),
    ] = None,
    dt: Annotated[float, typer.Option(help="Simulation step in s (1e-5 <= dt <= 0.002).")] = 1e-3,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar and no table.")] = False,
) -> None:
    """Simulate drive-offs and score them subjectively (objectivation model) and
    ecologically (heat, clutch temperature, fuel, electric energy, efficiency): OUT/scores.csv,
    OUT/index.html (thesis 5.1.2, Table 5.5)."""
    from pathlib import Path

    from driveoff_sim.experiments import check_run_options
    from driveoff_sim.score import rich_scores_tables, score_driveoffs
    from psychodrive.models import load_model

    apps = _score_apps(app_pct, list(ctx.args))
    check_run_options(apps, dt, names=_RUN_OPTION_NAMES)
    m = load_model(model)
    for w in m.unestimated_warnings():
        err_console.print(f"warning: {w}", markup=False, highlight=False, soft_wrap=True)
    # not reports/scoring/: that is the pipeline's, whose index links it (a standalone run
    # there replaced the pipeline's page with one for other APPs or another vehicle)
    out_dir = Path(out) if out is not None else Path("reports") / "driveoff-score" / m.name
    from driveoff_sim.score import SCORE_OUTPUTS

    _check_out_dir(
        out_dir,
        # its figures too (a vehicle file saved as figures/driveoffs_on_regions.png was
        # replaced, then re-read: exit 2 after writing; options review)
        SCORE_OUTPUTS,
        inputs=(vehicle, model if Path(model).is_file() else None),
        command="driveoff-sim score",
        sure=("scores.csv", "index.html"),
    )  # before the simulations
    scores = score_driveoffs(
        m,
        out_dir,
        apps=apps,
        em=em,
        vehicle=vehicle,
        with_fuel=with_fuel,
        dt=dt,
        progress=not quiet,
    )
    if not quiet:
        for table in rich_scores_tables(scores, f"Scored drive-offs ({m.name} model)"):
            console.print(table)
    from driveoff_sim.score import simulate_driveoffs

    # the drive-offs just scored (cached: no second simulation)
    sim = simulate_driveoffs(apps, em, vehicle, dt=dt)
    if "duration_s" in sim.columns:
        # a drive-off that never locked up (a hill the pedal's torque does not climb) was
        # scored 99.9 % comfortable without comment
        for _, row in sim[sim.duration_s.isna()].iterrows():
            err_console.print(
                f"warning: APP {row.app_pct:g} % {str(row.em).replace('_em', ' EM')}: no lock-up "
                "within the simulated time; its metrics and scores cover the whole run, not a "
                "drive-off (see driveoff-sim driveoff for its trace)",
                highlight=False,
                soft_wrap=True,
            )
        if "velocity_after_mps" in sim.columns:
            standing = sim[sim.duration_s.notna() & (sim.velocity_after_mps < _STANDING_MPS)]
            for _, row in standing.iterrows():
                err_console.print(
                    f"warning: APP {row.app_pct:g} % {str(row.em).replace('_em', ' EM')}: the "
                    f"clutch locked up with the car at {row.velocity_after_mps:.3f} m/s: it did "
                    "not drive off, its scores rate no drive-off (see driveoff-sim driveoff)",
                    highlight=False,
                    soft_wrap=True,
                )
    console.print(
        f"wrote {out_dir / 'scores.csv'}, {out_dir / 'index.html'} and its figures/",
        highlight=False,
    )


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the app, turning user errors into exit status 2."""
    run_app(app, argv)
