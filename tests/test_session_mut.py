"""The MAVLink session's retries, deadlines, counters, addressing and signing gate, through its
public inputs only: bytes and the time fed in; events, bytes out (read back with pymavlink's
own parser) and the timer it asks for. Written against the survivors of
``python3 bench/mutation.py session``; each expected value comes from the MAVLink protocol
(mission, command, parameter and signing microservices) or from pymavlink, not from the code.

Times are binary fractions (0.25, 0.5, ...) so that "exactly at the deadline" is exact."""

from __future__ import annotations

import ctypes
import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as pm
from test_link import autopilot, frame, hb
from test_session_gaps import parsed

from companion.mavlink import wire
from companion.mavlink.session import (
    AutopilotRebooted,
    BootClock,
    CancelReason,
    CommandAcked,
    CommandCancelled,
    CommandTimedOut,
    HeartbeatReceived,
    LinkLost,
    MavlinkSession,
    MissionDownloaded,
    MissionDownloadFailed,
    OtherControllerGone,
    OtherControllerSeen,
    ParamsRead,
    SessionConfig,
    StatusText,
    TelemetryOnTime,
    TelemetryStale,
    TelemetryUpdated,
)
from companion.mavlink.wire import M

SYS, COMP = 7, 3  # the autopilot: sysid != compid, so that a swapped target shows
QUIET = {"heartbeat_period_s": 1000.0, "link_timeout_s": 1000.0}  # only the timer under test


def session(**cfg) -> tuple[MavlinkSession, M.MAVLink]:
    """A session that has found an ArduPilot autopilot at SYS/COMP and sent its heartbeat."""
    s, ap = MavlinkSession(SessionConfig(**cfg)), autopilot(SYS, COMP)
    s.receive(hb(ap), 0.0)
    s.handle_timer(0.0)
    s.outgoing()
    return s, ap


def of_type(s: MavlinkSession, name: str) -> list:
    return [m for m in parsed(s.outgoing()) if m.get_type() == name]


def run_timer(s: MavlinkSession, until_s: float, name: str, limit: int = 50) -> list:
    """Call handle_timer exactly when get_timer asks, until ``until_s``: [(t, events, sent)]
    with the messages of type ``name`` it sent. The timer must always move forward."""
    out, now = [], -math.inf
    for _ in range(limit):
        t = s.get_timer()
        assert t > now, "the session asked to run in the past"
        if t > until_s:
            return out
        now = t
        out.append((t, s.handle_timer(t), of_type(s, name)))
    raise AssertionError("the timer never got past until_s")


def done(out: list, cls: type) -> list:
    return [(t, e) for t, events, _ in out for e in events if isinstance(e, cls)]


# ---- mission download (MAVLink mission protocol) ----------------------------------------

