"""MAVLink wire encoding and decoding: the only module that knows wire units.

Everything outside speaks SI, radians and local conventions; here degE7, mm, cm/s, cdeg and
quaternions are turned into and out of small typed records. The dialect is imported
explicitly: ``pymavlink.dialects.v20.ardupilotmega`` (a superset of ``common``, so it decodes
both ArduPilot and PX4 traffic).

Units on the wire (MAVLink common.xml): GLOBAL_POSITION_INT lat/lon degE7, alt and
relative_alt mm, vx/vy/vz cm/s (NED), hdg cdeg (UINT16_MAX = unknown); ATTITUDE rad;
VFR_HUD m/s, deg, % and m; NAV_CONTROLLER_OUTPUT nav_roll/nav_pitch deg, bearings deg,
wp_dist m, xtrack_error m; MISSION_ITEM_INT x/y degE7 (frame-dependent), z m;
MISSION_ITEM x/y deg; POSITION_TARGET_GLOBAL_INT lat_int/lon_int degE7, alt m.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.generator.mavcrc import x25crc
from pymavlink.quaternion import QuaternionBase

from companion.mavlink.signing import enable_signing

M = mavlink2  # the dialect, for callers that need its constants

UINT16_MAX = 65535
DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class Heartbeat:
    vehicle_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    """Position fix. Velocities NED in m/s; heading_rad None when the autopilot does not know."""

    time_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    v_n_m_s: float
    v_e_m_s: float
    v_d_m_s: float
    heading_rad: float | None


@dataclass(frozen=True, slots=True)
class Attitude:
    time_boot_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class VfrHud:
    airspeed_m_s: float
    groundspeed_m_s: float
    heading_rad: float
    throttle_frac: float
    alt_m: float
    climb_m_s: float


@dataclass(frozen=True, slots=True)
class NavOutput:
    """NAV_CONTROLLER_OUTPUT. xtrack_error_m is the autopilot's own sign (ArduPilot: + left of
    the leg, d - R on loiters); see companion.core.path for ours."""

    nav_roll_rad: float
    nav_pitch_rad: float
    nav_bearing_rad: float
    target_bearing_rad: float
    wp_dist_m: float
    alt_error_m: float
    xtrack_error_m: float


@dataclass(frozen=True, slots=True)
class MissionCurrent:
    """seq: the current item; total: the field as sent (MAVLink: 0 "not supported", UINT16_MAX
    "no mission"; whether home counts is the autopilot's convention, see
    companion.mavlink.autopilots); mission_id: the mission's CRC32 where the autopilot and
    this pymavlink carry the field (PX4), else None."""

    seq: int
    total: int | None
    mission_id: int | None = None


@dataclass(frozen=True, slots=True)
class HomePosition:
    """HOME_POSITION: degrees, metres above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class MissionAck:
    """MISSION_ACK, whoever it is addressed to: after an upload it says the mission changed."""

    target_system: int
    result: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class PositionTarget:
    time_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item, in degrees and metres as the mission file formats hold them."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """SET_ATTITUDE_TARGET decoded: Euler angles (rad) from the quaternion, thrust 0..1."""

    time_boot_s: float
    target_system: int
    target_component: int
    type_mask: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS: sensor bitmasks (MAV_SYS_STATUS_SENSOR), battery voltage (None: unknown)
    and remaining charge (None: unknown)."""

    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    voltage_v: float | None
    remaining_pct: int | None


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE: MAV_VTOL_STATE and MAV_LANDED_STATE (0 undefined, 1 on ground,
    2 in air, 3 taking off, 4 landing)."""

    vtol_state: int
    landed_state: int


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int  # MAV_RESULT
    target_system: int
    target_component: int


@dataclass(frozen=True, slots=True)
class StatusTextRecord:
    severity: int  # MAV_SEVERITY, 0 emergency .. 7 debug
    text: str  # printable characters only


@dataclass(frozen=True, slots=True)
class MissionCount:
    count: int
    mission_type: int


@dataclass(frozen=True, slots=True)
class Invalid:
    """A decoded message that failed the boundary checks: never used, only counted.
    ``reason`` is ``MSG.field: problem``, the key the session counts drops under."""

    msg_type: str
    field: str
    problem: str

    @property
    def reason(self) -> str:
        return f"{self.msg_type}.{self.field}: {self.problem}"


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX (yaw, pitch, roll) Euler angles (rad) -> quaternion [w, x, y, z], MAVLink's order:
    pymavlink's formula (``QuaternionBase._euler_to_q``, the same rotation ArduPilot's
    Quaternion::from_euler builds), in the same operations on the same libm, so the same to
    the bit, without numpy's scalar calls (a tenth of a setpoint's cost on a cold cache).
    Non-finite angles give non-finite components; :func:`check_attitude_setpoint` refuses
    those before anything is encoded."""
    if not (math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)):
        return [math.nan] * 4
    c_phi, s_phi = math.cos(roll / 2), math.sin(roll / 2)
    c_theta, s_theta = math.cos(pitch / 2), math.sin(pitch / 2)
    c_psi, s_psi = math.cos(yaw / 2), math.sin(yaw / 2)
    return [c_phi * c_theta * c_psi + s_phi * s_theta * s_psi,
            s_phi * c_theta * c_psi - c_phi * s_theta * s_psi,
            c_phi * s_theta * c_psi + s_phi * c_theta * s_psi,
            c_phi * c_theta * s_psi - s_phi * s_theta * c_psi]


