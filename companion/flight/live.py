"""Live values for the GCS while guiding: NAMED_VALUE_FLOAT YS_M, V_YS_M_S, Q1 (LQR laws
only), BANK_DEG (the command) and LEG, at live_values_hz. MAVProxy: ``graph
NAMED_VALUE_FLOAT[YS_M].value``; QGroundControl: the MAVLink Inspector.

The names are upper case because MAVProxy's graph recognises ``NAMED_VALUE_FLOAT[NAME]``
only for ``[A-Z0-9_]+`` (MAVProxy/modules/mavproxy_graph.py), and within the 10 characters
the message allows."""

from __future__ import annotations

import math

from companion.core.guidance import GuidanceResult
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
        values = [("YS_M", r.error.ys_m), ("V_YS_M_S", r.error.v_ys_m_s), ("Q1", r.q1),
                  ("BANK_DEG", math.degrees(r.bank_cmd_rad)), ("LEG", float(leg))]
        for name, v in values:
            if math.isfinite(v):
                self.session.send_named_value_float(now_s, name, v)