def count_msg(n: int, mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> M.MAVLink_message:
    return M.MAVLink_mission_count_message(1, 191, n, mission_type)


def item_msg(seq: int, lat_e7: int = -353600000,
             mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> M.MAVLink_message:
    return M.MAVLink_mission_item_int_message(
        1, 191, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, 0, lat_e7 + seq * 1000, 1491600000, 100.0, mission_type)


def test_the_list_request_is_resent_at_each_timeout_then_the_download_fails() -> None:
    s, _ = session(mission_timeout_s=1.0, mission_retries=5, **QUIET)
    s.start_mission_download(0.0)
    (req,) = of_type(s, "MISSION_REQUEST_LIST")
    assert (req.target_system, req.target_component, req.mission_type) == (
        SYS, COMP, M.MAV_MISSION_TYPE_MISSION)
    out = run_timer(s, 100.0, "MISSION_REQUEST_LIST")
    resent = [t for t, _, sent in out if sent]
    assert resent == [1.0, 2.0, 3.0, 4.0, 5.0]  # 5 retries, each a timeout after the last
    assert done(out, MissionDownloadFailed) == [(6.0, MissionDownloadFailed("no MISSION_COUNT"))]
    assert not s.mission_download_active
    assert s.handle_timer(7.0) == [] and of_type(s, "MISSION_REQUEST_LIST") == []


def test_an_item_that_never_comes_is_named_and_each_item_has_its_own_retries() -> None:
    s, ap = session(mission_timeout_s=1.0, mission_retries=2, **QUIET)
    s.start_mission_download(0.0)
    s.receive(frame(ap, count_msg(2)), 0.25)
    (req,) = of_type(s, "MISSION_REQUEST_INT")
    assert (req.target_system, req.target_component, req.seq, req.mission_type) == (
        SYS, COMP, 0, M.MAV_MISSION_TYPE_MISSION)
    out = run_timer(s, 2.5, "MISSION_REQUEST_INT")  # item 0 asked again at 1.25 and 2.25
    assert [(t, [m.seq for m in sent]) for t, _, sent in out if sent] == [(1.25, [0]), (2.25, [0])]
    s.receive(frame(ap, item_msg(0)), 2.5)  # the last retry answered
    assert [m.seq for m in of_type(s, "MISSION_REQUEST_INT")] == [1]
    out = run_timer(s, 100.0, "MISSION_REQUEST_INT")
    assert [t for t, _, sent in out if sent] == [3.5, 4.5]  # item 1: its own 2 retries
    assert done(out, MissionDownloadFailed) == [(5.5, MissionDownloadFailed(
        "item 1 never came"))]


def test_the_first_item_never_coming_is_not_a_missing_count() -> None:
    s, ap = session(mission_timeout_s=1.0, mission_retries=1, **QUIET)
    s.start_mission_download(0.0)
    s.receive(frame(ap, count_msg(3)), 0.5)
    out = run_timer(s, 100.0, "MISSION_REQUEST_INT")
    assert [e for _, e in done(out, MissionDownloadFailed)] == [
        MissionDownloadFailed("item 0 never came")]


def test_an_invalid_item_is_dropped_counted_and_named_when_no_valid_one_comes() -> None:
    s, ap = session(mission_timeout_s=1.0, mission_retries=1, **QUIET)
    s.start_mission_download(0.0)
    s.receive(frame(ap, count_msg(1)), 0.25)
    s.outgoing()
    bad = frame(ap, item_msg(0, lat_e7=950000000))  # latitude 95 degrees
    assert s.receive(bad, 0.5) == [] and s.receive(bad, 0.75) == []
    (reason,) = s.stats.dropped
    assert "MISSION_ITEM" in reason and s.stats.dropped[reason] == 2
    # an invalid fix meanwhile is dropped too, and leaves the download alone
    fix = frame(ap, wire.global_position_int(1.0, 95.0, 149.0, 600, 100, 20, 0, 0, 0.0))
    assert s.receive(fix, 0.8) == [] and sum(s.stats.dropped.values()) == 3
    assert s.mission_download_active
    out = run_timer(s, 100.0, "MISSION_REQUEST_INT")
    assert [e for _, e in done(out, MissionDownloadFailed)] == [
        MissionDownloadFailed(f"item 0 never came ({reason})")]


def test_an_invalid_item_with_no_download_is_only_counted() -> None:
    s, ap = session()
    assert s.receive(frame(ap, item_msg(0, lat_e7=950000000)), 0.5) == []
    assert sum(s.stats.dropped.values()) == 1 and s.outgoing() == []


def test_other_mission_types_and_a_repeated_count_leave_the_download_alone() -> None:
    s, ap = session(mission_timeout_s=1.0)
    s.start_mission_download(0.0)
    s.outgoing()
    s.receive(frame(ap, count_msg(2)), 0.25)
    assert [m.seq for m in of_type(s, "MISSION_REQUEST_INT")] == [0]
    # the autopilot repeats its MISSION_COUNT before item 0: already downloading
    assert s.receive(frame(ap, count_msg(2)), 0.3) == []
    assert s.receive(frame(ap, count_msg(9, M.MAV_MISSION_TYPE_FENCE)), 0.3) == []
    assert s.receive(frame(ap, item_msg(0, mission_type=M.MAV_MISSION_TYPE_FENCE)), 0.3) == []
    assert of_type(s, "MISSION_REQUEST_INT") == []
    s.receive(frame(ap, item_msg(0)), 0.4)
    assert [m.seq for m in of_type(s, "MISSION_REQUEST_INT")] == [1]
    (ev,) = s.receive(frame(ap, item_msg(1)), 0.5)
    assert isinstance(ev, MissionDownloaded) and [it.seq for it in ev.items] == [0, 1]
    assert ev.items[1].lat_deg == pytest.approx((-353600000 + 1000) * 1e-7)
    (ack,) = of_type(s, "MISSION_ACK")
    assert (ack.target_system, ack.target_component, ack.type, ack.mission_type) == (
        SYS, COMP, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)


@pytest.mark.parametrize("n", [0, 1])
def test_empty_and_one_item_missions(n: int) -> None:
    s, ap = session()
    s.start_mission_download(0.0)
    s.outgoing()
    events = s.receive(frame(ap, count_msg(n)), 0.25)
    if n:
        assert events == [] and [m.seq for m in of_type(s, "MISSION_REQUEST_INT")] == [0]
        events = s.receive(frame(ap, item_msg(0)), 0.5)
    (ev,) = events
    assert isinstance(ev, MissionDownloaded) and [it.seq for it in ev.items] == list(range(n))
    assert [m.type for m in of_type(s, "MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
    assert not s.mission_download_active


def test_the_timer_names_the_mission_deadline() -> None:
    s, _ = session(mission_timeout_s=1.5, **QUIET)
    s.start_mission_download(0.25)
    assert s.get_timer() == 1.75


# ---- commands (MAVLink command protocol) ----------------------------------------------

def test_a_command_is_resent_at_each_timeout_then_times_out_with_its_params() -> None:
    s, _ = session(command_timeout_s=1.0, command_retries=3, **QUIET)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.0)
    assert [m.confirmation for m in of_type(s, "COMMAND_LONG")] == [0]
    out = run_timer(s, 100.0, "COMMAND_LONG")
    assert [(t, [m.confirmation for m in sent]) for t, _, sent in out if sent] == [
        (1.0, [1]), (2.0, [2]), (3.0, [3])]
    assert done(out, CommandTimedOut) == [
        (4.0, CommandTimedOut(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0)))]


def test_the_confirmation_stops_at_255() -> None:
    # COMMAND_LONG.confirmation is a uint8: it counts the retransmissions, at most 255
    s, _ = session(command_timeout_s=1.0, command_retries=260, **QUIET)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.0)
    s.outgoing()
    seen = []
    for k in range(1, 261):
        s.handle_timer(float(k))
        seen += [m.confirmation for m in of_type(s, "COMMAND_LONG")]
    assert seen == [min(k, 255) for k in range(1, 261)]


def test_a_newer_request_for_the_same_command_replaces_the_pending_one() -> None:
    s, ap = session()
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.25)
    assert [m.param2 for m in of_type(s, "COMMAND_LONG")] == [15.0, 12.0]
    ev = s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0)), 0.5)
    assert ev == [CommandAcked(M.MAV_CMD_DO_SET_MODE, 0, (1.0, 12.0))]


def test_an_ack_nobody_asked_for_is_reported_without_params() -> None:
    s, ap = session()
    ev = s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED)), 0.5)
    assert ev == [CommandAcked(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, ())]


def test_a_queued_request_goes_out_when_the_first_times_out() -> None:
    s, _ = session(command_timeout_s=1.0, command_retries=0, **QUIET)
    s.set_message_interval(M.MAVLINK_MSG_ID_ATTITUDE, 10.0, 0.0)
    s.set_message_interval(M.MAVLINK_MSG_ID_VFR_HUD, 1.0, 0.0)
    assert [int(m.param1) for m in of_type(s, "COMMAND_LONG")] == [M.MAVLINK_MSG_ID_ATTITUDE]
    out = run_timer(s, 1.5, "COMMAND_LONG")
    assert [(t, [int(m.param1) for m in sent]) for t, _, sent in out] == [
        (1.0, [M.MAVLINK_MSG_ID_VFR_HUD])]


@pytest.mark.parametrize("rate_hz, interval_us", [
    (1.0, 1e6), (10.0, 1e5), (0.5, 2e6), (0.0, -1.0), (-3.0, -1.0)])
def test_message_interval_in_microseconds_or_minus_one_to_stop(rate_hz, interval_us) -> None:
    # MAV_CMD_SET_MESSAGE_INTERVAL: param2 the interval in us; -1 disables the message
    s, _ = session()
    s.set_message_interval(M.MAVLINK_MSG_ID_ATTITUDE, rate_hz, 0.0)
    (m,) = of_type(s, "COMMAND_LONG")
    assert (m.command, m.param1, m.param2) == (
        M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, interval_us)


def test_a_command_before_the_autopilot_is_found_goes_to_its_configured_system() -> None:
    # target_compid 0: MAV_COMP_ID_ALL until the autopilot's component is known
    s = MavlinkSession(SessionConfig(target_sysid=SYS))
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.0)
    (m,) = of_type(s, "COMMAND_LONG")
    assert (m.target_system, m.target_component) == (SYS, 0)


# ---- mode changes ending a DO_SET_MODE -------------------------------------------------

