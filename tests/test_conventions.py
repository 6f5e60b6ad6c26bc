"""The autopilots' conventions: the companion's table (companion.mavlink.autopilots) and the
mock's own reading (sitl_mock.mission_exec), each checked against the source line it cites,
then the two flown against each other."""

from __future__ import annotations

import math

import pytest
from harness import Loop
from test_missions import F, wp

from companion.core.path import Line, Orbit
from companion.flight.controller import CompanionConfig
from companion.flight.missions import items_to_mission
from companion.mavlink import wire
from companion.mavlink.autopilots import ARDUPLANE_RULES, PX4, PX4_RULES
from companion.mavlink.session import MavlinkSession, SessionConfig, TelemetryUpdated
from companion.mavlink.wire import UINT16_MAX, M
from sitl_mock.vehicle import MockAutopilot, MockConfig


def mission_current_of(mock: MockAutopilot, t: float = 1.0):
    """Run the mock and read its MISSION_CURRENT off the wire with pymavlink's parser."""
    mock.advance(t)
    out = []
    for f in mock.outgoing():
        for m in M.MAVLink(None).parse_buffer(f) or []:
            if m.get_type() == "MISSION_CURRENT":
                out.append(m)
    return out[-1]


# ---- MISSION_CURRENT.total ---------------------------------------------------------------

@pytest.mark.parametrize("n_items, total", [(4, 3), (1, 0)])
def test_arduplane_total_excludes_home(n_items, total) -> None:
    # GCS_Common.cpp GCS_MAVLINK::send_mission_current: "if (num_commands > 0) {
    # // exclude home location from the count; ... num_commands -= 1;"
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), wp(3, 900, 0))[:n_items]
    m = mission_current_of(MockAutopilot(MockConfig(flavour="arduplane", mission=items)))
    assert m.total == total
    assert ARDUPLANE_RULES.items_from_total(m.total) == n_items


@pytest.mark.parametrize("n_items, mode, state, mission_mode", [
    (4, "AUTO", M.MISSION_STATE_ACTIVE, 1),
    (4, "GUIDED", M.MISSION_STATE_NOT_STARTED, 0),
    (4, "LOITER", M.MISSION_STATE_NOT_STARTED, 0),
    (1, "GUIDED", M.MISSION_STATE_NO_MISSION, 0),
])
def test_arduplane_mission_state_and_mode(n_items, mode, state, mission_mode) -> None:
    # GCS_Common.cpp GCS_MAVLINK::send_mission_current: "mission_state(mission), //
    # mission_state" and "current_mode_requires_mission() ? 1 : 0"; ::mission_state: "if
    # (!mission.present()) return MISSION_STATE_NO_MISSION;" (AP_Mission.h present():
    # "_cmd_total > 1"), MISSION_STOPPED -> NOT_STARTED, MISSION_RUNNING -> ACTIVE;
    # Plane.h current_mode_requires_mission: "control_mode == &mode_auto". Real ArduPlane
    # SITL 90700977c553 sent 3/1 in AUTO and 2/0 in GUIDED and LOITER (docs/sitl.md); the
    # mock sent 0/0 before
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), wp(3, 900, 0))[:n_items]
    m = mission_current_of(MockAutopilot(MockConfig(flavour="arduplane", mission=items,
                                                    mode=mode)))
    assert (m.mission_state, m.mission_mode) == (state, mission_mode)


@pytest.mark.parametrize("file_items, total", [(3, 2), (1, UINT16_MAX)])
def test_px4_total_is_the_count_and_uint16_max_when_empty(file_items, total) -> None:
    # mavlink_mission.cpp MavlinkMissionManager::send_mission_current: "wpc.total =
    # _count[MAV_MISSION_TYPE_MISSION] > 0 ? _count[MAV_MISSION_TYPE_MISSION] : UINT16_MAX;"
    # (a file's home item is not uploaded to PX4: file_items - 1 items on the vehicle)
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0))[:file_items]
    mock = MockAutopilot(MockConfig(flavour="px4", mission=items))
    m = mission_current_of(mock)
    assert m.total == total
    assert PX4_RULES.items_from_total(m.total) == len(mock.items) == file_items - 1


def test_px4_total_zero_means_not_supported() -> None:
    # MAVLink common.xml MISSION_CURRENT.total: "0: Not supported, UINT16_MAX if no mission"
    assert PX4_RULES.items_from_total(0) is None
    assert PX4_RULES.items_from_total(None) is None


