"""Fast tests of the pure core that mutation testing asked for (bench/mutation.py core):
NPFG against a reference written here from Stastny & Siegwart's formulas in vector form (the
air reference solved as a quadratic in the ground speed along the bearing, not the product's
along/cross split), turn-arc corners against their tangency conditions, the feasibility
checks against their closed forms. Milliseconds each."""

import math
import random

import numpy as np
import pytest
from test_laws_oracle import l1_loiter_reference, l1_waypoint_reference

from companion.core import laws
from companion.core.guidance import BankLimits, bank_command, guidance_update
from companion.core.laws import (
    AirData,
    L1Law,
    LawOutput,
    LinearLaw,
    LqrLaw,
    NpfgLaw,
    PaperLqrLaw,
    air_data,
    bearing_feasibility,
    bounded_feedback,
    circle_need_accel,
    curvature_feedforward,
    ground_speed_along,
    into_wind_accel,
    lqr_gains,
    npfg_air_reference,
    npfg_bearing,
)
from companion.core.path import (
    TURN_LEAD_S,
    Line,
    Mission,
    Orbit,
    PathError,
    corner,
    fillet_radius_m,
    leg_complete,
    line_error,
    min_turn_radius_m,
    mission_feasibility,
    orbit_bank_need_rad,
    orbit_error,
    track_mission,
)
from companion.core.xp import NUMPY

G = 9.80665


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _feas(w, bearing, va: float, buf: float) -> float:
    """The paper's feasibility: sin^2(pi/2 clip((V_a - w_x)/buf, 0, 1)), w_x the wind
    across the bearing, or all of it when it has a part against the bearing."""
    wx = np.linalg.norm(w) if np.dot(w, bearing) < 0.0 else abs(_cross(w, bearing))
    x = min(max((va - wx) / buf, 0.0), 1.0)
    return math.sin(0.5 * math.pi * x) ** 2


def _air_ref(b, w, va: float):
    """Air velocity of norm V_a whose ground velocity (air + wind) lies along +b: s b - w with
    |s b - w| = V_a, s = w.b + sqrt((w.b)^2 - |w|^2 + V_a^2) (the larger root); where no s >= 0
    solves it, V_a along sqrt(|w|^2 - V_a^2) b - w (into the wind, toward the bearing)."""
    wb = float(np.dot(w, b))
    ww = float(np.dot(w, w))
    disc = wb * wb - ww + va * va
    s = wb + math.sqrt(disc) if disc > 0.0 else -1.0
    if s > 0.0 and (wb > 0.0 or ww < va * va):
        return s * b - w
    d = math.sqrt(max(ww - va * va, 0.0)) * b - w
    n = float(np.linalg.norm(d))
    return -w if n < 1e-9 else d / n * va


def npfg_reference(law: NpfgLaw, err: PathError) -> float:
    chi_p = err.path_course_rad
    chi = chi_p + err.course_error_rad
    vg = err.ground_speed_m_s
    w = np.array([err.wind_n_m_s, err.wind_e_m_s])
    air = vg * np.array([math.cos(chi), math.sin(chi)]) - w
    va = max(float(np.linalg.norm(air)), 0.1)
    period = max(law.period_s, law.period_safety * math.pi * law.roll_tau_s / law.damping)
    k_p = 4.0 * math.pi * law.damping / period
    tz = period * law.damping
    bound = vg * tz if vg > 1.0 else 0.5 * tz * (vg * vg + 1.0)
    lam = 0.5 * math.pi * (min(abs(err.ys_m) / bound, 1.0) - 1.0) ** 2
    t = np.array([math.cos(chi_p), math.sin(chi_p)])
    right = np.array([-t[1], t[0]])
    to_path = -right if err.ys_m >= 0.0 else right
    b = math.cos(lam) * to_path + math.sin(lam) * t
    ref = _air_ref(b, w, va)
    if np.dot(air, ref) < 0.0:
        a = k_p * (va if _cross(air, ref) >= 0.0 else -va)
    else:
        a = k_p * _cross(air, ref) / max(float(np.linalg.norm(ref)), 1e-6)
    kappa = err.curvature_1_m
    if kappa != 0.0:
        here = kappa / max(1.0 - kappa * err.ys_m, 0.5 * abs(kappa))
        w_t, w_n = float(np.dot(w, t)), _cross(w, t)
        ratio = 1.0 + w_t / max(math.sqrt(max(va * va - w_n * w_n, 0.0)), 1e-6)
        v_t = max(vg * math.cos(err.course_error_rad), 0.0)
        buf = law.airspeed_buffer_m_s
        a += (_feas(w, b, va, buf) * _feas(w, t, va, buf) * math.sin(lam) ** 2 * va * ratio
              * here * v_t)
    return a


def _random_errors(n: int, seed: int):
    rng = random.Random(seed)
    for _ in range(n):
        ys = rng.choice([rng.uniform(-300, 300), rng.uniform(-20, 20), 0.0])
        vg = rng.choice([rng.uniform(0.0, 35.0), rng.uniform(0.0, 2.0)])
        w = rng.choice([0.0, rng.uniform(0.0, 10.0), rng.uniform(10.0, 30.0)])
        wd = rng.uniform(-math.pi, math.pi)
        kappa = rng.choice([0.0, 1.0 / rng.uniform(30, 400), -1.0 / rng.uniform(30, 400)])
        yield PathError(ys, 0.0, rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi),
                        kappa, vg, 0.0, 0.0, 0, w * math.cos(wd), w * math.sin(wd))


@pytest.mark.parametrize("law", [NpfgLaw(), NpfgLaw(period_s=3.0, damping=0.5,
                                                     airspeed_buffer_m_s=4.0)])
def test_npfg_matches_the_reference_everywhere(law) -> None:
    for err in _random_errors(400, 12):
        want = npfg_reference(law, err)
        got = law.step(err, 0.0, 0.04)
        assert got.accel_m_s2 == pytest.approx(want, rel=1e-9, abs=1e-9), err
        assert got.memory == 0.0 and math.isnan(got.q1)


def test_npfg_closed_forms() -> None:
    law = NpfgLaw()  # T 10 s, zeta 0.7: k_p = 4 pi 0.7 / 10
    k_p = 0.28 * math.pi
    # on a north line, flying north: no demand; flying east (90 deg off): k_p V (v x ref)/V
    on = law.step(PathError(0.0, 0, 0.0, 0.0, 0.0, 20.0, 0, 0, 0), 0.0, 0.04)
    assert on.accel_m_s2 == pytest.approx(0.0, abs=1e-12)
    east = law.step(PathError(0.0, 0, 0.0, math.pi / 2, 0.0, 20.0, 0, 0, 0), 0.0, 0.04)
    assert east.accel_m_s2 == pytest.approx(-k_p * 20.0)
    # flying nearly south on it (the reference, north, behind): the full k_p V_a, toward
    # the side the reference is on
    back = law.step(PathError(0.0, 0, 0.0, math.pi - 0.1, 0.0, 20.0, 0, 0, 0), 0.0, 0.04)
    assert back.accel_m_s2 == pytest.approx(-k_p * 20.0)
    back = law.step(PathError(0.0, 0, 0.0, -math.pi + 0.1, 0.0, 20.0, 0, 0, 0), 0.0, 0.04)
    assert back.accel_m_s2 == pytest.approx(k_p * 20.0)
    # on a clockwise orbit, along it, still air: the feed-forward V^2 / R (proximity 1)
    orb = law.step(PathError(0.0, 0, 0.0, 0.0, 0.01, 20.0, 0, 100.0, 0), 0.0, 0.04)
    assert orb.accel_m_s2 == pytest.approx(400.0 * 0.01)
    # a short period is raised to 1.5 pi tau / zeta
    slow = NpfgLaw(period_s=1.0, roll_tau_s=0.5, damping=0.7)
    p = 1.5 * math.pi * 0.5 / 0.7
    east = slow.step(PathError(0.0, 0, 0.0, math.pi / 2, 0.0, 20.0, 0, 0, 0), 0.0, 0.04)
    assert east.accel_m_s2 == pytest.approx(-4.0 * math.pi * 0.7 / p * 20.0)


def test_npfg_bearing_closed_forms() -> None:
    for ys, vg, tz in [(3.0, 20.0, 7.0), (-50.0, 20.0, 7.0), (0.3, 0.5, 7.0), (2.0, 1.0, 4.0),
                       (-1e4, 15.0, 7.0), (0.0, 0.0, 7.0)]:
        g = npfg_bearing(ys, 0.3, vg, tz)
        bound = vg * tz if vg > 1.0 else 0.5 * tz * (vg * vg + 1.0)
        lam = 0.5 * math.pi * (min(abs(ys) / bound, 1.0) - 1.0) ** 2
        assert g.bound_m == pytest.approx(bound) and g.look_ahead_rad == pytest.approx(lam)
        assert g.proximity == pytest.approx(math.sin(lam) ** 2)
        # the bearing: lam from straight at the path toward the tangent (course 0.3)
        t = (math.cos(0.3), math.sin(0.3))
        n = (t[1], -t[0]) if ys >= 0.0 else (-t[1], t[0])  # left normal when right of path
        assert g.bearing_n == pytest.approx(math.cos(lam) * n[0] + math.sin(lam) * t[0])
        assert g.bearing_e == pytest.approx(math.cos(lam) * n[1] + math.sin(lam) * t[1])


def test_air_reference_against_the_quadratic() -> None:
    rng = random.Random(7)
    for _ in range(300):
        th = rng.uniform(-math.pi, math.pi)
        b = np.array([math.cos(th), math.sin(th)])
        va = rng.uniform(0.0, 25.0)
        w = rng.uniform(0.0, 30.0) * np.array(
            [math.cos(d := rng.uniform(-math.pi, math.pi)), math.sin(d)])
        rn, re = npfg_air_reference(b[0], b[1], w[0], w[1], va, float(np.linalg.norm(w)))
        want = _air_ref(b, w, va)
        assert (rn, re) == pytest.approx((want[0], want[1]), rel=1e-9, abs=1e-9)
    # no airspeed, wind along the bearing: nothing to point, -wind
    assert npfg_air_reference(1.0, 0.0, 5.0, 0.0, 0.0, 5.0) == (-5.0, -0.0)


def test_bearing_feasibility_closed_forms() -> None:
    rng = random.Random(3)
    for _ in range(300):
        wc, wd = rng.uniform(-25, 25), rng.uniform(-25, 25)
        va, buf = rng.uniform(0, 25), rng.uniform(0.5, 5)
        w = math.hypot(wc, wd)
        wx = w if wd < 0.0 else abs(wc)
        x = min(max((va - wx) / buf, 0.0), 1.0)
        assert bearing_feasibility(wc, wd, va, w, buf) == pytest.approx(
            math.sin(0.5 * math.pi * x) ** 2, abs=1e-12)
    assert bearing_feasibility(3.0, 0.0, 5.0, 4.0, 1.5) == 1.0  # w.b = 0: the cross part


def _tangency(a: Line, b: Line, c) -> None:
    """The arc is tangent to both legs at distance tangent_m from the shared waypoint."""
    la, lb = a.length_m, b.length_m
    ta = ((a.n2_m - a.n1_m) / la, (a.e2_m - a.e1_m) / la)
    tb = ((b.n2_m - b.n1_m) / lb, (b.e2_m - b.e1_m) / lb)
    for t, sign in ((ta, -1.0), (tb, 1.0)):
        pn, pe = a.n2_m + sign * c.tangent_m * t[0], a.e2_m + sign * c.tangent_m * t[1]
        rn, re = pn - c.centre_n_m, pe - c.centre_e_m
        assert math.hypot(rn, re) == pytest.approx(c.radius_m, rel=1e-9)
        assert rn * t[0] + re * t[1] == pytest.approx(0.0, abs=1e-6 * c.radius_m)
    # the centre on the inside of the turn: right of leg a for a right turn
    side = _cross(ta, (c.centre_n_m - a.n2_m, c.centre_e_m - a.e2_m))
    assert (side > 0.0) == (c.angle_rad > 0.0)
    assert (c.bis_n, c.bis_e) == pytest.approx((ta[0] + tb[0], ta[1] + tb[1]))
    assert c.angle_rad == pytest.approx(math.atan2(_cross(ta, tb), ta[0] * tb[0] + ta[1] * tb[1]))


