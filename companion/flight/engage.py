"""The engage policy: when the companion asks for the guided mode itself (``engage = true``),
and PX4's return to OFFBOARD after the companion's own stop.

PX4 accepts OFFBOARD only while a setpoint stream is already running (``prestream_s`` before
the request), so for it the policy streams first. It never takes the vehicle back from a pilot
who left the guided mode. The policy decides; the core sends (:class:`EngageStep`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.flight.states import EngageState

ACCEPTED_WAIT_S = 3.0  # an accepted mode change not shown in a HEARTBEAT by then: ask again
REFUSED_BACKOFF_S = 1.0
RESUME_WINDOW_S = 3.0  # PX4: how long to stream for it to return to OFFBOARD by itself


@dataclass(frozen=True, slots=True)
class EngageStep:
    """stream: send a (pre-stream) setpoint if one is due; ask: request the guided mode;
    notice: text for the operator."""

    stream: bool = False
    ask: bool = False
    notice: str | None = None


NOTHING = EngageStep()


class EngagePolicy:
    def __init__(self, engage: bool, prestream_s: float) -> None:
        self.state = EngageState.IDLE if engage else EngageState.OFF
        self.prestream_s = prestream_s
        self._t0 = 0.0
        self.resume_pending = False
        self._resume_t0 = -math.inf

    # -- inputs ---------------------------------------------------------------------------

    def on_mode_ack(self, accepted: bool, now_s: float) -> bool:
        """The answer to our DO_SET_MODE; True when it was a refusal of our request."""
        if self.state is not EngageState.ASKED:
            return False
        if accepted:
            self.state = EngageState.ACCEPTED  # PX4 needs the stream until it shows
            self._t0 = now_s
            return False
        self.state = EngageState.IDLE
        self._t0 = now_s + REFUSED_BACKOFF_S
        return True

    def on_mode_timeout(self) -> None:
        if self.state is EngageState.ASKED:
            self.state = EngageState.IDLE

    def on_left_guided(self, own_stop: bool, needs_prestream: bool) -> None:
        """The vehicle left the guided mode."""
        if own_stop and needs_prestream:
            # PX4's offboard-loss failsafe after our own stop: OFFBOARD stays its intended
            # mode and it returns by itself once the stream resumes
            self.resume_pending = True
        elif self.state is EngageState.DONE:
            self.state = EngageState.OFF  # the pilot took it: do not take it back

    def on_commanding(self) -> None:
        self.resume_pending = False

    def asked(self) -> None:
        self.state = EngageState.ASKED

    # -- the timer ------------------------------------------------------------------------

    def resume_step(self, now_s: float, ready: bool, guided: bool) -> EngageStep:
        """PX4 after its offboard-loss failsafe: stream again for up to 3 s once everything
        else is back; PX4 returns to OFFBOARD by itself. If it does not, the pilot has the
        vehicle and the stream stops."""
        if not self.resume_pending or guided:
            return NOTHING
        if not ready:
            self._resume_t0 = -math.inf
            return NOTHING
        notice = None
        if self._resume_t0 == -math.inf:
            self._resume_t0 = now_s
            notice = "resuming the setpoint stream for PX4 to return to OFFBOARD"
        if now_s - self._resume_t0 > RESUME_WINDOW_S:
            self.resume_pending = False
            return EngageStep(notice="PX4 did not return to OFFBOARD: leaving the vehicle to "
                                     "the pilot")
        return EngageStep(stream=True, notice=notice)

    def step(self, now_s: float, ready: bool, guided: bool,
             needs_prestream: bool) -> EngageStep:
        """ready: link up, armed, a path, fresh telemetry and guidance."""
        st = self.state
        if st in (EngageState.OFF, EngageState.DONE) or guided:
            if guided and st is not EngageState.OFF:
                self.state = EngageState.DONE
            return NOTHING
        if not ready or now_s < self._t0:
            return NOTHING
        notice = None
        if st is EngageState.IDLE:
            if not needs_prestream:
                return EngageStep(ask=True)
            self.state = EngageState.PRESTREAM
            self._t0 = now_s
            notice = "streaming setpoints before asking for OFFBOARD"
        if self.state is EngageState.PRESTREAM:
            return EngageStep(stream=True, ask=now_s - self._t0 >= self.prestream_s,
                              notice=notice)
        if self.state is EngageState.ACCEPTED and now_s - self._t0 > ACCEPTED_WAIT_S:
            self.state = EngageState.IDLE  # accepted but never shown: ask again
        # keep the stream alive until the heartbeat shows OFFBOARD
        return EngageStep(stream=needs_prestream)
