"""The one place the shells read time: a monotonic clock, optionally running N times faster
than real time (the demo and the mock share the factor, so both see the same simulated rates).
"""

from __future__ import annotations

import time


class ScaledClock:
    def __init__(self, speedup: float = 1.0) -> None:
        self.speedup = speedup
        self._t0 = time.monotonic()
        self.epoch0 = time.time()

    def now(self) -> float:
        """Seconds since the clock started, in simulated time."""
        return (time.monotonic() - self._t0) * self.speedup

    def epoch(self, now_s: float) -> float:
        """A UNIX time for ``now_s``: wall time in real time, scaled time otherwise."""
        return self.epoch0 + now_s