def quaternion_to_euler(q: Any) -> tuple[float, float, float]:
    """[w, x, y, z] -> (roll, pitch, yaw) rad, ZYX (pymavlink.quaternion; a quaternion that is
    not unit length is normalised first)."""
    w = [float(v) for v in q]
    norm = math.sqrt(sum(v * v for v in w))
    if not math.isfinite(norm) or norm < 1e-6:
        raise ValueError("not a rotation quaternion")
    roll, pitch, yaw = QuaternionBase([v / norm for v in w]).euler
    return float(roll), float(pitch), float(yaw)


# ---- the codec's byte plumbing -------------------------------------------------------------

class FrameSink:
    """The file-like object pymavlink's ``MAVLink`` writes packed frames to: frames queue here
    until the owner takes them (sans-IO: nothing is written to a socket)."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))

    def take(self) -> list[bytes]:
        frames, self.frames = self.frames, []
        return frames


def codec(sink: FrameSink | None, sysid: int = 0, compid: int = 0,
          signing_key: bytes | None = None, signing_unix_time_s: float = 0.0) -> Any:
    """pymavlink's ``MAVLink`` codec as the session and the mock use it: packed frames go to
    ``sink``; robust parsing (bad bytes become BAD_DATA messages, not exceptions: see
    :func:`parse`). With a signing key everything sent is signed and every frame received
    must carry a good signature: unsigned frames are refused in the codec too (BAD_DATA; see
    :func:`failed_signing`), so that one with a bad signature is never let through as
    unsigned; whoever may accept unsigned frames decides on those BAD_DATA itself."""
    mav = mavlink2.MAVLink(sink, sysid, compid)
    mav.robust_parsing = True
    if signing_key is not None:
        enable_signing(mav, signing_key, signing_unix_time_s, accept_unsigned=False)
    return mav


def reset_codec(mav: Any) -> None:
    """Forget any partial frame in ``mav``'s parser (a new datagram, a new connection, or
    after pymavlink raised)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def parse(mav: Any, data: bytes) -> list[Any] | None:
    """Feed bytes to a robust-parsing ``MAVLink``; the messages (BAD_DATA included), or None if
    pymavlink raised anyway, in which case its buffer is reset so the next bytes start clean."""
    try:
        return mav.parse_buffer(data) or []
    except Exception:  # pymavlink raises on some malformed input even when robust
        reset_codec(mav)
        return None


def failed_signing(msg: Any) -> bool:
    """A BAD_DATA that the signing check refused: its bytes are a whole MAVLink 2 frame of a
    known message with a correct CRC (X.25 over header and payload, then the message's
    crc_extra), so the frame itself is intact and only its signature (or the lack of one) was
    refused. Decided from the frame, never from pymavlink's reason text."""
    data = bytes(getattr(msg, "data", b""))
    if len(data) < 12 or data[0] != mavlink2.PROTOCOL_MARKER_V2:
        return False
    n = data[1]
    cls = mavlink2.mavlink_map.get(data[7] | data[8] << 8 | data[9] << 16)
    if cls is None or len(data) < 12 + n:
        return False
    crc = x25crc(data[1:10 + n])
    crc.accumulate([cls.crc_extra])
    return crc.crc == (data[10 + n] | data[11 + n] << 8)


# ---- decoding and the validation boundary ----------------------------------------------

def decode(msg: Any) -> Any:
    """A pymavlink message -> one of the records above, :class:`Invalid` when a field the
    companion consumes is not finite or outside its physical range, or None for messages
    without a record. This is the one place decoded values are checked: nothing downstream
    sees a record that failed."""
    fn = _DECODERS.get(msg.get_msgId())
    if fn is None:
        return None
    try:
        rec = fn(msg)
    except (ValueError, OverflowError, UnicodeError) as exc:  # a field no record can hold
        return Invalid(msg.get_type(), "*", str(exc) or type(exc).__name__)
    return check_record(rec) or rec


# Physical ranges, SI. Sources: MAVLink common.xml (ATTITUDE roll/yaw -pi..pi, pitch
# -pi/2..pi/2; VFR_HUD heading 0..360 deg, throttle 0..100 %; landed/vtol states as the
# enums); the rest are generous airframe bounds for a fixed wing (airspeed and ground speed
# below 150 m/s, |climb| below 100 m/s, MSL altitude -1 km..30 km: beyond any of these a
# value is a fault, not flight). Angles get 1e-3 rad of slack for float32 rounding.
_PI = math.pi + 1e-3
_ALT = (-1000.0, 30000.0)
_RANGES: dict[type, tuple[tuple[str, float, float], ...]] = {}


