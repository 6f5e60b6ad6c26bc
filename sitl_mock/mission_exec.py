"""The mock's mission executor: how ArduPlane and PX4 walk their missions, from the mock's own
reading of their sources (it does not use the companion's convention table or path builder,
so that the two are not one assumption; tests/test_conventions.py checks each line cited).

Numbering and counts
- ArduPlane: item 0 is home, never flown; the mission starts at 1 (AP_Mission.h,
  ``AP_MISSION_FIRST_REAL_COMMAND 1``). MISSION_CURRENT.total = number of commands - 1
  (GCS_Common.cpp GCS_MAVLINK::send_mission_current: "exclude home location from the count").
- PX4: no home item; the mission starts at 0. MISSION_CURRENT.total = the count, UINT16_MAX
  when empty (mavlink_mission.cpp MavlinkMissionManager::send_mission_current). PX4 refuses
  MAV_CMD_NAV_LOITER_TURNS at upload (parse_mavlink_mission_item: default case ->
  MAV_MISSION_UNSUPPORTED).

Completion (the active item's "verify")
- WAYPOINT / TAKEOFF / LAND: reached within the acceptance radius or once past the line
  through the waypoint perpendicular to the leg (ArduPlane commands_logic.cpp verify_nav_wp,
  ``past_interval_finish_line``; PX4 within its acceptance radius). LAND is not left in the air.
- LOITER_UNLIM: never (verify_loiter_unlim returns false; PX4 ``case NAV_CMD_LOITER_UNLIMITED:
  return false``).
- LOITER_TURNS (ArduPlane verify_loiter_turns): once on the circle, the angle summed about the
  centre exceeds turns x 360 deg, then the heading lines up with the next waypoint.
- LOITER_TIME: ArduPlane verify_loiter_time: the timer starts when the circle is reached;
  after p1 s, the heading. PX4: the circle is reached within NAV_ACC_RAD + radius; after p1 s
  (time_inside) it is done, with the exit course only when p2 (force_heading) > 0.
- LOITER_TO_ALT: the item's altitude reached on the circle (ArduPlane within 5 m, PX4
  NAV_FW_ALT_RAD 10 m), then the heading (ArduPlane always; PX4 with p1 > 0).
- Heading (ArduPlane verify_loiter_heading -> ModeLoiter::isHeadingLinedUp): the bearing from
  the vehicle's point projected on the circle to the next waypoint within 10 deg of the
  course; PX4 (kCosineExitCourseThreshold): the ground velocity within 5 deg of the vector
  to the next waypoint.
- The leg after a loiter runs from its centre to the next waypoint (xtrack p4 = 0).
- DO_JUMP: p1 target seq, p2 repeat count, -1 for ever.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.geo import LocalFrame
from companion.core.path import Line, Orbit, Segment
from companion.mavlink.wire import UINT16_MAX, M, MissionItem

_LOITERS = (M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS, M.MAV_CMD_NAV_LOITER_TIME,
            M.MAV_CMD_NAV_LOITER_TO_ALT)
_POINTS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
           M.MAV_CMD_NAV_SPLINE_WAYPOINT)


@dataclass(frozen=True)
class MockRules:
    first_seq: int
    circle_margin_m: float  # the circle counts as reached this far outside it
    alt_tol_m: float
    heading_tol_rad: float
    heading_always: bool
    rejects: tuple[int, ...]  # commands refused at upload

    def mission_current_total(self, n_items: int) -> int:
        if self.first_seq == 1:
            return n_items - 1 if n_items > 0 else 0
        return n_items if n_items > 0 else UINT16_MAX


RULES = {
    "arduplane": MockRules(1, 5.0, 5.0, math.radians(10.0), True, ()),
    "px4": MockRules(0, 10.0, 10.0, math.radians(5.0), False, (M.MAV_CMD_NAV_LOITER_TURNS,)),
}


def px4_from_file_numbering(items: tuple[MissionItem, ...]) -> list[MissionItem]:
    """A mission in a file's (ArduPilot) numbering as QGroundControl uploads it to PX4: the
    home item dropped, seqs and DO_JUMP targets shifted down by one."""
    out = []
    for it in items:
        if it.seq == 0:
            continue
        p1 = it.param1 - 1 if it.command == M.MAV_CMD_DO_JUMP else it.param1
        out.append(MissionItem(it.seq - 1, it.frame, it.command, it.current, it.autocontinue,
                               p1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg,
                               it.alt_m))
    return out


class MissionExec:
    """Walks the items in AUTO: the segment to fly now and the current seq."""

    def __init__(self, rules: MockRules, items: list[MissionItem], frame: LocalFrame,
                 loiter_radius_m: float, acceptance_m: float, start_ne: tuple[float, float]):
        self.rules = rules
        self.items = {it.seq: it for it in items}
        self.frame = frame
        self.loiter_radius_m = loiter_radius_m
        self.acceptance_m = acceptance_m
        self.jumps: dict[int, int] = {}
        self.prev_ne = start_ne
        self.seq = rules.first_seq
        self.segment: Segment | None = None
        self.changed = True
        self._loiter_t0: float | None = None
        self._swept = 0.0
        self._last_angle = 0.0
        self._primary = False
        self._start(self._next_nav(self.seq))

    def _ne(self, it: MissionItem) -> tuple[float, float]:
        n, e, _ = self.frame.to_ned(it.lat_deg, it.lon_deg, self.frame.alt0_m)
        return n, e

    def _next_nav(self, seq: int) -> int | None:
        """The first navigation item from seq on, DO_JUMPs followed (AP_Mission get_next_cmd)."""
        for _ in range(10000):
            it = self.items.get(seq)
            if it is None:
                return None
            if it.command == M.MAV_CMD_DO_JUMP:
                left = self.jumps.setdefault(seq, int(it.param2))
                if left != 0:
                    self.jumps[seq] = left - 1 if left > 0 else left
                    seq = int(it.param1)
                    continue
            elif it.command in _POINTS or it.command in _LOITERS:
                return seq
            seq += 1
        return None

    def _start(self, seq: int | None) -> None:
        self.changed = True
        self._loiter_t0, self._swept, self._primary = None, 0.0, False
        if seq is None:
            return  # mission complete: the last segment is kept
        self.seq = seq
        it = self.items[seq]
        n, e = self._ne(it)
        if it.command in _LOITERS:
            r = it.param2 if it.command == M.MAV_CMD_NAV_LOITER_TO_ALT else it.param3
            radius = abs(r) if r != 0 else self.loiter_radius_m
            self.segment = Orbit(n, e, radius, clockwise=r >= 0)
        else:
            self.segment = Line(self.prev_ne[0], self.prev_ne[1], n, e)

    def complete_current(self, here_ne: tuple[float, float]) -> None:
        """The current item is done (a take-off at its altitude): on to the next, the leg from
        where the vehicle is."""
        self.prev_ne = here_ne
        nxt = self._next_nav(self.seq + 1)
        if nxt is not None:
            self._start(nxt)

    def target_alt_m(self, default_m: float) -> float:
        it = self.items.get(self.seq)
        if it is not None and it.command == M.MAV_CMD_NAV_LOITER_TO_ALT:
            return it.alt_m
        return default_m

    def update(self, n: float, e: float, v_n: float, v_e: float, alt_m: float,
               t_s: float) -> Segment | None:
        self.changed = False
        seg = self.segment
        it = self.items.get(self.seq)
        if seg is None or it is None:
            return seg
        done = (self._loiter_done(seg, it, n, e, v_n, v_e, alt_m, t_s)
                if isinstance(seg, Orbit) else self._wp_done(seg, n, e))
        if done and it.command != M.MAV_CMD_NAV_LAND:
            self.prev_ne = self._ne(it)
            nxt = self._next_nav(self.seq + 1)
            if nxt is not None:
                self._start(nxt)
        return self.segment

    def _wp_done(self, seg: Line, n: float, e: float) -> bool:
        if math.hypot(n - seg.n2_m, e - seg.e2_m) <= self.acceptance_m:
            return True
        return (n - seg.n2_m) * (seg.n2_m - seg.n1_m) + (e - seg.e2_m) * (seg.e2_m - seg.e1_m) > 0

    def _loiter_done(self, seg: Orbit, it: MissionItem, n: float, e: float, v_n: float,
                     v_e: float, alt_m: float, t_s: float) -> bool:
        cmd = it.command
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return False
        angle = math.atan2(e - seg.centre_e_m, n - seg.centre_n_m)
        if self._loiter_t0 is None:
            if math.hypot(n - seg.centre_n_m, e - seg.centre_e_m) <= (
                    seg.radius_m + self.rules.circle_margin_m):
                self._loiter_t0, self._last_angle = t_s, angle
            return False
        d = math.atan2(math.sin(angle - self._last_angle), math.cos(angle - self._last_angle))
        self._swept += d if seg.clockwise else -d
        self._last_angle = angle
        if not self._primary:
            if cmd == M.MAV_CMD_NAV_LOITER_TURNS:
                self._primary = self._swept > 2.0 * math.pi * it.param1
            elif cmd == M.MAV_CMD_NAV_LOITER_TIME:
                self._primary = t_s - self._loiter_t0 > it.param1
            else:
                self._primary = abs(alt_m - it.alt_m) <= self.rules.alt_tol_m
            if not self._primary:
                return False
        force = it.param2 > 0 if cmd == M.MAV_CMD_NAV_LOITER_TIME else (
            it.param1 > 0 if cmd == M.MAV_CMD_NAV_LOITER_TO_ALT else False)
        if not (self.rules.heading_always or force):
            return True
        return self._heading_lined_up(seg, n, e, v_n, v_e)

    def _heading_lined_up(self, seg: Orbit, n: float, e: float, v_n: float, v_e: float) -> bool:
        nxt = self._next_nav_peek(self.seq + 1)
        if nxt is None:
            return True
        tn, te = self._ne(self.items[nxt])
        if self.rules.heading_always:  # ArduPlane: from the point projected on the circle
            d = math.hypot(n - seg.centre_n_m, e - seg.centre_e_m) or 1.0
            n = seg.centre_n_m + (n - seg.centre_n_m) * seg.radius_m / d
            e = seg.centre_e_m + (e - seg.centre_e_m) * seg.radius_m / d
        if math.hypot(tn - n, te - e) < 1e-6 or math.hypot(v_n, v_e) < 1e-6:
            return True
        err = math.atan2(te - e, tn - n) - math.atan2(v_e, v_n)
        return abs(math.atan2(math.sin(err), math.cos(err))) <= self.rules.heading_tol_rad

    def _next_nav_peek(self, seq: int) -> int | None:
        saved = dict(self.jumps)
        try:
            return self._next_nav(seq)
        finally:
            self.jumps = saved
