"""The companion's flight logic (sans-IO): session events and the time in, setpoints and
commands out through the session, announcements in ``notices``.

It flies only while the autopilot is in its guided mode (ArduPlane GUIDED, PX4 OFFBOARD), is
armed, the link is up and the last position fix is younger than ``stale_after_s``; it stops at
once when any of these goes and resumes when they return. With ``engage`` it asks for the guided
mode itself, once: PX4 after the setpoint stream has run for ``prestream_s``, as PX4 requires.
It does not take the vehicle back from a pilot who left the guided mode.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

from companion.config.settings import check_mission_flyable
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.guidance import BankLimits, GuidanceResult, guidance_update
from companion.core.hold import HoldGains, altitude_airspeed_hold
from companion.core.laws import Law, LqrLaw
from companion.flight import autopilot_params
from companion.flight.missions import LocalMission, items_to_mission
from companion.flight.trace import TraceBuffer
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour
from companion.mavlink.session import (
    AutopilotFound,
    CommandAcked,
    CommandTimedOut,
    Event,
    HeartbeatReceived,
    LinkLost,
    LinkRestored,
    MavlinkSession,
    MissionDownloaded,
    MissionDownloadFailed,
    ParamsRead,
    StatusText,
    TelemetryUpdated,
)
from companion.mavlink.wire import M, MissionItem

DEFAULT_TELEMETRY_HZ = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}


@dataclass(frozen=True)
class CompanionConfig:
    law: Law = field(default_factory=LqrLaw)
    bank: BankLimits = field(default_factory=BankLimits)
    setpoint_rate_hz: float = 25.0
    stale_after_s: float = 0.5
    telemetry_hz: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_TELEMETRY_HZ))
    path_source: str = "autopilot"  # autopilot | items (file) | mission (config, local NED)
    mission_items: tuple[MissionItem, ...] = ()
    local_mission: Any = None  # companion.core.path.Mission for path_source == "mission"
    origin: tuple[float, float, float] | None = None  # lat, lon, alt of the local frame
    default_loiter_radius_m: float = 80.0
    engage: bool = False
    prestream_s: float = 1.0
    cruise_airspeed_m_s: float = 25.0
    cruise_alt_m: float | None = None  # PX4 hold; None: the relative altitude at engage
    failsafe: FailsafeConfig = field(default_factory=lambda: FailsafeConfig())
    trace_capacity: int = 40_000  # fixes kept for the flight's metrics (27 min at 25 Hz)
    read_autopilot_params: bool = True  # read them at start: companion.flight.autopilot_params
    unset: frozenset[str] = frozenset()  # config values left to the autopilot's parameters
    live_values_hz: float = 5.0  # NAMED_VALUE_FLOAT to the GCS while guiding (0 = none)


@dataclass(frozen=True)
class FailsafeConfig:
    """What the companion does when something goes wrong; each is announced (status line,
    log, STATUSTEXT to the GCS).

    stale_action: "stop" (let the autopilot's own timeout act: ArduPlane GUIDED_TIMEOUT,
      PX4 COM_OF_LOSS_T), "wings_level" (roll 0 setpoints for wings_level_s, then stop), or
      "mode" (ask for stale_mode: LOITER or RTL).
    abort_xtrack_m: a cross-track error beyond this hands the vehicle back (0 = never):
      stop commanding and ask for abort_mode (LOITER, RTL, AUTO; "none" = just stop).
    max_ground_speed_m_s, max_jump_m: a fix faster than this, or further from the last one
      than the speed limit explains plus max_jump_m, is implausible: ignored and counted.
    """

    stale_action: str = "stop"
    stale_mode: str = "LOITER"
    wings_level_s: float = 5.0
    abort_xtrack_m: float = 1000.0
    abort_mode: str = "LOITER"
    max_ground_speed_m_s: float = 80.0
    max_jump_m: float = 100.0


@dataclass
class CompanionCounters:
    setpoints_sent: int = 0
    setpoints_outside_guided: int = 0
    prestream_setpoints: int = 0
    fixes: int = 0
    engagements: int = 0
    rejected_fixes: int = 0
    stale_events: int = 0
    aborts: int = 0
    wings_level_setpoints: int = 0
    commanded_s: float = 0.0  # time spent commanding


class CompanionCore:
    def __init__(self, config: CompanionConfig, session: MavlinkSession) -> None:
        self.cfg = config
        self.session = session
        self.counters = CompanionCounters()
        self.notices: list[str] = []
        self.trace = TraceBuffer(config.trace_capacity)
        self.flavour: Flavour | None = None
        self.mode_name = "?"
        self.guided = False
        self.armed = False
        self.link_up = False
        self.commanding = False
        self.stop_reason = "waiting for the autopilot"
        self.frame: LocalFrame | None = None
        self.mission: LocalMission | None = None
        self.mission_total: int | None = None
        self.leg = 0
        self.memory = 0.0
        self.result: GuidanceResult | None = None
        self.last_fix_s: float | None = None
        self.last_fix_time_boot: float | None = None
        self.last_setpoint_s = -math.inf
        self.bank_rad = 0.0
        self.pitch_rad = 0.0
        self.yaw_rad = 0.0
        self.airspeed_m_s = self.cfg.cruise_airspeed_m_s
        self.rel_alt_m = 0.0
        self.climb_m_s = 0.0
        self.hold_alt_m: float | None = config.cruise_alt_m
        self._engage_state = "idle" if config.engage else "off"
        self._engage_t0 = 0.0
        self._setpoint_times: deque[float] = deque(maxlen=64)
        self._fix_times: deque[float] = deque(maxlen=64)
        self.hold_gains = HoldGains()
        self.aborted = False  # latched until the autopilot leaves the guided mode
        self.last_fix_ne: tuple[float, float, float] | None = None  # n, e, t of the last fix
        self._rejected_in_a_row = 0
        self._wings_level_until = -math.inf
        self._last_tick_s: float | None = None
        self._signing_warned = False
        self._own_stop = False  # the last stop was ours (stale telemetry, link loss)
        self._resume_pending = False  # PX4: resume the stream; it returns to OFFBOARD itself
        self._resume_t0 = -math.inf
        self.params_state = "off" if not config.read_autopilot_params else "waiting"
        self.param_refusal: str | None = None
        self.autopilot_params: dict[str, float] = {}
        self._text_id = 0
        self._next_live_s = -math.inf
        if config.path_source == "mission" and config.origin is not None:
            self._set_frame(*config.origin)

    # ---- announcements ------------------------------------------------------------------

    def _notice(self, text: str, gcs: bool = True) -> None:
        self.notices.append(text)
        if gcs and self.session.target_sysid:
            self._text_id = self._text_id % 65535 + 1
            for msg in wire.statustext_chunks(M.MAV_SEVERITY_NOTICE, f"companion: {text}",
                                              self._text_id):
                self.session.send(msg)

    def take_notices(self) -> list[str]:
        out, self.notices = self.notices, []
        return out

    # ---- events -------------------------------------------------------------------------

    def handle(self, events: list[Event], now_s: float) -> None:
        for ev in events:
            if isinstance(ev, TelemetryUpdated):
                self._on_telemetry(ev.record, now_s)
            elif isinstance(ev, HeartbeatReceived):
                self._on_heartbeat(ev, now_s)
            elif isinstance(ev, AutopilotFound):
                self.flavour = ev.flavour
                self._notice(f"autopilot {ev.flavour.name} sysid {ev.sysid} compid {ev.compid}",
                             gcs=False)
                self._request_streams(now_s)
                if self.params_state == "waiting":
                    self.params_state = "reading"
                    self.session.read_params(autopilot_params.param_names(ev.flavour.name),
                                             now_s)
                else:
                    self._start_path(now_s)
            elif isinstance(ev, ParamsRead):
                self._on_params(ev, now_s)
            elif isinstance(ev, MissionDownloaded):
                self._on_mission(ev.items, now_s)
            elif isinstance(ev, MissionDownloadFailed):
                self._notice(f"mission download failed: {ev.reason}; retrying", gcs=False)
                self.session.start_mission_download(now_s)
            elif isinstance(ev, CommandAcked):
                self._on_ack(ev, now_s)
            elif isinstance(ev, CommandTimedOut):
                self._notice(f"command {wire.command_name(ev.command)} not acknowledged",
                             gcs=False)
                if ev.command == M.MAV_CMD_DO_SET_MODE and self._engage_state == "asked":
                    self._engage_state = "idle"
            elif isinstance(ev, LinkLost):
                self.link_up = False
                self._notice(f"link lost ({ev.silent_s:.1f} s without a heartbeat)", gcs=False)
            elif isinstance(ev, LinkRestored):
                self._notice("link restored", gcs=False)
            elif isinstance(ev, StatusText):
                self.notices.append(f"autopilot says: {ev.text}")
        self._update_commanding(now_s)

    def _start_path(self, now_s: float) -> None:
        if self.cfg.path_source == "autopilot":
            self.session.start_mission_download(now_s)
        else:
            self._load_configured_path()

    def _on_params(self, ev: ParamsRead, now_s: float) -> None:
        """Fly with the autopilot's values where the config left them unset; announce every
        disagreement; refuse to engage beyond the autopilot's limits. Then read the path (its
        flyability depends on the bank limit and airspeed agreed here)."""
        if self.params_state != "reading" or self.flavour is None:
            return
        self.params_state = "done"
        self.autopilot_params = dict(ev.values)
        cfg = self.cfg
        want = autopilot_params.Wanted(cfg.bank.limit_rad, cfg.cruise_airspeed_m_s,
                                       cfg.default_loiter_radius_m, cfg.setpoint_rate_hz,
                                       cfg.unset)
        agreed = autopilot_params.reconcile(self.flavour.name, want, ev.values)
        law = cfg.law
        acc = getattr(law, "capture_accel_m_s2", None)
        if acc is not None and agreed.bank_limit_rad != cfg.bank.limit_rad:
            # the capture budget is a share of g tan(bank limit): keep the share
            scale = math.tan(agreed.bank_limit_rad) / math.tan(cfg.bank.limit_rad)
            law = replace(law, capture_accel_m_s2=acc * scale)  # type: ignore[type-var]
        self.cfg = replace(cfg, law=law, bank=replace(cfg.bank, limit_rad=agreed.bank_limit_rad),
                           cruise_airspeed_m_s=agreed.cruise_airspeed_m_s,
                           default_loiter_radius_m=agreed.loiter_radius_m)
        for text in agreed.notices:
            self._notice(text, gcs=False)
        if agreed.refusal is not None:
            self.param_refusal = agreed.refusal
            self._notice(agreed.refusal)
        self._start_path(now_s)

    def _request_streams(self, now_s: float) -> None:
        for mid, rate in self.cfg.telemetry_hz.items():
            self.session.set_message_interval(mid, rate, now_s)

    def _on_ack(self, ev: CommandAcked, now_s: float) -> None:
        if ev.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and ev.result != M.MAV_RESULT_ACCEPTED:
            self._notice(f"the autopilot refused the {wire.message_name(ev.params)} interval "
                         f"({wire.result_name(ev.result)}); using its own rate", gcs=False)
        if ev.command == M.MAV_CMD_DO_SET_MODE and self._engage_state == "asked":
            if ev.result == M.MAV_RESULT_ACCEPTED:
                # the mode shows in the next HEARTBEAT; PX4 needs the stream until then
                self._engage_state = "accepted"
                self._engage_t0 = now_s
            else:
                self._notice(f"guided mode refused ({wire.result_name(ev.result)}); asking again",
                             gcs=False)
                self._engage_state = "idle"
                self._engage_t0 = now_s + 1.0

    def _on_heartbeat(self, ev: HeartbeatReceived, now_s: float) -> None:
        assert self.flavour is not None
        self.link_up = True
        hb = ev.heartbeat
        self.mode_name = ev.mode_name
        was_guided = self.guided
        self.guided = self.flavour.is_guided(hb.custom_mode)
        self.armed = hb.armed
        if ev.mode_changed:
            self._notice(f"mode {ev.mode_name}", gcs=False)
            if not self.guided and self.aborted:
                self.aborted = False  # a fresh entry into the guided mode may fly again
            if was_guided and not self.guided:
                if self._own_stop and self.flavour.needs_prestream:
                    # PX4's offboard-loss failsafe, after our own stop: OFFBOARD stays its
                    # intended mode and it returns by itself once the stream resumes
                    self._resume_pending = True
                elif self._engage_state == "done":
                    self._engage_state = "off"  # the pilot took it: do not take it back

    def _set_frame(self, lat: float, lon: float, alt: float) -> None:
        self.frame = LocalFrame(lat, lon, alt)

    def _load_configured_path(self) -> None:
        if self.cfg.path_source == "items":
            self._build_from_items(self.cfg.mission_items, "mission file")
        elif self.cfg.path_source == "mission" and self.frame is not None:
            self.mission = LocalMission(self.cfg.local_mission, (), self.frame)
            self._notice("path from the config", gcs=False)

    def _on_mission(self, items: tuple[MissionItem, ...], now_s: float) -> None:
        self.mission_total = len(items)
        self._build_from_items(items, "autopilot mission")

    def _build_from_items(self, items: tuple[MissionItem, ...] | list[MissionItem],
                          what: str) -> None:
        if not items:
            self._notice(f"{what} is empty: nothing to fly", gcs=False)
            self.mission = None
            return
        home = items[0]
        if self.frame is None:
            self._set_frame(home.lat_deg, home.lon_deg, home.alt_m)
        assert self.frame is not None
        try:
            self.mission = items_to_mission(items, self.frame, self.cfg.default_loiter_radius_m,
                                            origin=what)
        except Exception as exc:  # an unflyable mission is announced, not fatal
            self._notice(f"{what} not flyable: {exc}", gcs=False)
            self.mission = None
            return
        try:
            check_mission_flyable(self.mission.mission, self.cfg.cruise_airspeed_m_s,
                                  self.cfg.bank.limit_rad, what)
        except InputError as exc:
            self._notice(f"refusing the path: {exc}")
            self.mission = None
            return
        self.leg = 0
        self.memory = 0.0
        self._notice(f"{what}: {len(items)} items, {len(self.mission.mission.segments)} "
                     f"segments", gcs=False)

    def _on_telemetry(self, rec: Any, now_s: float) -> None:
        if isinstance(rec, wire.GlobalPosition):
            self._on_fix(rec, now_s)
        elif isinstance(rec, wire.Attitude):
            self.bank_rad, self.pitch_rad, self.yaw_rad = rec.roll_rad, rec.pitch_rad, rec.yaw_rad
        elif isinstance(rec, wire.VfrHud):
            self.airspeed_m_s = rec.airspeed_m_s
        elif isinstance(rec, wire.MissionCurrent):
            if (self.cfg.path_source == "autopilot" and rec.total is not None
                    and self.mission_total is not None and rec.total != self.mission_total
                    and not self.session.mission_download_active):
                self._notice(f"the autopilot's mission changed ({self.mission_total} -> "
                             f"{rec.total} items): reading it again", gcs=False)
                self.mission_total = rec.total
                self.session.start_mission_download(now_s)

    def _plausible(self, fix: wire.GlobalPosition, ne: tuple[float, float] | None,
                   now_s: float) -> str | None:
        """Why a fix is not believable, or None. ne: the fix in the local frame, if any."""
        vals = (fix.lat_deg, fix.lon_deg, fix.alt_m, fix.v_n_m_s, fix.v_e_m_s, fix.v_d_m_s)
        if not all(math.isfinite(v) for v in vals):
            return "non-finite"
        if abs(fix.lat_deg) > 90.0 or abs(fix.lon_deg) > 180.0 or (
                fix.lat_deg == 0.0 and fix.lon_deg == 0.0):
            return "no position"
        fs = self.cfg.failsafe
        if math.hypot(fix.v_n_m_s, fix.v_e_m_s) > fs.max_ground_speed_m_s:
            return "ground speed beyond the airframe's"
        if self.last_fix_ne is not None and ne is not None:
            n0, e0, t0 = self.last_fix_ne
            jump = math.hypot(ne[0] - n0, ne[1] - e0)
            if jump > fs.max_ground_speed_m_s * max(now_s - t0, 0.0) + fs.max_jump_m:
                return f"a jump of {jump:.0f} m"
        return None

    def _on_fix(self, fix: wire.GlobalPosition, now_s: float) -> None:
        ne: tuple[float, float] | None = None
        if self.frame is not None and all(
                math.isfinite(v) for v in (fix.lat_deg, fix.lon_deg, fix.alt_m)):
            n, e, _ = self.frame.to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)
            ne = (n, e)
        why = self._plausible(fix, ne, now_s)
        if why is not None:
            self.counters.rejected_fixes += 1
            self._rejected_in_a_row += 1
            if self._rejected_in_a_row == 1:
                self._notice(f"ignoring implausible telemetry: {why}")
            if self._rejected_in_a_row >= 25 and why.startswith("a jump"):
                # 25 fixes in a row agree with each other, not with the old one: re-anchor
                self._notice("position re-anchored after a sustained jump")
                self.last_fix_ne = None
                self._rejected_in_a_row = 0
            return
        self._rejected_in_a_row = 0
        if ne is not None:
            self.last_fix_ne = (ne[0], ne[1], now_s)
        if self.last_fix_time_boot is not None and fix.time_boot_s <= self.last_fix_time_boot:
            # a duplicate, or an older fix overtaken on the link; an autopilot reboot (boot
            # time far behind) is taken as a new start
            if self.last_fix_time_boot - fix.time_boot_s < 10.0:
                return
        self.counters.fixes += 1
        self._fix_times.append(now_s)
        dt = 0.0 if self.last_fix_s is None else now_s - self.last_fix_s
        self.last_fix_s = now_s
        self.last_fix_time_boot = fix.time_boot_s
        self.rel_alt_m = fix.relative_alt_m
        self.climb_m_s = -fix.v_d_m_s
        if self.frame is None and self.cfg.path_source == "mission":
            self._set_frame(fix.lat_deg, fix.lon_deg, fix.alt_m - fix.relative_alt_m)
            self._load_configured_path()
        if self.mission is None or self.frame is None:
            return
        if ne is None:  # the frame was set from this very fix
            ne = self.frame.to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)[:2]
        n, e = ne
        prev_bank = self.result.bank_cmd_rad if self.result is not None else self.bank_rad
        if not self.commanding:
            prev_bank = self.bank_rad  # start from the bank actually flown
        res = guidance_update(self.mission.mission, self.leg, n, e, fix.v_n_m_s, fix.v_e_m_s,
                              self.cfg.law, self.memory, prev_bank, dt, self.cfg.bank)
        if res.error.leg_index != self.leg:
            self._notice(f"leg {res.error.leg_index}", gcs=False)
        self.leg = res.error.leg_index
        self.memory = res.memory
        self.result = res
        fs = self.cfg.failsafe
        if (self.commanding and fs.abort_xtrack_m > 0 and abs(res.error.ys_m) > fs.abort_xtrack_m
                and not self.aborted):
            self.aborted = True
            self.counters.aborts += 1
            self._notice(f"abort: cross-track {res.error.ys_m:+.0f} m beyond "
                         f"{fs.abort_xtrack_m:.0f} m, handing back")
            self._ask_mode(fs.abort_mode, now_s)
        self._update_commanding(now_s)
        self.trace.append(now_s, n, e, res.error.ys_m, res.error.v_ys_m_s, self.leg,
                          res.bank_cmd_rad, self.bank_rad, self.commanding, self.guided)
        # A fix sends at once unless the last setpoint is very recent; the timer fills gaps.
        if self.commanding and now_s - self.last_setpoint_s >= 0.6 / self.cfg.setpoint_rate_hz:
            self._send_setpoint(now_s)

    # ---- the decision -------------------------------------------------------------------

    def _fresh(self, now_s: float) -> bool:
        return self.last_fix_s is not None and now_s - self.last_fix_s <= self.cfg.stale_after_s

    def _why_not(self, now_s: float) -> str | None:
        if self.flavour is None:
            return "waiting for the autopilot"
        if self.param_refusal is not None:
            return self.param_refusal
        if self.params_state == "reading":
            return "reading the autopilot's parameters"
        if not self.link_up:
            return "link lost"
        if self.mission is None:
            return "no path yet"
        if not self._fresh(now_s):
            return "telemetry stale" if self.last_fix_s is not None else "no position yet"
        if not self.armed:
            return "disarmed"
        if not self.guided:
            return f"not in guided mode ({self.mode_name})"
        if self.aborted:
            return "aborted (cross-track beyond the abort distance)"
        if self.result is None:
            return "no guidance yet"
        return None

    def _update_commanding(self, now_s: float) -> None:
        reason = self._why_not(now_s)
        now_commanding = reason is None
        if now_commanding and not self.commanding:
            self.counters.engagements += 1
            self._own_stop = False
            self._resume_pending = False
            if self.hold_alt_m is None:
                self.hold_alt_m = self.rel_alt_m
            self._notice(f"commanding: {self.mode_name}, armed, leg {self.leg}")
        elif self.commanding and not now_commanding:
            self._notice(f"stopped commanding: {reason}")
            self._own_stop = reason in ("telemetry stale", "link lost")
            if reason == "telemetry stale":
                self._on_stale(now_s)
        self.commanding = now_commanding
        self.stop_reason = reason or ""

    def _on_stale(self, now_s: float) -> None:
        fs = self.cfg.failsafe
        self.counters.stale_events += 1
        if fs.stale_action == "wings_level":
            self._wings_level_until = now_s + fs.wings_level_s
            self._notice(f"telemetry stale: wings level for {fs.wings_level_s:.0f} s")
        elif fs.stale_action == "mode":
            self._ask_mode(fs.stale_mode, now_s)
        else:
            self._notice("telemetry stale: leaving it to the autopilot's own timeout")

    def _ask_mode(self, name: str, now_s: float) -> None:
        if name == "none" or self.flavour is None:
            return
        custom = self.flavour.fallback_mode(name)
        self._notice(f"asking for {self.flavour.mode_name(custom)}")
        self.session.command(M.MAV_CMD_DO_SET_MODE, self.flavour.set_mode_params(custom), now_s)

    def _signing_problems(self) -> None:
        st = self.session.stats
        if self.flavour is None and not self._signing_warned and (
                st.forged_frames or st.unsigned_refused):
            self._signing_warned = True
            if st.forged_frames:
                self._notice(f"refusing frames signed with another key ({st.forged_frames} so "
                             "far): check [signing]; not flying", gcs=False)
            else:
                self._notice(f"refusing unsigned frames ({st.unsigned_refused} so far): the "
                             "autopilot does not sign; not flying", gcs=False)

    def tick(self, now_s: float) -> None:
        """Timers: staleness, the setpoint stream, engaging."""
        self._signing_problems()
        if self.commanding and self._last_tick_s is not None:
            self.counters.commanded_s += now_s - self._last_tick_s
        self._last_tick_s = now_s
        self._update_commanding(now_s)
        # The timer only fills gaps (1.25 periods): with telemetry at or above the setpoint
        # rate every setpoint goes out on a fresh fix, without waiting for the timer.
        if self.commanding and now_s - self.last_setpoint_s >= 1.25 / self.cfg.setpoint_rate_hz:
            self._send_setpoint(now_s)
        elif (not self.commanding and now_s < self._wings_level_until and self.guided
              and self.armed and self.link_up
              and now_s - self.last_setpoint_s >= 1.0 / self.cfg.setpoint_rate_hz):
            self._send_setpoint(now_s, wings_level=True)
        if self.commanding:
            self._wings_level_until = -math.inf
            self._live_values(now_s)
        self._engage_step(now_s)

    def _live_values(self, now_s: float) -> None:
        """NAMED_VALUE_FLOAT for the GCS while guiding, at live_values_hz: ys_m, v_ys_m_s,
        q1 (LQR laws only), bank_deg (the command) and leg. MAVProxy: ``graph
        NAMED_VALUE_FLOAT[ys_m].value``; QGroundControl: the MAVLink Inspector."""
        hz = self.cfg.live_values_hz
        if hz <= 0 or self.result is None or now_s < self._next_live_s:
            return
        self._next_live_s = max(self._next_live_s + 1.0 / hz, now_s)
        r = self.result
        values = [("ys_m", r.error.ys_m), ("v_ys_m_s", r.error.v_ys_m_s), ("q1", r.q1),
                  ("bank_deg", math.degrees(r.bank_cmd_rad)), ("leg", float(self.leg))]
        for name, v in values:
            if math.isfinite(v):
                self.session.send(wire.named_value_float(now_s, name, v))

    def _resume_step(self, now_s: float) -> None:
        """PX4 after its offboard-loss failsafe: stream again for up to 3 s once everything
        else is back; PX4 returns to OFFBOARD by itself. If it does not, the pilot has the
        vehicle and the stream stops."""
        if not self._resume_pending or self.guided:
            return
        ready = (self.link_up and self.armed and self.mission is not None and self._fresh(now_s)
                 and self.result is not None and not self.aborted)
        if not ready:
            self._resume_t0 = -math.inf
            return
        if self._resume_t0 == -math.inf:
            self._resume_t0 = now_s
            self._notice("resuming the setpoint stream for PX4 to return to OFFBOARD",
                         gcs=False)
        if now_s - self._resume_t0 > 3.0:
            self._resume_pending = False
            self._notice("PX4 did not return to OFFBOARD: leaving the vehicle to the pilot",
                         gcs=False)
            return
        if now_s - self.last_setpoint_s >= 1.0 / self.cfg.setpoint_rate_hz:
            self._send_setpoint(now_s, prestream=True)

    def _engage_step(self, now_s: float) -> None:
        self._resume_step(now_s)
        st = self._engage_state
        if st in ("off", "done") or self.flavour is None or self.guided:
            if self.guided and st not in ("off",):
                self._engage_state = "done"
            return
        ready = (self.link_up and self.armed and self.mission is not None and self._fresh(now_s)
                 and self.result is not None and self.param_refusal is None)
        if not ready or now_s < self._engage_t0:
            return
        if st == "idle":
            if self.flavour.needs_prestream:
                self._engage_state = "prestream"
                self._engage_t0 = now_s
                self._notice("streaming setpoints before asking for OFFBOARD", gcs=False)
            else:
                self._ask_guided(now_s)
        if self._engage_state == "prestream":
            if now_s - self.last_setpoint_s >= 1.0 / self.cfg.setpoint_rate_hz:
                self._send_setpoint(now_s, prestream=True)
            if now_s - self._engage_t0 >= self.cfg.prestream_s:
                self._ask_guided(now_s)
        elif self._engage_state in ("asked", "accepted") and self.flavour.needs_prestream:
            # keep the stream alive until the heartbeat shows OFFBOARD
            if now_s - self.last_setpoint_s >= 1.0 / self.cfg.setpoint_rate_hz:
                self._send_setpoint(now_s, prestream=True)
        if self._engage_state == "accepted" and now_s - self._engage_t0 > 3.0:
            self._engage_state = "idle"  # accepted but never shown: ask again

    def _ask_guided(self, now_s: float) -> None:
        assert self.flavour is not None
        self._engage_state = "asked"
        self._notice(f"asking for {self.flavour.mode_name(self.flavour.guided_custom_mode)}",
                     gcs=False)
        self.session.command(M.MAV_CMD_DO_SET_MODE,
                             self.flavour.set_mode_params(self.flavour.guided_custom_mode), now_s)

    def _send_setpoint(self, now_s: float, prestream: bool = False,
                       wings_level: bool = False) -> None:
        if self.result is None or self.flavour is None:
            return
        bank = 0.0 if wings_level else self.result.bank_cmd_rad
        pitch, thrust = 0.0, 0.0
        if self.flavour.needs_pitch_thrust:
            target_alt = self.hold_alt_m if self.hold_alt_m is not None else self.rel_alt_m
            pitch, thrust = altitude_airspeed_hold(
                self.rel_alt_m, self.climb_m_s, self.airspeed_m_s, target_alt,
                self.cfg.cruise_airspeed_m_s, self.bank_rad, self.hold_gains)
        self.session.send(wire.set_attitude_target(
            now_s, self.session.target_sysid, self.session.target_compid,
            self.flavour.type_mask, bank, pitch, self.yaw_rad, thrust))
        self.last_setpoint_s = now_s
        self._setpoint_times.append(now_s)
        self.counters.setpoints_sent += 1
        if wings_level:
            self.counters.wings_level_setpoints += 1
        if prestream:
            self.counters.prestream_setpoints += 1
        elif not self.guided:
            self.counters.setpoints_outside_guided += 1

    # ---- status -------------------------------------------------------------------------

    @staticmethod
    def _rate(times: deque[float], now_s: float) -> float:
        recent = [t for t in times if now_s - t <= 2.0]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)

    def status_line(self, now_s: float) -> str:
        ys = f"{self.result.error.ys_m:+7.2f} m" if self.result else "    -  "
        bank = f"{math.degrees(self.result.bank_cmd_rad):+5.1f}" if self.result else "  -  "
        state = "FLYING" if self.commanding else f"idle: {self.stop_reason}"
        return (f"{self.mode_name:<10} leg {self.leg:<2} ys {ys} bank {bank} deg | "
                f"fix {self._rate(self._fix_times, now_s):4.1f} Hz sp "
                f"{self._rate(self._setpoint_times, now_s):4.1f} Hz | {state}")
