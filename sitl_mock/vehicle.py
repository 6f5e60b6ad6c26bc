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

from typing import Any

import numpy as np

from companion.core.geo import LocalFrame
from companion.core.hold import HoldGains
from companion.core.path import Orbit
from companion.mavlink import wire
from companion.mavlink.autopilots import (
    ARDUPLANE,
    PX4,
    Flavour,
)
from companion.mavlink.wire import M, MissionItem
from companion.sim.dynamics import (
    Controls,
    VehicleState,
    start_state,
    step,
)
from sitl_mock.ground import TKOFF_ALT_M, TKOFF_DIST_M, GroundPhase
from sitl_mock.mission_exec import RULES, MissionExec, px4_from_file_numbering
from sitl_mock.modes import ARDUPLANE_TAKEOFF
from sitl_mock.params import ParamStore, boot_values
from sitl_mock.protocol import ProtocolMixin
from sitl_mock.state import MockConfig, MockStats
from sitl_mock.telemetry import DEFAULT_RATES_HZ


class MockAutopilot(ProtocolMixin):
    """The mock: its own parts are the set-up, time (:meth:`advance`) and the ground phase;
    the rest comes from a chain of collaborators, one module each, all sharing the attributes
    declared on :class:`~sitl_mock.state.MockState` (state, config, what the parameters set):
    :mod:`sitl_mock.modes` (ModeMixin) < :mod:`sitl_mock.pilot` (PilotMixin: setpoint intake,
    own navigation) < :mod:`sitl_mock.telemetry` (TelemetryMixin: bytes out) <
    :mod:`sitl_mock.protocol` (ProtocolMixin: bytes in, commands, mission and parameters)."""

    def __init__(self, cfg: MockConfig) -> None:
        self.cfg = cfg
        self.flavour: Flavour = ARDUPLANE if cfg.flavour == "arduplane" else PX4
        self._outbox = wire.FrameSink()
        self.mav = wire.codec(self._outbox, cfg.sysid, cfg.compid, cfg.signing_key,
                              cfg.signing_unix_time_s)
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
        self.rates_hz = {mid: 0.0 if mid in cfg.unstreamed else hz
                         for mid, hz in DEFAULT_RATES_HZ.items()}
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

    def _gust_draw(self) -> tuple[float, float]:
        if self.cfg.wind.gust_sigma_m_s <= 0.0:
            return (0.0, 0.0)
        g = self.rng.standard_normal(2)
        return (float(g[0]), float(g[1]))




