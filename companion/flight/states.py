"""The flight logic's states and reasons, as enums: the logic branches on these, never on the
text of a notice. Each member's value is the text shown to the operator."""

from __future__ import annotations

from enum import Enum


class EngageState(Enum):
    """Where the companion is in asking for the guided mode itself (``engage = true``)."""

    OFF = "off"  # never ask: engage is off, or a pilot took the vehicle
    IDLE = "idle"  # waiting until asking is allowed
    PRESTREAM = "prestream"  # PX4: streaming setpoints before asking for OFFBOARD
    ASKED = "asked"  # DO_SET_MODE sent, no answer yet
    ACCEPTED = "accepted"  # acknowledged; the mode shows in the next HEARTBEAT
    DONE = "done"  # in the guided mode


class StopReason(Enum):
    """Why the companion is not commanding (the first that applies, in this order)."""

    NO_AUTOPILOT = "waiting for the autopilot"
    PARAMS_REFUSED = "the config exceeds the autopilot's limits"  # the refusal says which
    READING_PARAMS = "reading the autopilot's parameters"
    LINK_LOST = "link lost"
    NO_PATH = "no path yet"
    NO_POSITION = "no position yet"
    STALE = "telemetry stale"
    DISARMED = "disarmed"
    NOT_AIRBORNE = "not airborne"  # the detail: companion.flight.airborne.GroundReason
    OTHER_CONTROLLER = "another controller is commanding the autopilot"
    NOT_GUIDED = "not in guided mode"
    ABORTED = "aborted (cross-track beyond the abort distance)"
    NO_GUIDANCE = "no guidance yet"
    SETPOINT_REFUSED = "setpoint refused"  # failed its check before encoding: 1 s stop

    def describe(self, mode_name: str, detail: str = "") -> str:
        if self is StopReason.NOT_GUIDED:
            return f"{self.value} ({mode_name})"
        return f"{self.value}: {detail}" if detail else self.value


class StaleAction(Enum):
    """What the companion does when its position telemetry goes stale."""

    STOP = "stop"  # let the autopilot's own timeout act (GUIDED_TIMEOUT, COM_OF_LOSS_T)
    WINGS_LEVEL = "wings_level"  # roll 0 setpoints for wings_level_s, then stop
    MODE = "mode"  # ask for the configured stale_mode


class Rejection(Enum):
    """Why a position fix is not believed."""

    NON_FINITE = "non-finite"
    NO_POSITION = "no position"
    TOO_FAST = "ground speed beyond the airframe's"
    JUMP = "a jump"
