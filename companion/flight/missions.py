"""Missions: autopilot mission items <-> files, and items -> the local path the core flies.

File formats, read and written:
- QGroundControl ``.plan`` (JSON, mission version 2: SimpleItem entries with command, frame
  and params [p1, p2, p3, p4, lat, lon, alt]; plannedHomePosition).
- ``QGC WPL 110`` text (``.waypoints``): one item a line, tab-separated
  seq, current, frame, command, p1, p2, p3, p4, lat, lon, alt, autocontinue.
Both use ArduPilot's numbering on the way in: item 0 is home (a .plan's plannedHomePosition).

Items -> path: the navigation items (WAYPOINT, TAKEOFF, LAND, SPLINE_WAYPOINT and the loiters)
in execution order, DO_JUMP loops unrolled (an infinite repeat is unrolled
``MAX_JUMP_UNROLL`` times; at most ``MAX_ORDER_STEPS`` items are visited, which bounds the path
a huge finite repeat would make), become straight legs between consecutive points; a loiter item
becomes an orbit around its point (radius param3, param2 for LOITER_TO_ALT; + clockwise,
- counter-clockwise; 0 takes the configured default). LOITER_UNLIM holds the vehicle there;
LOITER_TURNS, LOITER_TIME and LOITER_TO_ALT end by their exit condition
(:mod:`companion.core.loiter`) and the mission goes on. Whether seq 0 is home or flown is the
autopilot's convention (:class:`companion.mavlink.autopilots.MissionRules`): an autopilot
mission is read with its own rules; a mission file, ArduPilot-numbered, with ArduPlane's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config.run_schema import COMPANION_SCHEMA, default
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.loiter import LoiterExit
from companion.core.path import Line, Mission, Orbit, Segment
from companion.mavlink.autopilots import ARDUPLANE_RULES, MissionRules
from companion.mavlink.wire import M, MissionItem

NAV_POINTS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
              M.MAV_CMD_NAV_SPLINE_WAYPOINT}
NAV_LOITERS = {M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS,
               M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_TO_ALT}
MAX_JUMP_UNROLL = 3
MAX_ORDER_STEPS = 100_000
DEFAULT_LOITER_RADIUS_M: float = default(COMPANION_SCHEMA, "default_loiter_radius_m")
# a written .plan's cruiseSpeed (QGroundControl's time estimates): the configured default
PLAN_CRUISE_SPEED_M_S: float = default(COMPANION_SCHEMA, "cruise_airspeed_m_s")
HOME_FRAME = M.MAV_FRAME_GLOBAL
RELATIVE_FRAMES = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


def execution_order(items: Sequence[MissionItem], skip_home: bool = True) -> list[MissionItem]:
    """Navigation items in the order the autopilot flies them, DO_JUMPs unrolled.

    skip_home: seq 0 is home and is not flown (ArduPilot); PX4 flies seq 0 (see
    companion.mavlink.autopilots.MissionRules)."""
    by_seq = {it.seq: it for it in items}
    if not by_seq:
        return []
    seqs = sorted(by_seq)
    start = 1 if skip_home and seqs[0] == 0 else seqs[0]
    jumps_left: dict[int, int] = {}
    out: list[MissionItem] = []
    i = start
    steps = 0
    while i in by_seq and steps < MAX_ORDER_STEPS:
        steps += 1
        it = by_seq[i]
        if it.command == M.MAV_CMD_DO_JUMP:
            if it.seq not in jumps_left:
                repeat = int(it.param2)
                jumps_left[it.seq] = MAX_JUMP_UNROLL if repeat < 0 else repeat
            if jumps_left[it.seq] > 0:
                jumps_left[it.seq] -= 1
                i = int(it.param1)
                continue
        elif it.command in NAV_POINTS or it.command in NAV_LOITERS:
            out.append(it)
            if it.command == M.MAV_CMD_NAV_LOITER_UNLIM:
                break
        i += 1
    return out


@dataclass(frozen=True)
class LocalMission:
    """The path in the local frame; for each segment the mission item it ends at and, for an
    orbit that completes (LOITER_TURNS / TIME / TO_ALT), how it ends (None: held, or a leg)."""

    mission: Mission
    item_seq: tuple[int, ...]
    frame: LocalFrame
    exits: tuple[LoiterExit | None, ...] = ()

    def exit_of(self, index: int) -> LoiterExit | None:
        return self.exits[index] if 0 <= index < len(self.exits) else None


def _loiter_radius(it: MissionItem, default_m: float) -> float:
    """Signed radius: param3 (param2 for LOITER_TO_ALT), + clockwise, 0 the default."""
    r = it.param2 if it.command == M.MAV_CMD_NAV_LOITER_TO_ALT else it.param3
    return r if r != 0 else default_m


def _loiter_exit(it: MissionItem, frame: LocalFrame, rules: MissionRules,
                 next_ne: tuple[float, float] | None) -> LoiterExit | None:
    """The exit condition of a loiter item (None: LOITER_UNLIM holds). Params (MAVLink
    MAV_CMD_NAV_LOITER_*, read alike by AP_Mission and PX4 mavlink_mission.cpp): TURNS p1
    turns; TIME p1 seconds, p2 > 0 heading required; TO_ALT p1 > 0 heading required, the
    item's altitude (relative to home here)."""
    lr = rules.loiter
    if it.command == M.MAV_CMD_NAV_LOITER_TURNS:
        kind, force = "turns", False
    elif it.command == M.MAV_CMD_NAV_LOITER_TIME:
        kind, force = "time", it.param2 > 0
    elif it.command == M.MAV_CMD_NAV_LOITER_TO_ALT:
        kind, force = "alt", it.param1 > 0
    else:
        return None
    alt = it.alt_m if it.frame in RELATIVE_FRAMES else it.alt_m - frame.alt0_m
    tol = lr.exit_heading_tol_rad if (lr.heading_always or force) else 0.0
    return LoiterExit(kind, turns=max(it.param1, 0.0), time_s=max(it.param1, 0.0), alt_m=alt,
                      reach_margin_m=lr.reach_margin_m, alt_tolerance_m=lr.alt_tolerance_m,
                      heading_tol_rad=tol, next_ne=next_ne)


