"""The MAVLink session through its public inputs (bytes and time): the mission download's
duplicates, command retries as the wire shows them, frames from other components, mission
acks, and a captured signed frame replayed. Frames are packed and read with pymavlink."""

import math

import pytest
from test_link import autopilot, frame, hb

from companion.mavlink import wire
from companion.mavlink.session import (
    CommandTimedOut,
    MavlinkSession,
    MissionDownloaded,
    SessionConfig,
)
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockAutopilot, MockConfig


def parsed(frames: list[bytes]) -> list:
    out = []
    for f in frames:
        out += [m for m in M.MAVLink(None).parse_buffer(f) or [] if m.get_type() != "BAD_DATA"]
    return out


def found(s: MavlinkSession, ap) -> None:
    s.receive(hb(ap), 0.0)
    s.outgoing()


def item(ap, seq: int) -> bytes:
    return frame(ap, M.MAVLink_mission_item_int_message(
        1, 191, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
        -353600000 + seq * 10000, 1491600000, 100.0, M.MAV_MISSION_TYPE_MISSION))


def requested(s: MavlinkSession) -> list[int]:
    return [m.seq for m in parsed(s.outgoing()) if m.get_type() == "MISSION_REQUEST_INT"]


def test_a_duplicate_mission_count_does_not_restart_the_download() -> None:
    s, ap = MavlinkSession(), autopilot()
    found(s, ap)
    s.start_mission_download(0.0)
    s.outgoing()
    count = frame(ap, M.MAVLink_mission_count_message(1, 191, 3, M.MAV_MISSION_TYPE_MISSION))
    s.receive(count, 0.1)
    assert requested(s) == [0]
    s.receive(item(ap, 0), 0.2)
    assert requested(s) == [1]
    assert s.receive(count, 0.25) == []  # a duplicate (the autopilot's own retry)
    assert requested(s) == []  # not item 0 again
    s.receive(item(ap, 1), 0.3)
    assert requested(s) == [2]
    events = s.receive(item(ap, 2), 0.4)
    done = [e for e in events if isinstance(e, MissionDownloaded)]
    assert len(done) == 1 and [it.seq for it in done[0].items] == [0, 1, 2]
    assert [m.get_type() for m in parsed(s.outgoing())] == ["MISSION_ACK"]


def test_each_retry_carries_the_next_confirmation() -> None:
    # MAVLink command protocol: a resent COMMAND_LONG increments confirmation (0, 1, 2, ...)
    s, ap = MavlinkSession(SessionConfig(command_timeout_s=1.0, command_retries=3)), autopilot()
    found(s, ap)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)
    confirmations = [m.confirmation for m in parsed(s.outgoing())]
    events = []
    for k in range(1, 60):
        events += s.poll(0.1 * k)
        confirmations += [m.confirmation for m in parsed(s.outgoing())
                          if m.get_type() == "COMMAND_LONG"]
    assert confirmations == [0, 1, 2, 3]
    assert [e.command for e in events if isinstance(e, CommandTimedOut)] == [
        M.MAV_CMD_DO_SET_MODE]