def _ranges(cls: type, *spec: tuple[str, float, float]) -> None:
    _RANGES[cls] = spec


_ranges(GlobalPosition, ("time_boot_s", 0.0, 2**32 / 1000.0), ("lat_deg", -90.0, 90.0),
        ("lon_deg", -180.0, 180.0), ("alt_m", *_ALT), ("relative_alt_m", -30000.0, 30000.0),
        ("v_n_m_s", -150.0, 150.0), ("v_e_m_s", -150.0, 150.0), ("v_d_m_s", -100.0, 100.0),
        ("heading_rad", 0.0, 2.0 * math.pi))
_ranges(Attitude, ("time_boot_s", 0.0, 2**32 / 1000.0), ("roll_rad", -_PI, _PI),
        ("pitch_rad", -_PI / 2.0, _PI / 2.0), ("yaw_rad", -2.0 * _PI, 2.0 * _PI))
_ranges(VfrHud, ("airspeed_m_s", 0.0, 150.0), ("groundspeed_m_s", 0.0, 150.0),
        ("heading_rad", 0.0, 2.0 * math.pi), ("throttle_frac", 0.0, 1.0), ("alt_m", *_ALT),
        ("climb_m_s", -100.0, 100.0))
# NAV_CONTROLLER_OUTPUT's bearings are int16 (always finite) and not flown on; some ArduPilot
# builds send target_bearing in cdeg (quadplane logs in ../shared), so they are not ranged
_ranges(NavOutput, ("nav_roll_rad", -_PI, _PI), ("nav_pitch_rad", -_PI / 2.0, _PI / 2.0),
        ("wp_dist_m", 0.0, 65535.0),
        ("alt_error_m", -30000.0, 30000.0), ("xtrack_error_m", -1e7, 1e7))
_ranges(PositionTarget, ("lat_deg", -90.0, 90.0), ("lon_deg", -180.0, 180.0),
        ("alt_m", -30000.0, 30000.0))
_ranges(HomePosition, ("lat_deg", -90.0, 90.0), ("lon_deg", -180.0, 180.0), ("alt_m", *_ALT))
_ranges(Heartbeat, ("vehicle_type", 0, M.MAV_TYPE_ENUM_END - 1),
        ("autopilot", 0, M.MAV_AUTOPILOT_ENUM_END - 1),
        ("system_status", 0, M.MAV_STATE_ENUM_END - 1))
_ranges(ExtendedSysState, ("vtol_state", 0, M.MAV_VTOL_STATE_ENUM_END - 1),
        ("landed_state", 0, M.MAV_LANDED_STATE_ENUM_END - 1))
_ranges(SysStatus, ("voltage_v", 0.0, 65.0), ("remaining_pct", 0, 100))
_ranges(CommandAck, ("result", 0, M.MAV_RESULT_ENUM_END - 1))
_ranges(StatusTextRecord, ("severity", 0, M.MAV_SEVERITY_ENUM_END - 1))
_ranges(MissionAck, ("result", 0, M.MAV_MISSION_RESULT_ENUM_END - 1))
_ranges(AttitudeSetpoint, ("roll_rad", -_PI, _PI), ("pitch_rad", -_PI / 2.0, _PI / 2.0),
        ("yaw_rad", -2.0 * _PI, 2.0 * _PI), ("thrust", -1.0, 1.0))


def check_record(rec: Any) -> Invalid | None:
    """Why a record must not be used (the first failing field), or None. Optional fields
    (None: the autopilot does not know) are not checked."""
    for name, lo, hi in _RANGES.get(type(rec), ()):
        v = getattr(rec, name)
        if v is None:
            continue
        if not math.isfinite(v):
            return Invalid(_RECORD_NAMES[type(rec)], name, "not finite")
        if not lo <= v <= hi:
            return Invalid(_RECORD_NAMES[type(rec)], name, "out of range")
    if isinstance(rec, MissionItem):
        return _check_mission_item(rec)
    return None


def _check_mission_item(it: MissionItem) -> Invalid | None:
    """MISSION_ITEM(_INT): params 1-3 finite; param4 finite or NaN (the spec's "unchanged",
    e.g. yaw); in a global frame latitude, longitude and altitude in range."""
    name = "MISSION_ITEM"
    for k, v in enumerate((it.param1, it.param2, it.param3, it.param4), 1):
        if not (math.isfinite(v) or (k == 4 and math.isnan(v))):
            return Invalid(name, f"param{k}", "not finite")
    if not math.isfinite(it.lat_deg) or not math.isfinite(it.lon_deg):
        return Invalid(name, "x/y", "not finite")
    if not math.isfinite(it.alt_m):
        return Invalid(name, "z", "not finite")
    if _is_global_frame(it.frame):
        if not -90.0 <= it.lat_deg <= 90.0 or not -180.0 <= it.lon_deg <= 180.0:
            return Invalid(name, "x/y", "out of range")
        if not -30000.0 <= it.alt_m <= 30000.0:
            return Invalid(name, "z", "out of range")
    return None


