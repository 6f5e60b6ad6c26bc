"""A small altitude/airspeed hold (pure), standing in for an autopilot's TECS.

ArduPlane holds height and airspeed itself while the companion forces roll alone; the mock uses
this law for that, and the companion uses the same shape for PX4, whose attitude offboard runs
no TECS. Pitch from the height error and climb rate, throttle from the airspeed error, both
saturated: a proportional-derivative hold, not ArduPilot's energy controller.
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
