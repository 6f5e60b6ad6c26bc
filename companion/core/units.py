"""Physical constants."""

GRAVITY_M_S2 = 9.80665  # standard gravity, as in ArduPilot's GRAVITY_MSS
