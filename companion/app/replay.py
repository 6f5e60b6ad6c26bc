"""``companion replay LOG.tlog --out DIR``: a recorded flight through the same guidance code.

Offline, as fast as the machine allows: the scan (:mod:`companion.mavlink.tlogscan`) finds and
checks every frame; only the vehicle's HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE,
NAV_CONTROLLER_OUTPUT, MISSION_CURRENT, POSITION_TARGET_GLOBAL_INT and mission items are decoded.

The path, in order of preference: the mission items seen in the log (MISSION_ITEM and
MISSION_ITEM_INT from the vehicle), else ``--mission FILE``, else legs rebuilt from the
autopilot's own targets (POSITION_TARGET_GLOBAL_INT, one waypoint per MISSION_CURRENT seq).

The active leg: in AUTO, as the autopilot flew it, from MISSION_CURRENT: a change from seq a to
seq b makes the leg a -> b (so DO_JUMP loops are followed as flown); as ArduPlane's
``set_next_WP`` does, the leg starts at the vehicle instead when the vehicle is already past
the new leg's finish line, and at a TAKEOFF. Loiter items are orbits (radius param3, + cw). In
GUIDED the leg is the companion's: the mission tracked by :func:`companion.core.path.track_mission`.

The autopilot's own figure: ArduPilot's NAV_CONTROLLER_OUTPUT.xtrack_error is
``A_air % AB`` on legs (+ left of the leg, AP_L1_Control) and d - R on loiters; here it is turned
into our convention (+ right of the path): -xtrack on legs, and on orbits +xtrack when
counter-clockwise, -xtrack when clockwise. Each fix is paired with the autopilot's value
interpolated to the fix time (NAV_CONTROLLER_OUTPUT comes in its own stream).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.app.progress import Progress
from companion.config.settings import build_law
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.guidance import BankLimits, guidance_update
from companion.core.laws import Law
from companion.core.metrics import tracking_metrics
from companion.core.path import (
    Line,
    Mission,
    Orbit,
    Segment,
    leg_complete,
    track_mission,
)
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour, ardupilot_xtrack_sign, vehicle_flavour
from companion.mavlink.tlogscan import Scan, pick_vehicle, scan_tlog
from companion.mavlink.wire import M, MissionItem

WANTED = np.array([M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                   M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                   M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
                   M.MAVLINK_MSG_ID_GPS_RAW_INT,
                   M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ITEM_INT])
DEFAULT_LOITER_RADIUS_M = 60.0  # ArduPlane WP_LOITER_RAD default
COMPARE_MODES = {"AUTO", "GUIDED", "AUTO_MISSION", "OFFBOARD"}


@dataclass
class Timeline:
    """The vehicle's messages, decoded, in time order (seconds since the first message)."""

    t0_us: int
    flavour: Flavour | None
    sysid: int
    compid: int
    modes: list[tuple[float, str, bool]] = field(default_factory=list)  # t, mode, armed
    fixes: list[tuple[float, wire.GlobalPosition]] = field(default_factory=list)
    attitude: list[tuple[float, float]] = field(default_factory=list)  # t, roll
    nav: list[tuple[float, wire.NavOutput]] = field(default_factory=list)
    mission_current: list[tuple[float, int]] = field(default_factory=list)
    targets: list[tuple[float, wire.PositionTarget]] = field(default_factory=list)
    items: dict[int, MissionItem] = field(default_factory=dict)
    gps_fix: list[tuple[float, int]] = field(default_factory=list)  # t, GPS_RAW_INT.fix_type
    params: dict[str, float] = field(default_factory=dict)
    companion_setpoints: int = 0
    # "ardupilot": nav xtrack_error + left on legs, d - R on loiters (converted per segment);
    # "ours": already + right of the path (PX4's npfg_status.signed_track_error)
    xtrack_convention: str = "ardupilot"


