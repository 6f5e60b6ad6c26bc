"""The PX4 OFFBOARD height/airspeed hold (companion.core.hold.pi_hold) against the mock's PX4
flavour: integral action removes the steady error a wrong throttle trim leaves, and a target
the airframe cannot reach is clamped to what it does (and said), not held at full thrust."""

from __future__ import annotations

import math

import numpy as np
from harness import Loop
from test_missions import wp

from companion.core.hold import PiGains, PiState, Trims, pi_hold
from companion.flight.controller import CompanionConfig
from companion.sim.dynamics import AirframeParams
from sitl_mock.vehicle import MockConfig

LEG = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 8000, 0))


def fly(airframe: AirframeParams, cruise_m_s: float, seconds: float):
    loop = Loop(MockConfig(flavour="px4", mission=LEG, airframe=airframe, start_east_m=20.0),
                CompanionConfig(engage=True, cruise_airspeed_m_s=cruise_m_s))
    assert loop.run_until(lambda: loop.core.commanding, 20.0)
    rows = []
    t_end = loop.t + seconds
    while loop.t < t_end:
        loop.run(0.2)
        s = loop.mock.state
        rows.append((loop.t, s.airspeed_m_s, -s.down_m, loop.mock._controls.throttle))
    return loop, np.array(rows)


def test_wrong_trim_leaves_no_steady_error() -> None:
    # the airframe needs 0.62 thrust at 25 m/s; the companion's trim (config) says 0.5: a
    # proportional hold would settle (0.62 - 0.5) / k_speed = 1.5 m/s slow
    af = AirframeParams(throttle_trim=0.62)
    loop, r = fly(af, 25.0, 150.0)
    steady = r[r[:, 0] > r[0, 0] + 90.0]
    dv = np.abs(steady[:, 1] - 25.0).max()
    dh = np.abs(steady[:, 2] - loop.core.shaper.hold_alt_m).max()
    print(f"steady: airspeed max |error| {dv:.2e} m/s, height max |error| {dh:.2e} m")
    # measured 8.9e-7 m/s and 4.6e-4 m (noise-free mock); the issue asks 1 m/s and 3 m
    assert dv < 2e-6 and dh < 1e-3


def test_unreachable_airspeed_is_clamped_and_said() -> None:
    # full thrust: V = V_trim + k_thr (1 - trim) tau = 25 + 1.0 * 0.5 * 8 = 29 m/s (closed form
    # of companion.sim.dynamics' airspeed equation), below the 30 m/s asked for
    af = AirframeParams(throttle_accel_m_s2=1.0)
    loop, r = fly(af, 30.0, 150.0)
    notes = [n for _, n in loop.notices if "airspeed target 30.0 m/s" in n]
    assert notes and "not reached at full thrust" in notes[0]
    late = r[r[:, 0] > r[0, 0] + 100.0]
    assert late[:, 3].max() < 0.98  # thrust no longer pinned at its limit (measured 0.959)
    held = loop.core.shaper.state.reachable_m_s
    assert 28.5 <= held < 29.0  # what full thrust gave, less a margin (measured 28.67)
    assert np.abs(late[:, 1] - held).max() < 0.004  # held there (measured 0.0018 m/s)


def test_pi_hold_targets_within_the_autopilot_limits() -> None:
    trims = Trims(airspeed_trim_m_s=15.0, airspeed_min_m_s=10.0, airspeed_max_m_s=20.0)
    out = pi_hold(100.0, 0.0, 15.0, 100.0, 25.0, 0.0, trims, PiGains(), PiState(), 0.02)
    assert out.airspeed_target_m_s == 20.0 and "FW_AIRSPD_MAX" in out.limited
    # level, at trim: the feed-forward is FW_THR_TRIM exactly and the pitch 0
    out = pi_hold(100.0, 0.0, 15.0, 100.0, 15.0, 0.0, trims, PiGains(), PiState(), 0.02)
    assert out.limited is None and out.throttle == trims.throttle_trim and out.pitch_rad == 0.0
    # a pitch beyond FW_P_LIM_MAX is never asked for
    tight = Trims(pitch_max_rad=math.radians(5.0))
    out = pi_hold(0.0, 0.0, 15.0, 500.0, 15.0, 0.0, tight, PiGains(), PiState(), 0.02)
    assert out.pitch_rad == math.radians(5.0)