def _heartbeat(m: Any) -> Heartbeat:
    return Heartbeat(m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status)


def _global_position(m: Any) -> GlobalPosition:
    hdg = None if m.hdg == UINT16_MAX else m.hdg * 0.01 * DEG
    return GlobalPosition(m.time_boot_ms * 1e-3, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                          m.relative_alt * 1e-3, m.vx * 0.01, m.vy * 0.01, m.vz * 0.01, hdg)


def _attitude(m: Any) -> Attitude:
    return Attitude(m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw)


def _vfr_hud(m: Any) -> VfrHud:
    return VfrHud(m.airspeed, m.groundspeed, m.heading * DEG, m.throttle * 0.01, m.alt, m.climb)


def _nav_output(m: Any) -> NavOutput:
    return NavOutput(m.nav_roll * DEG, m.nav_pitch * DEG, m.nav_bearing * DEG,
                     m.target_bearing * DEG, float(m.wp_dist), m.alt_error, m.xtrack_error)


def _mission_current(m: Any) -> MissionCurrent:
    mid = getattr(m, "mission_id", None)
    return MissionCurrent(m.seq, getattr(m, "total", None), mid if mid else None)


def _home_position(m: Any) -> HomePosition:
    return HomePosition(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)


def _mission_ack(m: Any) -> MissionAck:
    return MissionAck(m.target_system, m.type, getattr(m, "mission_type", 0))


def _position_target(m: Any) -> PositionTarget:
    return PositionTarget(m.time_boot_ms * 1e-3, m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt)


def _is_global_frame(frame: int) -> bool:
    return frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT) or frame in (
        M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT)


def _mission_item_int(m: Any) -> MissionItem:
    scale = 1e-7 if _is_global_frame(m.frame) else 1.0
    return MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                       m.param3, m.param4, m.x * scale, m.y * scale, m.z)


def _mission_item(m: Any) -> MissionItem:
    return MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                       m.param3, m.param4, m.x, m.y, m.z)


def _attitude_target(m: Any) -> AttitudeSetpoint | Invalid:
    q = [float(v) for v in m.q]
    if not all(math.isfinite(v) for v in q):
        return Invalid("SET_ATTITUDE_TARGET", "q", "not finite")
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
        if m.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = [1.0, 0.0, 0.0, 0.0]  # attitude ignored: a zero q is what senders put there
        else:
            return Invalid("SET_ATTITUDE_TARGET", "q", "not a unit quaternion")
    roll, pitch, yaw = quaternion_to_euler(q)
    return AttitudeSetpoint(m.time_boot_ms * 1e-3, m.target_system, m.target_component,
                            m.type_mask, roll, pitch, yaw, m.thrust)


def _sys_status(m: Any) -> SysStatus:
    volt = None if m.voltage_battery == UINT16_MAX else m.voltage_battery * 1e-3
    rem = None if m.battery_remaining == -1 else m.battery_remaining
    return SysStatus(m.onboard_control_sensors_present, m.onboard_control_sensors_enabled,
                     m.onboard_control_sensors_health, volt, rem)




def _extended_sys_state(m: Any) -> ExtendedSysState:
    return ExtendedSysState(m.vtol_state, m.landed_state)


def _command_ack(m: Any) -> CommandAck:
    return CommandAck(m.command, m.result, getattr(m, "target_system", 0),
                      getattr(m, "target_component", 0))


def _statustext(m: Any) -> StatusTextRecord:
    text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
    # printable only: a STATUSTEXT is shown on a terminal, escape sequences must not reach it
    clean = "".join(c if c.isprintable() else " " for c in text.split("\x00", 1)[0])
    return StatusTextRecord(m.severity, clean.rstrip())


def _mission_count(m: Any) -> MissionCount:
    return MissionCount(m.count, getattr(m, "mission_type", 0))


_DECODERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position,
    M.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    M.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: _nav_output,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: _position_target,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT: _mission_item_int,
    M.MAVLINK_MSG_ID_MISSION_ITEM: _mission_item,
    M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _attitude_target,
    M.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    M.MAVLINK_MSG_ID_COMMAND_ACK: _command_ack,
    M.MAVLINK_MSG_ID_STATUSTEXT: _statustext,
    M.MAVLINK_MSG_ID_MISSION_COUNT: _mission_count,
    M.MAVLINK_MSG_ID_MISSION_ACK: _mission_ack,
}