def build_timeline(scan: Scan, sysid: int, compid: int, flavour: Flavour | None) -> Timeline:
    sel = (scan.sysid == sysid) & np.isin(scan.msgid, WANTED)
    # the autopilot's own component only, except mission items which may come from any
    sel &= (scan.compid == compid) | np.isin(scan.msgid, WANTED[-2:])
    idx = np.nonzero(sel)[0]
    t0 = int(scan.t_us[0]) if scan.t_us.size else 0
    tl = Timeline(t0, flavour, sysid, compid)
    params = np.nonzero((scan.msgid == M.MAVLINK_MSG_ID_PARAM_VALUE) & (scan.sysid == sysid))[0]
    for j in params.tolist():
        name, value = wire.decode_param_value(scan.payload(j))
        tl.params[name] = value
    # a companion in the log: attitude setpoints sent to this vehicle by another component
    sp = np.nonzero(scan.msgid == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET)[0]
    tl.companion_setpoints = sum(
        1 for j in sp[:50].tolist() if wire.attitude_target_system(scan.payload(j)) in (0, sysid))
    # Python lists, not numpy scalars, in the loop over every message: a third of its time
    t_s = ((scan.t_us[idx] - t0) * 1e-6).tolist()
    off = scan.payload_off[idx].tolist()
    end = (scan.payload_off[idx] + scan.payload_len[idx]).tolist()
    buf = scan.buf
    last_mode = None
    gps_raw, decode = M.MAVLINK_MSG_ID_GPS_RAW_INT, wire.decode_payload
    # HEARTBEAT and MISSION_CURRENT repeat the same bytes for minutes (no time field): each
    # distinct payload decoded once (a record is immutable, so it can be shared)
    memo: dict[tuple[int, bytes], Any] = {}
    repeating = {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_MISSION_CURRENT}
    for mid, t, o, e in zip(scan.msgid[idx].tolist(), t_s, off, end, strict=True):
        if mid == gps_raw:
            tl.gps_fix.append((t, wire.gps_fix_type(buf[o:e])))
            continue
        if mid in repeating:
            key = (mid, buf[o:e])
            rec = memo.get(key)
            if rec is None:
                rec = memo[key] = decode(mid, key[1])
        else:
            rec = decode(mid, buf[o:e])
        if isinstance(rec, wire.Invalid):  # failed the validation boundary: never used
            continue
        last_mode = _file_record(tl, mid, t, rec, flavour, last_mode)
    return tl


def _file_record(tl: Timeline, mid: int, t: float, rec: Any, flavour: Flavour | None,
                 last_mode: tuple[str, bool] | None) -> tuple[str, bool] | None:
    """Files one validated record (message id mid, at t s from the log's start) in tl;
    returns the (mode name, armed) state last filed, which a HEARTBEAT that changes it adds
    to tl.modes."""
    if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        tl.fixes.append((t, rec))
    elif mid == M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
        tl.nav.append((t, rec))
    elif mid == M.MAVLINK_MSG_ID_ATTITUDE:
        tl.attitude.append((t, rec.roll_rad))
    elif mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
        tl.mission_current.append((t, rec.seq))
    elif mid == M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT:
        tl.targets.append((t, rec))
    elif mid in (M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ITEM_INT):
        if getattr(rec, "frame", None) is not None:
            tl.items[rec.seq] = rec
    elif mid == M.MAVLINK_MSG_ID_HEARTBEAT:
        fl = flavour or vehicle_flavour(rec.autopilot, rec.vehicle_type)
        name = fl.mode_name(rec.custom_mode) if fl else str(rec.custom_mode)
        state = (name, rec.armed)
        if state != last_mode:
            tl.modes.append((t, name, rec.armed))
            last_mode = state
    return last_mode


GPS_FIX_3D = 3  # GPS_FIX_TYPE_3D_FIX; DGPS and RTK (4-6) are better


def usable_fixes(tl: Timeline) -> tuple[list[tuple[float, wire.GlobalPosition]], dict[str, int]]:
    """The fixes a track may use, and how many were left out and why: positions at (0, 0)
    or outside the globe (an autopilot without a position sends zeros), and, where the log
    has GPS_RAW_INT, fixes while the latest fix_type was below a 3D fix (fixes before the first
    GPS_RAW_INT are kept: nothing says they lack one)."""
    gps_t = np.array([g[0] for g in tl.gps_fix])
    gps_ok = np.array([g[1] >= GPS_FIX_3D for g in tl.gps_fix], dtype=bool)
    kept: list[tuple[float, wire.GlobalPosition]] = []
    dropped = {"no_position": 0, "no_3d_fix": 0}
    # the latest GPS_RAW_INT at or before each fix, for all fixes at once
    latest = (np.searchsorted(gps_t, np.array([t for t, _ in tl.fixes]), side="right") - 1
              ).tolist() if gps_t.size else []
    for j, (t, f) in enumerate(tl.fixes):
        if (not (math.isfinite(f.lat_deg) and math.isfinite(f.lon_deg))
                or abs(f.lat_deg) > 90.0 or abs(f.lon_deg) > 180.0
                or (f.lat_deg == 0.0 and f.lon_deg == 0.0)):
            dropped["no_position"] += 1
            continue
        if gps_t.size:
            k = latest[j]
            if k >= 0 and not gps_ok[k]:
                dropped["no_3d_fix"] += 1
                continue
        kept.append((t, f))
    return kept, dropped


