"""Setpoint shaping: the attitude target sent to the autopilot, from the guidance result and
what the vehicle is doing.

The roll is the guidance law's bank command (0 for wings level). ArduPlane's GUIDED with type
mask 198 takes the roll only and keeps its own TECS for pitch and throttle; PX4 OFFBOARD
attitude control has no such loop, so the companion adds its height/airspeed hold
(:func:`companion.core.hold.pi_hold`: integral action, feed-forward from the autopilot's trims,
targets clamped to what the airframe can do) for pitch and thrust.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from companion.core.hold import HoldGains, PiGains, PiState, Trims, altitude_airspeed_hold, pi_hold
from companion.flight.config import CompanionCounters
from companion.mavlink import wire
from companion.mavlink.autopilots import Flavour
from companion.mavlink.session import MavlinkSession


@dataclass
class VehicleView:
    """The latest attitude (rad), airspeed (m/s), height above home (m, up) and climb rate
    (m/s, up) heard from the autopilot."""

    bank_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    airspeed_m_s: float = 25.0
    rel_alt_m: float = 0.0
    climb_m_s: float = 0.0

    def update(self, rec: Any) -> None:
        """Take an ATTITUDE or VFR_HUD record (others are ignored)."""
        if isinstance(rec, wire.Attitude):
            self.bank_rad, self.pitch_rad, self.yaw_rad = rec.roll_rad, rec.pitch_rad, rec.yaw_rad
        elif isinstance(rec, wire.VfrHud):
            self.airspeed_m_s = rec.airspeed_m_s


@dataclass(frozen=True, slots=True)
class Setpoint:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float  # 0..1; unused (type mask) on ArduPlane


def shape(bank_cmd_rad: float, v: VehicleView, flavour: Flavour, hold_alt_m: float | None,
          cruise_airspeed_m_s: float, gains: HoldGains) -> Setpoint:
    pitch, thrust = 0.0, 0.0
    if flavour.needs_pitch_thrust:
        target_alt = hold_alt_m if hold_alt_m is not None else v.rel_alt_m
        pitch, thrust = altitude_airspeed_hold(v.rel_alt_m, v.climb_m_s, v.airspeed_m_s,
                                               target_alt, cruise_airspeed_m_s, v.bank_rad, gains)
    return Setpoint(bank_cmd_rad, pitch, v.yaw_rad, thrust)


class Shaper:
    """The setpoint from the bank command; for PX4 with the height/airspeed hold
    (:func:`companion.core.hold.pi_hold`), whose target altitude is cruise_alt_m or, if None,
    the height above home at engaging. ``trims``: the autopilot's (FW_THR_TRIM,
    FW_AIRSPD_TRIM/MIN/MAX, FW_P_LIM_*), from the config now, replaceable from parameters;
    ``limited``: why the airspeed held differs from the one asked for (announced once)."""

    def __init__(self, cruise_airspeed_m_s: float, cruise_alt_m: float | None,
                 trims: Trims | None = None) -> None:
        self.cruise_airspeed_m_s = cruise_airspeed_m_s
        self.hold_alt_m = cruise_alt_m
        self.gains = HoldGains()
        self.pi_gains = PiGains()
        self.trims = trims or Trims(airspeed_trim_m_s=cruise_airspeed_m_s,
                                    airspeed_min_m_s=0.6 * cruise_airspeed_m_s,
                                    airspeed_max_m_s=1.3 * cruise_airspeed_m_s)
        self.state = PiState()
        self.limited: str | None = None
        self._last_s: float | None = None

    def on_engaged(self, v: VehicleView) -> None:
        if self.hold_alt_m is None:
            self.hold_alt_m = v.rel_alt_m
        self.state, self._last_s = PiState(reachable_m_s=self.state.reachable_m_s), None

    def shape(self, bank_cmd_rad: float, v: VehicleView, flavour: Flavour,
              now_s: float | None = None, holding: bool = True) -> Setpoint:
        """``holding``: the autopilot flies these setpoints (False for the stream PX4 wants
        before OFFBOARD, which it ignores): only then does the hold integrate and learn what
        full thrust reaches, since before it the aircraft answers the pilot's or the
        autopilot's own throttle, not ours."""
        if not flavour.needs_pitch_thrust or now_s is None:
            return shape(bank_cmd_rad, v, flavour, self.hold_alt_m, self.cruise_airspeed_m_s,
                         self.gains)
        dt = 0.0 if self._last_s is None else min(max(now_s - self._last_s, 0.0), 0.5)
        target_alt = self.hold_alt_m if self.hold_alt_m is not None else v.rel_alt_m
        out = pi_hold(v.rel_alt_m, v.climb_m_s, v.airspeed_m_s, target_alt,
                      self.cruise_airspeed_m_s, v.bank_rad, self.trims, self.pi_gains,
                      self.state, dt)
        if holding:
            self._last_s, self.state, self.limited = now_s, out.state, out.limited
        return Setpoint(bank_cmd_rad, out.pitch_rad, v.yaw_rad, out.throttle)


class SetpointStream:
    """Sends setpoints through the session and keeps their times and counts."""

    def __init__(self, session: MavlinkSession, counters: CompanionCounters,
                 rate_hz: float) -> None:
        self.session = session
        self.counters = counters
        self.period_s = 1.0 / rate_hz
        self.last_s = float("-inf")
        self.times: deque[float] = deque(maxlen=64)

    def due(self, now_s: float, periods: float = 1.0) -> bool:
        return now_s - self.last_s >= periods * self.period_s

    def send(self, sp: Setpoint, flavour: Flavour, now_s: float, *, guided: bool,
             roll_limit_rad: float, prestream: bool = False,
             wings_level: bool = False) -> str | None:
        """Send it, checked just before encoding (the session's send_attitude_target); None
        when sent, else why not (nothing was sent; the caller's failsafe must act)."""
        why = self.session.send_attitude_target(now_s, flavour.type_mask, sp.roll_rad,
                                                sp.pitch_rad, sp.yaw_rad, sp.thrust,
                                                roll_limit_rad)
        if why is not None:
            self.counters.setpoints_refused += 1
            return why
        self.last_s = now_s
        self.times.append(now_s)
        c = self.counters
        c.setpoints_sent += 1
        if wings_level:
            c.wings_level_setpoints += 1
        if prestream:
            c.prestream_setpoints += 1
        elif not guided:
            c.setpoints_outside_guided += 1
        return None