def test_a_heartbeat_still_showing_the_old_mode_keeps_the_request() -> None:
    s, ap = session()
    s.receive(hb(ap, 10), 0.5)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.5)
    ev = s.receive(hb(ap, 10), 0.75)  # sent before the autopilot switched
    assert not [e for e in ev if isinstance(e, CommandCancelled)]
    assert s.command_pending(M.MAV_CMD_DO_SET_MODE)


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: main mode in byte 2, sub mode in byte 3 (px4_custom_mode.h)."""
    return main << 16 | sub << 24


@pytest.mark.parametrize("shown, reason", [
    (px4_mode(4, 3), CancelReason.MODE_REACHED),  # AUTO.LOITER, as asked
    (px4_mode(4, 4), CancelReason.MODE_CHANGED),  # AUTO.MISSION: same main mode, other sub
])
def test_px4_mode_reached_needs_the_main_and_the_sub_mode(shown, reason) -> None:
    s, ap = MavlinkSession(), autopilot(1, 1)
    s.receive(hb(ap, px4_mode(3), autopilot_id=M.MAV_AUTOPILOT_PX4), 0.0)  # POSCTL
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 4.0, 3.0), 0.0)
    ev = s.receive(hb(ap, shown, autopilot_id=M.MAV_AUTOPILOT_PX4), 0.5)
    assert CommandCancelled(M.MAV_CMD_DO_SET_MODE, reason) in ev


# ---- parameters (MAVLink parameter protocol) -----------------------------------------

def param_value(name: str, value: float, ptype: int) -> M.MAVLink_message:
    return M.MAVLink_param_value_message(name.encode(), value, ptype, 100, 0)


def int_bytewise(v: int) -> float:
    """An integer as PX4 sends it: its 4 bytes in the float field (PARAM_ENCODE_BYTEWISE)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]


def test_px4_integers_are_read_bytewise_and_ardupilot_ones_as_cast() -> None:
    px4, ardu = MavlinkSession(), MavlinkSession()
    pap, aap = autopilot(1, 1), autopilot(1, 1)
    px4.receive(hb(pap, px4_mode(3), autopilot_id=M.MAV_AUTOPILOT_PX4), 0.0)
    ardu.receive(hb(aap), 0.0)
    px4.read_params(("COM_OBL_RC_ACT", "NAV_LOITER_RAD"), 0.0)
    ardu.read_params(("WP_RADIUS", "NAVL1_PERIOD"), 0.0)
    assert px4.receive(frame(pap, param_value(
        "COM_OBL_RC_ACT", int_bytewise(3), M.MAV_PARAM_TYPE_INT32)), 0.1) == []
    assert px4.receive(frame(pap, param_value(
        "NAV_LOITER_RAD", 80.0, M.MAV_PARAM_TYPE_REAL32)), 0.1) == [
        ParamsRead({"COM_OBL_RC_ACT": 3.0, "NAV_LOITER_RAD": 80.0}, ())]
    ardu.receive(frame(aap, param_value("WP_RADIUS", 90.0, M.MAV_PARAM_TYPE_INT16)), 0.1)
    assert ardu.receive(frame(aap, param_value(
        "NAVL1_PERIOD", 17.0, M.MAV_PARAM_TYPE_REAL32)), 0.1) == [
        ParamsRead({"WP_RADIUS": 90.0, "NAVL1_PERIOD": 17.0}, ())]


class _ParamUnion(ctypes.Union):
    """mavlink_param_union_t (mavlink_types.h), the C union PX4 and MAVSDK copy a parameter
    through: an independent model of the bytewise encoding."""

    _fields_ = [("param_float", ctypes.c_float), ("int32", ctypes.c_int32),
                ("uint32", ctypes.c_uint32), ("int16", ctypes.c_int16),
                ("uint16", ctypes.c_uint16), ("int8", ctypes.c_int8), ("uint8", ctypes.c_uint8)]


@pytest.mark.parametrize(("ptype", "member", "value"), [
    (M.MAV_PARAM_TYPE_UINT32, "uint32", 3_000_000_001),  # above 2**31: stays positive
    (M.MAV_PARAM_TYPE_INT32, "int32", -7),  # its bytes are a NaN on the wire: still -7
    (M.MAV_PARAM_TYPE_INT32, "int32", 2_000_000_000),
    (M.MAV_PARAM_TYPE_UINT16, "uint16", 65_000),
    (M.MAV_PARAM_TYPE_INT16, "int16", -300),
    (M.MAV_PARAM_TYPE_UINT8, "uint8", 250),
    (M.MAV_PARAM_TYPE_INT8, "int8", -5),
])
def test_px4_bytewise_integers_read_as_their_own_type(ptype: int, member: str,
                                                      value: int) -> None:
    u = _ParamUnion()
    u.uint32 = 0
    setattr(u, member, value)  # the union as PX4 fills it, then sent as its float
    s = MavlinkSession()
    ap = autopilot(1, 1)
    s.receive(hb(ap, px4_mode(3), autopilot_id=M.MAV_AUTOPILOT_PX4), 0.0)
    s.read_params(("SOME_INT",), 0.0)
    assert s.receive(frame(ap, param_value("SOME_INT", u.param_float, ptype)), 0.1) == [
        ParamsRead({"SOME_INT": float(value)}, ())]


def test_only_finite_values_of_the_requested_names_count() -> None:
    s, ap = session()
    assert s.receive(frame(ap, param_value("A_P", 1.0, M.MAV_PARAM_TYPE_REAL32)), 0.1) == []
    s.read_params(("A_P", "B_P"), 0.0)
    for name, v in (("C_P", 1.0), ("A_P", math.nan), ("A_P", math.inf)):
        assert s.receive(frame(ap, param_value(name, v, M.MAV_PARAM_TYPE_REAL32)), 0.1) == []
    assert s.receive(frame(ap, param_value("A_P", 1.5, M.MAV_PARAM_TYPE_REAL32)), 0.1) == []
    assert s.receive(frame(ap, param_value("B_P", 2.5, M.MAV_PARAM_TYPE_REAL32)), 0.1) == [
        ParamsRead({"A_P": 1.5, "B_P": 2.5}, ())]
    assert not s.params_pending


def test_missing_params_are_asked_again_each_retry_period_until_the_deadline() -> None:
    s, ap = session(param_timeout_s=2.0, param_retry_s=0.5, **QUIET)
    s.read_params(("A_P", "B_P"), 0.0)
    assert sorted(m.param_id for m in of_type(s, "PARAM_REQUEST_READ")) == ["A_P", "B_P"]
    s.receive(frame(ap, param_value("A_P", 1.0, M.MAV_PARAM_TYPE_REAL32)), 0.25)
    out = run_timer(s, 100.0, "PARAM_REQUEST_READ")
    assert [(t, [m.param_id for m in sent]) for t, _, sent in out if sent] == [
        (0.5, ["B_P"]), (1.0, ["B_P"]), (1.5, ["B_P"])]
    assert done(out, ParamsRead) == [(2.0, ParamsRead({"A_P": 1.0}, ("B_P",)))]


def test_reading_no_params_answers_at_once() -> None:
    s, _ = session(**QUIET)
    s.read_params((), 5.0)
    assert s.get_timer() == 5.0
    assert s.handle_timer(5.0) == [ParamsRead({}, ())]


