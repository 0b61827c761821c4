"""Compare cycle variants at equal charge over a calibration neighbourhood.

A single SOC-neutral cycle run carries the scatter of the EMS's discrete decisions (gear,
mode, a motor switched on one step earlier): on WLTC 3b the start-stop run of one
calibration ends between 1023 and 1026 g when the A-ECMS anticipation weight ``w`` moves
by ±0.02, and the electric launch's saving over it between 5.7 and 8.1 g. A difference of
two variants is therefore only read against that scatter. :func:`compare_variants` runs
every variant SOC-neutral (:func:`driveoff_sim.fuel.soc_neutral`) at each weight of a
neighbourhood of the calibrated ``w`` and pairs the runs of equal ``w``: the saving of a
variant is ``fuel(reference, w) - fuel(variant, w)`` per weight, summarised by its mean,
standard deviation and range. A variant without the A-ECMS (``mode = conventional`` or
``strategy = ecms``) does not depend on ``w``; it runs once and pairs with every weight.

The variant specification of the command line is ``NAME:key=value,key=value`` with the keys
of :data:`VARIANT_KEYS` (e.g. ``el:start_stop=yes,electric_launch=yes``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from driveoff_sim.cycle_sim import CycleOptions
from driveoff_sim.cycles import Cycle
from psychodrive.errors import InputError, PsychodriveError, number_text

__all__ = [
    "COMPARISON_COLUMNS",
    "DEFAULT_WEIGHTS",
    "RUN_COLUMNS",
    "VARIANT_KEYS",
    "PAIR_COLUMNS",
    "Comparison",
    "Variant",
    "compare_variants",
    "load_vehicles",
    "parse_variant",
    "run_weights",
    "plot_comparison",
]

#: Anticipation weights of the default neighbourhood (the calibrated 0.92 ± 0.02).
DEFAULT_WEIGHTS = (0.90, 0.91, 0.92, 0.93, 0.94)

#: Keys of a variant: option of :class:`~driveoff_sim.cycle_sim.CycleOptions` (or
#: ``vehicle``, a vehicle TOML file) → its kind.
VARIANT_KEYS: dict[str, str] = {
    "vehicle": "path",
    "mode": "hybrid|conventional",
    "strategy": "a-ecms|ecms",
    "start_stop": "bool",
    "electric_launch": "bool",
    "overrun_charging": "bool",
    "driveoff_em": "bool",
    "em_drive": "bool",
    "clutch_health": "float",
    "lambda0": "float",
    "recuperation_cap_pct": "float",
}

#: Columns of ``comparison_runs.csv`` (one SOC-neutral run per variant and weight).
RUN_COLUMNS = (
    "variant",
    "anticipation",
    "fuel_g",
    "fuel_l_per_100km",
    "soc_start_pct",
    "soc_end_pct",
    "shooting_iterations",
    "shifts",
    "clutch_heat_J",
    "note",
)

#: Columns of ``comparison_pairs.csv`` (one row per paired saving of a variant).
PAIR_COLUMNS = (
    "variant",
    "anticipation",
    "reference_fuel_g",
    "fuel_g",
    "saving_g",
    "reference_soc_end_pct",
    "soc_end_pct",
    "soc_end_difference_pp",
)

#: Columns of ``comparison.csv`` (one row per variant; savings against the first variant).
COMPARISON_COLUMNS = (
    "variant",
    "spec",
    "runs",
    "pairs",
    "fuel_mean_g",
    "fuel_sd_g",
    "fuel_min_g",
    "fuel_max_g",
    "saving_mean_g",
    "saving_sd_g",
    "saving_min_g",
    "saving_max_g",
    "saving_mean_pct",
    "verdict",
)

#: the (mean, SD, min, max) columns of the fuel and of the saving in :data:`COMPARISON_COLUMNS`
_FUEL_STATS = COMPARISON_COLUMNS[4:8]
_SAVING_STATS = COMPARISON_COLUMNS[8:12]

_TRUE = ("yes", "true", "on", "1")
_FALSE = ("no", "false", "off", "0")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,39}")


@dataclass(frozen=True)
class Variant:
    """One variant: a name, its settings and where it was given.

    Attributes
    ----------
    name : str
        Label in the tables (unique within a comparison).
    settings : dict
        Key → value, keys of :data:`VARIANT_KEYS` (``vehicle`` a path string).
    spec : str
        The specification in canonical spelling (``NAME:key=value,...``).
    """

    name: str
    settings: dict = field(default_factory=dict)
    spec: str = ""

    def options(self, base: CycleOptions | None = None) -> CycleOptions:
        """The variant's cycle options on top of ``base`` (default :class:`CycleOptions`)."""
        kw = {k: v for k, v in self.settings.items() if k != "vehicle"}
        return replace(base or CycleOptions(), **kw)

    @property
    def vehicle(self) -> str | None:
        """The variant's vehicle TOML file, ``None`` for the shipped vehicle."""
        return self.settings.get("vehicle")

    @property
    def ignored(self) -> tuple[str, ...]:
        """Keys the variant sets that its other settings make ineffective (a conventional
        car has no EMS and no motor; the plain ECMS has no recuperation cap; the electric
        launch needs the drive-off EM)."""
        opt = self.options()
        if opt.mode == "conventional":
            dead = ("strategy", "lambda0", "recuperation_cap_pct", "em_drive", "driveoff_em")
        elif opt.strategy == "ecms":
            dead = ("recuperation_cap_pct",)
        else:
            dead = ()
        out = [k for k in dead if k in self.settings]
        if opt.mode == "hybrid" and opt.electric_launch and not opt.driveoff_em:
            out.append("electric_launch")
        return tuple(out)


