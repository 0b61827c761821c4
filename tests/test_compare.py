"""Variant comparison at equal charge over a calibration neighbourhood (driveoff-sim compare)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from driveoff_sim import compare, cycle_sim, cycles, fuel
from psychodrive.errors import InputError, PsychodriveError

# ---------------------------------------------------------------- the variant specification


def _spec(name: str, settings_: dict) -> str:
    def fmt(v):
        if isinstance(v, bool):
            return "yes" if v else "no"
        return repr(v) if isinstance(v, float) else str(v)

    return name + ":" + ",".join(f"{k}={fmt(v)}" for k, v in settings_.items())


_settings = st.fixed_dictionaries(
    {},
    optional={
        "mode": st.sampled_from(["hybrid", "conventional"]),
        "strategy": st.sampled_from(["a-ecms", "ecms"]),
        "start_stop": st.booleans(),
        "electric_launch": st.booleans(),
        "overrun_charging": st.booleans(),
        "driveoff_em": st.booleans(),
        "em_drive": st.booleans(),
        "clutch_health": st.floats(0.0, 1.2),
        "lambda0": st.floats(0.2, 12.0),
        "recuperation_cap_pct": st.floats(0.0, 50.0),
    },
)


@settings(max_examples=200, deadline=None)
@given(name=st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,12}", fullmatch=True), s=_settings)
def test_variant_spec_round_trip(name, s):
    """A specification written from settings parses back to the same settings and options."""
    assume(not (s.get("electric_launch") and not s.get("start_stop")))
    assume(
        s.get("mode") != "conventional"
        or not (s.get("electric_launch") or s.get("overrun_charging"))
    )
    v = compare.parse_variant(_spec(name, s))
    assert v.name == name and v.settings == s
    opt = v.options()
    for k, val in s.items():
        assert getattr(opt, k) == val


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=60))
def test_any_text_is_a_variant_or_a_clear_error(text):
    try:
        v = compare.parse_variant(text, "--variant 1")
    except PsychodriveError as exc:
        assert str(exc).startswith("--variant 1")
    else:
        assert v.name and set(v.settings) <= set(compare.VARIANT_KEYS)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("el:start_stp=yes", "unknown key 'start_stp'; expected one of vehicle, mode"),
        ("el:start_stop=maybe", "start_stop='maybe': expected yes or no"),
        ("el:lambda0=abc", "lambda0='abc': expected a number"),
        ("el:lambda0=nan", "lambda0='nan': expected a number"),
        ("el:mode=plugin", "mode='plugin': expected one of hybrid, conventional"),
        ("el:start_stop=yes,start_stop=no", "start_stop given twice"),
        ("el:start_stop", "'start_stop': expected key=value"),
        ("a b:start_stop=yes", "expected NAME:key=value"),
        (":start_stop=yes", "expected NAME:key=value"),
        ("el:electric_launch=yes", "electric_launch"),
        ("el:mode=conventional,start_stop=yes,electric_launch=yes", "needs mode=hybrid"),
        ("el:lambda0=50", "lambda0"),
        ("el:vehicle=", "expected the path of a vehicle TOML file"),
    ],
)
def test_bad_variant_names_key_and_expectation(spec, message):
    with pytest.raises(InputError) as exc:
        compare.parse_variant(spec, "--variant 2")
    assert str(exc.value).startswith("--variant 2")
    assert message in str(exc.value), str(exc.value)


@pytest.mark.parametrize(
    ("spec", "ignored"),
    [
        ("a:mode=conventional,lambda0=5,em_drive=yes", ("lambda0", "em_drive")),
        ("a:strategy=ecms,recuperation_cap_pct=20", ("recuperation_cap_pct",)),
        ("a:start_stop=yes,electric_launch=yes,driveoff_em=no", ("electric_launch",)),
        ("a:start_stop=yes,electric_launch=yes,lambda0=2.5", ()),
    ],
)
def test_settings_without_effect_are_named(spec, ignored):
    assert compare.parse_variant(spec).ignored == ignored


def test_the_common_vehicle_fills_variants_without_their_own():
    a = compare.parse_variant("a:start_stop=yes", vehicle="base.toml")
    b = compare.parse_variant("b:vehicle=tuned.toml", vehicle="base.toml")
    assert a.vehicle == "base.toml" and a.spec == "a:start_stop=yes,vehicle=base.toml"
    assert b.vehicle == "tuned.toml"
    assert compare.parse_variant("c").vehicle is None


def test_a_vehicle_path_may_contain_commas():
    """A piece without '=' after vehicle= belongs to the path."""
    v = compare.parse_variant("a:vehicle=runs/a,b.toml,mode=hybrid,start_stop=yes")
    assert v.vehicle == "runs/a,b.toml"
    assert v.settings == {"vehicle": "runs/a,b.toml", "mode": "hybrid", "start_stop": True}
    assert compare.parse_variant(v.spec).settings == v.settings
    w = compare.parse_variant("b:start_stop=yes,vehicle=x,y,z.toml")
    assert w.vehicle == "x,y,z.toml" and w.settings["start_stop"] is True
    for spec in ("c:mdoe=hybrid,vehicle=x.toml", "c:vehicle=x.toml,mdoe=hybrid"):
        with pytest.raises(InputError, match="unknown key 'mdoe'"):
            compare.parse_variant(spec)
    with pytest.raises(InputError, match="an empty item"):
        compare.parse_variant("d:mode=hybrid,,vehicle=x.toml")
    with pytest.raises(InputError, match="an empty item"):
        compare.parse_variant("d:vehicle=x.toml,")
    with pytest.raises(InputError, match="'start_stop': expected key=value"):  # review
        compare.parse_variant("e:vehicle=x.toml,start_stop")


def test_cli_compare_cycle_after_a_multi_value_option_is_named(tmp_path, capsys):
    """compare --weights 0.9 0.92 urban: click took 0.92 for CYCLE; the error says so."""
    from driveoff_sim.cli import main

    v = ["--variant", "a", "--variant", "b:start_stop=yes"]
    with pytest.raises(SystemExit) as exc:
        main(["compare", *v, "--weights", "0.9", "0.92", "urban", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "CYCLE 'urban' stands after a multi-value option" in err and "'0.92'" in err
    assert not (tmp_path / "o").exists()


def test_cli_compare_vehicle_reaches_every_variant(tmp_path):
    """--vehicle: a heavier car burns more in both variants (the shipped one is 1620 kg)."""
    from driveoff_sim.cli import main

    heavy = tmp_path / "heavy.toml"
    heavy.write_text("[vehicle]\nmass_kg = 2200.0\n")
    args = ["compare", "urban", "--variant", "a", "--variant", "b:start_stop=yes",
            "--weights", "0.92"]  # fmt: skip
    main([*args, "--out", str(tmp_path / "s")])
    main([*args, "--vehicle", str(heavy), "--out", str(tmp_path / "h")])
    s = pd.read_csv(tmp_path / "s" / "comparison.csv")
    h = pd.read_csv(tmp_path / "h" / "comparison.csv")
    assert (h.fuel_mean_g > s.fuel_mean_g + 3.0).all()
    assert h.spec.str.endswith(f"vehicle={heavy}").all()


# ---------------------------------------------------------------- the paired comparison


@pytest.fixture(scope="module")
def urban_pair():
    vs = [
        compare.parse_variant("ss:start_stop=yes"),
        compare.parse_variant("el:start_stop=yes,electric_launch=yes"),
        compare.parse_variant("same:start_stop=yes"),
        compare.parse_variant("conv:mode=conventional,start_stop=yes"),
    ]
    return compare.compare_variants(cycles.urban(), vs, weights=(0.90, 0.92))


def test_savings_are_the_paired_differences_of_direct_soc_neutral_runs(urban_pair):
    """Second method: the SOC-neutral runs of fuel.soc_neutral at each weight, differenced
    by hand, give the table's savings, SDs and ranges."""
    direct = {}
    for name, ss, el in (("ss", True, False), ("el", True, True)):
        for w in (0.90, 0.92):
            opt = cycle_sim.CycleOptions(
                start_stop=ss, electric_launch=el, recuperation_anticipation=w
            )
            direct[name, w] = fuel.soc_neutral(cycles.urban(), None, opt).summary["fuel_g"]
    s = np.array([direct["ss", w] - direct["el", w] for w in (0.90, 0.92)])
    row = urban_pair.table.set_index("variant").loc["el"]
    assert row.saving_mean_g == pytest.approx(s.mean(), abs=1e-9)
    assert row.saving_sd_g == pytest.approx(s.std(ddof=1), abs=1e-9)
    assert (row.saving_min_g, row.saving_max_g) == pytest.approx((s.min(), s.max()), abs=1e-9)
    pairs = urban_pair.pairs
    el = pairs[pairs.variant == "el"]
    assert list(el.anticipation) == [0.90, 0.92]
    assert el.saving_g.to_numpy() == pytest.approx(s, abs=1e-9)
    assert el.saving_g.to_numpy() == pytest.approx(el.reference_fuel_g - el.fuel_g, abs=1e-12)
    assert row.pairs == 2 and row.runs == 2
    assert row.verdict == {True: "saves (every w)", False: "within scatter"}[bool(s.min() > 0)]
    runs = urban_pair.runs
    assert (np.abs(runs.soc_end_pct - runs.soc_start_pct) <= fuel.SOC_TOL_PP + 1e-9).all()


