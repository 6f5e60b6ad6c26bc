"""Mode requests to the autopilot (DO_SET_MODE through the session, which retries them).

A pending request ends the moment the mode changes to anything else: otherwise a retry of a
request whose ack was lost would take the vehicle back from a pilot who just changed mode."""

from __future__ import annotations

from collections.abc import Callable

from companion.mavlink.autopilots import Flavour
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M


class ModeRequests:
    def __init__(self, session: MavlinkSession, notify: Callable[..., None]) -> None:
        self.session = session
        self.notify = notify
        self.requested: int | None = None  # the custom mode last asked for, until seen

    @property
    def flavour(self) -> Flavour | None:
        """The autopilot's, as the session found it from its first HEARTBEAT (None before)."""
        return self.session.flavour

    def ask(self, name: str, now_s: float) -> None:
        """Ask for a fallback mode by name (LOITER, RTL, AUTO; "none": nothing)."""
        if name == "none" or self.flavour is None:
            return
        self._ask(self.flavour.fallback_mode(name), now_s, gcs=True)

    def ask_guided(self, now_s: float) -> None:
        assert self.flavour is not None
        self._ask(self.flavour.guided_custom_mode, now_s, gcs=False)

    def on_mode(self, custom_mode: int) -> bool:
        """The autopilot's mode changed to ``custom_mode``; True if it is the one we asked
        for. Any pending request ends here either way."""
        ours = self.requested is not None and custom_mode == self.requested
        if self.session.cancel_command(M.MAV_CMD_DO_SET_MODE) and not ours:
            assert self.flavour is not None
            self.notify(f"cancelled the pending mode request: the mode changed to "
                        f"{self.flavour.mode_name(custom_mode)}", gcs=False)
        self.requested = None
        return ours

    def _ask(self, custom_mode: int, now_s: float, gcs: bool) -> None:
        assert self.flavour is not None
        self.requested = custom_mode
        self.notify(f"asking for {self.flavour.mode_name(custom_mode)}", gcs=gcs)
        self.session.command(M.MAV_CMD_DO_SET_MODE, self.flavour.set_mode_params(custom_mode),
                             now_s)
