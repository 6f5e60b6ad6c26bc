"""The asyncio shell of ``companion run``: moves bytes between a link and the sans-IO session,
drives the timers from the clock, records the tlog and refreshes the status line. Everything
that decides anything lives in :mod:`companion.flight.controller` and
:mod:`companion.mavlink.session`."""

from __future__ import annotations

import asyncio
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TextIO

from companion.core.errors import InputError
from companion.flight.controller import CompanionCore
from companion.mavlink.session import Event, MavlinkSession
from companion.mavlink.tlog import TlogWriter, default_tlog_dir, default_tlog_path
from companion.shells.clock import ScaledClock
from companion.shells.runconfig import RunConfig
from companion.shells.signals import stop_on_signals
from companion.shells.takeover import PilotLatch
from companion.shells.transport import Link, make_link

log = logging.getLogger("companion.run")


@dataclass
class RunOutcome:
    core: CompanionCore
    session: MavlinkSession
    tlog_path: str | None
    sim_duration_s: float
    wall_duration_s: float
    resources: list[dict[str, float]]  # samples: t_s, rss_mb, tasks, fds
    interrupted: str | None = None  # the signal that stopped the run (SIGINT, SIGTERM)
    ignored_datagrams: int = 0  # UDP datagrams from other addresses than the autopilot's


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

    def due(self) -> bool:
        """Whether :meth:`show` would draw now (so the caller builds the line only then)."""
        return self.enabled and time.monotonic() - self._last >= (0.25 if self.tty else 5.0)

    def show(self, text: str) -> None:
        if not self.due():
            return
        self._last = time.monotonic()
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
    ready: asyncio.Event | None = None,
    bound: list[int] | None = None,
) -> RunOutcome:
    """tlog_dir: where a tlog goes when the config names none (default: the per-user data
    directory, :func:`companion.mavlink.tlog.default_tlog_dir`). ``bound``, if given, receives
    the local port of a udpin link once bound (listen on port 0), before ``ready`` is set.

    Event-driven, no polling: the loop sleeps until a datagram (or TCP bytes) arrives or the
    earliest deadline of the session, the flight logic, the resource sampler and the
    duration; after either it runs the session and the flight logic, then re-arms one timer.
    """
    clock = ScaledClock(speedup)
    session = MavlinkSession(cfg.session)
    latch = PilotLatch(cfg)
    core = CompanionCore(latch.companion_config(), session)
    stop = stop or asyncio.Event()
    tlog = _open_tlog(cfg, tlog_dir)
    if tlog is not None:
        session.record_raw = True
    status = StatusLine(sys.stderr, not quiet)
    _say_opening(status, latch, tlog)
    loop = asyncio.get_running_loop()
    shell = _Shell(clock, session, core, status, tlog, duration_s, stop, loop)
    shell.latch = latch
    link = shell.link = _make_link(cfg, shell, speedup)
    interrupted: list[str] = []
    wall0 = time.monotonic()
    with stop_on_signals(stop, interrupted):
        try:
            await link.start()
            _started(cfg, link, bound, ready, status)
            shell.on_timer()
            await stop.wait()
        finally:
            shell.cancel()
            status.end()
            await link.close()
            if tlog is not None:
                tlog.close()
    shell.resources.append(resource_sample(clock.now()))
    return RunOutcome(core, session, str(tlog.path) if tlog else None, clock.now(),
                      time.monotonic() - wall0, shell.resources,
                      interrupted[0] if interrupted else None, getattr(link, "ignored", 0))


def _say_opening(status: StatusLine, latch: PilotLatch, tlog: TlogWriter | None) -> None:
    """The latch's notices and where the tlog goes, before the link opens."""
    for text in latch.take_notices():
        status.say(f"companion: {text}")
    if tlog is not None:
        status.say(f"companion: recording {tlog.path}"
                   + (" (the name asked for already exists: never overwritten)"
                      if tlog.renamed else ""))


def _make_link(cfg: RunConfig, shell: _Shell, speedup: float) -> Link:
    if cfg.endpoint.kind in ("udpin", "udpout"):
        return make_link(cfg.endpoint, shell.on_datagram, on_idle=shell.on_idle,
                         pin_silence_s=cfg.session.link_timeout_s / speedup)
    return make_link(cfg.endpoint, shell.on_bytes, on_event=shell.announce,
                     on_reset=shell.session.reset_parser)


def _started(cfg: RunConfig, link: Link, bound: list[int] | None,
             ready: asyncio.Event | None, status: StatusLine) -> None:
    """The link is open: report a udpin link's port, signal ready, say what runs (a listening
    link on port 0 named with the port the OS gave it)."""
    if bound is not None and cfg.endpoint.kind == "udpin":
        bound.append(link.local_port)  # type: ignore[union-attr]
    if ready is not None:
        ready.set()
    shown = cfg.endpoint
    if shown.kind in ("udpin", "tcpin") and shown.port == 0:
        shown = replace(shown, port=link.local_port)  # type: ignore[union-attr]
    status.say(f"companion: {shown} (law {cfg.companion.law.name}"
               f"{', engage' if cfg.companion.engage else ''})")


