"""Bytes out: the telemetry streams of the mock, their rates (SET_MESSAGE_INTERVAL) and how
each message is built from the vehicle state.

One link of :class:`sitl_mock.vehicle.MockAutopilot`'s chain of collaborators:
PilotMixin < TelemetryMixin;
the shared attributes are declared on :class:`sitl_mock.state.MockState`."""

from __future__ import annotations

import math
from typing import Any

from companion.mavlink import wire
from companion.mavlink.autopilots import ARDUPLANE, ARDUPLANE_AUTO
from companion.mavlink.wire import M
from companion.sim.dynamics import (
    ground_velocity,
)
from sitl_mock.pilot import PilotMixin

DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,  # ArduPilot takes SET_MESSAGE_INTERVAL for it, PX4 not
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


# SYS_STATUS as ArduPilot builds it (GCS::update_sensor_status_flags): what the simulated
# aircraft has, all enabled and healthy; no fence present, and the GEOFENCE health bit set
# because no fence has failed (a clear health bit is what MAVProxy reports as "fence breach").
SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
                   | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY)



class TelemetryMixin(PilotMixin):

    def _send(self, msg: Any) -> None:
        self.mav.send(msg)

    def outgoing(self) -> list[bytes]:
        return self._outbox.take()

    def next_deadline_s(self) -> float:
        """When :meth:`advance` next has telemetry to send (a stream, the heartbeat among
        them, falling due; inf if none). The vehicle integrates lazily up to whatever time
        advance is given, so nothing else needs a wake-up: the shell sleeps until this or a
        datagram."""
        due = [t for mid, t in self._next_due.items() if self.rates_hz.get(mid, 0.0) > 0.0]
        return min(due, default=math.inf)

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
            total = self.rules.mission_current_total(len(self.items))
            if self.flavour is ARDUPLANE:
                return wire.mission_current(seq, total, *self._ardupilot_mission_state())
            return wire.mission_current(seq, total)
        tn, te = self._nav_target()
        lat, lon, _ = self.frame.to_geodetic(tn, te, 0.0)
        return wire.position_target_global_int(now_s, lat, lon, cfg.alt_m)

    def _ardupilot_mission_state(self) -> tuple[int, int]:
        """MISSION_CURRENT's (mission_state, mission_mode) as ArduPlane fills them
        (libraries/GCS_MAVLink/GCS_Common.cpp GCS_MAVLINK::send_mission_current and
        ::mission_state): NO_MISSION unless a command besides home is stored
        (AP_Mission::present, ``_cmd_total > 1``); ACTIVE while the mission runs, in AUTO
        (leaving AUTO stops it: MISSION_STOPPED -> NOT_STARTED); mission_mode 1 only in AUTO
        (Plane::current_mode_requires_mission, ``control_mode == &mode_auto``). Seen on
        ArduPlane SITL 90700977c553: AUTO 3/1, GUIDED and LOITER 2/0. COMPLETE (a mission run
        past its last command) is not modelled: the mock's missions end in a loiter."""
        in_auto = self.custom_mode == ARDUPLANE_AUTO
        if len(self.items) <= 1:
            return M.MISSION_STATE_NO_MISSION, int(in_auto)
        if in_auto:
            return M.MISSION_STATE_ACTIVE, 1
        return M.MISSION_STATE_NOT_STARTED, 0

    def _velocity_ned(self) -> tuple[float, float, float]:
        if self.ground is not None and not self.ground.flying:
            return self.ground.velocity_ned()
        return ground_velocity(self.state, self.cfg.wind)

    def _landed_state(self) -> int:
        if self.ground is not None:
            return self.ground.landed_state()
        return M.MAV_LANDED_STATE_IN_AIR
