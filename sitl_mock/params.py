"""The mock's parameters: the real names, MAVLink types and firmware defaults of what it models,
per flavour, and the store the parameter protocol reads and writes.

Sources (read, not copied):

ArduPlane (ArduPlane/Parameters.cpp, config.h, libraries/AP_L1_Control/AP_L1_Control.cpp):
  ROLL_LIMIT_DEG  float, deg, default 45 (ROLL_LIMIT_DEG in config.h), range 0..90
  AIRSPEED_CRUISE float, m/s, default 12 (AIRSPEED_CRUISE in config.h)
  WP_LOITER_RAD   int16, m, default 60 (LOITER_RADIUS_DEFAULT); negative = counter-clockwise
  WP_RADIUS       int16, m, default 90 (WP_RADIUS_DEFAULT)
  NAVL1_PERIOD    float, s, default 17
  NAVL1_DAMPING   float, default 0.75
  ArduPlane has no GUID_TIMEOUT (that is ArduCopter's): its GUIDED attitude override lapses
  after a fixed 3000 ms (mode_guided.cpp, ``last_forced_rpy_ms ... < 3000``).

PX4 (fw_path_navigation_params.c, performance_model_params.c, navigator_params.c,
commander_params.c):
  FW_R_LIM        float, deg, default 50
  FW_AIRSPD_TRIM  float, m/s, default 15
  FW_AIRSPD_MAX   float, m/s, default 20
  NAV_LOITER_RAD  float, m, default 80
  NAV_ACC_RAD     float, m, default 10
  COM_OF_LOSS_T   float, s, default 1
  COM_OBL_RC_ACT  int32, default 0: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land,
                  5 Hold, 6 Terminate, 7 Disarm

On the wire (PARAM_VALUE.param_value is a float): ArduPilot sends integers cast to float;
PX4 sends INT32 bytewise (the int's four bytes reinterpreted as a float), as MAVSDK and
QGroundControl expect from each.

The mock boots, as a SITL does with its airframe's defaults file, with the firmware defaults
overlaid by the values its airframe flies (:func:`boot_values`): the real ArduPlane SITL in
``../shared/logs`` reported AIRSPEED_CRUISE 22, WP_LOITER_RAD 80, ROLL_LIMIT_DEG 65 this way.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from companion.mavlink.wire import M

REAL32 = M.MAV_PARAM_TYPE_REAL32
INT16 = M.MAV_PARAM_TYPE_INT16
INT32 = M.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    mav_type: int
    default: float
    lo: float
    hi: float
    units: str = ""


ARDUPLANE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("ROLL_LIMIT_DEG", REAL32, 45.0, 0.0, 90.0, "deg"),
    ParamSpec("AIRSPEED_CRUISE", REAL32, 12.0, 5.0, 100.0, "m/s"),
    ParamSpec("WP_LOITER_RAD", INT16, 60.0, -32767.0, 32767.0, "m"),
    ParamSpec("WP_RADIUS", INT16, 90.0, 1.0, 32767.0, "m"),
    ParamSpec("NAVL1_PERIOD", REAL32, 17.0, 1.0, 60.0, "s"),
    ParamSpec("NAVL1_DAMPING", REAL32, 0.75, 0.6, 1.0),
)

PX4_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("FW_R_LIM", REAL32, 50.0, 35.0, 65.0, "deg"),
    ParamSpec("FW_AIRSPD_TRIM", REAL32, 15.0, 0.5, 40.0, "m/s"),
    ParamSpec("FW_AIRSPD_MAX", REAL32, 20.0, 0.5, 40.0, "m/s"),
    ParamSpec("NAV_LOITER_RAD", REAL32, 80.0, 25.0, 1000.0, "m"),
    ParamSpec("NAV_ACC_RAD", REAL32, 10.0, 0.05, 200.0, "m"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "s"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0.0, 0.0, 7.0),
)


def specs_for(flavour: str) -> tuple[ParamSpec, ...]:
    return ARDUPLANE_PARAMS if flavour == "arduplane" else PX4_PARAMS


def boot_values(flavour: str, roll_limit_rad: float, airspeed_m_s: float,
                loiter_radius_m: float, offboard_loss_s: float) -> dict[str, float]:
    """The airframe's overlay on the firmware defaults (the mock's MockConfig)."""
    if flavour == "arduplane":
        return {"ROLL_LIMIT_DEG": math.degrees(roll_limit_rad), "AIRSPEED_CRUISE": airspeed_m_s,
                "WP_LOITER_RAD": float(round(loiter_radius_m))}
    return {"FW_R_LIM": math.degrees(roll_limit_rad), "FW_AIRSPD_TRIM": airspeed_m_s,
            "FW_AIRSPD_MAX": max(20.0, airspeed_m_s + 5.0), "NAV_LOITER_RAD": loiter_radius_m,
            "COM_OF_LOSS_T": offboard_loss_s}


class ParamStore:
    """Name -> value, in the order of the flavour's table (PARAM_VALUE's param_index)."""

    def __init__(self, flavour: str, overlay: dict[str, float] | None = None) -> None:
        self.flavour = flavour
        self.specs = specs_for(flavour)
        self._by_name = {s.name: s for s in self.specs}
        self.values = {s.name: s.default for s in self.specs}
        for name, v in (overlay or {}).items():
            self.set(name, v)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def index(self, name: str) -> int:
        return [s.name for s in self.specs].index(name)

    def set(self, name: str, value: float) -> bool:
        """Set a known parameter (rounded for integer types, clamped to its range, as the
        autopilots do); False for an unknown name or a non-finite value."""
        spec = self._by_name.get(name)
        if spec is None or not math.isfinite(value):
            return False
        if spec.mav_type != REAL32:
            value = float(round(value))
        self.values[name] = min(spec.hi, max(spec.lo, value))
        return True

    def wire_value(self, name: str) -> float:
        """The float PARAM_VALUE carries: PX4 integers bytewise, ArduPilot's cast."""
        spec = self._by_name[name]
        v = self.values[name]
        if spec.mav_type == INT32 and self.flavour == "px4":
            return struct.unpack("<f", struct.pack("<i", int(v)))[0]
        return v

    def from_wire(self, name: str, param_value: float, param_type: int) -> float:
        """PARAM_SET's float back to the value (bytewise for PX4 integers)."""
        if self.flavour == "px4" and param_type in (INT32, M.MAV_PARAM_TYPE_UINT32,
                                                    M.MAV_PARAM_TYPE_INT16,
                                                    M.MAV_PARAM_TYPE_INT8):
            return float(struct.unpack("<i", struct.pack("<f", param_value))[0])
        return float(param_value)

    def param_value_message(self, name: str) -> object:
        spec = self._by_name[name]
        return M.MAVLink_param_value_message(name.encode(), self.wire_value(name), spec.mav_type,
                                             len(self.specs), self.index(name))
