"""Failsafes: what the companion does when its telemetry goes stale and when the vehicle is
too far off the path (the abort). Pure decisions; the core announces them and sends."""

from __future__ import annotations

import math

from companion.flight.config import FailsafeConfig
from companion.flight.states import StaleAction


class Failsafes:
    def __init__(self, failsafe: FailsafeConfig) -> None:
        self.fs = failsafe
        self.stale_action = StaleAction(failsafe.stale_action)
        self.aborted = False  # latched until the autopilot leaves the guided mode
        self.wings_level_until_s = -math.inf

    def abort_due(self, commanding: bool, ys_m: float) -> bool:
        """True once (then latched) when commanding with a cross-track error beyond the
        abort distance. Non-finite errors abort too: ``not |ys| <= limit`` holds for NaN."""
        limit = self.fs.abort_xtrack_m
        if not commanding or limit <= 0 or self.aborted or abs(ys_m) <= limit:
            return False
        self.aborted = True
        return True

    def on_stale(self, now_s: float) -> StaleAction:
        """The telemetry just went stale while commanding: what to do."""
        if self.stale_action is StaleAction.WINGS_LEVEL:
            self.wings_level_until_s = now_s + self.fs.wings_level_s
        return self.stale_action

    def stale_notice(self) -> tuple[str, bool]:
        """What to tell the operator (text, also to the GCS) after a stale stop."""
        if self.stale_action is StaleAction.WINGS_LEVEL:
            return f"telemetry stale: wings level for {self.fs.wings_level_s:.0f} s", True
        return "telemetry stale: leaving it to the autopilot's own timeout", True

    def wings_level(self, now_s: float) -> bool:
        return now_s < self.wings_level_until_s

    def on_commanding(self) -> None:
        self.wings_level_until_s = -math.inf

    def on_left_guided(self) -> None:
        self.aborted = False  # a fresh entry into the guided mode may fly again