def _next_point(nav: list[MissionItem], k: int, frame: LocalFrame) -> tuple[float, float] | None:
    if k + 1 >= len(nav):
        return None
    nxt = nav[k + 1]
    return frame.to_ned(nxt.lat_deg, nxt.lon_deg, frame.alt0_m)[:2]


def items_to_mission(
    items: Sequence[MissionItem], frame: LocalFrame,
    default_loiter_radius_m: float = DEFAULT_LOITER_RADIUS_M,
    start_ne: tuple[float, float] | None = None, origin: str = "mission",
    rules: MissionRules = ARDUPLANE_RULES,
) -> LocalMission:
    """Items -> the local path as ``rules``' autopilot flies it: its numbering (home item or
    not), loiters that complete followed by a leg from their centre to the next point (the
    autopilots' default, xtrack param4 = 0), LOITER_UNLIM held to the end."""
    nav = execution_order(items, skip_home=rules.home_item)
    if not nav:
        raise InputError(f"{origin}: no navigation items (waypoints or loiters)")
    segs: list[Segment] = []
    seqs: list[int] = []
    exits: list[LoiterExit | None] = []
    prev: tuple[float, float] | None = start_ne
    for k, it in enumerate(nav):
        if it.command == M.MAV_CMD_NAV_TAKEOFF and it.lat_deg == 0.0 and it.lon_deg == 0.0:
            continue  # ArduPlane climbs out along the runway: the item has no position
        n, e, _ = frame.to_ned(it.lat_deg, it.lon_deg, frame.alt0_m)
        if it.command in NAV_LOITERS:
            r = _loiter_radius(it, default_loiter_radius_m)
            radius = abs(r)
            if prev is not None and math.hypot(n - prev[0], e - prev[1]) > radius + 1.0:
                # fly to the circle's edge on the way in, as ArduPilot heads for the loiter point
                d = math.hypot(n - prev[0], e - prev[1])
                segs.append(Line(prev[0], prev[1], n - (n - prev[0]) * radius / d,
                                 e - (e - prev[1]) * radius / d))
                seqs.append(it.seq)
                exits.append(None)
            segs.append(Orbit(n, e, radius, clockwise=r >= 0))
            seqs.append(it.seq)
            ex = _loiter_exit(it, frame, rules, _next_point(nav, k, frame))
            exits.append(ex)
            if ex is None or ex.next_ne is None:
                break  # held (LOITER_UNLIM), or nothing after it
            prev = (n, e)
            continue
        if prev is not None and math.hypot(n - prev[0], e - prev[1]) > 1e-3:
            segs.append(Line(prev[0], prev[1], n, e))
            seqs.append(it.seq)
            exits.append(None)
        prev = (n, e)
    if not segs:
        raise InputError(f"{origin}: the mission needs at least two distinct waypoints or a loiter")
    return LocalMission(Mission(tuple(segs)), tuple(seqs), frame, tuple(exits))


