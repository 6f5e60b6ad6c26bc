"""The flight logic's configuration (frozen) and counters."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from companion.core.guidance import BankLimits
from companion.core.laws import Law, LqrLaw
from companion.mavlink.wire import M, MissionItem

DEFAULT_TELEMETRY_HZ = {
    # HEARTBEAT at 10 Hz: a pilot's mode change is seen within 100 ms, not a second
    # (ArduPilot and PX4 both take SET_MESSAGE_INTERVAL for it; a refusal is announced)
    M.MAVLINK_MSG_ID_HEARTBEAT: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}


@dataclass(frozen=True)
class FailsafeConfig:
    """What the companion does when something goes wrong; each is announced (status line,
    log, STATUSTEXT to the GCS).

    stale_action: "stop" (let the autopilot's own timeout act: ArduPlane GUIDED_TIMEOUT,
      PX4 COM_OF_LOSS_T), "wings_level" (roll 0 setpoints for wings_level_s, then stop), or
      "mode" (ask for stale_mode: LOITER or RTL); see :class:`~companion.flight.states.StaleAction`.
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


@dataclass(frozen=True)
class EngageConfig:
    """When the companion may take the vehicle (:mod:`companion.flight.airborne`).

    min_height_m: height above home, m; min_airspeed_frac: share of the cruise airspeed (a stall
    margin); climb_done_m_s: in a take-off mode, the climb-out is over below this climb rate;
    modes: the autopilot modes ``engage = true`` asks for the guided mode from (manual modes
    and failsafe modes like RTL are never in it by default).
    """

    min_height_m: float = 30.0
    min_airspeed_frac: float = 0.75
    climb_done_m_s: float = 1.0
    modes: tuple[str, ...] = ("AUTO", "LOITER", "TAKEOFF", "AUTO_MISSION", "AUTO_LOITER",
                              "AUTO_TAKEOFF")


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
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    trace_capacity: int = 40_000  # fixes kept for the flight's metrics (27 min at 25 Hz)
    read_autopilot_params: bool = True  # read them at start: companion.flight.autopilot_params
    unset: frozenset[str] = frozenset()  # config values left to the autopilot's parameters
    live_values_hz: float = 5.0  # NAMED_VALUE_FLOAT to the GCS while guiding (0 = none)
    engage_policy: EngageConfig = field(default_factory=EngageConfig)
    # a pilot took the vehicle (this or an earlier process, from the shell's state file):
    # never ask for the guided mode until the pilot hands back
    pilot_has_control: bool = False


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
