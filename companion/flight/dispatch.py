"""How :class:`~companion.flight.controller.CompanionCore` answers each session event, and
when its timer must next run (sans-IO: the core's state, the event and the time in; the
core's parts updated, announcements through its notices)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from companion.flight.shaping import Shaper
from companion.mavlink import wire
from companion.mavlink.session import (
    AutopilotFound,
    AutopilotRebooted,
    CancelReason,
    CommandAcked,
    CommandCancelled,
    CommandTimedOut,
    Event,
    HeartbeatReceived,
    LinkLost,
    LinkRestored,
    MissionDownloaded,
    MissionDownloadFailed,
    OtherControllerGone,
    OtherControllerSeen,
    ParamsRead,
    StatusText,
    TelemetryOnTime,
    TelemetryStale,
    TelemetryUpdated,
)
from companion.mavlink.wire import M

if TYPE_CHECKING:
    from companion.flight.controller import CompanionCore


def link_event_text(ev: Event) -> str | None:
    """The operator's line for an event that only informs (None for the others)."""
    if isinstance(ev, CommandTimedOut):
        return f"command {wire.command_name(ev.command)} not acknowledged"
    if isinstance(ev, LinkLost):
        return f"link lost ({ev.silent_s:.1f} s without a heartbeat)"
    if isinstance(ev, LinkRestored):
        return "link restored"
    if isinstance(ev, StatusText):
        return f"autopilot says: {ev.text}"
    if isinstance(ev, AutopilotRebooted):
        return (f"the autopilot rebooted (time_boot {ev.time_boot_s:.1f} s, expected "
                f"{ev.expected_time_boot_s:.1f} s)")
    if isinstance(ev, OtherControllerSeen):
        ids = " (our own sysid/compid!)" if ev.same_ids else ""
        return (f"another controller, sysid {ev.sysid} compid {ev.compid}{ids}, is sending "
                f"{ev.msg_type} to the autopilot")
    if isinstance(ev, TelemetryStale):
        return (f"telemetry {ev.age_s:.1f} s old by the autopilot's clock ({ev.msg_type}, "
                f"limit {ev.max_age_s:.1f} s): not steering on it")
    if isinstance(ev, TelemetryOnTime):
        return f"telemetry on time again ({ev.dropped} stale messages dropped)"
    if isinstance(ev, OtherControllerGone):
        return f"the other controller sysid {ev.sysid} compid {ev.compid} went quiet"
    return None


def dispatch(core: CompanionCore, ev: Event, now_s: float) -> None:
    """Hand one event to its handler; the informing ones only announce (and note the link)."""
    handler = HANDLERS.get(type(ev))
    if handler is not None:
        handler(core, ev, now_s)
    elif (text := link_event_text(ev)) is not None:
        on_link_event(core, ev, text)


def on_link_event(core: CompanionCore, ev: Event, text: str) -> None:
    core._notice(text, gcs=False)
    core.link_up = core.link_up and not isinstance(ev, LinkLost)
    if isinstance(ev, CommandTimedOut) and ev.command == M.MAV_CMD_DO_SET_MODE:
        core.engage.on_mode_timeout()
    if isinstance(ev, AutopilotRebooted):
        # mode and arming as last heard belong to the autopilot before its
        # restart: not guided, not armed until its next HEARTBEAT says so
        core.guided = core.armed = False


def on_cancelled(core: CompanionCore, ev: CommandCancelled, now_s: float) -> None:
    if (ev.command == M.MAV_CMD_DO_SET_MODE and ev.reason is CancelReason.MODE_CHANGED
            and core.engage.on_mode_changed_elsewhere()):
        core._notice("the mode changed while asking for guided: not asking again", gcs=False)


def on_autopilot(core: CompanionCore, ev: AutopilotFound, now_s: float) -> None:
    core.flavour = ev.flavour
    core.paths.set_rules(ev.flavour.mission)
    core._notice(f"autopilot {ev.flavour.name} sysid {ev.sysid} compid {ev.compid}",
                 gcs=False)
    for mid, rate in core.cfg.telemetry_hz.items():
        if rate > 0:  # 0 = leave the autopilot's rate as it is (interval -1 would stop it)
            core.session.set_message_interval(mid, rate, now_s)
    if not core.params.start(core.session, ev.flavour.name, now_s):
        core.paths.on_autopilot(now_s)


def on_params(core: CompanionCore, ev: ParamsRead, now_s: float) -> None:
    """Adopt the autopilot's parameters, then read the path (its flyability depends on
    the bank limit and airspeed agreed here)."""
    if core.flavour is None:
        return
    cfg = core.params.on_read(ev, core.cfg, core.flavour.name)
    if cfg is not None:
        core.cfg = core.paths.cfg = cfg
        core.tracker.law, core.tracker.bank = cfg.law, cfg.bank
        core.shaper = Shaper(cfg.cruise_airspeed_m_s, cfg.cruise_alt_m)  # trims follow it
        core.paths.on_autopilot(now_s)