_RECORD_NAMES = {GlobalPosition: "GLOBAL_POSITION_INT", Attitude: "ATTITUDE", VfrHud: "VFR_HUD",
                 NavOutput: "NAV_CONTROLLER_OUTPUT", PositionTarget: "POSITION_TARGET_GLOBAL_INT",
                 HomePosition: "HOME_POSITION", Heartbeat: "HEARTBEAT",
                 ExtendedSysState: "EXTENDED_SYS_STATE", SysStatus: "SYS_STATUS",
                 CommandAck: "COMMAND_ACK", StatusTextRecord: "STATUSTEXT",
                 MissionAck: "MISSION_ACK", AttitudeSetpoint: "SET_ATTITUDE_TARGET"}


def check_attitude_setpoint(roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float,
                            q: list[float], roll_limit_rad: float,
                            pitch_limit_rad: float = math.pi / 4.0) -> str | None:
    """Why a SET_ATTITUDE_TARGET must not leave, or None: every value finite, roll within the
    bank limit, pitch within +/-pitch_limit_rad (45 deg: well past PX4's FW_P_LIM_MAX and
    ArduPlane's PTCH_LIM_MAX_DEG defaults), thrust 0..1 and q a unit quaternion."""
    for name, v in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw", yaw_rad),
                    ("thrust", thrust)):
        if not math.isfinite(v):
            return f"{name} not finite"
    if not all(math.isfinite(v) for v in q):
        return "q not finite"
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-6:
        return "q not a unit quaternion"
    if abs(roll_rad) > roll_limit_rad + 1e-9:
        return f"roll {math.degrees(roll_rad):.1f} deg beyond the bank limit"
    if abs(pitch_rad) > pitch_limit_rad + 1e-9:
        return f"pitch {math.degrees(pitch_rad):.1f} deg beyond the pitch limit"
    if not 0.0 <= thrust <= 1.0:
        return f"thrust {thrust:g} outside 0..1"
    if abs(yaw_rad) > 2.0 * _PI:
        return "yaw out of range"
    return None


# ---- encoding ---------------------------------------------------------------------------

def ms(t_s: float) -> int:
    """Seconds -> uint32 milliseconds (time_boot_ms), wrapping as the field does."""
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _i32(v: float) -> int:
    return max(-(2**31), min(2**31 - 1, int(round(v))))


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def heartbeat(vehicle_type: int, autopilot: int, base_mode: int, custom_mode: int,
              system_status: int) -> Any:
    return M.MAVLink_heartbeat_message(vehicle_type, autopilot, base_mode, custom_mode,
                                       system_status, 3)


def global_position_int(time_boot_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                        relative_alt_m: float, v_n_m_s: float, v_e_m_s: float, v_d_m_s: float,
                        heading_rad: float | None) -> Any:
    hdg = UINT16_MAX if heading_rad is None else int(round(
        math.degrees(heading_rad) % 360.0 * 100.0)) % 36000
    return M.MAVLink_global_position_int_message(
        ms(time_boot_s), _i32(lat_deg * 1e7), _i32(lon_deg * 1e7), _i32(alt_m * 1000.0),
        _i32(relative_alt_m * 1000.0), _i16(v_n_m_s * 100.0), _i16(v_e_m_s * 100.0),
        _i16(v_d_m_s * 100.0), hdg)


def attitude(time_boot_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
             rollspeed: float = 0.0, pitchspeed: float = 0.0, yawspeed: float = 0.0) -> Any:
    return M.MAVLink_attitude_message(ms(time_boot_s), roll_rad, pitch_rad, yaw_rad,
                                      rollspeed, pitchspeed, yawspeed)


def vfr_hud(airspeed_m_s: float, groundspeed_m_s: float, heading_rad: float, throttle_frac: float,
            alt_m: float, climb_m_s: float) -> Any:
    return M.MAVLink_vfr_hud_message(airspeed_m_s, groundspeed_m_s,
                                     int(round(math.degrees(heading_rad))) % 360,
                                     int(round(100 * throttle_frac)), alt_m, climb_m_s)


def nav_controller_output(nav_roll_rad: float, nav_pitch_rad: float, nav_bearing_rad: float,
                          target_bearing_rad: float, wp_dist_m: float, alt_error_m: float,
                          xtrack_error_m: float) -> Any:
    return M.MAVLink_nav_controller_output_message(
        math.degrees(nav_roll_rad), math.degrees(nav_pitch_rad),
        _i16(math.degrees(nav_bearing_rad)), _i16(math.degrees(target_bearing_rad)),
        max(0, min(65535, int(wp_dist_m))), alt_error_m, 0.0, xtrack_error_m)


def sys_status(voltage_v: float, remaining_pct: int, present: int | None = None,
               enabled: int | None = None, health: int | None = None) -> Any:
    """SYS_STATUS; the sensor bit masks (MAV_SYS_STATUS_SENSOR) default to gyro, GPS and
    airspeed, all enabled and healthy."""
    if present is None:
        present = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_GPS
                   | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE)
    enabled = present if enabled is None else enabled
    health = present if health is None else health
    return M.MAVLink_sys_status_message(present, enabled, health, 100,
                                        int(voltage_v * 1000.0), -1, remaining_pct,
                                        0, 0, 0, 0, 0, 0)


