"""The validation boundary: bad decoded fields are dropped and counted, bad setpoints never
leave. Setpoints are checked on the wire with pymavlink's own parser, independently of our
codec."""

import math

import pytest
from harness import Loop
from test_loop import MISSION, engaged_loop

from companion.flight.controller import CompanionConfig
from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockConfig

INF, NAN = math.inf, math.nan


class WireTap:
    """Everything the companion sends to the mock, decoded by a separate pymavlink parser."""

    def __init__(self, loop: Loop) -> None:
        self.parser = M.MAVLink(None)
        self.setpoints: list = []
        loop.to_mock = self._see

    def _see(self, frame: bytes) -> bool:
        for m in self.parser.parse_buffer(frame) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                self.setpoints.append(m)
        return True

    def bad(self, roll_limit_rad: float) -> list:
        """Setpoints that are not finite, not unit, beyond the bank limit or thrust 0..1."""
        out = []
        for m in self.setpoints:
            q = list(m.q)
            ok = all(math.isfinite(v) for v in q + [m.thrust]) and 0.0 <= m.thrust <= 1.0
            ok = ok and abs(math.sqrt(sum(v * v for v in q)) - 1.0) < 1e-5
            if ok:
                w, x, y, z = q
                roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
                ok = abs(roll) <= roll_limit_rad + 1e-5
            if not ok:
                out.append(m)
        return out


def spoof(loop: Loop, msg, seconds: float, every_s: float = 0.1) -> None:
    """Run the loop, injecting ``msg`` (as the autopilot, sysid 1 comp 1) every ``every_s``."""
    mav = M.MAVLink(None, 1, 1)
    end = loop.t + seconds
    while loop.t < end - 1e-9:
        data = msg.pack(mav)
        loop.core.handle(loop.session.receive(data, loop.t), loop.t)
        loop.run(every_s)


@pytest.mark.parametrize("yaw", [INF, -INF, NAN])
def test_attitude_yaw_inf_or_nan_is_dropped_not_used(yaw) -> None:
    # old code: yaw=inf raised ValueError (math domain error) out of euler_to_quaternion;
    # NaN sent q = [nan]*4
    loop = engaged_loop("arduplane")
    tap = WireTap(loop)
    spoof(loop, wire.attitude(50.0, 0.1, 0.0, yaw), 3.0)
    assert loop.session.stats.dropped["ATTITUDE.yaw_rad: not finite"] == 30
    assert len(tap.setpoints) > 60 and tap.bad(loop.core.cfg.bank.limit_rad) == []
    assert loop.core.commanding


@pytest.mark.parametrize("field,bad", [("roll", NAN), ("pitch", NAN), ("roll", 4.0),
                                       ("pitch", 2.0)])
def test_attitude_nan_or_out_of_range_angles_are_dropped(field, bad) -> None:
    loop = engaged_loop("arduplane")
    tap = WireTap(loop)
    angles = {"roll": 0.1, "pitch": 0.0, "yaw": 0.0} | {field: bad}
    spoof(loop, wire.attitude(50.0, angles["roll"], angles["pitch"], angles["yaw"]), 2.0)
    why = "not finite" if math.isnan(bad) else "out of range"
    assert loop.session.stats.dropped[f"ATTITUDE.{field}_rad: {why}"] == 20
    assert tap.setpoints and tap.bad(loop.core.cfg.bank.limit_rad) == []


def test_px4_vfr_hud_nan_airspeed_never_reaches_the_thrust() -> None:
    # old code: NaN thrust went out (and sitl-mock crashed on it)
    loop = engaged_loop("px4")
    tap = WireTap(loop)
    spoof(loop, wire.vfr_hud(NAN, 25.0, 0.0, 0.5, 700.0, 0.0), 3.0)
    assert loop.session.stats.dropped["VFR_HUD.airspeed_m_s: not finite"] == 30
    assert len(tap.setpoints) > 60 and tap.bad(loop.core.cfg.bank.limit_rad) == []
    assert loop.mock.in_guided and loop.core.commanding


def test_the_mock_refuses_a_nan_thrust_setpoint_instead_of_crashing() -> None:
    loop = engaged_loop("px4")
    msg = M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1.0, 0, 0, 0], 0, 0, 0, NAN)
    loop.mock.receive(msg.pack(M.MAVLink(None, 1, 191)), loop.t)
    loop.run(1.0)
    assert loop.mock.stats.invalid_setpoints == 1 and math.isfinite(loop.mock.state.north_m)


def frame_from(msg, sysid=1, compid=1) -> bytes:
    return msg.pack(M.MAVLink(None, sysid, compid))


def found_session() -> MavlinkSession:
    s = MavlinkSession()
    s.receive(frame_from(wire.heartbeat(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        0, 10, 4)), 0.0)
    return s


