"""Path geometry (pure): straight legs, orbits and missions, and the tracking error against them.

Sign convention (the one used everywhere in this product)
---------------------------------------------------------
``ys_m`` is the signed cross-track error, **positive when the vehicle is to the right of the
path, looking along the direction of travel** (the aviation habit). ``v_ys_m_s`` is its rate,
``V_g sin(chi - chi_path)``. Lateral accelerations and bank angles are positive to the right.
Curvature is positive for a path turning right (a clockwise orbit seen from above).

On a counter-clockwise orbit this gives ``ys = d - R`` (positive outside), exactly the paper's
eq. 20; on a clockwise orbit ``ys = R - d``.

Note that ArduPilot's ``NAV_CONTROLLER_OUTPUT.xtrack_error`` is positive to the *left* on legs
(``A_air % AB`` in AP_L1_Control) and ``d - R`` on loiters: see ``companion.app.replay``.

Frames: positions in local NED metres (north_m, east_m); courses in radians from north,
clockwise positive, in (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from companion.core.units import GRAVITY_M_S2
from companion.core.xp import SCALAR, Ops

_EPS_M = 1e-6


@dataclass(frozen=True, slots=True)
class Line:
    """A straight leg from (n1, e1) to (n2, e2), NED metres."""

    n1_m: float
    e1_m: float
    n2_m: float
    e2_m: float
    acceptance_radius_m: float = 0.0

    @property
    def length_m(self) -> float:
        return math.hypot(self.n2_m - self.n1_m, self.e2_m - self.e1_m)


@dataclass(frozen=True, slots=True)
class Orbit:
    """A circle around (centre_n_m, centre_e_m); ``clockwise`` seen from above (NED, N up)."""

    centre_n_m: float
    centre_e_m: float
    radius_m: float
    clockwise: bool = True

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            raise ValueError(f"orbit radius must be > 0 m, not {self.radius_m}")


Segment = Line | Orbit


class PathError(NamedTuple):
    """The tracking state of a vehicle against one segment.

    ys_m            cross-track error, + right of the path (m)
    v_ys_m_s        rate of ys_m (m/s)
    path_course_rad course of the path at the closest point (rad from north)
    course_error_rad vehicle course minus path course, wrapped (rad)
    curvature_1_m   signed path curvature, + turning right (1/m); 0 on legs
    ground_speed_m_s vehicle ground speed (m/s)
    along_track_m   legs: distance along the leg from its start (m); orbits: 0
    start_dist_m    legs: distance from the leg start (m); orbits (and turn arcs): distance to
                    the centre
    leg_index       index of the active segment in its mission
    wind_n_m_s, wind_e_m_s  the wind estimate (blowing toward, NED m/s) the laws may use: the
                    air velocity is the ground velocity minus it (0: still air assumed)
    """

    ys_m: float
    v_ys_m_s: float
    path_course_rad: float
    course_error_rad: float
    curvature_1_m: float
    ground_speed_m_s: float
    along_track_m: float
    start_dist_m: float
    leg_index: int
    wind_n_m_s: float = 0.0
    wind_e_m_s: float = 0.0


def line_error(
    leg: Line, north_m: float, east_m: float, v_n_m_s: float, v_e_m_s: float, leg_index: int = 0
) -> PathError:
    """Tracking error against a straight leg.

    ys = (p - P1) x t: identical to the paper's eq. 19, ys = d1 sin(lambda), with d1 the distance
    from P1 and lambda the angle from the leg to the vehicle. A zero-length leg is flown as a
    direct-to-point: the path course is the bearing to its end and ys is 0.
    """
    return line_error_at(leg.n1_m, leg.e1_m, leg.n2_m, leg.e2_m, north_m, east_m, v_n_m_s,
                         v_e_m_s, leg_index)


def line_error_at(n1_m, e1_m, n2_m, e2_m, north_m, east_m, v_n_m_s, v_e_m_s,
                  leg_index=0, xp: Ops = SCALAR) -> PathError:
    """:func:`line_error` of the leg (n1, e1) -> (n2, e2), on floats or arrays (``xp``)."""
    dn = n2_m - n1_m
    de = e2_m - e1_m
    length = xp.hypot(dn, de)
    rn = north_m - n1_m
    re = east_m - e1_m
    vg = xp.hypot(v_n_m_s, v_e_m_s)
    point = length < _EPS_M
    moving = vg > _EPS_M
    if xp.any(point):
        # a zero-length leg: the bearing to its end (along the velocity, or north, when there)
        pn, pe = n2_m - north_m, e2_m - east_m
        dist = xp.hypot(pn, pe)
        at = dist < _EPS_M
        pn = xp.where(at, xp.where(moving, v_n_m_s, 1.0), pn)
        pe = xp.where(at, xp.where(moving, v_e_m_s, 0.0), pe)
        dist = xp.where(at, xp.where(moving, vg, 1.0), dist)
        safe = xp.where(point, 1.0, length)
        tn = xp.where(point, pn / dist, dn / safe)
        te = xp.where(point, pe / dist, de / safe)
        ys = xp.where(point, 0.0, rn * (-te) + re * tn)
        along = xp.where(point, 0.0, rn * tn + re * te)
    else:  # the same, every leg with a length
        tn, te = dn / length, de / length
        ys, along = rn * (-te) + re * tn, rn * tn + re * te
    v_ys = v_n_m_s * (-te) + v_e_m_s * tn
    v_along = v_n_m_s * tn + v_e_m_s * te
    path_course = xp.atan2(te, tn)
    course_error = xp.where(moving, xp.atan2(v_ys, v_along), 0.0)
    return PathError(
        ys, v_ys, path_course, course_error, 0.0, vg, along, xp.hypot(rn, re), leg_index
    )


def orbit_error(
    orbit: Orbit, north_m: float, east_m: float, v_n_m_s: float, v_e_m_s: float, leg_index: int = 0
) -> PathError:
    """Tracking error against an orbit (paper eq. 20-22).

    d is the distance to the centre; ys = d - R on a counter-clockwise orbit, R - d on a
    clockwise one (+ right of the path, see the module docstring). The path course is the
    tangent at the closest point, which is the paper's chi_d of eq. 21; V_ys = V_g sin(chi -
    chi_d) as in eq. 22, signed to match ys. At the exact centre the radial direction is taken
    from the velocity (from north if the vehicle is also still), as ArduPilot's loiter does.
    """
    return orbit_error_at(orbit.centre_n_m, orbit.centre_e_m, orbit.radius_m, orbit.clockwise,
                          north_m, east_m, v_n_m_s, v_e_m_s, leg_index)


def orbit_error_at(centre_n_m, centre_e_m, radius_m, clockwise, north_m, east_m, v_n_m_s,
                   v_e_m_s, leg_index=0, xp: Ops = SCALAR) -> PathError:
    """:func:`orbit_error` of the circle (centre, radius, clockwise), on floats or arrays."""
    rn = north_m - centre_n_m
    re = east_m - centre_e_m
    d = xp.hypot(rn, re)
    vg = xp.hypot(v_n_m_s, v_e_m_s)
    off = d > _EPS_M
    moving = vg > _EPS_M
    if xp.all(off):  # the same as below, no vehicle at a centre
        un, ue = rn / d, re / d
    else:
        d_s = xp.where(off, d, 1.0)
        vg_s = xp.where(moving, vg, 1.0)
        un = xp.where(off, rn / d_s, xp.where(moving, v_n_m_s / vg_s, 1.0))
        ue = xp.where(off, re / d_s, xp.where(moving, v_e_m_s / vg_s, 0.0))
    tn = xp.where(clockwise, -ue, ue)
    te = xp.where(clockwise, un, -un)
    ys = xp.where(clockwise, radius_m - d, d - radius_m)
    curvature = xp.where(clockwise, 1.0 / radius_m, -1.0 / radius_m)
    v_ys = v_n_m_s * (-te) + v_e_m_s * tn
    v_along = v_n_m_s * tn + v_e_m_s * te
    course_error = xp.where(moving, xp.atan2(v_ys, v_along), 0.0)
    return PathError(
        ys, v_ys, xp.atan2(te, tn), course_error, curvature, vg, 0.0, d, leg_index
    )


def segment_error(
    seg: Segment, north_m: float, east_m: float, v_n_m_s: float, v_e_m_s: float, leg_index: int = 0
) -> PathError:
    if isinstance(seg, Line):
        return line_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, leg_index)
    return orbit_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, leg_index)


@dataclass(frozen=True, slots=True)
class Mission:
    """An ordered list of legs and orbits. An orbit is held until the mission is replaced; the
    last leg, once passed, is followed on along its extension."""

    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a mission needs at least one leg or orbit")


def leg_complete(leg: Line, north_m: float, east_m: float) -> bool:
    """A leg is done when the vehicle passes the plane through its end, perpendicular to the leg,
    or comes within the leg's acceptance radius (when that is > 0) of the end waypoint."""
    if leg.acceptance_radius_m > 0.0 and (
        math.hypot(north_m - leg.n2_m, east_m - leg.e2_m) <= leg.acceptance_radius_m
    ):
        return True
    dn = leg.n2_m - leg.n1_m
    de = leg.e2_m - leg.e1_m
    return (north_m - leg.n2_m) * dn + (east_m - leg.e2_m) * de >= 0.0


