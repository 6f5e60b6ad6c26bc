"""Physical constants and the few unit conversions allowed at the edges (config, CLI, plots)."""

import math

GRAVITY_M_S2 = 9.80665  # standard gravity, as in ArduPilot's GRAVITY_MSS


def deg(rad: float) -> float:
    return rad * (180.0 / math.pi)


def rad(deg_: float) -> float:
    return deg_ * (math.pi / 180.0)