# ---- link, heartbeat, timers -------------------------------------------------------------

def test_our_heartbeat_is_an_active_onboard_controller_with_no_mode() -> None:
    s = MavlinkSession()
    s.handle_timer(0.0)
    (m,) = of_type(s, "HEARTBEAT")
    assert (m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status) == (
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)


def test_the_link_is_lost_once_and_only_after_more_than_the_timeout() -> None:
    s = MavlinkSession(SessionConfig(link_timeout_s=3.0, heartbeat_period_s=1000.0))
    assert s.link_up is False
    s.receive(hb(autopilot()), 0.0)
    assert s.link_up is True
    assert s.handle_timer(0.0) == [] and s.handle_timer(3.0) == []  # silent for exactly 3 s
    assert 3.0 < s.get_timer() < 3.01
    assert s.handle_timer(3.5) == [LinkLost(3.5)]
    assert s.link_up is False
    assert s.get_timer() > 3.5  # the next heartbeat, not the past link deadline
    assert [s.handle_timer(t) for t in (4.0, 10.0)] == [[], []]


def test_another_controller_is_gone_when_the_timer_says_and_not_before() -> None:
    s, ap = session(link_timeout_s=3.0, heartbeat_period_s=1000.0)
    other = autopilot(2, 191)
    sp = M.MAVLink_set_attitude_target_message(0, SYS, COMP, 0b111, [1, 0, 0, 0], 0, 0, 0, 0.5)
    assert s.receive(frame(other, sp), 1.0) == [OtherControllerSeen(2, 191,
                                                                    "SET_ATTITUDE_TARGET", False)]
    s.receive(hb(ap), 1.5)  # the link stays up
    assert s.handle_timer(2.0) == [] and s.handle_timer(4.0) == []  # silent exactly 3 s
    assert 4.0 < s.get_timer() < 4.01
    assert s.handle_timer(s.get_timer()) == [OtherControllerGone(2, 191)]


def test_the_counters_count_each_frame_and_byte() -> None:
    s, ap = MavlinkSession(), autopilot(SYS, COMP)
    frames = [hb(ap), frame(ap, wire.attitude(1.0, 0.1, 0.0, 0.0)),
              frame(ap, wire.attitude(1.25, 0.1, 0.0, 0.0))]
    for f in frames:
        s.receive(f, 0.5)
    assert s.stats.rx_bytes == sum(len(f) for f in frames) and s.stats.rx_packets == 3
    s.handle_timer(0.5)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.5)
    assert s.stats.tx_packets == len(s.outgoing()) == 2


def test_a_corrupted_frame_is_one_bad_frame() -> None:
    s, ap = MavlinkSession(), autopilot()
    f = bytearray(hb(ap))
    f[12] ^= 0xFF  # a payload byte: the CRC fails
    assert s.receive(bytes(f), 0.0) == [] and s.stats.bad_frames == 1


def test_partial_datagrams_are_each_counted_and_events_carry_the_datagram_time() -> None:
    s, ap = MavlinkSession(), autopilot()
    s.receive_datagram(hb(ap), 0.0)
    for t in (0.25, 0.5):
        s.receive_datagram(hb(ap)[:9], t)
    assert s.stats.partial_datagrams == 2
    (ev,) = s.receive_datagram(frame(ap, wire.attitude(1.0, 0.1, 0.2, 0.3)), 0.75)
    assert isinstance(ev, TelemetryUpdated) and ev.t_s == 0.75
    assert ev.record.roll_rad == pytest.approx(0.1)


def test_a_datagram_of_two_frames_gives_both_at_the_datagram_time() -> None:
    s, ap = MavlinkSession(), autopilot()
    s.receive_datagram(hb(ap), 0.0)
    two = frame(ap, wire.attitude(1.0, 0.1, 0.0, 0.0)) + frame(ap, wire.attitude(1.25, 0.2, 0,
                                                                                  0))
    events = s.receive_datagram(two, 0.5)
    assert [(type(e), e.t_s, e.record.roll_rad) for e in events] == [
        (TelemetryUpdated, 0.5, pytest.approx(0.1)), (TelemetryUpdated, 0.5, pytest.approx(0.2))]
    assert s.stats.partial_datagrams == 0
    one = frame(ap, wire.attitude(1.5, 0.3, 0.0, 0.0))
    s.receive_datagram(one, 0.75)
    assert s.stats.rx_bytes == len(hb(ap)) + len(two) + len(one)


def test_an_unsigned_datagram_on_a_signed_link_is_refused_unless_allowed() -> None:
    strict = MavlinkSession(SessionConfig(signing_key=KEY, signing_unix_time_s=UNIX_S))
    lax = MavlinkSession(SessionConfig(signing_key=KEY, signing_unix_time_s=UNIX_S,
                                       require_signing=False))
    ap = autopilot()
    for k in range(2):
        f = frame(ap, wire.attitude(1.0 + k, 0.1, 0.0, 0.0))  # one whole plain frame
        assert strict.receive_datagram(f, 0.25 * k) == []
        lax.receive_datagram(f, 0.25 * k)
    assert (strict.stats.unsigned_refused, strict.stats.rx_packets) == (2, 0)
    assert lax.stats.unsigned_accepted == 2


def test_statustext_becomes_an_event_with_its_severity_and_text() -> None:
    s, ap = session()
    ev = s.receive(frame(ap, wire.statustext(M.MAV_SEVERITY_WARNING, "PreArm: GPS")), 0.5)
    assert ev == [StatusText(M.MAV_SEVERITY_WARNING, "PreArm: GPS")]


def test_raw_packets_are_kept_only_when_asked() -> None:
    s, ap = MavlinkSession(), autopilot()
    first = hb(ap)
    s.receive(first, 0.0)
    assert s.rx_raw == [] and s.record_raw is False
    s.record_raw = True  # the shell's switch for its tlog
    second = frame(ap, wire.attitude(1.0, 0.1, 0.2, 0.3))
    s.receive(second, 0.25)
    assert s.rx_raw == [second]


def test_refused_setpoints_are_counted_by_reason() -> None:
    s, _ = session()
    for _ in range(2):
        why = s.send_attitude_target(1.0, 7, math.nan, 0.0, 0.0, 0.5, math.radians(35))
    assert s.stats.setpoints_refused == {why: 2}


# ---- addressing -----------------------------------------------------------------------

@pytest.mark.parametrize("target", [(255, 191), (1, 190), (255, 190)])
def test_an_ack_addressed_to_another_system_or_component_is_not_ours(target) -> None:
    s, ap = session()
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 0.0)
    assert s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0, *target)), 0.1) == []
    assert s.command_pending(M.MAV_CMD_DO_SET_MODE) and s.stats.not_for_us == 1


