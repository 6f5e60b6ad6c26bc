"""What differs between ArduPlane and PX4 on the wire, with the source of each fact.

ArduPlane (ArduPlane/mode.h, GCS_Mavlink.cpp):
- HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA (3), type MAV_TYPE_FIXED_WING (1);
  custom_mode is the mode number: MANUAL 0, CIRCLE 1, FBWA 5, AUTO 10, RTL 11, LOITER 12,
  GUIDED 15.
- SET_ATTITUDE_TARGET is honoured only in GUIDED. ArduPlane inverts type_mask and uses
  ``attitude_mask = ~type_mask & 0b10000111``: roll is forced when ``attitude_mask & 0b10000001``
  or ``attitude_mask == 0b10000000`` (likewise pitch with bit 1, yaw with bit 2); throttle is
  forced when ``~type_mask & 0b01000000``. So type_mask 198 (0b11000110: ignore attitude,
  pitch rate, yaw rate, throttle) forces roll alone and leaves pitch and throttle to TECS.
  Each forced axis is held 3 s after the last message (Plane::calc_nav_roll, GUIDED_TIMEOUT),
  then GUIDED's own navigation (a loiter at the point where GUIDED was entered) takes over.
- Mode change: MAV_CMD_DO_SET_MODE param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = mode.

PX4 (src/modules/commander/px4_custom_mode.h, mavlink_receiver.cpp):
- HEARTBEAT autopilot MAV_AUTOPILOT_PX4 (12); custom_mode = main_mode << 16 | sub_mode << 24;
  main modes MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub
  modes READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6. OFFBOARD = 393216.
- SET_ATTITUDE_TARGET: attitude used unless ATTITUDE_IGNORE (bit 7); thrust from ``thrust``
  unless THROTTLE_IGNORE (bit 6). type_mask 7 (ignore the three body rates) sends attitude
  and thrust. PX4 runs no TECS in attitude offboard: the companion owns pitch and thrust.
- OFFBOARD is refused (MAV_RESULT_TEMPORARILY_REJECTED) without a setpoint stream of at least
  2 Hz already running; COM_OF_LOSS_T (default 1 s) after the stream stops, the failsafe
  COM_OBL_RC_ACT acts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.mavlink.wire import UINT16_MAX, M

ARDUPLANE_MODES = {0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO",
                   5: "FBWA", 6: "FBWB", 7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL",
                   12: "LOITER", 13: "TAKEOFF", 14: "AVOID_ADSB", 15: "GUIDED", 16: "INITIALISING",
                   17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND", 21: "QRTL",
                   22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL", 25: "LOITER_ALT_QLAND"}
ARDUPLANE_GUIDED = 15
# ArduCopter/mode.h and ArduSub/mode.h, enum class Mode::Number (replay labels their logs;
# the companion flies only ArduPlane and PX4)
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                    5: "LOITER", 6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT",
                    14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                    23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
                    27: "AUTO_RTL", 28: "TURTLE", 29: "RATE_ACRO"}
ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE",
                 9: "SURFACE", 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}
# HEARTBEAT.type of each ArduPilot vehicle (GCS_MAVLINK::frame_type of Copter and Sub)
COPTER_TYPES = frozenset({M.MAV_TYPE_QUADROTOR, M.MAV_TYPE_COAXIAL, M.MAV_TYPE_HELICOPTER,
                          M.MAV_TYPE_HEXAROTOR, M.MAV_TYPE_OCTOROTOR, M.MAV_TYPE_TRICOPTER,
                          M.MAV_TYPE_DODECAROTOR, M.MAV_TYPE_DECAROTOR})
PLANE_TYPES = frozenset({M.MAV_TYPE_FIXED_WING} | {
    getattr(M, n) for n in dir(M) if n.startswith("MAV_TYPE_VTOL")})
ARDUPLANE_AUTO = 10
ARDUPLANE_LOITER = 12
ARDUPLANE_RTL = 11
ARDUPLANE_ROLL_ONLY_MASK = 0b11000110  # 198: roll forced, pitch and throttle left to TECS

PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
            7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_SUB_LOITER = 3
PX4_SUB_MISSION = 4
PX4_SUB_RTL = 5
PX4_ATTITUDE_MASK = 0b00000111  # 7: attitude and thrust, no body rates


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_split(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


PX4_OFFBOARD = px4_custom_mode(PX4_MAIN_OFFBOARD)


@dataclass(frozen=True)
class LoiterRule:
    """When a loiter item is complete, in one autopilot's words.

    reach_margin_m: the circle counts as reached within this distance outside its radius
      (ArduPlane: the L1 switch from capture to circle, AP_L1_Control::update_loiter, close
      to the circle; PX4: NAV_ACC_RAD 10 m, mission_block.cpp
      MissionBlock::is_mission_item_reached_or_completed).
    alt_tolerance_m: LOITER_TO_ALT's altitude counts as reached within this (PX4
      NAV_FW_ALT_RAD 10 m; ArduPlane Plane::loiter_angle_update, 5 m).
    exit_heading_tol_rad: after the primary goal the vehicle leaves when its course is within
      this of the bearing to the next waypoint (ArduPlane verify_loiter_heading and
      ModeLoiter::isHeadingLinedUp, 10 deg, always; PX4 kCosineExitCourseThreshold, 5 deg,
      only with force_heading: param2 of LOITER_TIME, param1 of LOITER_TO_ALT > 0).
    heading_always: the heading condition applies to every completing loiter (ArduPlane).
    turns_supported: LOITER_TURNS is accepted (PX4 b67c65b refuses it at upload:
      mavlink_mission.cpp parse_mavlink_mission_item, default -> MAV_MISSION_UNSUPPORTED).
    """

    reach_margin_m: float
    alt_tolerance_m: float
    exit_heading_tol_rad: float
    heading_always: bool
    turns_supported: bool


@dataclass(frozen=True)
class MissionRules:
    """How one autopilot numbers, counts and completes its mission.

    home_item: seq 0 is home and is not flown (ArduPilot AP_Mission.h
      AP_MISSION_FIRST_REAL_COMMAND 1, "command #0 reserved to hold home position"); PX4 has
      no home item: seq 0 is flown (navigator/mission.cpp starts at index 0).
    total_excludes_home: MISSION_CURRENT.total leaves home out (ArduPilot GCS_Common.cpp
      GCS_MAVLINK::send_mission_current, "exclude home location from the count"); PX4 sends
      the item count, UINT16_MAX when empty (mavlink_mission.cpp
      MavlinkMissionManager::send_mission_current).
    has_mission_id: MISSION_CURRENT.mission_id is the mission's CRC32 (PX4, same function);
      ArduPilot leaves it 0.
    loiter: see LoiterRule.
    Also, alike on both: DO_JUMP param1 is the target seq in the autopilot's own numbering,
    param2 the repeat count, -1 for ever (AP_Mission.cpp "repeat count"; PX4 mission.cpp);
    TAKEOFF completes at its altitude (ArduPlane verify_takeoff; PX4 within NAV_ACC_RAD and
    NAV_FW_ALT_RAD); LAND completes only on the ground; LOITER_UNLIM never.
    """

    home_item: bool
    total_excludes_home: bool
    has_mission_id: bool
    loiter: LoiterRule

    @property
    def first_seq(self) -> int:
        return 1 if self.home_item else 0

    def items_from_total(self, total: int | None) -> int | None:
        """The MISSION_COUNT that a MISSION_CURRENT.total implies (what a download returns),
        or None when the field says nothing (absent; 0 is "not supported" on PX4)."""
        if total is None:
            return None
        if self.total_excludes_home:
            # ArduPilot: total = num_commands - 1, so home only is 0 (and nothing stored at
            # all, also sent as 0, is read as home only)
            return total + 1
        if total == UINT16_MAX:
            return 0
        return None if total == 0 else total


ARDUPLANE_RULES = MissionRules(
    home_item=True, total_excludes_home=True, has_mission_id=False,
    loiter=LoiterRule(reach_margin_m=5.0, alt_tolerance_m=5.0,
                      exit_heading_tol_rad=math.radians(10.0), heading_always=True,
                      turns_supported=True))
PX4_RULES = MissionRules(
    home_item=False, total_excludes_home=False, has_mission_id=True,
    loiter=LoiterRule(reach_margin_m=10.0, alt_tolerance_m=10.0,
                      exit_heading_tol_rad=math.radians(5.0), heading_always=False,
                      turns_supported=False))

# Timeouts (seconds). ArduPlane holds a forced axis 3 s after the last SET_ATTITUDE_TARGET
# (ArduPlane/mode_guided.cpp and Attitude.cpp, ``last_forced_rpy_ms ... < 3000``). PX4:
# COM_OF_LOSS_T 1.0 s (commander_params.c) after the stream stops, then COM_OBL_RC_ACT
# (measured 0.99 s on SIH); OFFBOARD needs a stream of at least 2 Hz first.
ARDUPLANE_GUIDED_TIMEOUT_S = 3.0
PX4_OFFBOARD_LOSS_S = 1.0
PX4_OFFBOARD_MIN_RATE_HZ = 2.0


@dataclass(frozen=True)
class Flavour:
    """An autopilot family as the companion sees it: modes, setpoint fields, mission rules,
    the setpoint timeout."""

    name: str  # "arduplane" | "px4" (flown); "arducopter" | "ardusub" | "ardupilot"
    # (other ArduPilot vehicles): replay labels only
    autopilot_id: int
    mission: MissionRules = field(default=ARDUPLANE_RULES)
    setpoint_timeout_s: float = ARDUPLANE_GUIDED_TIMEOUT_S

    def mode_name(self, custom_mode: int) -> str:
        table = _ARDUPILOT_TABLES.get(self.name)
        if table is not None:
            return table.get(custom_mode, f"MODE{custom_mode}")
        main, sub = px4_split(custom_mode)
        name = PX4_MAIN.get(main, f"MAIN{main}")
        if main == PX4_MAIN_AUTO:
            name += "_" + PX4_AUTO_SUB.get(sub, str(sub))
        return name

    def is_guided(self, custom_mode: int) -> bool:
        """The mode in which the companion may fly: ArduPlane GUIDED, PX4 OFFBOARD."""
        if self.name == "arduplane":
            return custom_mode == ARDUPLANE_GUIDED
        return px4_split(custom_mode)[0] == PX4_MAIN_OFFBOARD

    @property
    def guided_custom_mode(self) -> int:
        return ARDUPLANE_GUIDED if self.name == "arduplane" else PX4_OFFBOARD

    @property
    def type_mask(self) -> int:
        return ARDUPLANE_ROLL_ONLY_MASK if self.name == "arduplane" else PX4_ATTITUDE_MASK

    @property
    def needs_pitch_thrust(self) -> bool:
        return self.name == "px4"

    @property
    def needs_prestream(self) -> bool:
        """PX4 refuses OFFBOARD unless setpoints are already streaming."""
        return self.name == "px4"

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE param1..3 for ``custom_mode``."""
        base = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.name == "arduplane":
            return base, float(custom_mode), 0.0
        main, sub = px4_split(custom_mode)
        return base, float(main), float(sub)

    def custom_mode_from_params(self, p2: float, p3: float) -> int:
        if self.name == "arduplane":
            return int(p2)
        return px4_custom_mode(int(p2), int(p3))

    def fallback_mode(self, name: str) -> int:
        """LOITER / RTL / AUTO in this flavour's encoding."""
        if self.name == "arduplane":
            return {"LOITER": ARDUPLANE_LOITER, "RTL": ARDUPLANE_RTL, "AUTO": ARDUPLANE_AUTO}[name]
        sub = {"LOITER": PX4_SUB_LOITER, "RTL": PX4_SUB_RTL, "AUTO": PX4_SUB_MISSION}[name]
        return px4_custom_mode(PX4_MAIN_AUTO, sub)


