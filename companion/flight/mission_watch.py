"""Knowing when the autopilot's mission or home changed, as the autopilots define it (sans-IO).

Signals (companion.mavlink.autopilots.MissionRules gives each flavour's reading):
- MISSION_CURRENT.total: the item count, home excluded on ArduPilot (GCS_Common.cpp
  send_mission_current), the plain count on PX4; mission_id, the mission's CRC32, where the
  autopilot and the MAVLink dialect carry it (PX4 mavlink_mission.cpp send_mission_current).
  A download is asked for when the signal *changes* or disagrees with the mission held on
  first sight, never again for the same signal: a count that keeps disagreeing (an autopilot
  with another convention) is announced once, not read again every second.
- MISSION_ACK accepted for a mission upload, addressed to whoever uploaded it: a new mission,
  even one with the same count (ArduPilot has no mission_id to tell).
- HOME_POSITION: the local frame is anchored on a valid home only (never lat 0 / lon 0) and
  re-anchored when home moves by more than ``HOME_MOVED_M`` horizontally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.core.geo import LocalFrame
from companion.mavlink import wire
from companion.mavlink.autopilots import MissionRules
from companion.mavlink.wire import M, MissionItem

HOME_MOVED_M = 1.0


def valid_position(lat_deg: float, lon_deg: float) -> bool:
    return (math.isfinite(lat_deg) and math.isfinite(lon_deg) and abs(lat_deg) <= 90.0
            and abs(lon_deg) <= 180.0 and not (lat_deg == 0.0 and lon_deg == 0.0))


@dataclass
class MissionWatch:
    rules: MissionRules
    held_count: int | None = None  # items of the mission held (as downloaded)
    last_signal: tuple[int | None, int | None] | None = None
    home: tuple[float, float, float] | None = None
    disagreements: int = 0
    _warned: set[tuple[int | None, int | None]] = field(default_factory=set)

    def on_items(self, items: tuple[MissionItem, ...]) -> None:
        self.held_count = len(items)

    def on_mission_current(self, rec: wire.MissionCurrent) -> str | None:
        """Why the mission should be read again, or None."""
        implied = self.rules.items_from_total(rec.total)
        signal = (implied, rec.mission_id)
        if self.held_count is None or signal == self.last_signal:
            return None
        first = self.last_signal is None
        prev = self.last_signal
        self.last_signal = signal
        if implied is not None and implied != self.held_count:
            self.disagreements += 1
            return (f"MISSION_CURRENT implies {implied} items, {self.held_count} held")
        if not first and prev is not None and rec.mission_id is not None and (
                prev[1] is not None and prev[1] != rec.mission_id):
            return f"mission id {prev[1]:#x} -> {rec.mission_id:#x}"
        return None

    def on_mission_ack(self, rec: wire.MissionAck) -> str | None:
        if rec.result == M.MAV_MISSION_ACCEPTED and rec.mission_type == M.MAV_MISSION_TYPE_MISSION:
            return f"a mission upload to system {rec.target_system} was accepted"
        return None

    def on_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> bool:
        """A valid home; True when it is new or moved (the frame must be re-anchored)."""
        if not valid_position(lat_deg, lon_deg) or not math.isfinite(alt_m):
            return False
        if self.home is not None:
            if (lat_deg, lon_deg, alt_m) == self.home:
                return False  # the same home again (every HOME_POSITION): no frame to build
            moved = LocalFrame(*self.home).to_ned(lat_deg, lon_deg, alt_m)
            if math.hypot(moved[0], moved[1]) <= HOME_MOVED_M:
                return False  # the path is horizontal: an altitude datum change moves nothing
        self.home = (lat_deg, lon_deg, alt_m)
        return True

    def home_from_items(self, items: tuple[MissionItem, ...] | list[MissionItem]) -> bool:
        """ArduPilot's item 0 is home: a valid one anchors the frame like HOME_POSITION."""
        if not self.rules.home_item or not items or items[0].seq != 0:
            return False
        h = items[0]
        return self.on_home(h.lat_deg, h.lon_deg, h.alt_m)