def _open_tlog(cfg: RunConfig, tlog_dir: str | None) -> TlogWriter | None:
    """The run's tlog, or None; an unwritable place is bad input (one line, exit 2)."""
    if not cfg.record:
        return None
    directory = tlog_dir if tlog_dir is not None else default_tlog_dir(os.environ)
    path = cfg.tlog or str(default_tlog_path(directory, time.time()))
    try:
        return TlogWriter(path)
    except OSError as exc:
        raise InputError(f"tlog {path}: cannot write it ({exc.strerror or exc})") from None


class _Shell:
    """The callbacks of one run: bytes in, the timer, bytes out, announcements."""

    def __init__(self, clock: ScaledClock, session: MavlinkSession, core: CompanionCore,
                 status: StatusLine, tlog: TlogWriter | None, duration_s: float | None,
                 stop: asyncio.Event, loop: asyncio.AbstractEventLoop) -> None:
        self.clock, self.session, self.core, self.status = clock, session, core, status
        self.tlog, self.duration_s, self.stop, self.loop = tlog, duration_s, stop, loop
        self.link: Link | None = None
        self.latch: PilotLatch | None = None  # the pilot-took-over latch across processes
        self.resources = [resource_sample(0.0)]
        self.next_sample_s = 60.0
        self._handle: asyncio.TimerHandle | None = None
        self._burst = False  # datagrams handled since the last _after
        self._deadline = math.nan
        core.on_setpoint = self._flush  # a setpoint leaves the moment it is queued

    def on_bytes(self, data: bytes) -> bool:
        """Bytes from a stream (TCP, serial): their events, then the timers (:meth:`_after`);
        True when they carried frames from the autopilot."""
        before = self.session.stats.rx_packets
        now = self._received(data, self.session.receive)
        self._after(now)
        return self.session.stats.rx_packets > before

    def on_datagram(self, data: bytes) -> bool:
        """One UDP datagram: its events, and a fix's setpoint out at once; the timers run once
        after the burst it came in (:meth:`on_idle`). True when it carried frames from the
        autopilot (the link pins it)."""
        before = self.session.stats.rx_packets
        now = self._received(data, self.session.receive_datagram)
        self._flush(now)
        self._burst = True
        return self.session.stats.rx_packets > before

    def on_idle(self) -> None:
        """After the datagrams of one wake-up: what :meth:`_after` does after any input, once
        for all of them, as for the frames of one TCP read."""
        if self._burst:
            self._burst = False
            self._after(self.clock.now())

    def _received(self, data: bytes, receive: Callable[[bytes, float], list[Event]]) -> float:
        """The events of ``data`` to the flight logic, in order; a setpoint they cause is
        written as soon as it is queued (``core.on_setpoint``: :meth:`_flush`), before the
        rest of them and the tlog's records of the received frames (kept first in the
        tlog all the same: :meth:`_flush` writes them before any frame sent)."""
        now = self.clock.now()
        events = receive(data, now)
        self.core.handle(events, now)
        self._record_rx(now)
        return now

    def _record_rx(self, now: float) -> None:
        if self.tlog is not None and self.session.rx_raw:
            t = self.clock.epoch(now)
            for pkt in self.session.rx_raw:
                self.tlog.write(t, pkt)
        self.session.rx_raw.clear()

    def on_timer(self) -> None:
        self._handle = None  # fired
        now = self.clock.now()
        self.core.handle(self.session.handle_timer(now), now)
        if now >= self.next_sample_s:
            self.resources.append(resource_sample(now))
            self.next_sample_s += 60.0
        self._after(now)
        if self.duration_s is not None and now >= self.duration_s:
            self.stop.set()

    def _after(self, now: float) -> None:
        """After any input: bytes out (a fix's setpoint first, before anything else runs),
        the flight logic's timers, bytes out again, notices, the next wake-up."""
        self._flush(now)
        self.core.tick(now)
        if self.latch is not None:
            self.latch.keep(self.core.pilot_has_control)
            for text in self.latch.take_notices():
                self.status.say(f"[{now:8.2f} s] {text}")
        self._flush(now)
        for n in self.core.take_notices():
            log.info(n)
            self.status.say(f"[{now:8.2f} s] {n}")
        if self.status.due():
            self.status.show(self.core.status_line(now))
        self._arm(now)

    def _flush(self, now: float) -> None:
        """The frames queued since the last flush, in one write (UDP: one datagram, as
        ArduPilot, PX4 and pymavlink parse every frame of a datagram; a stream: the same
        bytes in one call): one system call and one wake-up of the peer, not one a frame.
        The tlog keeps one record a frame."""
        frames = self.session.outgoing()
        if not frames:
            return
        if self.tlog is not None:
            self._record_rx(now)  # what was received before what it caused to be sent
            t = self.clock.epoch(now)
            for frame in frames:
                self.tlog.write(t, frame)
        if self.link is not None:
            self.link.send(frames[0] if len(frames) == 1 else b"".join(frames))

    def _arm(self, now: float) -> None:
        due = [self.session.get_timer(), self.core.get_timer(), self.next_sample_s,
               self.duration_s]
        deadline = min(d for d in due if d is not None)
        if self._handle is not None:
            if deadline == self._deadline:
                return  # already armed for it (most datagrams leave the deadline alone)
            self._handle.cancel()
        delay = max(0.0, (deadline - now) / self.clock.speedup)
        self._deadline = deadline
        self._handle = self.loop.call_later(delay, self.on_timer)

    def announce(self, text: str) -> None:
        log.info(text)
        self.status.say(f"[{self.clock.now():8.2f} s] {text}")

    def cancel(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
