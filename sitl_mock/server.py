"""The asyncio shell of ``sitl-mock``: moves bytes between the links and the sans-IO
:class:`~sitl_mock.vehicle.MockAutopilot`, and advances it on the (optionally scaled) clock."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence

from companion.shells.clock import ScaledClock
from companion.shells.signals import stop_on_signals
from companion.shells.transport import Endpoint, Link, make_link
from sitl_mock.vehicle import MockAutopilot


class _Pump:
    """The callbacks of :func:`serve`: each wake-up (timer or datagram) advances the mock to
    now, sends what it queued to every link and re-arms the one timer for its next deadline
    (or the end of ``duration_s``)."""

    def __init__(self, mock: MockAutopilot, clock: ScaledClock, speedup: float,
                 duration_s: float | None, stop: asyncio.Event) -> None:
        self.mock, self.clock, self.speedup = mock, clock, speedup
        self.duration_s, self.stop = duration_s, stop
        self.links: list[Link] = []
        self.loop = asyncio.get_running_loop()
        self.timer: list[asyncio.TimerHandle] = []

    def after(self, now: float) -> None:
        for frame in self.mock.outgoing():
            for ln in self.links:
                ln.send(frame)
        if self.duration_s is not None and now >= self.duration_s:
            self.stop.set()
            return
        deadline = self.mock.next_deadline_s()
        if self.duration_s is not None:
            deadline = min(deadline, self.duration_s)
        self.cancel()
        if math.isfinite(deadline):
            self.timer.append(self.loop.call_later(max(0.0, (deadline - now) / self.speedup),
                                                   self.on_timer))

    def cancel(self) -> None:
        if self.timer:
            self.timer.pop().cancel()

    def on_timer(self) -> None:
        now = self.clock.now()
        self.mock.advance(now)
        self.after(now)

    def on_data(self, data: bytes) -> None:
        now = self.clock.now()
        self.mock.advance(now)  # the vehicle up to now first: the setpoint acts from here on
        self.mock.receive(data, now)
        self.after(now)


async def _start_links(links: list[Link], bound: list[int] | None) -> None:
    for ln in links:
        await ln.start()
        if bound is not None and ln.ep.kind in ("udpin", "tcpin"):
            bound.append(ln.local_port)  # type: ignore[union-attr]


async def serve(mock: MockAutopilot, endpoints: Sequence[Endpoint], speedup: float = 1.0,
                duration_s: float | None = None, stop: asyncio.Event | None = None,
                ready: asyncio.Event | None = None,
                bound: list[int] | None = None) -> None:
    """Event-driven: sleeps until a datagram or the mock's next telemetry deadline
    (:meth:`MockAutopilot.next_deadline_s`), no fixed-interval wake-ups. ``bound``, if given,
    receives the local port of each listening endpoint (udpin, tcpin) once bound, before
    ``ready`` is set: listen on port 0 and read the port the OS chose."""
    stop = stop or asyncio.Event()
    pump = _Pump(mock, ScaledClock(speedup), speedup, duration_s, stop)
    for ep in endpoints:
        pump.links.append(make_link(ep, pump.on_data, fan_out=True))
    with stop_on_signals(stop):
        try:
            await _start_links(pump.links, bound)
            if ready is not None:
                ready.set()
            pump.on_timer()
            await stop.wait()
        finally:
            pump.cancel()
            for ln in pump.links:
                await ln.close()
