"""Is a position fix believable? Finite, a real position, no faster than the airframe, and no
further from the last believed fix than that speed explains (plus a margin for GPS glitches).

A sustained jump (25 fixes in a row that agree with each other, not with the old one) is taken
as the truth after all: the gate re-anchors on it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from companion.flight.config import CompanionConfig, CompanionCounters, FailsafeConfig
from companion.flight.states import Rejection
from companion.mavlink import wire

REANCHOR_AFTER = 25  # rejected jumps in a row before the gate believes the new position


@dataclass(frozen=True, slots=True)
class FixVerdict:
    """rejection: None when the fix is believed; detail: the operator's text; first: the
    first rejection in a row (announce it); reanchored: the gate forgot the old position."""

    rejection: Rejection | None = None
    detail: str = ""
    first: bool = False
    reanchored: bool = False


ACCEPTED = FixVerdict()


def why_implausible(fix: wire.GlobalPosition, ne: tuple[float, float] | None,
                    last_ne_t: tuple[float, float, float] | None, now_s: float,
                    fs: FailsafeConfig) -> tuple[Rejection, str] | None:
    """The reason a fix is not believable, or None. ne: the fix in the local frame (north,
    east, m), if a frame exists; last_ne_t: the last believed fix (north, east, m; time, s)."""
    vals = (fix.lat_deg, fix.lon_deg, fix.alt_m, fix.v_n_m_s, fix.v_e_m_s, fix.v_d_m_s)
    if not all(math.isfinite(v) for v in vals):
        return Rejection.NON_FINITE, Rejection.NON_FINITE.value
    if abs(fix.lat_deg) > 90.0 or abs(fix.lon_deg) > 180.0 or (
            fix.lat_deg == 0.0 and fix.lon_deg == 0.0):
        return Rejection.NO_POSITION, Rejection.NO_POSITION.value
    if math.hypot(fix.v_n_m_s, fix.v_e_m_s) > fs.max_ground_speed_m_s:
        return Rejection.TOO_FAST, Rejection.TOO_FAST.value
    if last_ne_t is not None and ne is not None:
        n0, e0, t0 = last_ne_t
        jump = math.hypot(ne[0] - n0, ne[1] - e0)
        if not jump <= fs.max_ground_speed_m_s * max(now_s - t0, 0.0) + fs.max_jump_m:
            return Rejection.JUMP, f"{Rejection.JUMP.value} of {jump:.0f} m"
    return None


class FixGate:
    """Remembers the last believed fix and how many in a row were refused."""

    def __init__(self, failsafe: FailsafeConfig) -> None:
        self.fs = failsafe
        self.last_ne_t: tuple[float, float, float] | None = None
        self.rejected_in_a_row = 0


    def check(self, fix: wire.GlobalPosition, ne: tuple[float, float] | None,
              now_s: float) -> FixVerdict:
        why = why_implausible(fix, ne, self.last_ne_t, now_s, self.fs)
        if why is None:
            self.rejected_in_a_row = 0
            if ne is not None:
                self.last_ne_t = (ne[0], ne[1], now_s)
            return ACCEPTED
        self.rejected_in_a_row += 1
        reanchor = why[0] is Rejection.JUMP and self.rejected_in_a_row >= REANCHOR_AFTER
        first = self.rejected_in_a_row == 1
        if reanchor:
            self.last_ne_t = None
            self.rejected_in_a_row = 0
        return FixVerdict(why[0], why[1], first, reanchor)


class FixTracker:
    """The fixes believed so far: when the last arrived (session time, s), when the autopilot
    stamped it (arrival - its boot-clock age, session time, s) and how often. Freshness is
    the stamp's: no setpoint is built on data older than ``stale_after_s`` by the autopilot's
    own clock, however recently it arrived."""

    def __init__(self, cfg: CompanionConfig, counters: CompanionCounters,
                 notify: Callable[..., None]) -> None:
        self.stale_after_s = cfg.stale_after_s
        self.counters = counters
        self.notify = notify
        self.gate = FixGate(cfg.failsafe)
        self.last_fix_s: float | None = None
        self.last_stamp_s = -math.inf
        self.times: deque[float] = deque(maxlen=64)

    def take(self, fix: wire.GlobalPosition, ne: tuple[float, float] | None,
             now_s: float, age_s: float = 0.0) -> float | None:
        """For a believed new fix the time since the last one (s, 0 for the first), else
        None; rejections are counted and the first of a run announced. age_s: how long
        before now the autopilot stamped it (TelemetryUpdated.age_s)."""
        verdict = self.gate.check(fix, ne, now_s)
        if verdict.rejection is not None:
            self.counters.rejected_fixes += 1
            if verdict.first:
                self.notify(f"ignoring implausible telemetry: {verdict.detail}")
            if verdict.reanchored:
                self.notify("position re-anchored after a sustained jump")
            return None
        # duplicates, fixes overtaken on the link and stale ones never get here: the boot
        # clock (session) drops them, and re-anchors on time_boot jumps and reboots
        self.counters.fixes += 1
        self.times.append(now_s)
        dt = 0.0 if self.last_fix_s is None else now_s - self.last_fix_s
        self.last_fix_s = now_s
        self.last_stamp_s = now_s - age_s
        return dt

    @property
    def stale_at_s(self) -> float:
        """The session time the last fix goes stale (-inf before the first)."""
        return self.last_stamp_s + self.stale_after_s

    def fresh(self, now_s: float) -> bool:
        return now_s <= self.stale_at_s
