"""The flight logic's configuration (frozen) and counters."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from companion.config.run_schema import (
    COMPANION_SCHEMA,
    ENGAGE_SCHEMA,
    FAILSAFE_SCHEMA,
    TELEMETRY_SCHEMA,
    default,
)
from companion.config.settings import PathLimits
from companion.core.guidance import BankLimits
from companion.core.laws import Law, LqrLaw
from companion.mavlink.wire import M, MissionItem

DEFAULT_TELEMETRY_HZ = {
    # HEARTBEAT at 10 Hz: a pilot's mode change is seen within 100 ms, not a second
    # (ArduPilot and PX4 both take SET_MESSAGE_INTERVAL for it; a refusal is announced)
    M.MAVLINK_MSG_ID_HEARTBEAT: default(TELEMETRY_SCHEMA, "heartbeat_hz"),
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: default(TELEMETRY_SCHEMA, "extended_sys_state_hz"),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: default(TELEMETRY_SCHEMA, "position_hz"),
    M.MAVLINK_MSG_ID_ATTITUDE: default(TELEMETRY_SCHEMA, "attitude_hz"),
    M.MAVLINK_MSG_ID_VFR_HUD: default(TELEMETRY_SCHEMA, "vfr_hud_hz"),
    M.MAVLINK_MSG_ID_MISSION_CURRENT: default(TELEMETRY_SCHEMA, "mission_current_hz"),
    M.MAVLINK_MSG_ID_HOME_POSITION: default(TELEMETRY_SCHEMA, "home_position_hz"),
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

    stale_action: str = default(FAILSAFE_SCHEMA, "stale_action")
    stale_mode: str = default(FAILSAFE_SCHEMA, "stale_mode")
    wings_level_s: float = default(FAILSAFE_SCHEMA, "wings_level_s")
    abort_xtrack_m: float = default(FAILSAFE_SCHEMA, "abort_xtrack_m")
    abort_mode: str = default(FAILSAFE_SCHEMA, "abort_mode")
    max_ground_speed_m_s: float = default(FAILSAFE_SCHEMA, "max_ground_speed_m_s")
    max_jump_m: float = default(FAILSAFE_SCHEMA, "max_jump_m")


@dataclass(frozen=True)
class EngageConfig:
    """When the companion may take the vehicle (:mod:`companion.flight.airborne`).

    min_height_m: height above home, m; min_airspeed_frac: share of the cruise airspeed (a stall
    margin); climb_done_m_s: in a take-off mode, the climb-out is over below this climb rate;
    modes: the autopilot modes ``engage = true`` asks for the guided mode from (manual modes
    and failsafe modes like RTL are never in it by default).
    """

    min_height_m: float = default(ENGAGE_SCHEMA, "min_height_m")
    min_airspeed_frac: float = default(ENGAGE_SCHEMA, "min_airspeed_frac")
    climb_done_m_s: float = default(ENGAGE_SCHEMA, "climb_done_m_s")
    modes: tuple[str, ...] = tuple(default(ENGAGE_SCHEMA, "modes").split(","))


@dataclass(frozen=True)
class CompanionConfig:
    law: Law = field(default_factory=LqrLaw)
    bank: BankLimits = field(default_factory=BankLimits)
    turn_radius_m: float = 0.0  # arcs between legs for the laws that fly them (0: none)
    geodesy: str = "wgs84"  # the local frame's model (companion.core.geo): wgs84 | spherical
    setpoint_rate_hz: float = default(COMPANION_SCHEMA, "setpoint_rate_hz")
    stale_after_s: float = default(COMPANION_SCHEMA, "stale_after_s")
    telemetry_hz: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_TELEMETRY_HZ))
    path_source: str = "autopilot"  # autopilot | items (file) | mission (config, local NED)
    mission_items: tuple[MissionItem, ...] = ()
    local_mission: Any = None  # companion.core.path.Mission for path_source == "mission"
    origin: tuple[float, float, float] | None = None  # lat, lon, alt of the local frame
    default_loiter_radius_m: float = default(COMPANION_SCHEMA, "default_loiter_radius_m")
    engage: bool = default(COMPANION_SCHEMA, "engage")
    prestream_s: float = default(COMPANION_SCHEMA, "prestream_s")
    cruise_airspeed_m_s: float = default(COMPANION_SCHEMA, "cruise_airspeed_m_s")
    cruise_alt_m: float | None = None  # PX4 hold; None: the relative altitude at engage
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    trace_capacity: int = 40_000  # fixes kept for the flight's metrics (27 min at 25 Hz)
    read_autopilot_params: bool = default(COMPANION_SCHEMA, "read_autopilot_params")
    unset: frozenset[str] = frozenset()  # config values left to the autopilot's parameters
    live_values_hz: float = default(COMPANION_SCHEMA, "live_values_hz")  # 0 = none
    engage_policy: EngageConfig = field(default_factory=EngageConfig)
    # a pilot took the vehicle (this or an earlier process, from the shell's state file):
    # never ask for the guided mode until the pilot hands back
    pilot_has_control: bool = False
    path_limits: PathLimits = field(default_factory=PathLimits)  # the feasibility check's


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
    setpoints_refused: int = 0  # failed the check just before encoding: never sent
    commanded_s: float = 0.0  # time spent commanding
