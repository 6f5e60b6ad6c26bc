"""wire.parse_frame (the session's parser-free path for one whole unsigned frame a datagram)
against pymavlink's own parser: the same message fields, source ids, name and bytes for every
plain message of the dialect, None for everything pymavlink must judge; and a session fed a
mock's traffic datagram by datagram gives the same events and counters as one fed the same
bytes as a stream (which always takes pymavlink's parser)."""

from __future__ import annotations

import math
import random
import struct

import pytest
from test_missions import wp

from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, SessionConfig
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockAutopilot, MockConfig


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b) and struct.pack("<d", a) == struct.pack("<d", b)
    return type(a) is type(b) and a == b


def _frame(msgid: int, payload: bytes, sysid: int, compid: int, seq: int,
           signed: bool = False) -> bytes:
    """A MAVLink 2 frame built by hand (MAVLink 2 spec: header, payload, X.25 CRC over
    header[1:] + payload + crc_extra), the payload truncated of trailing zeros as senders do."""
    payload = payload.rstrip(b"\0") or payload[:1]
    header = bytes((0xFD, len(payload), 1 if signed else 0, 0, seq, sysid, compid,
                    msgid & 0xFF, msgid >> 8 & 0xFF, msgid >> 16))
    crc = wire.x25crc(header[1:] + payload + bytes((M.mavlink_map[msgid].crc_extra,))).crc
    tail = bytes(13) if signed else b""
    return header + payload + struct.pack("<H", crc) + tail


def _pymavlink(frame: bytes) -> object:
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(frame) or []
    assert len(msgs) == 1
    return msgs[0]


def test_every_plain_message_decodes_as_pymavlink_does() -> None:
    rng = random.Random(11)
    plain = [mid for mid, cls in M.mavlink_map.items()
             if all(n == 0 for n in cls.array_lengths)
             and not set(cls.unpacker.format) & {"s", "c"}]
    assert len(plain) > 100  # the dialect's scalar-only messages, telemetry among them
    for mid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_COMMAND_ACK):
        assert mid in plain
    for mid in plain:
        cls = M.mavlink_map[mid]
        for _ in range(8):
            size = cls.unpacker.size
            payload = bytes(rng.getrandbits(8) for _ in range(size))
            cut = rng.randrange(1, size + 1)  # extensions and trailing fields truncated away
            payload = payload[:cut] + bytes(size - cut)
            f = _frame(mid, payload, rng.randrange(256), rng.randrange(256), rng.randrange(256))
            ref = _pymavlink(f)
            got = wire.parse_frame(f)
            assert got is not None, cls.msgname
            assert (got.get_type(), got.get_msgId()) == (ref.get_type(), ref.get_msgId())
            assert (got.get_srcSystem(), got.get_srcComponent()) == (
                ref.get_srcSystem(), ref.get_srcComponent())
            assert bytes(got.get_msgbuf()) == bytes(ref.get_msgbuf()) == f
            for name in cls.fieldnames:
                assert _same(getattr(got, name), getattr(ref, name)), (cls.msgname, name)


def _gpi() -> bytes:
    payload = M.MAVLink_global_position_int_message(1000, 1, 2, 3, 4, 5, 6, 7, 8).pack(
        M.MAVLink(None))[10:-2]
    return _frame(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, payload, 1, 1, 0)


def test_what_pymavlink_must_judge_is_left_to_it() -> None:
    good = _gpi()
    assert wire.parse_frame(good) is not None
    bad_crc = good[:-1] + bytes((good[-1] ^ 1,))
    assert wire.parse_frame(bad_crc) is None
    assert _pymavlink(bad_crc).get_type() == "BAD_DATA"
    assert wire.parse_frame(good + good) is None  # two frames: the parser's job
    assert wire.parse_frame(good[:-1]) is None  # a partial frame
    assert wire.parse_frame(good + b"\0") is None
    signed = _frame(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, good[10:-2], 1, 1, 0, signed=True)
    assert wire.parse_frame(signed) is None
    assert wire.parse_frame(bytes((0xFE,)) + good[1:]) is None  # a MAVLink 1 marker
    flags = bytearray(good)
    flags[2] = 2  # an incompat flag pymavlink refuses
    assert wire.parse_frame(bytes(flags)) is None
    home = M.MAVLINK_MSG_ID_HOME_POSITION  # has an array (q): pymavlink's decode
    assert wire.parse_frame(_frame(home, bytes(M.mavlink_map[home].unpacker.size), 1, 1,
                                   0)) is None
    unknown = bytearray(good)
    unknown[7:10] = (0xFF, 0xFF, 0x00)
    assert wire.parse_frame(bytes(unknown)) is None


def _fields(msg: object) -> tuple:
    cls = M.mavlink_map[msg.get_msgId()]
    return (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(),
            tuple(struct.pack("<d", v) if isinstance(v, float) else v
                  for v in (getattr(msg, n) for n in cls.fieldnames)))


