"""The asyncio shell of ``sitl-mock``: moves bytes between the links and the sans-IO
:class:`~sitl_mock.vehicle.MockAutopilot`, and advances it on the (optionally scaled) clock."""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
from collections.abc import Sequence

from companion.shells.clock import ScaledClock
from companion.shells.transport import Endpoint, Link, make_link
from sitl_mock.vehicle import MockAutopilot


async def serve(mock: MockAutopilot, endpoints: Sequence[Endpoint], speedup: float = 1.0,
                duration_s: float | None = None, stop: asyncio.Event | None = None,
                ready: asyncio.Event | None = None,
                bound: list[int] | None = None) -> None:
    """Event-driven: sleeps until a datagram or the mock's next telemetry deadline
    (:meth:`MockAutopilot.next_deadline_s`), no fixed-interval wake-ups. ``bound``, if given,
    receives the local port of each listening endpoint (udpin, tcpin) once bound, before
    ``ready`` is set: listen on port 0 and read the port the OS chose."""
    clock = ScaledClock(speedup)
    stop = stop or asyncio.Event()
    links: list[Link] = []
    loop = asyncio.get_running_loop()
    timer: list[asyncio.TimerHandle] = []

    def after(now: float) -> None:
        for frame in mock.outgoing():
            for ln in links:
                ln.send(frame)
        if duration_s is not None and now >= duration_s:
            stop.set()
            return
        deadline = mock.next_deadline_s()
        if duration_s is not None:
            deadline = min(deadline, duration_s)
        if timer:
            timer.pop().cancel()
        if math.isfinite(deadline):
            timer.append(loop.call_later(max(0.0, (deadline - now) / speedup), on_timer))

    def on_timer() -> None:
        now = clock.now()
        mock.advance(now)
        after(now)

    def on_data(data: bytes) -> None:
        now = clock.now()
        mock.advance(now)  # the vehicle up to now first: the setpoint acts from here on
        mock.receive(data, now)
        after(now)

    for ep in endpoints:
        links.append(make_link(ep, on_data, fan_out=True))
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        for ln in links:
            await ln.start()
            if bound is not None and ln.ep.kind in ("udpin", "tcpin"):
                bound.append(ln.local_port)  # type: ignore[union-attr]
        if ready is not None:
            ready.set()
        on_timer()
        await stop.wait()
    finally:
        if timer:
            timer.pop().cancel()
        for ln in links:
            await ln.close()
