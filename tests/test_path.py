import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.core.geo import LocalFrame
from companion.core.path import (
    Line,
    Mission,
    Orbit,
    leg_complete,
    line_error,
    min_turn_radius_m,
    orbit_error,
    track_mission,
)


def test_line_sign_convention_right_is_positive() -> None:
    north = Line(0, 0, 1000, 0)
    assert line_error(north, 100, 10, 25, 0).ys_m == pytest.approx(10.0)  # east of a north leg
    assert line_error(north, 100, -10, 25, 0).ys_m == pytest.approx(-10.0)
    east = Line(0, 0, 0, 1000)
    assert line_error(east, -10, 100, 0, 25).ys_m == pytest.approx(10.0)  # south of an east leg
    e = line_error(north, 0, 0, 20, 5)  # course slightly right of the leg -> ys grows
    assert e.v_ys_m_s == pytest.approx(5.0)
    assert e.course_error_rad == pytest.approx(math.atan2(5, 20))
    assert e.path_course_rad == pytest.approx(0.0)


@given(st.floats(-5000, 5000), st.floats(-5000, 5000), st.floats(0, 2 * math.pi))
def test_line_ys_is_eq19_d1_sin_lambda(n: float, e: float, chi: float) -> None:
    leg = Line(0, 0, 1000 * math.cos(chi), 1000 * math.sin(chi))
    d1 = math.hypot(n, e)
    lam = math.atan2(e, n) - chi
    assert line_error(leg, n, e, 0, 0).ys_m == pytest.approx(d1 * math.sin(lam), abs=1e-6)


def test_orbit_sign_convention() -> None:
    ccw = Orbit(0, 0, 600, clockwise=False)
    cw = Orbit(0, 0, 600, clockwise=True)
    assert orbit_error(ccw, 650, 0, 0, -25).ys_m == pytest.approx(50.0)  # eq. 20: d - R
    assert orbit_error(cw, 650, 0, 0, 25).ys_m == pytest.approx(-50.0)
    # tangent directions: ccw at the north point flies west, cw flies east
    assert orbit_error(ccw, 600, 0, 0, -25).path_course_rad == pytest.approx(-math.pi / 2)
    assert orbit_error(cw, 600, 0, 0, 25).path_course_rad == pytest.approx(math.pi / 2)
    assert orbit_error(cw, 600, 0, 0, 25).curvature_1_m == pytest.approx(1 / 600)
    assert orbit_error(ccw, 600, 0, 0, 25).curvature_1_m == pytest.approx(-1 / 600)


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-30, 30), st.floats(-30, 30),
       st.booleans())
def test_v_ys_is_the_rate_of_ys(n: float, e: float, vn: float, ve: float, cw: bool) -> None:
    orbit = Orbit(10, -20, 600, cw)
    if math.hypot(n - 10, e + 20) < 5.0:
        return
    dt = 1e-4
    a = orbit_error(orbit, n, e, vn, ve)
    b = orbit_error(orbit, n + vn * dt, e + ve * dt, vn, ve)
    assert (b.ys_m - a.ys_m) / dt == pytest.approx(a.v_ys_m_s, abs=1e-2)
    leg = Line(0, 0, 300, 400)
    a = line_error(leg, n, e, vn, ve)
    b = line_error(leg, n + vn * dt, e + ve * dt, vn, ve)
    assert (b.ys_m - a.ys_m) / dt == pytest.approx(a.v_ys_m_s, abs=1e-6)


def test_mission_switches_at_the_end_plane_and_acceptance_radius() -> None:
    m = Mission((Line(0, 0, 1000, 0), Line(1000, 0, 1000, 1000), Orbit(1600, 1000, 600)))
    assert track_mission(m, 0, 999, 50, 25, 0).leg_index == 0
    assert track_mission(m, 0, 1000.5, 50, 25, 0).leg_index == 1
    # passing both legs' end planes at once skips to the orbit, which is held
    assert track_mission(m, 0, 1100, 1001, 0, 25).leg_index == 2
    assert track_mission(m, 2, 0, 0, 0, 25).leg_index == 2
    leg = Line(0, 0, 1000, 0, acceptance_radius_m=50)
    assert leg_complete(leg, 960, 10)
    assert not leg_complete(Line(0, 0, 1000, 0), 960, 10)
    # the last leg, once passed, is followed on along its extension
    last = Mission((Line(0, 0, 1000, 0),))
    e = track_mission(last, 0, 1500, 20, 25, 0)
    assert e.leg_index == 0 and e.ys_m == pytest.approx(20)


def test_zero_length_leg_and_orbit_centre_are_finite() -> None:
    e = line_error(Line(5, 5, 5, 5), 5, 5, 0, 0)
    assert e.ys_m == 0 and math.isfinite(e.path_course_rad)
    e = orbit_error(Orbit(0, 0, 100), 0, 0, 0, 0)
    assert e.ys_m == pytest.approx(100.0) and math.isfinite(e.v_ys_m_s)
    with pytest.raises(ValueError):
        Orbit(0, 0, 0.0)


def test_min_turn_radius() -> None:
    assert min_turn_radius_m(25.0, math.radians(35)) == pytest.approx(
        625 / (9.80665 * math.tan(math.radians(35))))


frame = LocalFrame(-35.363261, 149.165230, 584.0)


@given(st.floats(-20000, 20000), st.floats(-20000, 20000), st.floats(-500, 3000))
def test_geo_round_trip(n: float, e: float, d: float) -> None:
    lat, lon, alt = frame.to_geodetic(n, e, d)
    n2, e2, d2 = frame.to_ned(lat, lon, alt)
    assert (n2, e2, d2) == pytest.approx((n, e, d), abs=1e-6)


def test_geo_known_distances() -> None:
    n, e, d = frame.to_ned(-35.363261 + 0.001, 149.165230, 584.0)
    assert n == pytest.approx(110.95, abs=0.05) and abs(e) < 1e-6
    n, e, d = frame.to_ned(-35.363261, 149.165230 + 0.001, 584.0)
    assert e == pytest.approx(90.89, abs=0.05)
    assert frame.to_ned(-35.363261, 149.165230, 600.0)[2] == pytest.approx(-16.0, abs=1e-6)


@pytest.mark.parametrize("model", ["wgs84", "spherical"])
def test_local_frame_from_numpy_scalars_is_the_same_frame(model) -> None:
    # numpy 2's repr of a scalar is "np.float64(47.4)": put into the PROJ pipeline as it was,
    # the frame was silently anchored at 0 N 0 E (found on a PX4 ULog's float64 fields)
    np = pytest.importorskip("numpy")
    a = LocalFrame(np.float64(47.39774323), np.float64(8.54559422), np.float32(489.4), model)
    b = LocalFrame(47.39774323, 8.54559422, float(np.float32(489.4)), model)
    assert a.to_geodetic(2100.0, 600.0) == pytest.approx(b.to_geodetic(2100.0, 600.0), abs=1e-9)
    assert a.to_geodetic(2100.0, 600.0)[0] == pytest.approx(47.41663, abs=1e-4)
