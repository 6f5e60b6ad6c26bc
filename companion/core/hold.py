"""A small altitude/airspeed hold (pure), standing in for an autopilot's TECS.

ArduPlane holds height and airspeed itself while the companion forces roll alone; the mock uses
this law for that, and the companion uses the same shape for PX4, whose attitude offboard runs
no TECS. Pitch from the height error and climb rate, throttle from the airspeed error, both
saturated: a proportional-derivative hold, not ArduPilot's energy controller.

``pi_hold`` is the one the companion flies PX4 OFFBOARD with: the same shape plus integral
action on height and airspeed (so no steady error: the real SIH plane settled 3.3 m/s slow on
the proportional hold), feed-forward from the autopilot's trims (:class:`Trims`), and targets
clamped to what the airframe can do instead of a thrust pinned at its limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class HoldGains:
    k_alt_rad_m: float = 0.02
    k_climb_rad_m_s: float = 0.06
    k_speed_1_m_s: float = 0.08
    pitch_limit_rad: float = math.radians(15.0)
    throttle_trim: float = 0.5


def altitude_airspeed_hold(
    alt_m: float,
    climb_m_s: float,
    airspeed_m_s: float,
    target_alt_m: float,
    target_airspeed_m_s: float,
    bank_rad: float,
    gains: HoldGains,
) -> tuple[float, float]:
    """(pitch_cmd_rad, throttle 0..1). A turn needs 1/cos(bank) lift: a little more pitch."""
    pitch = gains.k_alt_rad_m * (target_alt_m - alt_m) - gains.k_climb_rad_m_s * climb_m_s
    c = math.cos(bank_rad)
    pitch += 0.05 * (1.0 / (c if c > 0.3 else 0.3) - 1.0)
    lim = gains.pitch_limit_rad
    pitch = lim if pitch > lim else (-lim if pitch < -lim else pitch)
    thr = gains.throttle_trim + gains.k_speed_1_m_s * (target_airspeed_m_s - airspeed_m_s)
    thr += 0.5 * math.sin(pitch)
    return pitch, (1.0 if thr > 1.0 else (0.0 if thr < 0.0 else thr))


# ---- the PX4 OFFBOARD hold: integral action, the autopilot's trims, honest limits ----------

@dataclass(frozen=True, slots=True)
class Trims:
    """The autopilot's own trims and limits (PX4 fw_pos_control / TECS parameters, defaults of
    the PX4 release this was read against): FW_THR_TRIM (throttle at FW_AIRSPD_TRIM in level
    flight), FW_AIRSPD_TRIM / MIN / MAX (m/s), FW_P_LIM_MIN / MAX (pitch, rad), FW_THR_MIN /
    MAX. Injectable: the companion fills them from its config now, from the parameters where
    the autopilot reports them."""

    throttle_trim: float = 0.5
    airspeed_trim_m_s: float = 15.0
    airspeed_min_m_s: float = 10.0
    airspeed_max_m_s: float = 20.0
    pitch_min_rad: float = math.radians(-30.0)
    pitch_max_rad: float = math.radians(30.0)
    throttle_min: float = 0.0
    throttle_max: float = 1.0


@dataclass(frozen=True, slots=True)
class PiGains:
    """Height: pitch = k_alt (h_t - h) - k_climb climb + i_alt; airspeed: throttle = ff +
    k_speed (v_t - v) + i_speed. Integrators limited to +/- *_i_max and frozen while the output
    is saturated in the direction they would push (conditional integration)."""

    k_alt_rad_m: float = 0.02
    k_climb_rad_m_s: float = 0.06
    ki_alt_rad_m_s: float = 0.004
    alt_i_max_rad: float = math.radians(8.0)
    k_speed_1_m_s: float = 0.08
    ki_speed_1_m_s2: float = 0.03
    speed_i_max: float = 0.6  # trims from the config may be off by this much thrust
    pitch_limit_rad: float = math.radians(15.0)
    saturated_s: float = 3.0  # thrust at its limit this long: the target is out of reach


@dataclass(frozen=True, slots=True)
class PiState:
    i_alt_rad: float = 0.0
    i_speed: float = 0.0
    saturated_for_s: float = 0.0
    reachable_m_s: float = math.inf  # learned: the airspeed full thrust gives


@dataclass(frozen=True, slots=True)
class PiOutput:
    pitch_rad: float
    throttle: float
    state: PiState
    airspeed_target_m_s: float  # the target actually held (clamped)
    limited: str | None  # why it differs from the one asked for, if it does


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def airspeed_target(asked_m_s: float, trims: Trims, st: PiState) -> tuple[float, str | None]:
    """The target within FW_AIRSPD_MIN..MAX and what full thrust has shown it can reach."""
    hi = min(trims.airspeed_max_m_s, st.reachable_m_s)
    v = _clamp(asked_m_s, trims.airspeed_min_m_s, hi)
    if v == asked_m_s:
        return v, None
    why = ("beyond FW_AIRSPD_MAX" if asked_m_s > trims.airspeed_max_m_s
           else "below FW_AIRSPD_MIN" if asked_m_s < trims.airspeed_min_m_s
           else "not reached at full thrust")
    return v, f"airspeed target {asked_m_s:.1f} m/s {why}: holding {v:.1f} m/s"


def throttle_feedforward(v_target_m_s: float, pitch_rad: float, trims: Trims) -> float:
    """FW_THR_TRIM at FW_AIRSPD_TRIM, linear to FW_THR_MAX at FW_AIRSPD_MAX and to FW_THR_MIN
    at FW_AIRSPD_MIN (the interpolation PX4's TECS uses between its throttle trims), plus the
    climb's share of gravity (sin(pitch) of the thrust range above trim)."""
    t = trims
    if v_target_m_s >= t.airspeed_trim_m_s:
        span = max(t.airspeed_max_m_s - t.airspeed_trim_m_s, 1e-6)
        ff = t.throttle_trim + (t.throttle_max - t.throttle_trim) * (
            v_target_m_s - t.airspeed_trim_m_s) / span
    else:
        span = max(t.airspeed_trim_m_s - t.airspeed_min_m_s, 1e-6)
        ff = t.throttle_trim - (t.throttle_trim - t.throttle_min) * (
            t.airspeed_trim_m_s - v_target_m_s) / span
    return ff + (t.throttle_max - t.throttle_trim) * math.sin(pitch_rad)


def pi_hold(alt_m: float, climb_m_s: float, airspeed_m_s: float, target_alt_m: float,
            asked_airspeed_m_s: float, bank_rad: float, trims: Trims, gains: PiGains,
            st: PiState, dt_s: float) -> PiOutput:
    """One step of the PX4 OFFBOARD height/airspeed hold (metres up, m/s, rad, s).

    Never sits saturated: a target beyond FW_AIRSPD_MAX, or one still not reached after
    ``saturated_s`` with thrust (or the integrator) at its limit, is clamped to what the
    airframe does, and ``limited`` says so.
    """
    v_t, limited = airspeed_target(asked_airspeed_m_s, trims, st)
    e_h = target_alt_m - alt_m
    c = math.cos(bank_rad)
    p_lo = max(trims.pitch_min_rad, -gains.pitch_limit_rad)
    p_hi = min(trims.pitch_max_rad, gains.pitch_limit_rad)
    raw = (gains.k_alt_rad_m * e_h - gains.k_climb_rad_m_s * climb_m_s + st.i_alt_rad
           + 0.05 * (1.0 / (c if c > 0.3 else 0.3) - 1.0))
    pitch = _clamp(raw, p_lo, p_hi)
    i_alt = st.i_alt_rad
    if not ((raw >= p_hi and e_h > 0) or (raw <= p_lo and e_h < 0)):
        i_alt = _clamp(i_alt + gains.ki_alt_rad_m_s * e_h * dt_s, -gains.alt_i_max_rad,
                       gains.alt_i_max_rad)
    e_v = v_t - airspeed_m_s
    raw_t = throttle_feedforward(v_t, pitch, trims) + gains.k_speed_1_m_s * e_v + st.i_speed
    thr = _clamp(raw_t, trims.throttle_min, trims.throttle_max)
    i_v = st.i_speed
    high = raw_t >= trims.throttle_max and e_v > 0
    if not (high or (raw_t <= trims.throttle_min and e_v < 0)):
        i_v = _clamp(i_v + gains.ki_speed_1_m_s2 * e_v * dt_s, -gains.speed_i_max,
                     gains.speed_i_max)
    # out of means: thrust at its limit, or the integrator at its own, and still too slow
    spent = high or (i_v >= gains.speed_i_max and e_v > 0.3)
    sat_for = st.saturated_for_s + dt_s if spent else 0.0
    reach = st.reachable_m_s
    if sat_for >= gains.saturated_s and e_v > 0.3:
        reach, sat_for = max(airspeed_m_s - 0.3, trims.airspeed_min_m_s), 0.0
    return PiOutput(pitch, thr, PiState(i_alt, i_v, sat_for, reach), v_t, limited)