def test_heartbeats_from_another_component_of_the_autopilot_are_not_the_autopilots() -> None:
    s, ap = MavlinkSession(), autopilot(1, 1)
    camera = autopilot(1, 100)
    found(s, ap)
    # a camera on the same system reports a different "mode": it must not be taken as ours
    cam_hb = frame(camera, wire.heartbeat(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
    assert s.receive(cam_hb, 0.5) == []
    assert s.stats.foreign_frames >= 1
    ev = s.receive(hb(ap, custom_mode=15), 1.0)
    assert [e.mode_name for e in ev if hasattr(e, "mode_name")] == ["GUIDED"]


def test_mission_acks_with_errors_do_not_count_as_a_download() -> None:
    s, ap = MavlinkSession(), autopilot()
    found(s, ap)
    s.start_mission_download(0.0)
    s.outgoing()
    for err in (M.MAV_MISSION_ERROR, M.MAV_MISSION_DENIED, M.MAV_MISSION_INVALID_SEQUENCE):
        ev = s.receive(frame(ap, M.MAVLink_mission_ack_message(1, 191, err,
                                                                M.MAV_MISSION_TYPE_MISSION)), 0.1)
        assert not [e for e in ev if isinstance(e, MissionDownloaded)]
    assert s.mission_download_active  # still waiting for MISSION_COUNT, retried by the timer


def _signed_pair():
    key = bytes(range(32))
    mock = MockAutopilot(MockConfig(signing_key=key, signing_unix_time_s=1.7e9))
    s = MavlinkSession(SessionConfig(signing_key=key, signing_unix_time_s=1.7e9))
    return mock, s


def test_a_captured_signed_frame_replayed_later_is_refused() -> None:
    mock, s = _signed_pair()
    mock.advance(0.1)
    frames = mock.outgoing()
    heartbeat = next(f for f in frames if f[7:10] == b"\x00\x00\x00")  # msgid 0
    assert heartbeat[2] & 1  # signed
    assert s.receive(heartbeat, 0.1)  # the first time: the autopilot found
    mock.advance(1.2)
    for f in mock.outgoing():
        s.receive(f, 1.2)
    before = s.stats.forged_frames + s.stats.bad_frames
    # the same bytes again: a valid signature, but its timestamp is not newer than the link's
    assert s.receive(heartbeat, 1.3) == []
    assert s.stats.forged_frames + s.stats.bad_frames == before + 1


# ---- the setpoint, checked just before it is encoded ---------------------------------------

def _zyx_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of R = Rz(yaw) Ry(pitch) Rx(roll), by the half-angle products."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def test_a_setpoint_goes_out_as_pymavlink_reads_it() -> None:
    s, ap = MavlinkSession(SessionConfig(own_sysid=1, own_compid=191)), autopilot(1, 1)
    found(s, ap)
    assert s.send_attitude_target(12.3456, 198, 0.3, -0.1, 1.2, 0.55, math.radians(35)) is None
    (m,) = [m for m in parsed(s.outgoing()) if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert (m.target_system, m.target_component, m.type_mask) == (1, 1, 198)
    assert m.time_boot_ms == 12345
    assert list(m.q) == pytest.approx(_zyx_quaternion(0.3, -0.1, 1.2), abs=1e-6)
    assert m.thrust == pytest.approx(0.55)
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)
    assert m.get_srcSystem() == 1 and m.get_srcComponent() == 191


@pytest.mark.parametrize("roll, pitch, yaw, thrust, why", [
    (math.nan, 0.0, 0.0, 0.5, "roll not finite"),
    (0.0, math.inf, 0.0, 0.5, "pitch not finite"),
    (0.0, 0.0, -math.inf, 0.5, "yaw not finite"),
    (0.0, 0.0, 0.0, math.nan, "thrust not finite"),
    (math.radians(36), 0.0, 0.0, 0.5, "beyond the bank limit"),
    (0.0, math.radians(46), 0.0, 0.5, "beyond the pitch limit"),
    (0.0, 0.0, 0.0, 1.01, "outside 0..1"),
    (0.0, 0.0, 0.0, -0.01, "outside 0..1"),
    (0.0, 0.0, 7.0, 0.5, "yaw out of range"),
])
def test_a_bad_setpoint_is_never_sent_and_is_counted(roll, pitch, yaw, thrust, why) -> None:
    s, ap = MavlinkSession(), autopilot()
    found(s, ap)
    got = s.send_attitude_target(1.0, 7, roll, pitch, yaw, thrust, math.radians(35))
    assert got is not None and why in got
    assert s.outgoing() == []
    assert sum(s.stats.setpoints_refused.values()) == 1 and got in s.stats.setpoints_refused


def test_setpoints_at_the_limits_go_out() -> None:
    s, ap = MavlinkSession(), autopilot()
    found(s, ap)
    lim = math.radians(35)
    for roll, pitch, thrust in ((lim, math.radians(45), 0.0), (-lim, -math.radians(45), 1.0)):
        assert s.send_attitude_target(1.0, 7, roll, pitch, 2 * math.pi, thrust, lim) is None
    assert len([m for m in parsed(s.outgoing()) if m.get_type() == "SET_ATTITUDE_TARGET"]) == 2
    assert s.send_attitude_target(math.nan, 7, 0.0, 0.0, 0.0, 0.5, lim) == "time not finite"
