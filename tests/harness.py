"""An in-process loop between the mock autopilot and the companion, in simulated time: both
sides are sans-IO, so bytes are handed across directly (optionally through a lossy filter)."""

from __future__ import annotations

from collections.abc import Callable

from companion.flight.controller import CompanionConfig, CompanionCore
from companion.mavlink.session import MavlinkSession, SessionConfig
from sitl_mock.vehicle import MockAutopilot, MockConfig


class Loop:
    def __init__(self, mock_cfg: MockConfig, comp_cfg: CompanionConfig,
                 session_cfg: SessionConfig | None = None, dt_s: float = 0.01) -> None:
        self.mock = MockAutopilot(mock_cfg)
        self.session = MavlinkSession(session_cfg)
        self.core = CompanionCore(comp_cfg, self.session)
        self.t = 0.0
        self.dt = dt_s
        self.to_mock: Callable[[bytes], bool] = lambda b: True  # return False to drop
        self.to_companion: Callable[[bytes], bool] = lambda b: True
        self.telemetry_enabled = True
        self.sent_setpoint_times: list[float] = []
        self.notices: list[tuple[float, str]] = []

    def run(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t += self.dt
            self.mock.advance(self.t)
            frames = self.mock.outgoing()
            if self.telemetry_enabled:
                for f in frames:
                    if self.to_companion(f):
                        self.core.handle(self.session.receive(f, self.t), self.t)
            self.core.handle(self.session.poll(self.t), self.t)
            self.core.tick(self.t)
            for f in self.session.outgoing():
                if f[0] == 0xFD and len(f) > 9 and int.from_bytes(f[7:10], "little") == 82:
                    self.sent_setpoint_times.append(self.t)
                if self.to_mock(f):
                    self.mock.receive(f, self.t)
            for n in self.core.take_notices():
                self.notices.append((self.t, n))

    def run_until(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        end = self.t + timeout_s
        while self.t < end:
            self.run(0.1)
            if cond():
                return True
        return False