def home_of(items: Sequence[MissionItem]) -> MissionItem | None:
    for it in items:
        if it.seq == 0:
            return it
    return None


# ---- files ---------------------------------------------------------------------------------

def read_mission_file(path: str | Path) -> list[MissionItem]:
    """The items of a QGC WPL 110 or QGroundControl .plan file, home (seq 0) first. Bad input
    raises InputError: one line that starts with the file's name, at most 200 characters where
    it echoes a value of unbounded size."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except (UnicodeDecodeError, IsADirectoryError):
        raise InputError(f"{p}: not a mission file (.plan or QGC WPL 110)") from None
    if text.lstrip().startswith("QGC WPL"):
        return _read_wpl(text, str(p))
    if text.lstrip().startswith("{"):
        return _read_plan(text, str(p))
    raise InputError(f"{p}: not a mission file (.plan JSON or 'QGC WPL 110' text)")


def _read_wpl(text: str, origin: str) -> list[MissionItem]:
    # numbered as in the file; blank lines and '#' comments skipped, as pymavlink's mavwp
    # reader skips them (MAVWPLoader._read_waypoints_v110)
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1)
             if ln.strip() and not ln.startswith("#")]
    head_n, head = lines[0]
    if not head.strip().startswith("QGC WPL 110"):
        raise InputError(f"{origin}: line {head_n}: expected 'QGC WPL 110', got "
                         f"{head.strip()!r}")
    items = []
    for n, ln in lines[1:]:
        f = ln.split("\t") if "\t" in ln else ln.split()
        if len(f) != 12:
            raise InputError(f"{origin}: line {n}: expected 12 fields, found {len(f)}")
        try:
            seq, cur, frame, cmd = (int(x) for x in f[:4])
            p = [float(x) for x in f[4:11]]
            auto = int(float(f[11]))
        except (ValueError, OverflowError):  # OverflowError: int(float("inf"))
            raise InputError(f"{origin}: line {n}: a field is not a number") from None
        if not all(math.isfinite(v) for v in p):
            raise InputError(f"{origin}: line {n}: a field is not finite")
        try:
            frame, cmd = _whole(frame, "frame", 255), _whole(cmd, "command", 65535)
        except ValueError as exc:
            raise InputError(f"{origin}: line {n}: {exc}") from None
        items.append(MissionItem(seq, frame, cmd, cur, auto, p[0], p[1], p[2], p[3], p[4], p[5],
                                 p[6]))
    return items


def _read_plan(text: str, origin: str) -> list[MissionItem]:
    try:
        doc = json.loads(text)
        mission = doc["mission"]
        raw_items = mission["items"]
        home = mission.get("plannedHomePosition")
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InputError(f"{origin}: not a QGroundControl plan ({exc.__class__.__name__}: "
                         f"{str(exc).splitlines()[0]})") from None
    if not isinstance(raw_items, list):
        raise InputError(f"{origin}: mission.items must be a list, found {raw_items!r}"[:200])
    # a null position is an error, never 0 (a 3,671 km leg from Canberra); a missing home
    # reads (0, 0, 0), which the feasibility check refuses by name before anything flies
    home = [0.0, 0.0, 0.0] if home is None and "plannedHomePosition" not in mission else home
    if (not isinstance(home, list) or len(home) != 3
            or not all(_is_finite_number(v) for v in home)):
        raise InputError(f"{origin}: mission.plannedHomePosition must be [lat, lon, alt], "
                         f"found {home!r}")
    items = [MissionItem(0, HOME_FRAME, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                         float(home[0]), float(home[1]), float(home[2]))]
    for k, raw in enumerate(raw_items):
        if not isinstance(raw, dict) or raw.get("type") != "SimpleItem":
            raise InputError(f"{origin}: mission.items[{k}]: only SimpleItem is supported")
        try:
            items.append(_plan_item(raw, len(items)))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{origin}: mission.items[{k}]: {exc}") from None
    return items


def _is_finite_number(v: object) -> bool:
    """A JSON number (not a bool) that is finite: Python's json reads NaN, Infinity, 1e400
    (inf) and 400-digit integers (too large for a float)."""
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _whole(v: object, name: str, hi: int) -> int:
    """A command or frame number: an integer 0..hi (MAVLink's uint16 / uint8), or a float with
    a whole value (QGroundControl's QJsonValue::toInt takes those); ValueError for anything
    else, so that a command of 16.7 is refused rather than flown as 16."""
    if not isinstance(v, (int, float)) or not _is_finite_number(v) or v != int(v) \
            or not 0 <= v <= hi:
        raise ValueError(f"{name} must be a whole number 0-{hi}, found {v!r}")
    return int(v)


def _plan_item(raw: dict[str, Any], seq: int) -> MissionItem:
    """One SimpleItem; null params read 0 (QGroundControl writes NaN as null), except a
    navigation item's position. Raises KeyError, TypeError, ValueError or OverflowError."""
    if len(raw["params"]) != 7:
        raise ValueError("params must hold 7 values")
    command = _whole(raw["command"], "command", 65535)
    if command in NAV_POINTS | NAV_LOITERS and None in raw["params"][4:]:
        raise ValueError("latitude, longitude or altitude is null")
    for v in raw["params"]:  # a string or a bool is no JSON number: float() would take it
        if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool)):
            raise ValueError(f"a parameter is not a number: {v!r}")
    params = [0.0 if v is None else float(v) for v in raw["params"]]
    if not all(math.isfinite(v) for v in params):
        raise ValueError(f"a parameter is not finite: {params}")
    auto = raw.get("autoContinue", True)
    if not isinstance(auto, bool):  # "false" would read as true
        raise ValueError(f"autoContinue must be true or false, found {auto!r}")
    return MissionItem(seq, _whole(raw["frame"], "frame", 255), command, 0, int(auto),
                       *params)


