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
    start_dist_m    legs: distance from the leg start (m); orbits: distance to the centre
    leg_index       index of the active segment in its mission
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


def line_error(
    leg: Line, north_m: float, east_m: float, v_n_m_s: float, v_e_m_s: float, leg_index: int = 0
) -> PathError:
    """Tracking error against a straight leg.

    ys = (p - P1) x t: identical to the paper's eq. 19, ys = d1 sin(lambda), with d1 the distance
    from P1 and lambda the angle from the leg to the vehicle. A zero-length leg is flown as a
    direct-to-point: the path course is the bearing to its end and ys is 0.
    """
    dn = leg.n2_m - leg.n1_m
    de = leg.e2_m - leg.e1_m
    length = math.hypot(dn, de)
    rn = north_m - leg.n1_m
    re = east_m - leg.e1_m
    vg = math.hypot(v_n_m_s, v_e_m_s)
    if length < _EPS_M:
        tn, te = leg.n2_m - north_m, leg.e2_m - east_m
        dist = math.hypot(tn, te)
        if dist < _EPS_M:
            tn, te, dist = (v_n_m_s, v_e_m_s, vg) if vg > _EPS_M else (1.0, 0.0, 1.0)
        tn /= dist
        te /= dist
        ys = 0.0
        along = 0.0
    else:
        tn = dn / length
        te = de / length
        ys = rn * (-te) + re * tn
        along = rn * tn + re * te
    v_ys = v_n_m_s * (-te) + v_e_m_s * tn
    v_along = v_n_m_s * tn + v_e_m_s * te
    path_course = math.atan2(te, tn)
    course_error = math.atan2(v_ys, v_along) if vg > _EPS_M else 0.0
    return PathError(
        ys, v_ys, path_course, course_error, 0.0, vg, along, math.hypot(rn, re), leg_index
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
    rn = north_m - orbit.centre_n_m
    re = east_m - orbit.centre_e_m
    d = math.hypot(rn, re)
    vg = math.hypot(v_n_m_s, v_e_m_s)
    if d > _EPS_M:
        un, ue = rn / d, re / d
    elif vg > _EPS_M:
        un, ue = v_n_m_s / vg, v_e_m_s / vg
    else:
        un, ue = 1.0, 0.0
    if orbit.clockwise:
        tn, te = -ue, un
        ys = orbit.radius_m - d
        curvature = 1.0 / orbit.radius_m
    else:
        tn, te = ue, -un
        ys = d - orbit.radius_m
        curvature = -1.0 / orbit.radius_m
    v_ys = v_n_m_s * (-te) + v_e_m_s * tn
    v_along = v_n_m_s * tn + v_e_m_s * te
    course_error = math.atan2(v_ys, v_along) if vg > _EPS_M else 0.0
    return PathError(
        ys, v_ys, math.atan2(te, tn), course_error, curvature, vg, 0.0, d, leg_index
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


def track_mission(
    mission: Mission,
    active_index: int,
    north_m: float,
    east_m: float,
    v_n_m_s: float,
    v_e_m_s: float,
) -> PathError:
    """Advance through completed legs from ``active_index`` and return the error against the
    active segment; the new active index is ``PathError.leg_index``."""
    segs = mission.segments
    last = len(segs) - 1
    i = active_index if 0 <= active_index <= last else (0 if active_index < 0 else last)
    seg = segs[i]
    while i < last and type(seg) is Line and leg_complete(seg, north_m, east_m):
        i += 1
        seg = segs[i]
    if isinstance(seg, Line):
        return line_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, i)
    return orbit_error(seg, north_m, east_m, v_n_m_s, v_e_m_s, i)


def min_turn_radius_m(speed_m_s: float, bank_limit_rad: float) -> float:
    """R_min = V^2 / (g tan(phi_max)), the tightest circle flyable at the bank limit."""
    return speed_m_s * speed_m_s / (GRAVITY_M_S2 * math.tan(bank_limit_rad))

