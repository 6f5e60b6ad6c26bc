"""The sans-IO MAVLink session: fed bytes and the current time, it hands back typed events and
queues the bytes to send. No sockets, no clock reads, no sleeping (the h11 / aioquic pattern):
:meth:`MavlinkSession.get_timer` says when it next needs to run, and the shell calls
:meth:`MavlinkSession.handle_timer` then (or earlier; it is idempotent).

It owns the MAVLink 2 codec (pymavlink's, robust parsing), sequence numbers, the 1 Hz
heartbeat, command retries, the mission download state machine, the link-loss timer and the
autopilot's boot clock (:class:`BootClock`: a time-stamped message is judged by the autopilot's
own clock; one older than ``max_age_s`` is stale and never handed on, a reboot is time_boot
going back). Flight, replay and the tests drive the same object; the asyncio shells in
:mod:`companion.shells.transport` only move bytes.

Who may talk to us: the target autopilot is pinned (configured sysid/compid, or the first
autopilot-type HEARTBEAT: a vehicle type, not a GCS, onboard computer, camera, gimbal...,
autopilot not INVALID); frames from any other system or component are dropped and counted,
never turned into events, with one exception: a setpoint addressed to our autopilot by someone
else is reported (:class:`OtherControllerSeen`). Every decoded message passes the validation
boundary (:func:`companion.mavlink.wire.decode`); one that fails is dropped and counted in
``stats.dropped`` under its reason. Every setpoint is checked before it is encoded
(:meth:`MavlinkSession.send_attitude_target`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

from companion.config.run_schema import COMPANION_SCHEMA, CONNECTION_SCHEMA, default
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour, flavour_from_heartbeat
from companion.mavlink.wire import M

ONBOARD_CONTROLLER = M.MAV_TYPE_ONBOARD_CONTROLLER

# HEARTBEAT types that are a component, not the vehicle: never pinned as the autopilot
NOT_A_VEHICLE = frozenset(getattr(M, f"MAV_TYPE_{n}") for n in (
    "GCS", "ONBOARD_CONTROLLER", "GIMBAL", "ADSB", "CAMERA", "CHARGING_STATION", "FLARM",
    "SERVO", "ODID", "BATTERY", "PARACHUTE", "LOG", "OSD", "IMU", "GPS", "WINCH", "GENERIC",
    "ANTENNA_TRACKER", "GRIPPER", "ILLUMINATOR"))

# someone else commanding the vehicle: setpoint messages addressed to our autopilot
SETPOINT_MSG_IDS = frozenset((M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
                              M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
                              M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT))

TIMED_MSG_IDS = frozenset((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
                           M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT))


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
    """record: a validated wire record (GlobalPosition, Attitude, VfrHud, NavOutput,
    MissionCurrent, PositionTarget, SysStatus, ExtendedSysState, HomePosition); t_s: the
    session time it arrived; age_s: for a time-stamped record (TIMED_MSG_IDS), how long before
    its arrival the autopilot stamped it beyond the least delayed message (:class:`BootClock`;
    at most the session's ``max_age_s``: older ones are never handed on), 0 for the others."""

    record: Any
    t_s: float
    age_s: float = 0.0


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


class CancelReason(enum.Enum):
    MODE_REACHED = "the requested mode is shown"
    MODE_CHANGED = "the mode changed for another reason (a pilot, a failsafe)"
    REQUESTED = "cancelled by the flight logic"


@dataclass(frozen=True, slots=True)
class CommandCancelled:
    """A pending command's retries stopped before an ack. For DO_SET_MODE: the HEARTBEAT showed
    the requested mode (MODE_REACHED), or another mode change came first (MODE_CHANGED: a
    pilot's or a failsafe's; a retry must never undo it)."""

    command: int
    reason: CancelReason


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


@dataclass(frozen=True, slots=True)
class OtherControllerSeen:
    """Another controller is commanding our autopilot: a setpoint message (msg_type) addressed
    to it from sysid/compid, e.g. a second companion seen through a router. Reported when a
    source is first seen, and again after it was silent for the link-loss time. The flight
    logic must not engage (or keep commanding) while one is active: see
    ``MavlinkSession.other_controllers``. same_ids: it uses our own sysid/compid (two
    companions with the default ids); we never hear our own frames, so it is not us."""

    sysid: int
    compid: int
    msg_type: str
    same_ids: bool


@dataclass(frozen=True, slots=True)
class OtherControllerGone:
    sysid: int
    compid: int


@dataclass(frozen=True, slots=True)
class AutopilotRebooted:
    """time_boot_ms went back: the autopilot restarted (its missions, modes and streams may
    have changed)."""

    time_boot_s: float
    expected_time_boot_s: float


@dataclass(frozen=True, slots=True)
class TelemetryStale:
    """A time-stamped message came older than ``max_age_s`` by the autopilot's clock (a
    backlogged radio, a stalled link or process delivering old messages): it and every stale
    one after it are dropped, counted in ``stats.stale``; said once, at the first of a run."""

    msg_type: str
    age_s: float
    max_age_s: float


@dataclass(frozen=True, slots=True)
class TelemetryOnTime:
    """Every kind that went stale is on time again; ``dropped``: stale messages in between."""

    dropped: int


Event = (AutopilotFound | HeartbeatReceived | TelemetryUpdated | CommandAcked | CommandTimedOut
         | CommandCancelled | MissionDownloaded | MissionDownloadFailed | LinkLost
         | LinkRestored | StatusText | OtherControllerSeen | OtherControllerGone
         | AutopilotRebooted | ParamsRead | TelemetryStale | TelemetryOnTime)


# ---- configuration and counters ------------------------------------------------------------

@dataclass(frozen=True)
class SessionConfig:
    own_sysid: int = default(CONNECTION_SCHEMA, "sysid")
    own_compid: int = default(CONNECTION_SCHEMA, "compid")  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_sysid: int = 0  # 0: the first autopilot heard
    target_compid: int = 0  # 0: the component of the first autopilot-type heartbeat
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = default(COMPANION_SCHEMA, "link_timeout_s")
    command_timeout_s: float = 1.0
    command_retries: int = 3
    mission_timeout_s: float = 1.0
    mission_retries: int = 5
    param_timeout_s: float = 3.0  # read_params: the deadline for all answers
    param_retry_s: float = 0.5  # re-request the missing ones this often until then
    boot_clock_tolerance_s: float = 1.0  # time_boot off the expected by more: a jump
    max_age_s: float = default(COMPANION_SCHEMA, "max_telemetry_age_s")  # older: stale
    boot_clock_drift: float = 1e-3  # s/s the autopilot's clock may run slow (BootClock)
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
    partial_datagrams: int = 0  # a datagram ending inside a frame (dropped, never carried)
    dropped: dict[str, int] = field(default_factory=dict)  # invalid fields, by reason
    out_of_order: int = 0  # time_boot at or before the last of its kind (a duplicate)
    clock_jumps: int = 0  # time_boot off the expected: re-anchored
    stale: int = 0  # time_boot older than max_age_s by the autopilot's clock: dropped
    reboots: int = 0
    setpoints_refused: dict[str, int] = field(default_factory=dict)  # by reason
    other_controller_frames: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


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


class BootClock:
    """The autopilot's time_boot against session time, as an offset (time_boot - now) taken
    from the least delayed message: a message may arrive late (link delay, a backlogged
    radio, a stalled process), never early. Verdicts, per message:

    - behind the last of its kind by more than ``tolerance_s``, or behind it at all after
      more than ``tolerance_s`` without any time-stamped message (an autopilot that restarted
      and is heard again at about the uptime last heard): time_boot went back, a **reboot**,
      re-anchored; unless it fits the clock from before a jump ahead, which is then restored
      (the jump was an outlier). A kind not seen since the anchor has no last of its own: it
      goes back only after such a silence or to a clock from before a jump; behind the
      newest of the others without either it is only late (a kind delayed more than the
      others, judged by its age: read as a reboot it re-anchored the clock on itself and was
      handed on as fresh, and the others' next message, early on that clock, jumped back, so
      both went on with age 0 however late it was);
    - at or just behind the last of its kind: a duplicate or a reordering, **out of order**;
    - early by more than ``tolerance_s``: a **jump**, re-anchored, not thrown away (a single
      frame 9 s ahead costs one re-anchor, and the next real one, which fits the old clock,
      restores it, instead of silencing the companion for 9 s); a jump that fits the clock the
      last restore gave up was no outlier: that clock is taken for good (no return);
    - later than the expected time_boot (now + offset) by more than ``max_age_s``: **stale**,
      never used for guidance, and not a reboot: a stall followed by a burst of old messages
      is only late, however late (the old rule, behind by more than a fixed ``late_s`` of 3 s
      = a reboot, re-anchored the clock on the delayed burst and steered on fixes up to 3 s
      old as if fresh);
    - else **ok**.

    What the age (``age_s``: expected - time_boot, >= 0) measures: the message's delay beyond
    that of the least delayed recent message, by the autopilot's own clock. ArduPilot stamps
    GLOBAL_POSITION_INT and ATTITUDE when it packs them for sending (GCS_Common.cpp
    ``send_global_position_int``/``send_attitude``: ``AP_HAL::millis()``), so the age is the
    time spent in its output buffer, the radio and our input beyond the best case; PX4
    stamps them with the estimate's own time (mavlink streams GLOBAL_POSITION_INT.hpp,
    ``gpos.timestamp / 1000``; ATTITUDE.hpp ``att.timestamp``), so there it also counts the
    estimate's wait for its stream slot; POSITION_TARGET_GLOBAL_INT is stamped when sent by
    both. The least delayed message's own delay (a link's fixed latency) is not counted.

    The two clocks drift (crystals, ~100 ppm; a SITL behind real time): the offset is the
    least delayed message's, and may slide back at ``drift_per_s`` (s per s, 1e-3 by default:
    10 times a crystal's drift) between them, so a slower autopilot clock is followed, never
    read as stale, while a stall of S s lowers it by only drift_per_s * S (1.5 ms after 1.5 s).
    A faster autopilot clock is followed by the max itself. A queue that grows slower than
    drift_per_s goes unseen: at 1 ms/s it takes 500 s to reach 0.5 s."""

    def __init__(self, tolerance_s: float, max_age_s: float = 0.5,
                 drift_per_s: float = 1e-3) -> None:
        self.tolerance_s = tolerance_s
        self.max_age_s = max_age_s
        self.drift_per_s = drift_per_s
        self._offset: float | None = None  # time_boot - now of the least delayed message
        self._offset_t_s = 0.0  # the session time it was taken
        self._heard_s = 0.0  # the session time of the last message checked
        self._previous: tuple[float, float, dict[int, float]] | None = None  # before a jump
        self._abandoned: tuple[float, float, dict[int, float]] | None = None  # given up by
        # the last restore of _previous
        self._last: dict[int, float] = {}
        self.expected_s = math.nan  # the time_boot expected for the last message checked
        self.age_s = 0.0  # the age of the last message checked (0 on a re-anchor)
        # the session's run of stale messages: the kinds stale since their last on-time
        # message, and how many were dropped (said at its start and its end)
        self.stale_kinds: set[int] = set()
        self.stale_dropped = 0

    @classmethod
    def of(cls, cfg: SessionConfig) -> BootClock:
        return cls(cfg.boot_clock_tolerance_s, cfg.max_age_s, cfg.boot_clock_drift)

    def check(self, kind: int, boot_s: float, now_s: float) -> str:
        """"ok", "stale" (drop it from guidance), "out of order" (drop it), "jump" or
        "reboot" (both re-anchored); ``age_s`` and ``expected_s`` describe this message."""
        off = boot_s - now_s
        if self._offset is None:
            self._anchor(kind, boot_s, now_s)
            return "ok"
        expected = self._offset - self.drift_per_s * (now_s - self._offset_t_s)
        self.expected_s = now_s + expected
        silent = now_s - self._heard_s > self.tolerance_s
        self._heard_s = now_s
        last = self._last.get(kind)
        if last is None:  # a kind not seen since the anchor: only a reboot is checked
            if max(self._last.values()) - boot_s > self.tolerance_s and (
                    silent or self._previous is not None):
                return self._went_back(kind, boot_s, now_s)
        elif boot_s <= last:
            if last - boot_s > self.tolerance_s or (silent and boot_s < last):
                return self._went_back(kind, boot_s, now_s)
            return "out of order"
        age = expected - off
        if age < -self.tolerance_s:  # early: the clock jumped ahead
            return self._jumped(kind, boot_s, now_s)
        self._last[kind] = boot_s
        if age > self.max_age_s:
            self.age_s = age
            return "stale"
        if age < 0.0:  # the least delayed yet: the new anchor
            self._offset, self._offset_t_s, age = off, now_s, 0.0
        self.age_s = age
        return "ok"

    def _anchor(self, kind: int, boot_s: float, now_s: float) -> None:
        self._offset, self._offset_t_s, self._last = boot_s - now_s, now_s, {kind: boot_s}
        self._heard_s, self.age_s = now_s, 0.0

    def _jumped(self, kind: int, boot_s: float, now_s: float) -> str:
        """Early by more than the tolerance: re-anchored on it, the clock before kept to
        return to (the jump an outlier); unless it fits the clock the last return gave up:
        then that one was right (a kind delayed more than the others restored the old one),
        kept without return."""
        ab, self._abandoned = self._abandoned, None
        confirmed = ab is not None and abs(
            boot_s - now_s - (ab[0] - self.drift_per_s * (now_s - ab[1]))) <= self.tolerance_s
        self._previous = None if confirmed else self._clock()
        self._anchor(kind, boot_s, now_s)
        return "jump"

    def _clock(self) -> tuple[float, float, dict[int, float]]:
        """The clock as it stands (offset, when taken, the last of each kind); anchored."""
        assert self._offset is not None
        return self._offset, self._offset_t_s, self._last

    def _went_back(self, kind: int, boot_s: float, now_s: float) -> str:
        """time_boot behind its predecessor by more than the tolerance: the clock from
        before a jump ahead again (restored, then judged on it), else a reboot."""
        prev, self._previous = self._previous, None
        if prev is not None:
            p_offset, p_t_s, p_last = prev
            p_expected = p_offset - self.drift_per_s * (now_s - p_t_s)
            ref = p_last.get(kind, max(p_last.values()))
            if boot_s - now_s - p_expected <= self.tolerance_s and \
                    ref - boot_s <= self.tolerance_s:
                self._abandoned = self._clock()
                self._offset, self._offset_t_s, self._last = prev
                verdict = self.check(kind, boot_s, now_s)
                return "jump" if verdict == "ok" else verdict
        self._anchor(kind, boot_s, now_s)
        self._abandoned = None
        return "reboot"


class _MissionDownload:
    """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT item by item, each retried on a timer."""

    def __init__(self, session: MavlinkSession, now_s: float) -> None:
        self.s = session
        self.cfg = session.config
        self.expected = -1  # -1: waiting for MISSION_COUNT
        self.count = 0
        self.items: list[wire.MissionItem] = []
        self.tries_left = self.cfg.mission_retries
        self.invalid = ""
        self.request = M.MAVLink_mission_request_list_message(
            session.target_sysid, session.target_compid, M.MAV_MISSION_TYPE_MISSION)
        self.deadline_s = now_s + self.cfg.mission_timeout_s
        self.s.send(self.request)

    def _request_item(self, now_s: float) -> None:
        self.request = M.MAVLink_mission_request_int_message(
            self.s.target_sysid, self.s.target_compid, self.expected, M.MAV_MISSION_TYPE_MISSION)
        self.deadline_s = now_s + self.cfg.mission_timeout_s
        self.tries_left = self.cfg.mission_retries
        self.s.send(self.request)

    def timer(self, now_s: float) -> Event | None:
        if now_s < self.deadline_s:
            return None
        if self.tries_left <= 0:
            if self.expected < 0:
                return MissionDownloadFailed("no MISSION_COUNT")
            why = f" ({self.invalid})" if self.invalid else ""
            return MissionDownloadFailed(f"item {self.expected} never came{why}")
        self.tries_left -= 1
        self.deadline_s = now_s + self.cfg.mission_timeout_s
        self.s.send(self.request)
        return None

    def on_count(self, rec: wire.MissionCount, now_s: float) -> Event | None:
        if rec.mission_type != M.MAV_MISSION_TYPE_MISSION or self.expected >= 0:
            return None  # another mission type, or a duplicate: already downloading
        self.count = rec.count
        if self.count == 0:
            return self._finish()
        self.expected = 0
        self._request_item(now_s)
        return None

    def on_item(self, msg: Any, rec: Any, now_s: float) -> Event | None:
        if getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
            return None
        if msg.seq != self.expected:
            return None  # duplicate or out of order: the timer re-requests the expected one
        if isinstance(rec, wire.Invalid):
            self.invalid = rec.reason  # dropped; re-requested, and named if it never comes
            return None
        self.items.append(rec)
        self.expected += 1
        if self.expected >= self.count:
            return self._finish()
        self._request_item(now_s)
        return None

    def _finish(self) -> Event:
        self.s.send(M.MAVLink_mission_ack_message(self.s.target_sysid, self.s.target_compid,
                                                  M.MAV_MISSION_ACCEPTED,
                                                  M.MAV_MISSION_TYPE_MISSION))
        return MissionDownloaded(tuple(self.items))

    @property
    def next_deadline_s(self) -> float:
        return self.deadline_s


class MavlinkSession:
    def __init__(self, config: SessionConfig | None = None) -> None:
        self.config = config or SessionConfig()
        self._outbox = wire.FrameSink()
        # with a key the codec refuses everything unsigned; _handle decides on unsigned frames
        self.mav = wire.codec(self._outbox, self.config.own_sysid, self.config.own_compid,
                              self.config.signing_key, self.config.signing_unix_time_s)
        self._plain: Any = None  # an unsigned parser for unsigned frames we may accept
        if self.config.signing_key is not None and not self.config.require_signing:
            self._plain = wire.codec(None)
        self.stats = LinkStats()
        self.target_sysid = self.config.target_sysid
        self.target_compid = self.config.target_compid
        self.flavour: Flavour | None = None
        self.heartbeat: wire.Heartbeat | None = None
        self.boot_clock = BootClock.of(self.config)
        self.other_controllers: dict[tuple[int, int], float] = {}  # (sysid, compid): last seen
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
        """Feed received bytes from a stream (TCP, serial): a frame may span calls."""
        self.stats.rx_bytes += len(data)
        msgs = wire.parse(self.mav, data)
        if msgs is None:
            self.stats.bad_frames += 1
            return []
        events: list[Event] = []
        for msg in msgs:
            self._handle(msg, now_s, events)
        return events

    def receive_datagram(self, data: bytes, now_s: float) -> list[Event]:
        """Feed one UDP datagram. A datagram holds whole frames: it is parsed on its own, and a
        partial frame at its end is dropped (counted), never joined to the next datagram.

        On a link without signing, a datagram that is one whole plain frame with a good CRC
        (most telemetry: :func:`wire.parse_frame`) is unpacked without pymavlink's parser, to
        the same message and the same handling; everything else, and everything on a signed
        link (signatures are checked by pymavlink before anything is believed), takes the
        parser."""
        if self.config.signing_key is None:
            msg = wire.parse_frame(data)
            if msg is not None:
                if len(self.mav.buf) > self.mav.buf_index:
                    self.reset_parser()  # a partial frame from receive(): dropped, as below
                self.stats.rx_bytes += len(data)
                events: list[Event] = []
                self._handle(msg, now_s, events)
                return events
        self.reset_parser()
        events = self.receive(data, now_s)
        if self.mav.buf_len() > 0:
            self.stats.partial_datagrams += 1
            self.reset_parser()
        return events

    def reset_parser(self) -> None:
        """Forget any partial frame (a new datagram, a new TCP connection)."""
        for mav in (self.mav, self._plain):
            if mav is not None:
                wire.reset_codec(mav)

    def _handle(self, msg: Any, now_s: float, events: list[Event]) -> None:
        if msg.get_type() == "BAD_DATA":
            if not _unsigned(self, msg, now_s, events):
                self.stats.bad_frames += 1
            return
        if self.record_raw:
            self.rx_raw.append(bytes(msg.get_msgbuf()))
        msg_id = msg.get_msgId()
        if msg_id in SETPOINT_MSG_IDS:
            _other_controller(self, msg, now_s, events)
            return
        if not _from_target(self, msg, msg_id):
            self.stats.foreign_frames += 1
            return
        # acks and mission traffic addressed to a GCS or another component are not ours
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        if (tsys and tsys != self.config.own_sysid) or (tcomp and tcomp != self.config.own_compid):
            self.stats.not_for_us += 1
            if msg_id == M.MAVLINK_MSG_ID_MISSION_ACK:
                # someone else's upload finished: the mission on the vehicle may have changed
                rec = wire.decode(msg)
                if isinstance(rec, wire.MissionAck):
                    events.append(TelemetryUpdated(rec, now_s))
            return
        rec = wire.decode(msg)
        if isinstance(rec, wire.Invalid):
            self.stats.dropped[rec.reason] = self.stats.dropped.get(rec.reason, 0) + 1
            if msg_id in (M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM) \
                    and self._mission is not None:
                self._mission.on_item(msg, rec, now_s)
            return
        if msg_id in TIMED_MSG_IDS:
            _timed(self, msg_id, rec, now_s, events)
            return
        self.stats.rx_packets += 1
        _dispatch(self, msg, rec, now_s, events)

    # -- timers ---------------------------------------------------------------------------

    def get_timer(self) -> float | None:
        """The session time at which :meth:`handle_timer` must next run (heartbeat, link loss,
        command and mission retries, other controllers going quiet); never None once
        created, since the heartbeat is periodic."""
        t = [self._next_heartbeat_s]
        if self._link_up and self._last_target_hb_s is not None:
            t.append(self._last_target_hb_s + self.config.link_timeout_s + 1e-6)
        t += [p.deadline_s for p in self._commands.values()]
        if self._mission is not None:
            t.append(self._mission.next_deadline_s)
        if self._params is not None:
            t.append(min(self._params.deadline_s, self._params.next_retry_s))
        if self.other_controllers:
            t.append(min(self.other_controllers.values()) + self.config.link_timeout_s + 1e-6)
        return min(t)

    def handle_timer(self, now_s: float) -> list[Event]:
        """Run the timers that are due: heartbeat, link loss, command and mission retries."""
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
        _command_timers(self, now_s, events)
        _poll_params(self, now_s, events)
        if self._mission is not None:
            ev = self._mission.timer(now_s)
            if ev is not None:
                self._mission = None
                events.append(ev)
        for key, t in list(self.other_controllers.items()):
            if now_s - t > self.config.link_timeout_s:
                del self.other_controllers[key]
                events.append(OtherControllerGone(*key))
        return events

    poll = handle_timer  # the older name

    @property
    def link_up(self) -> bool:
        return self._link_up

    # -- bytes out ------------------------------------------------------------------------

    def send(self, msg: Any) -> None:
        self.mav.send(msg)
        self.stats.tx_packets += 1

    def send_attitude_target(self, now_s: float, type_mask: int, roll_rad: float,
                             pitch_rad: float, yaw_rad: float, thrust: float,
                             roll_limit_rad: float) -> str | None:
        """SET_ATTITUDE_TARGET to the target, checked just before it is encoded
        (:func:`wire.check_attitude_setpoint`). Returns None when sent, else why it was not:
        nothing is sent, ``stats.setpoints_refused`` counts it, and the flight logic must act
        as on stale telemetry (stop commanding; its failsafe)."""
        q = wire.euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)
        why = wire.check_attitude_setpoint(roll_rad, pitch_rad, yaw_rad, thrust, q,
                                           roll_limit_rad)
        if why is None and not math.isfinite(now_s):
            why = "time not finite"
        if why is not None:
            self.stats.setpoints_refused[why] = self.stats.setpoints_refused.get(why, 0) + 1
            return why
        args = (wire.ms(now_s), self.target_sysid, self.target_compid, type_mask, q)
        if self.config.signing_key is None:  # packed without the message object
            _queue_packed(self, wire.set_attitude_target_frame(self.mav, *args, thrust))
        else:
            self.send(M.MAVLink_set_attitude_target_message(*args, 0.0, 0.0, 0.0, thrust))
        return None

    def send_named_value_float(self, now_s: float, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT (:func:`wire.named_value_float`), to whoever listens."""
        if self.config.signing_key is not None:
            return self.send(wire.named_value_float(now_s, name, value))
        _queue_packed(self, wire.named_value_float_frame(self.mav, now_s, name, value))

    def outgoing(self) -> list[bytes]:
        """The frames queued since the last call, one MAVLink packet each."""
        return self._outbox.take()

    # -- requests -------------------------------------------------------------------------

    def command(self, command: int, params: tuple[float, ...], now_s: float,
                queue: bool = False) -> None:
        """COMMAND_LONG to the target, resent until acknowledged (CommandAcked), cancelled
        (CommandCancelled, see :meth:`cancel_command`; DO_SET_MODE also by any mode change) or
        the retries run out (CommandTimedOut). A newer request for the same command replaces
        the old, unless ``queue``: then it waits until the pending one is answered, so that
        each COMMAND_ACK (which names only the command) is known to answer these params."""
        if queue and command in self._commands:
            self._queued.setdefault(command, []).append(params)
            return
        msg = wire.command_long(self.target_sysid, self.target_compid, command, 0, *params)
        self._commands[command] = _PendingCommand(
            msg, now_s + self.config.command_timeout_s, self.config.command_retries, params)
        self.send(msg)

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
        self._mission = _MissionDownload(self, now_s)

    @property
    def mission_download_active(self) -> bool:
        return self._mission is not None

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


def _queue_packed(s: MavlinkSession, frame: bytes) -> None:
    """A frame packed by :func:`wire.pack_frame` (unsigned links only), queued as send
    queues one."""
    s._outbox.write(frame)
    s.stats.tx_packets += 1


def _unsigned(s: MavlinkSession, msg: Any, now_s: float, events: list[Event]) -> bool:
    """A BAD_DATA from the signing check: forged, refused, or accepted unsigned."""
    if s.config.signing_key is None or not wire.failed_signing(msg):
        return False
    data = bytes(msg.data)
    if data[:1] == b"\xfd" and len(data) > 2 and data[2] & 1:
        s.stats.forged_frames += 1
        return True
    if s._plain is None:
        s.stats.unsigned_refused += 1
        return True
    plain = s._plain.parse_buffer(data) or []
    if plain and plain[0].get_type() != "BAD_DATA":
        s.stats.unsigned_accepted += 1
        s._handle(plain[0], now_s, events)
        return True
    return False


def _from_target(s: MavlinkSession, msg: Any, msg_id: int) -> bool:
    """Pins the autopilot on its first autopilot-type heartbeat; True for its frames."""
    src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
    if s.target_sysid and src_sys != s.target_sysid:
        return False
    if s.target_sysid and s.target_compid:
        if src_comp != s.target_compid:
            return False
        return msg_id != M.MAVLINK_MSG_ID_HEARTBEAT or _autopilot_type(msg)
    if msg_id != M.MAVLINK_MSG_ID_HEARTBEAT or not _autopilot_type(msg):
        return False
    s.target_sysid = src_sys
    s.target_compid = s.target_compid or src_comp
    return src_comp == s.target_compid


def _timed(s: MavlinkSession, msg_id: int, rec: Any, now_s: float,
           events: list[Event]) -> None:
    """A time-stamped record: the boot clock's verdict, then handed on with its age, unless
    stale or out of order."""
    c = s.boot_clock
    verdict = c.check(msg_id, rec.time_boot_s, now_s)
    if verdict == "ok":
        if c.stale_kinds:
            _on_time_again(s, msg_id, events)
    elif verdict == "stale":
        s.stats.stale += 1
        c.stale_dropped += 1
        if not c.stale_kinds:  # the first of a run: said once
            events.append(TelemetryStale(M.mavlink_map[msg_id].msgname, c.age_s, c.max_age_s))
        c.stale_kinds.add(msg_id)
        return
    elif verdict == "out of order":
        s.stats.out_of_order += 1
        return
    else:
        if verdict == "jump":
            s.stats.clock_jumps += 1
        else:
            s.stats.reboots += 1
            events.append(AutopilotRebooted(rec.time_boot_s, c.expected_s))
        if c.stale_kinds:
            _on_time_again(s, msg_id, events)
    s.stats.rx_packets += 1
    events.append(TelemetryUpdated(rec, now_s, c.age_s))


def _on_time_again(s: MavlinkSession, msg_id: int, events: list[Event]) -> None:
    """A kind is on time again; when the last stale kind is, the run of stale ones ends."""
    c = s.boot_clock
    c.stale_kinds.discard(msg_id)
    if not c.stale_kinds:
        events.append(TelemetryOnTime(c.stale_dropped))
        c.stale_dropped = 0


def _other_controller(s: MavlinkSession, msg: Any, now_s: float, events: list[Event]) -> None:
    """A setpoint not from us (we never hear our own) addressed to our autopilot."""
    tsys = getattr(msg, "target_system", 0)
    tcomp = getattr(msg, "target_component", 0)
    if not s.target_sysid or tsys != s.target_sysid or (
            tcomp and s.target_compid and tcomp != s.target_compid):
        s.stats.foreign_frames += 1
        return
    s.stats.other_controller_frames += 1
    key = (msg.get_srcSystem(), msg.get_srcComponent())
    if key not in s.other_controllers:
        same = key == (s.config.own_sysid, s.config.own_compid)
        events.append(OtherControllerSeen(key[0], key[1], msg.get_type(), same))
    s.other_controllers[key] = now_s


def _mode_changed(s: MavlinkSession, custom_mode: int, events: list[Event]) -> None:
    """Any mode change ends a pending DO_SET_MODE: it either shows what we asked for, or
    somebody else (a pilot, a failsafe) chose another mode, which a retry must not undo."""
    p = s._commands.get(M.MAV_CMD_DO_SET_MODE)
    if p is None or s.flavour is None:
        return
    asked = s.flavour.custom_mode_from_params(p.msg.param2, p.msg.param3)
    del s._commands[M.MAV_CMD_DO_SET_MODE]
    reason = CancelReason.MODE_REACHED if asked == custom_mode else CancelReason.MODE_CHANGED
    events.append(CommandCancelled(M.MAV_CMD_DO_SET_MODE, reason))


def _next_queued(s: MavlinkSession, command: int, now_s: float) -> None:
    waiting = s._queued.get(command)
    if waiting:
        s.command(command, waiting.pop(0), now_s)


def _on_param_value(s: MavlinkSession, pv: wire.ParamValue, events: list[Event]) -> None:
    pr = s._params
    if pr is None or pv.name not in pr.names:
        return
    # checked after decoding: a PX4 integer below zero travels as a NaN's bit pattern
    bytewise = s.flavour is not None and s.flavour.name == "px4"
    value = wire.param_as_number(pv, bytewise)
    if not math.isfinite(value):
        return
    pr.values[pv.name] = value
    if len(pr.values) == len(pr.names):
        s._params = None
        events.append(ParamsRead(dict(pr.values), ()))


def _poll_params(s: MavlinkSession, now_s: float, events: list[Event]) -> None:
    pr = s._params
    if pr is None:
        return
    missing = tuple(n for n in pr.names if n not in pr.values)
    if now_s >= pr.deadline_s:
        s._params = None
        events.append(ParamsRead(dict(pr.values), missing))
    elif now_s >= pr.next_retry_s:
        pr.next_retry_s = now_s + s.config.param_retry_s
        for name in missing:
            s.send(wire.param_request_read(s.target_sysid, s.target_compid, name))


def _command_timers(s: MavlinkSession, now_s: float, events: list[Event]) -> None:
    """Resend the commands due (confirmation + 1), or give them up (CommandTimedOut)."""
    for cmd_id, p in list(s._commands.items()):
        if now_s >= p.deadline_s:
            if p.tries_left <= 0:
                del s._commands[cmd_id]
                events.append(CommandTimedOut(cmd_id, p.params))
                _next_queued(s, cmd_id, now_s)
            else:
                p.tries_left -= 1
                p.deadline_s = now_s + s.config.command_timeout_s
                p.msg.confirmation = min(p.msg.confirmation + 1, 255)
                s.send(p.msg)


def _dispatch(s: MavlinkSession, msg: Any, rec: Any, now_s: float, events: list[Event]) -> None:
    if isinstance(rec, wire.Heartbeat):
        _on_heartbeat(s, rec, now_s, events)
    elif isinstance(rec, wire.CommandAck):
        if rec.result == M.MAV_RESULT_IN_PROGRESS:
            return  # a final ack follows (MAVLink command protocol)
        p = s._commands.pop(rec.command, None)
        events.append(CommandAcked(rec.command, rec.result, p.params if p else ()))
        _next_queued(s, rec.command, now_s)
    elif isinstance(rec, wire.ParamValue):
        _on_param_value(s, rec, events)
    elif isinstance(rec, wire.StatusTextRecord):
        events.append(StatusText(rec.severity, rec.text))
    elif isinstance(rec, wire.MissionCount | wire.MissionItem):
        md = s._mission
        if md is not None:
            ev = (md.on_count(rec, now_s) if isinstance(rec, wire.MissionCount)
                  else md.on_item(msg, rec, now_s))
            if ev is not None:
                s._mission = None
                events.append(ev)
    elif isinstance(rec, wire.MissionAck):
        pass
    elif rec is not None:
        events.append(TelemetryUpdated(rec, now_s))


def _on_heartbeat(s: MavlinkSession, hb: wire.Heartbeat, now_s: float, events: list[Event]) -> None:
    if s.flavour is None:
        fl = flavour_from_heartbeat(hb.autopilot)
        if fl is None:
            return
        s.flavour = fl
        events.append(AutopilotFound(s.target_sysid, s.target_compid, fl))
    prev = s.heartbeat
    s.heartbeat = hb
    s._last_target_hb_s = now_s
    if not s._link_up:
        s._link_up = True
        if prev is not None:
            events.append(LinkRestored())
    mode_changed = prev is None or prev.custom_mode != hb.custom_mode
    if mode_changed and prev is not None:
        _mode_changed(s, hb.custom_mode, events)
    events.append(HeartbeatReceived(hb, s.flavour.mode_name(hb.custom_mode),
                                    mode_changed, prev is None or prev.armed != hb.armed))


def _autopilot_type(msg: Any) -> bool:
    """A HEARTBEAT from the vehicle's autopilot, not from a camera, gimbal, GCS, companion..."""
    return (msg.autopilot != M.MAV_AUTOPILOT_INVALID and msg.type not in NOT_A_VEHICLE
            and flavour_from_heartbeat(msg.autopilot) is not None)
