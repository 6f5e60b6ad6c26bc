"""The pure core at its edges, against closed forms: which segment's error, when a leg is
done, the bank command's clamps and slew, degenerate geometry."""

import math

import numpy as np
import pytest

from companion.core.guidance import BankLimits, bank_command
from companion.core.path import (
    SHRUNK_TURN_LEAD_S,
    Line,
    Mission,
    Orbit,
    corner,
    leg_complete,
    line_error,
    line_error_at,
    orbit_error,
    orbit_error_at,
    segment_error,
    track_mission,
)
from companion.core.units import GRAVITY_M_S2
from companion.core.xp import NUMPY


def test_segment_error_is_the_segments_own_error_with_its_index() -> None:
    leg, orbit = Line(0.0, 0.0, 100.0, 50.0), Orbit(10.0, 20.0, 300.0, False)
    args = (40.0, -30.0, 12.0, 7.0)
    assert segment_error(leg, *args, 4) == line_error(leg, *args, 4)
    assert segment_error(orbit, *args, 9) == orbit_error(orbit, *args, 9)
    assert segment_error(leg, *args).leg_index == 0


@pytest.mark.parametrize("n, e, radius, done", [
    (99.9, 0.0, 0.0, False), (100.0, 0.0, 0.0, True), (100.0, 500.0, 0.0, True),
    (95.0, 0.0, 0.0, False), (95.0, 0.0, 5.0, True), (95.0, 3.0, 5.0, False),
    (96.0, 3.0, 5.0, True), (-50.0, 0.0, 0.0, False),
    (99.7, 0.3, 0.5, True), (99.6, 0.31, 0.5, False)])  # a sub-metre acceptance radius
def test_a_leg_is_done_past_its_end_plane_or_within_its_acceptance_radius(n, e, radius,
                                                                          done) -> None:
    leg = Line(0.0, 0.0, 100.0, 0.0, acceptance_radius_m=radius)
    assert leg_complete(leg, n, e) is done


def test_track_mission_switches_at_the_end_plane_and_clamps_the_index() -> None:
    m = Mission((Line(0, 0, 100, 0), Line(100, 0, 100, 100), Orbit(100, 200, 50, True)))
    assert track_mission(m, 0, 50.0, 1.0, 20.0, 0.0).leg_index == 0
    assert track_mission(m, 0, 100.0, 1.0, 20.0, 0.0).leg_index == 1
    assert track_mission(m, 0, 100.0, 100.0, 0.0, 20.0).leg_index == 2  # two legs at once
    assert track_mission(m, 7, 0.0, 0.0, 0.0, 0.0).leg_index == 2
    assert track_mission(m, -3, 0.0, 0.0, 0.0, 0.0).leg_index == 0
    # an orbit is held: being past something never moves on from it
    assert track_mission(m, 2, 900.0, 900.0, 0.0, 0.0).leg_index == 2


def test_a_zero_length_leg_is_flown_direct_to_its_point() -> None:
    err = line_error(Line(60.0, 50.0, 60.0, 50.0), 10.0, 0.0, 10.0, 0.0)
    assert err.ys_m == 0.0 and err.path_course_rad == pytest.approx(math.pi / 4)
    assert err.course_error_rad == pytest.approx(-math.pi / 4)
    assert err.v_ys_m_s == pytest.approx(-10.0 / math.sqrt(2.0))  # V sin(e), unit tangent
    on_it = line_error(Line(5.0, 5.0, 5.0, 5.0), 5.0, 5.0, 0.0, 3.0)  # there: along velocity
    assert on_it.path_course_rad == pytest.approx(math.pi / 2) and on_it.v_ys_m_s == 0.0
    still = line_error(Line(5.0, 5.0, 5.0, 5.0), 5.0, 5.0, 0.0, 0.0)  # and still: north
    assert still.path_course_rad == 0.0 and still.course_error_rad == 0.0


