"""``sitl-mock --replay LOG.tlog [--speed X]``: serve a recorded vehicle over UDP with its
original timing (scaled by X), so a companion or a ground station (MAVProxy) can connect to a
recorded flight as to a live one. The vehicle's own frames are sent byte for byte; what the
clients send is read and dropped (a recording cannot answer).

A companion judges each message's age by the recorded time_boot against its own clock: at
--speed 1 it sees the ages the recording saw (the log keeps arrival times); faster, the
autopilot's clock seems to run fast, which it follows; slower than 1, that clock runs slow
beyond the drift it allows (companion.mavlink.session.BootClock), so the fixes soon read as
stale and it never steers on them."""

from __future__ import annotations

import asyncio
import contextlib
import sys
import time
from collections.abc import Sequence

import numpy as np

from companion.mavlink.tlogscan import pick_vehicle, scan_tlog
from companion.shells.signals import stop_on_signals
from companion.shells.transport import Endpoint, Link, make_link


async def serve_replay(path: str, endpoints: Sequence[Endpoint], speed: float = 1.0,
                       sysid: int | None = None, quiet: bool = False,
                       stop: asyncio.Event | None = None) -> int:
    if not speed > 0:
        from companion.core.errors import InputError

        raise InputError("--speed must be > 0")
    scan = scan_tlog(path)
    sid, cid, _ = pick_vehicle(scan, sysid)
    idx = np.nonzero(scan.sysid == sid)[0]
    t_rel = (scan.t_us[idx] - scan.t_us[idx[0]]) * 1e-6 / speed
    stop = stop or asyncio.Event()
    links: list[Link] = [make_link(ep, lambda data: None, fan_out=True) for ep in endpoints]
    with stop_on_signals(stop):
        for ln in links:
            await ln.start()
        if not quiet:
            print(f"sitl-mock: replaying {path} (sysid {sid}, {idx.size} messages, "
                  f"{t_rel[-1]:.0f} s at x{speed:g})", file=sys.stderr)
        t0 = time.monotonic()
        try:
            for k, i in enumerate(idx.tolist()):
                delay = t_rel[k] - (time.monotonic() - t0)
                if delay > 0:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(stop.wait(), delay)
                if stop.is_set():
                    break
                frame = scan.frame(i)
                for ln in links:
                    ln.send(frame)
        finally:
            for ln in links:
                await ln.close()
    return 0
