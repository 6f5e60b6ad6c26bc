"""The mock autopilot (sans-IO): fed datagrams and the simulation time, it flies the
point-mass vehicle of :mod:`companion.sim.dynamics` and queues the MAVLink frames to send.

It behaves as ArduPlane or PX4 wherever the companion can tell the difference (the facts and
their sources are in :mod:`companion.mavlink.autopilots`):

- HEARTBEAT with the flavour's autopilot, type and custom_mode encoding, 1 Hz.
- GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, SYS_STATUS, NAV_CONTROLLER_OUTPUT, MISSION_CURRENT and
  POSITION_TARGET_GLOBAL_INT at default rates that MAV_CMD_SET_MESSAGE_INTERVAL changes.
- COMMAND_LONG / COMMAND_INT for DO_SET_MODE, COMPONENT_ARM_DISARM and SET_MESSAGE_INTERVAL,
  each answered with COMMAND_ACK.
- The mission upload and download protocol (MISSION_ITEM_INT, and MISSION_ITEM on request).
- Its own navigation: AUTO flies the mission's legs and loiters with the core's ``l1`` law;
  LOITER and RTL orbit; ArduPlane GUIDED without a fresh setpoint loiters at the point where
  GUIDED was entered.
- SET_ATTITUDE_TARGET as each autopilot does: ArduPlane only in GUIDED, type_mask inverted and
  decoded per axis, each forced axis held ``guided_timeout_s`` (3 s) after the last message,
  then back to its own navigation, with no mode change; PX4 takes setpoints in any mode as the
  "offboard signal", refuses OFFBOARD without a prior stream (TEMPORARILY_REJECTED), and after
  ``offboard_loss_s`` without one falls back to Position mode (wings level) while keeping
  OFFBOARD as the intended mode, returning to it when the stream resumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.core.geo import LocalFrame
from companion.core.guidance import BankLimits, guidance_update
from companion.core.hold import HoldGains, altitude_airspeed_hold
from companion.core.laws import L1Law
from companion.core.path import Mission, Orbit
from companion.mavlink import wire
from companion.mavlink.autopilots import (
    ARDUPLANE,
    ARDUPLANE_AUTO,
    ARDUPLANE_GUIDED,
    ARDUPLANE_LOITER,
    ARDUPLANE_MODES,
    ARDUPLANE_RTL,
    PX4,
    PX4_MAIN,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_SUB_LOITER,
    PX4_SUB_MISSION,
    PX4_SUB_RTL,
    Flavour,
    ardupilot_xtrack_sign,
    px4_custom_mode,
    px4_split,
)
from companion.mavlink.wire import M, MissionItem
from companion.sim.dynamics import (
    AirframeParams,
    Controls,
    VehicleState,
    WindParams,
    ground_velocity,
    start_state,
    step,
)
from sitl_mock.ground import TKOFF_ALT_M, TKOFF_DIST_M, GroundPhase
from sitl_mock.mission_exec import RULES, MissionExec, px4_from_file_numbering
from sitl_mock.params import ParamStore, boot_values

DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,  # both autopilots take SET_MESSAGE_INTERVAL for it too
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 4.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
ARDUPLANE_TAKEOFF = 13  # TAKEOFF mode (ArduPlane/mode.h)


# SYS_STATUS as ArduPilot builds it (GCS::update_sensor_status_flags): what the simulated
# aircraft has, all enabled and healthy; no fence present, and the GEOFENCE health bit set
# because no fence has failed (a clear health bit is what MAVProxy reports as "fence breach").
SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
                   | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY)

# PX4 COM_OBL_RC_ACT -> the mode the offboard-loss failsafe enters (commander_params.c)
OFFBOARD_LOSS_MODES = {0: px4_custom_mode(PX4_MAIN_POSCTL), 1: px4_custom_mode(2),
                       2: px4_custom_mode(7), 3: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
                       4: px4_custom_mode(PX4_MAIN_AUTO, 6),
                       5: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER)}


@dataclass(frozen=True)
class MockConfig:
    flavour: str = "arduplane"
    sysid: int = 1
    compid: int = 1
    lat_deg: float = -35.363261
    lon_deg: float = 149.165230
    home_alt_m: float = 584.0
    start_north_m: float = 0.0
    start_east_m: float = 0.0
    alt_m: float = 100.0  # above home
    heading_rad: float = 0.0
    mode: str = "AUTO"  # AUTO | LOITER | GUIDED | RTL (PX4: the matching AUTO_* or OFFBOARD)
    armed: bool = True
    airframe: AirframeParams = field(default_factory=AirframeParams)
    wind: WindParams = field(default_factory=WindParams)
    pos_sigma_m: float = 0.0
    vel_sigma_m_s: float = 0.0
    seed: int = 0
    integration_hz: float = 100.0
    nav_hz: float = 50.0
    loiter_radius_m: float = 80.0
    guided_timeout_s: float = 3.0  # ArduPlane GUIDED_TIMEOUT
    offboard_loss_s: float = 1.0  # PX4 COM_OF_LOSS_T
    offboard_min_rate_hz: float = 2.0  # PX4's required prior setpoint stream
    roll_limit_rad: float = math.radians(45.0)  # ArduPlane ROLL_LIMIT_DEG / PX4 FW_R_LIM
    mission: tuple[MissionItem, ...] = ()  # a file's (ArduPilot) numbering, home first
    home_after_s: float = 0.0  # no home before this: ArduPlane's item 0 reads lat 0 / lon 0
    signing_key: bytes | None = None  # as ArduPilot with a key: refuse unsigned frames
    signing_unix_time_s: float = 0.0
    on_ground: bool = False  # start parked at home on the runway: see sitl_mock.ground


@dataclass
class MockStats:
    setpoints_received: int = 0
    setpoints_applied: int = 0
    setpoints_ignored_not_guided: int = 0
    commands: int = 0
    bad_frames: int = 0
    foreign_frames: int = 0
    refused_unsigned_or_forged: int = 0
    invalid_setpoints: int = 0  # failed wire.decode's checks: never applied


class MockAutopilot:
    def __init__(self, cfg: MockConfig) -> None:
        self.cfg = cfg
        self.flavour: Flavour = ARDUPLANE if cfg.flavour == "arduplane" else PX4
        self._outbox = wire.FrameSink()
        self.mav = M.MAVLink(self._outbox, cfg.sysid, cfg.compid)
        self.mav.robust_parsing = True
        if cfg.signing_key is not None:
            from companion.mavlink.signing import enable_signing

            enable_signing(self.mav, cfg.signing_key, cfg.signing_unix_time_s,
                           accept_unsigned=False)
        self.frame = LocalFrame(cfg.lat_deg, cfg.lon_deg, cfg.home_alt_m)
        self.state: VehicleState = start_state(cfg.start_north_m, cfg.start_east_m, cfg.alt_m,
                                               cfg.heading_rad, cfg.airframe)
        self.rng = np.random.default_rng(cfg.seed)
        self.stats = MockStats()
        self.params = ParamStore(cfg.flavour, boot_values(
            cfg.flavour, cfg.roll_limit_rad, cfg.airframe.trim_airspeed_m_s, cfg.loiter_radius_m,
            cfg.offboard_loss_s))
        self.armed = cfg.armed
        self.custom_mode = self._mode_from_name(cfg.mode)
        self.intended_mode = self.custom_mode  # PX4: OFFBOARD survives its own failsafe
        self.rates_hz = dict(DEFAULT_RATES_HZ)
        self._next_due: dict[int, float] = {k: 0.0 for k in self.rates_hz}
        self._dt = 1.0 / cfg.integration_hz
        self._nav_every = max(1, int(round(cfg.integration_hz / cfg.nav_hz)))
        self._k = 0
        self.rules = RULES[cfg.flavour]
        # PX4 holds no home item: a file-numbered mission is stored as QGC uploads it
        self.items: list[MissionItem] = (list(cfg.mission) if cfg.flavour == "arduplane"
                                         else px4_from_file_numbering(cfg.mission))
        self._exec: MissionExec | None = None
        self._rebuild_mission()
        self._nav_memory = 0.0
        self.bank_cmd = 0.0
        self._controls = Controls(0.0, 0.0, cfg.airframe.throttle_trim)
        self._loiter: Orbit | None = None
        self._enter_mode_nav()
        # externally forced axes: (value, time of last message)
        self.forced_roll: tuple[float, float] | None = None
        self.forced_pitch: tuple[float, float] | None = None
        self.forced_throttle: tuple[float, float] | None = None
        self._setpoint_times: list[float] = []
        self._upload: dict[str, Any] | None = None
        self.nav_xtrack_m = 0.0
        self._hold = HoldGains(throttle_trim=cfg.airframe.throttle_trim)
        self.ground: GroundPhase | None = None
        if not cfg.on_ground:  # HOME_POSITION is streamed by the ground-phase mock only
            self.rates_hz[M.MAVLINK_MSG_ID_HOME_POSITION] = 0.0
        if cfg.on_ground:
            self.ground = GroundPhase(cfg.start_north_m, cfg.start_east_m, cfg.heading_rad,
                                      cfg.airframe.trim_airspeed_m_s, self.flavour is PX4)
            self._sync_ground_state(0.0)

    # ---- what the parameters set ---------------------------------------------------------

    @property
    def roll_limit_rad(self) -> float:
        """ROLL_LIMIT_DEG / FW_R_LIM: the bank the autopilot allows, itself or forced."""
        p = self.params
        return math.radians(p["ROLL_LIMIT_DEG"] if self.flavour is ARDUPLANE else p["FW_R_LIM"])

    @property
    def loiter_radius_m(self) -> float:
        """WP_LOITER_RAD (magnitude; its sign is the direction) / NAV_LOITER_RAD."""
        p = self.params
        return abs(p["WP_LOITER_RAD"] if self.flavour is ARDUPLANE else p["NAV_LOITER_RAD"])

    @property
    def loiter_clockwise(self) -> bool:
        return self.flavour is not ARDUPLANE or self.params["WP_LOITER_RAD"] >= 0

    @property
    def offboard_loss_s(self) -> float:
        """PX4 COM_OF_LOSS_T; ArduPlane's GUIDED override lapses after a fixed 3 s."""
        return self.params["COM_OF_LOSS_T"] if self.flavour is PX4 else self.cfg.offboard_loss_s

    @property
    def cruise_airspeed_m_s(self) -> float:
        """AIRSPEED_CRUISE; PX4: FW_AIRSPD_TRIM, never above FW_AIRSPD_MAX."""
        p = self.params
        if self.flavour is ARDUPLANE:
            return p["AIRSPEED_CRUISE"]
        return min(p["FW_AIRSPD_TRIM"], p["FW_AIRSPD_MAX"])

    @property
    def acceptance_radius_m(self) -> float:
        """WP_RADIUS / NAV_ACC_RAD: a leg is done within this of its end (or past it)."""
        return self.params["WP_RADIUS"] if self.flavour is ARDUPLANE else self.params["NAV_ACC_RAD"]

    def _nav_law(self) -> L1Law:
        if self.flavour is ARDUPLANE:
            return L1Law(period_s=self.params["NAVL1_PERIOD"],
                         damping=self.params["NAVL1_DAMPING"])
        return L1Law()

    def _on_param(self, msg: Any, now_s: float) -> None:
        """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET, each answered with PARAM_VALUE
        (unknown names are ignored, as both autopilots do)."""
        mtype = msg.get_type()
        names = [s.name for s in self.params.specs]
        if mtype == "PARAM_REQUEST_LIST":
            for name in names:
                self._send(self.params.param_value_message(name))
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if mtype == "PARAM_REQUEST_READ" and 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name not in names:
            return
        if mtype == "PARAM_SET":
            value = self.params.from_wire(name, msg.param_value, msg.param_type)
            self.params.set(name, value)
            self._apply_params(name)
        self._send(self.params.param_value_message(name))

    def _on_ftp(self, msg: Any) -> None:
        """MAVLink FTP is not modelled: every request is answered NAK UnknownCommand (the
        reply the protocol defines), so a GCS that tries FTP first (MAVProxy's param fetch)
        falls back to the parameter protocol at once instead of timing out."""
        req = bytes(msg.payload)
        if len(req) < 12:
            return
        seq = int.from_bytes(req[0:2], "little")
        payload = bytearray(251)
        payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        payload[2] = req[2]  # session
        payload[3] = 129  # NAK
        payload[4] = 1  # size: the error code
        payload[5] = req[3]  # the opcode refused
        payload[12] = 7  # UnknownCommand
        self._send(M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                            msg.get_srcComponent(),
                                                            list(payload)))

    def _apply_params(self, name: str) -> None:
        if name in ("WP_LOITER_RAD", "NAV_LOITER_RAD") and self._loiter is not None:
            o = self._loiter
            self._loiter = Orbit(o.centre_n_m, o.centre_e_m, self.loiter_radius_m,
                                 clockwise=self.loiter_clockwise)
        if name in ("WP_LOITER_RAD", "NAV_LOITER_RAD", "WP_RADIUS", "NAV_ACC_RAD"):
            ex = self._exec
            if ex is not None:
                ex.loiter_radius_m, ex.acceptance_m = self.loiter_radius_m, self.acceptance_radius_m

    # ---- modes --------------------------------------------------------------------------

    def _mode_from_name(self, name: str) -> int:
        if self.flavour is ARDUPLANE:
            table = {"AUTO": ARDUPLANE_AUTO, "LOITER": ARDUPLANE_LOITER, "GUIDED": ARDUPLANE_GUIDED,
                     "RTL": ARDUPLANE_RTL, "TAKEOFF": ARDUPLANE_TAKEOFF}
            return table[name]
        table = {"AUTO": px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_MISSION),
                 "LOITER": px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER),
                 "RTL": px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
                 "GUIDED": px4_custom_mode(PX4_MAIN_OFFBOARD),
                 "POSCTL": px4_custom_mode(PX4_MAIN_POSCTL)}
        return table[name]

    def _nav_kind(self) -> str:
        """What the autopilot's own navigation does in the current mode."""
        if self.flavour is ARDUPLANE:
            return {ARDUPLANE_AUTO: "mission", ARDUPLANE_LOITER: "loiter",
                    ARDUPLANE_GUIDED: "loiter", ARDUPLANE_RTL: "home",
                    ARDUPLANE_TAKEOFF: "loiter"}.get(self.custom_mode,
                                                                          "level")
        main, sub = px4_split(self.custom_mode)
        if main == PX4_MAIN_AUTO:
            return {PX4_SUB_MISSION: "mission", PX4_SUB_LOITER: "loiter",
                    PX4_SUB_RTL: "home"}.get(sub, "loiter")
        return "level"  # POSCTL wings level; OFFBOARD without a stream is handled as failsafe

    def _enter_mode_nav(self) -> None:
        kind = self._nav_kind()
        s = self.state
        if kind == "loiter":
            self._loiter = Orbit(s.north_m, s.east_m, self.loiter_radius_m,
                                 clockwise=self.loiter_clockwise)
        elif kind == "home":
            self._loiter = Orbit(0.0, 0.0, self.loiter_radius_m, clockwise=self.loiter_clockwise)
        else:
            self._loiter = None
        self._nav_memory = 0.0

    def set_mode(self, custom_mode: int, now_s: float) -> int:
        """Apply a mode change request; returns the MAV_RESULT."""
        if self.flavour is ARDUPLANE:
            if custom_mode not in ARDUPLANE_MODES:
                return M.MAV_RESULT_UNSUPPORTED
        else:
            main, _ = px4_split(custom_mode)
            if main not in PX4_MAIN:
                return M.MAV_RESULT_UNSUPPORTED
            if main == PX4_MAIN_OFFBOARD and not self._offboard_signal_ok(now_s):
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        if custom_mode != self.custom_mode:
            self.custom_mode = custom_mode
            self.intended_mode = custom_mode
            self._enter_mode_nav()
        return M.MAV_RESULT_ACCEPTED

    def _offboard_signal_ok(self, now_s: float) -> bool:
        """PX4: a setpoint stream of at least offboard_min_rate_hz, fresh within the loss
        timeout."""
        ts = [t for t in self._setpoint_times if now_s - t <= 1.0]
        if not ts or now_s - ts[-1] > self.offboard_loss_s:
            return False
        return len(ts) >= self.cfg.offboard_min_rate_hz

    @property
    def mode_name(self) -> str:
        return self.flavour.mode_name(self.custom_mode)

    @property
    def in_guided(self) -> bool:
        return self.flavour.is_guided(self.custom_mode)

    # ---- bytes in -----------------------------------------------------------------------

    def receive(self, data: bytes, now_s: float) -> None:
        msgs = wire.parse(self.mav, data)
        if msgs is None:
            self.stats.bad_frames += 1
            return
        for msg in msgs:
            self.handle(msg, now_s)

    def handle(self, msg: Any, now_s: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if wire.failed_signing(msg):
                self.stats.refused_unsigned_or_forged += 1
            else:
                self.stats.bad_frames += 1
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.cfg.sysid):
            self.stats.foreign_frames += 1
            return
        if mtype == "SET_ATTITUDE_TARGET":
            self._on_attitude_target(msg, now_s)
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, now_s)
        elif mtype == "MISSION_REQUEST_LIST":
            self._send(M.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                       msg.get_srcComponent(),
                                                       len(self.items), 0))
        elif mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_item_request(msg)
        elif mtype == "MISSION_COUNT":
            self._upload = {"count": msg.count, "items": [], "src": (msg.get_srcSystem(),
                                                                    msg.get_srcComponent())}
            self._request_upload_item()
        elif mtype in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_upload_item(msg)
        elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._on_param(msg, now_s)
        elif mtype == "FILE_TRANSFER_PROTOCOL":
            self._on_ftp(msg)

    def _on_attitude_target(self, msg: Any, now_s: float) -> None:
        self.stats.setpoints_received += 1
        sp = wire.decode(msg)
        if isinstance(sp, wire.Invalid):  # NaN thrust, a zero quaternion...: refused
            self.stats.invalid_setpoints += 1
            return
        if self.flavour is PX4:
            self._setpoint_times.append(now_s)
            self._setpoint_times = [t for t in self._setpoint_times if now_s - t <= 2.0]
            if sp.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
                return
            self.forced_roll = (sp.roll_rad, now_s)
            self.forced_pitch = (sp.pitch_rad, now_s)
            if not sp.type_mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
                self.forced_throttle = (sp.thrust, now_s)
            if self.in_guided:
                self.stats.setpoints_applied += 1
            else:
                self.stats.setpoints_ignored_not_guided += 1
            return
        # ArduPlane: GCS_MAVLINK_Plane::handle_set_attitude_target
        if not self.in_guided:
            self.stats.setpoints_ignored_not_guided += 1
            return
        inv = sp.type_mask ^ 0xFF
        attitude_mask = inv & 0b10000111
        all_angles = attitude_mask == 0b10000000
        if attitude_mask & 0b10000001 or all_angles:
            self.forced_roll = (sp.roll_rad, now_s)
        if attitude_mask & 0b10000010 or all_angles:
            self.forced_pitch = (sp.pitch_rad, now_s)
        if inv & 0b01000000:
            self.forced_throttle = (sp.thrust, now_s)
        self.stats.setpoints_applied += 1

    def _on_command(self, msg: Any, now_s: float) -> None:
        self.stats.commands += 1
        cmd = msg.command
        result = M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_DO_SET_MODE:
            result = self.set_mode(self.flavour.custom_mode_from_params(msg.param2, msg.param3),
                                   now_s)
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 >= 0.5
            result = M.MAV_RESULT_ACCEPTED
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval_us = int(msg.param1), msg.param2
            if mid not in DEFAULT_RATES_HZ:
                result = M.MAV_RESULT_DENIED
            else:
                if interval_us < 0:
                    self.rates_hz[mid] = 0.0
                elif interval_us == 0:
                    self.rates_hz[mid] = DEFAULT_RATES_HZ[mid]
                else:
                    self.rates_hz[mid] = 1e6 / interval_us
                self._next_due[mid] = now_s
                result = M.MAV_RESULT_ACCEPTED
        self._send(wire.command_ack(cmd, result, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_item_request(self, msg: Any) -> None:
        seq = msg.seq
        if not 0 <= seq < len(self.items):
            self._send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                     M.MAV_MISSION_INVALID_SEQUENCE, 0))
            return
        it = self.items[seq]
        if seq == 0 and self.rules.first_seq == 1 and not self.has_home:
            # ArduPilot before its home is set: item 0 holds zeros (AP_Mission home slot)
            it = MissionItem(0, it.frame, it.command, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)
        if msg.get_type() == "MISSION_REQUEST":
            self._send(M.MAVLink_mission_item_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command,
                it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                it.lat_deg, it.lon_deg, it.alt_m, 0))
        else:
            self._send(wire.mission_item_int(msg.get_srcSystem(), msg.get_srcComponent(), it))

    def _request_upload_item(self) -> None:
        up = self._upload
        assert up is not None
        seq = len(up["items"])
        if up["items"] and up["items"][-1].command in self.rules.rejects:
            # PX4 parse_mavlink_mission_item: an unknown command ends the upload
            self._send(M.MAVLink_mission_ack_message(*up["src"], M.MAV_MISSION_UNSUPPORTED, 0))
            self._upload = None
            return
        if seq >= up["count"]:
            self.items = up["items"]
            self._rebuild_mission()
            self._send(M.MAVLink_mission_ack_message(*up["src"], M.MAV_MISSION_ACCEPTED, 0))
            self._upload = None
            return
        self._send(M.MAVLink_mission_request_int_message(*up["src"], seq, 0))

    def _on_upload_item(self, msg: Any) -> None:
        up = self._upload
        item = wire.decode(msg)
        if up is None or msg.seq != len(up["items"]) or isinstance(item, wire.Invalid):
            return
        up["items"].append(item)
        self._request_upload_item()

    def _rebuild_mission(self) -> None:
        """A new mission starts from its first item, the leg from where the vehicle is."""
        self._exec = None
        if self.items:
            self._exec = MissionExec(self.rules, self.items, self.frame, self.loiter_radius_m,
                                     self.acceptance_radius_m,
                                     (self.state.north_m, self.state.east_m))

    @property
    def has_home(self) -> bool:
        return self.state.t_s >= self.cfg.home_after_s

    # ---- time ---------------------------------------------------------------------------

    def advance(self, now_s: float) -> None:
        """Integrate the vehicle up to ``now_s`` and queue the telemetry that fell due."""
        while self.state.t_s + self._dt <= now_s + 1e-9:
            if self.ground is not None and not self.ground.flying:
                self._ground_step(self._dt)
                continue
            if self._k % self._nav_every == 0:
                self._autopilot_step(self.state.t_s)
            self.state = step(self.state, self._controls, self.cfg.airframe, self.cfg.wind,
                              self._dt, self._gust_draw())
            self._k += 1
        self._emit_telemetry(now_s)

    # ---- the ground phase (sitl_mock.ground) ----------------------------------------------

    def _takeoff_seq(self) -> int | None:
        """The current mission item, if it is a take-off."""
        ex = self._exec
        it = ex.items.get(ex.seq) if ex is not None else None
        return it.seq if it is not None and it.command == M.MAV_CMD_NAV_TAKEOFF else None

    def _ground_step(self, dt: float) -> None:
        g = self.ground
        assert g is not None
        if self.armed and self.custom_mode == self._mode_from_name("AUTO"):
            seq = self._takeoff_seq()
            if seq is not None:
                g.start(next(it.alt_m for it in self.items if it.seq == seq))
        elif self.armed and self.flavour is ARDUPLANE and self.custom_mode == ARDUPLANE_TAKEOFF:
            g.start(TKOFF_ALT_M, TKOFF_DIST_M)
        g.step(dt, self.armed)
        self._sync_ground_state(self.state.t_s + dt)
        if g.flying:  # airborne: the dynamics take over, the navigation goes on from here
            self.state = start_state(g.north_m, g.east_m, g.height_m, g.heading_rad,
                                     self.cfg.airframe, self.state.t_s)._replace(
                                         airspeed_m_s=g.speed_m_s)
            if self._exec is not None and self._takeoff_seq() is not None:
                self._exec.complete_current((g.north_m, g.east_m))  # verify_takeoff: at altitude
            self._enter_mode_nav()

    def _sync_ground_state(self, t_s: float) -> None:
        g = self.ground
        assert g is not None
        self.state = VehicleState(t_s, g.north_m, g.east_m, -g.height_m, g.heading_rad, 0.0,
                                  0.0, g.speed_m_s)
        self._controls = Controls(0.0, 0.0, 1.0 if g.speed_m_s > 0 and self.armed else 0.0)

    def _velocity_ned(self) -> tuple[float, float, float]:
        if self.ground is not None and not self.ground.flying:
            return self.ground.velocity_ned()
        return ground_velocity(self.state, self.cfg.wind)

    def _landed_state(self) -> int:
        if self.ground is not None:
            return self.ground.landed_state()
        return M.MAV_LANDED_STATE_IN_AIR

    def next_deadline_s(self) -> float:
        """When :meth:`advance` next has telemetry to send (a stream, the heartbeat among
        them, falling due; inf if none). The vehicle integrates lazily up to whatever time
        advance is given, so nothing else needs a wake-up: the shell sleeps until this or a
        datagram."""
        due = [t for mid, t in self._next_due.items() if self.rates_hz.get(mid, 0.0) > 0.0]
        return min(due, default=math.inf)

    def _gust_draw(self) -> tuple[float, float]:
        if self.cfg.wind.gust_sigma_m_s <= 0.0:
            return (0.0, 0.0)
        g = self.rng.standard_normal(2)
        return (float(g[0]), float(g[1]))

    def _fresh(self, forced: tuple[float, float] | None, now_s: float, timeout: float) -> bool:
        return forced is not None and now_s - forced[1] < timeout

    def _autopilot_step(self, now_s: float) -> None:
        s = self.state
        cfg = self.cfg
        if self.flavour is PX4:
            self._px4_failsafe(now_s)
        forced_roll = forced_pitch = forced_thr = None
        if self.in_guided:
            timeout = cfg.guided_timeout_s if self.flavour is ARDUPLANE else self.offboard_loss_s
            if self._fresh(self.forced_roll, now_s, timeout):
                forced_roll = self.forced_roll[0]  # type: ignore[index]
            if self._fresh(self.forced_pitch, now_s, timeout):
                forced_pitch = self.forced_pitch[0]  # type: ignore[index]
            if self._fresh(self.forced_throttle, now_s, timeout):
                forced_thr = self.forced_throttle[0]  # type: ignore[index]
        v_n, v_e, v_d = ground_velocity(s, cfg.wind)
        dt_nav = 1.0 / cfg.nav_hz
        if forced_roll is not None:
            bank = max(-self.roll_limit_rad, min(self.roll_limit_rad, forced_roll))
            self.nav_xtrack_m = 0.0
        else:
            bank = self._own_navigation(s, v_n, v_e, dt_nav)
        self.bank_cmd = bank
        target_alt = cfg.alt_m
        if self._exec is not None and self._nav_kind() == "mission":
            target_alt = self._exec.target_alt_m(cfg.alt_m)  # LOITER_TO_ALT
        pitch, thr = altitude_airspeed_hold(-s.down_m, -v_d, s.airspeed_m_s, target_alt,
                                            self.cruise_airspeed_m_s, s.bank_rad,
                                            self._hold)
        if forced_pitch is not None:
            pitch = forced_pitch
        if forced_thr is not None:
            thr = forced_thr
        if not self.armed:
            thr = 0.0
        self._controls = Controls(bank, pitch, thr)

    def _px4_failsafe(self, now_s: float) -> None:
        """Offboard loss: leave for the mode COM_OBL_RC_ACT names (0 Position by default);
        come back when the stream resumes. 7 (Disarm) disarms; 6 (Terminate) is taken as it."""
        intended_offboard = px4_split(self.intended_mode)[0] == PX4_MAIN_OFFBOARD
        if not intended_offboard:
            return
        ok = self._offboard_signal_ok(now_s)
        if self.in_guided and not ok:
            action = int(self.params["COM_OBL_RC_ACT"])
            if action >= 6:
                self.armed = False
            self.custom_mode = OFFBOARD_LOSS_MODES.get(action, px4_custom_mode(PX4_MAIN_POSCTL))
            self._enter_mode_nav()
        elif not self.in_guided and ok:
            self.custom_mode = self.intended_mode

    def _own_navigation(self, s: VehicleState, v_n: float, v_e: float, dt: float) -> float:
        kind = self._nav_kind()
        mission: Mission | None = None
        if kind == "mission" and self._exec is not None:
            seg = self._exec.update(s.north_m, s.east_m, v_n, v_e, -s.down_m, s.t_s)
            if self._exec.changed:
                self._nav_memory = 0.0
            mission = Mission((seg,)) if seg is not None else None
        elif kind in ("loiter", "home") and self._loiter is not None:
            mission = Mission((self._loiter,))
        if mission is None:
            self.nav_xtrack_m = 0.0
            return 0.0
        res = guidance_update(mission, 0, s.north_m, s.east_m, v_n, v_e, self._nav_law(),
                              self._nav_memory, self.bank_cmd, dt,
                              BankLimits(self.roll_limit_rad, math.radians(90.0)))
        self._nav_memory = res.memory
        self.nav_xtrack_m = ardupilot_xtrack_sign(res.error.curvature_1_m) * res.error.ys_m
        return res.bank_cmd_rad

    # ---- bytes out ----------------------------------------------------------------------

    def _send(self, msg: Any) -> None:
        self.mav.send(msg)

    def outgoing(self) -> list[bytes]:
        return self._outbox.take()

    def _base_mode(self) -> int:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self._nav_kind() != "level" or self.in_guided:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return base

    def _emit_telemetry(self, now_s: float) -> None:
        for mid, rate in self.rates_hz.items():
            if rate <= 0.0 or now_s < self._next_due[mid]:
                continue
            if mid == M.MAVLINK_MSG_ID_HOME_POSITION and not self.has_home:
                continue  # no home yet: neither autopilot sends one
            # keep the schedule, but never burst after a stall
            self._next_due[mid] = max(self._next_due[mid] + 1.0 / rate, now_s)
            self._send(self._telemetry_message(mid, now_s))

    def _telemetry_message(self, mid: int, now_s: float) -> Any:
        s, cfg = self.state, self.cfg
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return wire.heartbeat(M.MAV_TYPE_FIXED_WING, self.flavour.autopilot_id,
                                  self._base_mode(), self.custom_mode, M.MAV_STATE_ACTIVE)
        v_n, v_e, v_d = self._velocity_ned()
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                        self._landed_state())
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            return wire.home_position(cfg.lat_deg, cfg.lon_deg, cfg.home_alt_m)
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            n, e = s.north_m, s.east_m
            if cfg.pos_sigma_m > 0 or cfg.vel_sigma_m_s > 0:
                z = self.rng.standard_normal(4)
                n += cfg.pos_sigma_m * z[0]
                e += cfg.pos_sigma_m * z[1]
                v_n += cfg.vel_sigma_m_s * z[2]
                v_e += cfg.vel_sigma_m_s * z[3]
            lat, lon, alt = self.frame.to_geodetic(n, e, s.down_m)
            return wire.global_position_int(now_s, lat, lon, alt, -s.down_m, v_n, v_e, v_d,
                                            s.heading_rad)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return wire.attitude(now_s, s.bank_rad, s.pitch_rad, s.heading_rad)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            return wire.vfr_hud(s.airspeed_m_s, math.hypot(v_n, v_e), s.heading_rad,
                                self._controls.throttle, cfg.home_alt_m - s.down_m, -v_d)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return wire.sys_status(12.6, 90, SENSORS_PRESENT, SENSORS_PRESENT,
                                   SENSORS_PRESENT | M.MAV_SYS_STATUS_GEOFENCE)
        if mid == M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
            return wire.nav_controller_output(self.bank_cmd, self._controls.pitch_cmd_rad,
                                              s.heading_rad, s.heading_rad, 0.0,
                                              cfg.alt_m + s.down_m, self.nav_xtrack_m)
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            seq = self._exec.seq if self._exec is not None else 0
            return wire.mission_current(seq, self.rules.mission_current_total(len(self.items)))
        tn, te = self._nav_target()
        lat, lon, _ = self.frame.to_geodetic(tn, te, 0.0)
        return wire.position_target_global_int(now_s, lat, lon, cfg.alt_m)

    def _nav_target(self) -> tuple[float, float]:
        """Where the autopilot's navigation is heading: the end of the active leg, or the
        centre of the orbit it holds (what POSITION_TARGET_GLOBAL_INT reports)."""
        kind = self._nav_kind()
        if kind == "mission" and self._exec is not None and self._exec.segment is not None:
            seg = self._exec.segment
            if isinstance(seg, Orbit):
                return seg.centre_n_m, seg.centre_e_m
            return seg.n2_m, seg.e2_m
        if self._loiter is not None:
            return self._loiter.centre_n_m, self._loiter.centre_e_m
        return self.state.north_m, self.state.east_m
