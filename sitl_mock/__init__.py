"""The mock autopilot: fixed-wing point-mass dynamics and a MAVLink vehicle to fly against."""
