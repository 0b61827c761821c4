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
    runs = urban_pair.runs
    got = runs[runs.variant == "el"].saving_vs_reference_g.to_numpy()
    assert got == pytest.approx(s, abs=1e-9)
    assert row.verdict == ("saves (every w)" if s.min() > 0 else "within scatter")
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


def test_a_failed_shooting_is_left_out_of_the_pairing(monkeypatch):
    real = fuel.soc_neutral

    def flaky(cycle, vehicle=None, options=None, **kw):
        if options.electric_launch and options.recuperation_anticipation == 0.92:
            raise PsychodriveError("shooting did not reach SOC neutrality (test)")
        return real(cycle, vehicle, options, **kw)

    monkeypatch.setattr(fuel, "soc_neutral", flaky)
    vs = [
        compare.parse_variant("ss:start_stop=yes"),
        compare.parse_variant("el:start_stop=yes,electric_launch=yes"),
    ]
    c = compare.compare_variants(cycles.urban(), vs, weights=(0.90, 0.92))
    el = c.runs[c.runs.variant == "el"]
    assert el.note.iloc[1].startswith("shooting failed") and np.isnan(el.fuel_g.iloc[1])
    assert np.isnan(el.saving_vs_reference_g.iloc[1])
    row = c.table.set_index("variant").loc["el"]
    assert row.runs == 1 and row.pairs == 1
    assert row.saving_mean_g == pytest.approx(el.saving_vs_reference_g.iloc[0])
    with pytest.raises(PsychodriveError, match="variant el: no SOC-neutral run"):
        compare.compare_variants(cycles.urban(), vs, weights=(0.92,))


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
    assert (r.saving_vs_reference_g[:2] == 0.0).all()
    j = json.loads((out / "comparison.json").read_text())
    assert j["weights"] == [0.9, 0.92] and j["reference"] == "ss" and "synthetic" in j["maps"]
    assert j["variants"][1]["saving_mean_g"] == pytest.approx(t.saving_mean_g[1])
    assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shown = capsys.readouterr().out
    assert "urban at equal charge" in shown and "synthetic" in shown


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variant", "a"], "at least two variants"),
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
    with pytest.raises(SystemExit) as exc:
        main(["compare", "urban", *args, "--out", str(out)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert (out / "comparison.csv").read_text() == "kept\n"
    assert sorted(p.name for p in out.iterdir()) == ["comparison.csv"]
