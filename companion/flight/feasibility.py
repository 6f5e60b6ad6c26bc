"""Can this mission be flown? One check for every way a mission arrives: ``companion run``
(a mission file), ``companion simulate`` and ``[[path]]`` (local paths, through
:func:`companion.config.settings.check_mission_flyable` alone), ``sitl-mock --mission`` and the
missions downloaded from the autopilot (which refuse to engage with a notice instead of
exiting 2).

The items, before any geometry: sequence numbers 0, 1, 2, ... in order (ArduPilot's
numbering, item 0 home); home and every navigation item with a finite latitude in -90..90,
longitude in -180..180 and altitude; no navigation point at (0, 0) (a null read as a number),
except a take-off item, whose position ArduPlane does not use; at least one navigation item
besides home. Then the path: :func:`~companion.config.settings.check_mission_flyable` (leg
length, distance from home, R_min against speed and bank limit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from companion.config.settings import DEFAULT_LIMITS, PathLimits, check_mission_flyable
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.flight.missions import NAV_LOITERS, NAV_POINTS, LocalMission, items_to_mission
from companion.mavlink.autopilots import ARDUPLANE_RULES, MissionRules
from companion.mavlink.wire import M, MissionItem


def _where(it: MissionItem) -> str:
    return "home (item 0)" if it.seq == 0 else f"item {it.seq}"


def _check_position(it: MissionItem, origin: str) -> None:
    lat, lon, alt = it.lat_deg, it.lon_deg, it.alt_m
    if not all(math.isfinite(v) for v in (lat, lon, alt)):
        raise InputError(f"{origin}: {_where(it)}: latitude, longitude or altitude is not a "
                         f"number ({lat}, {lon}, {alt})")
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise InputError(f"{origin}: {_where(it)} at lat {lat:g} lon {lon:g}: outside "
                         "-90..90 / -180..180")
    if lat == 0.0 and lon == 0.0 and it.command != M.MAV_CMD_NAV_TAKEOFF:
        raise InputError(f"{origin}: {_where(it)} at lat 0 lon 0: no position (a null?)")


def check_item_list(items: Sequence[MissionItem], origin: str, home_item: bool = True,
                    check_home: bool = True) -> None:
    """The item-level checks (see the module docstring); one line on the first failure.
    home_item: item 0 is home (ArduPilot, files); PX4's missions have none. check_home: False
    when home comes from elsewhere (HOME_POSITION: an autopilot's item 0 reads 0 / 0 until its
    home is set)."""
    if not items:
        raise InputError(f"{origin}: no navigation items (waypoints or loiters): it is empty")
    for k, it in enumerate(items):
        if it.seq != k:
            raise InputError(f"{origin}: item {k} has seq {it.seq}: sequence numbers must run "
                             "0, 1, 2, ... in order")
    if home_item and check_home:
        _check_position(items[0], origin)
    nav = [it for it in items[1 if home_item else 0:]
           if it.command in NAV_POINTS or it.command in NAV_LOITERS]
    if not nav:
        raise InputError(f"{origin}: no navigation items (waypoints or loiters)"
                         + (": home only" if home_item else ""))
    for it in nav:
        _check_position(it, origin)


def check_items(items: Sequence[MissionItem], origin: str, *, speed_m_s: float,
                bank_limit_rad: float, loiter_radius_m: float,
                limits: PathLimits = DEFAULT_LIMITS, frame: LocalFrame | None = None,
                rules: MissionRules = ARDUPLANE_RULES) -> LocalMission:
    """The path the items make, in ``frame`` (default: home's, item 0), or InputError with
    the reason. speed_m_s, bank_limit_rad: for R_min; rules: the autopilot's numbering and
    loiter rules (companion.mavlink.autopilots)."""
    check_item_list(items, origin, rules.home_item, check_home=frame is None)
    if frame is None:
        home = items[0]
        frame = LocalFrame(home.lat_deg, home.lon_deg, home.alt_m)
    lm = items_to_mission(items, frame, loiter_radius_m, origin=origin, rules=rules)
    check_mission_flyable(lm.mission, speed_m_s, bank_limit_rad, origin, limits)
    return lm


@dataclass(frozen=True, slots=True)
class PathVerdict:
    """mission: the path, or None with notice saying why; gcs: also tell the GCS."""

    mission: LocalMission | None
    notice: str
    gcs: bool = False


def path_from_items(items: Sequence[MissionItem], frame: LocalFrame | None,
                    loiter_radius_m: float, speed_m_s: float, bank_limit_rad: float,
                    what: str, rules: MissionRules = ARDUPLANE_RULES,
                    limits: PathLimits = DEFAULT_LIMITS) -> PathVerdict:
    """For the flight logic: an unflyable mission is announced (and not flown), never fatal.
    frame: anchored on a valid home by the caller (None: not yet)."""
    if not items:
        return PathVerdict(None, f"{what} is empty: nothing to fly")
    if frame is None:  # an autopilot's home not set yet: item 0 may read 0 / 0
        return PathVerdict(None, f"{what}: {len(items)} items; waiting for a valid home to "
                                 "anchor the path")
    try:
        mission = check_items(items, what, speed_m_s=speed_m_s, bank_limit_rad=bank_limit_rad,
                              loiter_radius_m=loiter_radius_m, limits=limits, frame=frame,
                              rules=rules)
    except InputError as exc:
        return PathVerdict(None, f"refusing the path, not engaging: {exc}", gcs=True)
    return PathVerdict(mission, f"{what}: {len(items)} items, "
                                f"{len(mission.mission.segments)} segments")