def test_a_companion_with_another_sysid_still_hears_untargeted_messages() -> None:
    s, ap = MavlinkSession(SessionConfig(own_sysid=2)), autopilot(1, 1)
    ev = s.receive(hb(ap), 0.0)
    assert [type(e) for e in ev][-1] is HeartbeatReceived and s.stats.not_for_us == 0


def test_a_mission_ack_to_another_gcs_is_reported_as_a_mission_change() -> None:
    s, ap = session()
    ack = M.MAVLink_mission_ack_message(255, 190, M.MAV_MISSION_ACCEPTED,
                                        M.MAV_MISSION_TYPE_MISSION)
    assert s.receive(frame(ap, ack), 0.5) == [TelemetryUpdated(
        wire.MissionAck(255, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION), 0.5)]


def test_setpoints_to_another_component_are_foreign_and_each_is_counted() -> None:
    s, _ = session()
    other = autopilot(2, 191)
    for k in range(2):  # to component 50 of our autopilot's system: not our autopilot
        sp = M.MAVLink_set_attitude_target_message(0, SYS, 50, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
        assert s.receive(frame(other, sp), 0.25 * k) == []
    assert s.stats.foreign_frames == 2 and s.stats.other_controller_frames == 0
    for k in range(2):  # component 0: every component, ours included
        sp = M.MAVLink_set_attitude_target_message(0, SYS, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
        s.receive(frame(other, sp), 1.0 + 0.25 * k)
    assert s.stats.other_controller_frames == 2 and s.stats.foreign_frames == 2
    assert set(s.other_controllers) == {(2, 191)}


# ---- the autopilot's boot clock ----------------------------------------------------------

def test_each_message_kind_has_its_own_last_time_boot() -> None:
    # ArduPilot stamps each stream when it is built: a fix stamped just before the last
    # attitude is a fresh fix, not a duplicate
    s, ap = session()
    s.receive(frame(ap, wire.attitude(10.5, 0.1, 0.0, 0.0)), 0.5)
    gpi = wire.global_position_int(10.25, -35.0, 149.0, 600, 100, 20, 0, 0, 0.0)
    (ev,) = s.receive(frame(ap, gpi), 0.5)
    assert isinstance(ev, TelemetryUpdated) and s.stats.out_of_order == 0


def test_duplicates_and_reboots_are_each_counted() -> None:
    s, ap = session()
    att = frame(ap, wire.attitude(10.0, 0.1, 0.0, 0.0))
    s.receive(att, 0.0)
    s.receive(att, 0.0)
    s.receive(att, 0.0)
    assert s.stats.out_of_order == 2
    for now, boot in ((1.0, 1.0), (10.0, 0.5)):  # two restarts: each far behind
        s.receive(frame(ap, wire.attitude(boot, 0.1, 0.0, 0.0)), now)
    assert s.stats.reboots == 2


def test_boot_clock_verdicts() -> None:
    c = BootClock(tolerance_s=1.0, max_age_s=0.5, drift_per_s=0.0)
    assert math.isnan(c.expected_s)
    assert c.check(0, 100.0, 0.0) == "ok"
    assert c.check(0, 100.0, 0.0) == "out of order"  # the same time_boot again
    assert c.check(0, 99.0, 0.0) == "out of order"  # 1.0 s back: within the tolerance
    assert c.check(0, 100.5, 0.5) == "ok" and c.expected_s == 100.5 and c.age_s == 0.0
    assert c.check(0, 101.5, 0.5) == "ok"  # ahead by exactly the tolerance: re-anchored
    assert c.age_s == 0.0 and c.check(0, 101.5 + 2 ** -20, 0.5) == "ok"
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 98.0, 0.0) == "reboot"  # 2 s back, arriving at once: a restart
    assert c.age_s == 0.0 and c.check(0, 98.25, 0.25) == "ok"  # on the new clock
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 100.5, 1.0) == "ok" and c.age_s == 0.5  # at the limit: still on time
    assert c.check(0, 100.75, 1.5) == "stale" and c.age_s == 0.75  # beyond it
    # 3.5 s late: stale, and not a reboot (old code: "reboot" past a fixed late_s of 3 s,
    # re-anchored on the late message, which made the rest of the burst look on time)
    assert c.check(0, 101.0, 4.5) == "stale" and c.age_s == 3.5 and c.expected_s == 104.5
    assert c.check(0, 101.25, 4.5) == "stale"  # the burst goes on: still stale
    assert c.check(0, 104.5, 4.5) == "ok" and c.age_s == 0.0  # the anchor never moved


def test_boot_clock_a_kind_of_its_own_and_a_reboot_after_silence() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(1, 99.5, 0.0) == "ok"  # another kind a little behind: its own stamp
    assert c.check(1, 99.5, 0.0) == "out of order"  # now it has a last of its own
    # a new kind 1.25 s behind the newest, without a silence: late, not a restart (it has
    # no last of its own to go back from)
    assert c.check(2, 98.75, 0.0) == "stale" and c.age_s == 1.25
    assert c.check(3, 98.75, 1.5) == "reboot"  # one 1.5 s later, after that silence, is
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 1.0, 0.0)  # an autopilot just booted
    assert c.check(0, 0.75, 0.5) == "out of order"  # 0.25 s back at once: reordered
    assert c.check(0, 1.0, 2.0) == "out of order"  # the same stamp after 2 s: a duplicate
    assert c.check(0, 0.75, 3.5) == "reboot"  # back after 1.5 s of silence: restarted
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 1.0, 0.0)
    assert c.check(0, 0.75, 1.0) == "out of order"  # silent exactly the tolerance: not yet


@pytest.mark.parametrize("lagging_first", [False, True])
def test_boot_clock_a_kind_always_2_s_behind_the_others_stays_stale(lagging_first) -> None:
    # GLOBAL_POSITION_INT 2 s behind ATTITUDE (a kind delayed more than the others, whichever
    # is heard first). Old code: its first message was read as a reboot (a new kind behind
    # the newest), re-anchoring the clock on it, the next ATTITUDE jumped back, the next fix
    # restored the clock before the jump: every message of both kinds "jump" or "reboot",
    # handed on with age 0 for ever, so fixes 2 s old steered as fresh
    att, gpi = pm.MAVLINK_MSG_ID_ATTITUDE, pm.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    c = BootClock(1.0, 0.5, 1e-3)
    verdicts = []
    if lagging_first:
        c.check(gpi, 98.0, 0.0)  # the anchor: nothing to judge its delay by yet
    for k in range(100):  # 25 Hz each, 10 s
        now = 0.04 * k
        verdicts.append(("att", c.check(att, 100.0 + now, now), c.age_s))
        verdicts.append(("gpi", c.check(gpi, 98.02 + now, now + 0.02), c.age_s))
    settled = verdicts[4:]  # the first two of each kind may settle the clock
    assert {v for k, v, _ in settled if k == "att"} == {"ok"}
    assert {v for k, v, _ in settled if k == "gpi"} == {"stale"}
    # each ATTITUDE re-anchors (the least delayed); a fix 0.02 s later is 2 s behind it,
    # less the 0.02 s of drift allowance
    ages = [a for k, _, a in settled if k == "gpi"]
    assert min(ages) == pytest.approx(2.0 - 1e-3 * 0.02, abs=1e-9)
    assert max(ages) == pytest.approx(2.0 - 1e-3 * 0.02, abs=1e-9)