def test_corners_are_tangent_arcs() -> None:
    rng = random.Random(5)
    for _ in range(200):
        p0 = (rng.uniform(-500, 500), rng.uniform(-500, 500))
        p1 = (rng.uniform(-500, 500), rng.uniform(-500, 500))
        p2 = (rng.uniform(-500, 500), rng.uniform(-500, 500))
        a, b = Line(*p0, *p1), Line(*p1, *p2)
        r = rng.uniform(5, 300)
        c = corner(a, b, r)
        if c is None:
            continue
        if abs(c.angle_rad) <= math.radians(175):
            _tangency(a, b, c)
        half = math.tan(0.5 * min(abs(c.angle_rad), math.radians(175)))
        assert c.tangent_m == pytest.approx(min(r * half, 0.5 * a.length_m, 0.5 * b.length_m))
        assert c.radius_m == pytest.approx(c.tangent_m / half)


def test_corner_edges() -> None:
    a = Line(0.0, 0.0, 100.0, 0.0)
    assert corner(a, Line(100.0, 0.0, 200.0, 0.0), 50.0) is None  # straight on
    assert corner(a, Line(100.0, 0.0, 200.0, 100.0 * math.tan(math.radians(1.5))), 50.0)
    left = corner(a, Line(100.0, 0.0, 100.0, -100.0), 50.0)  # a left turn: centre west
    assert left.angle_rad == pytest.approx(-math.pi / 2)
    assert (left.centre_n_m, left.centre_e_m) == pytest.approx((50.0, -50.0))
    right = corner(a, Line(100.0, 0.0, 100.0, 100.0), 50.0)
    assert (right.centre_n_m, right.centre_e_m) == pytest.approx((50.0, 50.0))
    # legs of exactly 1 m are legs; shorter ones are not
    assert corner(Line(0.0, 0.0, 1.0, 0.0), Line(1.0, 0.0, 1.0, 1.0), 50.0) is not None
    assert corner(Line(0.0, 0.0, 0.99, 0.0), Line(0.99, 0.0, 0.99, 5.0), 50.0) is None
    assert corner(Line(0.0, 0.0, 5.0, 0.0), Line(5.0, 0.0, 5.0, 0.99), 50.0) is None
    # the waypoints must meet within 1 mm
    assert corner(Line(0.0, 0.0, 0.0, 100.0), Line(0.001, 100.0, 100.0, 100.0), 50.0)
    assert corner(Line(0.0, 0.0, 0.0, 100.0), Line(0.0011, 100.0, 100.0, 100.0), 50.0) is None
    assert corner(a, Line(100.0, 0.0, 100.0, 100.0), 0.0).radius_m == 0.0
    # a reversal is filleted as 175 deg
    back = corner(a, Line(100.0, 0.0, 0.0, 0.0), 50.0)
    assert back.tangent_m == pytest.approx(50.0)  # half the leg: R tan(87.5 deg) is more
    assert back.radius_m == pytest.approx(50.0 / math.tan(math.radians(87.5)))


def test_track_mission_flies_the_fillet_arc() -> None:
    a, b = Line(0.0, 0.0, 1000.0, 0.0), Line(1000.0, 0.0, 1000.0, -1000.0)  # a left turn
    m = Mission((a, b))
    r = 100.0  # tangent points (900, 0) and (1000, -100), centre (900, -100)
    # before the lead: the leg itself
    err = track_mission(m, 0, 880.0, 2.0, 20.0, 0.0, r)
    assert err.curvature_1_m == 0.0 and err.ys_m == pytest.approx(2.0)
    # within the lead (0.6 s x 20 m/s = 12 m) before the tangent point: the arc's curvature
    err = track_mission(m, 0, 890.0, 2.0, 20.0, 0.0, r)
    assert err.curvature_1_m == pytest.approx(-1.0 / r) and err.ys_m == pytest.approx(2.0)
    # on the arc, 45 deg round: counter-clockwise orbit error, ys = d - R
    pn, pe = 900.0 + 105.0 * math.sin(math.pi / 4), -100.0 + 105.0 * math.cos(math.pi / 4)
    err = track_mission(m, 0, pn - 1.0, pe + 1.0, 14.0, -14.0, r)
    d = math.hypot(pn - 1.0 - 900.0, pe + 1.0 + 100.0)
    assert err.leg_index == 0 and err.ys_m == pytest.approx(d - r)
    assert err.curvature_1_m == pytest.approx(-1.0 / r)
    err = track_mission(m, 0, pn + 1.0, pe - 1.0, 14.0, -14.0, r)  # past the bisector
    assert err.leg_index == 1 and err.curvature_1_m == pytest.approx(-1.0 / r)
    # on leg 1 still before the tangent point (1000, -100), within the lead of it: the arc's
    # error without its curvature; further back, with it
    err = track_mission(m, 1, 1001.0, -95.0, 0.0, -20.0, r)
    assert err.leg_index == 1 and err.curvature_1_m == 0.0
    assert err.ys_m == pytest.approx(math.hypot(101.0, 5.0) - r)
    err = track_mission(m, 1, 1001.0, -80.0, 0.0, -20.0, r)
    assert err.curvature_1_m == pytest.approx(-1.0 / r)
    assert err.ys_m == pytest.approx(math.hypot(101.0, 20.0) - r)
    err = track_mission(m, 1, 1001.0, -120.0, 0.0, -20.0, r)  # beyond: the leg
    assert err.ys_m == pytest.approx(1.0) and err.curvature_1_m == 0.0
    # an acceptance radius ends the leg early even with fillets
    m2 = Mission((Line(0.0, 0.0, 1000.0, 0.0, 30.0), b))
    assert track_mission(m2, 0, 975.0, 0.0, 20.0, 0.0, r).leg_index == 1
    assert track_mission(m, 0, 975.0, 0.0, 20.0, 0.0, r).leg_index == 0


def test_turn_radii_are_the_closed_forms() -> None:
    lim = math.radians(30.0)
    assert min_turn_radius_m(20.0, lim) == pytest.approx(400.0 / (G * math.tan(lim)))
    assert fillet_radius_m(20.0, 5.0, lim) == pytest.approx(625.0 / (0.8 * G * math.tan(lim)))
    assert fillet_radius_m(20.0, -5.0, lim, 0.5) == pytest.approx(400.0 / (0.5 * G
                                                                         * math.tan(lim)))
    assert orbit_bank_need_rad(100.0, 20.0, 5.0) == pytest.approx(math.atan(625.0 / (G * 100)))


def test_feasibility_reasons_carry_the_numbers() -> None:
    lim = math.radians(35.0)
    orbit = Mission((Line(0, 0, 10, 0), Orbit(0.0, 0.0, 80.0, False)))
    need = math.degrees(math.atan(30.0**2 / (G * 80.0)))
    bad = mission_feasibility(orbit, 25.0, 5.0, lim)
    assert bad == ((1, f"orbit R 80 m needs {need:.0f} deg of bank downwind (limit 35 deg) "
                       "at 25.0 m/s in 5.0 m/s wind"),)
    assert mission_feasibility(orbit, 25.0, 25.0, lim)[0] == (
        -1, "wind 25.0 m/s is not below the airspeed 25.0 m/s: no track can be held upwind")
    assert len(mission_feasibility(orbit, 25.0, 24.9, lim)) == 1  # the orbit only
    legs = Mission((Line(0, 0, 1000, 0), Line(1000, 0, 1000, 40), Line(1000, 40, 0, 40)))
    arc = 20.0  # half the 40 m leg
    need = math.degrees(math.atan(18.0**2 / (G * arc)))
    bad = mission_feasibility(legs, 18.0, 0.0, lim, 100.0)
    assert bad[0] == (0, f"turn of +90 deg after leg 0: legs too short for a 100 m arc; the "
                         f"20 m arc needs {need:.0f} deg of bank (limit 35 deg)")
    assert [b.segment for b in bad] == [0, 1]
    assert mission_feasibility(legs, 18.0, 0.0, lim, 20.0) == ()  # the arc fits: no shrink
    assert mission_feasibility(legs, 18.0, 0.0, lim) == ()  # no fillets: no turn checked
    assert mission_feasibility(legs, 5.0, 0.0, lim, 100.0) == ()  # slow enough for 20 m


def test_air_data_is_the_wind_triangle() -> None:
    rng = random.Random(11)
    for _ in range(300):
        chi_p, e = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        vg = rng.choice([rng.uniform(0.5, 35.0), 0.0])
        w = rng.uniform(0.0, 20.0) * np.array(
            [math.cos(d := rng.uniform(-math.pi, math.pi)), math.sin(d)])
        ys = rng.choice([rng.uniform(-50, 50), 0.0])
        err = PathError(ys, 0.0, chi_p, e, 0.0, vg, 0.0, 0.0, 0, w[0], w[1])
        air = air_data(err)
        gnd = vg * np.array([math.cos(chi_p + e), math.sin(chi_p + e)])
        va = gnd - w
        assert (air.air_n_m_s, air.air_e_m_s) == pytest.approx((va[0], va[1]), abs=1e-9)
        assert air.airspeed_m_s == pytest.approx(np.linalg.norm(va))
        assert air.wind_m_s == pytest.approx(np.linalg.norm(w))
        # crab = course - heading: the signed angle from the air velocity to the ground one
        crab = math.atan2(_cross(va, gnd), float(np.dot(va, gnd))) if vg > 0.0 else 0.0
        assert air.crab_rad == pytest.approx(crab, abs=1e-9)
        right = np.array([-math.sin(chi_p), math.cos(chi_p)])
        toward = -right if ys >= 0.0 else right
        assert air.wind_toward_m_s == pytest.approx(float(np.dot(w, toward)), abs=1e-9)
    # flying with the wind at its speed: no air velocity, no crab
    still = air_data(PathError(0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0, 5.0, 0.0))
    assert still.airspeed_m_s == 0.0 and still.crab_rad == 0.0


def test_into_wind_accel_turns_the_nose_into_the_wind() -> None:
    rng = random.Random(13)
    for _ in range(200):
        an, ae = rng.uniform(-20, 20), rng.uniform(-20, 20)
        wn, we = rng.uniform(-30, 30), rng.uniform(-30, 30)
        air = AirData(an, ae, math.hypot(an, ae), math.hypot(wn, we), 0.0, 0.0)
        k = rng.uniform(0.1, 2.0)
        # the heading error to the direction the wind comes from, in (-pi, pi]
        diff = _cross((an, ae), (-wn, -we)), an * -wn + ae * -we
        want = k * math.hypot(an, ae) * math.atan2(*diff)
        assert into_wind_accel(air, wn, we, k) == pytest.approx(want, abs=1e-9)
    air = AirData(10.0, 0.0, 10.0, 12.0, 0.0, 0.0)  # nose north, wind from the east
    assert into_wind_accel(air, 0.0, -12.0) == pytest.approx(0.5 * 10.0 * math.pi / 2)


