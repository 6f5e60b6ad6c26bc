"""Fixed-wing point-mass dynamics (pure).

State in local NED: north_m, east_m, down_m; heading_rad is the nose direction (from north,
clockwise), bank_rad positive right wing down, pitch_rad positive nose up. Course (the ground
track) follows from heading, airspeed and wind; it is not a state.

Model
- Roll: first-order lag to the commanded bank, exact discretisation
  phi+ = phi_c + (phi - phi_c) exp(-dt / tau_roll), the command clamped to the roll limit
  plus an optional constant bias (a roll controller that settles off its command); then, if
  set, the autopilot's roll rate limit |phi+ - phi| <= rate dt.
- Coordinated turn: heading' = g tan(phi) / V_air.
- Pitch: first-order lag to the commanded pitch; climb rate V_air sin(pitch).
- Airspeed: V' = k_thr (throttle - throttle_trim) - g sin(pitch) - (V - V_trim) / tau_speed,
  so trim throttle and level flight hold the trim airspeed.
- Wind: steady (speed, direction *from* which it blows, meteorological convention) plus an
  optional gust per horizontal axis, a first-order Gauss-Markov process
  g+ = g exp(-dt/tau) + sigma sqrt(1 - exp(-2 dt/tau)) w, with w ~ N(0, 1) handed in by the
  caller (who owns the seeded generator), so this module stays pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from companion.core.units import GRAVITY_M_S2


@dataclass(frozen=True, slots=True)
class AirframeParams:
    trim_airspeed_m_s: float = 25.0
    roll_tau_s: float = 0.3
    roll_limit_rad: float = math.radians(45.0)
    roll_rate_limit_rad_s: float = 0.0  # the autopilot's roll rate limit (0: none)
    pitch_tau_s: float = 0.5
    pitch_limit_rad: float = math.radians(20.0)
    throttle_trim: float = 0.5
    throttle_accel_m_s2: float = 8.0  # dV/dt per unit throttle above trim
    speed_tau_s: float = 8.0
    min_airspeed_m_s: float = 8.0
    bank_bias_rad: float = 0.0  # the roll loop settles this far from the command


@dataclass(frozen=True, slots=True)
class WindParams:
    speed_m_s: float = 0.0
    from_rad: float = 0.0
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 3.0

    north_m_s: float = field(init=False)  # the steady wind vector (blowing toward), m/s
    east_m_s: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "north_m_s", -self.speed_m_s * math.cos(self.from_rad))
        object.__setattr__(self, "east_m_s", -self.speed_m_s * math.sin(self.from_rad))


class VehicleState(NamedTuple):
    t_s: float
    north_m: float
    east_m: float
    down_m: float
    heading_rad: float
    bank_rad: float
    pitch_rad: float
    airspeed_m_s: float
    gust_n_m_s: float = 0.0
    gust_e_m_s: float = 0.0


class Controls(NamedTuple):
    bank_cmd_rad: float
    pitch_cmd_rad: float = 0.0
    throttle: float = 0.5


def ground_velocity(state: VehicleState, wind: WindParams) -> tuple[float, float, float]:
    """(v_n, v_e, v_d) in m/s: air velocity along the nose plus steady wind plus gust."""
    horiz = state.airspeed_m_s * math.cos(state.pitch_rad)
    return (
        horiz * math.cos(state.heading_rad) + wind.north_m_s + state.gust_n_m_s,
        horiz * math.sin(state.heading_rad) + wind.east_m_s + state.gust_e_m_s,
        -state.airspeed_m_s * math.sin(state.pitch_rad),
    )


def _limited_commands(controls: Controls, params: AirframeParams) -> tuple[float, float, float]:
    """The commands step() flies: bank (rad, clamped to the roll limit, then the bank bias
    added), pitch (rad, clamped to the pitch limit) and throttle (0..1). A non-finite command
    is taken as neutral (0 rad, trim throttle)."""
    lim = params.roll_limit_rad
    bank_c = controls.bank_cmd_rad
    if not math.isfinite(bank_c):
        bank_c = 0.0
    bank_c = lim if bank_c > lim else (-lim if bank_c < -lim else bank_c)
    bank_c += params.bank_bias_rad
    plim = params.pitch_limit_rad
    pitch_c = controls.pitch_cmd_rad
    if not math.isfinite(pitch_c):
        pitch_c = 0.0
    pitch_c = plim if pitch_c > plim else (-plim if pitch_c < -plim else pitch_c)
    thr = controls.throttle
    if not math.isfinite(thr):
        thr = params.throttle_trim
    thr = 1.0 if thr > 1.0 else (0.0 if thr < 0.0 else thr)
    return bank_c, pitch_c, thr


def _gust_step(gn0: float, ge0: float, wind: WindParams, dt_s: float,
               gust_white: tuple[float, float]) -> tuple[float, float]:
    """The gust (north, east; m/s) after dt_s: a first-order Gauss-Markov process with time
    constant gust_tau_s and stationary sigma gust_sigma_m_s, driven by the unit-normal samples
    gust_white; unchanged when the sigma is 0."""
    if wind.gust_sigma_m_s > 0.0:
        a = math.exp(-dt_s / wind.gust_tau_s)
        b = wind.gust_sigma_m_s * math.sqrt(1.0 - a * a)
        return gn0 * a + b * gust_white[0], ge0 * a + b * gust_white[1]
    return gn0, ge0


def step(
    state: VehicleState,
    controls: Controls,
    params: AirframeParams,
    wind: WindParams,
    dt_s: float,
    gust_white: tuple[float, float] = (0.0, 0.0),
) -> VehicleState:
    """Advance the vehicle by dt_s (> 0) seconds. Non-finite commands are taken as neutral.
    (Written with conditionals rather than min()/max(): it runs at the integration rate.)"""
    exp, sin, cos = math.exp, math.sin, math.cos
    bank_c, pitch_c, thr = _limited_commands(controls, params)

    bank0, pitch0, v0 = state.bank_rad, state.pitch_rad, state.airspeed_m_s
    bank = bank_c + (bank0 - bank_c) * exp(-dt_s / params.roll_tau_s)
    if params.roll_rate_limit_rad_s > 0.0:  # the lag, then the autopilot's rate limit
        d = params.roll_rate_limit_rad_s * dt_s
        bank = bank0 + d if bank > bank0 + d else (bank0 - d if bank < bank0 - d else bank)
    pitch = pitch_c + (pitch0 - pitch_c) * exp(-dt_s / params.pitch_tau_s)
    v_air = v0 if v0 > params.min_airspeed_m_s else params.min_airspeed_m_s
    turn_rate = GRAVITY_M_S2 * math.tan(0.5 * (bank0 + bank)) / v_air
    heading_mid = state.heading_rad + 0.5 * dt_s * turn_rate
    heading = state.heading_rad + dt_s * turn_rate
    if heading > math.pi:
        heading -= 2.0 * math.pi
    elif heading <= -math.pi:
        heading += 2.0 * math.pi

    dv = (
        params.throttle_accel_m_s2 * (thr - params.throttle_trim)
        - GRAVITY_M_S2 * sin(pitch)
        - (v0 - params.trim_airspeed_m_s) / params.speed_tau_s
    )
    airspeed = v0 + dv * dt_s
    if airspeed < params.min_airspeed_m_s:
        airspeed = params.min_airspeed_m_s

    gn0, ge0 = state.gust_n_m_s, state.gust_e_m_s
    gn, ge = _gust_step(gn0, ge0, wind, dt_s, gust_white)

    v_mid = 0.5 * (v0 + airspeed)
    pitch_mid = 0.5 * (pitch0 + pitch)
    horiz = v_mid * cos(pitch_mid)
    v_n = horiz * cos(heading_mid) + wind.north_m_s + 0.5 * (gn0 + gn)
    v_e = horiz * sin(heading_mid) + wind.east_m_s + 0.5 * (ge0 + ge)
    return VehicleState(
        state.t_s + dt_s,
        state.north_m + v_n * dt_s,
        state.east_m + v_e * dt_s,
        state.down_m - v_mid * sin(pitch_mid) * dt_s,
        heading,
        bank,
        pitch,
        airspeed,
        gn,
        ge,
    )


class Measurement(NamedTuple):
    """What telemetry reports: NED position (m), NED ground velocity (m/s), course and ground
    speed derived from it, heading, attitude, airspeed. Noise samples (unit normal) are handed
    in, scaled by the sigmas."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    v_n_m_s: float
    v_e_m_s: float
    v_d_m_s: float
    heading_rad: float
    bank_rad: float
    pitch_rad: float
    airspeed_m_s: float

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.v_n_m_s, self.v_e_m_s)

    @property
    def course_rad(self) -> float:
        return math.atan2(self.v_e_m_s, self.v_n_m_s)


def measure(
    state: VehicleState,
    wind: WindParams,
    pos_sigma_m: float = 0.0,
    vel_sigma_m_s: float = 0.0,
    noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> Measurement:
    """A telemetry sample of ``state``; noise = unit-normal draws for (north, east, v_n, v_e)."""
    v_n, v_e, v_d = ground_velocity(state, wind)
    return Measurement(
        state.t_s,
        state.north_m + pos_sigma_m * noise[0],
        state.east_m + pos_sigma_m * noise[1],
        state.down_m,
        v_n + vel_sigma_m_s * noise[2],
        v_e + vel_sigma_m_s * noise[3],
        v_d,
        state.heading_rad,
        state.bank_rad,
        state.pitch_rad,
        state.airspeed_m_s,
    )


def start_state(
    north_m: float,
    east_m: float,
    alt_m: float,
    heading_rad: float,
    params: AirframeParams,
    t_s: float = 0.0,
) -> VehicleState:
    """Airborne, wings level, at trim airspeed."""
    return VehicleState(t_s, north_m, east_m, -alt_m, heading_rad, 0.0, 0.0,
                        params.trim_airspeed_m_s)

