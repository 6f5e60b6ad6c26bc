"""Announcements: every notice is kept for the shell (status line, log); those meant for the
pilot also go to the GCS as STATUSTEXT, chunked past 50 bytes (MAVLink 2 id/chunk_seq)."""

from __future__ import annotations

from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M


class Announcer:
    def __init__(self, session: MavlinkSession) -> None:
        self.session = session
        self.pending: list[str] = []
        self._text_id = 0

    def say(self, text: str, gcs: bool = True) -> None:
        self.pending.append(text)
        if gcs and self.session.target_sysid:
            self._text_id = self._text_id % 65535 + 1
            for msg in wire.statustext_chunks(M.MAV_SEVERITY_NOTICE, f"companion: {text}",
                                              self._text_id):
                self.session.send(msg)

    def take(self) -> list[str]:
        out, self.pending = self.pending, []
        return out