_ARDUPILOT_TABLES = {"arduplane": ARDUPLANE_MODES, "arducopter": ARDUCOPTER_MODES,
                     "ardusub": ARDUSUB_MODES, "ardupilot": {}}
ARDUPLANE = Flavour("arduplane", M.MAV_AUTOPILOT_ARDUPILOTMEGA)
ARDUCOPTER = Flavour("arducopter", M.MAV_AUTOPILOT_ARDUPILOTMEGA)
ARDUSUB = Flavour("ardusub", M.MAV_AUTOPILOT_ARDUPILOTMEGA)
ARDUPILOT_OTHER = Flavour("ardupilot", M.MAV_AUTOPILOT_ARDUPILOTMEGA)
PX4 = Flavour("px4", M.MAV_AUTOPILOT_PX4, PX4_RULES, PX4_OFFBOARD_LOSS_S)


def ardupilot_xtrack_sign(curvature_1_m: float) -> float:
    """ArduPilot's NAV_CONTROLLER_OUTPUT.xtrack_error is ``A_air % AB`` on legs (+ left of the
    leg, AP_L1_Control) and d - R on loiters. With our ys (+ right, see companion.core.path) on a
    segment of this curvature: xtrack = sign * ys and ys = sign * xtrack, where sign is -1 on
    legs and clockwise orbits, +1 on counter-clockwise ones."""
    return 1.0 if curvature_1_m < 0.0 else -1.0


def flavour_from_heartbeat(autopilot: int) -> Flavour | None:
    if autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPLANE
    if autopilot == M.MAV_AUTOPILOT_PX4:
        return PX4
    return None


def vehicle_flavour(autopilot: int, vehicle_type: int) -> Flavour | None:
    """The flavour that names a logged vehicle's modes, from HEARTBEAT.autopilot and .type:
    ArduPilot copters and subs have their own mode numbers, fixed wings and VTOLs (the
    QuadPlane) are ArduPlane; any other ArduPilot vehicle (Rover, a tracker) gets numbered
    modes ("MODE3") rather than another vehicle's names."""
    if autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        if vehicle_type in COPTER_TYPES:
            return ARDUCOPTER
        if vehicle_type == M.MAV_TYPE_SUBMARINE:
            return ARDUSUB
        if vehicle_type not in PLANE_TYPES:
            return ARDUPILOT_OTHER
    return flavour_from_heartbeat(autopilot)
