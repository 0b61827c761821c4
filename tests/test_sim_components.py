"""Component models of the simulator against closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import RegularGridInterpolator

from driveoff_sim import (
    battery,
    blocks,
    clutch,
    engine,
    maps,
    motor,
    tire,
    transmission,
    vehicle,
)
from driveoff_sim.maps import bsfc_g_per_kWh, build_maps, interp1, interp2
from driveoff_sim.params import RPM, default_vehicle

V = default_vehicle()
MS = build_maps(V)
M, OFF = MS.maps, MS.moff


def _flat1(x, y):
    return np.concatenate([[len(x)], x, y]).astype(float)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-100, 100), min_size=2, max_size=8, unique=True),
    st.floats(-150, 150),
)
def test_interp1_matches_numpy(xs, q):
    x = np.sort(np.array(xs))
    y = np.sin(x) * 3.0 + x
    assert interp1(_flat1(x, y), 0, q) == pytest.approx(np.interp(q, x, y), abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(250.0, 330.0))
def test_interp2_matches_scipy(soc, temp):
    b = V.battery
    f = RegularGridInterpolator(
        (np.array(b.resistance_soc_pct) / 100, np.array(b.resistance_temperature_K)),
        np.array(b.resistance_mohm) / 1e3,
    )
    tq = min(max(temp, 253.0), 320.0)
    assert interp2(M, OFF[maps.M_RBATT], soc, temp) == pytest.approx(
        float(f([soc, tq])[0]), rel=1e-12
    )


def test_pt1_step_is_exact_for_constant_input():
    y = 0.0
    for _ in range(1000):
        y = blocks.pt1_step(y, 2.0, 0.25, 1e-3)
    assert y == pytest.approx(2.0 * (1 - math.exp(-1.0 / 0.25)), rel=1e-12)


def test_rate_limit_caps_the_step():
    assert blocks.rate_limit(0.0, 100.0, 500.0, 1e-3) == pytest.approx(0.5)
    assert blocks.rate_limit(0.0, 0.2, 500.0, 1e-3) == 0.2


def test_engine_full_load_and_bsfc_are_realistic():
    n = np.linspace(1000, 6500, 200)
    t_full = np.array([engine.full_load_torque(M, OFF, w) for w in n * RPM])
    assert t_full.max() == pytest.approx(349.0)
    nn, tt = np.meshgrid(np.linspace(1000, 6000, 60), np.linspace(20, 349, 60))
    ok = tt <= np.interp(nn, V.ice.full_load_speed_rpm, V.ice.full_load_torque_Nm)
    bsfc = bsfc_g_per_kWh(V, nn[ok], tt[ok])
    assert 220.0 <= np.nanmin(bsfc) <= 250.0  # modern turbo SI engine
    # idle fuel flow of a 2 l engine: about 0.5-1 l/h
    idle = engine.fuel_flow(M, OFF, 800 * RPM, 0.0) * 3600 / 745.0
    assert 0.3 < idle < 1.2
    # drag torque below zero, fuel cut at drag torque
    w = 3000 * RPM
    assert engine.drag_torque(M, OFF, w) < 0
    assert engine.fuel_flow(M, OFF, w, engine.drag_torque(M, OFF, w)) == pytest.approx(
        0.0, abs=1e-9
    )


def test_fuel_table_meets_the_formula_on_the_drag_line():
    """The formula is zero at the drag torque and rises linearly above it; the table's torque
    grid (7.3 N m steps) does not pass through the drag line, so the cell holding it
    interpolated between 0 and the next node: up to 0.067 g/s (mean 0.006 g/s) more than the
    formula within 8 N m above drag. The two nodes below the line now carry the cell's
    linear extrapolation (one left 0.003 g/s between speed rows whose drag lines lie in
    neighbouring cells, review): on a dense scan the table meets the formula within
    0.0005 g/s from the drag line to 10 N m above it, never below zero, and elsewhere the
    table is unchanged."""
    from driveoff_sim.maps import M_FUEL, fuel_flow_formula, ice_drag_torque

    n = np.linspace(600.0, 6000.0, 1501)
    for dt in np.linspace(1e-6, 10.0, 41):
        t = ice_drag_torque(V, n) + dt
        table = np.array([engine.fuel_flow(M, OFF, a * RPM, b) for a, b in zip(n, t, strict=True)])
        assert np.abs(table - fuel_flow_formula(V, n, t)).max() < 0.0005, dt
        assert (table >= 0.0).all()
    # on the grid nodes the table is the formula, except the two nodes per speed row just
    # below the drag line, which hold the (non-positive) extrapolation
    o = int(OFF[M_FUEL])
    nx, ny = int(abs(M[o])), int(abs(M[o + 1]))
    xs, ys = M[o + 2 : o + 2 + nx], M[o + 2 + nx : o + 2 + nx + ny]
    z = M[o + 2 + nx + ny : o + 2 + nx + ny + nx * ny].reshape(nx, ny)
    nn, tt = np.meshgrid(xs / RPM, ys, indexing="ij")
    exact = fuel_flow_formula(V, nn, tt)
    moved = ~np.isclose(z, exact, rtol=1e-12, atol=1e-15)
    assert (moved.sum(axis=1) == 2).all()
    assert (z[moved] <= 0.0).all() and (exact[moved] == 0.0).all()
    assert (tt < ice_drag_torque(V, nn))[moved].all()  # below the drag line


@pytest.mark.parametrize("loss", [0.3, 0.8])
def test_light_load_term_of_the_fuel_map(loss):
    """The optional light-load loss (vehicle file [ice] light_load_loss, light_load_scale_Nm;
    off in the shipped map) against a hand computation of the Willans form at one point;
    at 0 the plain form comes back. Up to the largest allowed loss (0.8) the fuel flow rises
    with torque at every speed (above ~0.82 it would fall: x / (1 - L exp(-x^2)) has a
    maximum) and BSFC falls with torque up to the enrichment region."""
    from dataclasses import replace

    from driveoff_sim.maps import fuel_flow_formula

    assert V.ice.light_load_loss == 0.0  # the shipped map does not use it
    v = replace(V, ice=replace(V.ice, light_load_loss=loss))
    ice = v.ice
    n, t = 1500.0, 22.0
    t_ind = t + ice.drag_c0_Nm + ice.drag_c1_Nm_per_rpm * n + ice.drag_c2_Nm_per_rpm2 * n * n
    eta = ice.indicated_efficiency_max * (
        1 - ice.low_speed_loss * math.exp(-(n - ice.idle_speed_rpm) / ice.low_speed_scale_rpm)
    )
    light = 1 - loss * math.exp(-((t_ind / ice.light_load_scale_Nm) ** 2))
    expect = t_ind * n * RPM / (eta * light * ice.fuel_lhv_J_per_g)
    assert fuel_flow_formula(v, np.array([n]), np.array([t]))[0] == pytest.approx(expect, rel=1e-12)
    assert fuel_flow_formula(V, np.array([n]), np.array([t]))[0] == pytest.approx(
        expect * light, rel=1e-12
    )
    for n in (800.0, 1000.0, 1500.0, 2500.0, 4000.0):
        t_full = np.interp(n, ice.full_load_speed_rpm, ice.full_load_torque_Nm)
        tq = np.linspace(-10.0, t_full, 400)
        f = fuel_flow_formula(v, np.full_like(tq, n), tq)
        fired = tq > -(
            ice.drag_c0_Nm + ice.drag_c1_Nm_per_rpm * n + ice.drag_c2_Nm_per_rpm2 * n * n
        )
        assert (np.diff(f[fired]) > 0).all(), n
        tq = np.linspace(5.0, 0.85 * t_full, 80)
        assert (np.diff(bsfc_g_per_kWh(v, np.full_like(tq, n), tq)) < 0).all(), n


def test_turbo_torque_reaches_command_and_boost_is_slower():
    w = 1000 * RPM
    t, tb = 0.0, 0.0
    hist = []
    for _ in range(3000):
        t, tb = engine.turbo_torque_step(M, OFF, t, tb, 120.0, w, 0.1, 0.45, 0.45, 1e-3)
        hist.append((t, tb))
    assert t == pytest.approx(min(120.0, engine.full_load_torque(M, OFF, w)), rel=1e-3)
    na_share = 0.45 * engine.full_load_torque(M, OFF, w)
    # after 0.3 s the NA part is almost complete, the boost part is not
    t3, tb3 = hist[299]
    assert (t3 - tb3) / na_share > 0.9
    assert tb3 / (t - na_share) < 0.6


def test_turbo_torque_with_equal_time_constants_is_one_pt1():
    # tau_boost = tau_na: the NA/boost split must add up to a single PT1 of the saturated
    # command, y_n = u + (y_0 - u) exp(-n dt / tau)
    w = 2500 * RPM
    cmd = min(150.0, engine.full_load_torque(M, OFF, w))
    t, tb = 10.0, 0.0
    for _ in range(200):
        t, tb = engine.turbo_torque_step(M, OFF, t, tb, 150.0, w, 0.1, 0.1, 0.45, 1e-3)
    assert t == pytest.approx(cmd + (10.0 - cmd) * math.exp(-0.2 / 0.1), rel=1e-12)


_TORQUE = st.floats(-300.0, 300.0)
_RATIO = st.floats(1.5, 20.0)


@settings(max_examples=80, deadline=None)
@given(_TORQUE, _TORQUE, st.floats(-30.0, 30.0), _RATIO, _RATIO, st.floats(-50.0, 200.0))
def test_dct_output_torque_eqs_4_12_to_4_14(t_odd, t_even, t_em, i_odd, i_even, w_wheel):
    i_em, eta, d_clu, d_diff = 2.8, 0.93, 0.004, 0.02
    t_gear = t_odd * i_odd + (t_even + t_em * i_em) * i_even  # Eqs. (4.13), (4.14)
    e = eta if t_gear >= 0.0 else 1.0 / eta  # eta^s, s = sign of the gear-set torque
    drag = d_clu * (i_odd * w_wheel) * i_odd + d_clu * (i_even * w_wheel) * i_even
    expected = e * t_gear - drag - d_diff * w_wheel  # Eq. (4.12) without J_Equ dw/dt
    t_out, e_used = transmission.dct_output_torque(
        t_odd, t_even, t_em, i_odd, i_even, i_em, eta, d_clu, d_diff, w_wheel
    )
    assert e_used == e
    assert t_out == pytest.approx(expected, rel=1e-12, abs=1e-9)
    p = transmission.gearbox_input_power(t_odd, t_even, t_em, i_odd, i_even, i_em, w_wheel)
    assert p == pytest.approx(t_gear * w_wheel, rel=1e-12, abs=1e-9)


def test_dct_output_torque_regenerating_needs_more_wheel_torque():
    # overrun: -100 N m at the gear sets need -100/eta at the wheel; no drag at standstill
    t_out, e = transmission.dct_output_torque(-10.0, 0.0, 0.0, 10.0, 6.0, 2.8, 0.9, 0.1, 0.1, 0.0)
    assert e == pytest.approx(1 / 0.9)
    assert t_out == pytest.approx(-100.0 / 0.9, rel=1e-12)


def test_em_limits_and_efficiency():
    assert motor.em_torque_limit(M, OFF, 1000 * RPM) == pytest.approx(25.3)
    w = 9000 * RPM
    assert motor.em_torque_limit(M, OFF, w) == pytest.approx(15000.0 / w, rel=2e-3)
    assert motor.em_torque_limit(M, OFF, 12500 * RPM) == 0.0
    eta = [
        motor.em_efficiency(M, OFF, w, t)
        for w in np.linspace(100, 1200, 30)
        for t in (5.0, 15.0, 25.0)
    ]
    assert 0.85 < max(eta) < 0.96
    # generating: DC power less negative than mechanical
    assert motor.em_dc_power(M, OFF, 500.0, -20.0) > -20.0 * 500.0


@settings(max_examples=60, deadline=None)
@given(st.floats(-12000, 12000), st.floats(0.0, 1.0))
def test_battery_current_solves_eqs_4_4_and_4_5(p_dc, soc):
    v_oc = battery.open_circuit_voltage(M, OFF, soc)
    r = battery.internal_resistance(M, OFF, soc, 300.0)
    i = battery.battery_current(p_dc, v_oc, r, 0.98)
    v = battery.battery_voltage(v_oc, r, i)
    eta_s = 0.98 if p_dc >= 0 else 1 / 0.98
    assert v * i * eta_s == pytest.approx(p_dc, rel=1e-9, abs=1e-6)
    # chemical power covers DC power plus losses when discharging
    if p_dc > 1.0:
        assert v_oc * i > p_dc


def test_soc_step_counts_coulombs():
    q = 0.48 * 3.6e6 / 48.0
    assert battery.soc_step(0.5, 100.0, q, 1.0) == pytest.approx(0.5 - 100.0 / q)


def test_nusselt_mixed_against_formula():
    re_, pr = 2500.0, 80.0
    lam = 0.664 * re_**0.5 * pr ** (1 / 3)
    turb = 0.037 * re_**0.8 * pr / (1 + 2.443 * re_**-0.1 * (pr ** (2 / 3) - 1))
    assert clutch.nusselt_mixed(re_, pr) == pytest.approx(math.hypot(lam, turb), rel=1e-12)
    c = V.clutch
    alphas = [
        clutch.heat_transfer_coefficient(
            q / 60e3,
            c.groove_flow_area_m2,
            c.characteristic_length_m,
            c.oil_kinematic_viscosity_m2_s,
            c.oil_density_kg_m3,
            c.oil_heat_capacity_J_per_kgK,
            c.oil_thermal_conductivity_W_mK,
        )
        for q in (0.5, 1.0, 3.0, 5.0)
    ]
    assert all(np.diff(alphas) > 0)  # more flow, better cooling


def test_clutch_friction_laws():
    assert clutch.static_torque(0.09247, 6, 0.13, 1000.0) == pytest.approx(
        0.09247 * 6 * 0.13 * 1000
    )
    t = clutch.slip_friction_torque(0.09, 6, 0.12, 500.0, -10.0, 0.05)
    assert t == pytest.approx(-0.09 * 6 * 0.12 * 500 - 0.05 * 10 * 0.09)
    # stick torque: equal inertias -> mean of the two side torques
    assert clutch.stick_friction_torque(1.0, 1.0, 10.0, 30.0) == pytest.approx(20.0)
    # lock-up conserves angular momentum
    w = clutch.lock_speed(0.2, 100.0, 0.05, 90.0)
    assert 0.2 * 100 + 0.05 * 90 == pytest.approx(0.25 * w)


def test_surface_temperature_adiabatic_and_cooling():
    t = clutch.surface_temperature_step(85.0, 1000.0, 0.0, 0.5, 490.0, 1.0)
    assert t == pytest.approx(85.0 + 1000.0 / (0.5 * 490.0))
    assert clutch.convective_heat_flow(0.036, 95.0, 85.0, 700.0) == pytest.approx(0.036 * 10 * 700)


def test_tire_and_vehicle_forces():
    assert tire.asr_slip(0.31, 10.0, 3.1, 1.0, 0.5) == pytest.approx(0.0)
    assert tire.asr_slip(0.31, 10.0, 0.0, 1.0, 0.5) == pytest.approx(3.1 / 0.5)
    assert tire.relaxation_time_constant(0.1, 0.31, 0.0, 2.0) == pytest.approx(0.05)
    m, lf, lr, h = 1620.0, 1.05, 1.68, 0.534
    fz = 2 * vehicle.front_axle_load(m, lf, lr, h, 0.0, 0.0, 0.0) + 2 * vehicle.rear_axle_load(
        m, lf, lr, h, 0.0, 0.0, 3.0
    )
    # sum of loads is the weight whatever the acceleration (load transfer only)
    f_front3 = 2 * vehicle.front_axle_load(m, lf, lr, h, 0.0, 0.0, 3.0)
    assert f_front3 + 2 * vehicle.rear_axle_load(m, lf, lr, h, 0.0, 0.0, 3.0) == pytest.approx(
        m * vehicle.G
    )
    assert f_front3 < 2 * vehicle.front_axle_load(m, lf, lr, h, 0.0, 0.0, 0.0)
    assert fz > 0
    assert vehicle.aero_force(1.25, 1.6, 0.39, 10.0) == pytest.approx(0.5 * 1.25 * 1.6 * 0.39 * 100)


@settings(max_examples=40, deadline=None)
@given(st.floats(-2.0, 12.0), st.integers(3, 30))
def test_interp1_equidistant_fast_path(q, n):
    x = np.linspace(0.0, 10.0, n)
    y = np.cos(x) + 0.3 * x
    flat = _flat1(x, y)
    flat[0] = -n  # equidistant marker
    assert interp1(flat, 0, q) == pytest.approx(np.interp(q, x, y), abs=1e-12)


def test_build_maps_marks_equidistant_grids():
    fuel = int(M[OFF[maps.M_FUEL]])
    full = int(M[OFF[maps.M_FULL_LOAD]])
    assert fuel < 0  # 57-point equidistant speed grid
    assert full > 0  # user full-load curve is not equidistant


@settings(max_examples=40, deadline=None)
@given(
    st.floats(5.0, 200.0),  # requested torque
    st.floats(85.0, 400.0),  # engine speed
    st.floats(0.0, 15.0),  # wheel speed
    st.floats(0.32, 0.68),  # SOC
    st.floats(0.0, 150.0),  # previous ICE torque
    st.sampled_from([0.0, 0.3, 2.0]),  # weight of C5 (motor-torque change, our extension)
    st.floats(-25.0, 25.0),  # previous EM decision
)
def test_ecms_split_is_no_worse_than_any_breakpoint_candidate(
    t_req, w_ice, w_wheel, soc, t_prev, p5, t_em_prev
):
    from driveoff_sim.controller import ecms_cost, ecms_split
    from driveoff_sim.params import P_P5, pack_params

    p = pack_params(V, True)
    p[P_P5] = p5
    i1, i2 = 14.736, 10.1
    v = w_wheel * 0.31
    t_ice, t_em = ecms_split(
        p, M, OFF, t_req, w_ice, w_wheel, v, soc, t_prev, i1, i2, 2.0, 5.0, t_em_prev
    )
    w_em = 2.8 * i2 * w_wheel
    t_em_max = motor.em_torque_limit(M, OFF, w_em)
    t_ice_max = engine.full_load_torque(M, OFF, w_ice)
    v_ref = max(v, V.controller.ecms_min_reference_speed_mps)

    def cost(ti, te):
        return ecms_cost(
            p,
            M,
            OFF,
            ti,
            te,
            w_ice,
            w_em,
            t_req * i1,
            i1,
            i2,
            v_ref,
            soc,
            t_prev,
            2.0,
            t_ice_max,
            t_em_max,
            t_em_prev,
        )

    best = cost(t_ice, t_em)
    ratio = 2.8 * i2 / i1
    for te in np.linspace(-t_em_max, t_em_max, V.controller.em_candidates):
        rem = min(max(t_req - te * ratio, 0.0), t_ice_max)
        for ti in (rem, min(max(t_prev, 0.0), t_ice_max), 0.0):
            if 0.0 < ti < 5.0:
                continue
            assert best <= cost(ti, te) * (1 + 1e-9) + 1e-6
    assert 0.0 <= t_ice <= t_ice_max + 1e-9
    assert abs(t_em) <= t_em_max + 1e-9


def test_stale_jit_cache_is_purged_when_the_fingerprint_changes():
    from pathlib import Path

    import driveoff_sim._jitcache as jc

    stamp = Path(jc.__file__).resolve().parent / "__pycache__" / "driveoff_kernels.layout"
    jc.purge_stale_cache()
    good = stamp.read_text(encoding="utf-8")
    assert jc.purge_stale_cache() is False  # unchanged sources: nothing to do
    stamp.write_text("stale", encoding="utf-8")
    jc.purge_stale_cache()
    assert stamp.read_text(encoding="utf-8") == good