def _mode_at(modes: list[tuple[float, str, bool]], times: np.ndarray) -> list[str]:
    if not modes:
        return ["?"] * len(times)
    mt = np.array([m[0] for m in modes])
    pos = np.searchsorted(mt, times, side="right") - 1
    return [modes[p][1] if p >= 0 else modes[0][1] for p in pos]


def mode_durations(modes: list[tuple[float, str, bool]], t_end: float) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, (t, name, _) in enumerate(modes):
        t_next = modes[k + 1][0] if k + 1 < len(modes) else t_end
        out[name] = out.get(name, 0.0) + max(0.0, t_next - t)
    return {k: round(v, 3) for k, v in out.items()}


def _seq_at(mc: list[tuple[float, int]], times: np.ndarray) -> np.ndarray:
    if not mc:
        return np.full(times.size, -1)
    mt = np.array([m[0] for m in mc])
    ms = np.array([m[1] for m in mc])
    pos = np.searchsorted(mt, times, side="right") - 1
    return np.where(pos >= 0, ms[np.maximum(pos, 0)], ms[0])


def _pair_nav(nav: list[tuple[float, wire.NavOutput]], mc: list[tuple[float, int]],
              times: np.ndarray, fix_seq: np.ndarray, attr: str,
              max_gap_s: float = 0.5) -> np.ndarray:
    """The autopilot's value at each fix: interpolated between the NAV_CONTROLLER_OUTPUTs on
    either side when both were sent on the fix's own leg (MISSION_CURRENT seq), else the one
    that was, within max_gap_s; NaN otherwise. This keeps a value computed against the old
    leg from being paired with a fix on the new one."""
    out = np.full(times.size, np.nan)
    if not nav:
        return out
    nt = np.array([n[0] for n in nav])
    nv = np.array([getattr(n[1], attr) for n in nav])
    ns = _seq_at(mc, nt) if mc else np.full(nt.size, -1)
    hi = np.clip(np.searchsorted(nt, times), 0, nt.size - 1)
    lo = np.clip(hi - 1, 0, nt.size - 1)
    ta, tb, va, vb = nt[lo], nt[hi], nv[lo], nv[hi]
    any_seq = fix_seq < 0
    ok_a = ((ns[lo] == fix_seq) | any_seq) & (np.abs(times - ta) <= max_gap_s)
    ok_b = ((ns[hi] == fix_seq) | any_seq) & (np.abs(tb - times) <= max_gap_s)
    both = ok_a & ok_b & (tb > ta)
    with np.errstate(invalid="ignore", over="ignore"):  # used only where both are kept
        lerp = va + (vb - va) * (times - ta) / np.where(both, tb - ta, 1.0)
    nearer_a = ok_a & (~ok_b | (times - ta <= tb - times))
    out = np.where(ok_a | ok_b, np.where(nearer_a, va, vb), out)
    return np.where(both, lerp, out)


@dataclass
class ReplayResult:
    metrics: dict[str, Any]
    rows: dict[str, np.ndarray]
    mission: Mission | None


