"""The asyncio shell of ``companion run``: moves bytes between a link and the sans-IO session,
drives the timers from the clock, records the tlog and refreshes the status line. Everything
that decides anything lives in :mod:`companion.flight.controller` and
:mod:`companion.mavlink.session`."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import TextIO

from companion.flight.controller import CompanionCore
from companion.mavlink.session import MavlinkSession
from companion.mavlink.tlog import TlogWriter, default_tlog_dir, default_tlog_path
from companion.shells.clock import ScaledClock
from companion.shells.runconfig import RunConfig
from companion.shells.takeover import PilotLatch
from companion.shells.transport import make_link

log = logging.getLogger("companion.run")


@dataclass
class RunOutcome:
    core: CompanionCore
    session: MavlinkSession
    tlog_path: str | None
    sim_duration_s: float
    wall_duration_s: float
    resources: list[dict[str, float]]  # samples: t_s, rss_mb, tasks, fds


def resource_sample(t_s: float) -> dict[str, float]:
    """Resident memory (MB), asyncio tasks and open file descriptors of this process (Linux
    /proc; -1 where unavailable)."""
    rss = fds = -1.0
    try:
        with open("/proc/self/statm") as f:
            rss = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
        fds = float(len(os.listdir("/proc/self/fd")))
    except OSError:
        pass
    return {"t_s": round(t_s, 1), "rss_mb": round(rss, 2),
            "tasks": float(len(asyncio.all_tasks())), "fds": fds}


class StatusLine:
    """One line, redrawn in place on a terminal; a line every few seconds otherwise."""

    def __init__(self, stream: TextIO, enabled: bool) -> None:
        self.stream = stream
        self.enabled = enabled
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._last = 0.0

    def show(self, text: str) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        period = 0.25 if self.tty else 5.0
        if now - self._last < period:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r\x1b[2K" + text[:160])
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def say(self, text: str) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\x1b[2K")
        self.stream.write(text + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")


async def run_companion(
    cfg: RunConfig,
    *,
    speedup: float = 1.0,
    duration_s: float | None = None,
    quiet: bool = False,
    stop: asyncio.Event | None = None,
    tlog_dir: str | None = None,
) -> RunOutcome:
    """tlog_dir: where a tlog goes when the config names none (default: the per-user data
    directory, :func:`companion.mavlink.tlog.default_tlog_dir`)."""
    clock = ScaledClock(speedup)
    session = MavlinkSession(cfg.session)
    latch = PilotLatch(cfg)
    core = CompanionCore(latch.companion_config(), session)
    stop = stop or asyncio.Event()
    tlog: TlogWriter | None = None
    if cfg.record:
        directory = tlog_dir if tlog_dir is not None else default_tlog_dir(os.environ)
        path = cfg.tlog or str(default_tlog_path(directory, time.time()))
        tlog = TlogWriter(path)
        session.record_raw = True
    status = StatusLine(sys.stderr, not quiet)
    for text in latch.take_notices():
        status.say(f"companion: {text}")
    if tlog is not None:
        status.say(f"companion: recording {tlog.path}"
                   + (f" ({path} already exists: never overwritten)" if tlog.renamed else ""))

    def flush() -> None:
        for frame in session.outgoing():
            if tlog is not None:
                tlog.write(clock.epoch(clock.now()), frame)
            link.send(frame)

    def on_data(data: bytes) -> None:
        now = clock.now()
        events = session.receive(data, now)
        if tlog is not None and session.rx_raw:
            t = clock.epoch(now)
            for pkt in session.rx_raw:
                tlog.write(t, pkt)
            session.rx_raw.clear()
        core.handle(events, now)
        latch.keep(core.pilot_has_control)
        flush()

    link = make_link(cfg.endpoint, on_data)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    wall0 = time.monotonic()
    resources = [resource_sample(0.0)]
    next_sample = 60.0
    tick_wall = max(0.001, min(0.01, 0.25 / (cfg.companion.setpoint_rate_hz * speedup)))
    try:
        await link.start()
        status.say(f"companion: {cfg.endpoint} (law {cfg.companion.law.name}"
                   f"{', engage' if cfg.companion.engage else ''})")
        while not stop.is_set():
            now = clock.now()
            core.handle(session.poll(now), now)
            core.tick(now)
            latch.keep(core.pilot_has_control)
            for text in latch.take_notices():
                status.say(f"[{now:8.2f} s] {text}")
            flush()
            for n in core.take_notices():
                log.info(n)
                status.say(f"[{now:8.2f} s] {n}")
            status.show(core.status_line(now))
            if now >= next_sample:
                resources.append(resource_sample(now))
                next_sample += 60.0
            if duration_s is not None and now >= duration_s:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), tick_wall)
    finally:
        status.end()
        await link.close()
        if tlog is not None:
            tlog.close()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
    resources.append(resource_sample(clock.now()))
    return RunOutcome(core, session, str(tlog.path) if tlog else None, clock.now(),
                      time.monotonic() - wall0, resources)