def test_switch_distance_scales_with_the_turn_angle() -> None:
    s = 60.0
    for turn_deg, side in ((45.0, 1.0), (30.0, -1.0), (135.0, 1.0), (90.0, -1.0)):
        th = math.radians(turn_deg) * side
        m = Mission((Line(0.0, 0.0, 1000.0, 0.0),
                     Line(1000.0, 0.0, 1000.0 + 500.0 * math.cos(th), 500.0 * math.sin(th)),
                     Orbit(0.0, 0.0, 100.0)))
        d = s * min(turn_deg, 90.0) / 90.0
        assert track_mission(m, 0, 1000.0 - d + 0.05, 0.0, 18.0, 0.0, 0.0, s).leg_index == 1
        assert track_mission(m, 0, 1000.0 - d - 0.05, 0.0, 18.0, 0.0, 0.0, s).leg_index == 0
        assert track_mission(m, 0, 1000.0 - d - 0.05, 0.0, 18.0, 0.0).leg_index == 0
    # before an orbit (no corner) and on the last leg: the end plane only
    m = Mission((Line(0.0, 0.0, 1000.0, 0.0), Orbit(1000.0, 100.0, 100.0)))
    assert track_mission(m, 0, 990.0, 0.0, 18.0, 0.0, 0.0, s).leg_index == 0
    assert track_mission(m, 0, 990.0, 0.0, 18.0, 0.0, 50.0, s).leg_index == 0
    assert track_mission(m, 0, 1000.0, 0.0, 18.0, 0.0, 50.0, s).leg_index == 1
    # with fillets the switch distance is not used where a corner is filleted
    m = Mission((Line(0.0, 0.0, 1000.0, 0.0), Line(1000.0, 0.0, 1000.0, 500.0)))
    assert track_mission(m, 0, 950.0, -30.0, 18.0, 0.0, 10.0, s).leg_index == 0
    assert track_mission(m, 0, 995.0, 6.0, 18.0, 0.0, 10.0, s).leg_index == 1  # bisector


def test_leg_end_off_the_axes() -> None:
    leg = Line(100.0, 200.0, 400.0, 600.0, acceptance_radius_m=5.0)  # along (0.6, 0.8)
    assert leg_complete(leg, 397.0, 596.0)  # exactly 5 m from the end, before its plane
    assert not leg_complete(leg, 397.0, 595.9)
    assert leg_complete(leg, 400.0 + 8.0, 600.0 - 6.0)  # on the plane (perpendicular)
    assert not leg_complete(leg, 400.0 + 8.0 - 0.06, 600.0 - 6.0 - 0.08)
    # no acceptance radius: the plane alone
    assert not leg_complete(Line(100.0, 200.0, 400.0, 600.0), 399.4, 599.2)


def test_fillet_switch_and_acceptance_edges() -> None:
    a = Line(100.0, 200.0, 400.0, 600.0, acceptance_radius_m=5.0)  # along (0.6, 0.8)
    h = math.sqrt(0.5)
    tb = (0.6 * h - 0.8 * h, 0.6 * h + 0.8 * h)  # 45 deg to the right
    b = Line(400.0, 600.0, 400.0 + 500.0 * tb[0], 600.0 + 500.0 * tb[1])
    m = Mission((a, b))
    c = corner(a, b, 50.0)
    assert c.angle_rad == pytest.approx(math.pi / 4)
    # the bisector plane through the waypoint: 0.5 m before it, not switched; after, switched
    k = math.hypot(c.bis_n, c.bis_e)
    bn, be = c.bis_n / k, c.bis_e / k
    assert track_mission(m, 0, 400.0 - 0.5 * bn - 9.0 * be, 600.0 - 0.5 * be + 9.0 * bn,
                         20.0, 0.0, 50.0).leg_index == 0
    assert track_mission(m, 0, 400.0 + 0.5 * bn - 9.0 * be, 600.0 + 0.5 * be + 9.0 * bn,
                         20.0, 0.0, 50.0).leg_index == 1
    assert track_mission(m, 0, 400.0, 600.0, 20.0, 0.0, 50.0).leg_index == 1  # on the plane
    # with fillets, the acceptance radius still ends the leg: exactly 5 m, off the axes
    assert track_mission(m, 0, 397.0, 596.0, 20.0, 0.0, 50.0).leg_index == 1
    assert track_mission(m, 0, 397.0, 595.9, 20.0, 0.0, 50.0).leg_index == 0
    # a sub-metre fillet still flies its corner (switches at the bisector, not the plane)
    plain = Mission((Line(100.0, 200.0, 400.0, 600.0), b))
    p = (400.0 + 0.5 * bn - 9.0 * be, 600.0 + 0.5 * be + 9.0 * bn)
    assert track_mission(plain, 0, *p, 20.0, 0.0, 0.5).leg_index == 1
    assert track_mission(plain, 0, *p, 20.0, 0.0).leg_index == 0  # before the end plane
    # on the arc of a right turn of under a radian: a clockwise arc, curvature + 1/R, R - d
    un, ue = 400.0 - c.centre_n_m, 600.0 - c.centre_e_m
    u = math.hypot(un, ue)
    on = track_mission(m, 0, c.centre_n_m + 1.02 * c.radius_m * un / u,
                       c.centre_e_m + 1.02 * c.radius_m * ue / u, 20.0, 0.0, 50.0)
    assert on.curvature_1_m == pytest.approx(1.0 / c.radius_m)
    assert on.ys_m == pytest.approx(-0.02 * c.radius_m)
    back = c.tangent_m + 5.0  # within the 12 m lead before the arc: its curvature already
    lead = track_mission(m, 0, 400.0 - 0.6 * back, 600.0 - 0.8 * back, 20.0, 0.0, 50.0)
    assert lead.curvature_1_m == pytest.approx(1.0 / c.radius_m) and lead.leg_index == 0
    # the switch distance: exactly at it (90 deg turn: the whole distance), and sub-metre
    sq = Mission((Line(0.0, 0.0, 1000.0, 0.0), Line(1000.0, 0.0, 1000.0, 500.0)))
    assert math.hypot(30.0, 40.0) == 50.0
    assert track_mission(sq, 0, 970.0, 40.0, 18.0, 0.0, 0.0, 50.0).leg_index == 1
    assert track_mission(sq, 0, 970.0, 40.01, 18.0, 0.0, 0.0, 50.0).leg_index == 0
    assert track_mission(sq, 0, 999.7, -0.3, 18.0, 0.0, 0.0, 0.5).leg_index == 1
    assert track_mission(sq, 0, 999.7, -0.3, 18.0, 0.0, 0.0, 0.0).leg_index == 0


def test_feasibility_edges() -> None:
    orbit = Mission((Orbit(0.0, 0.0, 80.0),))
    exact = orbit_bank_need_rad(80.0, 25.0, 5.0)
    assert mission_feasibility(orbit, 25.0, 5.0, exact) == ()  # needs exactly the limit
    assert mission_feasibility(orbit, 25.0, 5.0, exact - 1e-9)
    # a 1.5 m leg and a sharp turn: flyable only without fillets, and a 0.5 m fillet counts
    tiny = Mission((Line(0.0, 0.0, 1.5, 0.0), Line(1.5, 0.0, 0.0, 0.2), Line(0.0, 0.2, 0.0, 9)))
    lim = math.radians(35.0)
    assert mission_feasibility(tiny, 18.0, 0.0, lim) == ()
    assert mission_feasibility(tiny, 18.0, 0.0, lim, 0.5)
    # a shrink of 0.5 m (arc 99.5 m of 100 m) is a shrink
    legs = Mission((Line(0.0, 0.0, 199.0, 0.0), Line(199.0, 0.0, 199.0, 199.0)))
    assert corner(*legs.segments, 100.0).radius_m == pytest.approx(99.5)
    assert mission_feasibility(legs, 40.0, 0.0, lim, 100.0)
    # the shrunk arc needing exactly the limit is flyable
    legs = Mission((Line(0, 0, 1000, 0), Line(1000, 0, 1000, 40), Line(1000, 40, 0, 40)))
    r = corner(*legs.segments[:2], 100.0).radius_m
    assert mission_feasibility(legs, 18.0, 0.0, orbit_bank_need_rad(r, 18.0, 0.0), 100.0) == ()


def test_corner_needs_the_waypoints_to_meet_east_too() -> None:
    a = Line(0.0, 0.0, 100.0, 0.0)
    assert corner(a, Line(100.0, 0.0011, 100.0, 100.0), 50.0) is None
    assert corner(a, Line(100.0, 0.001, 100.0, 100.0), 50.0) is not None


def test_npfg_edges() -> None:
    law = NpfgLaw()
    k_p = 4.0 * math.pi * 0.7 / 10.0
    # near a small orbit's centre the path-frame curvature is floored at R/2 (0.2 m and 1 m
    # from the centre of a clockwise 30 m orbit), and a 1 m orbit has its feed-forward
    cases = [PathError(29.8, 0.0, 0.0, 0.1, 1 / 30.0, 5.0, 0.0, 0.2, 0),
             PathError(29.0, 0.0, 0.0, -0.1, 1 / 30.0, 5.0, 0.0, 1.0, 0),
             PathError(0.1, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.9, 0)]
    for err in cases:
        assert law.step(err, 0.0, 0.04).accel_m_s2 == pytest.approx(
            npfg_reference(law, err), rel=1e-9, abs=1e-12)
    assert npfg_reference(law, cases[2]) > 2.0  # the feed-forward is there
    # creeping at 0.05 m/s (airspeed floored at 0.1) square to the bearing: the demand is
    # k_p |v x ref| / |ref| = k_p 0.05, not the full k_p 0.1 of a reference behind
    slow = PathError(-100.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0)  # bearing east, flying N
    assert law.step(slow, 0.0, 0.04).accel_m_s2 == pytest.approx(k_p * 0.05)
    # standing in a 10 m/s wind blowing east (nose west), bearing east: the reference is
    # exactly behind; the tie turns right, the full k_p V_a
    tie = PathError(-100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 10.0)
    assert law.step(tie, 0.0, 0.04).accel_m_s2 == pytest.approx(k_p * 10.0)


LAWS = [LqrLaw(), PaperLqrLaw(), LinearLaw(), L1Law(), NpfgLaw(), LqrLaw(wind_aware=False),
        LqrLaw(feedforward=False, brake_feedforward=0.0)]


@pytest.mark.parametrize("law", LAWS, ids=lambda law: law.name)
def test_each_law_on_arrays_is_the_law_on_floats(law) -> None:
    """One text, two evaluations (companion.core.xp): the numpy evaluation of a batch equals
    the float evaluation of each run."""
    errs = list(_random_errors(60, 21))
    errs = [e._replace(v_ys_m_s=e.ground_speed_m_s * math.sin(e.course_error_rad),
                       along_track_m=300.0 * i - 900.0, start_dist_m=abs(300.0 * i - 900.0)
                       + abs(e.ys_m)) for i, e in enumerate(errs)]
    cols = PathError(*[np.array([getattr(e, f) for e in errs], dtype=float)
                       for f in PathError._fields])
    memory = np.array([0.01 * (i % 5 - 2) for i in range(len(errs))])
    out = law.step(cols, memory, 0.04, NUMPY)
    for i, e in enumerate(errs):
        one = law.step(e, float(memory[i]), 0.04)
        assert float(np.asarray(out.accel_m_s2 + 0.0 * memory)[i]) == pytest.approx(
            one.accel_m_s2, rel=1e-9, abs=1e-9)
        assert float(np.broadcast_to(out.memory, memory.shape)[i]) == pytest.approx(
            one.memory, rel=1e-9, abs=1e-12)