def mission_current(seq: int, total: int, mission_state: int = 0, mission_mode: int = 0) -> Any:
    """MISSION_CURRENT; mission_state MISSION_STATE_* (0 unknown), mission_mode 1 = in a
    mission mode (0 unknown)."""
    return M.MAVLink_mission_current_message(seq, total, mission_state, mission_mode)


def home_position(lat_deg: float, lon_deg: float, alt_m: float) -> Any:
    return M.MAVLink_home_position_message(_i32(lat_deg * 1e7), _i32(lon_deg * 1e7),
                                           _i32(alt_m * 1e3), 0.0, 0.0, 0.0,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


# ---- names, for messages that say what they are about -----------------------------------

def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = M.enums.get(enum, {}).get(value)
    name = entry.name if entry is not None else f"{value}"
    return name[len(prefix):] if name.startswith(prefix) else name


def message_name(interval_params: tuple[float, ...]) -> str:
    """The message a MAV_CMD_SET_MESSAGE_INTERVAL (param1 = message id) is about."""
    if not interval_params:
        return "a message"
    mid = int(interval_params[0])
    cls = M.mavlink_map.get(mid)
    return cls.msgname if cls is not None else f"message {mid}"


def result_name(result: int) -> str:
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def command_name(command: int) -> str:
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


def mission_result_name(result: int) -> str:
    return _enum_name("MAV_MISSION_RESULT", result, "MAV_MISSION_")


def position_target_global_int(time_boot_s: float, lat_deg: float, lon_deg: float,
                               alt_m: float) -> Any:
    return M.MAVLink_position_target_global_int_message(
        ms(time_boot_s), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0xFF8, _i32(lat_deg * 1e7),
        _i32(lon_deg * 1e7), alt_m, 0, 0, 0, 0, 0, 0, 0, 0)


def mission_item_int(target_system: int, target_component: int, item: MissionItem) -> Any:
    scale = 1e7 if _is_global_frame(item.frame) else 1.0
    return M.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        _i32(item.lat_deg * scale), _i32(item.lon_deg * scale), item.alt_m, 0)


def set_attitude_target(time_boot_s: float, target_system: int, target_component: int,
                        type_mask: int, roll_rad: float, pitch_rad: float, yaw_rad: float,
                        thrust: float) -> Any:
    return M.MAVLink_set_attitude_target_message(
        ms(time_boot_s), target_system, target_component, type_mask,
        euler_to_quaternion(roll_rad, pitch_rad, yaw_rad), 0.0, 0.0, 0.0, thrust)


def command_long(target_system: int, target_component: int, command: int, confirmation: int,
                 *params: float) -> Any:
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(target_system, target_component, command,
                                          confirmation, *p[:7])


def command_ack(command: int, result: int, target_system: int = 0,
                target_component: int = 0) -> Any:
    return M.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


STATUSTEXT_CHUNK = 50  # bytes of text in one STATUSTEXT


def statustext(severity: int, text: str, text_id: int = 0, chunk_seq: int = 0) -> Any:
    return M.MAVLink_statustext_message(severity, text.encode()[:STATUSTEXT_CHUNK], text_id,
                                        chunk_seq)


def statustext_chunks(severity: int, text: str, text_id: int) -> list[Any]:
    """A text of any length as STATUSTEXT messages: one when it fits in 50 bytes (id 0);
    otherwise 50-byte chunks sharing ``text_id`` (1..65535) with chunk_seq 0, 1, ..., as
    MAVLink 2 defines them (common.xml STATUSTEXT: a chunk shorter than 50 bytes, or a
    NUL, ends the text; a text of an exact multiple of 50 bytes gets an empty last chunk).
    Cut on UTF-8 character boundaries."""
    raw = text.encode()
    if len(raw) <= STATUSTEXT_CHUNK:
        return [statustext(severity, text)]
    chunks: list[bytes] = []
    while raw:
        cut = min(STATUSTEXT_CHUNK, len(raw))
        while cut < len(raw) and (raw[cut] & 0xC0) == 0x80:
            cut -= 1  # never split a multi-byte character
        chunks.append(raw[:cut])
        raw = raw[cut:]
    if len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")
    tid = (text_id - 1) % 65535 + 1
    return [M.MAVLink_statustext_message(severity, c, tid, k % 256)
            for k, c in enumerate(chunks)]


def named_value_float(time_boot_s: float, name: str, value: float) -> Any:
    """NAMED_VALUE_FLOAT: name up to 10 characters (what MAVProxy's graph and QGroundControl's
    MAVLink Inspector show)."""
    return M.MAVLink_named_value_float_message(ms(time_boot_s), name.encode()[:10], value)


