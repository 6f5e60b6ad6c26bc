"""The sans-IO MAVLink session: fed bytes and the current time, it hands back typed events and
queues the bytes to send. No sockets, no clock reads, no sleeping (the h11 / aioquic pattern).

It owns the MAVLink 2 codec (pymavlink's, robust parsing), sequence numbers, the 1 Hz
heartbeat, command retries, the mission download state machine and the link-loss timer.
Flight, replay and the tests drive the same object; the asyncio shells in
:mod:`companion.shells.transport` only move bytes.

Who may talk to us: once the target autopilot is chosen (configured sysid/compid, or the first
autopilot heartbeat when sysid is 0), frames from any other system or component are dropped and
counted, never turned into events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.config.run_schema import COMPANION_SCHEMA, CONNECTION_SCHEMA, default
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour, flavour_from_heartbeat
from companion.mavlink.wire import M

ONBOARD_CONTROLLER = M.MAV_TYPE_ONBOARD_CONTROLLER


# ---- events ----------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class AutopilotFound:
    sysid: int
    compid: int
    flavour: Flavour


@dataclass(frozen=True, slots=True)
class HeartbeatReceived:
    heartbeat: wire.Heartbeat
    mode_name: str
    mode_changed: bool
    armed_changed: bool


@dataclass(frozen=True, slots=True)
class TelemetryUpdated:
    """record: a wire record (GlobalPosition, Attitude, VfrHud, NavOutput, MissionCurrent,
    PositionTarget); t_s: the session time it arrived."""

    record: Any
    t_s: float


@dataclass(frozen=True, slots=True)
class CommandAcked:
    """params: the params of the command this acknowledges (COMMAND_ACK names only the
    command, so requests for the same command are sent one at a time: see ``command``)."""

    command: int
    result: int
    params: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class CommandTimedOut:
    command: int
    params: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class MissionDownloaded:
    items: tuple[wire.MissionItem, ...]


@dataclass(frozen=True, slots=True)
class MissionDownloadFailed:
    reason: str


@dataclass(frozen=True, slots=True)
class LinkLost:
    silent_s: float


@dataclass(frozen=True, slots=True)
class LinkRestored:
    pass


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class ParamsRead:
    """The answer to :meth:`MavlinkSession.read_params`: values (integers decoded as the
    autopilot sends them) of the names that came, and the names that did not by the deadline
    (an autopilot without the parameter never answers)."""

    values: dict[str, float]
    missing: tuple[str, ...]


Event = (AutopilotFound | HeartbeatReceived | TelemetryUpdated | CommandAcked | CommandTimedOut
         | MissionDownloaded | MissionDownloadFailed | LinkLost | LinkRestored | StatusText
         | ParamsRead)


# ---- configuration and counters ------------------------------------------------------------

@dataclass(frozen=True)
class SessionConfig:
    own_sysid: int = default(CONNECTION_SCHEMA, "sysid")
    own_compid: int = default(CONNECTION_SCHEMA, "compid")  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_sysid: int = 0  # 0: the first autopilot heard
    target_compid: int = 0  # 0: whichever component of it sent the heartbeat
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = default(COMPANION_SCHEMA, "link_timeout_s")
    command_timeout_s: float = 1.0
    command_retries: int = 3
    mission_timeout_s: float = 1.0
    mission_retries: int = 5
    param_timeout_s: float = 3.0  # read_params: the deadline for all answers
    param_retry_s: float = 0.5  # re-request the missing ones this often until then
    signing_key: bytes | None = None  # MAVLink 2 signing: sign everything we send
    require_signing: bool = True  # with a key: refuse unsigned frames (forged ones always)
    signing_unix_time_s: float = 0.0  # the signing clock's start, handed in by the shell


@dataclass
class LinkStats:
    rx_packets: int = 0
    rx_bytes: int = 0
    bad_frames: int = 0
    foreign_frames: int = 0
    tx_packets: int = 0
    not_for_us: int = 0  # addressed (target_system/component) to someone else
    forged_frames: int = 0  # signed with another key, or a bad signature
    unsigned_refused: int = 0
    unsigned_accepted: int = 0


@dataclass
class _PendingCommand:
    msg: Any
    deadline_s: float
    tries_left: int
    params: tuple[float, ...] = ()


@dataclass
class _ParamRead:
    names: tuple[str, ...]
    deadline_s: float
    next_retry_s: float
    values: dict[str, float] = field(default_factory=dict)


@dataclass
class _MissionDownload:
    expected: int = -1  # -1: waiting for MISSION_COUNT
    count: int = 0
    items: list[wire.MissionItem] = field(default_factory=list)
    deadline_s: float = 0.0
    tries_left: int = 0
    last_request: Any = None


class MavlinkSession:
    def __init__(self, config: SessionConfig | None = None) -> None:
        self.config = config or SessionConfig()
        self._outbox = wire.FrameSink()
        self.mav = M.MAVLink(self._outbox, self.config.own_sysid, self.config.own_compid)
        self.mav.robust_parsing = True
        self._plain: Any = None  # an unsigned parser for unsigned frames we may accept
        if self.config.signing_key is not None:
            from companion.mavlink.signing import enable_signing

            # refuse everything unsigned in the codec; _handle decides on unsigned frames, so
            # that a frame with a bad signature is never let through as "unsigned"
            enable_signing(self.mav, self.config.signing_key, self.config.signing_unix_time_s,
                           accept_unsigned=False)
            if not self.config.require_signing:
                self._plain = M.MAVLink(None)
                self._plain.robust_parsing = True
        self.stats = LinkStats()
        self.target_sysid = self.config.target_sysid
        self.target_compid = self.config.target_compid
        self.flavour: Flavour | None = None
        self.heartbeat: wire.Heartbeat | None = None
        self._last_target_hb_s: float | None = None
        self._link_up = False
        self._next_heartbeat_s = 0.0
        self._commands: dict[int, _PendingCommand] = {}
        self._queued: dict[int, list[tuple[float, ...]]] = {}
        self._mission: _MissionDownload | None = None
        self._params: _ParamRead | None = None
        self.rx_raw: list[bytes] = []  # every whole packet parsed, for the shell's tlog
        self.record_raw = False

    # -- bytes in -------------------------------------------------------------------------

    def receive(self, data: bytes, now_s: float) -> list[Event]:
        """Feed received bytes (a datagram, or any slice of a stream)."""
        self.stats.rx_bytes += len(data)
        msgs = wire.parse(self.mav, data)
        if msgs is None:
            self.stats.bad_frames += 1
            return []
        events: list[Event] = []
        for msg in msgs:
            self._handle(msg, now_s, events)
        return events

    def _handle(self, msg: Any, now_s: float, events: list[Event]) -> None:
        msg_type = msg.get_type()
        if msg_type == "BAD_DATA":
            if self.config.signing_key is not None and "signature" in str(msg.reason):
                data = bytes(msg.data)
                signed = data[:1] == b"\xfd" and len(data) > 2 and data[2] & 1
                if signed:
                    self.stats.forged_frames += 1
                    return
                if self._plain is None:
                    self.stats.unsigned_refused += 1
                    return
                plain = self._plain.parse_buffer(data) or []
                if plain and plain[0].get_type() != "BAD_DATA":
                    self.stats.unsigned_accepted += 1
                    self._handle(plain[0], now_s, events)
                    return
            self.stats.bad_frames += 1
            return
        if self.record_raw:
            self.rx_raw.append(bytes(msg.get_msgbuf()))
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        msg_id = msg.get_msgId()
        if self.target_sysid == 0:
            if msg_id != M.MAVLINK_MSG_ID_HEARTBEAT:
                self.stats.foreign_frames += 1
                return
            fl = flavour_from_heartbeat(msg.autopilot)
            if fl is None or msg.type in (M.MAV_TYPE_GCS, ONBOARD_CONTROLLER):
                self.stats.foreign_frames += 1
                return
            self.target_sysid = src_sys
            if self.target_compid == 0:
                self.target_compid = src_comp
        if src_sys != self.target_sysid or (self.target_compid and src_comp != self.target_compid):
            self.stats.foreign_frames += 1
            return
        # acks and mission traffic addressed to a GCS or another component are not ours
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        if (tsys and tsys != self.config.own_sysid) or (tcomp and tcomp != self.config.own_compid):
            self.stats.not_for_us += 1
            if msg_id == M.MAVLINK_MSG_ID_MISSION_ACK:
                # someone else's upload finished: the mission on the vehicle may have changed
                events.append(TelemetryUpdated(wire.decode(msg), now_s))
            return
        self.stats.rx_packets += 1
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._on_heartbeat(msg, now_s, events)
            return
        if msg_id == M.MAVLINK_MSG_ID_COMMAND_ACK:
            if msg.result == M.MAV_RESULT_IN_PROGRESS:
                return  # a final ack follows (MAVLink command protocol)
            p = self._commands.pop(msg.command, None)
            events.append(CommandAcked(msg.command, msg.result, p.params if p else ()))
            self._next_queued(msg.command, now_s)
            return
        if msg_id == M.MAVLINK_MSG_ID_STATUSTEXT:
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            events.append(StatusText(msg.severity, text.rstrip("\x00")))
            return
        if msg_id == M.MAVLINK_MSG_ID_PARAM_VALUE:
            self._on_param_value(msg, events)
            return
        if msg_id in (M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                      M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ACK):
            self._on_mission(msg, now_s, events)
            return
        record = wire.decode(msg)
        if record is not None:
            events.append(TelemetryUpdated(record, now_s))

    def _on_heartbeat(self, msg: Any, now_s: float, events: list[Event]) -> None:
        hb: wire.Heartbeat = wire.decode(msg)
        if self.flavour is None:
            fl = flavour_from_heartbeat(hb.autopilot)
            if fl is None:
                return
            self.flavour = fl
            events.append(AutopilotFound(self.target_sysid, self.target_compid, fl))
        prev = self.heartbeat
        self.heartbeat = hb
        self._last_target_hb_s = now_s
        if not self._link_up:
            self._link_up = True
            if prev is not None:
                events.append(LinkRestored())
        events.append(HeartbeatReceived(
            hb, self.flavour.mode_name(hb.custom_mode),
            prev is None or prev.custom_mode != hb.custom_mode,
            prev is None or prev.armed != hb.armed))

    # -- timers ---------------------------------------------------------------------------

    def poll(self, now_s: float) -> list[Event]:
        """Run the timers: heartbeat, link loss, command and mission retries."""
        events: list[Event] = []
        if now_s >= self._next_heartbeat_s:
            self.send(wire.heartbeat(ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                     M.MAV_STATE_ACTIVE))
            self._next_heartbeat_s = now_s + self.config.heartbeat_period_s
        if self._link_up and self._last_target_hb_s is not None:
            silent = now_s - self._last_target_hb_s
            if silent > self.config.link_timeout_s:
                self._link_up = False
                events.append(LinkLost(silent))
        for cmd_id, p in list(self._commands.items()):
            if now_s >= p.deadline_s:
                if p.tries_left <= 0:
                    del self._commands[cmd_id]
                    events.append(CommandTimedOut(cmd_id, p.params))
                    self._next_queued(cmd_id, now_s)
                else:
                    p.tries_left -= 1
                    p.deadline_s = now_s + self.config.command_timeout_s
                    p.msg.confirmation = min(p.msg.confirmation + 1, 255)
                    self.send(p.msg)
        self._poll_params(now_s, events)
        md = self._mission
        if md is not None and now_s >= md.deadline_s:
            if md.tries_left <= 0:
                self._mission = None
                events.append(MissionDownloadFailed(
                    "no MISSION_COUNT" if md.expected < 0 else f"item {md.expected} never came"))
            else:
                md.tries_left -= 1
                md.deadline_s = now_s + self.config.mission_timeout_s
                self.send(md.last_request)
        return events

    @property
    def link_up(self) -> bool:
        return self._link_up

    # -- bytes out ------------------------------------------------------------------------

    def send(self, msg: Any) -> None:
        self.mav.send(msg)
        self.stats.tx_packets += 1

    def outgoing(self) -> list[bytes]:
        """The frames queued since the last call, one MAVLink packet each."""
        return self._outbox.take()

    # -- requests -------------------------------------------------------------------------

    def command(self, command: int, params: tuple[float, ...], now_s: float,
                queue: bool = False) -> None:
        """COMMAND_LONG to the target, resent until acknowledged (CommandAcked) or the retries
        run out (CommandTimedOut). A newer request for the same command replaces the old,
        unless ``queue``: then it waits until the pending one is answered, so that each
        COMMAND_ACK (which names only the command) is known to answer these params."""
        if queue and command in self._commands:
            self._queued.setdefault(command, []).append(params)
            return
        msg = wire.command_long(self.target_sysid, self.target_compid, command, 0, *params)
        self._commands[command] = _PendingCommand(
            msg, now_s + self.config.command_timeout_s, self.config.command_retries, params)
        self.send(msg)

    def _next_queued(self, command: int, now_s: float) -> None:
        waiting = self._queued.get(command)
        if waiting:
            self.command(command, waiting.pop(0), now_s)

    def cancel_command(self, command: int) -> bool:
        """Stop retrying ``command`` (e.g. a DO_SET_MODE the flight logic no longer wants);
        True if one was pending. No event: the caller knows."""
        return self._commands.pop(command, None) is not None

    def set_message_interval(self, msg_id: int, rate_hz: float, now_s: float) -> None:
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval_us), now_s,
                     queue=True)

    def command_pending(self, command: int) -> bool:
        return command in self._commands

    def start_mission_download(self, now_s: float) -> None:
        md = _MissionDownload(tries_left=self.config.mission_retries)
        md.last_request = M.MAVLink_mission_request_list_message(
            self.target_sysid, self.target_compid, M.MAV_MISSION_TYPE_MISSION)
        md.deadline_s = now_s + self.config.mission_timeout_s
        self._mission = md
        self.send(md.last_request)

    @property
    def mission_download_active(self) -> bool:
        return self._mission is not None

    def _request_item(self, md: _MissionDownload, now_s: float) -> None:
        md.last_request = M.MAVLink_mission_request_int_message(
            self.target_sysid, self.target_compid, md.expected, M.MAV_MISSION_TYPE_MISSION)
        md.deadline_s = now_s + self.config.mission_timeout_s
        md.tries_left = self.config.mission_retries
        self.send(md.last_request)

    def _on_mission(self, msg: Any, now_s: float, events: list[Event]) -> None:
        md = self._mission
        if md is None or getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
            return
        msg_id = msg.get_msgId()
        if msg_id == M.MAVLINK_MSG_ID_MISSION_COUNT:
            if md.expected >= 0:
                return  # a duplicate: already downloading
            md.count = msg.count
            if md.count == 0:
                self._finish_mission(md, events)
                return
            md.expected = 0
            self._request_item(md, now_s)
        elif msg_id in (M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM):
            if msg.seq != md.expected:
                return  # duplicate or out of order: the timer re-requests the expected one
            record = wire.decode(msg)
            md.items.append(record)
            md.expected += 1
            if md.expected >= md.count:
                self._finish_mission(md, events)
            else:
                self._request_item(md, now_s)

    def _finish_mission(self, md: _MissionDownload, events: list[Event]) -> None:
        self.send(M.MAVLink_mission_ack_message(self.target_sysid, self.target_compid,
                                                M.MAV_MISSION_ACCEPTED,
                                                M.MAV_MISSION_TYPE_MISSION))
        self._mission = None
        events.append(MissionDownloaded(tuple(md.items)))

    # -- parameters -----------------------------------------------------------------------

    def read_params(self, names: tuple[str, ...], now_s: float) -> None:
        """PARAM_REQUEST_READ for each name, repeated for those still missing every
        ``param_retry_s``, until all have come or ``param_timeout_s`` has passed: then one
        ParamsRead event. A newer call replaces an unfinished one."""
        self._params = _ParamRead(tuple(names), now_s + self.config.param_timeout_s,
                                  now_s + self.config.param_retry_s)
        for name in names:
            self.send(wire.param_request_read(self.target_sysid, self.target_compid, name))
        if not names:
            self._params.deadline_s = now_s

    @property
    def params_pending(self) -> bool:
        return self._params is not None

    def _on_param_value(self, msg: Any, events: list[Event]) -> None:
        pr = self._params
        if pr is None:
            return
        pv = wire.decode(msg)
        if pv.name not in pr.names or not math.isfinite(pv.value):
            return
        bytewise = self.flavour is not None and self.flavour.name == "px4"
        pr.values[pv.name] = wire.param_as_number(pv, bytewise)
        if len(pr.values) == len(pr.names):
            self._params = None
            events.append(ParamsRead(dict(pr.values), ()))

    def _poll_params(self, now_s: float, events: list[Event]) -> None:
        pr = self._params
        if pr is None:
            return
        missing = tuple(n for n in pr.names if n not in pr.values)
        if now_s >= pr.deadline_s:
            self._params = None
            events.append(ParamsRead(dict(pr.values), missing))
        elif now_s >= pr.next_retry_s:
            pr.next_retry_s = now_s + self.config.param_retry_s
            for name in missing:
                self.send(wire.param_request_read(self.target_sysid, self.target_compid, name))