class Corner(NamedTuple):
    """The turn from one leg onto the next at their shared waypoint.

    angle_rad: signed turn, + right (clockwise), in (-pi, pi); tangent_m: distance from the
    waypoint to where the fillet arc meets each leg; radius_m: the arc's radius (the one asked
    for, or smaller where a leg is too short to hold the tangent points: then
    tangent_m = half the shorter leg); centre_n_m, centre_e_m: the arc's centre; bis_n, bis_e:
    the bisector direction (t_a + t_b, not normalised) whose plane through the waypoint ends
    the first leg.
    """

    angle_rad: float
    tangent_m: float
    radius_m: float
    centre_n_m: float
    centre_e_m: float
    bis_n: float
    bis_e: float


_MIN_TURN_RAD = math.radians(1.0)
_MAX_TURN_RAD = math.radians(175.0)


def corner(a: Line, b: Line, fillet_radius_m: float) -> Corner | None:
    """The corner from leg ``a`` onto leg ``b`` (None when they do not share the waypoint,
    either is shorter than a metre, or the turn is under 1 deg). The fillet is the circle of
    ``fillet_radius_m`` tangent to both legs (Dubins' arc between two straight segments); its
    tangent distance is R tan(|angle|/2), capped at half of either leg so that the arcs of
    consecutive corners never overlap. Turns beyond 175 deg are filleted as 175 deg."""
    la, lb = a.length_m, b.length_m
    if la < 1.0 or lb < 1.0 or math.hypot(a.n2_m - b.n1_m, a.e2_m - b.e1_m) > 1e-3:
        return None
    tan_, tae = (a.n2_m - a.n1_m) / la, (a.e2_m - a.e1_m) / la
    tbn, tbe = (b.n2_m - b.n1_m) / lb, (b.e2_m - b.e1_m) / lb
    ang = math.atan2(tan_ * tbe - tae * tbn, tan_ * tbn + tae * tbe)
    mag = abs(ang)
    if mag < _MIN_TURN_RAD:
        return None
    half_tan = math.tan(0.5 * min(mag, _MAX_TURN_RAD))
    d = min(fillet_radius_m * half_tan, 0.5 * la, 0.5 * lb)
    r = d / half_tan
    side = 1.0 if ang > 0.0 else -1.0  # centre to the right of leg a for a right turn
    t1n, t1e = a.n2_m - d * tan_, a.e2_m - d * tae
    return Corner(ang, d, r, t1n - side * r * tae, t1e + side * r * tan_, tan_ + tbn, tae + tbe)


