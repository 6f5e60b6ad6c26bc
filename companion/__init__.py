"""Guidance companion for fixed-wing UAVs: adaptive-optimal LQR lateral guidance over MAVLink."""

__version__ = "0.1.0"
