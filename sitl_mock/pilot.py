"""Setpoint intake (SET_ATTITUDE_TARGET as ArduPlane or PX4 takes it) and the mock's own
autopilot step: forced axes, its navigation law, and the altitude/airspeed hold.

One link of :class:`sitl_mock.vehicle.MockAutopilot`'s chain of collaborators:
ModeMixin < PilotMixin;
the shared attributes are declared on :class:`sitl_mock.state.MockState`."""

from __future__ import annotations

import math
from typing import Any

from companion.core.guidance import BankLimits, guidance_update
from companion.core.hold import altitude_airspeed_hold
from companion.core.laws import L1Law
from companion.core.path import Mission, Orbit
from companion.mavlink import wire
from companion.mavlink.autopilots import (
    ARDUPLANE,
    PX4,
    ardupilot_xtrack_sign,
)
from companion.mavlink.wire import M
from companion.sim.dynamics import (
    Controls,
    VehicleState,
    ground_velocity,
)
from sitl_mock.modes import ModeMixin


class PilotMixin(ModeMixin):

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

    def _fresh(self, forced: tuple[float, float] | None, now_s: float,
               timeout: float) -> bool:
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

    def _own_navigation(self, s: VehicleState, v_n: float, v_e: float,
                        dt: float) -> float:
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

    def _nav_law(self) -> L1Law:
        if self.flavour is ARDUPLANE:
            return L1Law(period_s=self.params["NAVL1_PERIOD"],
                         damping=self.params["NAVL1_DAMPING"])
        return L1Law()
