"""The path the companion flies and the local frame it lives in: from the autopilot's mission
(downloaded again when MISSION_CURRENT shows another item count), from a mission file, or
from the config's [[path]] in local NED around ``origin`` (or the first fix's home)."""

from __future__ import annotations

import math
from collections.abc import Callable

from companion.core.geo import LocalFrame
from companion.flight.config import CompanionConfig
from companion.flight.feasibility import path_from_items
from companion.flight.missions import LocalMission
from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import MissionItem

Notify = Callable[..., None]  # (text, gcs=True)


class PathKeeper:
    def __init__(self, cfg: CompanionConfig, session: MavlinkSession, notify: Notify) -> None:
        self.cfg = cfg
        self.session = session
        self.notify = notify
        self.frame: LocalFrame | None = None
        self.mission: LocalMission | None = None
        self.mission_total: int | None = None  # items in the autopilot's mission
        self.generation = 0  # bumped each time a new path is taken
        if cfg.path_source == "mission" and cfg.origin is not None:
            self.frame = LocalFrame(*cfg.origin)

    def on_autopilot(self, now_s: float) -> None:
        if self.cfg.path_source == "autopilot":
            self.session.start_mission_download(now_s)
        else:
            self.load_configured()

    def load_configured(self) -> None:
        if self.cfg.path_source == "items":
            self.take_items(self.cfg.mission_items, "mission file")
        elif self.cfg.path_source == "mission" and self.frame is not None:
            self.mission = LocalMission(self.cfg.local_mission, (), self.frame)
            self.generation += 1
            self.notify("path from the config", gcs=False)

    def on_downloaded(self, items: tuple[MissionItem, ...]) -> None:
        self.mission_total = len(items)
        self.take_items(items, "autopilot mission")

    def on_download_failed(self, reason: str, now_s: float) -> None:
        self.notify(f"mission download failed: {reason}; retrying", gcs=False)
        self.session.start_mission_download(now_s)

    def take_items(self, items: tuple[MissionItem, ...], what: str) -> None:
        if items and self.frame is None:
            self.frame = LocalFrame(items[0].lat_deg, items[0].lon_deg, items[0].alt_m)
        verdict = path_from_items(items, self.frame, self.cfg.default_loiter_radius_m,
                                  self.cfg.cruise_airspeed_m_s, self.cfg.bank.limit_rad, what)
        self.notify(verdict.notice, gcs=verdict.gcs)
        self.mission = verdict.mission
        if verdict.mission is not None:
            self.generation += 1

    def ne_of(self, fix: wire.GlobalPosition) -> tuple[float, float] | None:
        """The fix in the local frame (north, east, m), None without a frame or position."""
        if self.frame is None or not all(
                math.isfinite(v) for v in (fix.lat_deg, fix.lon_deg, fix.alt_m)):
            return None
        n, e, _ = self.frame.to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)
        return n, e

    def on_first_fix(self, fix: wire.GlobalPosition) -> None:
        """A config path without an origin is anchored at the first fix's home."""
        if self.frame is None and self.cfg.path_source == "mission":
            self.frame = LocalFrame(fix.lat_deg, fix.lon_deg, fix.alt_m - fix.relative_alt_m)
            self.load_configured()

    def on_mission_current(self, rec: wire.MissionCurrent, now_s: float) -> None:
        if (self.cfg.path_source == "autopilot" and rec.total is not None
                and self.mission_total is not None and rec.total != self.mission_total
                and not self.session.mission_download_active):
            self.notify(f"the autopilot's mission changed ({self.mission_total} -> "
                        f"{rec.total} items): reading it again", gcs=False)
            self.mission_total = rec.total
            self.session.start_mission_download(now_s)
