"""wire.failed_signing tells a frame refused by the signing check from a damaged one by the
frame's own CRC (X.25 with the message's crc_extra), not by pymavlink's reason text."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as M

from companion.mavlink import wire


def _signed_heartbeat(key: bytes) -> bytes:
    mav = M.MAVLink(None, 1, 1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = 1
    return M.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3).pack(mav)


def _reader(key: bytes) -> M.MAVLink:
    mav = M.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    mav.signing.secret_key = key
    mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    return mav


def test_a_frame_signed_with_another_key_failed_signing() -> None:
    (msg,) = _reader(b"B" * 32).parse_buffer(_signed_heartbeat(b"A" * 32))
    assert msg.get_type() == "BAD_DATA" and wire.failed_signing(msg)


def test_an_unsigned_frame_refused_failed_signing() -> None:
    frame = M.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3).pack(M.MAVLink(None, 1, 1))
    (msg,) = _reader(b"B" * 32).parse_buffer(frame)
    assert msg.get_type() == "BAD_DATA" and wire.failed_signing(msg)


def test_a_damaged_frame_is_not_a_signing_failure() -> None:
    frame = bytearray(_signed_heartbeat(b"B" * 32))
    frame[12] ^= 0x01  # a payload byte: the CRC no longer matches
    msgs = _reader(b"B" * 32).parse_buffer(bytes(frame)) or []
    bad = [m for m in msgs if m.get_type() == "BAD_DATA"]
    assert bad and not any(wire.failed_signing(m) for m in bad)
