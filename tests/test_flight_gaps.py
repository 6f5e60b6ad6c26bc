"""The flight logic through public inputs only (frames on the loop, time, config): the
re-anchor after a sustained position jump, the wings-level failsafe's end, the PX4 abort
fallbacks. Expected figures come from the config (rates, durations) and the protocol."""

import pytest
from harness import Loop
from test_loop import MISSION, engaged_loop, pilot_selects

from companion.flight.controller import CompanionConfig, FailsafeConfig
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockConfig

SETPOINT_HZ = 25.0


def shifted_fixes(d_lat_e7: int):
    """A to_companion filter that moves every GLOBAL_POSITION_INT by d_lat_e7 (degE7)."""
    packer = M.MAVLink(None, 1, 1)

    def tap(f: bytes) -> bytes:
        msgs = M.MAVLink(None).parse_buffer(f) or []
        if len(msgs) == 1 and msgs[0].get_type() == "GLOBAL_POSITION_INT":
            m = msgs[0]
            m.lat += d_lat_e7
            return m.pack(packer)
        return f
    return tap


def test_a_sustained_position_jump_is_believed_after_25_fixes() -> None:
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    shift = shifted_fixes(30000)  # 0.003 deg: 333 m north, far beyond the 100 m jump margin
    loop.telemetry_enabled = False
    t0 = loop.t
    fixes_before = loop.core.counters.fixes
    rejected_before = loop.core.counters.rejected_fixes
    notices: list[str] = []
    # from here on, the companion hears every frame shifted (a GPS glitch that stays)
    while loop.t < t0 + 3.0:
        loop.t += loop.dt
        loop.mock.advance(loop.t)
        for f in loop.mock.outgoing():
            loop.core.handle(loop.session.receive(shift(f), loop.t), loop.t)
        loop.core.handle(loop.session.poll(loop.t), loop.t)
        loop.core.tick(loop.t)
        for f in loop.session.outgoing():
            loop.mock.receive(f, loop.t)
        notices += loop.core.take_notices()
    c = loop.core.counters
    # the first 25 are refused, then the gate re-anchors and believes the new position
    assert c.rejected_fixes - rejected_before == 25
    assert c.fixes - fixes_before > 40  # ~2 s of 25 Hz fixes after the re-anchor
    assert sum("re-anchored" in n for n in notices) == 1


def test_wings_level_lasts_wings_level_s_then_stops() -> None:
    wl_s = 2.0
    loop = engaged_loop("arduplane", failsafe=FailsafeConfig(stale_action="wings_level",
                                                             wings_level_s=wl_s),
                        stale_after_s=0.5)
    loop.run(2.0)
    loop.telemetry_enabled = False  # fixes stop reaching the companion; its link stays up
    t_off = loop.t
    loop.run(5.0)
    late = [t for t in loop.sent_setpoint_times if t > t_off]
    stale_at = t_off + 0.5  # the last fix came at or just before t_off
    # streaming until stale, then wings level for wl_s, then nothing
    assert late[-1] == pytest.approx(stale_at + wl_s, abs=2.0 / SETPOINT_HZ + 0.1)
    # at the stream's rate (the loop's 10 ms ticks make 25 Hz come out as 20-25 Hz)
    n = loop.core.counters.wings_level_setpoints
    assert 0.75 * wl_s * SETPOINT_HZ <= n <= wl_s * SETPOINT_HZ + 1
    assert loop.mock.forced_roll is not None and loop.mock.forced_roll[0] == 0.0


@pytest.mark.parametrize("abort_mode, expect", [("RTL", "AUTO_RTL"), ("AUTO", "AUTO_MISSION"),
                                                ("LOITER", "AUTO_LOITER")])
def test_px4_abort_fallbacks(abort_mode, expect) -> None:
    far = MISSION
    loop = Loop(MockConfig(flavour="px4", mission=far, start_east_m=400.0),
                CompanionConfig(engage=True, failsafe=FailsafeConfig(abort_xtrack_m=300.0,
                                                                     abort_mode=abort_mode)))
    assert loop.run_until(lambda: loop.core.counters.aborts == 1, 15.0)
    loop.run(3.0)
    assert loop.mock.mode_name == expect
    assert not loop.core.commanding
    assert loop.core.counters.setpoints_outside_guided == 0


