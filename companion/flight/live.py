"""Live values for the GCS while guiding: NAMED_VALUE_FLOAT ys_m, v_ys_m_s, q1 (LQR laws
only), bank_deg (the command) and leg, at live_values_hz. MAVProxy: ``graph
NAMED_VALUE_FLOAT[ys_m].value``; QGroundControl: the MAVLink Inspector."""

from __future__ import annotations

import math

from companion.core.guidance import GuidanceResult
from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession


class LiveValues:
    def __init__(self, session: MavlinkSession, rate_hz: float) -> None:
        self.session = session
        self.rate_hz = rate_hz
        self._next_s = -math.inf

    @property
    def next_s(self) -> float:
        """When the next values are due (session time)."""
        return self._next_s

    def step(self, now_s: float, result: GuidanceResult | None, leg: int) -> None:
        if self.rate_hz <= 0 or result is None or now_s < self._next_s:
            return
        self._next_s = max(self._next_s + 1.0 / self.rate_hz, now_s)
        r = result
        values = [("ys_m", r.error.ys_m), ("v_ys_m_s", r.error.v_ys_m_s), ("q1", r.q1),
                  ("bank_deg", math.degrees(r.bank_cmd_rad)), ("leg", float(leg))]
        for name, v in values:
            if math.isfinite(v):
                self.session.send(wire.named_value_float(now_s, name, v))
