import math

import numpy as np
import pytest

from companion.sim.dynamics import (
    AirframeParams,
    Controls,
    WindParams,
    ground_velocity,
    measure,
    start_state,
    step,
)

P = AirframeParams(trim_airspeed_m_s=25.0, roll_tau_s=0.3)


def fly(state, controls, wind, seconds, dt=0.01, gusts=None):
    for k in range(int(round(seconds / dt))):
        state = step(state, controls, P, wind, dt, gusts[k] if gusts is not None else (0.0, 0.0))
    return state


def test_roll_is_first_order() -> None:
    s = fly(start_state(0, 0, 100, 0, P), Controls(math.radians(20)), WindParams(), 0.3)
    assert s.bank_rad == pytest.approx(math.radians(20) * (1 - math.exp(-1)), rel=1e-6)


def test_coordinated_turn_radius() -> None:
    phi = math.radians(30)
    s = fly(start_state(0, 0, 100, 0, P), Controls(phi), WindParams(), 5.0)
    pts = []
    for _ in range(200):
        s = fly(s, Controls(phi), WindParams(), 0.1)
        pts.append((s.north_m, s.east_m))
    x, y = np.array(pts).T
    # algebraic circle fit: x^2 + y^2 = 2 a x + 2 b y + c
    a, b, c = np.linalg.lstsq(np.c_[2 * x, 2 * y, np.ones_like(x)], x * x + y * y, rcond=None)[0]
    r = math.sqrt(c + a * a + b * b)
    assert r == pytest.approx(25.0**2 / (9.80665 * math.tan(phi)), rel=0.02)


def test_wind_adds_to_the_ground_velocity_and_holds_airspeed() -> None:
    wind = WindParams(speed_m_s=5.0, from_rad=0.0)  # from the north: blows south
    s = start_state(0, 0, 100, 0.0, P)
    vn, ve, vd = ground_velocity(s, wind)
    assert (vn, ve) == pytest.approx((20.0, 0.0))
    s2 = fly(s, Controls(0.0, 0.0, P.throttle_trim), wind, 10.0)
    assert s2.north_m == pytest.approx(200.0, rel=1e-6)
    assert s2.airspeed_m_s == pytest.approx(25.0)
    assert measure(s2, wind).course_rad == pytest.approx(0.0, abs=1e-12)


def test_gusts_are_seeded_and_bounded() -> None:
    wind = WindParams(speed_m_s=5.0, gust_sigma_m_s=2.0, gust_tau_s=2.0)

    def run(seed):
        g = np.random.default_rng(seed).standard_normal((3000, 2)).tolist()
        return fly(start_state(0, 0, 100, 0, P), Controls(0.0), wind, 30.0, gusts=g)

    a, b, c = run(1), run(1), run(2)
    assert a == b
    assert a.north_m != c.north_m
    assert abs(a.gust_n_m_s) < 5 * 2.0


def test_non_finite_commands_are_neutral() -> None:
    s = step(start_state(0, 0, 100, 0, P), Controls(math.nan, math.inf, math.nan), P,
             WindParams(), 0.02)
    assert all(math.isfinite(v) for v in s)


def test_pitch_climbs_and_throttle_accelerates() -> None:
    s = fly(start_state(0, 0, 100, 0, P), Controls(0.0, math.radians(5), 0.9), WindParams(), 5.0)
    assert -s.down_m > 105.0
    s = fly(start_state(0, 0, 100, 0, P), Controls(0.0, 0.0, 1.0), WindParams(), 5.0)
    assert s.airspeed_m_s > 27.0