def test_a_variant_equal_to_the_reference_saves_exactly_nothing(urban_pair):
    row = urban_pair.table.set_index("variant").loc["same"]
    assert row.saving_mean_g == 0.0 and row.saving_min_g == 0.0 and row.saving_max_g == 0.0
    assert row.verdict == "no difference"
    assert urban_pair.table.verdict.iloc[0] == "reference"


def test_a_variant_without_the_a_ecms_runs_once_and_pairs_with_every_weight(urban_pair):
    t = urban_pair.table.set_index("variant")
    runs = urban_pair.runs
    conv = runs[runs.variant == "conv"]
    assert len(conv) == 1 and np.isnan(conv.anticipation.iloc[0])
    ref = runs[runs.variant == "ss"].fuel_g.to_numpy()
    f = conv.fuel_g.iloc[0]
    assert t.loc["conv", "saving_mean_g"] == pytest.approx(ref.mean() - f, abs=1e-9)
    assert t.loc["conv", "saving_min_g"] == pytest.approx(ref.min() - f, abs=1e-9)
    assert t.loc["conv", "saving_sd_g"] == pytest.approx(ref.std(ddof=1), abs=1e-9)
    assert t.loc["conv", "verdict"] == "costs (every w)"  # the conventional car burns more
    assert t.loc["conv", "saving_mean_pct"] == pytest.approx(
        100.0 * (ref.mean() - f) / ref.mean(), rel=1e-12
    )
    assert t.loc["conv", "pairs"] == 2
    pc = urban_pair.pairs[urban_pair.pairs.variant == "conv"]
    assert list(pc.anticipation) == [0.90, 0.92]  # the reference's weights
    assert pc.saving_g.to_numpy() == pytest.approx(ref - f, abs=1e-12)


