"""The asyncio shell of ``sitl-mock``: moves bytes between the links and the sans-IO
:class:`~sitl_mock.vehicle.MockAutopilot`, and advances it on the (optionally scaled) clock."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Sequence

from companion.shells.clock import ScaledClock
from companion.shells.transport import Endpoint, Link, make_link
from sitl_mock.vehicle import MockAutopilot


async def serve(mock: MockAutopilot, endpoints: Sequence[Endpoint], speedup: float = 1.0,
                duration_s: float | None = None, stop: asyncio.Event | None = None,
                ready: asyncio.Event | None = None) -> None:
    clock = ScaledClock(speedup)
    stop = stop or asyncio.Event()
    links: list[Link] = []

    def flush() -> None:
        for frame in mock.outgoing():
            for ln in links:
                ln.send(frame)

    def on_data(data: bytes) -> None:
        mock.receive(data, mock.state.t_s)
        flush()

    for ep in endpoints:
        links.append(make_link(ep, on_data, fan_out=True))
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    tick_wall = max(0.001, min(0.01, 0.005 / speedup))
    try:
        for ln in links:
            await ln.start()
        if ready is not None:
            ready.set()
        while not stop.is_set():
            now = clock.now()
            mock.advance(now)
            flush()
            if duration_s is not None and now >= duration_s:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), tick_wall)
    finally:
        for ln in links:
            await ln.close()
