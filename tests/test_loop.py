"""The companion against the mock autopilot, both sans-IO, in simulated time (no sockets)."""

import random

import pytest
from harness import Loop
from test_missions import wp

from companion.flight.controller import CompanionConfig
from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, SessionConfig
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockAutopilot, MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
ORBIT_MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 600, 0),
                 wp(3, 600, 600, M.MAV_CMD_NAV_LOITER_UNLIM, 600.0))


def engaged_loop(flavour: str, **comp) -> Loop:
    loop = Loop(MockConfig(flavour=flavour, mission=MISSION, start_east_m=40.0),
                CompanionConfig(engage=True, **comp))
    assert loop.run_until(lambda: loop.core.commanding, 10.0)
    return loop


def last_setpoint_after(loop: Loop, t: float) -> list[float]:
    return [x for x in loop.sent_setpoint_times if x > t]


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_engages_and_tracks_the_leg(flavour) -> None:
    loop = engaged_loop(flavour)
    assert loop.mock.in_guided
    loop.run(40.0)
    assert abs(loop.core.result.error.ys_m) < 0.2
    assert loop.core.counters.setpoints_outside_guided == 0
    # only the PX4 pre-stream (required before OFFBOARD) ever reaches a vehicle outside it
    assert loop.mock.stats.setpoints_ignored_not_guided <= loop.core.counters.prestream_setpoints
    assert abs(-loop.mock.state.down_m - 100.0) < 5.0  # TECS (ArduPlane) or ours (PX4)
    if flavour == "arduplane":
        assert loop.mock.forced_pitch is None and loop.mock.forced_throttle is None
    else:
        assert loop.mock.forced_pitch is not None and loop.mock.forced_throttle is not None


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_pilot_mode_change_stops_commanding(flavour) -> None:
    loop = engaged_loop(flavour)
    loop.run(5.0)
    t_change = loop.t
    pilot_selects(loop, "LOITER")
    applied = loop.mock.stats.setpoints_applied
    # the companion learns of it from the next HEARTBEAT; nothing after that (PX4: only the
    # stream that lets the pilot select OFFBOARD again, which PX4 ignores in LOITER)
    loop.run(3.0)
    late = last_setpoint_after(loop, t_change + 1.0 + 0.02)
    assert late == [] or flavour == "px4"
    assert loop.mock.stats.setpoints_applied == applied
    assert not loop.core.commanding and "not in guided" in loop.core.stop_reason
    loop.run(10.0)
    assert not loop.mock.in_guided  # and it did not take the vehicle back
    assert loop.core.counters.setpoints_outside_guided == 0


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_disarm_stops_commanding(flavour) -> None:
    loop = engaged_loop(flavour)
    loop.run(2.0)
    t = loop.t
    loop.mock.armed = False
    loop.run(3.0)
    assert last_setpoint_after(loop, t + 1.0 + 0.02) == []
    assert loop.core.stop_reason == "disarmed"


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_stale_telemetry_stops_and_fresh_telemetry_resumes(flavour) -> None:
    loop = engaged_loop(flavour, stale_after_s=0.5)
    loop.run(3.0)
    period = 1.0 / 25.0
    loop.telemetry_enabled = False
    t_off = loop.t
    loop.run(0.9)  # well under PX4's 1 s offboard-loss timeout
    last = loop.sent_setpoint_times[-1]
    assert last <= t_off + 0.5 + period
    assert loop.core.stop_reason == "telemetry stale"
    loop.telemetry_enabled = True
    t_on = loop.t
    loop.run(1.5)
    resumed = last_setpoint_after(loop, t_on)
    assert resumed and resumed[0] - t_on <= 1.0


def test_arduplane_holds_the_roll_3_s_then_falls_back_to_its_own_navigation() -> None:
    loop = engaged_loop("arduplane")
    loop.run(5.0)
    loop.mock.forced_roll = (0.3, loop.t)  # a last setpoint of 0.3 rad
    t_stop = loop.t
    loop.to_mock = lambda b: False  # the stream stops
    loop.run(2.5)
    assert loop.mock.bank_cmd == pytest.approx(0.3)
    loop.run(1.0)
    assert loop.t - t_stop > 3.0
    assert loop.mock.bank_cmd != pytest.approx(0.3)  # its own loiter now
    assert loop.mock.mode_name == "GUIDED"  # no mode change, no failsafe


def acks_seen(frames: list[bytes]) -> list[int]:
    out = []
    for f in frames:
        for m in M.MAVLink(None).parse_buffer(f) or []:
            if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_SET_MODE:
                out.append(m.result)
    return out


def pilot_selects(loop: Loop, name: str) -> None:
    """A GCS (sysid 255) asks the autopilot for a mode, as a pilot would."""
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190))
    custom = loop.mock._mode_from_name(name)
    gcs.send(wire.command_long(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                               *loop.mock.flavour.set_mode_params(custom)))
    for f in gcs.outgoing():
        loop.mock.receive(f, loop.t)