def test_px4_refuses_loiter_turns_at_upload() -> None:
    # mavlink_mission.cpp parse_mavlink_mission_item: no case for MAV_CMD_NAV_LOITER_TURNS;
    # "default: ... return MAV_MISSION_UNSUPPORTED;"
    assert not PX4.mission.loiter.turns_supported
    mock = MockAutopilot(MockConfig(flavour="px4"))
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190, target_sysid=1,
                                       target_compid=1))
    items = [wp(0, 0, 0), wp(1, 500, 0, M.MAV_CMD_NAV_LOITER_TURNS, 100.0)]  # PX4 numbering
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    acks = []
    for _ in range(10):
        for f in gcs.outgoing():
            mock.receive(f, 0.0)
        for f in mock.outgoing():
            for m in M.MAVLink(None).parse_buffer(f) or []:
                if m.get_type() == "MISSION_REQUEST_INT":
                    gcs.send(wire.mission_item_int(1, 1, items[m.seq]))
                elif m.get_type() == "MISSION_ACK":
                    acks.append(m.type)
    assert acks == [M.MAV_MISSION_UNSUPPORTED] and mock.items == []


@pytest.mark.parametrize("flavour, expect", [
    ("px4", {M.MAVLINK_MSG_ID_HEARTBEAT: M.MAV_RESULT_FAILED,
             M.MAVLINK_MSG_ID_MISSION_CURRENT: M.MAV_RESULT_FAILED,
             M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: M.MAV_RESULT_ACCEPTED}),
    ("arduplane", {M.MAVLINK_MSG_ID_HEARTBEAT: M.MAV_RESULT_ACCEPTED,
                   M.MAVLINK_MSG_ID_MISSION_CURRENT: M.MAV_RESULT_ACCEPTED,
                   M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: M.MAV_RESULT_ACCEPTED})])
def test_message_intervals_px4_refuses_heartbeat_and_mission_current(flavour, expect) -> None:
    # mavlink_receiver.cpp MavlinkReceiver::set_message_interval: "if (msgId ==
    # MAVLINK_MSG_ID_HEARTBEAT) { return PX4_ERROR; }" and "return (found_id ? PX4_OK :
    # PX4_ERROR);" (MISSION_CURRENT has no stream: the mission manager sends it), acked
    # VEHICLE_CMD_RESULT_FAILED. Real PX4 SIH b67c65b answered both FAILED (result 4).
    mock = MockAutopilot(MockConfig(flavour=flavour))
    acks = {}
    for mid in expect:
        mock.receive(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 100_000, 0, 0, 0, 0, 0).pack(
            M.MAVLink(None, 255, 190)), 0.0)
        for f in mock.outgoing():
            for m in M.MAVLink(None).parse_buffer(f) or []:
                if m.get_type() == "COMMAND_ACK":
                    acks[mid] = m.result
    assert acks == expect


# ---- numbering -------------------------------------------------------------------------

def test_px4_flies_item_zero_arduplane_does_not() -> None:
    # AP_Mission.h: "#define AP_MISSION_FIRST_REAL_COMMAND 1 // command #0 reserved to hold
    # home position"; PX4 has no home item (navigator/mission.cpp starts at index 0)
    px4_items = [wp(0, 0, 0), wp(1, 800, 0)]  # PX4 numbering: two waypoints
    lm = items_to_mission(px4_items, F, rules=PX4_RULES)
    (seg,) = lm.mission.segments
    assert isinstance(seg, Line) and (seg.n1_m, seg.e1_m) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert seg.length_m == pytest.approx(800.0, abs=0.01) and lm.item_seq == (1,)
    with pytest.raises(Exception, match="at least two distinct waypoints"):
        items_to_mission(px4_items, F, rules=ARDUPLANE_RULES)


def px4_loop(px4_items_as_file, **comp) -> Loop:
    loop = Loop(MockConfig(flavour="px4", mission=px4_items_as_file, start_east_m=30.0),
                CompanionConfig(engage=True, **comp))
    assert loop.run_until(lambda: loop.core.commanding, 20.0)
    return loop