def test_parse_frame_agrees_with_pymavlink_on_every_edge() -> None:
    """Seeded frames of every plain message at every edge pymavlink's parser judges: payload
    lengths 0..255 (empty, truncated, exact, over-long: pymavlink zero-pads or cuts to the
    message's size), incompat flags (signed, unknown: pymavlink refuses those), compat flags
    (ignored by both), bad CRCs, a byte short or over, and a MAVLink 1 frame. Whatever
    parse_frame accepts, pymavlink's parser gives as exactly one message with the same
    fields to the bit; whatever pymavlink gives as one good unsigned MAVLink 2 frame with no
    incompat flag, parse_frame takes too (so the fast path is not silently off)."""
    rng = random.Random(23)
    plain = sorted(mid for mid, cls in M.mavlink_map.items()
                   if all(n == 0 for n in cls.array_lengths)
                   and not set(cls.unpacker.format) & {"s", "c"})
    from pymavlink.dialects.v10 import ardupilotmega as v10

    taken = refused = 0
    for i in range(6000):
        mid = plain[i % len(plain)]
        size = M.mavlink_map[mid].unpacker.size
        n = min(255, rng.choice((0, 1, size - 1, size, size + rng.randrange(1, 40), 255,
                                 rng.randrange(256))))
        header = bytes((0xFD, n, rng.choice((0, 0, 0, 1, 2, 0x80)), rng.choice((0, 0, 1, 0xFF)),
                        rng.randrange(256), rng.randrange(256), rng.randrange(256),
                        mid & 0xFF, mid >> 8 & 0xFF, mid >> 16))
        payload = bytes(rng.getrandbits(8) for _ in range(n))
        crc = wire.x25crc(header[1:] + payload + bytes((M.mavlink_map[mid].crc_extra,))).crc
        crc ^= rng.choice((0, 0, 0, 0, 1, 0x8000))
        f = header + payload + struct.pack("<H", crc)
        f = rng.choice((f, f, f, f, f[:-1], f + b"\0"))
        ref = M.MAVLink(None)
        ref.robust_parsing = True
        theirs = ref.parse_buffer(f) or []
        good = len(theirs) == 1 and theirs[0].get_type() != "BAD_DATA"
        got = wire.parse_frame(f)
        if got is None:
            assert not (good and f[2] == 0), f.hex()
            refused += 1
            continue
        taken += 1
        assert good, f.hex()
        assert _fields(got) == _fields(theirs[0]) and bytes(got.get_msgbuf()) == f
    assert taken > 1000 and refused > 1000
    one = v10.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(v10.MAVLink(
        None, 1, 1))
    assert one[0] == 0xFE and wire.parse_frame(one) is None  # pymavlink's parser takes it
    assert [m.get_type() for m in M.MAVLink(None).parse_buffer(one)] == ["ATTITUDE"]


def _mock_traffic(seconds: float) -> list[tuple[float, bytes]]:
    """The mock's datagrams, answered by a companion session so it flies its mission."""
    mock = MockAutopilot(MockConfig(mission=(wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))))
    s = MavlinkSession(SessionConfig())
    out = []
    t = 0.0
    while t < seconds:
        if abs(t - 1.0) < 1e-9:  # traffic pymavlink's parser takes: PARAM_VALUE (a name)
            s.read_params(("ROLL_LIMIT_DEG", "NO_SUCH_PARAM"), t)
            s.start_mission_download(t)
        mock.advance(t)
        for f in mock.outgoing():
            out.append((t, f))
            s.receive_datagram(f, t)
        s.handle_timer(t)
        for f in s.outgoing():
            mock.receive(f, t)
        t = round(t + 0.01, 2)
    return out


@pytest.mark.parametrize("corrupt", [False, True])
def test_session_same_by_datagram_as_by_stream(corrupt: bool) -> None:
    traffic = _mock_traffic(5.0)
    kinds = {f[7] | f[8] << 8 | f[9] << 16 for _, f in traffic}
    assert {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            M.MAVLINK_MSG_ID_PARAM_VALUE, M.MAVLINK_MSG_ID_MISSION_ITEM_INT} <= kinds
    rng = random.Random(5)
    if corrupt:  # bad CRCs, a NaN attitude, foreign systems: each counted the same way
        traffic = [(t, f[:-1] + bytes((f[-1] ^ 0x5A,)) if rng.random() < 0.05 else f)
                   for t, f in traffic]
        traffic.append((5.0, _frame(M.MAVLINK_MSG_ID_ATTITUDE, struct.pack(
            "<Iffffff", 5000, math.nan, 0, 0, 0, 0, 0), 1, 1, 0)))
        traffic.append((5.0, _frame(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, _gpi()[10:-2], 7,
                                    1, 0)))
    by_datagram = MavlinkSession(SessionConfig())
    by_datagram.record_raw = True
    by_stream = MavlinkSession(SessionConfig())
    by_stream.record_raw = True
    ev_d, ev_s = [], []
    for t, f in traffic:
        ev_d += by_datagram.receive_datagram(f, t)
        ev_s += by_stream.receive(f, t)
    assert ev_d == ev_s
    assert len(ev_d) > 100
    assert by_datagram.stats == by_stream.stats
    if corrupt:
        assert by_datagram.stats.bad_frames > 0 and by_datagram.stats.dropped_total > 0
        assert by_datagram.stats.foreign_frames > 0
    assert by_datagram.rx_raw == by_stream.rx_raw


def test_euler_to_quaternion_is_pymavlinks_to_the_bit() -> None:
    """wire.euler_to_quaternion calls pymavlink's formula without building a QuaternionBase:
    the same floats, bit for bit, as QuaternionBase([roll, pitch, yaw]).q."""
    from pymavlink.quaternion import QuaternionBase

    rng = random.Random(3)
    for _ in range(2000):
        a = [rng.uniform(-4.0, 4.0) for _ in range(3)]
        got = wire.euler_to_quaternion(*a)
        ref = [float(v) for v in QuaternionBase(a).q]
        assert [struct.pack("<d", v) for v in got] == [struct.pack("<d", v) for v in ref]
    assert all(math.isnan(v) for v in wire.euler_to_quaternion(0.0, math.inf, 0.0))
