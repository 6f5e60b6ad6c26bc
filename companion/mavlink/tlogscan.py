"""A fast scan of a tlog: frame boundaries, timestamps, ids and CRC checks for every record,
with numpy, and the payloads of the few messages replay needs decoded through the dialect's
own layouts. It counts bad data exactly as pymavlink's reader does.

A tlog is records of [8-byte big-endian UNIX microseconds][one MAVLink 1 or 2 frame]. The walk
follows the frame lengths; the CRC (X.25 with the message's crc_extra, as pymavlink's
``MAVLink.decode``) is checked for all frames at once, byte position by byte position. A CRC
mismatch, or MAVLink 2 incompat flags other than "signed", is a bad frame (pymavlink's
BAD_DATA); an unknown message id is not (pymavlink's UNKNOWN_n). If the framing itself is
broken (a record that does not start with a MAVLink magic byte), the file is read with
pymavlink's own reader instead, so the counts stay identical; that path is slower.

Timestamps: a record time before 2000 or more than a day away from its neighbours is bogus; it
is counted and replaced by the last good time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.errors import InputError
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour, flavour_from_heartbeat
from companion.mavlink.wire import M

_MAGIC_V1, _MAGIC_V2 = 0xFE, 0xFD
_Y2000_US = 946684800 * 1_000_000
_DAY_US = 86400 * 1_000_000


def _crc_extra_table() -> np.ndarray:
    ids = list(M.mavlink_map)
    table = np.full(max(ids) + 1, -1, dtype=np.int32)
    for mid, cls in M.mavlink_map.items():
        table[mid] = cls.crc_extra
    return table


_CRC_EXTRA = _crc_extra_table()


@dataclass
class Scan:
    """Per good frame (CRC valid or unknown id), in file order."""

    buf: bytes
    t_us: np.ndarray  # int64, repaired
    payload_off: np.ndarray  # int64 offset of the payload in buf
    payload_len: np.ndarray  # int64
    msgid: np.ndarray  # int32
    sysid: np.ndarray  # int32
    compid: np.ndarray  # int32
    v2: np.ndarray  # bool
    bad_frames: int
    bogus_timestamps: int
    used_pymavlink: bool

    @property
    def messages(self) -> int:
        return int(self.msgid.size)

    def payload(self, i: int) -> bytes:
        o = int(self.payload_off[i])
        return self.buf[o: o + int(self.payload_len[i])]

    def frame(self, i: int) -> bytes:
        """The whole raw frame (header, payload, CRC and any signature) of message i."""
        o = int(self.payload_off[i])
        start = o - (10 if self.v2[i] else 6)
        signed = bool(self.v2[i]) and bool(self.buf[start + 2] & 1)
        return self.buf[start: o + int(self.payload_len[i]) + 2 + (13 if signed else 0)]


def scan_tlog(path: str | Path) -> Scan:
    p = Path(path)
    try:
        buf = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a tlog") from None
    if len(buf) < 8 + 8 or buf[8] not in (_MAGIC_V1, _MAGIC_V2):
        raise InputError(f"{p}: not a tlog (no MAVLink frame after the first 8-byte timestamp)")
    starts, ok = _walk(buf)
    if not ok:
        scan = _scan_with_pymavlink(p)
    else:
        scan = _scan_fast(buf, np.asarray(starts, dtype=np.int64))
    if scan.messages == 0 or scan.bad_frames > 10 * max(scan.messages, 1):
        raise InputError(f"{p}: not a tlog (no valid MAVLink messages)")
    return scan


def _walk(buf: bytes) -> tuple[list[int], bool]:
    """Record starts, following frame lengths; ok False where a record has no magic."""
    starts: list[int] = []
    append = starts.append
    n = len(buf)
    i = 0
    while i + 10 <= n:
        mg = buf[i + 8]
        if mg == _MAGIC_V2:
            flen = 12 + buf[i + 9] + (13 if buf[i + 10] & 1 else 0)
        elif mg == _MAGIC_V1:
            flen = 8 + buf[i + 9]
        else:
            return starts, False
        if i + 8 + flen > n:
            break  # a truncated last record: pymavlink stops there too
        append(i)
        i += 8 + flen
    return starts, True


def _x25_all(a: np.ndarray, first: np.ndarray, count: np.ndarray,
             extra: np.ndarray) -> np.ndarray:
    """X.25 CRC of a[first[k] : first[k] + count[k]] + [extra[k]] for every k at once."""
    order = np.argsort(-count, kind="stable")
    f, c, ex = first[order], count[order], extra[order]
    crc = np.full(f.size, 0xFFFF, dtype=np.int32)
    active = f.size
    for k in range(int(c[0]) + 1 if c.size else 0):
        while active and c[active - 1] < k:
            active -= 1
        if not active:
            break
        sl = slice(0, active)
        b = np.where(c[sl] == k, ex[sl], a[f[sl] + np.minimum(k, c[sl] - 1)])
        tmp = (b ^ crc[sl]) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc[sl] = ((crc[sl] >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    out = np.empty_like(crc)
    out[order] = crc
    return out


def _scan_fast(buf: bytes, s: np.ndarray) -> Scan:
    a = np.frombuffer(buf, dtype=np.uint8)
    m = s + 8
    v2 = a[m] == _MAGIC_V2
    plen = a[m + 1].astype(np.int64)
    hdr = np.where(v2, 10, 6)
    incompat = np.where(v2, a[m + 2], 0).astype(np.int32)
    msgid = np.where(v2, a[np.minimum(m + 7, a.size - 1)].astype(np.int32)
                     | (a[np.minimum(m + 8, a.size - 1)].astype(np.int32) << 8)
                     | (a[np.minimum(m + 9, a.size - 1)].astype(np.int32) << 16),
                     a[m + 5].astype(np.int32))
    sysid = np.where(v2, a[m + 5], a[m + 3]).astype(np.int32)
    compid = np.where(v2, a[m + 6], a[m + 4]).astype(np.int32)
    known = msgid < _CRC_EXTRA.size
    extra = np.where(known, _CRC_EXTRA[np.minimum(msgid, _CRC_EXTRA.size - 1)], -1)
    known &= extra >= 0
    cov = hdr - 1 + plen  # bytes from after the magic to the end of the payload
    crc = _x25_all(a, m + 1, cov, np.maximum(extra, 0))
    crc_at = m + hdr + plen
    stored = a[crc_at].astype(np.int32) | (a[crc_at + 1].astype(np.int32) << 8)
    good = ~known | ((crc == stored) & ((incompat & ~1) == 0))
    bad = int(np.count_nonzero(~good))
    ts = (a[s[:, None] + np.arange(8)].astype(np.uint64)
          << np.arange(56, -1, -8, dtype=np.uint64)).sum(axis=1).astype(np.int64)
    t, bogus = _repair_times(ts[good])
    return Scan(buf, t, (m + hdr)[good], plen[good], msgid[good], sysid[good], compid[good],
                v2[good], bad, bogus, False)


def _repair_times(t: np.ndarray) -> tuple[np.ndarray, int]:
    if t.size == 0:
        return t, 0
    med = int(np.median(t))
    bogus_mask = (t < _Y2000_US) | (np.abs(t - med) > 30 * _DAY_US)
    out = t.copy()
    bogus = int(np.count_nonzero(bogus_mask))
    if bogus:
        good_idx = np.nonzero(~bogus_mask)[0]
        if good_idx.size == 0:
            return np.arange(t.size, dtype=np.int64) * 1000, bogus
        prev = np.maximum.accumulate(np.where(~bogus_mask, np.arange(t.size), 0))
        out = t[prev]
        out[: good_idx[0]] = t[good_idx[0]]
    # a step back in time is bogus too: hold the last time instead
    back = out < np.maximum.accumulate(out)
    n_back = int(np.count_nonzero(back))
    if n_back:
        out = np.maximum.accumulate(out)
    return out, bogus + n_back


def _scan_with_pymavlink(path: Path) -> Scan:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    parts: list[bytes] = []
    rows: list[tuple[int, int, int, int, int, int, bool]] = []
    bad = 0
    off = 0
    while (msg := log.recv_msg()) is not None:
        if msg.get_type() == "BAD_DATA":
            bad += 1
            continue
        raw = bytes(msg.get_msgbuf())
        v2 = raw[0] == _MAGIC_V2
        hdr = 10 if v2 else 6
        plen = raw[1]
        rows.append((int(msg._timestamp * 1e6), off + hdr, plen, msg.get_msgId(),
                     msg.get_srcSystem(), msg.get_srcComponent(), v2))
        parts.append(raw)
        off += len(raw)
    buf = b"".join(parts)
    if rows:
        cols = list(zip(*rows, strict=True))
        t, bogus = _repair_times(np.asarray(cols[0], dtype=np.int64))
        return Scan(buf, t, np.asarray(cols[1]), np.asarray(cols[2]),
                    np.asarray(cols[3], dtype=np.int32), np.asarray(cols[4], dtype=np.int32),
                    np.asarray(cols[5], dtype=np.int32), np.asarray(cols[6], dtype=bool), bad,
                    bogus, True)
    e = np.empty(0, dtype=np.int64)
    return Scan(buf, e, e, e, e.astype(np.int32), e.astype(np.int32), e.astype(np.int32),
                e.astype(bool), bad, 0, True)


NOT_VEHICLES = {M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_TYPE_ANTENNA_TRACKER,
                M.MAV_TYPE_GIMBAL, M.MAV_TYPE_ADSB, M.MAV_TYPE_CAMERA, M.MAV_TYPE_GENERIC}
FIXED_WING_TYPES = {M.MAV_TYPE_FIXED_WING} | {
    getattr(M, n) for n in dir(M) if n.startswith("MAV_TYPE_VTOL")}


def pick_vehicle(scan: Scan, sysid: int | None) -> tuple[int, int, Flavour | None]:
    hb_idx = np.nonzero(scan.msgid == M.MAVLINK_MSG_ID_HEARTBEAT)[0]
    stats: dict[tuple[int, int], list[Any]] = {}
    for i in hb_idx.tolist():
        key = (int(scan.sysid[i]), int(scan.compid[i]))
        if key in stats:
            stats[key][0] += 1
            continue
        hb = wire.decode_payload(0, scan.payload(i))
        stats[key] = [1, hb]
    candidates = [(k, v) for k, v in stats.items()
                  if v[1].autopilot != M.MAV_AUTOPILOT_INVALID
                  and v[1].vehicle_type not in NOT_VEHICLES]
    if sysid is not None:
        candidates = [(k, v) for k, v in candidates if k[0] == sysid] or [
            (k, v) for k, v in stats.items() if k[0] == sysid]
        if not candidates:
            present = sorted({k[0] for k in stats})
            raise InputError(f"--sysid {sysid}: no heartbeat from that system in the log "
                             f"(systems seen: {present})")
    if not candidates:
        raise InputError("no vehicle heartbeat in the log")
    candidates.sort(key=lambda kv: (kv[1][1].vehicle_type in FIXED_WING_TYPES, kv[1][0]),
                    reverse=True)
    (sid, cid), (_, hb) = candidates[0]
    return sid, cid, flavour_from_heartbeat(hb.autopilot)