def _past_corner(c: Corner, leg: Line, north_m: float, east_m: float) -> bool:
    return (north_m - leg.n2_m) * c.bis_n + (east_m - leg.e2_m) * c.bis_e >= 0.0


def _arc_error(c: Corner, north_m: float, east_m: float, v_n_m_s: float, v_e_m_s: float,
               leg_index: int) -> PathError:
    arc = Orbit(c.centre_n_m, c.centre_e_m, c.radius_m, clockwise=c.angle_rad > 0.0)
    return orbit_error(arc, north_m, east_m, v_n_m_s, v_e_m_s, leg_index)


def _corner_at(segs: tuple[Segment, ...], i: int, fillet_radius_m: float) -> Corner | None:
    """The corner at the end of segment i, if it and segment i+1 are legs."""
    if i + 1 >= len(segs):
        return None
    a, b = segs[i], segs[i + 1]
    if type(a) is not Line or type(b) is not Line:
        return None
    return corner(a, b, fillet_radius_m)


def _leg_done(segs: tuple[Segment, ...], i: int, north_m: float, east_m: float,
              fillet_radius_m: float, switch_distance_m: float) -> bool:
    leg = segs[i]
    assert type(leg) is Line
    if fillet_radius_m > 0.0:
        c = _corner_at(segs, i, fillet_radius_m)
        if c is not None:
            return _past_corner(c, leg, north_m, east_m) or (
                leg.acceptance_radius_m > 0.0
                and math.hypot(north_m - leg.n2_m, east_m - leg.e2_m) <= leg.acceptance_radius_m)
    if switch_distance_m > 0.0:
        c = _corner_at(segs, i, 0.0)
        if c is not None:
            # ArduPlane verify_nav_wp: within AP_L1_Control::turn_distance(wp_radius, angle),
            # the 90-deg distance scaled by the turn angle up to 90 deg
            dist = switch_distance_m * min(abs(c.angle_rad), _HALF_PI_PATH) / _HALF_PI_PATH
            if math.hypot(north_m - leg.n2_m, east_m - leg.e2_m) <= dist:
                return True
    return leg_complete(leg, north_m, east_m)