def _value(key: str, raw: str, where: str):
    kind = VARIANT_KEYS[key]
    v = raw.strip()
    if kind == "bool":
        if v.lower() in _TRUE:
            return True
        if v.lower() in _FALSE:
            return False
        raise InputError(f"{where}: {key}={raw!r}: expected yes or no")
    if kind == "float":
        try:
            x = float(v)
        except ValueError:
            x = math.nan
        if not math.isfinite(x):
            raise InputError(f"{where}: {key}={raw!r}: expected a number")
        return x
    if kind == "path":
        if not v:
            raise InputError(f"{where}: vehicle=: expected the path of a vehicle TOML file")
        return v
    allowed = kind.split("|")
    if v.lower() not in allowed:
        raise InputError(f"{where}: {key}={raw!r}: expected one of {', '.join(allowed)}")
    return v.lower()


def _normalised(name: str, settings: dict) -> str:
    """The specification in canonical spelling (``NAME:key=value,...``)."""

    def text(v) -> str:
        if isinstance(v, bool):
            return "yes" if v else "no"
        return repr(v) if isinstance(v, float) else str(v)

    items = ",".join(f"{k}={text(v)}" for k, v in settings.items())
    return f"{name}:{items}" if items else name


def _items(rest: str) -> list[str]:
    """The ``key=value`` items of a specification, split at commas.

    A vehicle path may contain commas (``vehicle=runs/a,b.toml,mode=hybrid``): a piece
    without ``=`` after a ``vehicle=`` item belongs to the path (a piece with ``=`` is an
    item, so a misspelt key after the path is still named as one; an empty piece, or a
    known key without ``=value``, is an item too).
    """
    items: list[str] = []
    for piece in rest.split(","):
        if (
            items
            and items[-1].partition("=")[0].strip() == "vehicle"
            and piece.strip()
            and "=" not in piece
            and piece.strip() not in VARIANT_KEYS  # a key without its value is an item
        ):
            items[-1] += "," + piece
        else:
            items.append(piece)
    return items


def parse_variant(spec: str, where: str = "--variant", vehicle: str | None = None) -> Variant:
    """Parse ``NAME:key=value,key=value`` (or ``NAME`` alone: the default options).

    Parameters
    ----------
    spec : str
        The specification. Keys are those of :data:`VARIANT_KEYS`; booleans are yes/no
        (true/false, on/off, 1/0); a key may appear once.
    where : str
        How an error names the specification (e.g. ``"--variant 2"``).
    vehicle : str, optional
        Vehicle TOML file of a variant that names none (the command's ``--vehicle``);
        ``None``: the shipped vehicle.

    Returns
    -------
    Variant

    Raises
    ------
    InputError
        Naming the specification, the key and what was expected.
    """
    name, sep, rest = spec.partition(":")
    name = name.strip()
    if not _NAME.fullmatch(name):
        raise InputError(
            f"{where} {spec!r}: expected NAME:key=value,... with a NAME of letters, digits, "
            "'_', '.', '+' or '-' (at most 40 characters)"
        )
    where = f"{where} {name}"
    settings: dict = {}
    if sep and rest.strip():
        for item in _items(rest):
            key, eq, raw = item.partition("=")
            key = key.strip()
            if not item.strip():
                raise InputError(f"{where}: an empty item (a trailing or doubled comma?)")
            if not eq:
                raise InputError(f"{where}: {item.strip()!r}: expected key=value")
            if key not in VARIANT_KEYS:
                raise InputError(
                    f"{where}: unknown key {key!r}; expected one of {', '.join(VARIANT_KEYS)}"
                )
            if key in settings:
                raise InputError(f"{where}: {key} given twice")
            settings[key] = _value(key, raw, where)
    if vehicle is not None and "vehicle" not in settings:
        settings["vehicle"] = vehicle
    variant = Variant(name, settings, _normalised(name, settings))
    opt = variant.options()
    try:
        opt.validate(names={k: k for k in VARIANT_KEYS})
    except PsychodriveError as exc:
        raise InputError(f"{where}: {exc}") from None
    if opt.mode == "conventional":
        for key in ("electric_launch", "overrun_charging"):
            if settings.get(key):
                raise InputError(f"{where}: {key}=yes needs mode=hybrid")
    return variant