def on_ack(core: CompanionCore, ev: CommandAcked, now_s: float) -> None:
    if ev.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and ev.result != M.MAV_RESULT_ACCEPTED:
        core._notice(f"the autopilot refused the {wire.message_name(ev.params)} interval "
                     f"({wire.result_name(ev.result)}); using its own rate", gcs=False)
    if ev.command == M.MAV_CMD_DO_SET_MODE and core.engage.on_mode_ack(
            ev.result == M.MAV_RESULT_ACCEPTED, now_s):
        core._notice(f"guided mode refused ({wire.result_name(ev.result)}); asking again",
                     gcs=False)


def on_heartbeat(core: CompanionCore, ev: HeartbeatReceived, now_s: float) -> None:
    assert core.flavour is not None
    core.link_up = True
    core.mode_name = ev.mode_name
    was_guided = core.guided
    core.guided = core.flavour.is_guided(ev.heartbeat.custom_mode)
    core.armed = ev.heartbeat.armed
    if ev.mode_changed:
        core._notice(f"mode {ev.mode_name}", gcs=False)
        ours = core.modes.on_mode(ev.heartbeat.custom_mode)
        if not core.guided:
            core.failsafes.on_left_guided()
        text = core.engage.on_mode_change(core.guided, was_guided, core.commanding,
                                          core._own_stop, ours, core.flavour.needs_prestream)
        if text:
            core._notice(f"{text} ({ev.mode_name})")


def on_mission_downloaded(core: CompanionCore, ev: MissionDownloaded, now_s: float) -> None:
    core.airborne.on_items(ev.items, core.paths.rules.home_item)
    core.paths.on_downloaded(ev.items)


def on_download_failed(core: CompanionCore, ev: MissionDownloadFailed, now_s: float) -> None:
    core.paths.on_download_failed(ev.reason, now_s)


def follow_autopilot(core: CompanionCore, rec: wire.MissionCurrent) -> None:
    """In the autopilot's AUTO the autopilot advances the mission: follow its item."""
    hb = core.session.heartbeat
    if (core.flavour is None or core.mission is None or core.commanding or hb is None
            or core.cfg.path_source != "autopilot"
            or hb.custom_mode != core.flavour.fallback_mode("AUTO")):
        return
    if core.tracker.follow_autopilot(core.mission, rec.seq):
        core._notice(f"leg {core.tracker.leg} (the autopilot's item {rec.seq})", gcs=False)
        core.leg = core.tracker.leg


HANDLERS: dict[type, Callable[[Any, Any, float], None]] = {
    TelemetryUpdated: lambda core, ev, now_s: core._on_telemetry(ev.record, now_s, ev.age_s),
    HeartbeatReceived: on_heartbeat,
    AutopilotFound: on_autopilot,
    ParamsRead: on_params,
    MissionDownloaded: on_mission_downloaded,
    MissionDownloadFailed: on_download_failed,
    CommandAcked: on_ack,
    CommandCancelled: on_cancelled,
}


def next_timer_s(core: CompanionCore) -> float | None:
    """The first instant after the last tick at which a timer in tick could act (see
    :meth:`CompanionCore.get_timer`), or None."""
    period = core.stream.period_s
    t = [core._refused_until, *core.engage.deadlines()]
    if core.fixes.last_fix_s is not None:
        t.append(core.fixes.stale_at_s + 1e-6)  # by the fix's stamp, not its arrival
    if core.paths.waiting_for_home:
        t.append(core.paths.next_home_request_s)
    if core.commanding:
        t.append(core.stream.last_s + 1.25 * period + 1e-6)
        if not fixes_tick_often(core):
            t.append(core.live.next_s)
    prestream = core.flavour is not None and core.flavour.needs_prestream
    if (core.engage.streaming(prestream)
            or core.failsafes.wings_level_until_s > core.stream.last_s):
        t.append(core.stream.last_s + period + 1e-6)
    last = core._last_tick_s
    future = [x for x in t if last is not None and x > last and math.isfinite(x)]
    return min(future) if future else None


def fixes_tick_often(core: CompanionCore) -> bool:
    """Fixes come at least every 1.25 setpoint periods (the last two): each brings a tick,
    so the live values need no wake-up of their own; they go with the first tick after they
    fall due, at most 1.25 setpoint periods late (50 ms at 25 Hz), at their rate (LiveValues
    keeps its schedule). With slower fixes they keep their own timer, to the instant."""
    times = core.fixes.times
    return len(times) >= 2 and times[-1] - times[-2] <= 1.25 * core.stream.period_s