_HALF_PI_PATH = 0.5 * math.pi


def track_mission(
    mission: Mission,
    active_index: int,
    north_m: float,
    east_m: float,
    v_n_m_s: float,
    v_e_m_s: float,
    fillet_radius_m: float = 0.0,
    switch_distance_m: float = 0.0,
) -> PathError:
    """Advance through completed legs from ``active_index`` and return the error against the
    active segment; the new active index is ``PathError.leg_index``.

    Turn anticipation (0: none, legs switch at the plane through their end):
    fillet_radius_m > 0   the path turns from leg to leg along the fillet arc of
                          :func:`corner`; the error is measured against the arc between its
                          tangent points (an orbit-like error, with the arc's curvature), and
                          the leg switches at the corner's bisector. The arc's curvature is
                          reported TURN_LEAD_S of ground speed before its first tangent point
                          (SHRUNK_TURN_LEAD_S for an arc shrunk below the fillet radius) and
                          dropped TURN_LEAD_S before its last.
    switch_distance_m > 0 ArduPilot's: the next leg becomes active within the turn distance
                          (the 90-deg value, scaled by the turn angle below 90 deg) of the
                          waypoint; the error is against the legs themselves.
    """
    segs = mission.segments
    last = len(segs) - 1
    i = active_index if 0 <= active_index <= last else (0 if active_index < 0 else last)
    seg = segs[i]
    while i < last and type(seg) is Line and _leg_done(
            segs, i, north_m, east_m, fillet_radius_m, switch_distance_m):
        i += 1
        seg = segs[i]
    if not isinstance(seg, Line):
        return orbit_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, i)
    err = line_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, i)
    if fillet_radius_m > 0.0:
        lead = err.ground_speed_m_s * TURN_LEAD_S
        along = err.along_track_m
        end = _corner_at(segs, i, fillet_radius_m)
        # an arc shrunk below the fillet radius (legs too short) needs more than the bank
        # limit: its curvature comes in earlier, for the bank's whole swing to the limit
        lead_in = lead if end is None or end.radius_m >= fillet_radius_m - 1e-6 else (
            err.ground_speed_m_s * SHRUNK_TURN_LEAD_S)
        if end is not None and along >= seg.length_m - end.tangent_m - lead_in:
            if along >= seg.length_m - end.tangent_m:
                return _arc_error(end, north_m, east_m, v_n_m_s, v_e_m_s, i)
            return err._replace(curvature_1_m=_arc_curvature(end))
        begin = _corner_at(segs, i - 1, fillet_radius_m) if i > 0 else None
        if begin is not None and along <= begin.tangent_m:
            arc = _arc_error(begin, north_m, east_m, v_n_m_s, v_e_m_s, i)
            return arc._replace(curvature_1_m=0.0) if along > begin.tangent_m - lead else arc
    return err


