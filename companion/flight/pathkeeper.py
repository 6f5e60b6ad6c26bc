"""The path the companion flies and the local frame it lives in: from the autopilot's mission
(read with the autopilot's own numbering, and read again when it changes, as
:mod:`companion.flight.mission_watch` tells), from a mission file, or from the config's
[[path]] in local NED around ``origin`` (or the first fix's home). The frame of a mission is
anchored only on a valid home (HOME_POSITION, or ArduPilot's item 0; a file's own home),
never at lat 0 / lon 0, and re-anchored when the autopilot's home moves."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

from companion.core.geo import LocalFrame
from companion.flight.config import CompanionConfig
from companion.flight.feasibility import path_from_items
from companion.flight.mission_watch import MissionWatch, valid_position
from companion.flight.missions import LocalMission
from companion.mavlink import wire
from companion.mavlink.autopilots import ARDUPLANE_RULES, MissionRules
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M, MissionItem

Notify = Callable[..., None]  # (text, gcs=True)


# With no home after this long, ask for HOME_POSITION by MAV_CMD_REQUEST_MESSAGE (param1 =
# 242, as MAV_CMD_GET_HOME_POSITION's note in common.xml says), and again at this period: the
# stream may be refused (SET_MESSAGE_INTERVAL) or off, and the frame waits for a home.
HOME_REQUEST_S = 3.0


class PathKeeper:
    def __init__(self, cfg: CompanionConfig, session: MavlinkSession, notify: Notify) -> None:
        self.cfg = cfg
        self.session = session
        self.notify = notify
        self.frame: LocalFrame | None = None
        self.mission: LocalMission | None = None
        self.mission_total: int | None = None  # items in the autopilot's mission
        self.generation = 0  # bumped each time a new path is taken
        self.rules: MissionRules = ARDUPLANE_RULES
        self.watch = MissionWatch(self.rules)
        self._autopilot_items: tuple[MissionItem, ...] | None = None
        self.next_home_request_s = math.inf  # set once the autopilot is known
        self.home_requests = 0
        if cfg.path_source == "mission" and cfg.origin is not None:
            self.frame = LocalFrame(*cfg.origin, model=cfg.geodesy)

    def set_rules(self, rules: MissionRules) -> None:
        """The autopilot's mission conventions, once it is known."""
        self.rules = rules
        self.watch = MissionWatch(rules)

    def on_autopilot(self, now_s: float) -> None:
        self.next_home_request_s = min(self.next_home_request_s, now_s + HOME_REQUEST_S)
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
        self._autopilot_items = items
        self.watch.on_items(items)
        if self.watch.home_from_items(items):
            self._anchor(*self.watch.home)  # type: ignore[misc]
        self.take_items(items, "autopilot mission")

    def _anchor(self, lat: float, lon: float, alt: float) -> None:
        moved = self.frame is not None
        self.frame = LocalFrame(lat, lon, alt, model=self.cfg.geodesy)
        self.notify(f"home {'moved to' if moved else 'at'} {lat:.7f} {lon:.7f}: the local "
                    "frame is anchored there", gcs=False)

    @property
    def waiting_for_home(self) -> bool:
        """The autopilot's mission can be placed only on a home, and none has come."""
        return self.cfg.path_source == "autopilot" and self.frame is None

    def request_home(self, now_s: float) -> None:
        """Timer: ask for HOME_POSITION while waiting for one (see ``HOME_REQUEST_S``)."""
        if not self.waiting_for_home or now_s < self.next_home_request_s:
            return
        if not self.home_requests:
            self.notify("no home from the autopilot yet: asking for HOME_POSITION", gcs=False)
        self.home_requests += 1
        self.session.command(M.MAV_CMD_REQUEST_MESSAGE,
                             (float(M.MAVLINK_MSG_ID_HOME_POSITION),), now_s)
        self.next_home_request_s = now_s + HOME_REQUEST_S

    def on_home(self, rec: wire.HomePosition) -> bool:
        """HOME_POSITION: True when the frame moved (and the path was rebuilt in it)."""
        if not self.watch.on_home(rec.lat_deg, rec.lon_deg, rec.alt_m):
            return False
        if self.cfg.path_source == "items" and self.frame is not None:
            return False  # a mission file is anchored on its own home
        if self.cfg.path_source == "mission" and self.frame is not None:
            return False  # the config's origin
        self._anchor(rec.lat_deg, rec.lon_deg, rec.alt_m)
        if self.cfg.path_source == "autopilot" and self._autopilot_items is not None:
            self.take_items(self._autopilot_items, "autopilot mission")
        elif self.cfg.path_source == "items":
            self.take_items(self.cfg.mission_items, "mission file")
        return True

    def on_mission_ack(self, rec: wire.MissionAck, now_s: float) -> None:
        self._reread(self.watch.on_mission_ack(rec), now_s)

    def _reread(self, why: str | None, now_s: float) -> None:
        if why is None or self.cfg.path_source != "autopilot":
            return
        if not self.session.mission_download_active:
            self.notify(f"the autopilot's mission changed ({why}): reading it again",
                        gcs=False)
            self.session.start_mission_download(now_s)

    def on_download_failed(self, reason: str, now_s: float) -> None:
        self.notify(f"mission download failed: {reason}; retrying", gcs=False)
        self.session.start_mission_download(now_s)

    def take_items(self, items: tuple[MissionItem, ...], what: str) -> None:
        """An autopilot mission is read with the autopilot's rules; a file is
        ArduPilot-numbered (home at 0) and flown with the autopilot's loiter rules."""
        autopilot = what == "autopilot mission"
        if (items and self.frame is None and not autopilot
                and valid_position(items[0].lat_deg, items[0].lon_deg)):
            self.frame = LocalFrame(items[0].lat_deg, items[0].lon_deg, items[0].alt_m,
                                    model=self.cfg.geodesy)
        rules = self.rules if autopilot else replace(self.rules, home_item=True)
        verdict = path_from_items(items, self.frame, self.cfg.default_loiter_radius_m,
                                  self.cfg.cruise_airspeed_m_s, self.cfg.bank.limit_rad, what,
                                  rules, self.cfg.path_limits)
        self.notify(verdict.notice, gcs=verdict.gcs)
        old, self.mission = self.mission, verdict.mission
        if verdict.mission is not None and (old is None or old.mission != verdict.mission.mission):
            self.generation += 1  # the same path again (re-read, re-anchored) keeps the leg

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
            self.frame = LocalFrame(fix.lat_deg, fix.lon_deg, fix.alt_m - fix.relative_alt_m,
                                    model=self.cfg.geodesy)
            self.load_configured()

    def on_mission_current(self, rec: wire.MissionCurrent, now_s: float) -> None:
        self._reread(self.watch.on_mission_current(rec), now_s)
