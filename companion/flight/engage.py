"""The engage policy: when the companion asks for the guided mode itself (``engage = true``),
who has the vehicle, and PX4's return to OFFBOARD after the companion's own stop.

- It asks only when the aircraft is airborne and past its take-off
  (:mod:`companion.flight.airborne`), in a mode the config allows, with no other controller
  commanding the autopilot.
- A mode change that is neither ours nor the autopilot's own failsafe after our stop, while we
  command, asked or were handed the vehicle, is the pilot taking over: ``pilot_has_control``
  latches, nothing is asked for again until the pilot hands back by selecting the guided mode.
  The shell keeps the latch in a state file, so that a restarted process does not take the
  vehicle either.
- PX4 accepts OFFBOARD only while a setpoint stream is already running (``prestream_s`` before
  the request), so for it the policy streams first; with ``engage = false`` it streams ready
  setpoints while airborne, so that a pilot can select OFFBOARD at all ("Switching to Offboard
  is currently not available" otherwise).

The policy decides; the core sends (:class:`EngageStep`).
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
    def __init__(self, engage: bool, prestream_s: float, pilot_has_control: bool = False) -> None:
        self.enabled = engage
        self.pilot_has_control = pilot_has_control
        self.state = EngageState.IDLE if engage and not pilot_has_control else EngageState.OFF
        self.prestream_s = prestream_s
        self._t0 = 0.0
        self.resume_pending = False
        self._resume_t0 = -math.inf
        # PX4 after our abort with no fallback mode: its offboard-loss failsafe takes the
        # vehicle but keeps OFFBOARD as the intended mode, so any stream would put it back in
        # OFFBOARD. No setpoint at all until the pilot selects a mode of their own.
        self.offer_blocked = False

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

    def on_mode_changed_elsewhere(self) -> bool:
        """The mode changed to another than we asked for while our request was pending (the
        session cancelled it: a pilot, a failsafe): never ask again. True if it mattered."""
        if self.state in (EngageState.ASKED, EngageState.ACCEPTED):
            self.state = EngageState.OFF
            return True
        return False

    def deadlines(self) -> tuple[float, ...]:
        """The instants (session time) at which :meth:`step` or :meth:`resume_step` may act
        without any new input."""
        return (self._t0, self._t0 + self.prestream_s + 1e-6,
                self._t0 + ACCEPTED_WAIT_S + 1e-6, self._resume_t0 + RESUME_WINDOW_S + 1e-6)

    def streaming(self, needs_prestream: bool) -> bool:
        """A (pre-)stream may be running outside commanding (then the shell must wake at the
        setpoint rate): asking, resuming, or PX4 offering setpoints to the pilot."""
        offer = (needs_prestream and (not self.enabled or self.pilot_has_control)
                 and not self.offer_blocked)
        return offer or self.resume_pending or self.state in (
            EngageState.PRESTREAM, EngageState.ASKED, EngageState.ACCEPTED)

    def on_mode_timeout(self) -> None:
        if self.state is EngageState.ASKED:
            self.state = EngageState.IDLE

    def on_mode_change(self, guided: bool, was_guided: bool, was_commanding: bool,
                       own_stop: bool, ours: bool, needs_prestream: bool) -> str | None:
        """The autopilot's mode changed (ours: to the mode we last asked for). Returns the
        operator's line when the pilot took the vehicle or handed it back."""
        if self.offer_blocked and not guided and not was_guided:
            # a change away from PX4's failsafe mode: the pilot chose a mode, which is now
            # PX4's intended one; offering setpoints is safe again (they hand back by
            # selecting OFFBOARD)
            self.offer_blocked = False
            self.pilot_has_control = True
            return "the pilot has the vehicle after the abort"
        if guided:
            if self.pilot_has_control and not ours:
                self.pilot_has_control = False
                return "the pilot handed the vehicle back"
            return None
        if was_guided and own_stop and needs_prestream:
            # PX4's offboard-loss failsafe after our own stop: OFFBOARD stays its intended
            # mode and it returns by itself once the stream resumes
            self.resume_pending = True
            return None
        trying = self.state in (EngageState.PRESTREAM, EngageState.ASKED, EngageState.ACCEPTED,
                                EngageState.DONE)
        if ours:  # our own abort or stale failsafe: handed back for good (this process)
            if was_guided:
                self.state = EngageState.OFF
            return None
        if not (was_commanding or was_guided or trying):
            return None
        self.state = EngageState.OFF
        self.resume_pending = False
        if self.pilot_has_control:
            return None
        self.pilot_has_control = True
        return "pilot took over: not engaging again until handed back"

    def on_abort(self, px4_keeps_offboard: bool) -> None:
        """We handed the vehicle back (the abort): never ask again in this process; with
        ``px4_keeps_offboard`` (PX4, no abort mode asked) offer no setpoints either until a
        mode change of the pilot's own after PX4's failsafe."""
        self.state = EngageState.OFF
        self.resume_pending = False
        self.offer_blocked = self.offer_blocked or px4_keeps_offboard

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

    def step(self, now_s: float, ready: bool, may_ask: bool, airborne: bool, guided: bool,
             needs_prestream: bool) -> EngageStep:
        """ready: link up, armed, a path, fresh telemetry and guidance; airborne: flying and
        past the take-off; may_ask: that, in an allowed mode, no other controller."""
        st = self.state
        if st in (EngageState.OFF, EngageState.DONE) or guided:
            if guided and st is not EngageState.OFF:
                self.state = EngageState.DONE
            # PX4 with engage = false, or after a takeover: ready setpoints, so that the pilot
            # can select OFFBOARD (PX4 ignores them in any other mode)
            offer = ((not self.enabled or self.pilot_has_control) and needs_prestream and ready
                     and airborne and not guided and not self.offer_blocked)
            return EngageStep(stream=True) if offer else NOTHING
        if not (ready and may_ask) or now_s < self._t0:
            if st is EngageState.PRESTREAM:
                self.state = EngageState.IDLE  # start the pre-stream over when allowed again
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
