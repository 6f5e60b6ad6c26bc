"""When a loiter ends (pure): the exit conditions of LOITER_TURNS, LOITER_TIME and LOITER_TO_ALT.

Both autopilots complete these items and continue the mission; only LOITER_UNLIM holds. The
rule (ArduPlane commands_logic.cpp verify_loiter_turns / verify_loiter_time /
verify_loiter_to_alt then verify_loiter_heading; PX4 mission_block.cpp
is_mission_item_reached_or_completed) is:

1. the circle is reached: the distance to the centre is at most radius + ``reach_margin_m``
   (and, for LOITER_TO_ALT, the target altitude within ``alt_tolerance_m``);
2. the primary goal: ``turns`` full turns swept around the centre since then (the angle of the
   vehicle about the centre, unwrapped, as ArduPlane's ``loiter.sum_cd``), or ``time_s``
   seconds since then, or the altitude reached (a LOITER_TO_ALT);
3. if ``heading_tol_rad`` > 0 and a next waypoint is given: the course within that of the
   bearing from the vehicle to the next waypoint (ArduPlane always; PX4 with force_heading).

Angles in radians, positions local NED metres, altitudes metres (any datum, the same for
both), time in seconds (an argument: nothing here reads a clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class LoiterExit:
    """How one orbit ends. kind: "turns" | "time" | "alt"; next_ne: the next waypoint (local
    NED), or None when the loiter is the mission's last navigation item."""

    kind: str
    turns: float = 0.0
    time_s: float = 0.0
    alt_m: float = 0.0
    reach_margin_m: float = 5.0
    alt_tolerance_m: float = 5.0
    heading_tol_rad: float = 0.0
    next_ne: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class LoiterProgress:
    """reached_t_s: when the circle was reached (None: not yet); swept_rad: angle turned about
    the centre since then, + in the orbit's direction; last_angle_rad: the vehicle's angle
    about the centre at the last update; primary_done: the turns/time/altitude goal is met."""

    reached_t_s: float | None = None
    swept_rad: float = 0.0
    last_angle_rad: float | None = None
    primary_done: bool = False


def _wrap_pi(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _lined_up(rule: LoiterExit, north_m: float, east_m: float, v_n_m_s: float,
              v_e_m_s: float) -> bool:
    if rule.heading_tol_rad <= 0.0 or rule.next_ne is None:
        return True
    dn, de = rule.next_ne[0] - north_m, rule.next_ne[1] - east_m
    if math.hypot(dn, de) < 1e-6 or math.hypot(v_n_m_s, v_e_m_s) < 1e-6:
        return True
    err = _wrap_pi(math.atan2(v_e_m_s, v_n_m_s) - math.atan2(de, dn))
    return abs(err) <= rule.heading_tol_rad


def loiter_step(
    rule: LoiterExit, prog: LoiterProgress, centre_n_m: float, centre_e_m: float,
    radius_m: float, clockwise: bool, north_m: float, east_m: float, v_n_m_s: float,
    v_e_m_s: float, alt_m: float, t_s: float,
) -> tuple[LoiterProgress, bool]:
    """One update: the new progress, and whether the loiter is complete."""
    angle = math.atan2(east_m - centre_e_m, north_m - centre_n_m)
    dist = math.hypot(north_m - centre_n_m, east_m - centre_e_m)
    reached_t, swept, done = prog.reached_t_s, prog.swept_rad, prog.primary_done
    if reached_t is None:
        at_alt = rule.kind != "alt" or abs(alt_m - rule.alt_m) <= rule.alt_tolerance_m
        if dist <= radius_m + rule.reach_margin_m and (rule.kind == "alt" or at_alt):
            reached_t = t_s
        return LoiterProgress(reached_t, 0.0, angle, False), False
    if prog.last_angle_rad is not None:
        d = _wrap_pi(angle - prog.last_angle_rad)
        swept += d if clockwise else -d  # clockwise seen from above: the angle from north grows
    if not done:
        if rule.kind == "turns":
            done = swept >= 2.0 * math.pi * rule.turns
        elif rule.kind == "time":
            done = t_s - reached_t >= rule.time_s
        else:
            done = abs(alt_m - rule.alt_m) <= rule.alt_tolerance_m
    complete = done and _lined_up(rule, north_m, east_m, v_n_m_s, v_e_m_s)
    return LoiterProgress(reached_t, swept, angle, done), complete