def test_at_an_orbits_centre_the_radial_comes_from_the_velocity() -> None:
    cw = orbit_error(Orbit(0.0, 0.0, 100.0, True), 0.0, 0.0, 0.0, 20.0)
    assert cw.ys_m == 100.0 and cw.start_dist_m == 0.0
    assert cw.path_course_rad == pytest.approx(math.pi)  # radial east: clockwise tangent south
    still = orbit_error(Orbit(0.0, 0.0, 100.0, False), 0.0, 0.0, 0.0, 0.0)
    assert still.ys_m == -100.0 and still.course_error_rad == 0.0
    assert still.curvature_1_m == pytest.approx(-0.01)


LIM = BankLimits(math.radians(30.0), math.radians(60.0))


def test_bank_command_is_atan_a_over_g_within_the_limits() -> None:
    a = 3.0
    assert bank_command(a, 0.0, 10.0, LIM) == pytest.approx(math.atan(a / GRAVITY_M_S2))
    assert bank_command(-a, 0.0, 10.0, LIM) == pytest.approx(-math.atan(a / GRAVITY_M_S2))


def test_bank_command_clamps_a_previous_bank_beyond_the_limit_before_slewing() -> None:
    # from 50 deg (beyond 30) the slew starts at the limit, not at 50
    got = bank_command(-1e6, math.radians(50.0), 0.1, LIM)
    assert got == pytest.approx(math.radians(30.0 - 6.0))
    got = bank_command(1e6, math.radians(-50.0), 0.1, LIM)
    assert got == pytest.approx(math.radians(-30.0 + 6.0))
    assert bank_command(0.0, math.nan, 0.1, LIM) == 0.0  # a NaN previous bank: from level
    assert bank_command(1e6, math.nan, 0.1, LIM) == pytest.approx(math.radians(6.0))


@pytest.mark.parametrize("dt", [0.0, -1.0, math.inf, math.nan])
def test_bank_command_without_a_usable_time_step_holds_the_previous_bank(dt) -> None:
    assert bank_command(1e6, 0.1, dt, LIM) == pytest.approx(0.1)


def test_bank_command_without_slew_limit_goes_straight_to_the_demand() -> None:
    free = BankLimits(math.radians(30.0), 0.0)
    assert bank_command(1e6, -0.5, 0.001, free) == pytest.approx(math.radians(30.0))
    assert bank_command(-1e6, 0.5, 0.001, BankLimits(math.radians(30.0), -1.0)) == \
        pytest.approx(-math.radians(30.0))
    assert bank_command(math.inf, 0.2, 1.0, free) == 0.0  # a non-finite demand: level


def test_the_l1_integrator_builds_within_5_deg_of_the_leg() -> None:
    from companion.core.laws import L1Law

    law = L1Law()  # NAVL1_XTRACK_I 0.02; L1 = zeta T V / pi
    l1 = law.damping * law.period_s * 20.0 / math.pi
    err = line_error(Line(0.0, 0.0, 1000.0, 0.0), 100.0, 2.0, 20.0, 0.0)  # 2 m right
    nu1 = math.asin(-2.0 / l1)
    assert abs(nu1) < math.radians(5.0)
    out = law.step(err, 0.01, 0.1)
    assert out.memory == pytest.approx(0.01 + nu1 * 0.02 * 0.1, rel=1e-12)


def test_a_pd_law_without_damping_still_answers() -> None:
    from companion.core.laws import LinearLaw
    from companion.core.path import PathError

    err = PathError(30.0, -2.0, 0.0, -0.1, 0.0, 20.0, 0.0, 0.0, 0)
    out = LinearLaw(k_y=0.04, damping=0.0).step(err, 0.0, 0.02)
    assert out.accel_m_s2 == pytest.approx(-0.04 * 30.0)  # no bound: c = k_y / k_v undefined


