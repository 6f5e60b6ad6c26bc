"""The laws against references written independently of them.

- L1: ArduPilot's AP_L1_Control ``update_waypoint`` and ``update_loiter`` transcribed here in
  its own NE-vector form (``%`` is a.x b.y - a.y b.x, x north, y east), not the (along, right)
  form the product uses; positive lateral acceleration rolls right, as Plane's nav_roll.
  Left out on both sides, as the product documents: "prevent indecision" (it needs a previous
  Nu) and the "passed B by 3 s" branch (missions switch legs at the end plane).
- LQR (its still-air core): the gains from scipy's Riccati solver, q1 from the notes'
  corrected eq. 17, the bounded feedback from its specification (approach speed min(c|ys|,
  V sin 45 deg, sqrt(2 a |ys|)), the short-way turn beyond 90 deg), the feed-forward
  kappa' V^2 cos(e) for |e| < 90 deg with kappa' the concentric circle's curvature.
- The paper's law as printed, and the linear law, from their formulas.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_are

from companion.core.guidance import BankLimits, guidance_update
from companion.core.laws import (
    L1Law,
    LinearLaw,
    LqrLaw,
    PaperLqrLaw,
    curvature_feedforward,
)
from companion.core.path import Line, Mission, Orbit, PathError, segment_error

NO_LIMIT = BankLimits(math.radians(89.0), 0.0)


def cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


# ArduPilot's AP_L1_Control (update_waypoint, update_loiter) in its own vector form: positions
# and the ground velocity vector, a % b = a.n b.e - a.e b.n (cross), its crosstrack error
# positive to the left; one reference for this file and test_core_mut.


def l1_waypoint_reference(law: L1Law, p1, p2, pos, vel, integ: float, dt: float):
    """(lateral acceleration, integrator) of update_waypoint, without its indecision and
    'passed B' branches (left out on purpose: see L1Law)."""
    v = np.array(vel, dtype=float)
    gs = float(np.linalg.norm(v))
    if gs < 0.1:  # ArduPilot: a small ground speed vector along the course
        v = v / gs * 0.1 if gs > 0.0 else np.array([0.1, 0.0])
        gs = 0.1
    k_l1 = 4.0 * law.damping ** 2
    l1 = max(law.damping * law.period_s * gs / math.pi, 0.1)
    ab = np.subtract(p2, p1)
    ab = ab / np.linalg.norm(ab)
    a_air = np.subtract(pos, p1)
    wp_a = float(np.linalg.norm(a_air))
    along = float(a_air @ ab)
    if wp_a > l1 and along / max(wp_a, 1.0) < -0.7071:
        u = a_air / wp_a
        nu = math.atan2(cross(v, -u), float(v @ -u))
    else:
        nu2 = math.atan2(cross(v, ab), float(v @ ab))
        nu1 = math.asin(min(max(cross(a_air, ab) / l1, -0.7071), 0.7071))
        if law.xtrack_i_gain <= 0.0:
            integ = 0.0
        elif abs(nu1) < math.radians(5.0):
            integ = min(max(integ + nu1 * law.xtrack_i_gain * dt, -0.1), 0.1)
        nu = nu1 + integ + nu2
    nu = min(max(nu, -0.5 * math.pi), 0.5 * math.pi)
    return k_l1 * gs * gs / l1 * math.sin(nu), integ


def l1_loiter_reference(law: L1Law, centre, radius: float, clockwise: bool, pos, vel):
    v = np.array(vel, dtype=float)
    gs = max(float(np.linalg.norm(v)), 0.1)
    direction = 1.0 if clockwise else -1.0
    omega = 2.0 * math.pi / law.period_s
    kx, kv = omega * omega, 2.0 * law.damping * omega
    k_l1 = 4.0 * law.damping ** 2
    l1 = law.damping * law.period_s * max(gs, 1.0) / math.pi
    a_air = np.subtract(pos, centre)
    u = a_air / np.linalg.norm(a_air)
    xtrack_vel_cap = cross(u, v)
    ltrack_vel_cap = -float(v @ u)
    nu = min(max(math.atan2(xtrack_vel_cap, ltrack_vel_cap), -0.5 * math.pi), 0.5 * math.pi)
    cap = k_l1 * gs * gs / l1 * math.sin(nu)
    xtrack_err = float(np.linalg.norm(a_air)) - radius
    pd = xtrack_err * kx - ltrack_vel_cap * kv
    vel_tangent = xtrack_vel_cap * direction
    if ltrack_vel_cap < 0.0 and vel_tangent < 0.0:  # flying the wrong way round
        pd = max(pd, 0.0)
    circ = direction * (pd + vel_tangent ** 2 / max(0.5 * radius, radius + xtrack_err))
    return cap if xtrack_err > 0.0 and direction * cap < direction * circ else circ


coord = st.floats(-3000.0, 3000.0)
speed = st.floats(1.0, 45.0)
angle = st.floats(-math.pi, math.pi)
l1_params = st.tuples(st.floats(10.0, 30.0), st.floats(0.6, 1.0))


@given(an=coord, ae=coord, bn=coord, be=coord, pn=coord, pe=coord, vg=speed, chi=angle,
       params=l1_params, i_gain=st.sampled_from([0.0, 0.02, 0.1]),
       mem=st.floats(-0.1, 0.1), dt=st.floats(0.0, 0.1))
def test_l1_waypoint_is_ardupilots(an, ae, bn, be, pn, pe, vg, chi, params, i_gain, mem,
                                   dt) -> None:
    a, b, p = np.array([an, ae]), np.array([bn, be]), np.array([pn, pe])
    assume(np.hypot(*(b - a)) > 10.0)
    ab = (b - a) / np.hypot(*(b - a))
    assume(float((p - a) @ ab) <= np.hypot(*(b - a)))  # not past B: no leg switch
    v = vg * np.array([math.cos(chi), math.sin(chi)])
    # not exactly backwards along the leg or away from A: atan2's branch cut, where +pi and
    # -pi are both right (ArduPilot's prevent-indecision picks one from history)
    u = (p - a) / max(float(np.hypot(*(p - a))), 1e-9)
    assume(abs(cross(v, ab)) > 1e-6 * vg or float(v @ ab) > 0)
    assume(abs(cross(v, -u)) > 1e-6 * vg or float(v @ -u) > 0)
    period, damping = params
    law = L1Law(period_s=period, damping=damping, xtrack_i_gain=i_gain)
    res = guidance_update(Mission((Line(an, ae, bn, be),)), 0, pn, pe, float(v[0]),
                          float(v[1]), law, mem, 0.0, dt, NO_LIMIT)
    want, want_i = l1_waypoint_reference(law, a, b, p, v, mem, dt)
    assert res.accel_m_s2 == pytest.approx(want, rel=1e-4, abs=1e-4)
    assert res.memory == pytest.approx(want_i, abs=1e-9)


@given(cn=coord, ce=coord, r=st.floats(30.0, 2000.0), cw=st.booleans(),
       dist=st.floats(0.05, 3.0), bearing=angle, vg=speed, chi=angle, params=l1_params)
def test_l1_loiter_is_ardupilots(cn, ce, r, cw, dist, bearing, vg, chi, params) -> None:
    c = np.array([cn, ce])
    p = c + dist * r * np.array([math.cos(bearing), math.sin(bearing)])
    v = vg * np.array([math.cos(chi), math.sin(chi)])
    u = (p - c) / np.hypot(*(p - c))
    assume(abs(cross(u, v)) > 1e-6 * vg or float(v @ u) < 0)  # the branch cut, as above
    period, damping = params
    law = L1Law(period_s=period, damping=damping)
    res = guidance_update(Mission((Orbit(cn, ce, r, cw),)), 0, float(p[0]), float(p[1]),
                          float(v[0]), float(v[1]), law, 0.0, 0.0, 0.02, NO_LIMIT)
    want = l1_loiter_reference(law, c, r, cw, p, v)
    assert res.accel_m_s2 == pytest.approx(want, rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("clockwise", [True, False])
def test_l1_on_the_circle_asks_for_the_centripetal_acceleration(clockwise) -> None:
    # On the circle, flying its tangent the right way: the PD term is 0 and the demand is
    # V^2 / R towards the centre: + (right) clockwise, - (left) counter-clockwise.
    r, vg = 300.0, 25.0
    orbit = Orbit(0.0, 0.0, r, clockwise)
    ve = vg if clockwise else -vg  # at the northmost point, clockwise flies east
    res = guidance_update(Mission((orbit,)), 0, r, 0.0, 0.0, ve, L1Law(), 0.0, 0.0, 0.02,
                          NO_LIMIT)
    assert res.accel_m_s2 == pytest.approx((1 if clockwise else -1) * vg * vg / r, rel=1e-9)


# ---- LQR, the paper's law, the linear law -----------------------------------------------

def riccati_gains(q1: float, q2: float, r0: float) -> tuple[float, float]:
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [-1.0]])
    p = solve_continuous_are(a, b, np.diag([q1 * q1, q2 * q2]), np.array([[r0]]))
    k = -(b.T @ p) / r0
    return float(k[0, 0]), float(k[0, 1])


def bounded(ys, v_ys, e, vg, k_y, k_v, capture_rad, accel):
    """The specification: approach speed min(c|ys|, V sin(capture), sqrt(2 a |ys|)) with
    c = k_y / k_v; beyond 90 deg of course error the full turn demand k_v V, the short way
    round to the capture course (path course -/+ asin(approach / V), toward the path)."""
    c = k_y / k_v
    cap = vg * math.sin(capture_rad)
    vs = min(c * abs(ys), cap, math.sqrt(2.0 * accel * abs(ys)))
    ys_eff = math.copysign(vs / c, ys) if ys else 0.0
    if abs(e) > math.pi / 2:
        gamma = math.asin(min(min(cap, math.sqrt(2.0 * accel * abs(ys))) / vg, 1.0))
        target = -gamma if ys >= 0 else gamma
        turn = (target - e + math.pi) % (2 * math.pi) - math.pi  # + : right is shorter
        hold = vg + c * abs(ys_eff)
        v_ys = -hold if turn > 0 else hold
    return ys_eff, v_ys


errors = st.builds(
    lambda ys, vg, e, kappa: PathError(ys, vg * math.sin(e), 0.0, e, kappa, vg, 0.0, 0.0, 0),
    st.floats(-500.0, 500.0), st.floats(0.5, 45.0), angle,
    st.sampled_from([0.0, 1 / 600.0, -1 / 600.0, 1 / 150.0]))


@given(err=errors, d_b=st.floats(2.0, 50.0), r0=st.floats(0.5, 40.0), q2=st.floats(0.2, 5.0),
       q1_max=st.floats(1.2, 10.0), accel=st.floats(0.5, 6.0), ff=st.booleans())
def test_lqr_is_the_riccati_law_with_its_bounds(err, d_b, r0, q2, q1_max, accel, ff) -> None:
    # the still-air core of the law: no wind estimate (so no far capture, crab or excess
    # wind), no trim, no braking feed-forward, a bank limit too high to cut the braking
    law = LqrLaw(d_b_m=d_b, r0=r0, q2=q2, q1_max=q1_max, capture_accel_m_s2=accel,
                 feedforward=ff, wind_aware=False, integral_gain_1_s3=0.0,
                 brake_feedforward=0.0, accel_limit_m_s2=1e9)
    out = law.step(err, 0.0, 0.02)
    q1 = min(q1_max, d_b / (d_b - abs(err.ys_m))) if abs(err.ys_m) < d_b else q1_max
    k_y, k_v = riccati_gains(q1, q2, r0)
    ys, v_ys = bounded(err.ys_m, err.v_ys_m_s, err.course_error_rad, err.ground_speed_m_s,
                       k_y, k_v, math.radians(45.0), accel)
    want = -(k_y * ys + k_v * v_ys)
    if ff and abs(err.course_error_rad) < math.pi / 2:
        # the curvature of the concentric circle through the vehicle, within 0.5-2 kappa
        k = err.curvature_1_m
        k /= min(max(1.0 - k * err.ys_m, 0.5), 2.0)
        want += k * err.ground_speed_m_s ** 2 * math.cos(err.course_error_rad)
    assert out.q1 == pytest.approx(q1, rel=1e-9)
    assert out.accel_m_s2 == pytest.approx(want, rel=1e-6, abs=1e-6)


@given(err=errors, d_b=st.floats(2.0, 50.0), r0=st.floats(0.5, 40.0), q2=st.floats(0.2, 5.0),
       q1_max=st.floats(1.2, 10.0))
def test_paper_law_is_the_printed_formula(err, d_b, r0, q2, q1_max) -> None:
    law = PaperLqrLaw(d_b_m=d_b, r0=r0, q2=q2, q1_max=q1_max)
    out = law.step(err, 0.0, 0.02)
    gap = d_b - err.ys_m  # eq. 17 as printed: the signed ys; held at q1_max where undefined
    q1 = d_b / gap if gap > d_b / q1_max else q1_max
    k_y, k_v = q1 / r0, math.sqrt(q2 * q2 + 2.0 * r0 * q1) / r0  # eq. 15, last line
    ys, v_ys = bounded(err.ys_m, err.v_ys_m_s, err.course_error_rad, err.ground_speed_m_s,
                       k_y, k_v, math.radians(45.0), 3.4)
    assert out.q1 == pytest.approx(q1, rel=1e-9)
    assert out.accel_m_s2 == pytest.approx(-(k_y * ys + k_v * v_ys), rel=1e-6, abs=1e-6)


@given(err=errors, k_y=st.floats(0.001, 1.0), zeta=st.floats(0.3, 2.0))
def test_linear_law_is_pd_on_the_bounded_error(err, k_y, zeta) -> None:
    out = LinearLaw(k_y=k_y, damping=zeta).step(err, 0.0, 0.02)
    k_v = 2.0 * zeta * math.sqrt(k_y)
    ys, v_ys = bounded(err.ys_m, err.v_ys_m_s, err.course_error_rad, err.ground_speed_m_s,
                       k_y, k_v, math.radians(45.0), 3.4)
    assert out.accel_m_s2 == pytest.approx(-(k_y * ys + k_v * v_ys), rel=1e-6, abs=1e-6)
    assert math.isnan(out.q1)


def test_linear_law_defaults_are_the_linearised_l1() -> None:
    law = LinearLaw()
    assert law.k_y == pytest.approx((2.0 * math.pi / 17.0) ** 2)
    assert law.damping == 1.0


@pytest.mark.parametrize("e_deg, factor", [(0.0, 1.0), (60.0, 0.5), (-60.0, 0.5),
                                           (89.0, math.cos(math.radians(89.0))),
                                           (91.0, 0.0), (120.0, 0.0), (-150.0, 0.0)])
def test_feedforward_is_kappa_v2_cos_e_and_off_beyond_90_deg(e_deg, factor) -> None:
    e = math.radians(e_deg)
    for kappa in (1 / 600.0, -1 / 300.0):
        err = PathError(0.0, 0.0, 0.0, e, kappa, 25.0, 0.0, 0.0, 0)
        assert curvature_feedforward(err) == pytest.approx(kappa * 625.0 * factor, abs=1e-12)
    assert curvature_feedforward(PathError(0.0, 0.0, 0.0, e, 0.0, 25.0, 0.0, 0.0, 0)) == 0.0


def test_the_lqr_holds_a_windless_orbit_by_feedforward_alone() -> None:
    # on the circle, on its tangent: feedback 0, the demand is the centripetal V^2 / R
    err = segment_error(Orbit(0.0, 0.0, 600.0, True), 600.0, 0.0, 0.0, 25.0)
    assert LqrLaw().step(err, 0.0, 0.02).accel_m_s2 == pytest.approx(625.0 / 600.0)
    assert LqrLaw(feedforward=False).step(err, 0.0, 0.02).accel_m_s2 == pytest.approx(0.0)
