"""Can this mission be flown? Items -> the local path, refused with one reason when not."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from companion.config.settings import check_mission_flyable
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.flight.missions import LocalMission, items_to_mission
from companion.mavlink.autopilots import ARDUPLANE_RULES, MissionRules
from companion.mavlink.wire import MissionItem


@dataclass(frozen=True, slots=True)
class PathVerdict:
    """mission: the path, or None with notice saying why; gcs: also tell the GCS."""

    mission: LocalMission | None
    notice: str
    gcs: bool = False


def path_from_items(items: Sequence[MissionItem], frame: LocalFrame | None,
                    loiter_radius_m: float, speed_m_s: float, bank_limit_rad: float,
                    what: str, rules: MissionRules = ARDUPLANE_RULES) -> PathVerdict:
    """rules: the autopilot's numbering and loiter rules (companion.mavlink.autopilots)."""
    if not items:
        return PathVerdict(None, f"{what} is empty: nothing to fly")
    if frame is None:
        return PathVerdict(None, f"{what}: {len(items)} items; waiting for a valid home to "
                                 "anchor the path")
    try:
        mission = items_to_mission(items, frame, loiter_radius_m, origin=what, rules=rules)
    except (InputError, ArithmeticError, ValueError) as exc:  # announced, not fatal
        return PathVerdict(None, f"{what} not flyable: {exc}")
    try:
        check_mission_flyable(mission.mission, speed_m_s, bank_limit_rad, what)
    except InputError as exc:
        return PathVerdict(None, f"refusing the path: {exc}", gcs=True)
    return PathVerdict(mission, f"{what}: {len(items)} items, "
                                f"{len(mission.mission.segments)} segments")