def test_wind_triangle_at_low_speeds() -> None:
    # an airspeed of 0.5 m/s (10 m/s over the ground in a 9.6 m/s wind) still has its crab
    err = PathError(0.0, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0, 9.6, 0.3)
    assert air_data(err).crab_rad == pytest.approx(math.atan2(0.3, 0.4))
    # and so has a ground speed of 0.5 m/s in a 3 m/s wind
    err = PathError(0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0, 0.0, 3.0)
    assert air_data(err).crab_rad == pytest.approx(math.atan2(3.0, 0.5))
    # no airspeed, the wind along the bearing: nothing to point, the air reference is -wind
    assert npfg_air_reference(0.6, 0.8, 3.0, 4.0, 0.0, 5.0) == pytest.approx((-3.0, -4.0))


def test_slow_slew_and_corner_ties() -> None:
    # a slew of 0.5 rad/s is a slew: 0.1 s moves the command 0.05 rad at most
    lim = BankLimits(math.radians(35.0), 0.5)
    assert bank_command(5.0, 0.0, 0.1, lim) == pytest.approx(0.05)
    a = Line(100.0, 200.0, 400.0, 600.0)
    h = math.sqrt(0.5)
    b = Line(400.0, 600.0, 400.0 + 500.0 * (0.6 * h - 0.8 * h), 600.0 + 500.0 * 1.4 * h)
    # exactly on the bisector plane (at the waypoint): switched
    assert track_mission(Mission((a, b)), 0, 400.0, 600.0, 20.0, 0.0, 50.0).leg_index == 1
    # a sub-metre acceptance radius ends a filleted leg before its bisector
    c = corner(a, b, 50.0)
    k = math.hypot(c.bis_n, c.bis_e)
    p = (400.0 - 0.3 * c.bis_n / k, 600.0 - 0.3 * c.bis_e / k)
    near = Mission((Line(100.0, 200.0, 400.0, 600.0, 0.5), b))
    assert track_mission(near, 0, *p, 20.0, 0.0, 50.0).leg_index == 1
    assert track_mission(Mission((a, b)), 0, *p, 20.0, 0.0, 50.0).leg_index == 0


def test_small_contracts() -> None:
    with pytest.raises(ValueError, match="^a mission needs at least one leg or orbit$"):
        Mission(())
    err = PathError(3.0, -1.0, 0.0, 0.1, 0.0, 20.0, 0.0, 0.0, 0)
    for law in (LinearLaw(), PaperLqrLaw()):  # no state: nothing to hand back
        assert law.step(err, 0.3, 0.04).memory == 0.0
    # the switch distance measured to the waypoint off the axes (the mission 500 m east)
    sq = Mission((Line(0.0, 500.0, 1000.0, 500.0), Line(1000.0, 500.0, 1000.0, 1000.0)))
    assert track_mission(sq, 0, 970.0, 540.0, 18.0, 0.0, 0.0, 50.0).leg_index == 1
    assert track_mission(sq, 0, 970.0, 540.01, 18.0, 0.0, 0.0, 50.0).leg_index == 0


# guidance_update: geometry -> law -> bank, driven through its arguments. A 90 deg right turn:
# leg 0 north from the origin to (1000, 0), leg 1 east from there to (1000, 1000).
SQUARE = Mission((Line(0.0, 0.0, 1000.0, 0.0), Line(1000.0, 0.0, 1000.0, 1000.0)))


class _Spy:
    """A law (the Law protocol: a name and a step) that records what it is handed and
    answers a fixed demand; ``turns`` only when given (a law may have none)."""

    name = "spy"

    def __init__(self, accel: float = 1.0, q1: float = 0.7, **attrs) -> None:
        self.seen: list[tuple[PathError, float, float]] = []
        self.accel, self.q1 = accel, q1
        for k, v in attrs.items():
            setattr(self, k, v)

    def step(self, err, memory, dt_s, xp=None):
        self.seen.append((err, memory, dt_s))
        return LawOutput(self.accel, memory + 0.25, self.q1)


def _update(law, n, e, vn, ve, memory=0.3, active=0, **kw):
    return guidance_update(SQUARE, active, n, e, vn, ve, law, memory, 0.0, 0.1, BankLimits(),
                           **kw)


def test_guidance_update_hands_the_law_the_leg_error_and_the_wind() -> None:
    spy = _Spy()  # no ``turns``: no turn anticipation
    res = _update(spy, 100.0, 20.0, 20.0, 5.0)
    (err, memory, dt), = spy.seen
    # 20 m east of a northbound leg is 20 m right of it, closing at 5 m/s to the right
    want = PathError(20.0, 5.0, 0.0, math.atan2(5.0, 20.0), 0.0, math.hypot(20.0, 5.0), 100.0,
                     math.hypot(100.0, 20.0), 0, 0.0, 0.0)
    assert err == pytest.approx(want, abs=1e-12) and (memory, dt) == (0.3, 0.1)
    # the law's demand, its memory and q1 come back; the bank is atan(1 / g), under the
    # 6 deg the 60 deg/s slew allows in 0.1 s
    assert (res.accel_m_s2, res.memory, res.q1) == (1.0, 0.55, 0.7)
    assert res.bank_cmd_rad == pytest.approx(math.atan(1.0 / G))
    assert res.error == err
    for wn, we in ((3.0, 0.0), (0.0, -2.0), (1.0, 0.0), (0.0, 1.0), (1.5, 2.5), (0.0, 0.0)):
        spy = _Spy()
        _update(spy, 100.0, 20.0, 20.0, 5.0, wind_n_m_s=wn, wind_e_m_s=we)
        got = spy.seen[0][0]
        assert (got.wind_n_m_s, got.wind_e_m_s) == (wn, we)
        assert got[:9] == pytest.approx(want[:9], abs=1e-12)


def test_guidance_update_resets_the_memory_on_a_leg_change() -> None:
    # 5 m past leg 0's end plane, 5 m north of leg 1 (left of an eastbound leg)
    spy = _Spy()
    _update(spy, 1005.0, 3.0, 0.0, 20.0, memory=0.4)
    err, memory, _ = spy.seen[0]
    assert (err.leg_index, memory) == (1, 0.0)
    assert (err.ys_m, err.along_track_m) == pytest.approx((-5.0, 3.0))
    _update(spy, 1005.0, 3.0, 0.0, 20.0, memory=0.4, active=1)  # no change: kept
    assert spy.seen[1][1] == 0.4


def test_guidance_update_turns_only_as_the_law_says() -> None:
    # no anticipation: 0.5 m before the waypoint still leg 0; 10 m before it (12 m of turn
    # lead at 20 m/s) no arc, whatever fillet radius is offered
    for spy in (_Spy(), _Spy(turns="")):
        _update(spy, 999.5, 0.0, 20.0, 0.0)
        _update(spy, 990.0, 0.0, 20.0, 0.0)
        _update(spy, 990.0, 0.0, 20.0, 0.0, fillet_radius_m=200.0)
        assert [(e.leg_index, e.curvature_1_m) for e, _, _ in spy.seen] == [(0, 0.0)] * 3
    # a fillet law with a 100 m fillet: 50 m before the waypoint it is on the arc, tangent
    # 100 tan(45 deg) = 100 m before it, centre 100 m right of leg 0 there, (900, 100)
    spy = _Spy(turns="fillet")
    _update(spy, 950.0, 0.0, 20.0, 0.0, fillet_radius_m=100.0)
    err = spy.seen[0][0]
    d = math.hypot(50.0, 100.0)
    assert (err.leg_index, err.curvature_1_m) == (0, pytest.approx(0.01))
    assert (err.start_dist_m, err.ys_m) == pytest.approx((d, 100.0 - d))
    _update(spy, 990.0, 0.0, 20.0, 0.0)  # no fillet given: none flown
    assert (spy.seen[1][0].leg_index, spy.seen[1][0].curvature_1_m) == (0, 0.0)


def test_guidance_update_switches_l1_at_its_turn_distance() -> None:
    # L1 distance zeta T V_g / pi = 0.75 x 17 x 20 / pi = 81.2 m (under WP_RADIUS 90 m), from
    # the ground speed of both velocity components, fillets ignored
    law = L1Law()
    for n, vn, ve, fillet, leg in ((930.0, 16.0, 12.0, 0.0, 1), (930.0, 16.0, 12.0, 50.0, 1),
                                   (920.0, 20.0, 0.0, 0.0, 1), (920.0, 12.0, 16.0, 0.0, 1),
                                   (917.0, 20.0, 0.0, 0.0, 0), (910.0, 16.0, 12.0, 0.0, 0)):
        res = _update(law, n, 0.0, vn, ve, memory=0.05, fillet_radius_m=fillet)
        assert res.error.leg_index == leg, (n, vn, ve, fillet)
        assert res.error.curvature_1_m == 0.0


# LqrLaw against a reference written here from its docstrings (LqrLaw, bounded_feedback,
# _turn_round_right, _capture, _brake_feedforward) and the notes' gains, in plain branches
# and vector form (the wind triangle with numpy), over laws with their parameters varied so
# that every branch (the braking budget, the far approach, turning round, the trim, the crab,
# excess wind) is taken somewhere.


