import math
import random

import pytest

from companion.mavlink import wire
from companion.mavlink.session import (
    AutopilotFound,
    AutopilotRebooted,
    CancelReason,
    CommandAcked,
    CommandCancelled,
    CommandTimedOut,
    HeartbeatReceived,
    LinkLost,
    LinkRestored,
    MavlinkSession,
    OtherControllerGone,
    OtherControllerSeen,
    SessionConfig,
    TelemetryUpdated,
)
from companion.mavlink.wire import M


def autopilot(sysid: int = 1, compid: int = 1) -> "M.MAVLink":
    out = []

    class Sink:
        def write(self, b: bytes) -> None:
            out.append(bytes(b))

    mav = M.MAVLink(Sink(), sysid, compid)
    mav.out = out  # type: ignore[attr-defined]
    return mav


def frame(mav, msg) -> bytes:
    mav.send(msg)
    return mav.out.pop()


def hb(mav, custom_mode=10, armed=True, autopilot_id=M.MAV_AUTOPILOT_ARDUPILOTMEGA) -> bytes:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return frame(mav, wire.heartbeat(M.MAV_TYPE_FIXED_WING, autopilot_id, base, custom_mode, 4))


def test_heartbeat_at_1_hz_as_an_onboard_controller() -> None:
    s = MavlinkSession()
    sent = []
    for k in range(1000):
        s.poll(k * 0.01)
        sent += s.outgoing()
    assert len(sent) == 10
    parser = M.MAVLink(None)
    msg = parser.parse_char(sent[0])
    assert msg.get_type() == "HEARTBEAT" and msg.type == M.MAV_TYPE_ONBOARD_CONTROLLER
    assert msg.get_srcComponent() == 191
    seqs = [M.MAVLink(None).parse_char(f).get_seq() for f in sent]
    assert seqs == list(range(10))


def test_locks_on_the_autopilot_and_drops_foreign_frames() -> None:
    s = MavlinkSession()
    ap, gcs, other = autopilot(1, 1), autopilot(255, 190), autopilot(7, 1)
    gcs_hb = frame(gcs, wire.heartbeat(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
    assert s.receive(gcs_hb, 0.0) == []
    ev = s.receive(hb(ap), 0.1)
    assert isinstance(ev[0], AutopilotFound) and ev[0].flavour.name == "arduplane"
    assert isinstance(ev[1], HeartbeatReceived) and ev[1].mode_name == "AUTO"
    pos = wire.global_position_int(1.0, -35.0, 149.0, 600, 100, 20, 0, 0, 0.0)
    assert s.receive(frame(other, pos), 0.2) == []
    assert s.receive(hb(other), 0.2) == []
    got = s.receive(frame(ap, pos), 0.3)
    assert isinstance(got[0], TelemetryUpdated) and got[0].record.v_n_m_s == 20.0
    assert s.stats.foreign_frames == 3


def test_mode_and_arming_changes_are_flagged() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap, 10), 0.0)
    e = s.receive(hb(ap, 15), 1.0)[0]
    assert e.mode_changed and e.mode_name == "GUIDED" and not e.armed_changed
    e = s.receive(hb(ap, 15, armed=False), 2.0)[0]
    assert e.armed_changed and not e.mode_changed


def test_command_retries_then_times_out_and_acks_are_matched() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    s.outgoing()
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)
    sent = len(s.outgoing())
    events = []
    t = 0.0
    while t < 6.0:
        t += 0.05
        events += s.poll(t)
        sent += sum(1 for f in s.outgoing() if M.MAVLink(None).parse_char(f).get_type()
                    == "COMMAND_LONG")
    assert sent == 1 + 3
    assert any(isinstance(e, CommandTimedOut) for e in events)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 10.0)
    ack = s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0)), 10.1)
    assert ack == [CommandAcked(M.MAV_CMD_DO_SET_MODE, 0, (1.0, 15.0))]
    assert not s.command_pending(M.MAV_CMD_DO_SET_MODE)


def test_link_lost_and_restored() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    assert not any(isinstance(e, LinkLost) for e in s.poll(2.9))
    assert any(isinstance(e, LinkLost) for e in s.poll(3.2))
    assert not s.link_up
    assert any(isinstance(e, LinkRestored) for e in s.receive(hb(ap), 5.0))


def test_malformed_input_never_raises() -> None:
    rng = random.Random(1)
    s = MavlinkSession()
    ap = autopilot()
    good = [hb(ap), frame(ap, wire.global_position_int(1, -35, 149, 600, 100, 1, 2, 3, 0))]
    for _ in range(3000):
        f = bytearray(rng.choice(good))
        op = rng.randrange(4)
        if op == 0:
            f = f[: rng.randrange(len(f))]
        elif op == 1:
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
        elif op == 2:
            f = bytearray(rng.randbytes(rng.randrange(1, 300)))
        else:
            f[1] = rng.randrange(256)
        s.receive(bytes(f), 0.0)
    assert s.stats.bad_frames > 0
    assert isinstance(s.receive(hb(ap), 1.0)[-1], HeartbeatReceived)


