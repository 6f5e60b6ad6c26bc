"""Is the aircraft flying, and past its take-off? The companion never engages otherwise.

The checks, each where the autopilot gives the data (sources in the docstrings of
:mod:`sitl_mock.ground`):

- EXTENDED_SYS_STATE.landed_state, when the autopilot sends it: IN_AIR only (ON_GROUND,
  TAKEOFF (PX4 during its take-off climb) and LANDING refuse; UNDEFINED is ignored).
- The height above home (GLOBAL_POSITION_INT.relative_alt) at least ``min_height_m``.
- The airspeed at least ``min_airspeed_frac`` of the cruise airspeed: a stall margin (a cruise
  airspeed is typically 1.3-1.5 times the stall speed, so 0.75 of it is above the stall).
- In the mission mode (ArduPlane AUTO, PX4 AUTO_MISSION) with a take-off item first: the
  autopilot's MISSION_CURRENT has moved past that item (the same numbering on both sides: both
  come from the autopilot).
- In a take-off mode (ArduPlane TAKEOFF, PX4 AUTO_TAKEOFF): the climb-out is over (climb rate
  below ``climb_done_m_s``): both modes loiter once at their altitude.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import Enum

from companion.flight.config import EngageConfig
from companion.flight.missions import execution_order
from companion.mavlink.wire import M, MissionCurrent, MissionItem

MISSION_MODES = frozenset({"AUTO", "AUTO_MISSION"})
TAKEOFF_MODES = frozenset({"TAKEOFF", "AUTO_TAKEOFF"})


class GroundReason(Enum):
    LANDED = "on the ground (landed state)"
    TAKING_OFF = "taking off (landed state)"
    LANDING = "landing (landed state)"
    LOW = "below the engage height"
    SLOW = "airspeed below the stall margin"
    TAKEOFF_ITEM = "the take-off item is not done"
    CLIMBING = "still climbing out"


LANDED_REASONS = {M.MAV_LANDED_STATE_ON_GROUND: GroundReason.LANDED,
                  M.MAV_LANDED_STATE_TAKEOFF: GroundReason.TAKING_OFF,
                  M.MAV_LANDED_STATE_LANDING: GroundReason.LANDING}


def takeoff_seq(items: Sequence[MissionItem], home_item: bool = True) -> int | None:
    """The seq of the mission's take-off item, if the first navigation item is one; home_item:
    seq 0 is home, not flown (ArduPilot; PX4 flies seq 0: MissionRules.home_item)."""
    nav = execution_order(items, skip_home=home_item)
    return nav[0].seq if nav and nav[0].command == M.MAV_CMD_NAV_TAKEOFF else None


class AirborneWatch:
    def __init__(self, cfg: EngageConfig) -> None:
        self.cfg = cfg
        self.landed_state: int | None = None  # None: never heard
        self.takeoff_seq: int | None = None
        self.current_seq: int | None = None

    def on_items(self, items: Sequence[MissionItem], home_item: bool = True) -> None:
        self.takeoff_seq = takeoff_seq(items, home_item)

    def on_mission_current(self, rec: MissionCurrent) -> None:
        """The autopilot's current item (MISSION_CURRENT.seq, its own numbering)."""
        self.current_seq = rec.seq

    def on_landed_state(self, landed_state: int) -> None:
        if landed_state != M.MAV_LANDED_STATE_UNDEFINED:
            self.landed_state = landed_state

    def on_ground(self) -> bool:
        """The autopilot says it is on the ground (touchdown stops commanding at once)."""
        return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    def why_not(self, height_m: float, airspeed_m_s: float, climb_m_s: float,
                cruise_airspeed_m_s: float, mode_name: str) -> GroundReason | None:
        """The first reason the aircraft is not (yet) flying its mission, or None. Heights in
        m above home, speeds in m/s; non-finite values fail every check."""
        cfg = self.cfg
        reason = LANDED_REASONS.get(self.landed_state) if self.landed_state else None
        if reason is not None:
            return reason
        if not height_m >= cfg.min_height_m:
            return GroundReason.LOW
        if not airspeed_m_s >= cfg.min_airspeed_frac * cruise_airspeed_m_s:
            return GroundReason.SLOW
        if mode_name in MISSION_MODES and self.takeoff_seq is not None and not (
                self.current_seq is not None and self.current_seq > self.takeoff_seq):
            return GroundReason.TAKEOFF_ITEM
        if mode_name in TAKEOFF_MODES and not (math.isfinite(climb_m_s)
                                               and climb_m_s < cfg.climb_done_m_s):
            return GroundReason.CLIMBING
        return None