def load_vehicles(variants: Sequence[Variant], have: dict | None = None) -> dict:
    """Vehicle file → :class:`~driveoff_sim.params.Vehicle` for every variant (``None``:
    the shipped vehicle), each file loaded once.

    Raises
    ------
    PsychodriveError
        A file that cannot be read, naming the ``--variant`` (number and name) first.
    """
    from driveoff_sim.params import load_vehicle

    out = dict(have or {})
    for k, var in enumerate(variants):
        if var.vehicle in out:
            continue
        try:
            out[var.vehicle] = load_vehicle(var.vehicle)
        except PsychodriveError as exc:
            raise InputError(
                f"--variant {k + 1} {var.name}: vehicle={var.vehicle}: {exc}"
            ) from None
    return out


def run_weights(variant: Variant, weights: Sequence[float]) -> tuple[float, ...]:
    """The anticipation weights a variant runs at: all of ``weights`` under the A-ECMS, one
    run without a weight (NaN) otherwise (a conventional car or the plain ECMS does not
    depend on it)."""
    from driveoff_sim.cycle_sim import _aecms

    return tuple(float(w) for w in weights) if _aecms(variant.options()) else (math.nan,)


def _stats(x: np.ndarray) -> tuple[float, float, float, float]:
    """Mean, sample SD (0 for one value), minimum and maximum of ``x``; NaN when empty."""
    if not len(x):
        return (math.nan,) * 4
    sd = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    return float(x.mean()), sd, float(x.min()), float(x.max())


@dataclass
class Comparison:
    """Result of :func:`compare_variants`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per variant, :data:`COMPARISON_COLUMNS`.
    runs : pandas.DataFrame
        One row per run, :data:`RUN_COLUMNS` (a failed shooting: NaN figures and its
        reason in ``note``; a run that found no partner says so there too).
    pairs : pandas.DataFrame
        One row per paired saving of a variant, :data:`PAIR_COLUMNS`.
    weights : tuple of float
        The anticipation weights of the neighbourhood.
    cycle : str
        The cycle's name.
    """

    table: pd.DataFrame
    runs: pd.DataFrame
    pairs: pd.DataFrame
    weights: tuple[float, ...]
    cycle: str


def _verdict(s: np.ndarray) -> str:
    """The sign pattern of the paired savings ``s`` [g]."""
    if np.all(s == 0.0):
        return "no difference"
    if s.min() > 0.0:
        return "saves (every w)"
    if s.max() < 0.0:
        return "costs (every w)"
    if s.min() >= 0.0:
        return "saves or equal"
    if s.max() <= 0.0:
        return "costs or equal"
    return "within scatter"


