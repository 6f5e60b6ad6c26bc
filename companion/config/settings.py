"""Schemas and builders shared by scenario files and companion configs.

Degrees appear only here (and in the CLI and plots): every ``*_deg`` key is turned into
radians when the objects are built. The sections:

[guidance]  law, bank limit, bank slew, rate
[lqr]       parameters of ``lqr`` and ``lqr-paper``
[l1]        parameters of ``l1`` (ArduPilot's NAVL1_* defaults)
[linear]    parameters of ``linear``
[npfg]      parameters of ``npfg`` (PX4's NPFG_* defaults)
[[path]]    the mission, an array of tables: type = "line" (from_m, to_m) or "orbit"
            (centre_m, radius_m, direction "cw"/"ccw"); positions in local NED metres
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from companion.config.schema import Field, Schema, validate
from companion.core.errors import InputError
from companion.core.guidance import BankLimits
from companion.core.laws import (
    LAW_NAMES,
    L1Law,
    Law,
    LinearLaw,
    LqrLaw,
    NpfgLaw,
    PaperLqrLaw,
)
from companion.core.path import Line, Mission, Orbit, Segment, min_turn_radius_m
from companion.core.units import GRAVITY_M_S2

GUIDANCE_SCHEMA: Schema = {
    "law": Field("str", "lqr", choices=LAW_NAMES, doc="guidance law"),
    "bank_limit_deg": Field("float", 35.0, 5.0, 60.0, doc="bank command limit"),
    "bank_slew_deg_s": Field("float", 60.0, 0.0, 720.0, doc="bank command slew limit, 0 = none"),
    "rate_hz": Field("float", 50.0, 1.0, 200.0, doc="guidance update rate"),
    "turn_radius_m": Field(
        "float", 0.0, -1.0, 1e5, doc="radius of the arcs flown between legs; simulate: 0 "
        "automatic, (airspeed + wind)^2 / (0.8 g tan(bank limit)); run: 0 none, -1 automatic"),
}

LQR_SCHEMA: Schema = {
    "d_b_m": Field("float", 10.0, 0.1, 1000.0, doc="allowed error band d_b"),
    "r0": Field("float", 10.0, 0.01, 1000.0, doc="control weight R0"),
    "q2": Field("float", 2.0, 0.0, 100.0, doc="V_ys weight q2 (lqr; lqr-paper uses 1)"),
    "q1_max": Field("float", 2.0, 1.0, 1000.0, doc="saturation of q1 (lqr; lqr-paper 10)"),
    "capture_angle_deg": Field("float", 45.0, 5.0, 90.0, doc="intercept bound"),
    "capture_accel_frac": Field(
        "float", 0.5, 0.05, 1.0, doc="share of g tan(bank limit) budgeted to join the path"
    ),
    "feedforward": Field("bool", True, doc="curvature feed-forward (lqr only)"),
    "integral_gain": Field("float", 0.05, 0.0, 1.0,
                           doc="bank-trim integrator gain (1/s^3, lqr only; 0: off)"),
    "integral_limit_deg": Field("float", 5.0, 0.0, 20.0,
                                doc="bound of the bank trim, as a bank angle (lqr only)"),
    "wind_aware": Field("bool", True, doc="wind triangle in capture, crab and excess wind "
                        "(lqr only)"),
}

NPFG_SCHEMA: Schema = {
    "period_s": Field("float", 10.0, 1.0, 100.0, doc="NPFG_PERIOD"),
    "damping": Field("float", 0.7, 0.1, 1.0, doc="NPFG_DAMPING"),
    "roll_tau_s": Field("float", 0.5, 0.0, 2.0, doc="NPFG_ROLL_TC (period lower bound)"),
    "airspeed_buffer_m_s": Field("float", 1.5, 0.1, 10.0, doc="bearing feasibility buffer"),
}

L1_SCHEMA: Schema = {
    "period_s": Field("float", 17.0, 1.0, 60.0, doc="NAVL1_PERIOD"),
    "damping": Field("float", 0.75, 0.3, 1.5, doc="NAVL1_DAMPING"),
    "xtrack_i_gain": Field("float", 0.02, 0.0, 0.1, doc="NAVL1_XTRACK_I"),
}

LINEAR_SCHEMA: Schema = {
    "k_y": Field("float", (2.0 * math.pi / 17.0) ** 2, 1e-4, 10.0, doc="K_y (1/s^2)"),
    "damping": Field("float", 1.0, 0.1, 3.0, doc="zeta, K_v = 2 zeta sqrt(K_y)"),
    "capture_angle_deg": Field("float", 45.0, 5.0, 90.0, doc="intercept bound"),
}

LINE_SCHEMA: Schema = {
    "type": Field("str", required=True, choices=("line", "orbit")),
    "from_m": Field("list2", required=True),
    "to_m": Field("list2", required=True),
    "acceptance_radius_m": Field("float", 0.0, 0.0, 10000.0),
}

ORBIT_SCHEMA: Schema = {
    "type": Field("str", required=True, choices=("line", "orbit")),
    "centre_m": Field("list2", required=True),
    "radius_m": Field("float", required=True, lo=1.0, hi=1e5),
    "direction": Field("str", "cw", choices=("cw", "ccw")),
}


def build_law(name: str, tables: dict[str, Any], origin: str, bank: BankLimits) -> Law:
    """The law ``name`` with its parameters from the [lqr], [l1] or [linear] tables; the
    capture acceleration budget is a share of what the bank limit allows."""
    if name in ("lqr", "lqr-paper"):
        p = validate(tables.get("lqr"), LQR_SCHEMA, "lqr.", origin)
        cap = math.radians(p["capture_angle_deg"])
        acc = p["capture_accel_frac"] * GRAVITY_M_S2 * math.tan(bank.limit_rad)
        if name == "lqr":
            return LqrLaw(
                d_b_m=p["d_b_m"], r0=p["r0"], q2=p["q2"], q1_max=p["q1_max"],
                capture_angle_rad=cap, capture_accel_m_s2=acc, feedforward=p["feedforward"],
                accel_limit_m_s2=GRAVITY_M_S2 * math.tan(bank.limit_rad),
                integral_gain_1_s3=p["integral_gain"],
                integral_limit_m_s2=GRAVITY_M_S2 * math.tan(math.radians(
                    p["integral_limit_deg"])),
                wind_aware=p["wind_aware"],
            )
        return PaperLqrLaw(d_b_m=p["d_b_m"], r0=p["r0"], capture_angle_rad=cap,
                           capture_accel_m_s2=acc)
    if name == "l1":
        p = validate(tables.get("l1"), L1_SCHEMA, "l1.", origin)
        return L1Law(period_s=p["period_s"], damping=p["damping"], xtrack_i_gain=p["xtrack_i_gain"])
    if name == "npfg":
        p = validate(tables.get("npfg"), NPFG_SCHEMA, "npfg.", origin)
        return NpfgLaw(period_s=p["period_s"], damping=p["damping"], roll_tau_s=p["roll_tau_s"],
                       airspeed_buffer_m_s=p["airspeed_buffer_m_s"])
    if name == "linear":
        p = validate(tables.get("linear"), LINEAR_SCHEMA, "linear.", origin)
        return LinearLaw(
            k_y=p["k_y"], damping=p["damping"],
            capture_angle_rad=math.radians(p["capture_angle_deg"]),
            capture_accel_m_s2=0.5 * GRAVITY_M_S2 * math.tan(bank.limit_rad),
        )
    raise InputError(f"{origin}: unknown law {name!r} (choose one of {', '.join(LAW_NAMES)})")


def build_bank_limits(g: dict[str, Any]) -> BankLimits:
    return BankLimits(math.radians(g["bank_limit_deg"]), math.radians(g["bank_slew_deg_s"]))


def build_mission(items: Any, origin: str) -> Mission:
    """The [[path]] array of tables -> :class:`Mission`."""
    if not isinstance(items, list) or not items:
        raise InputError(f"{origin}: [[path]] must hold at least one line or orbit")
    segs: list[Segment] = []
    for i, item in enumerate(items):
        where = f"path[{i}]."
        if not isinstance(item, dict) or item.get("type") not in ("line", "orbit"):
            raise InputError(f"{origin}: {where}type must be \"line\" or \"orbit\"")
        if item["type"] == "line":
            p = validate(item, LINE_SCHEMA, where, origin)
            (n1, e1), (n2, e2) = p["from_m"], p["to_m"]
            segs.append(Line(n1, e1, n2, e2, acceptance_radius_m=p["acceptance_radius_m"]))
        else:
            p = validate(item, ORBIT_SCHEMA, where, origin)
            (cn, ce) = p["centre_m"]
            segs.append(Orbit(cn, ce, p["radius_m"], clockwise=p["direction"] == "cw"))
    return Mission(tuple(segs))


@dataclass(frozen=True)
class PathLimits:
    """How far a path may reach: the longest leg and the furthest point from home (the local
    frame's origin), m. [mission] max_leg_m and max_from_home_m in the companion's config."""

    max_leg_m: float = 20_000.0
    max_from_home_m: float = 50_000.0


DEFAULT_LIMITS = PathLimits()


def _reach_m(seg: Segment) -> float:
    """The furthest a segment gets from the frame's origin, m (NaN if not finite)."""
    if isinstance(seg, Line):
        return max(math.hypot(seg.n1_m, seg.e1_m), math.hypot(seg.n2_m, seg.e2_m))
    assert isinstance(seg, Orbit)
    return math.hypot(seg.centre_n_m, seg.centre_e_m) + seg.radius_m


def check_mission_flyable(
    mission: Mission, speed_m_s: float, bank_limit_rad: float, origin: str,
    limits: PathLimits = DEFAULT_LIMITS,
) -> None:
    """Refuse, with the reason, geometry that cannot be flown: non-finite points, zero-length
    legs, legs longer than ``limits.max_leg_m``, points further from home than
    ``limits.max_from_home_m``, orbits tighter than R_min = V^2 / (g tan(phi_max)). The one
    check behind ``run``, ``simulate``, ``sitl-mock --mission`` and downloaded missions
    (:func:`companion.flight.feasibility.check_items` does the items before it). Comparisons
    are written so that NaN fails them."""
    r_min = min_turn_radius_m(speed_m_s, bank_limit_rad)
    for i, seg in enumerate(mission.segments):
        reach = _reach_m(seg)
        if not math.isfinite(reach):
            raise InputError(f"{origin}: path[{i}] is not finite (a point beyond the globe?)")
        if not reach <= limits.max_from_home_m:
            raise InputError(f"{origin}: path[{i}] reaches {reach / 1000:.1f} km from home, "
                             f"beyond max_from_home_m = {limits.max_from_home_m:.0f} m")
        if isinstance(seg, Line) and not seg.length_m <= limits.max_leg_m:
            raise InputError(f"{origin}: path[{i}] is a {seg.length_m / 1000:.1f} km leg, "
                             f"longer than max_leg_m = {limits.max_leg_m:.0f} m")
        if isinstance(seg, Line) and seg.length_m < 1.0:
            raise InputError(f"{origin}: path[{i}] is a zero-length leg ({seg.length_m:.2f} m)")
        if isinstance(seg, Orbit) and not seg.radius_m >= r_min:
            raise InputError(
                f"{origin}: path[{i}] orbit radius {seg.radius_m:.0f} m is tighter than "
                f"R_min = {r_min:.0f} m at {speed_m_s:.1f} m/s and "
                f"{math.degrees(bank_limit_rad):.0f} deg bank"
            )
