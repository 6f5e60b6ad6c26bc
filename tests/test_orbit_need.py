"""A circle's bank need in wind, and what `lqr` does with it: the need fed forward ahead of the
bank's lag, the limit flown early before a downwind side that needs more than it; and the
campaign's max |ys| after capture, taken from the end of the approach.

The need is checked against the wind triangle solved independently (scipy's root finder for
the heading that holds a course) and differentiated numerically: the air-frame acceleration a
bank gives is V_a dpsi/dt."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from test_guidance_beyond import fly

from companion.app.campaign import run_metrics
from companion.config.settings import build_law
from companion.core import laws, path
from companion.core.guidance import BankLimits
from companion.core.laws import circle_need_accel, ground_speed_along
from companion.core.path import (
    Line,
    Mission,
    PathError,
    corner,
    orbit_bank_need_rad,
    track_mission,
)

G = 9.80665
LIMIT = math.radians(35.0)


def heading_for_course(course: float, va: float, wn: float, we: float) -> float:
    """The heading whose air velocity plus the wind points along ``course`` (root finding)."""
    def side(psi: float) -> float:
        gn, ge = va * math.cos(psi) + wn, va * math.sin(psi) + we
        return -gn * math.sin(course) + ge * math.cos(course)  # ground velocity across course
    return brentq(side, course - 1.5, course + 1.5, xtol=1e-14)


def test_ground_speed_along_is_the_wind_triangle() -> None:
    rng = np.random.default_rng(12)
    for _ in range(200):
        va = rng.uniform(12.0, 30.0)
        w = rng.uniform(0.0, 0.9) * va
        wdir = rng.uniform(-math.pi, math.pi)
        wn, we = w * math.cos(wdir), w * math.sin(wdir)
        psi = rng.uniform(-math.pi, math.pi)
        gn, ge = va * math.cos(psi) + wn, va * math.sin(psi) + we
        course = math.atan2(ge, gn)
        vg, cos_crab = ground_speed_along(course, va, wn, we)
        assert vg == pytest.approx(math.hypot(gn, ge), rel=1e-9)
        assert cos_crab == pytest.approx(math.cos(course - psi), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(("radius", "va", "w", "wdir_deg"),
                         [(150.0, 26.0, 12.0, 180.0), (300.0, 18.0, 12.0, 90.0),
                          (800.0, 22.0, 6.0, -30.0)])
def test_circle_need_is_airspeed_times_heading_rate(radius, va, w, wdir_deg) -> None:
    wn, we = w * math.cos(math.radians(wdir_deg)), w * math.sin(math.radians(wdir_deg))
    h = 1e-5
    for course in np.linspace(-math.pi, math.pi, 13):
        psi_rate_per_course = (heading_for_course(course + h, va, wn, we)
                               - heading_for_course(course - h, va, wn, we)) / (2 * h)
        vg = math.hypot(va * math.cos(heading_for_course(course, va, wn, we)) + wn,
                        va * math.sin(heading_for_course(course, va, wn, we)) + we)
        # a circle's course turns at V_g / R; the bank turns the nose at a / V_a
        a_fd = va * psi_rate_per_course * vg / radius
        assert circle_need_accel(1.0 / radius, course, va, wn, we) == pytest.approx(
            a_fd, rel=1e-6)
    # the downwind point: the orbit feasibility check's closed form
    downwind = math.radians(wdir_deg)
    assert circle_need_accel(-1.0 / radius, downwind, va, wn, we) == pytest.approx(
        G * math.tan(orbit_bank_need_rad(radius, va, w)), rel=1e-9)


def _lqr():
    return build_law("lqr", {}, "test", BankLimits(LIMIT, math.radians(60.0)))


def _on_orbit(course: float, radius: float, va: float, wn: float, we: float) -> PathError:
    """On a clockwise orbit (curvature + right), on the path, flying its course."""
    vg, _ = ground_speed_along(course, va, wn, we)
    return PathError(0.0, 0.0, course, 0.0, 1.0 / radius, vg, 0.0, radius, 0, wn, we)


def test_lqr_flies_the_limit_ahead_of_an_over_limit_downwind_side() -> None:
    # 150 m clockwise at 26 m/s in 12 m/s from the north: 44 deg needed downwind (south)
    radius, va, wn, we = 150.0, 26.0, -12.0, 0.0
    law = _lqr()
    lim = G * math.tan(LIMIT)
    courses = np.radians(np.arange(0.0, 180.0, 0.25))
    need = np.array([circle_need_accel(1 / radius, c, va, wn, we) for c in courses])
    entry = courses[np.argmax(need > lim)]  # where the circle first needs more than 35 deg
    # the path course swept in PREBANK_S at the ground speed there
    vg, _ = ground_speed_along(entry, va, wn, we)
    lead = vg * laws.PREBANK_S / radius
    just_before = law.step(_on_orbit(entry - 0.5 * lead, radius, va, wn, we), 0.0, 0.04)
    assert just_before.accel_m_s2 >= lim  # the limit, though the need here is below it
    assert circle_need_accel(1 / radius, entry - 0.5 * lead, va, wn, we) < 0.9 * lim
    well_before = law.step(_on_orbit(entry - 2.0 * lead, radius, va, wn, we), 0.0, 0.04)
    assert well_before.accel_m_s2 < 0.8 * lim
    # the same point in a wind the circle can take (25 deg downwind): no early limit
    calm = law.step(_on_orbit(entry - 0.5 * lead, radius, va, -3.0, 0.0), 0.0, 0.04)
    assert calm.accel_m_s2 < 0.8 * lim
    # off the path (30 m inside, a capture) the capture law keeps the say
    off = _on_orbit(entry - 0.5 * lead, radius, va, wn, we)._replace(ys_m=30.0)
    assert law.step(off, 0.0, 0.04).accel_m_s2 < 0.8 * lim


def test_lqr_feeds_the_need_forward_by_the_roll_lag() -> None:
    # where the ground speed rises toward downwind the demand on the path is the need
    # NEED_LEAD_S ahead, from the wind triangle (the bank lags a ramp by the roll loop's tau)
    radius, va, wn, we = 150.0, 18.0, -12.0, 0.0
    law = _lqr()
    course = math.radians(100.0)  # the wind blows toward 180 deg
    vg, _ = ground_speed_along(course, va, wn, we)
    ahead = course + vg * laws.NEED_LEAD_S / radius
    here_need = circle_need_accel(1 / radius, course, va, wn, we)
    want = circle_need_accel(1 / radius, ahead, va, wn, we)
    got = law.step(_on_orbit(course, radius, va, wn, we), 0.0, 0.04).accel_m_s2
    assert want > 1.04 * here_need  # the need is rising here (5% in 0.3 s)
    assert got == pytest.approx(want, rel=1e-9)
    # joining (|V_ys| at _LEAD_VYS_M_S and beyond) without the lead: the feedback is odd in
    # V_ys, so the mean of the demands at +/-V_ys is the need here
    on = _on_orbit(course, radius, va, wn, we)
    both = [law.step(on._replace(v_ys_m_s=v), 0.0, 0.04).accel_m_s2 for v in (0.3, -0.3)]
    assert 0.5 * sum(both) == pytest.approx(here_need, rel=1e-9)
    # in still air the need is the same all round: the centripetal V^2 / R
    still = law.step(_on_orbit(course, radius, va, 0.0, 0.0), 0.0, 0.04).accel_m_s2
    assert still == pytest.approx(va * va / radius, rel=1e-9)


def _after_capture(res) -> float:
    return run_metrics(res.column("t_s"), res.column("ys_m"), res.column("bank_cmd_deg"),
                       35.0, 2.0)["max_abs_ys_after_capture_m"]


def test_infeasible_orbit_lqr_strays_least() -> None:
    """150 m at 26 m/s in 12 m/s of wind needs 44 deg downwind: every law is carried out on
    that side (l1 65.6 m, npfg 66.2 m); lqr, flying the limit early, 65.0 m, and dips
    inside by 0.6 m before (its overshoot)."""
    run = dict(path="orbit", radius_m=150.0, direction="cw", start_offset_m=30.0,
               wrong_way=False, airspeed_m_s=26.0, wind_m_s=12.0, wind_from_deg=0.0,
               duration_s=110.0)
    got = {law: fly(law, **run)[0] for law in ("lqr", "l1", "npfg")}
    ys = {law: _after_capture(r) for law, r in got.items()}
    assert ys["lqr"] < min(ys["l1"], ys["npfg"]) - 0.3
    assert 60.0 < ys["lqr"] < 65.5
    assert got["lqr"].metrics["overshoot_m"] < 1.1  # measured 0.567


def test_windy_orbit_steady_error_with_the_need_fed_forward() -> None:
    """150 m at 18 m/s in 12 m/s (32 deg downwind, feasible): on the circle lqr stays within
    0.05 m through the downwind side, npfg 0.4 m."""
    run = dict(path="orbit", radius_m=150.0, direction="cw", start_offset_m=0.0,
               wrong_way=False, airspeed_m_s=18.0, wind_m_s=12.0, wind_from_deg=0.0,
               duration_s=110.0)
    steady = {}
    for law in ("lqr", "npfg"):
        res = fly(law, **run)[0]
        t = res.column("t_s")
        steady[law] = float(np.max(np.abs(res.column("ys_m")[t > 40.0])))
    assert steady["lqr"] < 0.1
    assert steady["lqr"] < 0.5 * steady["npfg"]


def test_after_capture_starts_where_the_approach_ends() -> None:
    """Sampled at two phases, the same approach (3 m/s onto the path, a 0.5 m overshoot,
    back on it) scores its overshoot, not the capture band less a sample's closing."""
    for phase in (0.0, 0.013, 0.029):
        t = np.arange(0.0, 40.0, 0.04) + phase
        ys = np.where(t < 10.0, 30.0 - 3.0 * t, -0.5 * np.sin(np.pi * (t - 10.0) / 4.0))
        ys = np.where(t > 14.0, 0.0, ys)
        m = run_metrics(t, ys, np.zeros_like(t), 35.0, 2.0)
        assert m["max_abs_ys_after_capture_m"] == pytest.approx(0.5, abs=1e-3)
        assert m["capture_time_s"] == pytest.approx(28.0 / 3.0 - phase, abs=0.04)
    # a later excursion counts in full; an approach that never stops falling scores its end
    t = np.arange(0.0, 60.0, 0.04)
    ys = np.where(t < 10.0, 30.0 - 3.0 * t, 0.0) + np.where(t > 40.0, 4.0, 0.0)
    assert run_metrics(t, ys, np.zeros_like(t), 35.0, 2.0)[
        "max_abs_ys_after_capture_m"] == pytest.approx(4.0)
    ys = 30.0 * np.exp(-t / 5.0)
    assert run_metrics(t, ys, np.zeros_like(t), 35.0, 2.0)[
        "max_abs_ys_after_capture_m"] == pytest.approx(30.0 * math.exp(-t[-1] / 5.0))
    # started on the path: from the start
    ys = 1.5 * np.sin(t)
    assert run_metrics(t, ys, np.zeros_like(t), 35.0, 2.0)[
        "max_abs_ys_after_capture_m"] == pytest.approx(1.5, abs=1e-3)