class _Stub:
    """soc_neutral stand-in: fuel = f(variant, w) given in a table; None = shooting fails."""

    def __init__(self, table):
        self.table = table

    def __call__(self, cycle, vehicle=None, options=None, **kw):
        key = (
            "conv" if options.mode == "conventional" else "el" if options.electric_launch else "ss",
            None if options.mode == "conventional" else options.recuperation_anticipation,
        )
        fuel_g = self.table[key]
        if fuel_g is None:
            raise PsychodriveError(f"shooting did not reach SOC neutrality ({key})")
        summary = {
            "fuel_g": fuel_g, "fuel_l_per_100km": fuel_g / 10.0, "soc_start_pct": 50.0,
            "soc_end_pct": 50.0, "shooting_iterations": 3, "shifts": 10, "clutch_heat_J": 1.0,
        }  # fmt: skip
        return _R(summary)


class _R:
    def __init__(self, summary):
        self.summary = summary


SS = compare.parse_variant("ss:start_stop=yes")
EL = compare.parse_variant("el:start_stop=yes,electric_launch=yes")
CONV = compare.parse_variant("conv:mode=conventional")


def _stubbed(monkeypatch, table, variants, weights):
    monkeypatch.setattr(fuel, "soc_neutral", _Stub(table))
    return compare.compare_variants(cycles.urban(), variants, weights=weights)