def test_acks_and_mission_traffic_for_others_are_ignored() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)
    # the autopilot answers a GCS's DO_SET_MODE: addressed to 255/190, not to us
    assert s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0, 255, 190)), 0.1) == []
    assert s.command_pending(M.MAV_CMD_DO_SET_MODE) and s.stats.not_for_us == 1
    s.start_mission_download(0.2)
    count_for_gcs = M.MAVLink_mission_count_message(255, 190, 5, 0)
    s.receive(frame(ap, count_for_gcs), 0.3)
    assert s.stats.not_for_us == 2
    # ours, addressed to us
    assert s.receive(frame(ap, wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0, 1, 191)), 0.4)
    assert not s.command_pending(M.MAV_CMD_DO_SET_MODE)


def test_message_intervals_go_one_at_a_time_so_a_refusal_names_its_message() -> None:
    """COMMAND_ACK names only the command: with two SET_MESSAGE_INTERVAL requests in flight
    a refusal could not say which message it was about, so the second waits for the first."""
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    s.outgoing()
    s.set_message_interval(M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0, 0.0)
    s.set_message_interval(M.MAVLINK_MSG_ID_ATTITUDE, 10.0, 0.0)
    sent = [M.MAVLink(None).parse_char(f) for f in s.outgoing()]
    assert [int(m.param1) for m in sent if m.get_type() == "COMMAND_LONG"] == [
        M.MAVLINK_MSG_ID_MISSION_CURRENT]
    ev = s.receive(frame(ap, wire.command_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                              M.MAV_RESULT_FAILED)), 0.1)
    assert ev[0].params[0] == M.MAVLINK_MSG_ID_MISSION_CURRENT
    assert wire.message_name(ev[0].params) == "MISSION_CURRENT"
    sent = [M.MAVLink(None).parse_char(f) for f in s.outgoing()]
    assert [int(m.param1) for m in sent] == [M.MAVLINK_MSG_ID_ATTITUDE]


# ---- issue 9: the link no stranger can disturb ------------------------------------------

def test_a_one_byte_datagram_does_not_swallow_the_next() -> None:
    # old code: the parser carried the partial frame b"\xfd" into the next datagram
    s = MavlinkSession()
    ap = autopilot()
    assert s.receive_datagram(b"\xfd", 0.0) == []
    ev = s.receive_datagram(hb(ap), 0.01)
    assert isinstance(ev[0], AutopilotFound) and s.stats.partial_datagrams == 1
    half = hb(ap)[:10]
    s.receive_datagram(half, 0.02)
    assert isinstance(s.receive_datagram(hb(ap), 0.03)[-1], HeartbeatReceived)


def test_a_camera_heartbeat_is_not_taken_for_the_autopilot() -> None:
    # old code: target_sysid set, target_compid 0: the camera's MANUAL heartbeat replaced the
    # autopilot's, so the mode flapped between MANUAL and GUIDED
    s = MavlinkSession(SessionConfig(target_sysid=1))
    ap, cam = autopilot(1, 1), autopilot(1, 100)
    cam_hb = frame(cam, wire.heartbeat(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
    assert s.receive(cam_hb, 0.0) == []
    ev = s.receive(hb(ap, 15), 0.5)
    assert ev[0] == AutopilotFound(1, 1, ev[0].flavour) and ev[1].mode_name == "GUIDED"
    # a camera claiming to be an ArduPilot vehicle component still is not compid 1
    fake = frame(cam, wire.heartbeat(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0,
                                     0, 4))
    for k in range(5):
        assert s.receive(cam_hb, 1.0 + k) == [] and s.receive(fake, 1.0 + k) == []
    assert s.heartbeat.custom_mode == 15 and s.stats.foreign_frames == 11


def test_a_gimbal_or_gcs_heartbeat_never_pins_the_target() -> None:
    s = MavlinkSession()
    gimbal = autopilot(1, 154)
    for t in (M.MAV_TYPE_GIMBAL, M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
        s.receive(frame(gimbal, wire.heartbeat(t, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)), 0)
    assert s.target_sysid == 0 and s.flavour is None


def test_pending_mode_request_ends_on_any_mode_change() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap, 10), 0.0)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)  # GUIDED
    ev = s.receive(hb(ap, 15), 0.5)
    assert CommandCancelled(M.MAV_CMD_DO_SET_MODE, CancelReason.MODE_REACHED) in ev
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 12.0), 1.0)  # LOITER; the pilot picks RTL first
    ev = s.receive(hb(ap, 11), 1.5)
    assert CommandCancelled(M.MAV_CMD_DO_SET_MODE, CancelReason.MODE_CHANGED) in ev
    s.outgoing()
    for k in range(60):
        s.handle_timer(1.5 + 0.1 * k)
    assert not any(M.MAVLink(None).parse_char(f).get_type() == "COMMAND_LONG"
                   for f in s.outgoing())