def test_the_feedforward_on_any_curvature() -> None:
    from companion.core.laws import curvature_feedforward
    from companion.core.path import PathError

    for kappa in (1.0, -1.0, 1e-4):
        err = PathError(0.0, 0.0, 0.0, 0.0, kappa, 25.0, 0.0, 0.0, 0)
        assert curvature_feedforward(err) == pytest.approx(kappa * 625.0)


def test_errors_default_to_segment_zero_and_an_orbit_has_no_along_track() -> None:
    leg, orbit = Line(0.0, 0.0, 100.0, 0.0), Orbit(0.0, 0.0, 50.0)
    assert line_error(leg, 10.0, 5.0, 20.0, 0.0).leg_index == 0
    assert line_error_at(0.0, 0.0, 100.0, 0.0, 10.0, 5.0, 20.0, 0.0).leg_index == 0
    assert orbit_error(orbit, 60.0, 0.0, 0.0, 20.0).leg_index == 0
    err = orbit_error_at(0.0, 0.0, 50.0, True, 60.0, 0.0, 0.0, 20.0)
    assert (err.leg_index, err.along_track_m, err.start_dist_m) == (0, 0.0, 60.0)
    with pytest.raises(ValueError, match=r"^orbit radius must be > 0 m, not 0\.0$"):
        Orbit(0.0, 0.0, 0.0)


def test_the_direct_to_point_and_the_centre_at_their_thresholds() -> None:
    # a leg 1e-6 m long is still a leg (north), not a point: 5 m east is 5 m right of it
    err = line_error(Line(0.0, 0.0, 1e-6, 0.0), 0.0, 5.0, 20.0, 0.0)
    assert (err.ys_m, err.path_course_rad) == (5.0, 0.0)
    # 1e-6 m from a point is not at it: the course is the bearing to it (north), not the
    # velocity's (east)
    err = line_error(Line(0.0, 0.0, 0.0, 0.0), -1e-6, 0.0, 0.0, 20.0)
    assert err.path_course_rad == 0.0 and err.course_error_rad == pytest.approx(math.pi / 2)
    # at a point, a diagonal velocity gives the course: a unit tangent along it, no V_ys
    err = line_error(Line(5.0, 5.0, 5.0, 5.0), 5.0, 5.0, 12.0, 16.0)
    assert err.path_course_rad == pytest.approx(math.atan2(16.0, 12.0), abs=1e-15)
    assert (err.v_ys_m_s, err.course_error_rad) == pytest.approx((0.0, 0.0), abs=1e-14)
    # at it and (all but) still: north, a unit tangent, so V_ys is the east speed itself
    err = line_error(Line(5.0, 5.0, 5.0, 5.0), 5.0, 5.0, 0.0, 5e-7)
    assert (err.path_course_rad, err.v_ys_m_s, err.course_error_rad) == (0.0, 5e-7, 0.0)
    # 1e-6 m/s is not moving: no course error
    err = line_error(Line(0.0, 0.0, 100.0, 0.0), 10.0, 0.0, 0.0, 1e-6)
    assert err.course_error_rad == 0.0
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 50.0, 0.0, 1e-6, 0.0)  # (radially)
    assert err.course_error_rad == 0.0
    # a point has no along-track distance, whether the vehicle is at it or not
    for n, e in ((30.0, 40.0), (5.0, 5.0), (-12.5, 7.0)):
        err = line_error(Line(5.0, 5.0, 5.0, 5.0), n, e, 12.0, -5.0)
        assert (err.along_track_m, err.ys_m) == (0.0, 0.0)
    # 1e-6 m from an orbit's centre still counts as at it (off it beyond 1e-6 m): the radial
    # is the velocity's (east, tangent south), not north (tangent east)
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 1e-6, 0.0, 0.0, 20.0)
    assert err.path_course_rad == pytest.approx(math.pi)
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 2e-6, 0.0, 0.0, 20.0)
    assert err.path_course_rad == pytest.approx(math.pi / 2)
    # at the centre, flying (12, 16): radial along it, clockwise tangent (-0.8, 0.6),
    # all of the speed across the path
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 0.0, 0.0, 12.0, 16.0)
    assert err.path_course_rad == pytest.approx(math.atan2(0.6, -0.8), abs=1e-15)
    assert err.v_ys_m_s == pytest.approx(-20.0, abs=1e-12)
    # at the centre and (all but) still: radial north, tangent east, V_ys the north speed
    err = orbit_error(Orbit(0.0, 0.0, 100.0, True), 0.0, 0.0, 5e-7, 0.0)
    assert err.path_course_rad == pytest.approx(math.pi / 2) and err.v_ys_m_s == -5e-7


