"""Vehicle file and parameter validation (driveoff_sim.params)."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from _paths import PUBLISHED
from driveoff_sim.params import (
    N_PARAMS,
    P_MASS,
    P_MF_C,
    OverrideError,
    default_vehicle,
    load_vehicle,
    magic_formula_factors,
    pack_params,
    with_overrides,
)
from driveoff_sim.tire import magic_formula
from psychodrive.errors import InputError

T41 = PUBLISHED["vehicle_table_4_1"]


def test_table_4_1_numbers_are_in_the_shipped_vehicle():
    v = default_vehicle()
    assert v.ice.max_torque_Nm == T41["ice"]["max_torque_Nm"]
    assert v.ice.max_speed_rpm == T41["ice"]["max_speed_rpm"]
    assert v.ice.crankshaft_inertia_kgm2 == T41["ice"]["crankshaft_inertia_kgm2"]
    assert v.em.max_torque_Nm == T41["em"]["max_torque_Nm"]
    assert v.em.max_speed_rpm == T41["em"]["max_speed_rpm"]
    assert v.em.max_power_kW == T41["em"]["max_power_kW"]
    b = T41["battery"]
    assert (v.battery.capacity_kWh, v.battery.voltage_V, v.battery.initial_soc_pct) == (
        b["capacity_kWh"],
        b["voltage_V"],
        b["initial_soc_pct"],
    )
    assert (v.battery.efficiency, v.battery.temperature_K) == (b["efficiency"], b["temperature_K"])
    tr = T41["transmission"]
    assert list(v.transmission.ratios_incl_final_drive) == tr["ratios_incl_final_drive"]
    assert v.transmission.em_ratio == tr["em_ratio"]
    assert v.transmission.efficiency == tr["efficiency"]
    c = T41["clutch"]
    assert v.clutch.odd_mean_radius_mm == c["mean_friction_radius_mm"]["odd"]
    assert v.clutch.even_mean_radius_mm == c["mean_friction_radius_mm"]["even"]
    assert v.clutch.odd_friction_surfaces == c["friction_surfaces"]["odd"]
    assert v.clutch.even_friction_surfaces == c["friction_surfaces"]["even"]
    assert v.clutch.steel_heat_capacity_J_per_kgK == c["steel_heat_capacity_J_per_kgK"]
    assert v.clutch.oil_heat_capacity_J_per_kgK == c["oil_heat_capacity_J_per_kgK"]
    assert v.clutch.oil_temperature_C == c["oil_temperature_C"]
    assert v.clutch.oil_flow_l_per_min == c["oil_flow_l_per_min"]
    assert v.clutch.max_transfer_torque_Nm == c["max_transfer_torque_Nm"]
    ve = T41["vehicle"]
    for key in ("mass_kg", "cog_height_m", "front_axle_to_cog_m", "rear_axle_to_cog_m"):
        assert getattr(v.vehicle, key) == ve[key]
    assert v.vehicle.air_density_kg_m3 == ve["air_density_kg_m3"]
    assert v.vehicle.frontal_area_m2 == ve["frontal_area_m2"]
    assert v.vehicle.drag_coefficient == ve["drag_coefficient"]
    mf = T41["tire_magic_formula_appendix_c"]
    assert v.tire.mu_slip == mf["mu_slip"]
    assert v.tire.slip_stiffness_origin == mf["slip_stiffness_at_origin"]
    ctl = T41["controller"]
    assert v.controller.clutch_torque_rate_Nm_per_s == ctl["clutch_torque_rate_limit_Nm_per_s"]
    assert v.controller.engine_speed_deviation_limit_rpm == ctl["engine_speed_deviation_limit_rpm"]
    assert max(v.ice.full_load_torque_Nm) == T41["ice"]["max_torque_Nm"]


def test_pack_params_length_and_values():
    p = pack_params(default_vehicle())
    assert p.shape == (N_PARAMS,)
    assert p[P_MASS] == 1620.0
    assert all(math.isfinite(x) for x in p)


def test_magic_formula_factors_reproduce_the_curve_features():
    b, c, d, e = magic_formula_factors(1.1, 0.87, 30.0, 0.10)
    # slope at the origin: dmu/dlambda = B C D (Appendix C)
    h = 1e-7
    assert magic_formula(h, b, c, d, e) / h == pytest.approx(30.0, rel=1e-4)
    # the peak D at lambda_m: the derivative vanishes there
    g = lambda s: magic_formula(s, b, c, d, e)  # noqa: E731
    assert g(0.10) == pytest.approx(1.1, rel=1e-9)
    assert (g(0.10 + 1e-5) - g(0.10 - 1e-5)) / 2e-5 == pytest.approx(0.0, abs=1e-3)
    # full slip: mu -> D sin(C pi/2) = mu_slip
    assert g(1e7) == pytest.approx(0.87, rel=1e-4)
    assert pack_params(default_vehicle())[P_MF_C] == pytest.approx(c)


def _write(tmp_path, text):
    f = tmp_path / "veh.toml"
    f.write_text(text, encoding="utf-8")
    return f


def test_user_file_is_merged_over_defaults(tmp_path):
    v = load_vehicle(_write(tmp_path, "[vehicle]\nmass_kg = 1800.0\n"))
    assert v.vehicle.mass_kg == 1800.0
    assert v.ice.max_torque_Nm == 349.0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[vehicle]\nmas_kg = 1.0\n", "unknown key [vehicle] mas_kg"),
        ("[engine]\nx = 1\n", "unknown section [engine]"),
        ("[vehicle]\nmass_kg = -5.0\n", "[vehicle] mass_kg: value -5 is not physical"),
        ("[battery]\nefficiency = 1.5\n", "[battery] efficiency"),
        ('[vehicle]\nmass_kg = "heavy"\n', "expected a number"),
        ("[ice]\nfull_load_torque_Nm = [1.0, 2.0]\n", "full_load_torque_Nm has 2 entries"),
        ("[ice]\nfull_load_speed_rpm = [600.0, 500.0]\n", "strictly increasing"),
        ("[controller]\ntorque_map_Nm = [[1.0]]\n", "torque_map_Nm must be a 9x9 table"),
        ("[clutch]\nodd_friction_surfaces = 2.5\n", "positive integer"),
        ("this is = = not toml", "not valid TOML"),
        (
            "[vehicle]\ndynamic_radius_m = 31\n",
            "[vehicle] dynamic_radius_m: value 31 is not physical",
        ),
        ("[clutch]\nkarnopp_threshold_radps = 1e6\n", "karnopp_threshold_radps: value 1e+06"),
        ("[clutch]\noil_flow_l_per_min = 0.01\n", "Re = 5.21, Pr = 79.2; the Nusselt correlation"),
        ("[tire]\nmu_max = 0.5\n", "[tire] mu_max = 0.5 must exceed [tire] mu_slip"),
        ("[tire]\nmu_slip = 0.1\nslip_at_mu_max = 0.3\n", "Magic Formula curvature E"),
        ("[tire]\nslip_at_mu_max = 1e-300\n", "[tire] slip_at_mu_max"),  # was ZeroDivisionError
        # bad-input audit: ran with -2161 rpm in 2nd gear, heat -1.4e52 J, a 300 s EMS step
        (
            "[transmission]\nratios_incl_final_drive = [14.7, -10.1, 5.4, 4.2, 3.2, 2.8, 2.3]\n",
            "ratios_incl_final_drive: entries must lie in (0.0, 100.0]",
        ),
        (
            "[transmission]\nratios_incl_final_drive = [14.7, 10.1, 10.1, 4.2, 3.2, 2.8, 2.3]\n",
            "expected strictly decreasing values",
        ),
        ("[vehicle]\nmass_kg = 1e30\n", "[vehicle] mass_kg: value 1e+30 is not physical"),
        ("[controller]\npenalty_exponent = 2\n", "penalty_exponent: expected an odd integer"),
        ("[controller]\nem_candidates = 100000000\n", "em_candidates: expected at most 1001"),
        ("[controller]\nem_candidates = 1\n", "em_candidates: expected at least 2"),  # ZeroDivision
        ("[vehicle]\nmass_kg = 1e-30\n", "[vehicle] mass_kg: value 1e-30 is not physical"),
        # vehicle-file review: a traceback (fuel map 0/0) and exit-0 nonsense before
        ("[ice]\nenrichment_start = 1.0\n", "[ice] enrichment_start: value 1 is not physical"),
        ("[ice]\nlow_speed_loss = 1.0\n", "[ice] low_speed_loss"),
        ("[ice]\nenrichment_loss = 1.0\n", "[ice] enrichment_loss"),
        ("[ice]\nlight_load_loss = 0.9\n", "[ice] light_load_loss"),  # fuel falls with torque
        ("[ice]\nlight_load_scale_Nm = 1.0\n", "[ice] light_load_scale_Nm"),  # below the LUT step
        ("[ice]\nlight_load_scale_Nm = 1000.0\n", "[ice] light_load_scale_Nm"),
        ("[battery]\ncapacity_kWh = 1e-9\n", "[battery] capacity_kWh: value 1e-09"),
        # review: each ran to exit 0 (a 1 GW idle loss gave 204 kJ of electric energy)
        ("[em]\nstandby_loss_W = 1e9\n", "[em] standby_loss_W: value 1e+09 is not physical"),
        ("[controller]\necms_sample_time_s = 1000\n", "[controller] ecms_sample_time_s: value"),
        ("[vehicle]\nwheel_inertia_kgm2 = 1e9\n", "[vehicle] wheel_inertia_kgm2: value 1e+09"),
        ("[battery]\nvoltage_V = 1e-6\n", "[battery] voltage_V: value 1e-06"),
        ("[battery]\nvoltage_V = 24.0\n", "voltage_V = 24 V: the nominal voltage must lie"),
        ("[ice]\nfuel_lhv_J_per_g = 1e-9\n", "[ice] fuel_lhv_J_per_g"),
        ("[vehicle]\ndynamic_radius_m = 1e-4\n", "[vehicle] dynamic_radius_m: value 0.0001"),
        ("[tire]\nrelaxation_length_m = 1e-9\n", "[tire] relaxation_length_m"),
        ("[ice]\nmax_speed_rpm = 700.0\n", "idle_speed_rpm = 800 must lie below [ice] max_"),
        (
            "[controller]\nplateau_rpm = [800.0, 900.0, 1e6, 850.0, 800.0, 800.0, 800.0, 800.0, 800.0]\n",
            "[controller] plateau_rpm: 1e+06 rpm is not below [ice] max_speed_rpm",
        ),
        ("[transmission]\nem_ratio = 1e6\n", "[transmission] em_ratio"),
        ("[clutch]\nmin_controlled_torque_Nm = 1000.0\n", "must lie below [clutch] max_transfer"),
        ("[clutch]\nstatic_cof = 0.01\n", "static_cof = 0.01 is below the sliding CoF"),
        ("[battery]\ninitial_soc_pct = 0.0\n", "initial_soc_pct = 0 must lie in the SOC window"),
        (
            "[battery]\nocv_soc_pct = [-500.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 1000.0]\n",
            "[battery] ocv_soc_pct: entries must lie in [0.0, 100.0]",
        ),
        ("[battery]\ntemperature_K = 1e6\n", "[battery] temperature_K"),
        ("[clutch]\nsteel_plate_mass_kg = 1e-6\n", "[clutch] steel_plate_mass_kg: value 1e-06"),
        ("[clutch]\nsteel_heat_capacity_J_per_kgK = 1e-6\n", "[clutch] steel_heat_capacity"),
        ("[ice]\ntorque_time_constant_s = 1e6\n", "[ice] torque_time_constant_s: value 1e+06"),
        ("[em]\ntorque_time_constant_s = 1e6\n", "[em] torque_time_constant_s"),
        ("[clutch]\nhydraulic_time_constant_s = 100\n", "[clutch] hydraulic_time_constant_s"),
        ("[battery]\nmax_discharge_current_A = 1e-9\n", "[battery] max_discharge_current_A"),
        (
            '[transmission]\nratios_incl_final_drive = ["14.736", 10.1, 5.4, 4.2, 3.2, 2.8, 2.3]\n',
            "expected an array of numbers, got the entry '14.736'",
        ),
        (
            "[clutch]\ncof_slip_radps = [false, true, 20.0, 40.0, 60.0, 100.0, 200.0, 400.0]\n",
            "expected an array of numbers, got the entry False",
        ),
        (
            "[controller]\ntorque_map_Nm = [[true]]\n",
            "expected an array of numbers, got the entry True",
        ),
    ],
)
def test_bad_vehicle_files_name_file_and_key(tmp_path, text, needle):
    f = _write(tmp_path, text)
    with pytest.raises(InputError) as err:
        load_vehicle(f)
    assert needle in str(err.value)
    assert str(f) in str(err.value)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ("# Fahrzeug für Test\n[vehicle]\nmass_kg = 1500.0\n".encode("latin-1"), "not UTF-8 text"),
        ("[vehicle]\nmass_kg = 1500.0\n".encode("utf-16"), "(it looks like UTF-16)"),
    ],
)
def test_vehicle_files_that_are_not_utf8_are_named(tmp_path, data, needle):
    """A Latin-1 comment or a UTF-16 file raised UnicodeDecodeError (bad-input audit)."""
    f = tmp_path / "v.toml"
    f.write_bytes(data)
    with pytest.raises(InputError, match=re.escape(needle)) as err:
        load_vehicle(f)
    assert str(f) in str(err.value)


def test_a_byte_order_mark_before_the_vehicle_toml_is_accepted(tmp_path):
    f = tmp_path / "v.toml"
    f.write_bytes(b"\xef\xbb\xbf[vehicle]\nmass_kg = 1500.0\n")
    assert load_vehicle(f).vehicle.mass_kg == 1500.0


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="vehicle file .*nope.toml: file not found"):
        load_vehicle(tmp_path / "nope.toml")


@settings(max_examples=40, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_mass_validation_property(mass):
    if math.isfinite(mass) and 100 <= mass <= 1e5:  # a road vehicle (1e30 / 1e-30 kg ran)
        assert with_overrides(default_vehicle(), vehicle={"mass_kg": mass}).vehicle.mass_kg == mass
    else:
        with pytest.raises(InputError, match="mass_kg"):
            with_overrides(default_vehicle(), vehicle={"mass_kg": mass})


_KEYS = [(sec, key) for sec, tab in default_vehicle().to_dict().items() for key in tab]


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(_KEYS),
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-10, 10_000),
        st.booleans(),
        st.text(max_size=4),
        st.lists(st.floats(-1e3, 1e3), max_size=4),
        st.lists(st.lists(st.floats(0, 1e3), max_size=3), max_size=3),
    ),
)
# found by hypothesis: B*slip underflowed the denominator of E (ZeroDivisionError)
@example(("tire", "slip_stiffness_origin"), 6.802558874100401e-245)
def test_any_single_key_override_is_accepted_or_named(sec_key, value):
    """Whatever one key of the vehicle file is set to, the vehicle loads or an InputError
    names that key; never another exception."""
    sec, key = sec_key
    base = default_vehicle()
    try:
        with_overrides(base, **{sec: {key: value}})
    except InputError as exc:
        assert key in str(exc) or "Magic Formula" in str(exc) or "Nusselt" in str(exc)
        # the check's own message follows the vehicle-file prefix exactly (the cooling study
        # names --flow with it; it had split the text at the first ': ')
        assert isinstance(exc, OverrideError)
        assert str(exc) == f"vehicle file {base.source} (with overrides): {exc.detail}"


def test_an_override_of_an_unknown_section_is_named():
    with pytest.raises(OverrideError, match=r"unknown section \[clutches\]") as err:
        with_overrides(default_vehicle(), clutches={"oil_flow_l_per_min": 1.0})
    assert err.value.detail == "unknown section [clutches]"


def test_cycle_battery_energy_follows_capacity_not_48_volts(tmp_path):
    """Vehicle-file review: the A-ECMS recuperation anticipation scaled the pack energy as
    Q x 48 V whatever the vehicle's nominal voltage (a 45 V pack's energy was 48/45 too
    large); it is capacity_kWh x 3.6 MJ."""
    from driveoff_sim import cycle_sim
    from driveoff_sim.params import pack_params

    v = load_vehicle(_write(tmp_path, "[battery]\nvoltage_V = 45.0\ncapacity_kWh = 0.6\n"))
    cp = cycle_sim._cycle_params(cycle_sim.CycleOptions(), pack_params(v))
    assert cp[cycle_sim.C_EBATT] == pytest.approx(0.6 * 3.6e6)


def test_an_app_outside_the_drive_off_maps_is_named(tmp_path):
    """A map from 40 % ran --app 10 on the clamped 40 % torques and failed as 'car does not
    move off' (vehicle-file review); the vehicle file itself is fine (its maps are used
    within their range, code review)."""
    from driveoff_sim.experiments import simulate_driveoff
    from psychodrive.errors import PsychodriveError

    f = _write(
        tmp_path,
        "[controller]\nmap_app_pct = [40.0, 45.0, 50.0, 55.0, 60.0, 70.0, 80.0, 90.0, 100.0]\n",
    )
    v = load_vehicle(f)
    with pytest.raises(PsychodriveError, match=r"APP 10 %: outside the drive-off maps of vehicle"):
        simulate_driveoff(10.0, False, vehicle=v)
    with pytest.raises(PsychodriveError, match=r"map_app_pct 40\.\.100 %"):
        simulate_driveoff(10.0, False, vehicle=v)


def _bound_cases():
    """Every scalar key of the shipped vehicle at the ends of its accepted range."""
    import math as _m

    from driveoff_sim import params as P

    out = []
    for sec, tab in default_vehicle().to_dict().items():
        for key, val in tab.items():
            if isinstance(val, bool) or not isinstance(val, int | float) or key in P._INTEGER_KEYS:
                continue
            lo, hi, inc = P._RANGES.get(key, (0.0, _m.inf, False))
            ends = [hi] if _m.isfinite(hi) else []
            ends.append(
                lo if inc else (lo + 1e-9 * max(abs(val), 1.0) if lo == 0.0 else lo * 1.0001)
            )
            out += [(sec, key, float(e)) for e in ends]
    return out


@pytest.mark.parametrize(("sec", "key", "value"), _bound_cases())
def test_a_drive_off_runs_or_names_the_key_at_every_accepted_bound(sec, key, value):
    """A key at either end of its accepted range loads and simulates a drive-off (finite
    metrics where the drive-off locks up), or an InputError names the key — never a
    traceback (fuzz review: 1e60 dampings divided by zero, 1e308 losses failed an
    assertion, 5e-324 axle distances divided by zero)."""
    from driveoff_sim.experiments import simulate_driveoff
    from psychodrive.errors import PsychodriveError

    try:
        veh = with_overrides(default_vehicle(), **{sec: {key: value}})
    except InputError as exc:
        assert key in str(exc) or any(w in str(exc) for w in ("drag", "Magic Formula", "Nusselt"))
        return
    try:
        do = simulate_driveoff(30.0, True, vehicle=veh, t_end=6.0)
    except PsychodriveError:
        return  # a named refusal (e.g. a car that cannot move off), not a traceback
    m = do.metrics
    assert math.isfinite(m["max_acceleration_mps2"]) and math.isfinite(m["fuel_g"])


@pytest.mark.parametrize(
    ("sec", "key"),
    sorted({(s, k) for s, k, _ in _bound_cases()}),
)
def test_every_scalar_key_has_an_upper_bound(sec, key):
    """1e300 is refused naming the key, for every scalar key (30 keys had none: an
    exponent-sign typo, drag_c2 3.0e7 for 3.0e-7, ran to exit 0 with 3.4e11 g of fuel per
    drive-off; fuzz review)."""
    with pytest.raises(InputError, match=re.escape(f"[{sec}] {key}")):
        with_overrides(default_vehicle(), **{sec: {key: 1e300}})
