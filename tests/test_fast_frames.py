"""The frames the companion packs without pymavlink's message objects (the setpoint and the
live values, every fix) are pymavlink's own, to the byte, and the codec's sequence numbers
run on as if pymavlink had sent them."""

import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.quaternion import QuaternionBase

from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, SessionConfig


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def test_euler_to_quaternion_is_pymavlinks_to_the_bit() -> None:
    rng = random.Random(7)
    for _ in range(20000):
        a = (rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-7.0, 7.0))
        assert wire.euler_to_quaternion(*a) == [float(v) for v in
                                                QuaternionBase._euler_to_q(None, a)]
    assert all(math.isnan(v) for v in wire.euler_to_quaternion(math.nan, 0.0, 0.0))


def test_packed_frames_are_pymavlinks_and_the_sequence_runs_on() -> None:
    rng = random.Random(11)
    ours_sink, theirs_sink = _Sink(), _Sink()
    ours = mavlink2.MAVLink(ours_sink, 245, 191)
    theirs = mavlink2.MAVLink(theirs_sink, 245, 191)
    for i in range(600):  # past 255: the sequence number wraps
        q = wire.euler_to_quaternion(rng.uniform(-1, 1), rng.uniform(-0.3, 0.3),
                                     rng.uniform(-3, 3))
        # zeros at the end of the payload (type_mask, target ids 0) are truncated
        tsys, tcomp, mask = rng.choice([(1, 1, 7), (1, 0, 0), (0, 0, 0)])
        thrust = rng.choice([0.0, rng.uniform(0, 1)])
        t_ms = rng.randrange(0, 2**32)
        ours_sink.write(wire.set_attitude_target_frame(ours, t_ms, tsys, tcomp, mask, q,
                                                       thrust))
        theirs.send(mavlink2.MAVLink_set_attitude_target_message(t_ms, tsys, tcomp, mask, q,
                                                                 0.0, 0.0, 0.0, thrust))
        name, value = rng.choice([("YS_M", rng.uniform(-50, 50)), ("LEG", 2.0), ("Q1", 0.0)])
        ours_sink.write(wire.named_value_float_frame(ours, t_ms / 1e3, name, value))
        theirs.send(wire.named_value_float(t_ms / 1e3, name, value))
        if i % 7 == 0:  # pymavlink's own sends in between
            for mav in (ours, theirs):
                mav.send(wire.heartbeat(18, 8, 0, 0, 4))
    assert ours_sink.frames == theirs_sink.frames
    assert (ours.seq, ours.total_packets_sent, ours.total_bytes_sent) == (
        theirs.seq, theirs.total_packets_sent, theirs.total_bytes_sent)


def test_session_setpoint_and_live_value_frames_read_back_with_pymavlink() -> None:
    s = MavlinkSession(SessionConfig())
    s.target_sysid, s.target_compid = 1, 1
    assert s.send_attitude_target(12.5, 7, 0.3, 0.05, 1.2, 0.6, 0.8) is None
    s.send_named_value_float(12.5, "YS_M", -3.25)
    reader = mavlink2.MAVLink(None)
    msgs = [m for f in s.outgoing() for m in reader.parse_buffer(f) or []]
    sp, nv = msgs
    assert sp.get_type() == "SET_ATTITUDE_TARGET" and sp.time_boot_ms == 12500
    assert (sp.target_system, sp.target_component, sp.type_mask) == (1, 1, 7)
    roll, pitch, yaw = QuaternionBase(list(sp.q)).euler
    assert (roll, pitch, yaw) == pytest.approx((0.3, 0.05, 1.2), abs=1e-6)
    assert sp.thrust == pytest.approx(0.6, abs=1e-7)
    assert (nv.get_type(), nv.name, nv.value, nv.time_boot_ms) == ("NAMED_VALUE_FLOAT", "YS_M",
                                                                   -3.25, 12500)
    assert s.stats.tx_packets == 2 and sp.get_seq() == 0 and nv.get_seq() == 1