def test_explicit_cancel_stops_the_retries() -> None:
    s = MavlinkSession()
    s.receive(hb(autopilot()), 0.0)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.0)
    assert s.cancel_command(M.MAV_CMD_DO_SET_MODE) and not s.cancel_command(176 + 1)
    s.outgoing()
    events = [e for k in range(50) for e in s.handle_timer(0.1 * k)]
    assert not any(isinstance(e, CommandTimedOut) for e in events)
    assert all(M.MAVLink(None).parse_char(f).get_type() == "HEARTBEAT" for f in s.outgoing())


def test_another_controller_commanding_our_autopilot_is_reported() -> None:
    s = MavlinkSession()
    s.receive(hb(autopilot()), 0.0)
    other, twin, elsewhere = autopilot(2, 191), autopilot(1, 191), autopilot(2, 191)
    sp = M.MAVLink_set_attitude_target_message(0, 1, 1, 0b111, [1, 0, 0, 0], 0, 0, 0, 0.5)
    ev = s.receive(frame(other, sp), 1.0)
    assert ev == [OtherControllerSeen(2, 191, "SET_ATTITUDE_TARGET", False)]
    assert s.receive(frame(other, sp), 1.1) == []  # reported once while it keeps going
    pos = M.MAVLink_set_position_target_global_int_message(0, 1, 0, 6, 0xFF8, 0, 0, 100, 0,
                                                          0, 0, 0, 0, 0, 0, 0)
    ev = s.receive(frame(twin, pos), 1.2)
    assert ev == [OtherControllerSeen(1, 191, "SET_POSITION_TARGET_GLOBAL_INT", True)]
    to_other = M.MAVLink_set_attitude_target_message(0, 7, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
    assert s.receive(frame(elsewhere, to_other), 1.3) == []
    assert set(s.other_controllers) == {(2, 191), (1, 191)}
    assert s.get_timer() <= 1.1 + 3.0 + 1e-3
    gone = [e for t in (3.9, 4.2, 4.3) for e in s.handle_timer(t)
            if not isinstance(e, LinkLost)]
    assert gone == [OtherControllerGone(2, 191), OtherControllerGone(1, 191)]


def gpi(mav, boot_s: float) -> bytes:
    return frame(mav, wire.global_position_int(boot_s, -35.0, 149.0, 600, 100, 20, 0, 0, 0.0))


def test_one_fix_ahead_re_anchors_instead_of_silencing_the_fixes() -> None:
    # old code (controller): every fix older than one 9 s ahead was thrown away for 9 s
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    fixes = 0
    for k in range(100):
        t = 0.04 * k
        boot = 100.0 + t + (9.0 if k == 50 else 0.0)
        fixes += sum(isinstance(e, TelemetryUpdated) for e in s.receive(gpi(ap, boot), t))
    assert fixes == 100 and s.stats.clock_jumps == 2 and s.stats.reboots == 0
    assert s.receive(gpi(ap, 100.0 + 0.04 * 98), 4.0) == []  # a real duplicate: dropped
    assert s.stats.out_of_order == 1


def test_an_autopilot_reboot_is_announced() -> None:
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    for k in range(10):
        s.receive(gpi(ap, 500.0 + 0.1 * k), 0.1 * k)
    ev = s.receive(gpi(ap, 2.0), 1.0)
    assert isinstance(ev[0], AutopilotRebooted) and ev[0].time_boot_s == 2.0
    assert ev[0].expected_time_boot_s == pytest.approx(501.0)
    assert isinstance(ev[1], TelemetryUpdated) and s.stats.reboots == 1
    assert isinstance(s.receive(gpi(ap, 2.1), 1.1)[0], TelemetryUpdated)


@pytest.mark.parametrize("ppm, drift", [(100.0, 1e-3), (-100.0, 1e-3), (-100.0, 0.0)])
def test_100_ppm_of_clock_drift_over_two_hours_never_reads_as_stale(ppm, drift) -> None:
    rng = random.Random(11)
    s = MavlinkSession(SessionConfig(heartbeat_period_s=1e4, link_timeout_s=1e4,
                                     boot_clock_drift=drift))
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    ages = []
    for k in range(2 * 3600 * 2):  # 2 Hz for 2 simulated hours
        t_send = 0.5 * k
        boot = 50.0 + t_send * (1.0 + ppm * 1e-6)  # the autopilot's clock, off by ppm
        ev = s.receive(gpi(ap, boot), t_send + 0.05 * rng.random())  # + 0..50 ms
        ages += [e.age_s for e in ev if isinstance(e, TelemetryUpdated)] or [math.inf]
    assert s.stats.clock_jumps == 0 and s.stats.reboots == 0
    if drift == 0.0:  # no allowance (the control): a clock 100 ppm slow is 0.5 s behind
        first = next(k for k, a in enumerate(ages) if a > 0.5) * 0.5  # after ~5000 s
        assert 0.45 / 1e-4 <= first <= 0.5 / 1e-4 and s.stats.stale > 0
        return
    assert s.stats.stale == 0
    assert 0.045 <= max(ages) <= 0.05 + 1e-3  # the jitter, no more


def test_a_tlog_of_a_stall_replays_to_the_same_stale_verdicts(tmp_path) -> None:
    # the tlog keeps each frame's arrival time: played back through a session at those times
    # (as sitl-mock --replay does at --speed 1), every frame gets the verdict and the age it
    # got live. Read back by pymavlink's own tlog reader.
    from pymavlink import mavutil

    from companion.mavlink.tlog import TlogWriter

    rng = random.Random(5)
    epoch0 = 1.7e9
    live, ap = MavlinkSession(), autopilot()
    live_ages: list[float] = []
    with TlogWriter(tmp_path / "stall.tlog") as w:
        for k in range(-1, 100):
            if k < 0:
                f, t = hb(ap), 0.0
            else:  # 4 s of fixes; those stamped 1.0..2.36 s arrive together at 2.4 s
                f = gpi(ap, 100.0 + 0.04 * k)
                t = 2.4 if 25 <= k < 60 else 0.04 * k + 0.01 * rng.random()
            w.write(epoch0 + t, f)
            live_ages += [e.age_s for e in live.receive(f, t) if isinstance(e, TelemetryUpdated)]
    log = mavutil.mavlink_connection(str(w.path))
    replayed, ages = MavlinkSession(), []
    while (m := log.recv_msg()) is not None:
        ev = replayed.receive(m.get_msgbuf(), m._timestamp - epoch0)
        ages += [e.age_s for e in ev if isinstance(e, TelemetryUpdated)]
    assert replayed.stats.stale == live.stats.stale > 20 and replayed.stats.reboots == 0
    assert ages == pytest.approx(live_ages, abs=2e-6) and len(ages) == 100 - live.stats.stale


def test_get_timer_names_the_next_deadline() -> None:
    s = MavlinkSession()
    assert s.get_timer() == 0.0
    s.handle_timer(0.0)
    assert s.get_timer() == 1.0
    s.receive(hb(autopilot()), 0.5)
    s.command(M.MAV_CMD_DO_SET_MODE, (1.0, 15.0), 0.6)
    assert s.get_timer() == pytest.approx(1.0)
    s.handle_timer(1.0)
    assert s.get_timer() == pytest.approx(1.6)
    s.cancel_command(M.MAV_CMD_DO_SET_MODE)
    s.handle_timer(2.0)
    assert s.get_timer() == pytest.approx(3.0)
    s.handle_timer(3.0)
    assert s.get_timer() == pytest.approx(3.5, abs=1e-5)  # link loss: 3 s after the heartbeat
    assert any(isinstance(e, LinkLost) for e in s.handle_timer(s.get_timer()))


def test_a_stalled_burst_of_late_fixes_is_not_a_reboot_and_its_stale_ones_are_dropped() -> None:
    # old code: all 50 handed on as fresh (judged by arrival); those more than 3 s late would
    # have been a "reboot". Now: judged by the autopilot's clock, the fixes stamped more than
    # max_age_s (0.5 s) before their arrival are dropped, and nothing is a reboot
    s = MavlinkSession()
    ap = autopilot()
    s.receive(hb(ap), 0.0)
    got = []
    late = []
    for k in range(50):  # 2 s of fixes; those of 0.4..1.9 s arrive together at 2.0 s
        boot = 100.0 + 0.04 * k
        t = 2.0 if 10 <= k < 48 else 0.04 * k
        late.append(t - 0.04 * k)
        got += [k for e in s.receive(gpi(ap, boot), t) if isinstance(e, TelemetryUpdated)]
    on_time = [k for k in range(50) if late[k] <= 0.5 + 1e-9]
    assert got == on_time and len(got) == 22  # 0..9, 38..49
    assert s.stats.stale == 50 - 22 and s.stats.reboots == 0 and s.stats.clock_jumps == 0