# ---- the parameter protocol -------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE as sent: value is the float on the wire (PX4 sends integers bytewise;
    see :func:`param_as_number`)."""

    name: str
    value: float
    param_type: int
    count: int
    index: int


# MAVLink's param union (mavlink_param_union_t): an integer sits in the float's first bytes,
# little-endian, read as its own type (MAVSDK reads it the same way). struct formats per type.
_BYTEWISE_FORMAT = {M.MAV_PARAM_TYPE_UINT8: "<B3x", M.MAV_PARAM_TYPE_INT8: "<b3x",
                    M.MAV_PARAM_TYPE_UINT16: "<H2x", M.MAV_PARAM_TYPE_INT16: "<h2x",
                    M.MAV_PARAM_TYPE_UINT32: "<I", M.MAV_PARAM_TYPE_INT32: "<i"}
INT_PARAM_TYPES = frozenset(_BYTEWISE_FORMAT)


def param_as_number(pv: ParamValue, bytewise: bool) -> float:
    """The parameter's value: integers bytewise-decoded when the autopilot sends them so (PX4),
    each as its own type (a UINT32 above 2**31 stays positive), else the float as sent
    (ArduPilot casts)."""
    if bytewise and pv.param_type in INT_PARAM_TYPES:
        import struct

        raw = struct.pack("<f", pv.value)
        return float(struct.unpack(_BYTEWISE_FORMAT[pv.param_type], raw)[0])
    return pv.value


def _param_value(m: Any) -> ParamValue:
    pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
    return ParamValue(pid.split("\x00", 1)[0], float(m.param_value), m.param_type,
                      m.param_count, m.param_index)


_DECODERS[M.MAVLINK_MSG_ID_PARAM_VALUE] = _param_value


def param_request_list(target_system: int, target_component: int) -> Any:
    return M.MAVLink_param_request_list_message(target_system, target_component)


def param_request_read(target_system: int, target_component: int, name: str) -> Any:
    return M.MAVLink_param_request_read_message(target_system, target_component,
                                                name.encode()[:16], -1)


def param_set(target_system: int, target_component: int, name: str, value: float,
              param_type: int) -> Any:
    """PARAM_SET with the value as the float to send (bytewise-encode PX4 integers first)."""
    return M.MAVLink_param_set_message(target_system, target_component, name.encode()[:16],
                                       value, param_type)


# ---- fast payload decoding (log replay, and whole frames on a datagram link) ------------

class _Fields:
    """Attribute access over a payload tuple: enough of pymavlink's message interface for the
    record decoders above and, for a received frame (:func:`parse_frame`), for the session
    (source ids, type name, the frame's bytes)."""

    __slots__ = ("__dict__", "_msgid", "_name", "_src_sys", "_src_comp", "_buf")

    def __init__(self, msgid: int, names: Any, values: Any, name: str = "",
                 src: tuple[int, int] = (0, 0), buf: bytes = b"") -> None:
        self.__dict__.update(zip(names, values, strict=True))
        self._msgid, self._name, self._buf = msgid, name, buf
        self._src_sys, self._src_comp = src

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's names, from here on
        return self._msgid

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src_sys

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_comp

    def get_msgbuf(self) -> bytes:
        return self._buf


def _plain_layouts() -> dict[int, tuple[Any, int, bytes, Any, str]]:
    """Messages whose payload is scalar numbers only (no arrays, no characters), for which
    pymavlink's decode is the struct unpack and nothing else: id -> (unpacker, size,
    crc_extra as a byte, field names in wire order, name)."""
    out = {}
    for mid, cls in M.mavlink_map.items():
        fmt = cls.unpacker.format
        if all(n == 0 for n in cls.array_lengths) and "s" not in fmt and "c" not in fmt:
            out[mid] = (cls.unpacker, cls.unpacker.size, bytes((cls.crc_extra,)),
                        cls.ordered_fieldnames, cls.msgname)
    return out


_PLAIN = _plain_layouts()
_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)  # fastcrc's, where pymavlink found it


def _crc16(buf: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) as pymavlink computes it."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(buf, 0xFFFF))
    return int(x25crc(buf).crc)


def parse_frame(data: bytes) -> _Fields | None:
    """``data`` as one whole unsigned MAVLink 2 frame of a plain message (see
    :func:`_plain_layouts`) with a correct CRC: the message pymavlink's ``decode`` would give
    (the same fields, zero-padded where MAVLink 2 truncated the payload), without its parser.
    None for anything else (MAVLink 1, signed, other incompat flags, unknown or array-holding
    messages, more or less than one frame, a bad CRC): the caller hands those bytes to
    pymavlink, which says what they are. Never for a link that checks signatures."""
    n = len(data)
    if n < 12 or data[0] != 0xFD or data[2] != 0 or n != data[1] + 12:
        return None
    msgid = data[7] | data[8] << 8 | data[9] << 16
    layout = _PLAIN.get(msgid)
    if layout is None:
        return None
    unpacker, size, crc_extra, names, name = layout
    if _crc16(data[1:n - 2] + crc_extra) != data[n - 2] | data[n - 1] << 8:
        return None
    payload = data[10:n - 2]
    if len(payload) < size:
        payload += bytes(size - len(payload))
    return _Fields(msgid, names, unpacker.unpack_from(payload), name, (data[5], data[6]), data)


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_SET_ATTITUDE_TARGET = M.MAVLink_set_attitude_target_message
_NAMED_VALUE_FLOAT = M.MAVLink_named_value_float_message


