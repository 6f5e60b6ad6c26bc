"""The flight modes of the mock: names to custom_mode, what the own navigation does in
each, mode changes (DO_SET_MODE) and PX4's offboard-loss failsafe.

One link of :class:`sitl_mock.vehicle.MockAutopilot`'s chain of collaborators:
MockState < ModeMixin;
the shared attributes are declared on :class:`sitl_mock.state.MockState`."""

from __future__ import annotations

from companion.core.path import Orbit
from companion.mavlink.autopilots import (
    ARDUPLANE,
    ARDUPLANE_AUTO,
    ARDUPLANE_GUIDED,
    ARDUPLANE_LOITER,
    ARDUPLANE_MODES,
    ARDUPLANE_RTL,
    PX4_MAIN,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_SUB_LOITER,
    PX4_SUB_MISSION,
    PX4_SUB_RTL,
    px4_custom_mode,
    px4_split,
)
from companion.mavlink.wire import M
from sitl_mock.state import MockState

ARDUPLANE_TAKEOFF = 13  # TAKEOFF mode (ArduPlane/mode.h)


# PX4 COM_OBL_RC_ACT -> the mode the offboard-loss failsafe enters (commander_params.c)
OFFBOARD_LOSS_MODES = {0: px4_custom_mode(PX4_MAIN_POSCTL), 1: px4_custom_mode(2),
                       2: px4_custom_mode(7), 3: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
                       4: px4_custom_mode(PX4_MAIN_AUTO, 6),
                       5: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER)}



class ModeMixin(MockState):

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