@pytest.mark.parametrize("boot_s, now_s, verdict", [
    (101.5, 2.0, "jump"),  # 0.5 s behind the old clock: on time on it
    (104.0, 3.0, "jump"),  # 1 s ahead of it: the most a clock may run ahead
    (101.25, 2.0, "stale"),  # 0.75 s behind it: the old clock, and stale on it
    (100.0, 2.0, "out of order"),  # a stamp the old clock has seen: a duplicate
    (99.0, 2.0, "out of order"),  # 1 s behind the last stamp on the old clock
    (98.75, 2.0, "reboot"),  # further back: a restart
    (104.25, 3.0, "reboot"),  # too far ahead of the old clock: not it
])
def test_boot_clock_back_to_the_old_offset_after_a_jump(boot_s, now_s, verdict) -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 110.0, 1.0) == "jump"  # one frame 9 s ahead
    assert c.check(0, boot_s, now_s) == verdict


def test_boot_clock_keeps_the_least_delayed_offset_after_an_outlier() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    c.check(0, 110.0, 1.0)  # an outlier ahead
    assert c.check(0, 101.5, 2.0) == "jump"  # back on the old clock, this one 0.5 s delayed
    assert c.check(0, 103.0, 3.0) == "ok" and c.age_s == 0.0  # the old offset, not the
    assert c.expected_s == 103.0  # delayed one
    assert c.check(0, 110.5, 4.0) == "jump"  # a second outlier: the restored clock is kept
    assert c.check(1, 104.0, 4.0) == "jump"  # a kind the old clock had not seen: restored


def test_boot_clock_edges_of_the_reboot_rules() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(1, 99.0, 0.0) == "stale"  # a new kind the tolerance behind: no reboot yet
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 1.0, 5.0)  # first heard at 5 s: the silence counts from there
    assert c.check(0, 0.75, 5.5) == "out of order"
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 98.0, 0.25) == "reboot"  # re-anchored: heard at 0.25 s
    assert c.check(0, 97.75, 1.0) == "out of order"  # 0.75 s later: no silence
    c = BootClock(1.0, 0.5, 0.0)
    for k in range(9):  # heard every 0.25 s for 2 s: the silence counts from the last one
        c.check(0, 100.0 + 0.25 * k, 0.25 * k)
    assert c.check(0, 101.75, 2.25) == "out of order"


def test_boot_clock_the_old_clock_slides_too() -> None:
    c = BootClock(1.0, 0.5, drift_per_s=2 ** -10)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 612.0, 1.0) == "jump"  # far ahead of the clock
    # 512 s on, the old clock expects 100 + 512 - 0.5 = 611.5: 0.25 s behind that is on time
    assert c.check(0, 611.25, 512.0) == "jump" and c.age_s == 0.25
    c = BootClock(1.0, 0.5, drift_per_s=2 ** -10)
    c.check(0, 100.0, 0.0)
    c.check(0, 620.0, 1.0)
    # 1.25 s ahead of the slid old clock (0.75 s of the unslid one): not it, a restart
    assert c.check(0, 612.75, 512.0) == "reboot"


def test_boot_clock_follows_a_slow_autopilot_clock_at_drift_per_s() -> None:
    c = BootClock(1.0, 0.5, drift_per_s=2 ** -10)
    c.check(0, 100.0, 0.0)
    # no message less delayed for 512 s: the expected time_boot slid back 2**-10 * 512 = 0.5 s
    assert c.check(0, 611.25, 512.0) == "ok" and c.age_s == 0.25 and c.expected_s == 611.5
    assert c.check(1, 610.875, 512.0) == "stale" and c.age_s == 0.625
    assert c.check(0, 611.75, 512.0) == "ok" and c.age_s == 0.0  # less delayed: the anchor
    assert c.check(0, 612.0, 512.5) == "ok" and c.age_s == 0.25 - 2 ** -11  # slid from it


def fix_frame(ap: M.MAVLink, boot_s: float) -> bytes:
    return frame(ap, wire.global_position_int(boot_s, -35.0, 149.0, 600.0, 100.0, 20.0, 0.0,
                                              0.0, 0.0))


def test_a_stale_run_is_said_once_dropped_counted_and_ends_when_every_kind_is_on_time() -> None:
    s, ap = session(**QUIET)
    assert s.receive(fix_frame(ap, 100.0), 0.0)[0].age_s == 0.0
    s.receive(frame(ap, wire.attitude(100.0, 0.1, 0.0, 0.0)), 0.0)
    # a 1.5 s stall, then the backlog: a fix and an attitude 1.5 s late, then more
    ev = s.receive(fix_frame(ap, 100.25), 1.75)
    assert ev == [TelemetryStale("GLOBAL_POSITION_INT", ev[0].age_s, 0.5)]
    assert ev[0].age_s == pytest.approx(1.5, abs=2e-3)  # minus 1e-3 s/s of drift allowance
    assert s.receive(frame(ap, wire.attitude(100.25, 0.1, 0.0, 0.0)), 1.75) == []  # said once
    assert s.receive(fix_frame(ap, 100.5), 1.75) == []
    ev = s.receive(fix_frame(ap, 101.5), 1.75)  # the fixes on time again, not the attitude
    assert [type(e) for e in ev] == [TelemetryUpdated]
    assert ev[0].age_s == pytest.approx(0.25, abs=2e-3)
    ev = s.receive(frame(ap, wire.attitude(101.75, 0.1, 0.0, 0.0)), 1.75)
    assert ev[0] == TelemetryOnTime(3) and isinstance(ev[1], TelemetryUpdated)
    assert s.stats.stale == 3 and s.stats.reboots == 0 and s.stats.rx_packets == 1 + 4
    ev = s.receive(fix_frame(ap, 101.75), 3.0)  # a second run: said again
    assert isinstance(ev[0], TelemetryStale) and ev[0].age_s == pytest.approx(1.25, abs=2e-3)
    assert s.receive(fix_frame(ap, 103.0), 3.0)[0] == TelemetryOnTime(1)  # its own count


def test_a_reboot_ends_a_stale_run_and_is_still_a_reboot() -> None:
    s, ap = session(**QUIET)
    s.receive(fix_frame(ap, 500.0), 0.0)
    assert isinstance(s.receive(fix_frame(ap, 500.25), 1.0)[0], TelemetryStale)
    ev = s.receive(fix_frame(ap, 0.5), 20.0)  # time_boot back to ~0: restarted
    assert [type(e) for e in ev] == [AutopilotRebooted, TelemetryOnTime, TelemetryUpdated]
    assert ev[0] == AutopilotRebooted(0.5, pytest.approx(520.0, abs=0.05)) and ev[1].dropped == 1
    assert ev[2].age_s == 0.0 and s.stats.reboots == 1


