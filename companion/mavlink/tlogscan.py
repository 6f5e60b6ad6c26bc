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

Timestamps (the 8 bytes before each frame are outside its CRC, so a flipped bit there goes
unnoticed by the frame check). A record time is repaired when
- it is before 2000, or more than 30 days from the log's median;
- it is more than ``MAX_TIME_DEVIATION_US`` from the median of its 9 nearest records (a
  monotonic log, gaps included, is its own running median, so only an outlier is flagged); the
  first and last records are judged by their gap to the next one kept;
- on a message carrying the sender's ``time_boot_ms``, its offset from that boot time is more
  than ``MAX_BOOT_DEVIATION_US`` from the running median of the same sender's 201 nearest
  offsets (constant but for link delays, ramps at a SITL speed-up and steps at a reboot, which
  the median keeps);
- it lies outside the boot-derived times of the nearest boot-timed records on either side
  (after the last one, or before the first, only the 9 neighbours vote: a run of up to 4
  corrupt records there is caught).
A repaired record takes its boot time plus that offset where it has one, else the time
interpolated between the nearest good records. A small step back (records reordered by the GCS)
is then held at the last time. Both are counted (``Scan.timestamp_repairs``,
``Scan.timestamp_back_steps``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.errors import InputError
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour, vehicle_flavour
from companion.mavlink.wire import M

_MAGIC_V1, _MAGIC_V2 = 0xFE, 0xFD
_Y2000_US = 946684800 * 1_000_000
_DAY_US = 86400 * 1_000_000
MAX_TIME_DEVIATION_US = 1_000_000  # a record more than 1 s off its neighbours is corrupt
# a record time more than 5 s off its sender's boot clock is corrupt: real links delay a
# burst of records by up to about a second (seen in the shared SITL and real logs), never 5 s
MAX_BOOT_DEVIATION_US = 5_000_000
_MEDIAN_WINDOW = 9  # up to 4 corrupt records in a row are outvoted by their neighbours
# a sender's offset (record time - boot time) is constant but for link jitter and steps at a
# reboot: a long window outvotes a run of up to 100 of its records
_OFFSET_WINDOW = 201
# messages whose first wire field is the sender's time_boot_ms (uint32, ms)
_BOOT_MS_IDS = np.array(sorted(mid for mid, cls in M.mavlink_map.items()
                               if cls.ordered_fieldnames[:1] == ["time_boot_ms"]),
                        dtype=np.int32)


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
    timestamp_repairs: int  # records whose time was an outlier, replaced
    timestamp_back_steps: int  # records a little behind the last time, held at it
    used_pymavlink: bool

    @property
    def bogus_timestamps(self) -> int:
        return self.timestamp_repairs + self.timestamp_back_steps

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


def _x25_tables() -> tuple[np.ndarray, np.ndarray]:
    """X.25 (CRC-16/MCRF4XX, MAVLink's) lookup tables: one byte, and two bytes at once.
    pymavlink's per-byte ``accumulate`` is the reflected polynomial 0x8408, so one byte is
    crc = (crc >> 8) ^ T1[(crc ^ b) & 0xFF]; two bytes w = b0 | b1 << 8 shift all 16 bits of
    the old crc out, leaving a function of crc ^ w alone: T2."""
    t1 = np.arange(256, dtype=np.intp)
    for _ in range(8):
        t1 = np.where(t1 & 1, (t1 >> 1) ^ 0x8408, t1 >> 1)
    x = np.arange(65536, dtype=np.intp)
    lo = t1[x & 0xFF]
    # uint16: a quarter of the cache an intp table takes, looked up once per byte pair
    return t1, ((lo >> 8) ^ t1[((x >> 8) ^ lo) & 0xFF]).astype(np.uint16)


_X25_T1, _X25_T2 = _x25_tables()


def _x25_all(a: np.ndarray, first: np.ndarray, count: np.ndarray,
             extra: np.ndarray) -> np.ndarray:
    """X.25 CRC of a[first[k] : first[k] + count[k]] + [extra[k]] for every k at once, where
    a[first[k] + count[k]] is frame k's own (the CRC's low byte, read before): a copy of a
    with extra written there makes each input contiguous, read two bytes at a time."""
    a2 = a.copy()
    a2[first + count] = extra
    crc = np.full(first.size, 0xFFFF, dtype=np.intp)
    n = count + 1
    # a uint16 view per byte parity: each frame's pairs start at one parity
    views = (a2[: a2.size // 2 * 2].view("<u2"), a2[1: 1 + (a2.size - 1) // 2 * 2].view("<u2"))
    for par in (0, 1):
        sel = np.flatnonzero((first & 1) == par)
        pairs = n[sel] // 2
        order = sel[np.argsort(-pairs, kind="stable")]
        pairs = n[order] // 2
        start = (first[order] - par) // 2
        c = crc[order]
        active = order.size
        for j in range(int(pairs[0]) if pairs.size else 0):
            while pairs[active - 1] <= j:
                active -= 1
            c[:active] = _X25_T2[c[:active] ^ views[par][start[:active] + j]]
        crc[order] = c
    odd = np.flatnonzero(n & 1)
    last = a2[first[odd] + n[odd] - 1]
    crc[odd] = (crc[odd] >> 8) ^ _X25_T1[(crc[odd] ^ last) & 0xFF]
    return crc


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
    # each record's 8 timestamp bytes, read as one big-endian integer
    ts = a[s[:, None] + np.arange(8)].view(">u8").ravel().astype(np.int64)
    off, ln, mid = (m + hdr)[good], plen[good], msgid[good]
    sid, cid = sysid[good], compid[good]
    t, fixed, back = repair_times(ts[good], _boot_ms(a, off, ln, mid), sid * 256 + cid)
    return Scan(buf, t, off, ln, mid, sid, cid, v2[good], bad, fixed, back, False)


def _boot_ms(a: np.ndarray, off: np.ndarray, ln: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """The sender's time_boot_ms (ms, as float) of each message that carries one, else NaN.
    MAVLink 2 trims trailing zero bytes of a payload: missing bytes read as 0."""
    out = np.full(mid.size, np.nan)
    has = np.isin(mid, _BOOT_MS_IDS)
    if not has.any():
        return out
    o, n = off[has], ln[has]
    val = np.zeros(o.size, dtype=np.int64)
    for k in range(4):
        byte = a[np.minimum(o + k, a.size - 1)].astype(np.int64)
        val |= np.where(n > k, byte, 0) << (8 * k)
    out[has] = val
    return out


def _running_median(x: np.ndarray, window: int = _MEDIAN_WINDOW,
                    mirror: bool = False) -> np.ndarray:
    """The median of each element's ``window`` neighbourhood (odd). The edges are padded with
    the end values, so a monotonic series, steps and ramps included, is its own running median
    right to its ends (:func:`_edge_outliers` judges the end records themselves); or, with
    ``mirror``, mirrored about the series' median slope, so a steady ramp (a sender's boot-time
    offsets in a log recorded at a SITL speed-up) stays its own median and a corrupt run at an
    end is outvoted by its mirror image."""
    h = window // 2
    if x.size <= 2:
        return x.astype(np.float64)
    k = np.arange(x.size, dtype=np.float64)
    slope = float(np.median(np.diff(x))) if mirror else 0.0
    padded = np.pad(x.astype(np.float64) - slope * k, h, mode="reflect" if mirror else "edge")
    nan = bool(np.isnan(padded).any())
    out = np.empty(x.size)
    step = max(1, 2_000_000 // window)  # bounded memory: 16 MB of windows at a time
    for lo in range(0, x.size, step):
        win = np.lib.stride_tricks.sliding_window_view(padded[lo: lo + step + 2 * h], window)
        # the middle of each partitioned window: the median of an odd window, exactly, in a
        # seventh of np.median's time (which also partitions for NaNs, and copies)
        out[lo: lo + win.shape[0]] = (np.partition(win, h, axis=1)[:, h] if window % 2 and
                                      not nan else np.median(win, axis=1))
    return out + slope * k


def _edge_outliers(t: np.ndarray) -> np.ndarray:
    """The first and the last record, which no median outvotes: corrupt when out of order with
    the next one in by more than MAX_TIME_DEVIATION_US, or when the gap to it is more than
    that and ten times the typical interval of the records beyond (a sparse start, such as a
    GCS's 1 Hz heartbeats before the vehicle appears, keeps its gaps)."""
    bad = np.zeros(t.size, dtype=bool)
    if t.size < 3:
        return bad
    for end, nxt, beyond in ((0, 1, t[1:_MEDIAN_WINDOW + 1]),
                             (t.size - 1, t.size - 2, t[-_MEDIAN_WINDOW - 1:-1])):
        gap = (t[nxt] - t[end]) * (1 if end == 0 else -1)  # > 0 when in order
        typical = float(np.median(np.abs(np.diff(beyond)))) if beyond.size > 1 else 0.0
        bad[end] = gap < -MAX_TIME_DEVIATION_US or gap > max(MAX_TIME_DEVIATION_US,
                                                              10.0 * typical)
    return bad


def _boot_outliers(t: np.ndarray, boot_ms: np.ndarray, source: np.ndarray,
                   ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bad, estimate): records whose tlog time disagrees with their sender's boot time plus
    the running median of that sender's offsets, and that estimate (us), per record."""
    bad = np.zeros(t.size, dtype=bool)
    est = np.full(t.size, np.nan)
    carries = ok & np.isfinite(boot_ms)
    for src in np.unique(source[carries]).tolist():
        idx = np.nonzero(carries & (source == src))[0]
        offset = t[idx] - boot_ms[idx] * 1000.0
        med = _running_median(offset, _OFFSET_WINDOW, mirror=True)
        bad[idx] = np.abs(offset - med) > MAX_BOOT_DEVIATION_US
        est[idx] = boot_ms[idx] * 1000.0 + med
    return bad, est


def _outside_anchors(t: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Records outside the times of the nearest boot-timed records before and after them
    (``anchor``: NaN where a record has no boot time), by more than MAX_BOOT_DEVIATION_US."""
    idx = np.arange(t.size)
    has = np.isfinite(anchor)
    if not has.any():
        return np.zeros(t.size, dtype=bool)
    before = np.maximum.accumulate(np.where(has, idx, -1))
    after = np.minimum.accumulate(np.where(has, idx, t.size)[::-1])[::-1]
    lo = np.where(before >= 0, anchor[np.maximum(before, 0)], -np.inf)
    hi = np.where(after < t.size, anchor[np.minimum(after, t.size - 1)], np.inf)
    return ~has & ((t < lo - MAX_BOOT_DEVIATION_US) | (t > hi + MAX_BOOT_DEVIATION_US))


def repair_times(t: np.ndarray, boot_ms: np.ndarray | None = None,
                 source: np.ndarray | None = None) -> tuple[np.ndarray, int, int]:
    """(repaired times in us, records repaired, records held after a step back), for record
    times ``t`` (us), the sender's ``boot_ms`` of each record (NaN where it has none) and a
    sender key per record. See the module docstring for the rules."""
    if t.size == 0:
        return t, 0, 0
    med = float(np.median(t))
    coarse = (t < _Y2000_US) | (np.abs(t - med) > 30 * _DAY_US)
    if coarse.all():
        return np.arange(t.size, dtype=np.int64) * 1000, int(t.size), 0
    tf = t.astype(np.float64)
    est = np.full(t.size, np.nan)
    by_boot = np.zeros(t.size, dtype=bool)
    if boot_ms is not None and source is not None:
        by_boot, est = _boot_outliers(tf, boot_ms, source, ~coarse)
    # the boot-time estimate first, so a run of corrupt records too long for the neighbours
    # to outvote is shortened to the records that carry no boot time
    t1 = np.where(by_boot, est, tf)
    by_boot |= _outside_anchors(t1, est)
    ok = np.nonzero(~coarse)[0]
    local = np.full(t.size, np.nan)
    local[ok] = _running_median(t1[ok])
    by_neighbours = np.abs(t1 - local) > MAX_TIME_DEVIATION_US
    rest = np.nonzero(~coarse & ~by_neighbours)[0]  # the ends, against the records kept
    by_neighbours[rest] |= _edge_outliers(t1[rest])
    bad = coarse | by_boot | by_neighbours
    out = tf.copy()
    n_fixed = int(np.count_nonzero(bad))
    if n_fixed:
        idx = np.arange(t.size)
        out[bad] = np.interp(idx[bad], idx[~bad], tf[~bad])
        use = by_boot & ~by_neighbours & np.isfinite(est)
        out[use] = est[use]
    out_i = np.rint(out).astype(np.int64)
    held = np.maximum.accumulate(out_i)
    n_back = int(np.count_nonzero(out_i < held))
    return held, n_fixed, n_back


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
        t_us = int(msg._timestamp * 1e6)
        if not 0 <= t_us < 2**63:
            t_us = 0  # a corrupt record time beyond int64: repaired below like any other
        rows.append((t_us, off + hdr, plen, msg.get_msgId(),
                     msg.get_srcSystem(), msg.get_srcComponent(), v2))
        parts.append(raw)
        off += len(raw)
    buf = b"".join(parts)
    if rows:
        cols = list(zip(*rows, strict=True))
        po, ln = np.asarray(cols[1], dtype=np.int64), np.asarray(cols[2], dtype=np.int64)
        mid = np.asarray(cols[3], dtype=np.int32)
        sid, cid = np.asarray(cols[4], dtype=np.int32), np.asarray(cols[5], dtype=np.int32)
        a = np.frombuffer(buf, dtype=np.uint8)
        t, fixed, back = repair_times(np.asarray(cols[0], dtype=np.int64),
                                      _boot_ms(a, po, ln, mid), sid * 256 + cid)
        return Scan(buf, t, po, ln, mid, sid, cid, np.asarray(cols[6], dtype=bool), bad,
                    fixed, back, True)
    e = np.empty(0, dtype=np.int64)
    return Scan(buf, e, e, e, e.astype(np.int32), e.astype(np.int32), e.astype(np.int32),
                e.astype(bool), bad, 0, 0, True)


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
    return sid, cid, vehicle_flavour(hb.autopilot, hb.vehicle_type)