class _AutoLegs:
    """AUTO: the leg as the autopilot flew it, from MISSION_CURRENT changes."""

    def __init__(self, items: dict[int, MissionItem], frame: LocalFrame,
                 mc: list[tuple[float, int]],
                 targets: list[tuple[float, wire.PositionTarget]]) -> None:
        self.items = items
        self.frame = frame
        self.mc = mc
        self.mc_t = np.array([m[0] for m in mc]) if mc else np.array([])
        self.targets = targets
        self.tt = np.array([t[0] for t in targets]) if targets else np.array([])
        self.seq: int | None = None
        self.seg: Segment | None = None
        self.direct_to: tuple[float, float] | None = None
        self.point_of_seq: dict[int, tuple[float, float]] = {}
        # None: the log starts mid-mission; False: a mission (re)started in this log
        self.crosstrack_next: bool | None = None
        # the nav commands (companion.flight.missions: imported only for a log with a mission)
        self.points: frozenset[int] = frozenset()
        self.loiters: frozenset[int] = frozenset()
        if items:
            from companion.flight.missions import NAV_LOITERS, NAV_POINTS

            self.points, self.loiters = frozenset(NAV_POINTS), frozenset(NAV_LOITERS)

    def restart(self) -> None:
        """Entering AUTO: ArduPlane's Mode::enter clears next_wp_crosstrack."""
        self.seq = None
        self.crosstrack_next = False

    def _successors(self, seq: int) -> set[int]:
        """The nav items the mission can go to after ``seq``: the next nav item, through any
        DO_JUMP in between (to its target, or past it once its repeats run out)."""
        out: set[int] = set()
        i = seq + 1
        for _ in range(len(self.items) + 2):
            it = self.items.get(i)
            if it is None:
                break
            if it.command == M.MAV_CMD_DO_JUMP:
                out.add(int(it.param1))
                if it.param2 < 0:
                    break  # repeats forever: the mission never goes past it by itself
                i += 1
                continue
            if it.command in self.points or it.command in self.loiters:
                out.add(i)
                break
            i += 1
        return out

    def refine_from_targets(self) -> int:
        """MISSION_ITEM carries float32 degrees (about 1.4 m of longitude resolution here);
        POSITION_TARGET_GLOBAL_INT carries the autopilot's own degE7 target. Where the target
        reported on a seq lies within 3 m of that item, use it. Returns how many were."""
        if not self.targets or not self.mc:
            return 0
        tt = self.tt
        seq_at_t = _seq_at(self.mc, tt)
        refined = 0
        self.precise: dict[int, tuple[float, float]] = {}
        for seq, it in self.items.items():
            sel = seq_at_t == seq
            if sel.sum() < 3 or not (it.command in self.points or it.command in self.loiters):
                continue
            lat = np.median([self.targets[i][1].lat_deg for i in np.nonzero(sel)[0][1:]])
            lon = np.median([self.targets[i][1].lon_deg for i in np.nonzero(sel)[0][1:]])
            n, e, _ = self.frame.to_ned(float(lat), float(lon), self.frame.alt0_m)
            n0, e0, _ = self.frame.to_ned(it.lat_deg, it.lon_deg, self.frame.alt0_m)
            if math.hypot(n - n0, e - e0) < 3.0:
                self.precise[seq] = (n, e)
                refined += 1
        return refined

    def _point(self, seq: int, t: float) -> tuple[float, float] | None:
        precise = getattr(self, "precise", {})
        if seq in precise:
            return precise[seq]
        it = self.items.get(seq)
        if it is not None and (it.command in self.points or it.command in self.loiters):
            if it.lat_deg == 0.0 and it.lon_deg == 0.0:
                return None
            n, e, _ = self.frame.to_ned(it.lat_deg, it.lon_deg, self.frame.alt0_m)
            return n, e
        if not self.items and self.targets:  # legs rebuilt from the autopilot's targets
            k = int(np.searchsorted(self.tt, t, side="right")) - 1
            # the target reported a little after the switch belongs to the new seq
            k = min(max(k + 1, 0), len(self.targets) - 1)
            tg = self.targets[k][1]
            n, e, _ = self.frame.to_ned(tg.lat_deg, tg.lon_deg, self.frame.alt0_m)
            return n, e
        return None

    def segment(self, t: float, n: float, e: float) -> tuple[Segment | None, int]:
        if not self.mc:
            return None, -1
        k = int(np.searchsorted(self.mc_t, t, side="right")) - 1
        seq = self.mc[max(k, 0)][1]
        if seq == self.seq and self.direct_to is not None:
            # no cross-track: ArduPlane re-anchors the leg at the vehicle every cycle
            return Line(n, e, *self.direct_to), seq
        if seq != self.seq:
            self.direct_to = None
            old = self.seq
            self.seq = seq
            pt = self._point(seq, t)
            if pt is None:
                self.seg = None
                return None, seq
            it = self.items.get(seq)
            if it is not None and it.command in self.loiters:
                r = it.param3 if it.param3 != 0 else DEFAULT_LOITER_RADIUS_M
                self.seg = Orbit(pt[0], pt[1], abs(r), clockwise=r >= 0)
            else:
                start: tuple[float, float] | None = None
                if old is not None and (seq in self._successors(old) or not self.items):
                    start = self.point_of_seq.get(old)  # the mission's own flow: cross-track
                elif old is None and self.crosstrack_next is None:
                    start = self._point(seq - 1, t)  # the log starts mid-leg
                # else: entering AUTO, or a jump the mission did not make (set-current,
                # landing sequence, go-around): ArduPlane clears auto_state.crosstrack and
                # flies straight at the waypoint from wherever it is (update_waypoint from
                # current_loc), so the leg moves with the vehicle
                if start is None or (it is not None and it.command == M.MAV_CMD_NAV_TAKEOFF):
                    self.direct_to = pt
                    self.point_of_seq[seq] = pt
                    self.seg = Line(n, e, pt[0], pt[1])
                    return self.seg, seq
                leg = Line(start[0], start[1], pt[0], pt[1])
                if leg.length_m > 1.0 and leg_complete(leg, n, e):
                    leg = Line(n, e, pt[0], pt[1])  # ArduPlane: already past, start here
                self.seg = leg
            self.point_of_seq[seq] = pt
        return self.seg, seq