def test_pairs_are_matched_by_weight_when_both_sides_fail_somewhere(monkeypatch):
    """The reference fails at 0.90, the variant at 0.91: only 0.92 pairs (matching by
    position would pair 0.91 with 0.92); the unpaired variant run says why."""
    c = _stubbed(
        monkeypatch,
        {("ss", 0.90): None, ("ss", 0.91): 100.0, ("ss", 0.92): 103.0,
         ("el", 0.90): 95.0, ("el", 0.91): None, ("el", 0.92): 101.0},
        [SS, EL], (0.90, 0.91, 0.92),
    )  # fmt: skip
    row = c.table.set_index("variant").loc["el"]
    assert row.pairs == 1 and row.runs == 2
    assert row.saving_mean_g == pytest.approx(2.0) and row.saving_sd_g == 0.0
    assert row.saving_mean_pct == pytest.approx(100.0 * 2.0 / 103.0)  # the paired reference
    assert row.fuel_mean_g == pytest.approx(98.0)  # the variant's own SOC-neutral runs
    notes = c.runs.set_index(["variant", "anticipation"]).note
    assert notes["el", 0.90].startswith("unpaired: the reference ss has no SOC-neutral run")
    assert notes["el", 0.91].startswith("shooting did not reach") and notes["ss", 0.90] != ""
    assert list(c.pairs.anticipation) == [0.92]


def test_a_single_run_reference_pairs_with_every_weight(monkeypatch):
    c = _stubbed(
        monkeypatch,
        {("conv", None): 110.0, ("ss", 0.9): 100.0, ("ss", 0.92): 104.0},
        [CONV, SS], (0.9, 0.92),
    )  # fmt: skip
    row = c.table.set_index("variant").loc["ss"]
    assert row.pairs == 2 and row.saving_min_g == pytest.approx(6.0)
    assert row.saving_max_g == pytest.approx(10.0) and row.verdict == "saves (every w)"
    assert row.saving_mean_pct == pytest.approx(100.0 * 8.0 / 110.0)
    assert c.table.set_index("variant").loc["conv", "fuel_sd_g"] == 0.0  # one run: 0, not NaN


@pytest.mark.parametrize(
    ("el_fuel", "verdict"),
    [
        ((101.0, 102.0), "costs (every w)"),
        ((100.0, 99.0), "saves or equal"),
        ((100.0, 101.0), "costs or equal"),
        ((99.0, 101.0), "within scatter"),
        ((100.0, 100.0), "no difference"),
    ],
)
def test_verdict_follows_the_signs_of_the_paired_savings(monkeypatch, el_fuel, verdict):
    c = _stubbed(
        monkeypatch,
        {("ss", 0.9): 100.0, ("ss", 0.92): 100.0, ("el", 0.9): el_fuel[0], ("el", 0.92): el_fuel[1]},
        [SS, EL], (0.9, 0.92),
    )  # fmt: skip
    assert c.table.verdict.iloc[1] == verdict


def test_a_variant_without_a_pair_keeps_the_others(monkeypatch):
    """A variant whose shootings all fail is kept with empty statistics ("no pair"); the
    others are still compared. Without any reference run there is nothing to compare."""
    c = _stubbed(
        monkeypatch,
        {("ss", 0.92): 100.0, ("el", 0.92): None, ("conv", None): 120.0},
        [SS, EL, CONV], (0.92,),
    )  # fmt: skip
    t = c.table.set_index("variant")
    assert t.loc["el", "verdict"] == "no pair" and np.isnan(t.loc["el", "saving_mean_g"])
    assert t.loc["el", "runs"] == 0 and t.loc["el", "pairs"] == 0
    assert t.loc["conv", "saving_mean_g"] == pytest.approx(-20.0)
    assert t.loc["conv", "saving_sd_g"] == 0.0  # one pair: 0, not NaN
    with pytest.raises(PsychodriveError, match=r"--variant 1 el \(the reference\): no SOC-neutral"):
        _stubbed(monkeypatch, {("el", 0.92): None, ("ss", 0.92): 1.0}, [EL, SS], (0.92,))


