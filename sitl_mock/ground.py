"""The ground phase of a fixed-wing mock: parked, the take-off roll and the climb-out, until
the aircraft is flying and the point-mass dynamics take over (pure; time is an argument).

As the real autopilots do it (read in their sources):

- ArduPlane, AUTO with a NAV_TAKEOFF item or TAKEOFF mode (ArduPlane/mode_takeoff.cpp): full
  throttle along the runway heading, rotation, a climb at TKOFF_LVL_PITCH (15 deg) wings level;
  the take-off ends when the height reaches the target less 2 m ("altitude_cm >= alt*100 -
  200") or the aircraft is TKOFF_DIST (200 m) from the start (TAKEOFF mode). AUTO then goes on
  to the next item; TAKEOFF mode loiters there. Target: the item's altitude, or TKOFF_ALT (50 m).
  EXTENDED_SYS_STATE.landed_state (GCS_MAVLINK_Plane::landed_state): IN_AIR once
  ``is_flying()``, ON_GROUND before; here: from rotation on.
- PX4, a mission starting with a take-off item (navigator, RunwayTakeoff): the same roll and
  climb; landed_state ON_GROUND while the land detector says landed (the roll), TAKEOFF while
  the current position setpoint is the take-off (the climb), IN_AIR after.

The roll's acceleration and the climb angle are round figures for a small airframe, not
autopilot parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from companion.mavlink.wire import M

ROLL_ACCEL_M_S2 = 2.5
CLIMB_ANGLE_RAD = math.radians(10.0)  # flight-path angle at TKOFF_LVL_PITCH 15 deg
ROTATE_FRACTION = 0.8  # rotate at this share of the trim airspeed
TKOFF_ALT_M = 50.0  # ArduPlane TKOFF_ALT default
TKOFF_DIST_M = 200.0  # ArduPlane TKOFF_DIST default
ALT_MARGIN_M = 2.0  # mode_takeoff.cpp: done at the target less 2 m


class Stage(Enum):
    PARKED = "parked"
    ROLL = "roll"
    CLIMB = "climb"
    FLYING = "flying"


@dataclass
class GroundPhase:
    """Position in the mock's local frame (north, east, m), height above home (m, up),
    speed along the heading (m/s)."""

    north_m: float
    east_m: float
    heading_rad: float
    trim_airspeed_m_s: float
    px4: bool
    stage: Stage = Stage.PARKED
    height_m: float = 0.0
    speed_m_s: float = 0.0
    target_height_m: float = TKOFF_ALT_M
    max_dist_m: float = math.inf
    _start: tuple[float, float] = (0.0, 0.0)

    @property
    def flying(self) -> bool:
        return self.stage is Stage.FLYING

    @property
    def climb_m_s(self) -> float:
        return self.speed_m_s * math.sin(CLIMB_ANGLE_RAD) if self.stage is Stage.CLIMB else 0.0

    def velocity_ned(self) -> tuple[float, float, float]:
        horiz = self.speed_m_s * (math.cos(CLIMB_ANGLE_RAD) if self.stage is Stage.CLIMB
                                  else 1.0)
        return (horiz * math.cos(self.heading_rad), horiz * math.sin(self.heading_rad),
                -self.climb_m_s)

    def start(self, target_height_m: float, max_dist_m: float = math.inf) -> None:
        """Begin the take-off (armed, in a take-off item or mode)."""
        if self.stage is Stage.PARKED:
            self.stage = Stage.ROLL
            self.target_height_m = max(target_height_m, ALT_MARGIN_M + 1.0)
            self.max_dist_m = max_dist_m
            self._start = (self.north_m, self.east_m)

    def step(self, dt_s: float, armed: bool) -> None:
        if self.stage is Stage.PARKED or self.flying:
            return
        if not armed:  # disarmed on the roll: throttle cut, brakes
            self.speed_m_s = max(0.0, self.speed_m_s - 2 * ROLL_ACCEL_M_S2 * dt_s)
            if self.stage is Stage.ROLL and self.speed_m_s == 0.0:
                self.stage = Stage.PARKED
            return
        if self.stage is Stage.ROLL:
            self.speed_m_s = min(self.trim_airspeed_m_s, self.speed_m_s + ROLL_ACCEL_M_S2 * dt_s)
            if self.speed_m_s >= ROTATE_FRACTION * self.trim_airspeed_m_s:
                self.stage = Stage.CLIMB
        elif self.stage is Stage.CLIMB:
            self.speed_m_s = min(self.trim_airspeed_m_s, self.speed_m_s + ROLL_ACCEL_M_S2 * dt_s)
            self.height_m += self.climb_m_s * dt_s
        v_n, v_e, _ = self.velocity_ned()
        self.north_m += v_n * dt_s
        self.east_m += v_e * dt_s
        dist = math.hypot(self.north_m - self._start[0], self.east_m - self._start[1])
        if self.stage is Stage.CLIMB and (
                self.height_m >= self.target_height_m - ALT_MARGIN_M or dist >= self.max_dist_m):
            self.stage = Stage.FLYING

    def landed_state(self) -> int:
        """MAV_LANDED_STATE as each autopilot reports it (see the module docstring)."""
        if self.stage in (Stage.PARKED, Stage.ROLL):
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.stage is Stage.CLIMB:
            return M.MAV_LANDED_STATE_TAKEOFF if self.px4 else M.MAV_LANDED_STATE_IN_AIR
        return M.MAV_LANDED_STATE_IN_AIR