def sniff_log(path: str) -> str:
    """"dataflash", "ulog" or "tlog", by the file's first bytes, not its name (a tlog has no
    magic of its own: anything else is read as one, and refused by the scan if it is not)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return "tlog"  # the scan reports the file's problem in its own words
    from companion.app.logformat import is_dataflash, is_ulog

    return "dataflash" if is_dataflash(head) else ("ulog" if is_ulog(head) else "tlog")


def load_log(path: str, sysid: int | None = None) -> tuple[Timeline, float, Any]:
    """The vehicle's timeline, the log's duration (s) and its read statistics, from a tlog,
    a DataFlash .bin or a ULog .ulg (readers imported only when needed)."""
    kind = sniff_log(path)
    if kind == "dataflash":
        from companion.app.dataflash import read_dataflash

        return read_dataflash(path)
    if kind == "ulog":
        from companion.app.ulog import read_ulog

        return read_ulog(path)
    scan = scan_tlog(path)
    sid, cid, flavour = pick_vehicle(scan, sysid)
    tl = build_timeline(scan, sid, cid, flavour)
    t_end = float((scan.t_us[-1] - tl.t0_us) * 1e-6) if scan.t_us.size else 0.0
    return tl, t_end, scan


def replay(path: str, *, mission_file: str | None = None, laws: list[str] | None = None,
           sysid: int | None = None, progress: bool = True,
           bank_limit_deg: float = 35.0) -> ReplayResult:
    # read first: a named file that is missing or bad is an error even when the log holds a
    # mission (which is preferred)
    file_items = None
    if mission_file:
        from companion.flight.missions import read_mission_file

        file_items = read_mission_file(mission_file)
    tl, t_end, scan = load_log(path, sysid)
    sid, cid = tl.sysid, tl.compid
    items, path_source = _path_items(tl, file_items)
    dropped = _keep_usable_fixes(tl, path, sid)
    home = items.get(0)
    f0 = tl.fixes[0][1]
    frame = (LocalFrame(home.lat_deg, home.lon_deg, home.alt_m) if home is not None else
             LocalFrame(f0.lat_deg, f0.lon_deg, f0.alt_m - f0.relative_alt_m))
    t_fix = np.array([f[0] for f in tl.fixes])
    lat = np.array([f[1].lat_deg for f in tl.fixes])
    lon = np.array([f[1].lon_deg for f in tl.fixes])
    alt = np.array([f[1].alt_m for f in tl.fixes])
    vn = np.array([f[1].v_n_m_s for f in tl.fixes])
    ve = np.array([f[1].v_e_m_s for f in tl.fixes])
    north, east, _ = frame.to_ned_arrays(lat, lon, alt)
    modes = _mode_at(tl.modes, t_fix)
    guided_mission = _guided_mission(items, frame)
    auto = _AutoLegs(items, frame, tl.mission_current, tl.targets)
    refined = auto.refine_from_targets() if items else 0
    bank = BankLimits(math.radians(bank_limit_deg), math.radians(60.0))
    law_objs: list[Law] = [build_law(n, {}, "replay", bank) for n in (laws or ["lqr"])]
    fix_seq_ap = _seq_at(tl.mission_current, t_fix)
    paths = _ReplayPaths(tl, auto, frame, guided_mission, path_source)
    ys, vys, seqs, ap_sign, banks = _fly_fixes(paths, modes, law_objs, bank, t_fix, north,
                                               east, vn, ve, progress)
    ap_xtrack = _pair_nav(tl.nav, tl.mission_current, t_fix, fix_seq_ap, "xtrack_error_m")
    nav_roll = _pair_nav(tl.nav, tl.mission_current, t_fix, fix_seq_ap, "nav_roll_rad")
    ap_ours = ap_xtrack if tl.xtrack_convention == "ours" else ap_sign * ap_xtrack
    roll = (np.interp(t_fix, [a[0] for a in tl.attitude], [a[1] for a in tl.attitude])
            if tl.attitude else np.full(t_fix.size, np.nan))
    rows = {"t_s": t_fix, "lat_deg": lat, "lon_deg": lon, "north_m": north, "east_m": east,
            "seq": seqs, "ys_m": ys, "v_ys_m_s": vys, "autopilot_ys_m": ap_ours,
            "autopilot_xtrack_m": ap_xtrack, "nav_roll_deg": np.degrees(nav_roll),
            "roll_deg": np.degrees(roll)}
    for name, b in banks.items():
        rows[f"bank_{name}_deg"] = np.degrees(b)
    rows["mode"] = np.array(modes, dtype=object)
    metrics = _replay_metrics(scan, tl, rows, t_end, path_source, len(items), sid, cid,
                              [law.name for law in law_objs])
    metrics["items_refined_from_targets"] = refined
    metrics["fixes_left_out"] = dropped
    metrics["plots"] = ["track.png"] + (["ys.png"] if np.isfinite(ys).any() else [])
    mission_for_plot = guided_mission
    return ReplayResult(metrics, rows, mission_for_plot)


def _path_items(tl: Timeline, file_items: list[Any] | None) -> tuple[dict[int, Any], str]:
    """The mission items to measure against (the log's, else the mission file's) and where
    the path comes from: "log mission", "mission file", "autopilot targets" or "none"."""
    items = dict(tl.items)
    path_source = "log mission"
    if not items and file_items:
        items = {it.seq: it for it in file_items}
        path_source = "mission file"
    if not items:
        path_source = "autopilot targets" if tl.targets and tl.mission_current else "none"
    return items, path_source


def _keep_usable_fixes(tl: Timeline, path: str, sid: int) -> dict[str, int]:
    """Leaves only the usable fixes in tl.fixes (InputError when none); returns how many
    were left out and why."""
    if not tl.fixes:
        raise InputError(f"{path}: no GLOBAL_POSITION_INT from the vehicle (sysid {sid})")
    tl.fixes, dropped = usable_fixes(tl)
    if not tl.fixes:
        raise InputError(f"{path}: no usable position from the vehicle (sysid {sid}): "
                         f"{dropped['no_position']} at (0, 0), {dropped['no_3d_fix']} without "
                         "a 3D GPS fix")
    return dropped


def _guided_mission(items: dict[int, Any], frame: LocalFrame) -> Mission | None:
    """The items as a Mission in the local frame, or None (no items, or not convertible)."""
    if not items:
        return None
    from companion.flight.missions import items_to_mission

    try:
        return items_to_mission(list(items.values()), frame, DEFAULT_LOITER_RADIUS_M).mission
    except InputError:
        return None


@dataclass(frozen=True)
class _ReplayPaths:
    """What a fix's reference segment is chosen from."""

    tl: Timeline
    auto: _AutoLegs
    frame: LocalFrame
    guided_mission: Mission | None
    path_source: str