def write_mission_file(path: str | Path, items: Sequence[MissionItem]) -> None:
    p = Path(path)
    if p.suffix == ".plan":
        p.write_text(json.dumps(_plan_doc(items), indent=2) + "\n")
    else:
        rows = ["QGC WPL 110"]
        for it in items:
            vals = [it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.alt_m]
            rows.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command)]
                                  + [repr(float(v)) for v in vals] + [str(it.autocontinue)]))
        p.write_text("\n".join(rows) + "\n")


def _plan_doc(items: Sequence[MissionItem]) -> dict[str, Any]:
    home = home_of(items)
    rest = [it for it in items if it.seq != 0] if home else list(items)
    return {
        "fileType": "Plan", "version": 1, "groundStation": "guidance-companion",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2, "firmwareType": 3, "vehicleType": 1, "cruiseSpeed": PLAN_CRUISE_SPEED_M_S,
            # QGroundControl's own default (offlineEditingHoverSpeed, 5 m/s): multirotor
            # time estimates only
            "hoverSpeed": 5,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m] if home else
            [rest[0].lat_deg, rest[0].lon_deg, 0.0],
            "items": [
                {"type": "SimpleItem", "autoContinue": bool(it.autocontinue),
                 "command": it.command, "doJumpId": k + 1, "frame": it.frame,
                 "params": [it.param1, it.param2, it.param3, it.param4, it.lat_deg,
                            it.lon_deg, it.alt_m]}
                for k, it in enumerate(rest)
            ],
        },
    }


def waypoint(seq: int, lat_deg: float, lon_deg: float, alt_m: float,
             command: int = M.MAV_CMD_NAV_WAYPOINT, param3: float = 0.0) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, command, 0, 1, 0.0, 0.0, param3,
                       0.0, lat_deg, lon_deg, alt_m)