def test_px4_two_waypoint_mission_is_flown() -> None:
    # the real-PX4 failure: "needs at least two distinct waypoints", then a failsafe
    loop = px4_loop((wp(0, 0, 0), wp(1, 0, 0), wp(2, 1500, 0)))
    assert loop.mock.items[0].seq == 0 and len(loop.mock.items) == 2  # as PX4 holds it
    segs = loop.core.mission.mission.segments
    assert len(segs) == 1 and isinstance(segs[0], Line) and segs[0].length_m == pytest.approx(
        1500.0, abs=0.5)
    loop.run(40.0)
    assert loop.core.commanding and abs(loop.core.result.error.ys_m) < 2.0


def test_px4_three_item_mission_has_two_legs_and_both_are_flown() -> None:
    loop = px4_loop((wp(0, 0, 0), wp(1, 0, 0), wp(2, 800, 0), wp(3, 800, 800)))
    segs = loop.core.mission.mission.segments
    assert len(segs) == 2 and loop.core.mission.item_seq == (1, 2)
    assert loop.run_until(lambda: loop.core.leg == 1, 60.0)
    loop.run(40.0)
    assert abs(loop.core.result.error.ys_m) < 2.0 and loop.mock.state.east_m > 300.0


# ---- loiters that end ------------------------------------------------------------------

def swept_turns(track: list[tuple[float, float]], cn: float, ce: float) -> float:
    """Turns about (cn, ce), unwrapped, clockwise positive (angle from north grows)."""
    ang = [math.atan2(e - ce, n - cn) for n, e in track]
    tot = 0.0
    for a, b in zip(ang, ang[1:], strict=False):
        tot += math.atan2(math.sin(b - a), math.cos(b - a))
    return tot / (2.0 * math.pi)


def test_loiter_turns_2_is_left_after_two_turns_px4_offboard(tmp_path) -> None:
    """PX4 flavour, the companion flying a mission file (PX4 would refuse the item, so the
    companion flies it itself, by PX4's rules: no exit heading without force_heading)."""
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 300, 0, M.MAV_CMD_NAV_LOITER_TURNS, 150.0),
             wp(3, 300, 1500))
    items = tuple(it if it.command != M.MAV_CMD_NAV_LOITER_TURNS else wire.MissionItem(
        it.seq, it.frame, it.command, 0, 1, 2.0, 0.0, 150.0, 0.0, it.lat_deg, it.lon_deg,
        it.alt_m) for it in items)
    loop = Loop(MockConfig(flavour="px4", mission=(wp(0, 0, 0), wp(1, 0, 0), wp(2, 300, 0)),
                           start_east_m=20.0),
                CompanionConfig(engage=True, path_source="items", mission_items=items,
                                cruise_airspeed_m_s=25.0))
    assert loop.run_until(lambda: loop.core.commanding, 20.0)
    orbit_leg = next(k for k, s in enumerate(loop.core.mission.mission.segments)
                     if isinstance(s, Orbit))
    assert loop.run_until(lambda: loop.core.leg == orbit_leg, 60.0)
    track = []
    done = loop.run_until(lambda: (track.append((loop.mock.state.north_m,
                                                 loop.mock.state.east_m)) or
                                   loop.core.leg > orbit_leg), 200.0)
    assert done
    orbit = loop.core.mission.mission.segments[orbit_leg]
    on_circle = [p for p in track if math.hypot(p[0] - orbit.centre_n_m, p[1] - orbit.centre_e_m)
                 <= orbit.radius_m + 10.0]
    turns = swept_turns(on_circle, orbit.centre_n_m, orbit.centre_e_m)
    print(f"turns flown before leaving: {turns:.4f}")
    assert 2.0 <= turns <= 2.005, turns  # measured 2.0024: the fix after the 720th degree
    assert any("loiter item 2 complete (2 turns)" in n for _, n in loop.notices)


# ---- mission changes and home, as the autopilots signal them ------------------------------

def _msg_id(f: bytes) -> int:
    return int.from_bytes(f[7:10], "little") if f[:1] == b"\xfd" and len(f) > 9 else -1


def count_downloads(loop: Loop) -> list[int]:
    """Taps the companion's outgoing frames; the list's length is the MISSION_REQUEST_LIST
    frames sent (one per download, retries included)."""
    sent: list[int] = []
    prev = loop.to_mock

    def tap(f: bytes) -> bool:
        if _msg_id(f) == M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            sent.append(1)
        return prev(f)

    loop.to_mock = tap
    return sent


def downloads(loop: Loop) -> int:
    return len(loop.download_log)  # type: ignore[attr-defined]