def test_px4_refuses_offboard_without_a_stream_then_fails_safe_and_returns() -> None:
    mock = MockAutopilot(MockConfig(flavour="px4", mission=MISSION))  # nobody streams
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190))
    mock.advance(2.0)
    gcs.send(wire.command_long(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1.0, 6.0, 0.0))
    for f in gcs.outgoing():
        mock.receive(f, 2.0)
    assert acks_seen(mock.outgoing()) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert not mock.in_guided
    # with a stream (engage) it is accepted
    loop2 = engaged_loop("px4")
    loop2.run(2.0)
    loop2.to_mock = lambda b: False
    loop2.run(1.5)
    assert loop2.mock.mode_name == "POSCTL"  # COM_OF_LOSS_T failsafe: Position mode
    # PX4 keeps OFFBOARD as the intended mode: a resumed stream (here from another
    # controller's session, bytes only) brings it back by itself
    other = MavlinkSession(SessionConfig(own_sysid=1, own_compid=191))
    for k in range(10):
        t = loop2.t + 0.02 * k
        other.send(wire.set_attitude_target(t, 1, 1, 0, 0.0, 0.0, 0.0, 0.5))
        for f in other.outgoing():
            loop2.mock.receive(f, t)
        loop2.mock.advance(t)
    assert loop2.mock.mode_name == "OFFBOARD"


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_mission_download_survives_dropped_packets(flavour) -> None:
    rng = random.Random(7)
    loop = Loop(MockConfig(flavour=flavour, mission=ORBIT_MISSION), CompanionConfig())
    loop.to_mock = lambda b: rng.random() > 0.3
    loop.to_companion = lambda b: rng.random() > 0.3
    assert loop.run_until(lambda: loop.core.mission is not None, 60.0)
    segs = loop.core.mission.mission.segments
    assert len(segs) == 2 and segs[1].radius_m == 600.0


def test_mission_change_is_read_again() -> None:
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    first = loop.core.mission
    loop.mock.items = list(ORBIT_MISSION)
    loop.mock._rebuild_mission()
    assert loop.run_until(lambda: loop.core.mission is not first, 10.0)
    assert len(loop.core.mission.mission.segments) == 2


def test_type_mask_7_would_force_pitch_and_yaw_on_arduplane() -> None:
    # Why the companion sends 198: ArduPlane's own decoding, in the mock.
    loop = engaged_loop("arduplane")
    gcs = MavlinkSession()
    gcs.send(wire.set_attitude_target(0, 1, 1, 7, 0.2, 0.1, 0.0, 0.5))
    for f in gcs.outgoing():
        loop.mock.receive(f, loop.t)
    assert loop.mock.forced_pitch is not None
    assert loop.mock.forced_throttle is not None


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_link_loss_and_recovery_without_a_restart(flavour) -> None:
    loop = engaged_loop(flavour)
    loop.run(3.0)
    loop.to_mock = lambda b: False
    loop.to_companion = lambda b: False
    loop.run(5.0)  # both ways silent: beyond the 3 s link timeout
    assert not loop.core.link_up and not loop.core.commanding
    assert any("link lost" in n for _, n in loop.notices)
    loop.to_mock = lambda b: True
    loop.to_companion = lambda b: True
    t_back = loop.t
    if flavour == "px4":
        # PX4 failed safe to Position mode meanwhile; with --engage the companion asks again
        assert loop.run_until(lambda: loop.core.commanding, 10.0)
    else:
        assert loop.run_until(lambda: loop.core.commanding, 3.0)
    assert loop.t - t_back < 10.0 and loop.core.counters.setpoints_outside_guided == 0


def test_a_gcs_uploads_a_new_mission_and_the_companion_reads_it_again() -> None:
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    first = loop.core.mission
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190, target_sysid=1,
                                       target_compid=1))
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(ORBIT_MISSION), 0))
    acked = False
    for _ in range(200):  # the upload handshake, frame by frame
        for f in gcs.outgoing():
            loop.mock.receive(f, loop.t)
        for f in loop.mock.outgoing():
            for m in M.MAVLink(None).parse_buffer(f) or []:
                if m.get_type() == "MISSION_REQUEST_INT" and m.target_system == 255:
                    gcs.send(wire.mission_item_int(1, 1, ORBIT_MISSION[m.seq]))
                elif m.get_type() == "MISSION_ACK" and m.target_system == 255:
                    acked = m.type == M.MAV_MISSION_ACCEPTED
            loop.core.handle(loop.session.receive(f, loop.t), loop.t)
        if acked:
            break
    assert acked and len(loop.mock.items) == len(ORBIT_MISSION)
    assert loop.run_until(lambda: loop.core.mission is not first, 10.0)
    assert len(loop.core.mission.mission.segments) == 2


def test_px4_with_engage_off_streams_so_the_pilot_can_select_offboard() -> None:
    # issue 9: "Switching to Offboard is currently not available": nothing streamed before
    # OFFBOARD (old code: the pilot's request is TEMPORARILY_REJECTED, the companion never flies)
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=40.0),
                CompanionConfig(engage=False))
    loop.run(3.0)
    assert not loop.mock.in_guided and loop.core.counters.prestream_setpoints > 0
    pilot_selects(loop, "GUIDED")  # OFFBOARD in the mock's PX4 table
    assert loop.mock.in_guided
    assert loop.run_until(lambda: loop.core.commanding, 2.0)
    assert loop.core.counters.setpoints_outside_guided == 0