def compare_variants(
    cycle: Cycle,
    variants: Sequence[Variant],
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    vehicles: dict | None = None,
    progress: Callable[[str], None] | None = None,
    max_iter: int = 40,
) -> Comparison:
    """Run each variant SOC-neutral at each anticipation weight and pair the runs.

    Parameters
    ----------
    cycle : Cycle
        The driving cycle.
    variants : sequence of Variant
        Two or more; the first is the reference of the savings.
    weights : sequence of float
        A-ECMS anticipation weights ``w`` of the neighbourhood [-] (each 0..2).
    vehicles : dict, optional
        Vehicle file → loaded :class:`~driveoff_sim.params.Vehicle` (``None`` key: the
        shipped one); loaded on demand when missing.
    progress : callable, optional
        Called with a label after each SOC-neutral run.
    max_iter : int
        Cycle runs of one shooting before it is given up [-]. A weight whose shooting
        fails (for any variant) is left out of the pairing; the run's ``note`` says why.

    Returns
    -------
    Comparison
        Per variant: its SOC-neutral fuel [g] (mean, sample SD, range over its own runs) and
        the paired saving against the reference [g] (mean, sample SD, 0 for one pair, range;
        ``saving_mean_pct`` against the paired reference runs' mean), with the verdict
        ``saves (every w)`` / ``costs (every w)`` (every paired saving > 0 / < 0), ``saves
        or equal`` / ``costs or equal`` (≥ 0 / ≤ 0, some 0), ``within scatter`` (the sign
        changes), ``no difference`` (all 0) or ``no pair`` (no weight at which both ran
        SOC-neutral: empty statistics).

    Raises
    ------
    PsychodriveError
        Fewer than two variants, repeated names, a weight outside 0..2, or a reference
        without any SOC-neutral run.
    """
    from driveoff_sim.fuel import soc_neutral

    if len(variants) < 2:
        raise InputError("--variant: expected at least two variants (the first is the reference)")
    names = [v.name for v in variants]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"--variant: the name {dup[0]!r} is given twice")
    ws = tuple(float(w) for w in weights)
    if not ws:
        raise InputError("--weights: expected at least one anticipation weight")
    for w in ws:
        if not (0.0 <= w <= 2.0):
            raise InputError(f"--weights {number_text(w)}: expected an anticipation weight in 0..2")
    if len(set(ws)) != len(ws):
        raise InputError("--weights: a weight is given twice")
    vehicles = load_vehicles(variants, vehicles)
    rows = []
    for var in variants:
        veh = vehicles[var.vehicle]
        base = var.options()
        for w in run_weights(var, ws):
            opt = base if math.isnan(w) else replace(base, recuperation_anticipation=w)
            try:
                s = soc_neutral(cycle, veh, opt, max_iter=max_iter).summary
                note = ""
            except PsychodriveError as exc:
                # the end SOC of discrete decisions is only piecewise continuous: a weight
                # whose shooting fails is left out of the pairing, and said so
                s = {k: math.nan for k in RUN_COLUMNS}
                s["shooting_iterations"] = max_iter
                note = str(exc)
            rows.append(
                {
                    "variant": var.name,
                    "anticipation": w,
                    **{k: s[k] for k in RUN_COLUMNS[2:-1]},
                    "note": note,
                }
            )
            if progress is not None:
                progress(var.name)
    runs = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
    ok = runs.fuel_g.notna()
    ref_name = variants[0].name
    ref = runs[(runs.variant == ref_name) & ok]
    if ref.empty:
        raise PsychodriveError(
            f"--variant 1 {ref_name} (the reference): no SOC-neutral run to compare with "
            f"({runs.note[runs.variant == ref_name].iloc[0]})"
        )
    pair_rows = []
    table_rows = []
    for var in variants:
        mine = runs[(runs.variant == var.name) & ok]
        pr = _pairs(ref, mine) if var is not variants[0] else []
        pair_rows.extend({"variant": var.name, **q} for q in pr)
        sv = np.array([q["saving_g"] for q in pr])
        rf = np.array([q["reference_fuel_g"] for q in pr])
        if var is not variants[0]:
            # a run of the variant that found no partner says so
            paired_w = {q["anticipation"] for q in pr}
            for i in mine.index:
                w = runs.at[i, "anticipation"]
                if not math.isnan(w) and w not in paired_w:
                    runs.at[i, "note"] = (
                        f"unpaired: the reference {ref_name} has no SOC-neutral run at w = {w:g}"
                    )
        fuel_stats = _stats(mine.fuel_g.to_numpy())
        if var is variants[0]:
            saving, pct, verdict, n_pairs = (0.0,) * 4, 0.0, "reference", len(mine)
        else:
            saving, n_pairs = _stats(sv), len(sv)
            pct = float(100.0 * sv.mean() / rf.mean()) if len(sv) else math.nan
            verdict = _verdict(sv) if len(sv) else "no pair"
        table_rows.append(
            {
                "variant": var.name,
                "spec": var.spec or var.name,
                "runs": len(mine),  # SOC-neutral runs (failed shootings left out)
                "pairs": n_pairs,  # paired savings behind the saving statistics
                **dict(zip(_FUEL_STATS, fuel_stats, strict=True)),
                **dict(zip(_SAVING_STATS, saving, strict=True)),
                "saving_mean_pct": pct,
                "verdict": verdict,
            }
        )
    table = pd.DataFrame(table_rows, columns=list(COMPARISON_COLUMNS))
    pairs = pd.DataFrame(pair_rows, columns=list(PAIR_COLUMNS))
    return Comparison(table, runs, pairs, ws, cycle.name)


