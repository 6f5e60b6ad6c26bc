"""The mock's ground phase (sitl_mock.ground), read off the wire with pymavlink: parked and
disarmed, armed in a mission with a take-off item, the roll, the climb, then flying."""

import math

import pytest
from test_missions import wp

from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, SessionConfig
from companion.mavlink.wire import M
from sitl_mock.ground import ALT_MARGIN_M, CLIMB_ANGLE_RAD, ROLL_ACCEL_M_S2, ROTATE_FRACTION
from sitl_mock.vehicle import MockAutopilot, MockConfig

TAKEOFF_MISSION = (wp(0, 0, 0), wp(1, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(2, 2000, 0),
                   wp(3, 2000, 2000))


def run(mock: MockAutopilot, t0: float, t1: float, dt: float = 0.01) -> list[tuple[float, object]]:
    """(time, pymavlink message) for everything the mock sent between t0 and t1."""
    out = []
    parser = M.MAVLink(None)
    t = t0
    while t < t1 - 1e-9:
        t += dt
        mock.advance(t)
        for f in mock.outgoing():
            out += [(t, m) for m in parser.parse_buffer(f) or []]
    return out


def arm(mock: MockAutopilot, t: float) -> None:
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190))
    gcs.send(wire.command_long(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0))
    for f in gcs.outgoing():
        mock.receive(f, t)


def of(msgs, name):
    return [(t, m) for t, m in msgs if m.get_type() == name]


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_parked_disarmed_then_takes_off_in_the_mission(flavour) -> None:
    cfg = MockConfig(flavour=flavour, mission=TAKEOFF_MISSION, on_ground=True, armed=False)
    mock = MockAutopilot(cfg)
    parked = run(mock, 0.0, 10.0)
    fixes = of(parked, "GLOBAL_POSITION_INT")
    assert fixes and all(m.relative_alt == 0 and m.vx == 0 and m.vy == 0 for _, m in fixes)
    assert {m.landed_state for _, m in of(parked, "EXTENDED_SYS_STATE")} == {
        M.MAV_LANDED_STATE_ON_GROUND}
    home = of(parked, "HOME_POSITION")[-1][1]
    assert (home.latitude, home.longitude) == (round(cfg.lat_deg * 1e7), round(cfg.lon_deg * 1e7))
    # the take-off item: seq 1 on ArduPlane (0 is home), 0 on PX4, which holds no home item
    # (the file's mission as QGC uploads it; sitl_mock.mission_exec)
    takeoff_seq = 1 if flavour == "arduplane" else 0
    assert {m.seq for _, m in of(parked, "MISSION_CURRENT")} == {takeoff_seq}
    arm(mock, 10.0)
    flight = run(mock, 10.0, 70.0)
    states = [(t, m.landed_state) for t, m in of(flight, "EXTENDED_SYS_STATE")]
    # closed forms: rotation at V_rot / a after arming; the climb at V sin(gamma) to the
    # item's height less ArduPlane's 2 m margin
    v_trim = cfg.airframe.trim_airspeed_m_s
    t_rot = 10.0 + ROTATE_FRACTION * v_trim / ROLL_ACCEL_M_S2
    first_air = next(t for t, s in states if s != M.MAV_LANDED_STATE_ON_GROUND)
    assert t_rot <= first_air <= t_rot + 1.0 + 0.02  # EXTENDED_SYS_STATE at 1 Hz
    climb_state = M.MAV_LANDED_STATE_TAKEOFF if flavour == "px4" else M.MAV_LANDED_STATE_IN_AIR
    assert states[-1][1] == M.MAV_LANDED_STATE_IN_AIR
    assert climb_state in {s for _, s in states}
    heights = [(t, m.relative_alt / 1000.0) for t, m in of(flight, "GLOBAL_POSITION_INT")]
    assert all(h == 0.0 for t, h in heights if t < t_rot - 0.05)
    t_accel_done = 10.0 + v_trim / ROLL_ACCEL_M_S2
    target = TAKEOFF_MISSION[1].alt_m - ALT_MARGIN_M
    # the height where the climb reaches the trim airspeed, then constant climb rate
    h_at_trim = (v_trim ** 2 - (ROTATE_FRACTION * v_trim) ** 2) / (2 * ROLL_ACCEL_M_S2) * \
        math.sin(CLIMB_ANGLE_RAD)
    t_done = t_accel_done + (target - h_at_trim) / (v_trim * math.sin(CLIMB_ANGLE_RAD))
    cur = [(t, m.seq) for t, m in of(flight, "MISSION_CURRENT")]
    t_next = next(t for t, s in cur if s == takeoff_seq + 1)
    assert t_done <= t_next <= t_done + 1.0 + 0.02  # MISSION_CURRENT at 1 Hz
    assert max(h for _, h in heights) > target


def test_arduplane_takeoff_mode_climbs_then_loiters() -> None:
    mock = MockAutopilot(MockConfig(mission=TAKEOFF_MISSION, on_ground=True, armed=True,
                                    mode="TAKEOFF"))
    msgs = run(mock, 0.0, 90.0)
    assert mock.ground.flying and mock.mode_name == "TAKEOFF"
    fixes = of(msgs, "GLOBAL_POSITION_INT")
    assert fixes[-1][1].relative_alt / 1000.0 > 20.0
    # loitering: the ground track turns (heading changes sign of its rate only in a circle)
    hdg = [m.hdg / 100.0 for _, m in fixes[-300:]]
    assert max(hdg) - min(hdg) > 90.0
