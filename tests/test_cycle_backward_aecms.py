"""Backward model (4.37-4.41, 4.52) and extended (A-)ECMS building blocks (4.42-4.51)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from driveoff_sim import aecms, backward, cycle_sim, cycles


def test_time_of_arrival_closed_form():
    # vehicle 1 m/s slower, 2 m behind: uniform acceleration closing both in t = 2d/dv... Eq 4.38: dv^2/d
    assert backward.time_of_arrival_accel(1.0, 2.0, 1e-3, 5.0) == pytest.approx(0.5)
    assert backward.time_of_arrival_accel(1.0, 1e-6, 1e-3, 5.0) == 0.0
    assert backward.time_of_arrival_accel(3.0, 0.1, 1e-3, 2.0) == 2.0


def test_pi_and_control_accel():
    assert backward.pi_accel(0.5, 2.0, 0.8, 0.1) == pytest.approx(0.6)
    a, filt = backward.control_accel(1.0, 0.5, 2.0, 0.0, 0.1, 0.8, 0.1, 0.0, 1e-3, 5.0)
    assert a == pytest.approx(1.0 + 0.125 + 0.6)
    # PT1 filter: one step of dt with tau gives 1 - exp(-dt/tau) of the correction
    a2, filt2 = backward.control_accel(1.0, 0.5, 2.0, 0.0, 0.1, 0.8, 0.1, 0.5, 1e-3, 5.0)
    assert filt2 == pytest.approx(0.725 * (1 - math.exp(-0.2)))


def test_wheel_torque_request_inverse_model():
    m, r = 1620.0, 0.31
    t = backward.wheel_torque_request(0.5, 20.0, 0.0, m, m, r, 0.012, 1.25, 1.6, 0.39)
    f = m * 0.5 + 0.012 * m * 9.81 + 0.5 * 1.25 * 1.6 * 0.39 * 400
    assert t == pytest.approx(r * f)
    # grade adds m g sin
    t2 = backward.wheel_torque_request(0.0, 0.0, math.atan(0.05), m, m, r, 0.0, 1.25, 1.6, 0.39)
    assert t2 == pytest.approx(r * m * 9.81 * math.sin(math.atan(0.05)))


def test_dv_aca_closed_form():
    t = np.linspace(0, 10, 101)
    assert backward.dv_aca(t, np.ones_like(t), np.zeros_like(t)) == pytest.approx(1.0)
    # triangle error 0..1 over 10 s -> mean 0.5
    assert backward.dv_aca(t, t / 10, np.zeros_like(t)) == pytest.approx(0.5)


def test_desired_speed_accel_is_segment_slope():
    ts = np.array([0.0, 1.0, 2.0])
    vs = np.array([0.0, 2.0, 3.0])
    assert backward.desired_speed_accel(ts, vs, 0.5) == pytest.approx((1.0, 2.0))
    assert backward.desired_speed_accel(ts, vs, 1.5) == pytest.approx((2.5, 1.0))


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.99, 0.99).filter(lambda z: abs(z) > 1e-3), st.sampled_from([1.0, 3.0, 5.0]))
def test_penalty_orders_cost_around_target(z, a_p):
    soc = 0.5 + z * 0.3
    p = aecms.penalty(soc, 0.5, 0.2, 0.8, a_p)
    assert p == pytest.approx(1.0 - math.copysign(abs(z) ** a_p, z), abs=1e-9)
    assert (p < 1.0) if z > 0 else (p > 1.0)


def test_equivalence_factor_pi():
    assert aecms.equivalence_factor(2.5, 10.0, 0.5, 0.01, 0.2) == pytest.approx(2.5 + 0.1 + 0.1)


def test_c1_cost_direction_of_efficiency():
    assert aecms.c1_cost(1.0, 43e3, 1.0, 2.0, 1000.0, 0.9, 0.98) == pytest.approx(
        43e3 + 2 * 1000 / 0.882
    )
    assert aecms.c1_cost(0.0, 43e3, 1.0, 2.0, -1000.0, 0.9, 0.98) == pytest.approx(
        -2 * 1000 * 0.882
    )


@settings(max_examples=60, deadline=None)
@given(st.floats(-3000.0, 3000.0), st.floats(44.0, 52.0), st.floats(0.0, 0.05))
def test_battery_current_solves_terminal_power(p_dc, ocv, r):
    i = aecms.battery_current(p_dc, ocv, r, 0.98)
    p_t = p_dc / 0.98 if p_dc >= 0 else p_dc * 0.98
    assert i * (ocv - r * i) == pytest.approx(p_t, rel=1e-9, abs=1e-6)


@pytest.fixture(scope="module")
def veh():
    from driveoff_sim.maps import build_maps
    from driveoff_sim.params import default_vehicle, pack_params

    v = default_vehicle()
    ms = build_maps(v)
    return pack_params(v), ms.maps, ms.moff


I3 = 5.402
I_EM2 = 10.1 * 2.8


def _split(veh, t_req, soc=0.5, lam=2.5, em=True, w_ice=200.0, w_em=600.0, t_prev=0.0):
    p, maps, moff = veh
    return aecms.select_split(
        t_req, 10.0, I3, I_EM2, w_ice, w_em, soc, lam, t_prev, em, True, p, maps, moff, 41
    )


def _wheel(t, i):
    return 0.95 * i * t if t >= 0 else i * t / 0.95


@pytest.mark.parametrize("t_req", [-800.0, -50.0, 0.0, 150.0, 600.0])
def test_split_meets_wheel_torque(veh, t_req):
    t_ice, t_em, brake, _ = _split(veh, t_req)
    assert _wheel(t_ice, I3) + _wheel(t_em, I_EM2) + brake == pytest.approx(t_req, abs=1e-6)
    assert abs(t_em) <= 25.3 + 1e-9 and brake <= 0.0


def test_split_conventional_uses_no_em_and_regen_when_braking(veh):
    from driveoff_sim.maps import M_DRAG, interp1

    p, maps, moff = veh
    assert _split(veh, 300.0, em=False)[1] == 0.0
    t_ice, t_em, brake, _ = _split(veh, -900.0)
    assert t_em < -20.0  # recuperation close to the limit
    assert t_ice == pytest.approx(interp1(maps, moff[M_DRAG], 200.0))  # overrun: fuel cut at drag
    assert brake < 0.0


def test_split_soc_and_lambda_move_em_torque(veh):
    low = _split(veh, 150.0, soc=0.36)[1]
    high = _split(veh, 150.0, soc=0.64)[1]
    assert high > low  # more discharge when the SOC is above the target
    cheap = _split(veh, 150.0, lam=0.5)[1]
    dear = _split(veh, 150.0, lam=8.0)[1]
    assert cheap > dear


@pytest.mark.parametrize("t_req", [50.0, 150.0, 300.0, 600.0])
def test_split_em_torque_is_monotone_in_soc_and_lambda(veh, t_req):
    """The EM torque never falls as the SOC rises and never rises as λ rises."""
    by_soc = [_split(veh, t_req, soc=s)[1] for s in np.linspace(0.32, 0.68, 10)]
    by_lam = [_split(veh, t_req, lam=lam)[1] for lam in np.linspace(0.5, 8.0, 10)]
    assert (np.diff(by_soc) >= -1e-9).all()
    assert (np.diff(by_lam) <= 1e-9).all()


@pytest.mark.parametrize("lam", [2.5, 8.0])
def test_split_picks_the_minimum_of_an_independent_cost_scan(veh, lam):
    """Brute-force the cost of Eq. 4.47 on a fine EM grid in Python: the kernel's choice is no
    worse. The spinning motor's no-load loss belongs to every candidate, "EM idle" included
    (it is booked at zero torque too); the kernel left it out of the idle candidate, which
    biased the EMS against small motor torques."""
    from driveoff_sim.maps import M_DRAG, M_EM_LOSS, M_EM_TMAX, M_FUEL, M_OCV, interp1, interp2

    p, maps, moff = veh
    t_req, soc, w_ice, w_em = 250.0, 0.5, 200.0, 600.0
    t_ice_k, t_em_k, _, cost_k = _split(veh, t_req, soc=soc, lam=lam)
    pen = aecms.penalty(soc, 0.5, 0.3, 0.7, 3.0)

    t_drag = interp1(maps, moff[M_DRAG], w_ice)

    def cost(t_em):
        rest = t_req - _wheel(t_em, I_EM2)
        t_ice = rest / (0.95 * I3) if rest >= 0 else rest * 0.95 / I3
        fuel = 0.0
        if t_ice < t_drag:
            t_ice = t_drag  # overrun: fuel cut, the brake takes the rest
        else:
            fuel = interp2(maps, moff[M_FUEL], w_ice, t_ice)
        pdc = t_em * w_em + interp2(maps, moff[M_EM_LOSS], w_em, abs(t_em))
        e = pdc / 0.98 if pdc >= 0 else pdc * 0.98
        return fuel * 43000.0 + pen * lam * e + 0.5 * abs(t_ice) * w_ice

    t_hi = interp1(maps, moff[M_EM_TMAX], w_em)  # 15 kW / 600 rad/s = 25 N m
    assert t_hi == pytest.approx(25.0, abs=0.01)
    scan = min(cost(t) for t in np.linspace(-t_hi, t_hi, 41))
    assert interp1(maps, moff[M_OCV], 0.5) > 40.0
    # the exact candidate: the motor meets the request with the engine fuel-cut at drag
    rest_em = t_req - _wheel(t_drag, I3)
    t_exact = rest_em / (0.95 * I_EM2) if rest_em >= 0 else rest_em * 0.95 / I_EM2
    exact = np.inf
    if abs(t_exact) < t_hi:
        e_ex = t_exact * w_em + interp2(maps, moff[M_EM_LOSS], w_em, abs(t_exact))
        e_ex = e_ex / 0.98 if e_ex >= 0 else e_ex * 0.98
        exact = pen * lam * e_ex + 0.5 * abs(t_drag) * w_ice
    assert cost_k == pytest.approx(min(scan, cost(0.0), exact), rel=1e-9)
    # "EM idle" alone (one candidate): its cost carries the motor's no-load loss
    only_idle = aecms.select_split(
        t_req, 10.0, I3, I_EM2, w_ice, w_em, soc, lam, 0.0, True, True, p, maps, moff, 1
    )
    assert only_idle[1] == 0.0
    assert interp2(maps, moff[M_EM_LOSS], w_em, 0.0) > 100.0
    assert only_idle[3] == pytest.approx(cost(0.0), rel=1e-9)


@settings(max_examples=80, deadline=None)
@given(st.floats(-30, 30), st.floats(-500, 500), st.floats(0.01, 3.0))
def test_time_of_arrival_is_bounded_and_signed_like_the_distance(dv, d_vir, a_max):
    a = backward.time_of_arrival_accel(dv, d_vir, 0.05, a_max)
    assert abs(a) <= a_max + 1e-12
    if abs(d_vir) >= 0.05 and dv != 0.0:
        assert a == 0.0 or np.sign(a) == np.sign(d_vir)
        assert a == pytest.approx(float(np.clip(dv * dv / d_vir, -a_max, a_max)))


def _split_p5(veh, p5, t_em_prev, t_req=250.0, soc=0.5, lam=2.5):
    from driveoff_sim.params import P_P5

    p, maps, moff = veh
    p = p.copy()
    p[P_P5] = p5
    return aecms.select_split(
        t_req, 10.0, I3, I_EM2, 200.0, 600.0, soc, lam, 0.0, True, True, p, maps, moff, 41,
        -1.0, t_em_prev,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("t_req", "soc"), [(250.0, 0.5), (120.0, 0.6), (600.0, 0.4), (-300.0, 0.5)]
)
def test_em_change_cost_is_a_hysteresis(veh, t_req, soc):
    """C5 = p5 |T_EM - T_EM(t-1)| w_EM (our extension): the previous decision stays the
    decision (its C5 is zero), its cost is the plain cost plus C5, and a larger weight never
    moves the motor further from its last torque (for minimisers of f + g d with g1 < g2,
    (g2 - g1)(d2 - d1) <= 0); a large weight holds the last torque when it is a candidate."""
    t0, e0, _, c0 = _split_p5(veh, 0.0, 0.0, t_req, soc)
    assert _split_p5(veh, 0.5, e0, t_req, soc)[1] == pytest.approx(e0, abs=1e-12)
    for prev in (-25.0, 0.0, 12.5, 25.0):
        dist = [
            abs(_split_p5(veh, g, prev, t_req, soc)[1] - prev) for g in (0.0, 0.05, 0.2, 1.0, 5.0)
        ]
        assert (np.diff(dist) <= 1e-9).all(), (prev, dist)
        if prev == 0.0:
            assert dist[-1] == 0.0  # "EM idle" is always a candidate
    # the returned cost is the plain cost of the chosen pair plus its C5
    g, prev = 0.2, 25.0
    ti, te, _, c = _split_p5(veh, g, prev, t_req, soc)
    held = _split_p5(veh, 1e6, te, t_req, soc)  # te held: C5 = 0, the plain cost of te
    assert held[:2] == (ti, te)
    assert c == pytest.approx(held[3] + g * abs(te - prev) * 600.0, rel=1e-9)
    # with the weight off the previous torque does not matter
    assert _split_p5(veh, 0.0, 25.0, t_req, soc)[:2] == (t0, e0)


def test_exact_candidate_is_not_lost_to_rounding(veh):
    """The exact candidate puts the engine at its drag torque; rounding around t_ice_lo used
    to drop it (brake ~ -1e-13 counted as motoring against the brake) or fuel it at drag, so
    the chosen motor torque jumped by > 1 N m for request changes of 1e-9 N m (94 of 5000
    random operating points)."""
    from driveoff_sim.maps import M_DRAG, interp1

    p, maps, moff = veh
    rng = np.random.default_rng(1)
    jumps = 0
    for _ in range(600):
        w_ice = rng.uniform(90.0, 400.0)
        w_em = w_ice * I_EM2 / I3
        t_req = rng.uniform(0.0, 300.0)
        soc = rng.uniform(0.45, 0.65)
        t_lo = interp1(maps, moff[M_DRAG], w_ice)
        tem = [
            aecms.select_split(
                t_req + k * 1e-9, 10.0, I3, I_EM2, w_ice, w_em, soc, 2.2, t_lo, True, True,
                p, maps, moff, 41,
            )[1]
            for k in range(6)
        ]  # fmt: skip
        jumps += max(tem) - min(tem) > 1.0
    assert jumps == 0


def _split_overrun(veh, t_req, soc, lam, w_ice, overrun_charge):
    p, maps, moff = veh
    return aecms.select_split(
        t_req, 10.0, I3, I_EM2, w_ice, w_ice * I_EM2 / I3, soc, lam, 0.0, True, True,
        p, maps, moff, 41, -1.0, 0.0, overrun_charge,
    )  # fmt: skip


@settings(max_examples=150, deadline=None)
@given(
    t_req=st.floats(-900.0, -0.01),
    soc=st.floats(0.36, 0.64),
    lam=st.floats(0.5, 6.0),
    w_ice=st.floats(90.0, 500.0),
)
def test_no_engine_charging_while_the_driver_brakes(veh, t_req, soc, lam, w_ice):
    """With a braking request the coupled engine gives no positive torque (the default,
    ``overrun_charge=False``). The rule only removes candidates: where the plain cost's
    choice already obeys it, the choice is unchanged; otherwise the cost is not lower."""
    ti, te, br, c = _split_overrun(veh, t_req, soc, lam, w_ice, False)
    assert ti <= 0.0
    assert _wheel(ti, I3) + _wheel(te, I_EM2) + br == pytest.approx(t_req, abs=1e-6)
    free = _split_overrun(veh, t_req, soc, lam, w_ice, True)
    if free[0] <= 0.0:
        assert (ti, te, br, c) == free
    else:
        assert c >= free[3]


def test_the_plain_cost_charges_with_the_engine_in_overrun(veh):
    """Why the rule is there: at a high equivalence factor (λ = 5, charge worth more than
    fuel) and -60 N m asked at the wheel, the plain cost runs the engine at +71 N m and the
    motor generates at its limit; the rule fuel-cuts the engine's positive torque and
    leaves the recharge to recuperation."""
    free = _split_overrun(veh, -60.0, 0.45, 5.0, 200.0, True)
    ti, te, br, _ = _split_overrun(veh, -60.0, 0.45, 5.0, 200.0, False)
    assert free[0] > 50.0 and free[1] < -14.0
    assert -10.0 < ti <= 0.0 and -5.0 < te < 0.0 and br == 0.0


@settings(max_examples=150, deadline=None)
@given(
    t_req=st.floats(-900.0, 900.0),
    soc=st.floats(0.31, 0.69),
    lam=st.floats(0.5, 12.0),
    v=st.floats(0.5, 30.0),
)
def test_a_decoupled_motor_never_brakes_harder_than_asked(veh, t_req, soc, lam, v):
    """With the engine decoupled (clutch open, EM drive) a generating motor brakes the car:
    it may recuperate up to the braking request, never more, and never against a traction
    request (at λ = 3 λ0 = 6.6 the cost chose -1.9 N m with +50 N m asked, -19 N m at λ = 9).
    A braking request is met exactly, the friction brake taking what the motor does not."""
    p, maps, moff = veh
    w_em = v / 0.3 * I_EM2
    ti, te, br, _ = aecms.select_split(
        t_req, v, I3, I_EM2, 0.0, w_em, soc, lam, 0.0, True, False, p, maps, moff, 41
    )
    assert ti == 0.0
    assert _wheel(te, I_EM2) >= min(t_req, 0.0) - 1e-6
    if t_req <= 0.0:
        assert _wheel(te, I_EM2) + br == pytest.approx(t_req, abs=1e-6)


@settings(max_examples=60, deadline=None)
@example(soc=0.3005, t_req=300.0, h=0.5)  # motored 11.25 N m to 29.80 % without h_step
@example(soc=0.3005, t_req=150.0, h=0.5)
@example(soc=0.2995, t_req=0.0, h=0.5)  # the idle motor drained its no-load loss below 30 %
@example(soc=0.30001, t_req=100.0, h=0.5)  # ... and across the edge within the step
@given(
    soc=st.floats(0.295, 0.305) | st.floats(0.695, 0.705),
    t_req=st.floats(-900.0, 600.0),
    h=st.floats(0.01, 1.0),
)
def test_split_keeps_the_soc_window_over_the_step(veh, soc, t_req, h):
    """With the step length (h_step) no candidate whose battery current would take the SOC
    across the window's edge within the step is chosen (review: a 10 Wh battery fell from
    40.7 % to 17.5 % in one 0.5 s coarse step; the window was checked at the step's start).
    At the minimum that includes "EM idle": the motor generates its own no-load loss
    (zero torque drained it, 27.1 % for the 10 Wh battery)."""
    from driveoff_sim.battery import battery_current
    from driveoff_sim.maps import M_EM_LOSS, M_OCV, M_RBATT, interp1, interp2
    from driveoff_sim.params import P_BATT_TEMP_K, P_ETA_BATT, P_Q_BATT_AS, P_SOC_MAX, P_SOC_MIN

    p, maps, moff = veh
    w_em = 600.0
    t_ice, t_em, brake, _ = aecms.select_split(
        t_req, 10.0, I3, I_EM2, 200.0, w_em, soc, 2.5, 0.0, True, True, p, maps, moff, 41,
        -1.0, 0.0, False, h,
    )  # fmt: skip
    assert _wheel(t_ice, I3) + _wheel(t_em, I_EM2) + brake <= t_req + 1e-6  # no more than asked
    p_dc = t_em * w_em + interp2(maps, moff[M_EM_LOSS], w_em, abs(t_em))
    ocv = interp1(maps, moff[M_OCV], soc)
    r_b = interp2(maps, moff[M_RBATT], soc, p[P_BATT_TEMP_K])
    soc_end = soc - battery_current(p_dc, ocv, r_b, p[P_ETA_BATT]) * h / p[P_Q_BATT_AS]
    if p_dc > 0.0:
        assert soc_end >= p[P_SOC_MIN] - 1e-12
    else:
        assert soc_end <= p[P_SOC_MAX] + 1e-12


@pytest.mark.parametrize("w_em", [20.0, 50.0, 300.0, 600.0, 1000.0])
def test_loss_covering_torque_generates_the_motors_own_loss(veh, w_em):
    """At the SOC minimum the motor generates 1.05 x its loss: T w = -1.05 P_loss(w, T), so
    the DC power is -0.05 P_loss (a small charge). With the shipped loss model
    (a + k T^2 at low speed, a = 34 W, k = 1.5 W/N^2m^2) T w = 1.05 (a + k T^2) has a root
    only for w >= 2.1 sqrt(k a) = 15.0 rad/s: below it the torque stays at 0."""
    from driveoff_sim.motor import LOSS_COVER_FACTOR, em_dc_power, em_loss, em_torque_limit
    from driveoff_sim.motor import loss_covering_torque as cover

    p, maps, moff = veh
    t = cover(maps, moff, w_em, em_torque_limit(maps, moff, w_em))
    loss = em_loss(maps, moff, w_em, t)
    assert t < 0.0
    assert t * w_em == pytest.approx(-LOSS_COVER_FACTOR * loss, rel=1e-6)
    assert em_dc_power(maps, moff, w_em, t) == pytest.approx(-0.05 * loss, rel=1e-4)
    assert cover(maps, moff, -w_em, 25.0) == pytest.approx(-t)  # generating: opposite sign
    assert cover(maps, moff, 9.9, 25.0) == 0.0
    assert cover(maps, moff, 14.0, 25.0) == 0.0 and cover(maps, moff, 16.5, 25.0) < 0.0
    assert cover(maps, moff, w_em, 1e-3) == 0.0  # beyond the torque limit: none


@settings(max_examples=80, deadline=None)
@given(soc=st.floats(0.25, 0.3), t_req=st.floats(-900.0, 600.0), v=st.floats(0.5, 25.0))
def test_at_the_soc_minimum_the_split_never_discharges(veh, soc, t_req, v):
    """Coupled, at or below the window's minimum the chosen split draws no battery power,
    "EM idle" included. Decoupled with traction asked, where the motor may not motor
    there is no split (the cost is INFEASIBLE_COST, so the engine couples: the car stood
    decoupled with no traction for up to the 2 s mode dwell, review)."""
    from driveoff_sim.maps import M_EM_LOSS, interp2

    p, maps, moff = veh
    w_em = v / 0.3 * I_EM2
    if w_em > 1000.0:
        return
    for coupled in (True, False):
        w_ice = v / 0.3 * I3 if coupled else 0.0
        t_ice, t_em, brake, cost = aecms.select_split(
            t_req, v, I3, I_EM2, w_ice, w_em, soc, 2.5, 0.0, True, coupled, p, maps, moff, 41,
            -1.0, 0.0, False, 0.5,
        )  # fmt: skip
        if not coupled and t_req > 0.0:
            assert cost == aecms.INFEASIBLE_COST
            continue
        p_dc = t_em * w_em + interp2(maps, moff[M_EM_LOSS], w_em, abs(t_em))
        if coupled or _wheel(aecms_cover(maps, moff, w_em), I_EM2) >= min(t_req, 0.0):
            assert p_dc <= 0.0


def aecms_cover(maps, moff, w_em):
    from driveoff_sim.motor import em_torque_limit, loss_covering_torque

    return loss_covering_torque(maps, moff, w_em, em_torque_limit(maps, moff, w_em))


def test_the_soc_penalty_never_makes_a_charge_cost_inside_the_window():
    """Eq. 4.43 with the A-ECMS reference below the window's middle went negative inside
    the window (target 40 %, SOC 62.8 %: p = -0.48), so a charge cost more than none."""
    assert aecms.penalty(0.628, 0.40, 0.30, 0.70, 3.0) == 0.0
    assert aecms.penalty(0.55, 0.40, 0.30, 0.70, 3.0) == pytest.approx(1.0 - 0.75**3)
    assert aecms.penalty(0.50, 0.50, 0.30, 0.70, 3.0) == 1.0
    assert aecms.penalty(0.30, 0.50, 0.30, 0.70, 3.0) == pytest.approx(2.0)
    # the drive-off controller's copy too (a [controller] target_soc_pct of 35 % is allowed)
    from driveoff_sim.controller import soc_penalty

    assert soc_penalty(0.65, 0.35, 0.30, 0.70, 3.0) == 0.0
    assert soc_penalty(0.55, 0.40, 0.30, 0.70, 3.0) == pytest.approx(1.0 - 0.75**3)


def test_a_long_descent_is_recuperated_up_to_the_window_s_maximum():
    """Physics review: on 5 km at -8 % the A-ECMS stopped recuperating at 62.7 % SOC (the
    70 % maximum not reached) and the friction brake took 3.92 MJ, 69 kJ more than with the
    plain ECMS, which fills the battery to 70 %."""
    t = np.arange(0.0, 331.0)
    v = np.interp(t, [0, 5, 20, 320, 330], [0, 0, 60, 60, 0]) / 3.6
    c = cycles.cycle_from_arrays("descent", t, v, np.full_like(t, -8.0))
    a = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(strategy="a-ecms"))
    e = cycle_sim.simulate(c, options=cycle_sim.CycleOptions(strategy="ecms"))
    assert a.summary["soc_max_pct"] > 69.9
    brake_a, brake_e = a.energy["friction_brake_J"], e.energy["friction_brake_J"]
    assert brake_a == pytest.approx(brake_e, rel=0.005)
