"""Clutch degradation model (4.3.2) and lifetime-share calculator (5.2.1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED
from driveoff_sim import clutch_life as cl
from psychodrive.errors import InputError

DEG = PUBLISHED["clutch_degradation_section_4_3_2"]
S52 = PUBLISHED["section_5_2"]


def _slope_by_quadrature(x: float) -> float:
    """Eq. 4.34 evaluated independently: band means of mu by dense sampling."""
    hi = np.linspace(*DEG["high_slip_band_rad_s"], 2001)
    lo = np.linspace(*DEG["low_slip_band_rad_s"], 2001)
    mh, ml = cl.cof(hi, x).mean(), cl.cof(lo, x).mean()
    return (mh - ml) / (hi.mean() - lo.mean())


@pytest.mark.parametrize("x", [0.0, 0.1, 0.5, 0.8, 1.0])
def test_closed_form_slope_equals_quadrature(x):
    assert cl.cof_slope(x) == pytest.approx(_slope_by_quadrature(x), rel=1e-4, abs=1e-9)


def test_slope_rises_in_run_in_then_falls_and_turns_negative_at_80_pct():
    xs = np.linspace(0.0, 1.0, 101)
    s = np.array([_slope_by_quadrature(x) for x in xs])
    k = int(np.argmax(s))
    assert 0.0 < xs[k] < 0.3  # run-in peak
    assert s[k] > s[0] > 0.0  # rises from a positive start
    assert np.all(np.diff(s[k + 2 :]) < 0.0)  # then falls monotonically
    zero = cl.zero_crossing_health()
    assert abs(100 * zero - DEG["slope_becomes_negative_at_pct_of_test_cycles"]) <= 3.0
    assert np.all(s[xs < zero - 0.01] > 0.0) and np.all(s[xs > zero + 0.01] < 0.0)


def test_polynomials_are_fifth_order_and_cof_physical():
    assert cl.P_A.shape == cl.P_B.shape == cl.P_C.shape == (6,)
    w = np.linspace(0.0, 80.0, 81)
    for x in np.linspace(0.0, 1.0, 11):
        mu = cl.cof(w, x)
        assert np.all((mu > 0.08) & (mu < 0.18))
    # static CoF c(E) is the value at zero sliding speed
    assert cl.cof(0.0, 0.3) == pytest.approx(cl.coefficients(0.3)[2])


def test_njit_cof_matches_numpy():
    for x in (0.0, 0.37, 0.9):
        for w in (0.0, 12.0, -55.0):
            assert cl.cof_njit(w, cl.P_A, cl.P_B, cl.P_C, x) == pytest.approx(
                float(cl.cof(w, x)), rel=1e-12
            )


def test_reinforced_cof_uses_K_equals_rm_times_z():
    odd = PUBLISHED["vehicle_table_4_1"]["clutch"]
    r = odd["mean_friction_radius_mm"]["odd"] / 1e3
    z = odd["friction_surfaces"]["odd"]
    assert cl.reinforced_cof(30.0, 0.2, r, z) == pytest.approx(cl.cof(30.0, 0.2) * r * z)


def test_lifetime_share_reproduces_published_figures():
    res = cl.lifetime_share(drive_offs_per_km=None)
    assert res.heat_per_km_J == S52["heat_per_km_kJ"] * 1e3
    assert res.heat_per_driveoff_J == S52["heat_per_drive_off_kJ"] * 1e3
    assert res.driveoff_share_pct == pytest.approx(S52["drive_off_share_of_lifetime_heat_pct"])
    # independent: share = n * Q / q
    n = 0.05
    r2 = cl.lifetime_share(drive_offs_per_km=n, heat_per_driveoff_J=8e3)
    assert r2.driveoff_share_pct == pytest.approx(100 * n * 8e3 / 15.35e3)
    # per-day form: 4 drive-offs/day at 36.5 km/day -> 0.1096 /km
    r3 = cl.lifetime_share(km_per_year=36.5 * 365, drive_offs_per_day=4.0)
    assert r3.drive_offs_per_km == pytest.approx(4 / 36.5)
    # removing the whole drive-off share extends life by 1/(1-s)-1
    s = res.driveoff_share_pct / 100
    assert res.life_extension_pct == pytest.approx(100 * (1 / (1 - s) - 1))


def test_lifetime_share_errors():
    with pytest.raises(InputError, match="exceeds the total heat per km"):
        cl.lifetime_share(drive_offs_per_km=3.0)
    # all the heat from drive-offs: a ZeroDivisionError traceback before (review)
    with pytest.raises(InputError, match="equals the total heat per km"):
        cl.lifetime_share(drive_offs_per_km=1.0, heat_per_driveoff_J=15350.0)
    with pytest.raises(InputError, match="not both"):
        cl.lifetime_share(drive_offs_per_day=2, drive_offs_per_km=0.1)
    with pytest.raises(InputError, match="km_per_year"):
        cl.lifetime_share(km_per_year=-5)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.2, 0.99), st.floats(1e8, 5e9))
def test_rul_round_trip(x_true, e_now):
    """A clutch at health x_true measured with the model slope gives x_true back."""
    slope = float(cl.cof_slope(x_true))
    est = cl.remaining_useful_life(slope, e_now)
    assert est.health == pytest.approx(x_true, abs=1e-6)
    assert est.remaining_energy_J == pytest.approx(e_now / x_true - e_now, rel=1e-5)
    assert est.remaining_km == pytest.approx(est.remaining_energy_J / cl.HEAT_PER_KM_J)


def test_rul_edges():
    assert cl.remaining_useful_life(1.0, 1e9).phase == "run-in"
    eol = cl.remaining_useful_life(-1.0, 1e9)
    assert eol.remaining_energy_J == 0.0
    # the thresholds the README quotes: -1.513e-4 (design life) and 3.9514e-4 (run-in peak)
    assert cl.remaining_useful_life(-1.513e-4, 1e9).phase == "end of life"
    assert cl.remaining_useful_life(-1.512e-4, 1e9).phase == "degrading, negative slope"
    assert cl.remaining_useful_life(3.9514e-4, 1e9).phase == "run-in"
    assert cl.remaining_useful_life(3.9513e-4, 1e9).phase == "degrading"
    assert cl.remaining_useful_life(0.0, 1e9).phase == "degrading"  # not "negative"
    with pytest.raises(InputError, match="energy"):
        cl.remaining_useful_life(1e-4, 0.0)


def test_cli_clutch_life_writes_json(tmp_path, capsys):
    import json

    from driveoff_sim.cli import main

    main(
        [
            "clutch-life",
            "--drive-offs-per-km",
            "0.2",
            "--slope",
            "1e-4",
            "--energy-kj",
            "1e6",
            "--out",
            str(tmp_path),
        ]
    )
    res = json.loads((tmp_path / "clutch_life.json").read_text())
    assert res["lifetime_share"]["driveoff_share_pct"] == pytest.approx(100 * 0.2 * 10 / 15.35)
    assert res["remaining_useful_life"]["phase"].startswith("degrading")
    assert (tmp_path / "clutch_cof_degradation.png").stat().st_size > 1000


def test_cli_clutch_life_bad_input_exits_2(tmp_path):
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["clutch-life", "--drive-offs-per-km", "5", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert not (tmp_path / "clutch_life.json").exists()


def test_rul_on_the_run_in_branch_uses_the_design_mileage():
    """Above the run-in peak the health is E / E_life,nominal; E_life must follow the
    user's design mileage (it stayed at 250 000 km)."""
    est = cl.remaining_useful_life(1.0, 1e8, lifetime_km=100_000.0)
    e_life = 100_000.0 * cl.HEAT_PER_KM_J
    assert est.phase == "run-in"
    assert est.lifetime_energy_J == pytest.approx(e_life)
    assert est.health == pytest.approx(1e8 / e_life)
    assert est.remaining_km == pytest.approx((e_life - 1e8) / cl.HEAT_PER_KM_J)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--heat-per-driveoff-kj", "-10"], "--heat-per-driveoff-kj: expected > 0 and <= 10000"),
        (["--slope", "1e-3", "--energy-kj", "-5000"], "--energy-kj: expected > 0 and <= 1e+09"),
        (["--km-per-year", "0"], "--km-per-year: expected >= 1 and <= 1e+06, got 0"),
        (["--em-heat-reduction", "120"], "--em-heat-reduction: expected >= 0 and <= 100"),
        (["--drive-offs-per-day", "-1"], "--drive-offs-per-day: expected >= 0 and <= 10000"),
        # review: a 300-digit lifetime, 0.0 years, and absurd slopes ran
        (["--km-per-year", "1e-300"], "--km-per-year: expected >= 1 and <= 1e+06, got 1e-300"),
        (["--km-per-year", "1e308"], "--km-per-year: expected >= 1 and <= 1e+06, got 1e+308"),
        (["--lifetime-km", "1e-300"], "--lifetime-km: expected >= 100 and <= 1e+08"),
        (
            ["--slope", "1e300", "--energy-kj", "1"],
            "--slope: expected a CoF slope in [-0.01, 0.01]",
        ),
        (["--slope", "-1e-4", "--energy-kj", "1e300"], "--energy-kj: expected > 0 and <= 1e+09"),
    ],
)
def test_cli_clutch_life_errors_name_the_option_in_its_unit(tmp_path, capsys, args, message):
    from driveoff_sim.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["clutch-life", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert message in out.err
    assert "lifetime" not in out.out  # nothing printed as a result before the error
    assert not (tmp_path / "o").exists()


def test_cli_clutch_life_out_under_a_file_fails_before_any_result(tmp_path, capsys):
    from driveoff_sim.cli import main

    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(SystemExit):
        main(["clutch-life", "--out", str(f / "sub")])
    assert "lifetime" not in capsys.readouterr().out


@pytest.mark.parametrize(("energy_kj", "warned"), [("1000", True), ("3000000", False)])
def test_cli_rul_warns_when_the_implied_lifetime_is_far_from_nominal(capsys, energy_kj, warned):
    """A slope near the zero crossing (~80 % health) with 1 MJ (an energy given in J read
    as kJ, or a test-rig clutch) implied a 1.25 MJ lifetime, 0.03 % of the nominal
    3.84 GJ, and printed 'remaining 0.2 MJ ≈ 16 km' without comment."""
    from driveoff_sim.cli import main

    main(["clutch-life", "--slope", "0", "--energy-kj", energy_kj])
    out = " ".join(capsys.readouterr().out.split())
    assert ("imply a lifetime energy" in out) == warned
    # second method: the health found reproduces the measured slope on the model's curve
    h = cl.remaining_useful_life(0.0, float(energy_kj) * 1e3)
    assert float(cl.cof_slope(h.health)) == pytest.approx(0.0, abs=1e-9)
    assert 0.75 < h.health < 0.85


def test_the_stored_degradation_coefficients_are_the_fit_of_the_target_nodes():
    """P_A, P_B, P_C are stored (fitting at import cost every cycle command 0.4 s of
    scipy.interpolate); refitting the target nodes gives them back."""
    import numpy as np

    from driveoff_sim import clutch_life as cl

    for stored, fitted in zip((cl.P_A, cl.P_B, cl.P_C), cl.fit_coefficients(), strict=True):
        assert np.allclose(stored, fitted, rtol=1e-9, atol=1e-15)