def _wrap_ref(a: float) -> float:
    """a wrapped to [-pi, pi) (laws._wrap's range: its docstring says (-pi, pi], but pi
    itself comes back as -pi; only the sign of an exact half turn, a tie, depends on it)."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    return (a + 2.0 * math.pi if a < 0.0 else a) - math.pi


def _round_right(ys, e, gamma, r, drift) -> bool:
    target = -gamma if ys >= 0.0 else gamma
    short_right = _wrap_ref(target - e) > 0.0
    right = ys >= 0.0
    # the nose's swing still to go onto the path course, in [0, 2 pi)
    rest = (-e if right else e) % (2.0 * math.pi)
    centre = abs(ys) + r * math.cos(e) + drift * rest
    closing = math.sin(e) < -0.05 if right else math.sin(e) > 0.05
    if closing or r <= centre < 2.0 * r:
        return right
    return short_right if centre >= r else not right


def _circle_need_ref(kappa: float, course: float, va: float, w) -> float:
    """|kappa| V_g^2 / max(cos(crab), 0.3) holding ``course``: V_g the positive root of
    |V_g t - w| = V_a (circle_need_accel's docstring), 0 where no root is real."""
    t = np.array([math.cos(course), math.sin(course)])
    across = _cross(t, w)
    root = math.sqrt(max(va * va - across * across, 0.0))
    vg_c = float(t @ w) + root
    return abs(kappa) * vg_c * vg_c / max(root / max(va, 1e-6), 0.3)


def _prebank_ref(law: LqrLaw, err: PathError, a: float, va: float, w) -> float:
    """LqrLaw._prebank's docstring: within PREBANK_S of travel of a part needing more than
    the limit (the need at both ends of the window, and the downwind course's if inside it),
    on the path (|ys| < d_b, |e| < capture angle), the limit the circle's way."""
    kappa, chi_p = err.curvature_1_m, err.path_course_rad
    if not law.feedforward or kappa == 0.0:
        return a
    sweep = kappa * err.ground_speed_m_s * laws.PREBANK_S
    need = max(_circle_need_ref(kappa, chi_p, va, w),
               _circle_need_ref(kappa, chi_p + sweep, va, w))
    wind = float(np.linalg.norm(w))
    off = _wrap_ref(math.atan2(w[1], w[0]) - chi_p) * (1.0 if kappa > 0.0 else -1.0)
    if wind > 0.0 and 0.0 <= off <= abs(sweep):
        need = max(need, abs(kappa) * (va + wind) ** 2)
    lim = law.accel_limit_m_s2
    if (abs(err.ys_m) < law.d_b_m and abs(err.course_error_rad) < law.capture_angle_rad
            and need > lim):
        return max(a, lim) if kappa > 0.0 else min(a, -lim)
    return a


def _need_lead_ref(law: LqrLaw, err: PathError) -> float:
    """LqrLaw._need_lead's docstring: the need NEED_LEAD_S ahead over the need here,
    faded out by |V_ys| 0.25 m/s; 1 without the wind-aware feed-forward or off circles."""
    kappa, chi_p, vg = err.curvature_1_m, err.path_course_rad, err.ground_speed_m_s
    if not (law.feedforward and law.wind_aware and kappa != 0.0):
        return 1.0
    chi = chi_p + err.course_error_rad
    w = np.array([err.wind_n_m_s, err.wind_e_m_s])
    va = float(np.linalg.norm(vg * np.array([math.cos(chi), math.sin(chi)]) - w))
    here = _circle_need_ref(kappa, chi_p, va, w)
    ahead = _circle_need_ref(kappa, chi_p + kappa * vg * laws.NEED_LEAD_S, va, w)
    ratio = ahead / here if here > 1e-9 else 1.0
    return 1.0 + (ratio - 1.0) * max(1.0 - abs(err.v_ys_m_s) / 0.25, 0.0)


def lqr_reference(law: LqrLaw, err: PathError, memory: float, dt: float):
    ys, e, vg, kappa = err.ys_m, err.course_error_rad, err.ground_speed_m_s, err.curvature_1_m
    chi_p = err.path_course_rad
    q1 = law.d_b_m / max(law.d_b_m - abs(ys), law.d_b_m / law.q1_max)
    k_y = q1 / math.sqrt(law.r0)
    k_v = math.sqrt(law.q2 ** 2 + 2.0 * math.sqrt(law.r0) * q1) / math.sqrt(law.r0)
    c = k_y / k_v
    ff = 0.0
    if law.feedforward and kappa != 0.0 and math.cos(e) > 0.0:
        f = min(max(1.0 - kappa * ys, 0.5), 2.0)
        ff = kappa / f * vg * vg * math.cos(e)
    ff *= _need_lead_ref(law, err)
    low = 0.25 * law.capture_accel_m_s2
    brake = law.capture_accel_m_s2
    spare = 0.65 * law.accel_limit_m_s2 - abs(ff)
    if spare < brake:
        brake = max(spare, low)
    approach = None
    if law.wind_aware:
        t = np.array([math.cos(chi_p), math.sin(chi_p)])
        chi = chi_p + e
        w = np.array([err.wind_n_m_s, err.wind_e_m_s])
        air = vg * np.array([math.cos(chi), math.sin(chi)]) - w
        va, wind = float(np.linalg.norm(air)), float(np.linalg.norm(w))
        crab = _wrap_ref(chi - math.atan2(air[1], air[0])) if va > 1e-6 and vg > 1e-6 else 0.0
        w_to = -_cross(t, w) if ys >= 0.0 else _cross(t, w)  # toward the path
        base = va * math.sin(law.capture_angle_rad)
        floor = 0.999 * (va + w_to)
        approach = max(base + min(w_to, 0.0), min(base, floor))
        sin_air = (approach - w_to) / va if va > 0.0 else 1.0
        gamma_air = math.asin(min(max(sin_air, 0.0), 1.0))
        brake = max(min(brake, 0.7 * law.accel_limit_m_s2 * math.cos(gamma_air)), low)
        nose = _wrap_ref(e - crab)  # heading - path course
        beyond = abs(ys) - approach * approach / (2.0 * brake)
        if beyond > 0.0:
            far = min(va * math.sin(law.far_capture_angle_rad) + min(w_to, 0.0),
                      max(floor, approach))
            sin_far = min(max((far - w_to) / va, 0.0), 1.0) if va > 0.0 else 1.0
            brake_far = max(0.7 * law.accel_limit_m_s2 * math.sqrt(1.0 - sin_far ** 2), low)
            if far > approach:
                approach = min(far, math.sqrt(approach ** 2 + 2.0 * brake_far * beyond))
        r_turn = va * va / (0.8 * law.accel_limit_m_s2)
        drift = -w_to * r_turn / max(va, 1.0)
    else:
        nose, r_turn, drift = e, vg * vg / (0.8 * law.accel_limit_m_s2), 0.0
    # bounded_feedback
    vs = vg * math.sin(law.capture_angle_rad) if approach is None else approach
    vs = min(math.sqrt(2.0 * brake * abs(ys)), vs)
    ys_eff = (vs / c if ys >= 0.0 else -vs / c) if vs < c * abs(ys) else ys  # sign(ys) Vs / c
    v_ys = err.v_ys_m_s
    if abs(nose) > 0.5 * math.pi:
        if law.wind_aware:
            gamma = gamma_air
        else:
            gamma = math.asin(min(vs / vg, 1.0)) if vg > 0.0 else law.capture_angle_rad
        hold = vg + c * abs(ys_eff)
        v_ys = -hold if _round_right(ys, nose, gamma, r_turn, drift) else hold
    a = -(k_y * ys_eff + k_v * v_ys) + ff + memory
    # the braking feed-forward: on the braking curve, closing faster than the 45 deg speed
    base_g = vg * math.sin(law.capture_angle_rad)
    closing = -err.v_ys_m_s if ys > 0.0 else err.v_ys_m_s
    v_brake = math.sqrt(2.0 * brake * abs(ys))
    cap = base_g if approach is None else approach
    if (law.brake_feedforward > 0.0 and abs(ys) > 0.0 and v_brake < cap
            and v_brake < c * abs(ys) and closing > base_g and abs(e) <= 0.5 * math.pi):
        a += law.brake_feedforward * (brake if ys > 0.0 else -brake)
    lim = law.integral_limit_m_s2
    trim = memory
    if (law.integral_gain_1_s3 > 0.0 and abs(ys) < 0.5 * law.d_b_m
            and abs(err.v_ys_m_s) < 0.15):
        trim = min(max(memory - law.integral_gain_1_s3 * ys * dt, -lim), lim)
    if not law.wind_aware:
        return a, trim, q1
    gain = max(math.cos(e), math.cos(law.capture_angle_rad)) / max(math.cos(nose), 0.3)
    a *= max(gain, 1.0 / max(math.cos(crab), 0.3))
    a = _prebank_ref(law, err, a, va, w)
    if wind >= va > 0.0:  # excess wind: the nose into the wind (where it comes from)
        into = _wrap_ref(math.atan2(-w[1], -w[0]) - math.atan2(air[1], air[0]))
        return 0.5 * va * into, 0.0, q1
    return a, trim, q1


def _lqr_laws():
    yield LqrLaw()
    yield LqrLaw(wind_aware=False)
    yield LqrLaw(feedforward=False, brake_feedforward=0.0)
    rng = random.Random(31)
    for _ in range(30):
        yield LqrLaw(d_b_m=rng.uniform(3.0, 30.0), r0=rng.choice([0.01, 0.1, 1.0, 10.0, 50.0]),
                     q2=rng.uniform(0.1, 4.0), q1_max=rng.uniform(1.2, 6.0),
                     capture_angle_rad=math.radians(rng.uniform(20.0, 60.0)),
                     capture_accel_m_s2=rng.uniform(0.5, 6.0),
                     accel_limit_m_s2=rng.uniform(1.0, 12.0), feedforward=rng.random() < 0.7,
                     integral_gain_1_s3=rng.choice([0.0, 0.05, 2.0]),
                     integral_limit_m_s2=rng.uniform(0.2, 1.5),
                     wind_aware=rng.random() < 0.7,
                     far_capture_angle_rad=math.radians(rng.uniform(50.0, 85.0)),
                     brake_feedforward=rng.choice([0.0, 0.5, 1.0]))


def _lqr_errors(n: int, seed: int):
    rng = random.Random(seed)
    for _ in range(n):
        ys = rng.choice([rng.uniform(-400, 400), rng.uniform(-60, 60), rng.uniform(-6, 6),
                         rng.uniform(-1, 1), 0.0])
        vg = rng.choice([rng.uniform(5.0, 35.0), rng.uniform(0.0, 3.0), 20.0])
        e = rng.choice([rng.uniform(-math.pi, math.pi), rng.uniform(-0.005, 0.005),
                        rng.uniform(-1.2, 1.2), math.pi - rng.uniform(0.0, 1.0)])
        w = rng.choice([0.0, rng.uniform(0.0, 12.0), rng.uniform(15.0, 40.0)])
        wd = rng.uniform(-math.pi, math.pi)
        kappa = rng.choice([0.0, 0.0, 1.0 / rng.uniform(20, 400), -1.0 / rng.uniform(20, 400)])
        yield PathError(ys, vg * math.sin(e), rng.uniform(-math.pi, math.pi), e, kappa, vg,
                        0.0, 0.0, 0, w * math.cos(wd), w * math.sin(wd))


@pytest.mark.parametrize("law", list(_lqr_laws()), ids=lambda law: "")
def test_lqr_matches_the_reference_everywhere(law) -> None:
    rng = random.Random(7)
    for err in _lqr_errors(300, 41):
        memory = rng.choice([0.0, rng.uniform(-1.0, 1.0)])
        a, trim, q1 = lqr_reference(law, err, memory, 0.1)
        got = law.step(err, memory, 0.1)
        assert got.accel_m_s2 == pytest.approx(a, rel=1e-9, abs=1e-9), err
        assert got.memory == pytest.approx(trim, rel=1e-12, abs=1e-12), err
        assert got.q1 == pytest.approx(q1, rel=1e-12), err


def _near_limit_errors(n: int, seed: int, limit_m_s2: float):
    """On or near a windy circle, flying its course, with kappa V_g^2 at 0.6-1.05 of the
    limit: where the need ahead (or here) crosses it (the early limit, the need's lead)."""
    rng = random.Random(seed)
    for _ in range(n):
        r = rng.uniform(80.0, 400.0)
        kappa = rng.choice([1.0, -1.0]) / r
        w, wd = rng.uniform(3.0, 15.0), rng.uniform(-math.pi, math.pi)
        chi_p = rng.uniform(-math.pi, math.pi)
        e = rng.choice([0.0, rng.uniform(-0.3, 0.3), rng.uniform(-1.0, 1.0)])
        vg = math.sqrt(rng.uniform(0.6, 1.05) * limit_m_s2 * r)
        yield PathError(rng.choice([0.0, rng.uniform(-12.0, 12.0)]),
                        rng.choice([0.0, rng.uniform(-0.4, 0.4), vg * math.sin(e)]), chi_p, e,
                        kappa, vg, 0.0, r, 0, w * math.cos(wd), w * math.sin(wd))


@pytest.mark.parametrize("law", list(_lqr_laws())[:12], ids=lambda law: "")
def test_lqr_matches_the_reference_near_an_over_limit_circle(law) -> None:
    for err in _near_limit_errors(200, 43, law.accel_limit_m_s2):
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a, rel=1e-9, abs=1e-9), err