def pack_frame(mav: Any, cls: Any, payload: bytes) -> bytes:
    """The unsigned MAVLink 2 frame pymavlink's ``mav.send`` would write for a message of
    ``cls`` with this packed ``payload`` (trailing zeros truncated, as MAVLink 2 wants;
    ``mav``'s ids and sequence number, which advances as ``send`` advances it), to the byte,
    without building the message object. Never for a signing codec: signed frames take
    pymavlink's own path."""
    assert not mav.signing.sign_outgoing
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    msgid = cls.id
    frame = _HEADER_V2.pack(0xFD, n, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                            msgid & 0xFFFF, msgid >> 16) + payload[:n]
    frame += _crc16(frame[1:] + bytes((cls.crc_extra,))).to_bytes(2, "little")
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(frame)
    return frame


def set_attitude_target_frame(mav: Any, time_boot_ms: int, target_system: int,
                              target_component: int, type_mask: int, q: list[float],
                              thrust: float) -> bytes:
    """SET_ATTITUDE_TARGET (body rates 0), packed as pymavlink packs it (see
    :func:`pack_frame`)."""
    return pack_frame(mav, _SET_ATTITUDE_TARGET, _SET_ATTITUDE_TARGET.unpacker.pack(
        time_boot_ms, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, thrust, target_system,
        target_component, type_mask))


def named_value_float_frame(mav: Any, time_boot_s: float, name: str, value: float) -> bytes:
    """NAMED_VALUE_FLOAT as :func:`named_value_float` builds it, packed (see
    :func:`pack_frame`)."""
    return pack_frame(mav, _NAMED_VALUE_FLOAT, _NAMED_VALUE_FLOAT.unpacker.pack(
        ms(time_boot_s), value, name.encode()[:10]))


def _simple_layouts() -> dict[int, Any]:
    out = {}
    for mid, cls in M.mavlink_map.items():
        if all(n <= 1 for n in cls.array_lengths) and mid in _DECODERS | {0: None}:
            out[mid] = cls
    return out


_SIMPLE = _simple_layouts()


def decode_payload(msgid: int, payload: bytes) -> Any:
    """A raw payload (as in a tlog) -> the record :func:`decode` would give, through the
    dialect's own struct layout (zero-padded as MAVLink 2 truncation requires). None for
    messages without a record here; :class:`Invalid` for records that fail the checks."""
    cls = _SIMPLE.get(msgid)
    if cls is None:
        return None
    size = cls.unpacker.size
    if len(payload) < size:
        payload = payload + bytes(size - len(payload))
    values = cls.unpacker.unpack(payload[:size])
    f = _Fields(msgid, cls.ordered_fieldnames, values)
    if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
        return _heartbeat(f)  # tlogscan reads every heartbeat, a GCS's and a camera's too
    try:
        rec = _DECODERS[msgid](f)
    except (ValueError, OverflowError, UnicodeError) as exc:
        return Invalid(cls.msgname, "*", str(exc) or type(exc).__name__)
    return check_record(rec) or rec


def decode_param_value(payload: bytes) -> tuple[str, float]:
    """PARAM_VALUE payload -> (name, value)."""
    cls = M.mavlink_map[M.MAVLINK_MSG_ID_PARAM_VALUE]
    size = cls.unpacker.size
    vals = cls.unpacker.unpack(payload.ljust(size, b"\0")[:size])
    f = dict(zip(cls.ordered_fieldnames, vals, strict=True))
    name = f["param_id"].split(b"\0", 1)[0].decode(errors="replace")
    return name, float(f["param_value"])


def gps_fix_type(payload: bytes) -> int:
    """GPS_RAW_INT.fix_type (GPS_FIX_TYPE: 3 is a 3D fix) of a raw payload."""
    cls = M.mavlink_map[M.MAVLINK_MSG_ID_GPS_RAW_INT]
    size = cls.unpacker.size
    vals = cls.unpacker.unpack(payload.ljust(size, b"\0")[:size])
    return int(vals[cls.ordered_fieldnames.index("fix_type")])


def attitude_target_system(payload: bytes) -> int:
    """target_system of a SET_ATTITUDE_TARGET payload (0 when truncated away)."""
    cls = M.mavlink_map[M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET]
    off = cls.unpacker.size - 3 - (12 if "thrust_body" in cls.fieldnames else 0)
    return payload[off] if len(payload) > off else 0