def test_a_jump_ends_a_stale_run() -> None:
    s, ap = session(**QUIET)
    s.receive(fix_frame(ap, 100.0), 0.0)
    assert isinstance(s.receive(fix_frame(ap, 100.25), 1.0)[0], TelemetryStale)
    ev = s.receive(fix_frame(ap, 110.0), 1.0)
    assert [type(e) for e in ev] == [TelemetryOnTime, TelemetryUpdated]
    assert s.stats.clock_jumps == 1 and s.stats.stale == 1


def test_a_3_5_s_backlog_is_stale_not_a_reboot() -> None:
    # old code: behind the expected by more than late_s (3 s): an AutopilotRebooted, the
    # clock re-anchored on the backlog, and the burst after it handed on as fresh
    s, ap = session(**QUIET)
    for k in range(5):
        s.receive(fix_frame(ap, 100.0 + 0.25 * k), 0.25 * k)
    # a 3.75 s stall: the fixes stamped at 1.25 .. 5.0 s all arrive at 5.0 s
    events = [e for k in range(5, 21) for e in s.receive(fix_frame(ap, 100.0 + 0.25 * k), 5.0)]
    # fix k stamped at 0.25 k, arriving at 5.0: on time only when 5.0 - 0.25 k <= 0.5
    on_time = [k for k in range(5, 21) if 5.0 - 0.25 * k <= 0.5]
    assert sum(isinstance(e, TelemetryUpdated) for e in events) == len(on_time) == 3
    assert not any(isinstance(e, AutopilotRebooted) for e in events)
    assert s.stats.reboots == 0 and s.stats.clock_jumps == 0 and s.stats.stale == 13


def test_a_clock_slower_than_the_drift_allowance_reads_as_stale_when_the_closed_form_says() -> None:
    # 2000 ppm slow against the 1000 ppm allowance: age = (2e-3 - 1e-3) t + delay, stale once
    # that passes 0.5 s: between t = 450 s (the largest delay, 50 ms) and 500 s
    import random

    rng = random.Random(12)
    s, ap = session(**QUIET)
    first = None
    for k in range(600 * 4):
        t_send = 0.25 * k
        s.receive(fix_frame(ap, 50.0 + t_send * (1.0 - 2e-3)), t_send + 0.05 * rng.random())
        if s.stats.stale and first is None:
            first = t_send
    assert first is not None and 450.0 <= first <= 500.0


# ---- the signing gate --------------------------------------------------------------------

KEY = bytes(range(32))
UNIX_S = 1.7e9


def signed_autopilot() -> M.MAVLink:
    """pymavlink's own signer, with the key and a clock the session accepts."""
    ap = autopilot(1, 1)
    ap.signing.secret_key = KEY
    ap.signing.sign_outgoing = True
    ap.signing.timestamp = int((UNIX_S - 1420070400) * 100_000)
    return ap


def with_flags(f: bytes, incompat: int) -> bytes:
    """An unsigned MAVLink 2 frame with other incompat_flags, its CRC made right again."""
    b = bytearray(f)
    b[2] = incompat
    n = b[1]
    crc = pm.x25crc(bytes(b[1:10 + n]))
    crc.accumulate([pm.mavlink_map[b[7] | b[8] << 8 | b[9] << 16].crc_extra])
    b[10 + n:12 + n] = struct.pack("<H", crc.crc)
    return bytes(b)


@pytest.mark.parametrize("cfg", [
    {}, {"signing_key": KEY, "signing_unix_time_s": UNIX_S, "require_signing": False}])
def test_a_frame_with_an_unknown_incompat_flag_is_a_bad_frame(cfg) -> None:
    # MAVLink 2: a frame with an incompat flag the receiver does not know must be dropped
    s = MavlinkSession(SessionConfig(**cfg))
    f = with_flags(hb(autopilot()), 0x02)
    assert s.receive(f, 0.0) == []
    assert (s.stats.bad_frames, s.stats.unsigned_refused, s.stats.unsigned_accepted,
            s.stats.forged_frames) == (1, 0, 0, 0)


def test_a_corrupted_signed_frame_is_a_bad_frame_not_a_forgery() -> None:
    s = MavlinkSession(SessionConfig(signing_key=KEY, signing_unix_time_s=UNIX_S))
    ap = signed_autopilot()
    good = hb(ap)
    assert good[2] & 1 and s.receive(good, 0.0)  # signed, and accepted
    bad = bytearray(hb(ap))
    bad[12] ^= 0xFF
    assert s.receive(bytes(bad), 0.5) == []
    assert (s.stats.bad_frames, s.stats.forged_frames) == (1, 0)


def test_unsigned_frames_refused_or_accepted_are_counted_once_each() -> None:
    strict = MavlinkSession(SessionConfig(signing_key=KEY, signing_unix_time_s=UNIX_S))
    lax = MavlinkSession(SessionConfig(signing_key=KEY, signing_unix_time_s=UNIX_S,
                                       require_signing=False))
    ap = autopilot()
    for k in range(2):
        f = hb(ap)
        assert strict.receive(f, 0.25 * k) == []
        assert isinstance(lax.receive(f, 0.25 * k)[-1], HeartbeatReceived)
    assert (strict.stats.unsigned_refused, strict.stats.bad_frames) == (2, 0)
    assert (lax.stats.unsigned_accepted, lax.stats.bad_frames) == (2, 0)


# ---- the packed frames (no pymavlink message object) and the signed ones ----------------

def test_every_queued_frame_is_counted_packed_or_not() -> None:
    """stats.tx_packets counts the frames the session queued, one MAVLink packet each,
    whether packed directly (setpoints, live values on an unsigned link) or by pymavlink."""
    s, _ = session()
    s.outgoing()
    before = s.stats.tx_packets
    for k in range(3):
        assert s.send_attitude_target(1.0 + k, 7, 0.1, 0.0, 0.0, 0.5, math.radians(35)) is None
    s.send_named_value_float(4.0, "ys", 1.5)
    frames = parsed(s.outgoing())
    assert [m.get_type() for m in frames] == ["SET_ATTITUDE_TARGET"] * 3 + ["NAMED_VALUE_FLOAT"]
    assert s.stats.tx_packets - before == len(frames) == 4