def _each_row_is_its_float_evaluation(error_at, rows, leg_index: int) -> None:
    cols = [np.array(c) for c in zip(*rows, strict=True)]
    got = error_at(*cols, leg_index=leg_index, xp=NUMPY)
    for i, args in enumerate(rows):
        one = error_at(*args, leg_index=leg_index)
        assert [float(np.broadcast_to(f, (len(rows),))[i]) for f in got] == pytest.approx(
            list(one), abs=1e-12), i


def test_errors_on_arrays_mixing_points_and_centres_are_the_float_ones() -> None:
    """line_error_at / orbit_error_at on numpy arrays where some legs are points and some
    vehicles sit at a centre: each element is the float evaluation of its own case."""
    legs = [(0.0, 0.0, 100.0, 50.0, 30.0, 40.0, 12.0, -5.0),
            (5.0, 5.0, 5.0, 5.0, 30.0, 40.0, 12.0, -5.0),
            (5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 12.0, 16.0),
            (-20.0, 10.0, 40.0, -70.0, 0.0, 0.0, -3.0, 8.0),
            (5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 0.0, 0.0)]
    _each_row_is_its_float_evaluation(line_error_at, legs, 3)
    orbits = [(0.0, 0.0, 100.0, True, 30.0, 40.0, 12.0, -5.0),
              (0.0, 0.0, 100.0, True, 0.0, 0.0, 12.0, 16.0),
              (10.0, -20.0, 50.0, False, 70.0, 60.0, -3.0, 8.0),
              (10.0, -20.0, 50.0, False, 10.0, -20.0, 0.0, 0.0)]
    _each_row_is_its_float_evaluation(orbit_error_at, orbits, 2)


def test_a_shrunk_arcs_curvature_comes_in_earlier_from_its_own_threshold() -> None:
    """A 90 deg turn onto a 20 m leg holds a fillet of at most 10 m (half the leg, tangent
    10 tan 45 deg): asked for more, the arc is shrunk and its curvature comes in
    SHRUNK_TURN_LEAD_S (0.9 s) of ground speed before the tangent point, 18 m at 20 m/s,
    instead of TURN_LEAD_S (0.6 s, 12 m). Shrunk means below the radius asked by more than
    1e-6 m: 75 m along the first leg (15 m before the tangent point) is between the two."""
    a, b = Line(0.0, 0.0, 100.0, 0.0), Line(100.0, 0.0, 100.0, 20.0)
    m = Mission((a, b))
    r = corner(a, b, 1000.0).radius_m
    assert r == pytest.approx(10.0)
    assert SHRUNK_TURN_LEAD_S == 0.9  # 18 m at 20 m/s
    for fillet, shrunk in ((r, False), (r + 1e-6, False), (r + 0.5, True), (r + 2e-6, True),
                           (50.0, True)):
        err = track_mission(m, 0, 75.0, 0.0, 20.0, 0.0, fillet)
        assert err.curvature_1_m == (pytest.approx(1.0 / r) if shrunk else 0.0), fillet
        # 79 m along (11 m before it) both leads have it
        assert track_mission(m, 0, 79.0, 0.0, 20.0, 0.0, fillet).curvature_1_m == \
            pytest.approx(1.0 / r)