def _pairs(ref: pd.DataFrame, mine: pd.DataFrame) -> list[dict]:
    """Pairs of a reference run and a variant run at equal weight. A run without a weight
    (no A-ECMS) pairs with every run of the other; a failed run is not in either frame."""
    out = []
    rw, rf = ref.anticipation.to_numpy(), ref.fuel_g.to_numpy()
    mw, mf = mine.anticipation.to_numpy(), mine.fuel_g.to_numpy()
    # each run is SOC-neutral within the shooting's tolerance, so a pair may differ by up to
    # twice it: said per pair (on the urban slice 0.07 pp ≈ 0.1 g beside a 0.3 g saving)
    rs, ms = ref.soc_end_pct.to_numpy(), mine.soc_end_pct.to_numpy()
    for i in range(len(rw)):
        for j in range(len(mw)):
            if math.isnan(rw[i]) or math.isnan(mw[j]) or rw[i] == mw[j]:
                w = mw[j] if math.isnan(rw[i]) else rw[i]
                out.append(
                    {
                        "anticipation": float(w),
                        "reference_fuel_g": float(rf[i]),
                        "fuel_g": float(mf[j]),
                        "saving_g": float(rf[i] - mf[j]),
                        "reference_soc_end_pct": float(rs[i]),
                        "soc_end_pct": float(ms[j]),
                        "soc_end_difference_pp": float(ms[j] - rs[i]),
                    }
                )
    return out


def plot_comparison(cmp: Comparison, out_dir: str | Path) -> list[Path]:
    """``comparison.png``: fuel per run and the paired savings against the reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    from driveoff_sim.params import stamped_png
    from psychodrive._io import atomic_write_bytes

    sns.set_theme(style="whitegrid")
    runs = cmp.runs[cmp.runs.fuel_g.notna()].copy()
    runs["w"] = runs.anticipation.map(
        lambda w: "one run (no A-ECMS)" if math.isnan(w) else f"{w:g}"
    )
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    sns.stripplot(data=runs, x="variant", y="fuel_g", hue="w", ax=ax[0], size=7, jitter=0.15)
    ax[0].set_ylabel("fuel, SOC-neutral [g]")
    ax[0].set_xlabel("")
    left_out = int(cmp.runs.fuel_g.isna().sum())
    ax[0].set_title(
        f"{cmp.cycle}: fuel per anticipation weight w"
        + (f" ({left_out} failed shooting(s) left out)" if left_out else "")
    )
    ax[0].legend(title="w", fontsize=8)
    t = cmp.table.iloc[1:].reset_index(drop=True)
    x = np.arange(len(t))
    mean = t.saving_mean_g.fillna(0.0)
    ax[1].bar(x, mean, color="tab:blue", alpha=0.6, label="mean saving")
    ax[1].errorbar(
        x,
        mean,
        yerr=[(mean - t.saving_min_g).fillna(0.0), (t.saving_max_g - mean).fillna(0.0)],
        fmt="none",
        ecolor="k",
        capsize=6,
        label="range over w",
    )
    for k, row in t.iterrows():
        per = cmp.pairs.saving_g[cmp.pairs.variant == row.variant]
        ax[1].plot(np.full(len(per), float(k)), per, "o", color="k", ms=4, alpha=0.7)
        label = "no pair" if math.isnan(row.saving_mean_g) else f"{row.saving_mean_g:+z.2f} g"
        ax[1].annotate(label, (k, mean[k]), textcoords="offset points", xytext=(8, 4), fontsize=8)
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].set_xticks(x, list(t.variant))
    ax[1].set_ylabel(f"saving against {cmp.table.variant.iloc[0]} [g]")
    ax[1].set_title("Paired saving at equal w (synthetic maps)")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    out = Path(out_dir) / "comparison.png"
    atomic_write_bytes(out, stamped_png(fig, 110))
    plt.close(fig)
    return [out]