def test_track_mission_turn_arcs_at_their_thresholds() -> None:
    a, b = SQUARE.segments
    c = corner(a, b, 100.0)
    t, r = c.tangent_m, c.radius_m
    assert t == pytest.approx(100.0) and r == pytest.approx(100.0)
    lead = 10.0 * TURN_LEAD_S  # 10 m/s north on leg 0
    # the curvature comes in exactly one lead before the tangent point ...
    err = track_mission(SQUARE, 0, (1000.0 - t) - lead, 3.0, 10.0, 0.0, 100.0)
    assert (err.curvature_1_m, err.start_dist_m) == (pytest.approx(1.0 / r),
                                                     pytest.approx(math.hypot(900.0 - lead, 3.0)))
    # ... and the arc itself at the tangent point: 3 m right of it is r - 3 from the centre
    err = track_mission(SQUARE, 0, 1000.0 - t, 3.0, 10.0, 0.0, 100.0)
    assert err.start_dist_m == pytest.approx(r - 3.0) and err.leg_index == 0
    # leaving the arc on leg 1 (east at 20 m/s): the arc up to its tangent point, its
    # curvature dropped one lead before it; 3 m north of leg 1 is r + 3 from the centre
    lead = 20.0 * TURN_LEAD_S
    err = track_mission(SQUARE, 1, 1003.0, t, 0.0, 20.0, 100.0)
    assert (err.curvature_1_m, err.start_dist_m) == (0.0, pytest.approx(r + 3.0, abs=1e-9))
    err = track_mission(SQUARE, 1, 1003.0, t - lead, 0.0, 20.0, 100.0)
    assert err.curvature_1_m == pytest.approx(1.0 / r)
    # a fillet under a metre is a fillet: 5 m before the waypoint (lead 12 m) its curvature
    err = track_mission(SQUARE, 0, 995.0, 0.0, 20.0, 0.0, 0.5)
    assert err.curvature_1_m == pytest.approx(1.0 / corner(a, b, 0.5).radius_m)
    assert err.curvature_1_m == pytest.approx(2.0)
    # no switch distance unless one is given: 0.5 m before the waypoint still leg 0
    assert track_mission(SQUARE, 0, 999.5, 0.0, 20.0, 0.0).leg_index == 0
    assert track_mission(SQUARE, 0, 999.5, 0.0, 20.0, 0.0, 0.0, 1.0).leg_index == 1


def test_the_first_leg_of_a_closed_mission_has_no_entry_arc() -> None:
    # a closed square: the last leg ends where the first begins, but the first leg is
    # entered from wherever the vehicle is, not along an arc from the last
    sq = Mission((Line(0.0, 0.0, 1000.0, 0.0), Line(1000.0, 0.0, 1000.0, 1000.0),
                  Line(1000.0, 1000.0, 0.0, 1000.0), Line(0.0, 1000.0, 0.0, 0.0)))
    err = track_mission(sq, 0, 50.0, 3.0, 20.0, 0.0, 100.0)
    assert (err.leg_index, err.curvature_1_m, err.ys_m) == (0, 0.0, 3.0)
    assert err.start_dist_m == pytest.approx(math.hypot(50.0, 3.0))


def test_thresholds_that_are_exact_ties() -> None:
    # a turn of exactly 1 deg is a corner (only turns under 1 deg are not)
    a = Line(0.0, 0.0, 1000.0, 0.0)
    one = math.radians(1.0)
    b = Line(1000.0, 0.0, 1000.0 + 52.0 * math.cos(one), 52.0 * math.sin(one))
    c = corner(a, b, 50.0)
    assert c is not None and c.angle_rad == one
    # a fillet shrunk by exactly 1e-6 m is not reported (the tolerance), a bit more is
    a, b = Line(0.0, 0.0, 100.0, 0.0), Line(100.0, 0.0, 100.0, 20.0)
    r = corner(a, b, 1000.0).radius_m  # half the 20 m leg over tan(45 deg): 10 m
    assert r == pytest.approx(10.0)
    lim = math.radians(35.0)
    assert mission_feasibility(Mission((a, b)), 30.0, 0.0, lim, r + 1e-6) == ()
    assert len(mission_feasibility(Mission((a, b)), 30.0, 0.0, lim, r + 1e-5)) == 1
    # NPFG's excess-wind direction 1e-9 m/s long is still a direction (no airspeed: a zero
    # air reference); only a shorter one falls back to -wind
    y = 7.071067811865476e-10  # sqrt(2) y is 1e-9 in floating point
    assert npfg_air_reference(1.0, 0.0, 0.0, -y, 0.0, y) == pytest.approx((0.0, 0.0), abs=1e-15)
    z = 7.0e-10
    assert npfg_air_reference(1.0, 0.0, 0.0, -z, 0.0, z) == pytest.approx((0.0, z), abs=1e-15)


# L1Law against ArduPilot's AP_L1_Control (update_waypoint, update_loiter) in its own vector
# form, the references in test_laws_oracle. The product works from the PathError instead.


L1_LAWS = [L1Law(), L1Law(period_s=8.0, damping=0.9, xtrack_i_gain=0.3),
           L1Law(xtrack_i_gain=0.0), L1Law(period_s=1.0, damping=0.1)]


@pytest.mark.parametrize("law", L1_LAWS, ids=lambda law: f"{law.period_s}-{law.damping}")
def test_l1_matches_ardupilots_update_waypoint(law) -> None:
    rng = random.Random(17)
    for _ in range(500):
        p1 = (rng.uniform(-500, 500), rng.uniform(-500, 500))
        h = rng.uniform(-math.pi, math.pi)
        length = rng.uniform(50.0, 800.0)
        p2 = (p1[0] + length * math.cos(h), p1[1] + length * math.sin(h))
        scale = rng.choice([3.0, 30.0, 300.0])
        pos = (p1[0] + rng.uniform(-scale, scale), p1[1] + rng.uniform(-scale, scale))
        if rng.random() < 0.2:  # near the leg: where the integrator builds
            s = rng.uniform(0.0, length)
            off = rng.uniform(-4.0, 4.0)
            pos = (p1[0] + s * math.cos(h) - off * math.sin(h),
                   p1[1] + s * math.sin(h) + off * math.cos(h))
        speed = rng.choice([rng.uniform(1.0, 35.0), rng.uniform(0.1, 1.0), 20.0])
        c = h + rng.choice([rng.uniform(-math.pi, math.pi), rng.uniform(-0.2, 0.2)])
        vel = (speed * math.cos(c), speed * math.sin(c))
        integ = rng.choice([0.0, rng.uniform(-0.1, 0.1), 0.099, -0.099])
        err = line_error(Line(*p1, *p2), *pos, *vel)
        want, want_i = l1_waypoint_reference(law, p1, p2, pos, vel, integ, 0.1)
        got = law.step(err, integ, 0.1)
        assert got.accel_m_s2 == pytest.approx(want, rel=1e-9, abs=1e-9), (p1, p2, pos, vel)
        assert got.memory == pytest.approx(want_i, rel=1e-9, abs=1e-12)
        assert math.isnan(got.q1)


@pytest.mark.parametrize("law", L1_LAWS, ids=lambda law: f"{law.period_s}-{law.damping}")
def test_l1_matches_ardupilots_update_loiter(law) -> None:
    rng = random.Random(19)
    for _ in range(500):
        centre = (rng.uniform(-500, 500), rng.uniform(-500, 500))
        radius = rng.uniform(30.0, 400.0)
        cw = rng.random() < 0.5
        b = rng.uniform(-math.pi, math.pi)
        d = rng.choice([rng.uniform(2.0, 3.0 * radius), radius + rng.uniform(-5.0, 5.0)])
        pos = (centre[0] + d * math.cos(b), centre[1] + d * math.sin(b))
        speed = rng.choice([rng.uniform(1.0, 35.0), 20.0])
        c = rng.uniform(-math.pi, math.pi)
        vel = (speed * math.cos(c), speed * math.sin(c))
        err = orbit_error(Orbit(*centre, radius, cw), *pos, *vel)
        want = l1_loiter_reference(law, centre, radius, cw, pos, vel)
        got = law.step(err, 0.05, 0.1)
        assert got.accel_m_s2 == pytest.approx(want, rel=1e-9, abs=1e-9), (centre, pos, vel)
        assert got.memory == 0.0 and math.isnan(got.q1)  # no integrator on a loiter


def test_l1_at_its_thresholds() -> None:
    law = L1Law()
    k_l1 = 4.0 * 0.75 ** 2
    l1 = 0.75 * 17.0 * 20.0 / math.pi  # at 20 m/s
    # exactly L1 from the leg start, behind it: still the waypoint law (the integrator builds
    # there, 2.9 deg off the leg), not the fly-to-the-start branch (which keeps it)
    ys = 0.05 * l1
    err = PathError(ys, 0.0, 0.0, 0.0, 0.0, 20.0, -math.sqrt(l1 * l1 - ys * ys), l1, 0)
    nu1 = math.asin(-0.05)
    integ = 0.02 + nu1 * 0.02 * 0.1
    got = law.step(err, 0.02, 0.1)
    assert got.memory == pytest.approx(integ, rel=1e-12)
    assert got.accel_m_s2 == pytest.approx(k_l1 * 400.0 / l1 * math.sin(nu1 + integ))
    # along / distance exactly -0.7071 (135 deg): still the waypoint law, nu1 at its 45 deg
    # limit plus the integrator
    err = PathError(7071.0, 0.0, 0.0, 0.0, 0.0, 20.0, -7071.0, 10000.0, 0)
    got = law.step(err, 0.05, 0.1)
    assert got.accel_m_s2 == pytest.approx(k_l1 * 400.0 / l1 * math.sin(math.asin(-0.7071)
                                                                      + 0.05))
    # 1.5 m from the start at 0.1 m/s (L1 0.41 m), along -1.2 m: behind by more than 135 deg
    err = line_error(Line(0.0, 0.0, 100.0, 0.0), -1.2, 0.9, 0.1, 0.0)
    got = law.step(err, 0.05, 0.1)
    want, want_i = l1_waypoint_reference(law, (0.0, 0.0), (100.0, 0.0), (-1.2, 0.9), (0.1, 0.0),
                                         0.05, 0.1)
    assert want_i == 0.05 and want == pytest.approx(
        k_l1 * 0.01 / (0.75 * 17.0 * 0.1 / math.pi) * -0.6)
    assert (got.accel_m_s2, got.memory) == (pytest.approx(want), 0.05)
    # nu1 exactly 5 deg: the integrator does not build (only within 5 deg); just inside, it does
    ys = -7.074346311339056  # -L1 sin(5 deg), to the last bit
    assert math.asin(-ys / l1) == math.radians(5.0)
    assert law.step(PathError(ys, 0.0, 0.0, 0.0, 0.0, 20.0, 100.0, 100.2, 0), 0.02,
                    0.1).memory == 0.02
    assert law.step(PathError(ys + 0.01, 0.0, 0.0, 0.0, 0.0, 20.0, 100.0, 100.2, 0), 0.02,
                    0.1).memory > 0.02
    # the integrator stops at 0.1 rad
    assert law.step(PathError(-1.0, 0.0, 0.0, 0.0, 0.0, 20.0, 100.0, 100.0, 0), 0.0999,
                    1.0).memory == 0.1
    # on a clockwise loiter circle exactly (north of the centre), flying it the wrong way
    # (west): the circle law, which turns right (the capture law would turn left)
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 100.0, 0.0, 0.0, -20.0)
    assert err.start_dist_m == 100.0
    want = l1_loiter_reference(law, (0.0, 0.0), 100.0, True, (100.0, 0.0), (0.0, -20.0))
    assert want == pytest.approx(400.0 / 100.0)  # V^2 / R, no radial error or speed
    assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(want)


