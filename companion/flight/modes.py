"""Mode requests to the autopilot (DO_SET_MODE through the session, which retries them)."""

from __future__ import annotations

from collections.abc import Callable

from companion.mavlink.autopilots import Flavour
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M


class ModeRequests:
    def __init__(self, session: MavlinkSession, notify: Callable[..., None]) -> None:
        self.session = session
        self.notify = notify
        self.flavour: Flavour | None = None

    def ask(self, name: str, now_s: float) -> None:
        """Ask for a fallback mode by name (LOITER, RTL, AUTO; "none": nothing)."""
        if name == "none" or self.flavour is None:
            return
        self._ask(self.flavour.fallback_mode(name), now_s, gcs=True)

    def ask_guided(self, now_s: float) -> None:
        assert self.flavour is not None
        self._ask(self.flavour.guided_custom_mode, now_s, gcs=False)

    def _ask(self, custom_mode: int, now_s: float, gcs: bool) -> None:
        assert self.flavour is not None
        self.notify(f"asking for {self.flavour.mode_name(custom_mode)}", gcs=gcs)
        self.session.command(M.MAV_CMD_DO_SET_MODE, self.flavour.set_mode_params(custom_mode),
                             now_s)
