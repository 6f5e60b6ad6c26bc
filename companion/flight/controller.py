"""The companion's flight logic (sans-IO): session events and the time in, setpoints and
commands out through the session, announcements in ``notices``.

It flies only while the autopilot is in its guided mode (ArduPlane GUIDED, PX4 OFFBOARD), is
armed, the link is up and the last position fix is younger than ``stale_after_s`` (by the
autopilot's stamp: :class:`~companion.flight.plausibility.FixTracker`); it stops at
once when any of these goes and resumes when they return. The parts, each in its own module:
when to ask for the guided mode (:mod:`~companion.flight.engage`), what to do when things go
wrong (:mod:`~companion.flight.failsafes`), which fixes to believe
(:mod:`~companion.flight.plausibility`), the setpoint itself (:mod:`~companion.flight.shaping`),
the path (:mod:`~companion.flight.feasibility`) and the trace (:mod:`~companion.flight.trace`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

from companion.flight.adoption import ParamsAdoption, ParamsState
from companion.flight.airborne import AirborneWatch, GroundReason
from companion.flight.announce import Announcer
from companion.flight.config import (  # noqa: F401  (re-exported: the flight logic's API)
    DEFAULT_TELEMETRY_HZ,
    CompanionConfig,
    CompanionCounters,
    FailsafeConfig,
)
from companion.flight.dispatch import dispatch, follow_autopilot, next_timer_s
from companion.flight.engage import EngagePolicy, EngageStep
from companion.flight.failsafes import Failsafes
from companion.flight.live import LiveValues
from companion.flight.missions import LocalMission
from companion.flight.modes import ModeRequests
from companion.flight.pathkeeper import PathKeeper
from companion.flight.plausibility import FixTracker
from companion.flight.shaping import SetpointStream, Shaper, VehicleView
from companion.flight.states import StaleAction, StopReason
from companion.flight.trace import TraceBuffer
from companion.flight.tracking import PathTracker
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour
from companion.mavlink.session import Event, LinkStats, MavlinkSession

# stops that were ours, not the pilot's
OWN_STOPS = (StopReason.STALE, StopReason.LINK_LOST, StopReason.SETPOINT_REFUSED)
REFUSED_STOP_S = 1.0  # after a setpoint fails its check: stop this long (the stale failsafe)


def rate_hz(times: deque[float], now_s: float) -> float:
    """The rate of the events at ``times`` over the last 2 s."""
    recent = [t for t in times if now_s - t <= 2.0]
    if len(recent) < 2:
        return 0.0
    return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)


def signing_problem(st: LinkStats, notify: Callable[..., None]) -> bool:
    """Announce why no autopilot is heard, when signing is the cause; True if it is."""
    if st.forged_frames:
        notify(f"refusing frames signed with another key ({st.forged_frames} so far): "
               "check [signing]; not flying", gcs=False)
    elif st.unsigned_refused:
        notify(f"refusing unsigned frames ({st.unsigned_refused} so far): the autopilot "
               "does not sign; not flying", gcs=False)
    return bool(st.forged_frames or st.unsigned_refused)


class CompanionCore:
    def __init__(self, config: CompanionConfig, session: MavlinkSession) -> None:
        self.cfg = config
        self.session = session
        self.counters = CompanionCounters()
        self.announcer = Announcer(session)
        self._notice = self.announcer.say
        self.trace = TraceBuffer(config.trace_capacity)  # one row per fix, for the metrics
        self.engage = EngagePolicy(config.engage, config.prestream_s, config.pilot_has_control)
        self.airborne = AirborneWatch(config.engage_policy)
        self.ground_reason: GroundReason | None = None
        self.failsafes = Failsafes(config.failsafe)
        self.fixes = FixTracker(config, self.counters, self._notice)
        self.stream = SetpointStream(session, self.counters, config.setpoint_rate_hz)
        self.vehicle = VehicleView(airspeed_m_s=config.cruise_airspeed_m_s)
        self.shaper = Shaper(config.cruise_airspeed_m_s, config.cruise_alt_m)
        self._limited_said: str | None = None
        self.flavour: Flavour | None = None
        self.mode_name = "?"
        self.guided = self.armed = self.link_up = self.commanding = False
        self.stop_cause: StopReason | None = StopReason.NO_AUTOPILOT
        self.paths = PathKeeper(config, session, self._notice)
        self.tracker = PathTracker(config.law, config.bank, config.turn_radius_m)
        self.leg, self.result = 0, self.tracker.result  # the tracker's, after each fix
        self.modes = ModeRequests(session, self._notice)
        self._last_tick_s: float | None = None
        self._signing_warned = False
        self._own_stop = False  # the last stop was ours (stale telemetry, link loss)
        self.params = ParamsAdoption(config, self._notice)
        self.live = LiveValues(session, config.live_values_hz)
        self._refused_until = -math.inf  # a setpoint failed its check: not commanding until
        # the shell's: called with the time just after a setpoint is queued, to write the
        # session's outgoing bytes at once (before the rest of the fix's processing, the
        # later frames of its datagram and the timers); None: the caller writes them later
        self.on_setpoint: Callable[[float], None] | None = None

    @property
    def mission(self) -> LocalMission | None:
        return self.paths.mission

    @property
    def pilot_has_control(self) -> bool:
        """A pilot took the vehicle and has not handed it back (the shell persists it)."""
        return self.engage.pilot_has_control

    @property
    def stop_reason(self) -> str:
        if self.stop_cause is StopReason.PARAMS_REFUSED and self.params.refusal:
            return self.params.refusal
        detail = self.ground_reason.value if self.ground_reason else ""
        return self.stop_cause.describe(self.mode_name, detail) if self.stop_cause else ""

    @property
    def notices(self) -> list[str]:
        return self.announcer.pending

    def take_notices(self) -> list[str]:
        return self.announcer.take()

    # ---- events -------------------------------------------------------------------------

    def handle(self, events: list[Event], now_s: float) -> None:
        for ev in events:
            dispatch(self, ev, now_s)
        self._update_commanding(now_s)

    def _on_telemetry(self, rec: Any, now_s: float, age_s: float = 0.0) -> None:
        if isinstance(rec, wire.GlobalPosition):
            self._on_fix(rec, now_s, age_s)
        elif isinstance(rec, wire.MissionCurrent):
            self.airborne.on_mission_current(rec)
            self.paths.on_mission_current(rec, now_s)
            follow_autopilot(self, rec)
        elif isinstance(rec, wire.ExtendedSysState):
            self.airborne.on_landed_state(rec.landed_state)
        elif isinstance(rec, wire.HomePosition):
            self.paths.on_home(rec)
        elif isinstance(rec, wire.MissionAck):
            self.paths.on_mission_ack(rec, now_s)
        else:
            self.vehicle.update(rec)

    def _on_fix(self, fix: wire.GlobalPosition, now_s: float, age_s: float = 0.0) -> None:
        ne = self.paths.ne_of(fix)
        dt = self.fixes.take(fix, ne, now_s, age_s)
        if dt is None:
            return
        self.vehicle.rel_alt_m = fix.relative_alt_m
        self.vehicle.climb_m_s = -fix.v_d_m_s
        self.paths.on_first_fix(fix)
        if self.mission is None or self.paths.frame is None:
            return
        ne = ne or self.paths.ne_of(fix)  # None: the frame was set from this very fix
        assert ne is not None
        self.tracker.observe_wind((fix.v_n_m_s, fix.v_e_m_s), self.vehicle.yaw_rad,
                                  self.vehicle.airspeed_m_s, self.cfg.cruise_airspeed_m_s, dt)
        if self.tracker.update(self.mission, self.paths.generation, ne,
                               (fix.v_n_m_s, fix.v_e_m_s), dt, self.vehicle.bank_rad,
                               self.commanding):
            self._notice(f"leg {self.tracker.leg}", gcs=False)
        if self.tracker.loiter_exit(self.mission, ne, (fix.v_n_m_s, fix.v_e_m_s),
                                    fix.relative_alt_m, now_s):
            self._notice(f"loiter item {self.mission.item_seq[self.tracker.leg - 1]} complete "
                         f"({self.tracker.completed}): leg {self.tracker.leg}", gcs=False)
        self.leg, self.result = self.tracker.leg, self.tracker.result
        res = self.tracker.result
        assert res is not None
        if self.failsafes.abort_due(self.commanding, res.error.ys_m):
            self.counters.aborts += 1
            self._notice(f"abort: cross-track {res.error.ys_m:+.0f} m beyond "
                         f"{self.cfg.failsafe.abort_xtrack_m:.0f} m, handing back")
            self.modes.ask(self.cfg.failsafe.abort_mode, now_s)
            assert self.flavour is not None
            self.engage.on_abort(self.flavour.needs_prestream and
                                 self.cfg.failsafe.abort_mode == "none")
        self._update_commanding(now_s)
        commanding, guided = self.commanding, self.guided  # as the setpoint was decided
        # A fix sends at once unless the last setpoint is very recent; the timer fills gaps.
        # The setpoint first (``on_setpoint`` writes it), the trace's bookkeeping after it.
        if commanding and self.stream.due(now_s, 0.6):
            self._send_setpoint(now_s)
        self.trace.append(now_s, ne[0], ne[1], res.error.ys_m, res.error.v_ys_m_s, self.leg,
                          res.bank_cmd_rad, self.vehicle.bank_rad, commanding, guided)
        # only informs (the law does not use it): after the setpoint, as the feasibility
        # check over the whole path runs on a new path or wind step, and says so by STATUSTEXT
        for why in self.tracker.infeasible(self.mission, self.paths.generation,
                                           self.cfg.cruise_airspeed_m_s):
            self._notice(f"not flyable as drawn: {why}")

    # ---- the decision -------------------------------------------------------------------

    def _update_commanding(self, now_s: float) -> None:
        reason = why_not(self, now_s)
        if reason is None and not self.commanding:
            self.counters.engagements += 1
            self._own_stop = False
            self.engage.on_commanding()
            self.shaper.on_engaged(self.vehicle)
            self._notice(f"commanding: {self.mode_name}, armed, leg {self.leg}")
        elif self.commanding and reason is not None:
            self._notice(f"stopped commanding: {reason.describe(self.mode_name)}")
            self._own_stop = reason in OWN_STOPS
            if reason in (StopReason.STALE, StopReason.SETPOINT_REFUSED):
                self._on_stale(now_s)
        self.commanding = reason is None
        self.stop_cause = reason

    def _on_stale(self, now_s: float) -> None:
        self.counters.stale_events += 1
        if self.failsafes.on_stale(now_s) is StaleAction.MODE:
            self.modes.ask(self.cfg.failsafe.stale_mode, now_s)
        else:
            self._notice(*self.failsafes.stale_notice())

    def tick(self, now_s: float) -> None:
        """Timers: staleness, the setpoint stream, engaging."""
        if self.flavour is None and not self._signing_warned:
            self._signing_warned = signing_problem(self.session.stats, self._notice)
        if self.commanding and self._last_tick_s is not None:
            self.counters.commanded_s += now_s - self._last_tick_s
        self._last_tick_s = now_s
        self._update_commanding(now_s)
        self.paths.request_home(now_s)
        # The timer only fills gaps (1.25 periods): with telemetry at or above the setpoint
        # rate every setpoint goes out on a fresh fix, without waiting for the timer.
        if self.commanding and self.stream.due(now_s, 1.25):
            self._send_setpoint(now_s)
        elif (not self.commanding and self.failsafes.wings_level(now_s) and self.guided
              and self.armed and self.link_up and self.stream.due(now_s)):
            self._send_setpoint(now_s, wings_level=True)
        if self.commanding:
            self.failsafes.on_commanding()
            self.live.step(now_s, self.result, self.leg)
        self._engage_step(now_s)

    def _engage_step(self, now_s: float) -> None:
        ready = (self.link_up and self.armed and self.mission is not None
                 and self.fixes.fresh(now_s) and self.result is not None
                 and self.params.refusal is None)
        # another controller on the autopilot: no stream of ours at all, neither the resume
        # (PX4 would return to OFFBOARD by itself, with two controllers on it) nor the offer
        alone = not self.session.other_controllers
        resume_ready = ready and alone and not self.failsafes.aborted
        self._do(self.engage.resume_step(now_s, resume_ready, self.guided), now_s)
        if self.flavour is not None:
            airborne = ready and not self._grounded()
            may_ask = airborne and self.mode_name in self.cfg.engage_policy.modes and alone
            self._do(self.engage.step(now_s, ready and alone, may_ask, airborne, self.guided,
                                      self.flavour.needs_prestream), now_s)

    def _do(self, step: EngageStep, now_s: float) -> None:
        if step.notice:
            self._notice(step.notice, gcs=False)
        if step.stream and self.stream.due(now_s):
            self._send_setpoint(now_s, prestream=True)
        if step.ask:
            self.engage.asked()
            self.modes.ask_guided(now_s)

    def _send_setpoint(self, now_s: float, prestream: bool = False,
                       wings_level: bool = False) -> None:
        if self.result is None or self.flavour is None:
            return
        sp = self.shaper.shape(0.0 if wings_level else self.result.bank_cmd_rad, self.vehicle,
                               self.flavour, now_s, holding=not prestream)
        why = self.stream.send(sp, self.flavour, now_s, guided=self.guided,
                               roll_limit_rad=self.cfg.bank.limit_rad, prestream=prestream,
                               wings_level=wings_level)
        if why is None and self.on_setpoint is not None:
            self.on_setpoint(now_s)  # out now; what follows does not change it
        if self.shaper.limited is not None and self.shaper.limited != self._limited_said:
            self._notice(self.shaper.limited)  # after the setpoint: it only informs
        self._limited_said = self.shaper.limited
        if why is not None:  # never sent: stop for a while, the stale failsafe acts
            if now_s >= self._refused_until:
                self._notice(f"setpoint refused ({why}): not sent")
            self._refused_until = now_s + REFUSED_STOP_S
            self._update_commanding(now_s)

    def get_timer(self) -> float | None:
        """When :meth:`tick` must next run (session time), or None: the instants at which a
        timer in tick could act (staleness, the gap-filling setpoint, wings level, the PX4
        pre-stream and resume streams, the engage waits, live values). Only instants after
        the last tick count: what tick already saw and left can change only with an event,
        and the shell ticks after every event too. Conservative: an early tick is harmless."""
        if self._last_tick_s is None:
            return 0.0
        return next_timer_s(self)

    def _grounded(self) -> bool:
        """Not (yet) flying its mission; the reason is kept for the status line."""
        self.ground_reason = ground_reason(self)
        return self.ground_reason is not None

    def status_line(self, now_s: float) -> str:
        return status_line(self, now_s)


def ground_reason(core: CompanionCore) -> GroundReason | None:
    v = core.vehicle
    return core.airborne.why_not(v.rel_alt_m, v.airspeed_m_s, v.climb_m_s,
                                 core.cfg.cruise_airspeed_m_s, core.mode_name)


def why_not(c: CompanionCore, now_s: float) -> StopReason | None:
    """The first reason not to command, in StopReason's order (lazily: this runs on every
    event batch and tick)."""
    if c.flavour is None or c.params.state is ParamsState.READING:
        return StopReason.NO_AUTOPILOT if c.flavour is None else StopReason.READING_PARAMS
    if c.params.refusal is not None:
        return StopReason.PARAMS_REFUSED
    if not c.link_up or c.mission is None:
        return StopReason.LINK_LOST if not c.link_up else StopReason.NO_PATH
    if not c.fixes.fresh(now_s):
        return StopReason.NO_POSITION if c.fixes.last_fix_s is None else StopReason.STALE
    if not c.armed:
        return StopReason.DISARMED
    if c.airborne.on_ground() or (not c.commanding and c._grounded()):
        return StopReason.NOT_AIRBORNE  # never on the ground: to start, airborne
    if c.session.other_controllers:  # two controllers on one autopilot: neither should fly
        return StopReason.OTHER_CONTROLLER
    if not c.guided:
        return StopReason.NOT_GUIDED
    if c.failsafes.aborted or c.result is None:
        return StopReason.ABORTED if c.failsafes.aborted else StopReason.NO_GUIDANCE
    if now_s < c._refused_until:
        return StopReason.SETPOINT_REFUSED
    return None


def status_line(core: CompanionCore, now_s: float) -> str:
    """One line for the operator: mode, leg, cross-track, bank command, rates, state."""
    res = core.result
    ys = f"{res.error.ys_m:+7.2f} m" if res else "    -  "
    bank = f"{math.degrees(res.bank_cmd_rad):+5.1f}" if res else "  -  "
    state = "FLYING" if core.commanding else f"idle: {core.stop_reason}"
    return (f"{core.mode_name:<10} leg {core.leg:<2} ys {ys} bank {bank} deg | "
            f"fix {rate_hz(core.fixes.times, now_s):4.1f} Hz sp "
            f"{rate_hz(core.stream.times, now_s):4.1f} Hz | {state}")