def _fly_fixes(paths: _ReplayPaths, modes: list[str], law_objs: list[Law], bank: BankLimits,
               t_fix: np.ndarray, north: np.ndarray, east: np.ndarray, vn: np.ndarray,
               ve: np.ndarray, progress: bool
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """At every fix: ys (m), v_ys (m/s), the segment's seq, ArduPilot's xtrack sign, and each
    law's bank command (rad) against the segment of the fix's mode; NaN / -1 without one."""
    n_fix = t_fix.size
    ys = np.full(n_fix, np.nan)
    vys = np.full(n_fix, np.nan)
    seqs = np.full(n_fix, -1)
    ap_sign = np.full(n_fix, np.nan)
    banks = {law.name: np.full(n_fix, np.nan) for law in law_objs}
    law_state = {law.name: (0.0, 0.0) for law in law_objs}  # memory, previous bank
    guided_leg = 0
    prev_mode = modes[0] if modes else "?"
    bar = Progress(n_fix, "replay", enabled=progress and n_fix > 20000)
    # Python floats (numpy scalars cost several times as much in this per-fix loop)
    tt, nn, ee, vnn, vee = (a.tolist() for a in (t_fix, north, east, vn, ve))
    for k in range(n_fix):
        t, n, e, vn_k, ve_k = tt[k], nn[k], ee[k], vnn[k], vee[k]
        if modes[k] != prev_mode:
            if modes[k] in ("AUTO", "AUTO_MISSION"):
                paths.auto.restart()
            prev_mode = modes[k]
        seg, seqs[k], guided_leg = _fix_segment(paths, modes[k], t, n, e, vn_k, ve_k,
                                                guided_leg)
        if seg is None:
            continue
        dt = t - tt[k - 1] if k else 0.0
        one = Mission((seg,))
        err = None
        for law in law_objs:
            mem, prev = law_state[law.name]
            res = guidance_update(one, 0, n, e, vn_k, ve_k, law, mem, prev, dt, bank)
            law_state[law.name] = (res.memory, res.bank_cmd_rad)
            banks[law.name][k] = res.bank_cmd_rad
            # the laws' own error against the one segment: segment_error's ys, v_ys and
            # curvature (its leg index is 0, not the seq: not used)
            err = err or res.error
        assert err is not None  # law_objs is never empty
        ys[k], vys[k] = err.ys_m, err.v_ys_m_s
        ap_sign[k] = ardupilot_xtrack_sign(err.curvature_1_m)
        if k % 5000 == 0:
            bar.update(min(5000, n_fix - k))
    return ys, vys, seqs, ap_sign, banks


def _fix_segment(paths: _ReplayPaths, mode: str, t: float, n: float, e: float, vn: float,
                 ve: float, guided_leg: int) -> tuple[Segment | None, int, int]:
    """The segment a fix (t s, NED n, e m, velocity vn, ve m/s) in this mode is measured
    against, its seq (-1 for none) and the guided mission's leg after it."""
    tl, auto, frame, guided_mission = paths.tl, paths.auto, paths.frame, paths.guided_mission
    seg: Segment | None = None
    seq = -1
    if mode in ("GUIDED", "OFFBOARD") and guided_mission is None or (
            mode == "GUIDED" and not tl.companion_setpoints):
        # the autopilot's own GUIDED: a loiter at its target point (WP_LOITER_RAD)
        if mode == "GUIDED" and tl.targets:
            tk = max(int(np.searchsorted(auto.tt, t, side="right")) - 1, 0)
            tg = tl.targets[tk][1]
            tn, te, _ = frame.to_ned(tg.lat_deg, tg.lon_deg, frame.alt0_m)
            r = tl.params.get("WP_LOITER_RAD", DEFAULT_LOITER_RADIUS_M) or 60.0
            seg = Orbit(tn, te, abs(r), clockwise=r >= 0)
    elif mode in ("GUIDED", "OFFBOARD") and guided_mission is not None:
        err0 = track_mission(guided_mission, guided_leg, n, e, vn, ve)
        guided_leg = err0.leg_index
        seg = guided_mission.segments[guided_leg]
        seq = guided_leg
    elif paths.path_source != "none":
        seg, seq = auto.segment(t, n, e)
    return seg, seq, guided_leg


def _off_path_agreement(ys: np.ndarray, ap: np.ndarray, both: np.ndarray,
                        min_abs_m: float = 1.0) -> dict[str, Any]:
    """|ys - autopilot| where the autopilot's own cross-track is at least ``min_abs_m``: the
    agreement where there is something to agree on (on a direct-to leg both are 0)."""
    sel = both & (np.abs(np.nan_to_num(ap)) >= min_abs_m)
    d = np.abs(ys[sel] - ap[sel])
    return {"min_abs_autopilot_xtrack_m": min_abs_m, "fixes": int(sel.sum()),
            "median_abs_diff_m": float(np.median(d)) if d.size else None,
            "p95_abs_diff_m": float(np.percentile(d, 95)) if d.size else None}


def _replay_metrics(scan: Scan, tl: Timeline, rows: dict[str, np.ndarray], t_end: float,
                    path_source: str, n_items: int, sid: int, cid: int,
                    laws: list[str]) -> dict[str, Any]:
    in_cmp = np.array([m in COMPARE_MODES for m in rows["mode"]], dtype=bool)
    ys, ap = rows["ys_m"], rows["autopilot_ys_m"]
    both = in_cmp & np.isfinite(ys) & np.isfinite(ap)
    diff = np.abs(ys[both] - ap[both])
    m: dict[str, Any] = {
        "log": "",
        "log_format": getattr(scan, "format", "tlog"),
        "messages": scan.messages,
        "bad_frames": scan.bad_frames,
        "bogus_timestamps": scan.bogus_timestamps,
        "timestamp_repairs": scan.timestamp_repairs,
        "timestamp_back_steps": scan.timestamp_back_steps,
        "read_with_pymavlink": scan.used_pymavlink,
        "duration_s": round(t_end, 3),
        "vehicle": {"sysid": sid, "compid": cid,
                    "flavour": tl.flavour.name if tl.flavour else None},
        "mode_time_s": mode_durations(tl.modes, t_end),
        "path_source": path_source,
        "mission_items": n_items,
        "fixes": int(rows["t_s"].size),
        "compared_fixes": int(both.sum()),
        "xtrack_median_abs_diff_m": float(np.median(diff)) if diff.size else None,
        "xtrack_p95_abs_diff_m": float(np.percentile(diff, 95)) if diff.size else None,
        "autopilot_median_abs_xtrack_m": float(np.median(np.abs(ap[both]))) if diff.size else None,
        "xtrack_off_path": _off_path_agreement(ys, ap, both),
        "laws": laws,
        "xtrack_sign": ("ours: + right of the path; PX4 npfg_status.signed_track_error: the "
                        "same" if tl.xtrack_convention == "ours" else
                        "ours: + right of the path; ArduPilot xtrack_error: + left on legs, "
                        "d - R on loiters (converted)"),
    }
    sel = in_cmp & np.isfinite(ys)
    if sel.sum() > 1:
        t = rows["t_s"][sel]
        track = tracking_metrics(t, ys[sel], np.radians(rows["roll_deg"][sel]), 1.0,
                                 float(t[0] + 0.5 * (t[-1] - t[0])))
    else:
        track = tracking_metrics(np.array([]), np.array([]), np.array([]), 1.0, 0.0)
    m["tracking"] = track
    m.update({k: v for k, v in track.items() if k != "duration_s"})
    return m


def write_outputs(out: Path, res: ReplayResult, log_path: str, plots: bool = True) -> None:
    """metrics.json, replay.csv and the plots (Pillow: :mod:`companion.app.replayplots`)."""
    out.mkdir(parents=True, exist_ok=True)
    res.metrics["log"] = str(log_path)
    if plots and importlib.util.find_spec("PIL") is None:
        print("companion: plots skipped: Pillow is not installed "
              "(python3 -m pip install -e '.[plots]')", file=sys.stderr)
        plots = False
        res.metrics["plots"] = []
    (out / "metrics.json").write_text(json.dumps(res.metrics, indent=2) + "\n")
    with (out / "replay.csv").open("w", newline="") as f:
        csv.writer(f).writerow(list(res.rows))
        f.write(csv_body(res.rows))
    if plots:
        _plots(out, res)


def _csv_field(s: str) -> str:
    """A text field as the csv module writes it (excel dialect, minimal quoting)."""
    if any(ch in s for ch in ',"\r\n'):
        return '"' + s.replace('"', '""') + '"'
    return s


def csv_body(rows: dict[str, np.ndarray]) -> str:
    """The rows of replay.csv, as the csv module would write them (excel dialect: "," and
    CRLF) with numbers as %.7g: one format per row (a column-at-a-time csv.writer spent
    three quarters of its time in per-value calls)."""
    values, fmts = [], []
    for c in rows:
        a = np.asarray(rows[c])
        if a.dtype.kind in "fiu":
            values.append(a.tolist())
            fmts.append("%.7g")
        else:
            values.append([_csv_field(v if isinstance(v, str) else f"{v:.7g}")
                           for v in a.tolist()])
            fmts.append("%s")
    fmt = ",".join(fmts) + "\r\n"
    return "".join([fmt % r for r in zip(*values, strict=True)])


def _plot_args(out: Path, res: ReplayResult) -> tuple[Any, ...]:
    r = res.rows
    keep = ("t_s", "north_m", "east_m", "ys_m", "autopilot_ys_m", "mode")
    return out, {k: r[k] for k in keep}, res.mission


def _plots(out: Path, res: ReplayResult) -> None:
    from companion.app import replayplots
    replayplots.replay_figures(*_plot_args(out, res))