def watched(loop: Loop) -> Loop:
    loop.download_log = count_downloads(loop)  # type: ignore[attr-defined]
    return loop


def test_arduplane_mission_is_read_once_not_every_second() -> None:
    """The issue's loop: total (home excluded) != count (home included) -> a re-read every
    second, back to leg 0 each time (185 re-reads in 189 s on real ArduPlane)."""
    loop = watched(Loop(MockConfig(flavour="arduplane", mission=(
        wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0), wp(3, 3000, 800))),
        CompanionConfig(engage=True)))
    loop.run(60.0)
    assert downloads(loop) == 1 and loop.core.commanding


def test_a_download_before_home_waits_for_home_and_never_anchors_at_0_0() -> None:
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
    loop = watched(Loop(MockConfig(flavour="arduplane", mission=items, home_after_s=15.0,
                                   start_east_m=30.0), CompanionConfig(engage=True)))
    loop.run(10.0)
    assert downloads(loop) == 1 and loop.core.mission is None  # item 0 read as 0 / 0
    assert loop.core.paths.frame is None
    assert any("waiting for a valid home" in n for _, n in loop.notices)
    assert loop.run_until(lambda: loop.core.commanding, 20.0)
    frame = loop.core.paths.frame
    assert (frame.lat0_deg, frame.lon0_deg) == pytest.approx((F.lat0_deg, F.lon0_deg), abs=1e-7)
    loop.run(20.0)
    assert abs(loop.core.result.error.ys_m) < 5.0  # flying the real leg, not one at 0 / 0


def upload(loop: Loop, items) -> bool:
    """A GCS (sysid 255) uploads ``items`` to the mock over the companion's link."""
    gcs = MavlinkSession(SessionConfig(own_sysid=255, own_compid=190, target_sysid=1,
                                       target_compid=1))
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    for _ in range(200):
        for f in gcs.outgoing():
            loop.mock.receive(f, loop.t)
        for f in loop.mock.outgoing():
            for m in M.MAVLink(None).parse_buffer(f) or []:
                if m.get_type() == "MISSION_REQUEST_INT" and m.target_system == 255:
                    gcs.send(wire.mission_item_int(1, 1, items[m.seq]))
                elif m.get_type() == "MISSION_ACK" and m.target_system == 255:
                    loop.core.handle(loop.session.receive(f, loop.t), loop.t)
                    return m.type == M.MAV_MISSION_ACCEPTED
            loop.core.handle(loop.session.receive(f, loop.t), loop.t)
    return False


def test_an_upload_of_a_same_count_mission_is_read_again() -> None:
    """Same count, so MISSION_CURRENT.total cannot tell (ArduPilot has no mission_id): the
    MISSION_ACK that ends the upload does."""
    first = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
    loop = watched(Loop(MockConfig(flavour="arduplane", mission=first, start_east_m=30.0),
                        CompanionConfig(engage=True)))
    assert loop.run_until(lambda: loop.core.commanding, 10.0)
    second = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 0, 3000))
    assert upload(loop, second)
    assert loop.run_until(lambda: downloads(loop) == 2, 5.0)
    loop.run(2.0)
    (seg,) = loop.core.mission.mission.segments
    assert (seg.n2_m, seg.e2_m) == pytest.approx((0.0, 3000.0), abs=0.5)


def test_a_home_only_mission_is_announced_once_then_a_real_one_is_read() -> None:
    loop = watched(Loop(MockConfig(flavour="arduplane", mission=(wp(0, 0, 0),)),
                        CompanionConfig()))
    loop.run(30.0)
    # MISSION_CURRENT.total 0 (home excluded) agrees with the 1 item held: no re-read loop
    assert downloads(loop) == 1 and loop.core.mission is None
    assert sum("no navigation items" in n for _, n in loop.notices) == 1
    assert upload(loop, (wp(0, 0, 0), wp(1, 0, 0), wp(2, 2000, 0)))
    assert loop.run_until(lambda: loop.core.mission is not None, 5.0)
    assert downloads(loop) == 2


