"""The state of the mock autopilot: its configuration, counters, the attributes every
collaborator (modes, pilot, telemetry, protocol) shares, and what the parameters set."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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
from companion.mavlink.wire import MissionItem
from companion.sim.dynamics import (
    AirframeParams,
    Controls,
    VehicleState,
    WindParams,
)
from sitl_mock.ground import GroundPhase
from sitl_mock.mission_exec import MissionExec
from sitl_mock.params import ParamStore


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
    # message ids this autopilot neither streams nor lets a SET_MESSAGE_INTERVAL turn on (a
    # stream left off in its config); MAV_CMD_REQUEST_MESSAGE still sends one
    unstreamed: tuple[int, ...] = ()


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


class MockState:

    # set by MockAutopilot.__init__; declared here so that every collaborator mixin sees them
    cfg: MockConfig
    flavour: Flavour
    _outbox: wire.FrameSink
    mav: Any
    frame: LocalFrame
    state: VehicleState
    rng: np.random.Generator
    stats: MockStats
    params: ParamStore
    armed: bool
    custom_mode: int
    intended_mode: int
    rates_hz: dict[int, float]
    _next_due: dict[int, float]
    _dt: float
    _nav_every: int
    _k: int
    rules: Any
    items: list[MissionItem]
    _exec: MissionExec | None
    _nav_memory: float
    bank_cmd: float
    _controls: Controls
    _loiter: Orbit | None
    forced_roll: tuple[float, float] | None  # externally forced axes: (value, time of last message)
    forced_pitch: tuple[float, float] | None
    forced_throttle: tuple[float, float] | None
    _setpoint_times: list[float]
    _upload: dict[str, Any] | None
    nav_xtrack_m: float
    _hold: HoldGains
    ground: GroundPhase | None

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

    def _apply_params(self, name: str) -> None:
        if name in ("WP_LOITER_RAD", "NAV_LOITER_RAD") and self._loiter is not None:
            o = self._loiter
            self._loiter = Orbit(o.centre_n_m, o.centre_e_m, self.loiter_radius_m,
                                 clockwise=self.loiter_clockwise)
        if name in ("WP_LOITER_RAD", "NAV_LOITER_RAD", "WP_RADIUS", "NAV_ACC_RAD"):
            ex = self._exec
            if ex is not None:
                ex.loiter_radius_m, ex.acceptance_m = self.loiter_radius_m, self.acceptance_radius_m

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