def test_px4_abort_with_no_fallback_just_stops_and_px4_fails_safe() -> None:
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=400.0),
                CompanionConfig(engage=True, failsafe=FailsafeConfig(abort_xtrack_m=300.0,
                                                                     abort_mode="none")))
    assert loop.run_until(lambda: loop.core.counters.aborts == 1, 15.0)
    t_abort = loop.t
    loop.run(3.0)
    assert not loop.core.commanding
    assert [t for t in loop.sent_setpoint_times if t > t_abort + 0.05] == []
    # no mode asked for: PX4's own offboard-loss failsafe (COM_OF_LOSS_T 1 s) takes it
    assert loop.mock.mode_name == "POSCTL"


def test_px4_after_an_abort_offers_setpoints_only_once_the_pilot_chose_a_mode() -> None:
    """engage = false: the pilot selected OFFBOARD, the companion aborted (no fallback mode),
    PX4's failsafe took the vehicle. No setpoint may go out then (PX4 would return to OFFBOARD
    by itself); once the pilot selects a mode of their own, the ready stream is offered again."""
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=400.0),
                CompanionConfig(engage=False, failsafe=FailsafeConfig(abort_xtrack_m=300.0,
                                                                     abort_mode="none")))
    loop.run(2.0)
    assert loop.sent_setpoint_times, "PX4 with engage = false offers ready setpoints"
    pilot_selects(loop, "GUIDED")  # OFFBOARD
    assert loop.run_until(lambda: loop.core.counters.aborts == 1, 15.0)
    t_abort = loop.t
    loop.run(4.0)
    assert loop.mock.mode_name == "POSCTL"
    assert [t for t in loop.sent_setpoint_times if t > t_abort + 0.05] == []
    pilot_selects(loop, "LOITER")  # the pilot's own choice: AUTO_LOITER
    t_pilot = loop.t
    loop.run(2.0)
    assert loop.mock.mode_name == "AUTO_LOITER"
    assert [t for t in loop.sent_setpoint_times if t > t_pilot + 0.2]
    assert loop.core.counters.aborts == 1


def test_telemetry_rate_zero_leaves_the_stream_as_it_is() -> None:
    """A [telemetry] rate of 0 sends no SET_MESSAGE_INTERVAL for that message (interval -1
    would stop the stream: MAVLink common.xml, MAV_CMD_SET_MESSAGE_INTERVAL param2); every
    other rate is asked for as 1e6 / rate_hz microseconds. Read back with pymavlink."""
    from dataclasses import replace

    rates = {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0, M.MAVLINK_MSG_ID_ATTITUDE: 0.0,
             M.MAVLINK_MSG_ID_HEARTBEAT: 10.0, M.MAVLINK_MSG_ID_VFR_HUD: 0.0}
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION),
                replace(CompanionConfig(), telemetry_hz=rates))
    asked: dict[int, float] = {}
    reader = M.MAVLink(None)

    def tap(f: bytes) -> bool:
        for m in reader.parse_buffer(f) or []:
            if (m.get_type() == "COMMAND_LONG"
                    and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL):
                asked[int(m.param1)] = m.param2
        return True
    loop.to_mock = tap
    loop.run(3.0)
    assert asked == {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1e6 / 25.0,
                     M.MAVLINK_MSG_ID_HEARTBEAT: 1e6 / 10.0}


def test_px4_without_a_home_stream_asks_for_home_and_flies() -> None:
    """PX4 numbers its mission from 0 with no home item, so the path waits for HOME_POSITION.
    An autopilot that neither streams it nor takes the interval (refused: DENIED) is asked
    with MAV_CMD_REQUEST_MESSAGE(242) after pathkeeper.HOME_REQUEST_S; the frame is anchored
    on its answer and the mission flown. Without the request it waits for ever."""
    from companion.flight.pathkeeper import HOME_REQUEST_S

    home_id = M.MAVLINK_MSG_ID_HOME_POSITION
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=40.0,
                           unstreamed=(home_id,)), CompanionConfig(engage=True))
    requests: list[float] = []
    reader = M.MAVLink(None)

    def tap(f: bytes) -> bool:
        for m in reader.parse_buffer(f) or []:
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                assert int(m.param1) == home_id
                requests.append(loop.t)
        return True
    loop.to_mock = tap
    assert loop.run_until(lambda: loop.core.commanding, 15.0)
    notes = [n for _, n in loop.notices]
    assert "no home from the autopilot yet: asking for HOME_POSITION" in notes
    assert any("HOME_POSITION interval" in n for n in notes)  # the refusal, named
    assert len(requests) == 1 and HOME_REQUEST_S - 0.5 < requests[0] < HOME_REQUEST_S + 0.5
    loop.run(25.0)  # PX4's HEARTBEAT stays 1 Hz (it refuses the interval): OFFBOARD seen later
    assert abs(loop.core.result.error.ys_m) < 0.2
    assert len(requests) == 1  # home came: never asked again