def test_a_failed_shooting_is_left_out_of_the_pairing(monkeypatch):
    real = fuel.soc_neutral

    def flaky(cycle, vehicle=None, options=None, **kw):
        if options.electric_launch and options.recuperation_anticipation == 0.92:
            raise PsychodriveError("shooting did not reach SOC neutrality (test)")
        return real(cycle, vehicle, options, **kw)

    monkeypatch.setattr(fuel, "soc_neutral", flaky)
    c = compare.compare_variants(cycles.urban(), [SS, EL], weights=(0.90, 0.92))
    el = c.runs[c.runs.variant == "el"]
    assert el.note.iloc[1].startswith("shooting did not reach") and np.isnan(el.fuel_g.iloc[1])
    row = c.table.set_index("variant").loc["el"]
    assert row.runs == 1 and row.pairs == 1
    assert row.saving_mean_g == pytest.approx(c.pairs.saving_g.iloc[0])


def test_compare_needs_two_distinct_variants_and_valid_weights():
    a = compare.parse_variant("a")
    with pytest.raises(InputError, match="at least two variants"):
        compare.compare_variants(cycles.urban(), [a])
    with pytest.raises(InputError, match="'a' is given twice"):
        compare.compare_variants(cycles.urban(), [a, a])
    b = compare.parse_variant("b:start_stop=yes")
    with pytest.raises(InputError, match="--weights 2.5: expected an anticipation weight"):
        compare.compare_variants(cycles.urban(), [a, b], weights=(0.9, 2.5))


# ---------------------------------------------------------------- the command line


def test_cli_compare_writes_the_tables_and_the_figure(tmp_path, capsys):
    from driveoff_sim.cli import main

    out = tmp_path / "c"
    main(
        ["compare", "urban", "--variant", "ss:start_stop=yes", "--variant",
         "el:start_stop=yes,electric_launch=yes", "--weights", "0.9", "0.92", "--out", str(out)]
    )  # fmt: skip
    t = pd.read_csv(out / "comparison.csv")
    assert list(t.columns) == list(compare.COMPARISON_COLUMNS)
    assert list(t.variant) == ["ss", "el"] and list(t.runs) == [2, 2] and list(t.pairs) == [2, 2]
    r = pd.read_csv(out / "comparison_runs.csv")
    assert list(r.columns) == list(compare.RUN_COLUMNS)
    assert list(r.anticipation) == [0.9, 0.92, 0.9, 0.92]
    q = pd.read_csv(out / "comparison_pairs.csv")
    assert list(q.columns) == list(compare.PAIR_COLUMNS)
    assert q.saving_g.to_numpy() == pytest.approx(r.fuel_g[:2].to_numpy() - r.fuel_g[2:].to_numpy())
    # each pair's end charges, from the runs' table (review: the leftover charge of two
    # SOC-neutral runs, up to 0.1 pp, was not shown)
    assert q.reference_soc_end_pct.to_numpy() == pytest.approx(r.soc_end_pct[:2].to_numpy())
    assert q.soc_end_pct.to_numpy() == pytest.approx(r.soc_end_pct[2:].to_numpy())
    assert q.soc_end_difference_pp.to_numpy() == pytest.approx(
        r.soc_end_pct[2:].to_numpy() - r.soc_end_pct[:2].to_numpy()
    )
    assert (q.soc_end_difference_pp.abs() <= 0.1 + 1e-9).all()
    j = json.loads((out / "comparison.json").read_text())
    assert j["weights"] == [0.9, 0.92] and j["reference"] == "ss" and "synthetic" in j["maps"]
    assert j["variants"][1]["saving_mean_g"] == pytest.approx(t.saving_mean_g[1])
    assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shown = capsys.readouterr().out
    assert "urban at equal charge" in shown and "synthetic" in shown
    main(["compare", "urban", "--variant", "ss:start_stop=yes", "--variant",
          "c:mode=conventional,lambda0=5", "--weights", "0.9", "--out", str(tmp_path / "d")])  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: --variant 2 c: lambda0 has no effect with its other settings" in err


