"""What the autopilot is configured for, against the companion's config (pure).

At start the companion reads these parameters (:meth:`MavlinkSession.read_params`); this
module decides, before anything is engaged, what it flies with:

==================  ======================  ======================  =======================
companion value     ArduPlane               PX4                     a config value beyond
==================  ======================  ======================  =======================
bank limit          ROLL_LIMIT_DEG (deg)    FW_R_LIM (deg)          the limit: refuse
cruise airspeed     AIRSPEED_CRUISE (m/s)   FW_AIRSPD_TRIM (m/s)    PX4 FW_AIRSPD_MAX: refuse
loiter radius       WP_LOITER_RAD (m, sign  NAV_LOITER_RAD (m)      (announced only)
                    = direction)
setpoint timeout    (fixed 3 s)             COM_OF_LOSS_T (s)       a setpoint period at or
                                                                    beyond it: refuse
==================  ======================  ======================  =======================

A value the config leaves unset is taken from the autopilot, but only within the range the
companion's own config accepts (:data:`ADOPT_RANGES`, the schemas' bounds): the bank limit is
capped at the companion's maximum (the autopilot allows more, so flying less is within both);
a bank limit below the companion's minimum or a cruise airspeed outside its range refuses to
engage (the aircraft is configured for something the companion cannot fly); a loiter radius
outside the range is replaced by the config's default. Each is announced. One it sets and
the autopilot disagrees with is announced (the config's value is flown, being within the
limit); one the autopilot does not report (older firmware, the parameter renamed, the read
timed out) is announced and the config's value or default is flown. The parameter names and
defaults are from the autopilots' sources, cited in :mod:`sitl_mock.params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.config.run_schema import COMPANION_SCHEMA
from companion.config.settings import GUIDANCE_SCHEMA

PARAMS = {
    "arduplane": ("ROLL_LIMIT_DEG", "AIRSPEED_CRUISE", "WP_LOITER_RAD"),
    "px4": ("FW_R_LIM", "FW_AIRSPD_TRIM", "FW_AIRSPD_MAX", "NAV_LOITER_RAD", "COM_OF_LOSS_T",
            "COM_OBL_RC_ACT"),
}
PX4_OFFBOARD_LOSS_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return",
                             4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm"}


@dataclass(frozen=True)
class Wanted:
    """The companion's values (SI) and which of them its config left unset."""

    bank_limit_rad: float
    cruise_airspeed_m_s: float
    loiter_radius_m: float
    setpoint_rate_hz: float
    unset: frozenset[str] = frozenset()  # of "bank_limit", "cruise_airspeed", "loiter_radius"


@dataclass(frozen=True)
class Agreed:
    """What to fly with; ``refusal`` (one line) when the config exceeds the autopilot."""

    bank_limit_rad: float
    cruise_airspeed_m_s: float
    loiter_radius_m: float
    notices: tuple[str, ...]
    refusal: str | None


def _range(field) -> tuple[float, float]:
    return float(field.lo), float(field.hi)


# The companion's own bounds on an adopted value (units as announced: deg, m/s, m).
ADOPT_RANGES = {
    "bank_limit": _range(GUIDANCE_SCHEMA["bank_limit_deg"]),
    "cruise_airspeed": _range(COMPANION_SCHEMA["cruise_airspeed_m_s"]),
    "loiter_radius": _range(COMPANION_SCHEMA["default_loiter_radius_m"]),
}


def param_names(flavour: str) -> tuple[str, ...]:
    return PARAMS.get(flavour, ())


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v - round(v)) < 0.05 else f"{v:.1f}"


def _one(label: str, unit: str, key: str, ours: float, pname: str,
         params: dict[str, float], unset: frozenset[str],
         notes: list[str]) -> float:
    """The value to fly for one quantity, noting what differs."""
    theirs = params.get(pname)
    if theirs is None:
        notes.append(f"the autopilot did not report {pname}: {label} {_fmt(ours)} {unit} "
                     f"from the {'defaults' if key in unset else 'config'}")
        return ours
    if key in unset:
        lo, hi = ADOPT_RANGES[key]
        if key == "bank_limit" and theirs > hi:
            notes.append(f"bank limit {_fmt(hi)} deg: the autopilot's {pname} "
                         f"{_fmt(theirs)} deg is beyond the companion's {_fmt(hi)} deg")
            return hi
        if key == "loiter_radius" and not lo <= abs(theirs) <= hi:
            notes.append(f"the autopilot's {pname} {_fmt(theirs)} {unit} is outside "
                         f"{_fmt(lo)}-{_fmt(hi)} {unit}: loiter radius {_fmt(ours)} {unit} "
                         "from the defaults")
            return ours
        notes.append(f"{label} {_fmt(theirs)} {unit} from the autopilot's {pname}")
        return theirs
    if abs(theirs - ours) > 1e-3 * max(1.0, abs(ours)):
        notes.append(f"config {label} {_fmt(ours)} {unit} differs from the autopilot's "
                     f"{pname} {_fmt(theirs)} {unit}")
    return ours