def test_feedforward_frame_and_crab_thresholds() -> None:
    k = 0.01  # a clockwise orbit of 100 m
    # without the frame (the default) the path's own curvature: kappa V^2 cos(e)
    err = PathError(60.0, 0.0, 0.0, 0.3, k, 20.0, 0.0, 40.0, 0)
    assert curvature_feedforward(err) == pytest.approx(k * 400.0 * math.cos(0.3))
    # with it kappa / (1 - kappa ys), held within [0.5, 2] kappa: 60 m inside (1 - 0.6 =
    # 0.4) is held at 2 kappa, 150 m outside (2.5) at kappa / 2, 30 m outside (1.3) not held
    for ys, f in ((60.0, 0.5), (-150.0, 2.0), (-30.0, 1.3)):
        err = PathError(ys, 0.0, 0.0, 0.3, k, 20.0, 0.0, 100.0 - ys, 0)
        assert curvature_feedforward(err, True) == pytest.approx(k / f * 400.0 * math.cos(0.3))
    # a crab needs both speeds above 1e-6 m/s: 1e-6 m/s over the ground has none ...
    err = PathError(0.0, 0.0, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0, 0.0, 3.0)
    assert air_data(err).crab_rad == 0.0
    # ... nor has an airspeed of exactly 1e-6 m/s (2 m/s north in a 2 m/s north wind, 1e-6
    # m/s of it from the east)
    err = PathError(0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0, 2.0, 1e-6)
    assert air_data(err).airspeed_m_s == 1e-6 and air_data(err).crab_rad == 0.0


def _pd_reference(err: PathError, k_y: float, k_v: float, capture: float, a_cap: float):
    """a = -(k_y ys_eff + k_v V_ys) of a PD law fed by bounded_feedback without wind, turn
    radius or approach speed (its docstring): the approach bounded by min(c |ys|, V_g sin
    capture, sqrt(2 a |ys|)), c = k_y / k_v, when both gains are positive; beyond 90 deg of
    course error the full turn k_v (V_g + c |ys_eff|) the short way to the capture course."""
    ys, e, vg = err.ys_m, err.course_error_rad, err.ground_speed_m_s
    vs = vg * math.sin(capture)
    ys_eff = ys
    pos = k_y > 0.0 and k_v > 0.0
    if pos:
        c = k_y / k_v
        vs = min(math.sqrt(2.0 * a_cap * abs(ys)), vs)
        if vs < c * abs(ys):
            ys_eff = vs / c if ys >= 0.0 else -vs / c
    v_ys = err.v_ys_m_s
    if abs(e) > 0.5 * math.pi:
        gamma = math.asin(max(min(vs / vg, 1.0), -1.0)) if vg > 0.0 else capture
        target = -gamma if ys >= 0.0 else gamma
        hold = vg + (k_y / k_v * abs(ys_eff) if k_v > 0.0 else 0.0)
        v_ys = -hold if _wrap_ref(target - e) > 0.0 else hold
    return -(k_y * ys_eff + k_v * v_ys)


def _pd_laws():
    yield LinearLaw()
    yield PaperLqrLaw()
    yield LinearLaw(damping=0.0)
    yield LinearLaw(k_y=0.0)
    yield PaperLqrLaw(d_b_m=0.0)
    rng = random.Random(23)
    for _ in range(8):
        yield LinearLaw(k_y=rng.uniform(0.01, 1.0), damping=rng.uniform(0.3, 2.0),
                        capture_angle_rad=math.radians(rng.uniform(20.0, 70.0)),
                        capture_accel_m_s2=rng.uniform(0.5, 6.0))
        yield PaperLqrLaw(d_b_m=rng.uniform(3.0, 30.0), r0=rng.choice([0.1, 1.0, 10.0]),
                          q2=rng.uniform(0.1, 3.0), q1_max=rng.uniform(1.5, 12.0),
                          capture_angle_rad=math.radians(rng.uniform(20.0, 70.0)),
                          capture_accel_m_s2=rng.uniform(0.5, 6.0))


@pytest.mark.parametrize("law", list(_pd_laws()), ids=lambda law: law.name)
def test_linear_and_paper_laws_match_the_reference(law) -> None:
    for err in _lqr_errors(300, 43):
        if isinstance(law, LinearLaw):
            k_y = law.k_y
            k_v = 2.0 * law.damping * math.sqrt(k_y)
            q1 = math.nan
        else:  # eq. 17 with the signed ys, held at q1_max where undefined; eq. 15 as printed
            gap = law.d_b_m - err.ys_m
            q1 = law.q1_max if gap <= law.d_b_m / law.q1_max else law.d_b_m / gap
            k_y = q1 / law.r0
            k_v = math.sqrt(law.q2 ** 2 + 2.0 * law.r0 * q1) / law.r0
        want = _pd_reference(err, k_y, k_v, law.capture_angle_rad, law.capture_accel_m_s2)
        got = law.step(err, 0.3, 0.1)
        assert got.accel_m_s2 == pytest.approx(want, rel=1e-9, abs=1e-9), err
        assert got.memory == 0.0
        assert got.q1 == pytest.approx(q1, rel=1e-12, nan_ok=True)


def _edge_errors():
    """Hand-built errors at the laws' thresholds (each exact in floating point)."""
    h = 0.5 * math.pi
    yield PathError(40.0, -30.0, 0.0, -h, 0.0, 30.0, 0.0, 0.0, 0)  # square to it, closing
    yield PathError(-40.0, 30.0, 0.0, h, 0.0, 30.0, 0.0, 0.0, 0)
    yield PathError(40.0, 30.0, 0.0, h, 0.0, 30.0, 0.0, 0.0, 0)  # square to it, going away
    yield PathError(5.0, 0.1, 0.0, 0.005, 0.0, 20.0, 0.0, 0.0, 0)  # half the band exactly
    yield PathError(-2.0, 0.15, 0.0, 0.0075, 0.0, 20.0, 0.0, 0.0, 0)  # V_ys at 0.15 exactly
    yield PathError(-2.0, -0.15, 0.0, -0.0075, 0.0, 20.0, 0.0, 0.0, 0)
    yield PathError(2.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0, 10.0, 0.0)  # wind = airspeed
    yield PathError(2.0, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0, 10.0, 0.0)  # no airspeed
    yield PathError(2.0, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0, 9.5, 0.0)  # airspeed 0.5 m/s
    yield PathError(0.0, 0.0, 0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0)  # turning round, no speed
    # no airspeed at all in a cross wind blowing away from the path (10 m/s east over a
    # northbound path, flying with it): a negative approach speed, on the path itself
    yield PathError(0.0, 10.0, 0.0, h, 0.0, 10.0, 0.0, 0.0, 0, 10.0 * math.cos(h),
                    10.0 * math.sin(h))
    yield PathError(0.0, 12.0, 0.0, 2.5, 0.0, 20.0, 0.0, 0.0, 0)  # turning round on the path
    for ys in (0.5, -0.5, 1.0, -0.8, 0.2):  # closing fast right by the path
        yield PathError(ys, -20.0 * math.sin(1.2) * math.copysign(1.0, ys), 0.0,
                        -1.2 * math.copysign(1.0, ys), 0.0, 20.0, 0.0, 0.0, 0)
    rng = random.Random(5)
    for _ in range(300):  # slow, in light wind, near the path, turning round
        vg, w, wd = rng.uniform(0.0, 3.0), rng.uniform(0.0, 2.5), rng.uniform(-math.pi, math.pi)
        e = rng.uniform(0.5 * math.pi, math.pi) * rng.choice([1.0, -1.0])
        yield PathError(rng.uniform(-3.0, 3.0), vg * math.sin(e), rng.uniform(-math.pi, math.pi),
                        e, 0.0, vg, 0.0, 0.0, 0, w * math.cos(wd), w * math.sin(wd))


EDGE_LQR = [LqrLaw(), LqrLaw(wind_aware=False), LqrLaw(feedforward=False),
            LqrLaw(r0=0.01, q2=0.1, capture_accel_m_s2=0.5, wind_aware=False),
            LqrLaw(r0=0.01, q2=0.1, capture_accel_m_s2=0.5),
            LqrLaw(integral_gain_1_s3=0.0)]


@pytest.mark.parametrize("law", EDGE_LQR, ids=lambda law: "")
def test_lqr_at_its_thresholds(law) -> None:
    for err in _edge_errors():
        for memory in (0.0, 0.3, 1.0):  # 1.0: beyond the trim's limit, as handed back
            a, trim, q1 = lqr_reference(law, err, memory, 0.1)
            got = law.step(err, memory, 0.1)
            assert got.accel_m_s2 == pytest.approx(a, rel=1e-9, abs=1e-9), (err, memory)
            assert got.memory == pytest.approx(trim, rel=1e-12, abs=1e-12), (err, memory)
    # closed forms: wind exactly at the airspeed (10 m/s north over 20 m/s north): the nose
    # into the wind (south), 0.5 V_a pi, no trim
    got = LqrLaw().step(PathError(2.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0, 10.0, 0.0), 0.3,
                        0.1)
    assert (abs(got.accel_m_s2), got.memory) == (pytest.approx(0.5 * 10.0 * math.pi), 0.0)
    assert got.q1 == pytest.approx(10.0 / 8.0)


@pytest.mark.parametrize("law", [LinearLaw(), PaperLqrLaw(), LinearLaw(damping=0.0)],
                         ids=lambda law: law.name)
def test_linear_and_paper_laws_at_their_thresholds(law) -> None:
    for err in _edge_errors():
        if isinstance(law, LinearLaw):
            k_y, k_v = law.k_y, 2.0 * law.damping * math.sqrt(law.k_y)
        else:
            gap = law.d_b_m - err.ys_m
            q1 = law.q1_max if gap <= law.d_b_m / law.q1_max else law.d_b_m / gap
            k_y, k_v = q1 / law.r0, math.sqrt(law.q2 ** 2 + 2.0 * law.r0 * q1) / law.r0
        want = _pd_reference(err, k_y, k_v, law.capture_angle_rad, law.capture_accel_m_s2)
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_bounded_feedback_called_directly() -> None:
    # (ys, V_ys) handed back: without damping gain, turning round holds V_ys at -/+V_g
    err = PathError(30.0, 10.0, 0.0, 2.5, 0.0, 20.0, 0.0, 0.0, 0)
    ys, v_ys = bounded_feedback(err, 0.2, 0.0, math.radians(45.0), 3.4)
    assert ys == 30.0 and abs(v_ys) == 20.0
    # an approach speed above the ground speed: the capture course is square to the path
    # (asin of at most 1); 2.5 rad off the path course (30 m right) turns right, the short
    # way to -90 deg
    ys, v_ys = bounded_feedback(err, 0.2, 0.6, math.radians(45.0), 30.0, approach_m_s=25.0)
    assert v_ys == pytest.approx(-(20.0 + 0.2 / 0.6 * abs(ys)))
    # with a turn radius and no drift given, none: the same as a drift of 0
    for r in (5.0, 22.0, 40.0, 200.0):  # 22 m at 2 rad: the centre 0.9 m inside r
        for e in (2.0, -2.0, 3.0, -2.9):
            err = PathError(30.0, 20.0 * math.sin(e), 0.0, e, 0.0, 20.0, 0.0, 0.0, 0)
            assert bounded_feedback(err, 0.2, 0.6, 0.7, 3.4, turn_radius_m=r) == \
                bounded_feedback(err, 0.2, 0.6, 0.7, 3.4, turn_radius_m=r, drift_m_rad=0.0)
            right = _round_right(30.0, e, math.asin(min(20.0 * math.sin(0.7), 20.0) / 20.0),
                                 r, 0.0)
            v_ys = bounded_feedback(err, 0.2, 0.6, 0.7, 3.4, turn_radius_m=r)[1]
            assert (v_ys < 0.0) == right, (r, e)


