"""A one-line progress bar on stderr (no dependency): redrawn in place on a terminal, printed
every 10% otherwise so CI logs stay short."""

from __future__ import annotations

import sys
from typing import TextIO


class Progress:
    def __init__(self, total: int, label: str = "", stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.total = max(total, 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done = 0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def update(self, n: int = 1, note: str = "") -> None:
        self.done = min(self.done + n, self.total)
        if not self.enabled:
            return
        frac = self.done / self.total
        if self._tty:
            width = 30
            bar = "#" * int(frac * width)
            counts = f"{self.done}/{self.total}"
            self.stream.write(f"\r{self.label} [{bar:<{width}}] {counts} {note:<30}")
            if self.done == self.total:
                self.stream.write("\n")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label} {self.done}/{self.total} {note}\n")
                self.stream.flush()