def reconcile(flavour: str, want: Wanted, params: dict[str, float]) -> Agreed:
    """The values to fly, the announcements, and a refusal if the config asks for more than
    the autopilot allows."""
    if flavour not in PARAMS:
        return Agreed(want.bank_limit_rad, want.cruise_airspeed_m_s, want.loiter_radius_m, (),
                      None)
    bank_p, speed_p, loiter_p = PARAMS[flavour][:2] + (
        ("WP_LOITER_RAD",) if flavour == "arduplane" else ("NAV_LOITER_RAD",))
    notes: list[str] = []
    bank_deg = _one("bank limit", "deg", "bank_limit", math.degrees(want.bank_limit_rad),
                    bank_p, params, want.unset, notes)
    speed = _one("cruise airspeed", "m/s", "cruise_airspeed", want.cruise_airspeed_m_s,
                 speed_p, params, want.unset, notes)
    loiter = _one("loiter radius", "m", "loiter_radius", want.loiter_radius_m, loiter_p,
                  params, want.unset, notes)
    refusal = _refusal(flavour, want, params, bank_deg, speed, bank_p)
    if flavour == "px4" and "COM_OF_LOSS_T" in params:
        act = int(params.get("COM_OBL_RC_ACT", 0))
        notes.append(f"PX4 acts {params['COM_OF_LOSS_T']:.1f} s after the last setpoint "
                     f"(COM_OF_LOSS_T), then {PX4_OFFBOARD_LOSS_ACTIONS.get(act, act)} mode "
                     f"(COM_OBL_RC_ACT {act})")
    return Agreed(math.radians(bank_deg), speed, abs(loiter), tuple(notes), refusal)


def _refusal(flavour: str, want: Wanted, params: dict[str, float], bank_deg: float,
             speed: float, bank_p: str) -> str | None:
    out_of_range = _adopted_out_of_range(want, params, bank_deg, speed, bank_p,
                                         PARAMS[flavour][1])
    if out_of_range is not None:
        return out_of_range
    limit = params.get(bank_p)
    if limit is not None and "bank_limit" not in want.unset and bank_deg > limit + 1e-6:
        return (f"refusing to engage: config bank limit {_fmt(bank_deg)} deg exceeds the "
                f"autopilot's {bank_p} {_fmt(limit)} deg")
    vmax = params.get("FW_AIRSPD_MAX") if flavour == "px4" else None
    if vmax is not None and speed > vmax + 1e-6:
        return (f"refusing to engage: cruise airspeed {_fmt(speed)} m/s exceeds the "
                f"autopilot's FW_AIRSPD_MAX {_fmt(vmax)} m/s")
    loss = params.get("COM_OF_LOSS_T") if flavour == "px4" else None
    if loss is not None and loss > 0 and 1.0 / want.setpoint_rate_hz >= loss:
        return (f"refusing to engage: setpoint period {1.0 / want.setpoint_rate_hz:.2f} s is "
                f"not below the autopilot's COM_OF_LOSS_T {loss:.2f} s")
    return None


def _adopted_out_of_range(want: Wanted, params: dict[str, float], bank_deg: float,
                          speed: float, bank_p: str, speed_p: str) -> str | None:
    """A refusal when an adopted bank limit is below the companion's minimum or an adopted
    cruise airspeed is outside its range (flying either would build every setpoint on it)."""
    lo, _ = ADOPT_RANGES["bank_limit"]
    if "bank_limit" in want.unset and bank_p in params and bank_deg < lo:
        return (f"refusing to engage: the autopilot's {bank_p} {_fmt(bank_deg)} deg is below "
                f"the companion's minimum bank limit {_fmt(lo)} deg")
    lo, hi = ADOPT_RANGES["cruise_airspeed"]
    if "cruise_airspeed" in want.unset and speed_p in params and not lo <= speed <= hi:
        return (f"refusing to engage: the autopilot's {speed_p} {_fmt(speed)} m/s is outside "
                f"the companion's cruise airspeed range {_fmt(lo)}-{_fmt(hi)} m/s")
    return None