def test_turning_round_and_braking_at_exact_ties() -> None:
    # bounded_feedback with a 50 m turn radius, no drift, 2 rad off the path course (sin 0.9:
    # not closing): the toward-turn's centre |ys| + 50 cos(2) from the path; exactly r is
    # near (turn toward the path: right, V_ys held at -hold), exactly 2 r is not (the short
    # way, to -gamma: left)
    c2 = 50.0 * math.cos(2.0)
    for ys, right in ((70.80734182735712, True), (120.80734182735712, False)):
        assert ys + c2 == (50.0 if right else 100.0)
        err = PathError(ys, 20.0 * math.sin(2.0), 0.0, 2.0, 0.0, 20.0, 0.0, 0.0, 0)
        v_ys = bounded_feedback(err, 0.2, 0.6, 0.7, 3.4, turn_radius_m=50.0)[1]
        assert (v_ys < 0.0) is right
    # on the path (ys = 0 counts as right of it) 2.5 rad off, turning round: the short way
    # to -gamma is right; without a damping gain V_ys is held at -V_g
    err = PathError(0.0, 20.0 * math.sin(2.5), 0.0, 2.5, 0.0, 20.0, 0.0, 0.0, 0)
    assert bounded_feedback(err, 0.2, 0.0, math.radians(45.0), 3.4)[1] == -20.0
    # the braking feed-forward needs the braking curve strictly below the capture speed and
    # the law's own line: at either tie it is off (lqr without wind: a = the PD demand)
    law = LqrLaw(wind_aware=False)
    k_y, k_v = lqr_gains(2.0, 2.0, 10.0)
    cap = 30.0 * math.sin(math.radians(45.0))
    for mag, hair in ((66.17647058823528, -1e-9), (28.303488089144977, 1e-9)):
        v_brake = math.sqrt(2.0 * 3.4 * mag)
        assert v_brake == cap or v_brake == k_y / k_v * mag
        err = PathError(mag, 30.0 * math.sin(-1.2), 0.0, -1.2, 0.0, 30.0, 0.0, 0.0, 0)
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a, rel=1e-12)
        # a hair inside the curve's range (nearer the path, farther out) it is on: + 3.4
        err = err._replace(ys_m=mag * (1.0 + hair))
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a + 3.4, abs=1e-6)
    # and closing exactly at the 45 deg capture speed is not faster than it, in a batch
    # beside a run that does close faster
    base = 30.0 * math.sin(math.radians(45.0))
    errs = [PathError(40.0, -base, 0.0, -0.25 * math.pi, 0.0, 30.0, 0.0, 0.0, 0),
            PathError(40.0, 30.0 * math.sin(-1.2), 0.0, -1.2, 0.0, 30.0, 0.0, 0.0, 0)]
    cols = PathError(*[np.array([getattr(e, f) for e in errs], dtype=float)
                       for f in PathError._fields])
    for law in (LqrLaw(), LqrLaw(wind_aware=False)):
        out = law.step(cols, np.zeros(2), 0.1, NUMPY)
        for i, e in enumerate(errs):
            a, _, _ = lqr_reference(law, e, 0.0, 0.1)
            assert float(out.accel_m_s2[i]) == pytest.approx(a, rel=1e-9), (law, i)
    # L1's turn distance below 1.1 m/s: zeta T V_g / pi down to 0.1 m/s
    assert L1Law().switch_distance_m(0.5) == pytest.approx(0.75 * 17.0 * 0.5 / math.pi)
    assert L1Law().switch_distance_m(0.0) == pytest.approx(0.75 * 17.0 * 0.1 / math.pi)


def test_lqr_closes_at_0999_of_the_square_speed_in_an_adverse_cross_wind() -> None:
    """_SQUARE_SHARE: 300 m right of a northbound path at 20 m/s airspeed, a 10 m/s wind
    blowing east (away from the path, w_toward = -10): the 45-deg capture speed V_a sin 45 - 10
    = 4.1 m/s would barely close, so the approach is 0.999 (V_a + w_toward) = 9.99 m/s, the
    air heading 88 deg to the path (asin(19.99 / 20)), just short of square (where the braking
    budget's cos(heading) would be 0). The law settles where V_ys = -approach: its demand is 0
    closing at 9.99 m/s, and not at the full 10 m/s square to the path would give."""
    law = LqrLaw()
    leg = Line(0.0, 0.0, 1000.0, 0.0)
    for share, zero in ((0.999, True), (1.0, False), (0.998, False)):
        g_e = -share * 10.0  # closing speed share x (V_a + w_toward), V_a = 20
        g_n = math.sqrt(400.0 - (g_e - 10.0) ** 2)
        err = line_error(leg, 500.0, 300.0, g_n, g_e)._replace(wind_e_m_s=10.0)
        assert air_data(err).airspeed_m_s == pytest.approx(20.0, rel=1e-12)
        assert air_data(err).wind_toward_m_s == -10.0
        a = law.step(err, 0.0, 0.1).accel_m_s2
        if zero:
            assert a == pytest.approx(0.0, abs=1e-9)
        else:  # 0.01 m/s off it: k_v x 0.01 x the gain held at cos(45 deg) / 0.3 (both
            # the ground and the air course are steeper than their floors), + right when
            # closing too fast, toward the path (left) when too slow
            k_v = lqr_gains(2.0, 2.0, 10.0)[1]
            want = k_v * 0.01 * math.cos(math.radians(45.0)) / 0.3
            assert a == pytest.approx(want if share > 0.999 else -want, rel=1e-6)
def _downwind_window_errors(law: LqrLaw, n: int, seed: int):
    """On a windy circle (either way round), on or near the path, the path course within a
    window whose 1.5 s sweep holds the downwind course and whose ends need less than the
    limit while the downwind point needs a hair more (|kappa| (V_a + W)^2 = 1.0005-1.02 of
    it): where only the downwind peak decides the early limit."""
    rng = random.Random(seed)
    lim = law.accel_limit_m_s2
    for _ in range(n):
        va = rng.uniform(15.0, 30.0)
        w = rng.choice([rng.uniform(0.3, 1.0), rng.uniform(2.0, 12.0)])
        wd = rng.uniform(-math.pi, math.pi)
        sign = rng.choice([1.0, -1.0])
        kappa = sign * rng.uniform(1.0005, 1.02) * lim / (va + w) ** 2
        vg = va + w * rng.uniform(0.9, 1.0)
        sweep = abs(kappa) * vg * laws.PREBANK_S
        # the path course: downwind minus a share of the sweep, the circle's way
        chi_p = _wrap_ref(wd - sign * rng.uniform(0.0, 1.0) * sweep)
        e = rng.choice([0.0, rng.uniform(-0.2, 0.2)])
        ys = rng.choice([0.0, rng.uniform(-9.0, 9.0)])
        yield PathError(ys, rng.choice([0.0, vg * math.sin(e)]), chi_p, e, kappa, vg, 0.0,
                        1.0 / abs(kappa), 0, w * math.cos(wd), w * math.sin(wd))


@pytest.mark.parametrize("law", [LqrLaw(), LqrLaw(accel_limit_m_s2=4.0, d_b_m=20.0)],
                         ids=lambda law: "")
def test_lqr_flies_the_limit_where_only_the_downwind_peak_needs_it(law) -> None:
    decided = 0
    for err in _downwind_window_errors(law, 400, 47):
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        got = law.step(err, 0.0, 0.1).accel_m_s2
        assert got == pytest.approx(a, rel=1e-9, abs=1e-9), err
        decided += abs(got) == pytest.approx(law.accel_limit_m_s2, rel=1e-12)
    assert decided > 40  # the early limit did come from the peak in many of them


def test_the_early_limit_at_its_thresholds() -> None:
    law = LqrLaw()
    lim = law.accel_limit_m_s2
    # still air: the need is kappa V_a^2 everywhere; exactly the limit is not more than it
    va = 25.0
    assert 0.010992 * va * va == lim  # a 91 m circle at 25 m/s
    for k, want_limit in ((0.010992, False), (0.0111, True)):
        err = PathError(6.0, 0.0, 0.0, 0.0, k, va, 0.0, 1.0 / k - 6.0, 0)  # (course 0: exact)
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        got = law.step(err, 0.0, 0.1).accel_m_s2
        assert got == pytest.approx(a, rel=1e-9) and (got == lim) is want_limit
    # on the path means within d_b (10 m) and the capture angle (45 deg), both exclusive
    for ys, e in ((10.0, 0.0), (-10.0, 0.0), (6.0, math.radians(45.0)),
                  (6.0, -math.radians(45.0)), (9.99, 0.7)):
        err = PathError(ys, 0.0, 0.3, e, 0.0111, va, 0.0, 90.0, 0)
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a, rel=1e-9), (ys, e)
    # a 1 m circle at 2.7 m/s needs 7.3 m/s^2: the limit, though the law (8 m inside,
    # turning out at 0.6 rad) asks less
    err = PathError(8.0, 2.7 * math.sin(0.6), 0.0, 0.6, 1.0, 2.7, 0.0, 1.0, 0)
    a, _, _ = lqr_reference(law, err, 0.0, 0.1)
    assert law.step(err, 0.0, 0.1).accel_m_s2 == a == lim
    # and in a 2 m/s wind the need's lead applies on a 1 m circle too (curvature 1 exactly)
    for e in (0.0, 0.3, -0.3):
        err = PathError(0.2, 0.0, 0.0, e, 1.0, 3.0, 0.0, 0.8, 0, -2.0, 0.5)
        a, _, _ = lqr_reference(law, err, 0.0, 0.1)
        assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a, rel=1e-9), e


def test_ground_speed_along_at_its_edges() -> None:
    # a cross wind 0.01 m/s under the airspeed leaves sqrt(V_a^2 - w_c^2) = 0.447 m/s along
    vg, c = ground_speed_along(0.0, 10.0, 0.0, 9.99)
    assert (vg, c) == pytest.approx((math.sqrt(0.1999), math.sqrt(0.1999) / 10.0), rel=1e-9)
    # at or above the airspeed the course cannot be held: no speed along it, no crab cosine
    assert ground_speed_along(0.0, 10.0, 0.0, 12.0) == (0.0, 0.0)
    # half a metre per second of airspeed: 0.3 along in 0.3 of tail wind, cos(crab) 0.6
    assert ground_speed_along(0.0, 0.5, 0.3, 0.4) == pytest.approx((0.6, 0.6), rel=1e-12)


def test_no_lead_where_holding_the_path_course_makes_no_ground_speed() -> None:
    """The need's lead is the need ahead over the need here, taken as 1 where the need here is
    1e-9 m/s^2 or less: a 20 m/s airspeed in a wind of 19 m/s across a northbound circle's
    course and 6.245 m/s against it (1.7e-4 m/s short of the root sqrt(V_a^2 - 19^2)) holds
    that course at 1.7e-4 m/s over the ground, while the vehicle, crabbing 0.1 m/s toward
    the right, drifts north at 0.3 m/s. A course 1 mrad further round would make 0.019 m/s:
    a ratio of 1e4 if it were taken."""
    va, we = 20.0, 19.0
    wn = -math.sqrt(va * va - we * we) + 1.732e-4
    an, ae = math.sqrt(va * va - 18.9 ** 2), -18.9  # the air velocity
    gn, ge = wn + an, we + ae
    for k in (0.01, 0.010408940655197645):  # the need here under 1e-9 and exactly 1e-9
        err = PathError(0.0, ge, 0.0, math.atan2(ge, gn), k, math.hypot(gn, ge), 0.0,
                        1.0 / k, 0, wn, we)
        air = air_data(err)
        assert air.airspeed_m_s == 20.0 and air.wind_m_s < air.airspeed_m_s  # no excess
        here = circle_need_accel(k, 0.0, air.airspeed_m_s, wn, we)
        assert here <= 1e-9 and (here == 1e-9) is (k > 0.01)
        for law in (LqrLaw(), LqrLaw(accel_limit_m_s2=20.0)):
            a, _, _ = lqr_reference(law, err, 0.0, 0.1)
            assert law.step(err, 0.0, 0.1).accel_m_s2 == pytest.approx(a, rel=1e-9, abs=1e-12)