def test_home_moved_re_anchors_the_frame() -> None:
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
    loop = Loop(MockConfig(flavour="px4", mission=items), CompanionConfig())
    assert loop.run_until(lambda: loop.core.mission is not None, 10.0)
    moved = F.to_geodetic(100.0, 0.0, 0.0)
    loop.core.handle([TelemetryUpdated(wire.HomePosition(moved[0], moved[1], 584.0),
                                       loop.t)], loop.t)
    assert loop.core.paths.frame.lat0_deg == pytest.approx(moved[0], abs=1e-9)
    (seg,) = loop.core.mission.mission.segments  # the same items, 100 m further south now
    assert (seg.n1_m, seg.n2_m) == pytest.approx((-100.0, 2900.0), abs=0.05)


def test_the_leg_follows_mission_current_in_auto() -> None:
    """Not commanding, the autopilot in AUTO advances its own mission: the companion's leg
    is the one ending at the autopilot's current item."""
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 600, 0), wp(3, 600, 600), wp(4, 0, 600))
    loop = Loop(MockConfig(flavour="arduplane", mission=items), CompanionConfig())
    seen: list[int] = []

    def tap(f: bytes) -> bool:
        if _msg_id(f) == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            seen.append(M.MAVLink(None).parse_buffer(f)[0].seq)
        return True

    loop.to_companion = tap
    assert loop.run_until(lambda: seen and seen[-1] == 3, 80.0)
    assert loop.core.mission.item_seq[loop.core.leg] == 3


# ---- the mock's own loiter exits, in AUTO ------------------------------------------------

def mission_current_trace(mock: MockAutopilot, seconds: float, dt: float = 0.05):
    """(t, seq, north, east) at each MISSION_CURRENT the mock sends, read with pymavlink."""
    out, t = [], 0.0
    track = []
    while t < seconds:
        t += dt
        mock.advance(t)
        track.append((t, mock.state.north_m, mock.state.east_m))
        for f in mock.outgoing():
            for m in M.MAVLink(None).parse_buffer(f) or []:
                if m.get_type() == "MISSION_CURRENT":
                    out.append((t, m.seq))
    return out, track


def test_arduplane_mock_leaves_loiter_turns_2_after_two_turns_and_lined_up() -> None:
    # commands_logic.cpp verify_loiter_turns: "if (loiter.sum_cd > loiter.total_cd ...)"
    # then verify_loiter_heading -> ModeLoiter::isHeadingLinedUp (10 deg)
    turns_item = wire.MissionItem(2, 3, M.MAV_CMD_NAV_LOITER_TURNS, 0, 1, 2.0, 0.0, 150.0, 0.0,
                                  *F.to_geodetic(600.0, 0.0, 0.0)[:2], 100.0)
    items = (wp(0, 0, 0), wp(1, 0, 0), turns_item, wp(3, 600, 2000))
    mock = MockAutopilot(MockConfig(flavour="arduplane", mission=items))
    cur, track = mission_current_trace(mock, 260.0)
    t_left = next(t for t, s in cur if s == 3)
    on = [(n, e) for t, n, e in track if t <= t_left
          and math.hypot(n - 600.0, e) <= 150.0 + 5.0]
    turns = swept_turns(on, 600.0, 0.0)
    print(f"ArduPlane mock: {turns:.3f} turns before item 3")
    assert 2.0 <= turns <= 3.0  # two turns, then at most one more to line up with item 3


def test_px4_mock_leaves_loiter_time_after_its_time_inside() -> None:
    # mission_block.cpp: reached within NAV_ACC_RAD + radius, then "now >= time_inside * 1_s
    # + _time_wp_reached"; no exit course without force_heading (param2)
    time_item = wire.MissionItem(2, 3, M.MAV_CMD_NAV_LOITER_TIME, 0, 1, 40.0, 0.0, 150.0, 0.0,
                                 *F.to_geodetic(600.0, 0.0, 0.0)[:2], 100.0)
    items = (wp(0, 0, 0), wp(1, 0, 0), time_item, wp(3, 600, 2000))  # file numbering
    mock = MockAutopilot(MockConfig(flavour="px4", mission=items))
    cur, track = mission_current_trace(mock, 200.0)
    t_left = next(t for t, s in cur if s == 2)  # PX4 numbering: the loiter is seq 1
    t_reached = next(t for t, n, e in track if math.hypot(n - 600.0, e) <= 150.0 + 10.0)
    print(f"PX4 mock: left {t_left - t_reached:.2f} s after reaching the circle")
    assert 40.0 <= t_left - t_reached <= 40.0 + 1.0 + 0.1  # MISSION_CURRENT at 1 Hz
