"""MAVLink 2 message signing: keys and the codec's signing state.

A key is 32 bytes: from a file (32 raw bytes, or 64 hex digits on one line) or from a
passphrase, as MAVProxy's ``signing setup PASSPHRASE`` does it: sha256(passphrase). Signed
frames carry a 13-byte trailer (link id, 48-bit timestamp in 10 us units since 2015-01-01,
48 bits of sha256 over key + frame), checked by pymavlink's own ``MAVLink.decode``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from companion.core.errors import InputError

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, MAVLink's signing epoch


def key_from_passphrase(passphrase: str) -> bytes:
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key_file(path: str | Path) -> bytes:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read the signing key ({exc.strerror})") from None
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise InputError(f"{p}: a signing key is 32 raw bytes or 64 hex digits")


def signing_timestamp(unix_s: float) -> int:
    return int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def enable_signing(mav: Any, key: bytes, unix_now_s: float, accept_unsigned: bool,
                   link_id: int = 0) -> None:
    """Sign everything ``mav`` sends; check what it receives. Unsigned frames are refused
    (counted in ``mav.signing.reject_count``) unless ``accept_unsigned``; frames signed with
    another key fail the check (``badsig_count``). Either way pymavlink reports BAD_DATA."""
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = True
    s.link_id = link_id
    s.timestamp = signing_timestamp(unix_now_s)
    s.allow_unsigned_callback = (lambda _mav, _msgid: True) if accept_unsigned else (
        lambda _mav, _msgid: False)