def test_cli_compare_reports_a_failed_shooting_in_strict_json_and_on_stderr(
    tmp_path, capsys, monkeypatch
):
    from driveoff_sim.cli import main

    monkeypatch.setattr(
        fuel, "soc_neutral", _Stub({("ss", 0.9): 100.0, ("ss", 0.92): None, ("el", 0.9): 99.0,
                                    ("el", 0.92): 98.0})
    )  # fmt: skip
    out = tmp_path / "c"
    main(["compare", "urban", "--variant", "ss:start_stop=yes", "--variant",
          "el:start_stop=yes,electric_launch=yes", "--weights", "0.9", "0.92", "--out", str(out)])  # fmt: skip

    def no_nan(tok):
        raise AssertionError(f"non-standard JSON token {tok}")

    j = json.loads((out / "comparison.json").read_text(), parse_constant=no_nan)
    assert [(n["variant"], n["anticipation"]) for n in j["notes"]] == [("ss", 0.92), ("el", 0.92)]
    err = " ".join(capsys.readouterr().err.split())
    assert "warning: ss at w = 0.92 left out of the pairing: shooting did not reach" in err
    assert "warning: el at w = 0.92 left out of the pairing: unpaired" in err
    t = pd.read_csv(out / "comparison.csv")
    assert list(t.pairs) == [1, 1] and t.saving_mean_g[1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variant", "a"], "at least two variants"),
        (["--variant", "a", "--variant", "a:start_stop=yes"], "'a' is given twice"),
        (["--variant", "a", "--variant", "b:start_stop=yes,"], "an empty item"),
        (["--variant", "a", "--variant", "b:vehicle=BROKEN"], "--variant 2 b: vehicle="),
        (["--variant", "a", "--variant", "b:startstop=yes"], "--variant 2 b: unknown key"),
        (["--variant", "a", "--variant", "b:start_stop=yes", "--weights", "3"], "--weights 3"),
        (["--variant", "a", "--variant", "b:vehicle=/nonexistent/v.toml"], "v.toml"),
    ],
)
def test_cli_compare_bad_input_exits_2_and_changes_nothing(tmp_path, capsys, args, message):
    from driveoff_sim.cli import main

    out = tmp_path / "c"
    out.mkdir()
    (out / "comparison.csv").write_text("kept\n")
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\nmass_kg = 1\n")
    args = [a.replace("BROKEN", str(broken)) for a in args]
    with pytest.raises(SystemExit) as exc:
        main(["compare", "urban", *args, "--out", str(out)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert (out / "comparison.csv").read_text() == "kept\n"
    assert sorted(p.name for p in out.iterdir()) == ["comparison.csv"]


def test_cli_compare_bad_cycle_or_out_exits_2(tmp_path, capsys):
    from driveoff_sim.cli import main

    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,speed_kmh\n0,0\n1,-5\n")
    v = ["--variant", "a", "--variant", "b:start_stop=yes"]
    with pytest.raises(SystemExit) as exc:
        main(["compare", str(bad), *v, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "bad.csv" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["compare", "urban", *v, "--out", str(f)])
    assert exc.value.code == 2 and f.read_text() == "x"
    assert not (tmp_path / "o").exists()


def test_other_commands_do_not_replace_compare_outputs(tmp_path, capsys):
    """compare's files are registered: a one-file output of another command aimed at one
    of them is refused (metrics --out comparison.json replaced it)."""
    from psychodrive._io import present_commands

    out = tmp_path / "c"
    out.mkdir()
    for n in ("comparison.csv", "comparison_runs.csv", "comparison.json"):
        (out / n).write_text("x")
    assert "driveoff-sim compare" in present_commands(out)
    from psychodrive._io import check_out_file

    for n in ("comparison.json", "comparison.csv"):
        with pytest.raises(PsychodriveError, match="is an output of `driveoff-sim compare`"):
            check_out_file(out / n, "--out")