TURN_LEAD_S = 0.6
"""How far ahead (in seconds of ground speed) the arc's curvature is reported on entry and
dropped on exit, so that a law's curvature feed-forward has its bank in place at the tangent
point: about the roll lag (0.3 s) plus half the time the bank slew (60 deg/s) needs for a
30 deg turn bank."""
SHRUNK_TURN_LEAD_S = 0.9
"""TURN_LEAD_S for an arc shrunk below the fillet radius, which needs more than the bank
limit: the roll lag (0.3 s) plus the bank slew's whole swing from level to a 35 deg limit at
60 deg/s (0.58 s), rounded up to 0.9 s."""


def _arc_curvature(c: Corner) -> float:
    return (1.0 if c.angle_rad > 0.0 else -1.0) / c.radius_m


def fillet_radius_m(airspeed_m_s: float, wind_m_s: float, bank_limit_rad: float,
                    margin: float = 0.8) -> float:
    """The turn radius a mission's fillets use: (V_a + W)^2 / (margin g tan(phi_max)), the
    tightest circle flyable downwind (ground speed V_a + W, no crab there) with ``margin`` of
    the bank limit's acceleration, leaving the rest to the feedback."""
    v = airspeed_m_s + max(wind_m_s, 0.0)
    return v * v / (margin * GRAVITY_M_S2 * math.tan(bank_limit_rad))


def min_turn_radius_m(speed_m_s: float, bank_limit_rad: float) -> float:
    """R_min = V^2 / (g tan(phi_max)), the tightest circle flyable at the bank limit."""
    return speed_m_s * speed_m_s / (GRAVITY_M_S2 * math.tan(bank_limit_rad))



class Infeasible(NamedTuple):
    """A part of the mission the vehicle cannot fly as drawn: segment index (-1: all of it)
    and the reason, with the numbers (one line, for an operator)."""

    segment: int
    reason: str


def orbit_bank_need_rad(radius_m: float, airspeed_m_s: float, wind_m_s: float) -> float:
    """The largest bank an orbit needs: at its downwind point the ground speed is V_a + W and
    the crab is zero, so tan(phi) = (V_a + W)^2 / (g R) (from a_ground = g tan(phi) cos(crab)
    with the ground track's curvature 1/R)."""
    v = airspeed_m_s + wind_m_s
    return math.atan(v * v / (GRAVITY_M_S2 * radius_m))


def mission_feasibility(mission: Mission, airspeed_m_s: float, wind_m_s: float,
                        bank_limit_rad: float, fillet_m: float = 0.0) -> tuple[Infeasible, ...]:
    """What cannot be flown at this airspeed in this (steady) wind within the bank limit:
    wind at or above the airspeed (no ground track can be held against it), orbits whose
    downwind side needs more than the bank limit (:func:`orbit_bank_need_rad`), and turns
    whose fillet had to shrink below ``fillet_m`` because a leg is too short, when the
    smaller arc needs more than the limit. Pure; the caller announces the result."""
    out: list[Infeasible] = []
    lim = math.degrees(bank_limit_rad)
    if wind_m_s >= airspeed_m_s:
        out.append(Infeasible(-1, f"wind {wind_m_s:.1f} m/s is not below the airspeed "
                                  f"{airspeed_m_s:.1f} m/s: no track can be held upwind"))
    segs = mission.segments
    for i, seg in enumerate(segs):
        if isinstance(seg, Orbit):
            need = math.degrees(orbit_bank_need_rad(seg.radius_m, airspeed_m_s, wind_m_s))
            if need > lim:
                out.append(Infeasible(i, f"orbit R {seg.radius_m:.0f} m needs {need:.0f} deg "
                                         f"of bank downwind (limit {lim:.0f} deg) at "
                                         f"{airspeed_m_s:.1f} m/s in {wind_m_s:.1f} m/s wind"))
        elif fillet_m > 0.0:
            c = _corner_at(segs, i, fillet_m)
            if c is not None and c.radius_m < fillet_m - 1e-6:
                need = math.degrees(orbit_bank_need_rad(c.radius_m, airspeed_m_s, wind_m_s))
                if need > lim:
                    out.append(Infeasible(i, f"turn of {math.degrees(c.angle_rad):+.0f} deg "
                                             f"after leg {i}: legs too short for a "
                                             f"{fillet_m:.0f} m arc; the {c.radius_m:.0f} m "
                                             f"arc needs {need:.0f} deg of bank (limit "
                                             f"{lim:.0f} deg)"))
    return tuple(out)