def test_a_shrunk_arc_reports_its_curvature_earlier() -> None:
    """An arc shrunk below the fillet radius (a leg too short for it) needs more than the
    bank limit: its curvature comes in SHRUNK_TURN_LEAD_S of ground speed before its tangent
    point (the bank's whole swing to the limit), a full fillet's TURN_LEAD_S before."""
    a, b, c = Line(0, 0, 1000, 0), Line(1000, 0, 1000, 40), Line(1000, 40, 0, 40)
    short = Mission((a, b, c))
    full = Mission((a, Line(1000, 0, 1000, 1000)))
    v = 20.0
    for mission, lead_s in ((short, path.SHRUNK_TURN_LEAD_S), (full, path.TURN_LEAD_S)):
        k = corner(mission.segments[0], mission.segments[1], 100.0)
        start = 1000.0 - k.tangent_m - v * lead_s
        before = track_mission(mission, 0, start - 0.05, 0.0, v, 0.0, 100.0)
        after = track_mission(mission, 0, start + 0.05, 0.0, v, 0.0, 100.0)
        assert before.curvature_1_m == 0.0
        assert after.curvature_1_m == pytest.approx(1.0 / k.radius_m)
    assert corner(a, b, 100.0).radius_m == pytest.approx(20.0)  # shrunk: half the 40 m leg
    assert path.SHRUNK_TURN_LEAD_S > path.TURN_LEAD_S