@pytest.mark.parametrize("msg,reason", [
    (wire.global_position_int(1, 95.0, 149.0, 600, 100, 0, 0, 0, 0.0),
     "GLOBAL_POSITION_INT.lat_deg: out of range"),
    (wire.global_position_int(1, -35.0, 149.0, 90000, 100, 0, 0, 0, 0.0),
     "GLOBAL_POSITION_INT.alt_m: out of range"),
    (M.MAVLink_global_position_int_message(1, 0, 0, 0, 0, 0, 0, 0, 40000),
     "GLOBAL_POSITION_INT.heading_rad: out of range"),
    (wire.vfr_hud(-3.0, 25.0, 0.0, 0.5, 700.0, 0.0), "VFR_HUD.airspeed_m_s: out of range"),
    (wire.vfr_hud(25.0, 25.0, 0.0, 0.5, 700.0, INF), "VFR_HUD.climb_m_s: not finite"),
    (M.MAVLink_vfr_hud_message(25, 25, 0, 250, 700, 0), "VFR_HUD.throttle_frac: out of range"),
    (M.MAVLink_home_position_message(95 * 10**7, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0),
     "HOME_POSITION.lat_deg: out of range"),
    (M.MAVLink_extended_sys_state_message(0, 9), "EXTENDED_SYS_STATE.landed_state: out of range"),
    (M.MAVLink_command_ack_message(176, 200, 0, 0, 1, 191), "COMMAND_ACK.result: out of range"),
    (M.MAVLink_statustext_message(12, b"hello", 0, 0), "STATUSTEXT.severity: out of range"),
    (M.MAVLink_position_target_global_int_message(1, 6, 0, 0, 190 * 10**7, NAN, 0, 0, 0, 0, 0,
                                                  0, 0, 0),
     "POSITION_TARGET_GLOBAL_INT.lon_deg: out of range"),
])
def test_each_consumed_message_is_range_checked(msg, reason) -> None:
    s = found_session()
    assert s.receive(frame_from(msg), 1.0) == []
    assert s.stats.dropped == {reason: 1} and s.stats.dropped_total == 1


def test_statustext_escape_sequences_are_not_passed_to_the_terminal() -> None:
    s = found_session()
    ev = s.receive(frame_from(M.MAVLink_statustext_message(6, b"a\x1b[2Jb\x07c", 0, 0)), 1.0)
    assert ev[0].text == "a [2Jb c"


def test_euler_quaternion_round_trip_matches_pymavlink_mavextra() -> None:
    from pymavlink import mavextra

    for roll, pitch, yaw in ((0.3, -0.2, 2.5), (-0.7, 0.1, -3.0), (0.0, 0.0, 0.0)):
        q = wire.euler_to_quaternion(roll, pitch, yaw)
        assert q == pytest.approx(list(mavextra.euler_to_quat([roll, pitch, yaw])), abs=1e-12)
        assert wire.quaternion_to_euler(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


@pytest.mark.parametrize("roll,pitch,thrust,why", [
    (NAN, 0.0, 0.5, "roll not finite"), (0.0, INF, 0.5, "pitch not finite"),
    (0.0, 0.0, NAN, "thrust not finite"), (0.0, 0.0, 1.5, "thrust 1.5 outside 0..1"),
    (0.0, 0.0, -0.1, "thrust -0.1 outside 0..1"),
    (0.9, 0.0, 0.5, "roll 51.6 deg beyond the bank limit"),
    (0.0, 1.0, 0.5, "pitch 57.3 deg beyond the pitch limit")])
def test_a_bad_setpoint_is_never_encoded(roll, pitch, thrust, why) -> None:
    s = found_session()
    s.outgoing()
    assert s.send_attitude_target(1.0, 0, roll, pitch, 0.0, thrust, math.radians(45)) == why
    assert s.outgoing() == [] and s.stats.setpoints_refused == {why: 1}
    assert s.send_attitude_target(1.0, 0, 0.5, 0.1, 3.0, 0.5, math.radians(45)) is None
    m = M.MAVLink(None).parse_buffer(s.outgoing()[0])[0]
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.thrust == pytest.approx(0.5)
    assert sum(v * v for v in m.q) == pytest.approx(1.0, abs=1e-6)


def test_a_refused_setpoint_stops_the_stream_and_none_leaves() -> None:
    # a NaN altitude target makes the PX4 hold's pitch and thrust NaN: old code sent them
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=40.0),
                CompanionConfig(engage=True, cruise_alt_m=NAN))
    tap = WireTap(loop)
    loop.run(8.0)
    assert loop.core.counters.setpoints_refused > 10
    assert tap.setpoints == [] and loop.mock.stats.setpoints_received == 0
    assert not loop.mock.in_guided and not loop.core.commanding
    assert any("setpoint refused (pitch not finite)" in n for _, n in loop.notices)