def test_a_signed_setpoint_carries_the_same_fields_as_a_packed_one() -> None:
    """With signing the setpoint goes through pymavlink; decoded by pymavlink, every field
    equals the unsigned (packed) one's: body rates 0 (ignored by the type mask), thrust."""
    plain, _ = session()
    # the autopilot found unsigned (require_signing off): only our own frames are signed
    signed, _ = session(signing_key=KEY, signing_unix_time_s=UNIX_S, require_signing=False)
    got, signed_flags = [], []
    for s in (plain, signed):
        s.outgoing()
        assert s.send_attitude_target(2.0, 7, 0.2, 0.05, 1.0, 0.6, math.radians(35)) is None
        out = s.outgoing()
        (m,) = [m for m in parsed(out) if m.get_type() == "SET_ATTITUDE_TARGET"]
        got.append(m)
        signed_flags.append(all(f[0] == 0xFD and f[2] & 1 for f in out))  # MAVLink 2 signed
    assert signed_flags == [False, True]
    fields = ("time_boot_ms", "target_system", "target_component", "type_mask", "q",
              "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust")
    a, b = ([getattr(m, f) for f in fields] for m in got)
    assert a == b
    assert (got[1].body_roll_rate, got[1].body_pitch_rate, got[1].body_yaw_rate) == (0, 0, 0)


def test_each_frame_received_is_counted_and_telemetry_handed_on() -> None:
    """stats.rx_packets counts every MAVLink packet taken in; telemetry records other than
    the protocol's (heartbeat, acks, parameters, mission transfer) each become one
    TelemetryUpdated carrying the decoded record."""
    s, ap = session()
    n0 = s.stats.rx_packets
    frames = [frame(ap, M.MAVLink_mission_current_message(2, 5)),
              frame(ap, M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_IN_AIR)),
              frame(ap, M.MAVLink_home_position_message(-353632610, 1491652300, 584000, 0, 0,
                                                        0, [1, 0, 0, 0], 0, 0, 0))]
    events = [e for k, f in enumerate(frames) for e in s.receive(f, 1.0 + k)]
    assert s.stats.rx_packets - n0 == 3
    assert [type(e.record) for e in events] == [
        wire.MissionCurrent, wire.ExtendedSysState, wire.HomePosition]
    assert all(isinstance(e, TelemetryUpdated) for e in events)
    assert events[0].record.seq == 2 and events[2].record.alt_m == pytest.approx(584.0)
    assert [e.t_s for e in events] == [1.0, 2.0, 3.0]  # the session time each came


def test_boot_clock_defaults_are_the_documented_ones() -> None:
    # the docstring's defaults: max_age_s 0.5 s, drift_per_s 1e-3 s/s. 500 s without a less
    # delayed message slides the expected time_boot back 1e-3 * 500 = 0.5 s: 100 + 500 - 0.5
    c = BootClock(1.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 599.25, 500.0) == "ok"  # 0.25 s behind the slid clock (0.75 unslid)
    assert c.age_s == pytest.approx(0.25, abs=1e-9)
    assert c.expected_s == pytest.approx(599.5, abs=1e-9)
    # 0.625 s behind it: beyond max_age_s 0.5 (within a 1.5 s one)
    assert c.check(1, 598.875, 500.0) == "stale"
    assert c.age_s == pytest.approx(0.625, abs=1e-9)


def test_boot_clock_a_new_kind_after_a_silence_goes_back_only_beyond_the_tolerance() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    # a new kind after 1.5 s of silence, ahead of the newest: 0.25 s late on the clock
    assert c.check(1, 101.25, 1.5) == "ok" and c.age_s == 0.25
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    # exactly the tolerance behind the newest after a silence: not back beyond it, only
    # late (100 - (99 - 1.5) = 2.5 s)
    assert c.check(1, 99.0, 1.5) == "stale" and c.age_s == 2.5
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    # 2 s behind after the silence: a reboot, anchored on this kind, whose own stamp it
    # keeps: the same stamp again is a duplicate
    assert c.check(1, 98.0, 1.5) == "reboot"
    assert c.check(1, 98.0, 1.5) == "out of order"


def test_boot_clock_a_jump_after_a_reboot() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 98.0, 0.0) == "reboot"
    assert c.check(0, 200.0, 1.0) == "jump"  # no clock given up by a restore to confirm


def test_boot_clock_restores_a_kind_judged_by_its_own_last() -> None:
    c = BootClock(1.0, 0.5, 0.0)
    c.check(0, 100.0, 0.0)
    assert c.check(1, 97.0, 0.0) == "stale"  # a kind 3 s behind the other (its own last)
    assert c.check(0, 110.0, 1.0) == "jump"
    # kind 1 again, 1 s after its own last on the old clock (2 s behind kind 0's): the old
    # clock, on which it is 4 s late, not a restart
    assert c.check(1, 98.0, 2.0) == "stale" and c.age_s == 4.0


def test_boot_clock_restore_slides_the_old_clock_from_its_own_anchor_time() -> None:
    d = 2 ** -10
    c = BootClock(1.0, 0.5, d)
    c.check(0, 100.0, 512.0)  # offset -412 taken at 512 s
    assert c.check(0, 1125.0, 513.0) == "jump"
    # 512 s after the old anchor it expects -412 - 0.5 = -412.5: a message 0.5 s early on
    # it is the old clock again (sliding it from 0 s, -413.5, puts it 1.5 s early: a restart)
    assert c.check(0, 1024.0 - 412.5 + 0.5, 1024.0) == "jump" and c.age_s == 0.0


@pytest.mark.parametrize("early_s", [1.0, -1.0])
def test_boot_clock_a_jump_back_to_the_given_up_clock_slid_confirms_it(early_s) -> None:
    # the clock a restore gave up (offset 611 at 1 s) slid at drift_per_s: 512 s on it
    # expects 611 - 2**-10 * 512 = 610.5; a jump within the tolerance of that (exactly at
    # it, either side) confirms it: no return to the restored clock afterwards
    d = 2 ** -10
    c = BootClock(1.0, 0.5, d)
    c.check(0, 100.0, 0.0)
    assert c.check(0, 612.0, 1.0) == "jump"  # ahead: offset 611
    assert c.check(0, 101.5, 2.0) == "jump"  # back on the first clock: 611 given up
    assert c.check(0, 513.0 + 610.5 + early_s, 513.0) == "jump"  # 611 again: confirmed
    # a message on the first clock once more: far behind, and nothing to return to
    assert c.check(0, 514.0 + 100.0 - 514 * d - 0.25, 514.0) == "reboot"


def test_boot_clock_a_jump_beyond_the_tolerance_of_the_given_up_clock_is_an_outlier() -> None:
    d = 2 ** -10
    c = BootClock(1.0, 0.5, d)
    c.check(0, 100.0, 0.0)
    c.check(0, 612.0, 1.0)
    c.check(0, 101.5, 2.0)
    assert c.check(0, 513.0 + 610.5 + 1.0 + 2 ** -6, 513.0) == "jump"  # not 611's
    assert c.check(0, 514.0 + 100.0 - 514 * d - 0.25, 514.0) == "jump"  # the first again
