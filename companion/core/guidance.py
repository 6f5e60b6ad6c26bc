"""One guidance update (pure): geometry -> law -> bank command.

The shared last step of every law turns the lateral acceleration into a bank command,
phi = atan(a / g) (the exact form of the paper's eq. 16, which prints the small-angle one),
clamped to the bank limit and slew-limited. Bank is positive to the right (radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from companion.core.laws import Law
from companion.core.path import Mission, PathError, track_mission
from companion.core.units import GRAVITY_M_S2
from companion.core.xp import SCALAR, Ops


@dataclass(frozen=True, slots=True)
class BankLimits:
    """limit_rad: the bank limit (>0); slew_rad_s: the largest bank-command rate (<=0: none)."""

    limit_rad: float = math.radians(35.0)
    slew_rad_s: float = math.radians(60.0)


def bank_command(accel_m_s2: float, prev_bank_rad: float, dt_s: float, limits: BankLimits,
                 xp: Ops = SCALAR) -> float:
    """phi = atan(a/g), clamped to +/-limit and moved from ``prev_bank_rad`` by at most
    slew * dt. A non-finite demand is treated as wings level; the result is always finite and
    within the limit. Floats or arrays of runs (``xp``, :mod:`companion.core.xp`)."""
    lim = limits.limit_rad
    prev = xp.where(prev_bank_rad == prev_bank_rad, prev_bank_rad, 0.0)  # NaN -> 0
    prev = xp.minimum(xp.maximum(prev, -lim), lim)
    finite = xp.isfinite(accel_m_s2)
    phi = xp.where(finite, xp.atan(xp.where(finite, accel_m_s2, 0.0) / GRAVITY_M_S2), 0.0)
    phi = xp.minimum(xp.maximum(phi, -lim), lim)
    slew = limits.slew_rad_s
    step = slew * dt_s if dt_s > 0.0 and dt_s < math.inf else 0.0
    slewed = xp.minimum(xp.maximum(phi, prev - step), prev + step)
    return xp.where(slew > 0.0, slewed, phi)


class GuidanceResult(NamedTuple):
    """error: the tracking state (its leg_index is the new active leg); accel_m_s2: the law's
    demand (+ right); bank_cmd_rad: the command to send; memory: the law state to hand back;
    q1: the LQR weight in force (nan for other laws)."""

    error: PathError
    accel_m_s2: float
    bank_cmd_rad: float
    memory: float
    q1: float


def guidance_update(
    mission: Mission,
    active_index: int,
    north_m: float,
    east_m: float,
    v_n_m_s: float,
    v_e_m_s: float,
    law: Law,
    memory: float,
    prev_bank_rad: float,
    dt_s: float,
    limits: BankLimits,
    wind_n_m_s: float = 0.0,
    wind_e_m_s: float = 0.0,
    fillet_radius_m: float = 0.0,
) -> GuidanceResult:
    """Track the mission from the vehicle's NED position and ground velocity, run the law and
    shape the bank command. All inputs are arguments; nothing is read from a clock.

    wind_*: the wind estimate (NED, blowing toward, m/s; 0: none), handed to the law in the
    error. fillet_radius_m: the radius of the turn arcs between legs for laws that fly them
    (``law.turns == "fillet"``); laws with ``turns == "switch"`` (``l1``) switch legs at their
    own ``switch_distance_m``. The law's memory (integrators, trims) is reset to 0 when the
    active leg changes, so a trim learnt on one leg is never carried onto the next.
    """
    turns = getattr(law, "turns", "")
    fillet = fillet_radius_m if turns == "fillet" else 0.0
    switch = 0.0
    if turns == "switch":
        switch = law.switch_distance_m(math.hypot(v_n_m_s, v_e_m_s))  # type: ignore[attr-defined]
    err = track_mission(mission, active_index, north_m, east_m, v_n_m_s, v_e_m_s, fillet,
                        switch)
    if wind_n_m_s != 0.0 or wind_e_m_s != 0.0:  # (_make: a third of _replace's cost)
        err = PathError._make((*err[:9], wind_n_m_s, wind_e_m_s))
    if err.leg_index != active_index:
        memory = 0.0
    out = law.step(err, memory, dt_s)
    bank = bank_command(out.accel_m_s2, prev_bank_rad, dt_s, limits)
    return GuidanceResult(err, out.accel_m_s2, bank, out.memory, out.q1)
