"""Link faults, seeded: loss, duplication, reordering and delay of datagrams.

:class:`FaultModel` is pure bookkeeping (fed a datagram and the time, it says when to release
which copies); :func:`run_proxy` is the asyncio UDP shell that sits between a companion and an
autopilot (or the mock), both directions faulted independently. ``companion proxy`` runs it
from the command line; the tests and ``companion demo --faults`` use it in process.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FaultSpec:
    loss: float = 0.0  # probability a datagram is dropped
    duplicate: float = 0.0  # probability it is sent twice
    reorder: float = 0.0  # probability it is held back behind the next one
    delay_s: float = 0.0  # fixed one-way delay
    jitter_s: float = 0.0  # plus uniform 0..jitter
    seed: int = 0


@dataclass
class FaultCounts:
    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass
class FaultModel:
    spec: FaultSpec
    rng: random.Random = field(init=False)
    counts: FaultCounts = field(default_factory=FaultCounts)
    _held: tuple[float, bytes] | None = None

    def __post_init__(self) -> None:
        self.rng = random.Random(self.spec.seed)

    def feed(self, data: bytes, now_s: float) -> list[tuple[float, bytes]]:
        """(release time, datagram) pairs for this datagram (and any one held behind it)."""
        s, r = self.spec, self.rng
        if r.random() < s.loss:
            self.counts.dropped += 1
            return self._flush_held(now_s)
        t = now_s + s.delay_s + (r.random() * s.jitter_s if s.jitter_s > 0 else 0.0)
        out: list[tuple[float, bytes]] = []
        if self._held is None and r.random() < s.reorder:
            self._held = (t, data)
            self.counts.reordered += 1
            return out
        out.append((t, data))
        self.counts.passed += 1
        if r.random() < s.duplicate:
            out.append((t, data))
            self.counts.duplicated += 1
        if self._held is not None:
            out.append((t + 1e-4, self._held[1]))  # the held one now arrives after this one
            self._held = None
        return out

    def _flush_held(self, now_s: float) -> list[tuple[float, bytes]]:
        if self._held is None:
            return []
        held, self._held = self._held, None
        return [(max(held[0], now_s), held[1])]


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_data: Any) -> None:
        self.on_data = on_data
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_data(data, addr)


class _Proxy:
    """The two sides of the fault proxy and the seeded models between them."""

    def __init__(self, loop: asyncio.AbstractEventLoop, spec: FaultSpec) -> None:
        self.loop = loop
        self.t0 = loop.time()
        self.down = FaultModel(spec)
        self.up = FaultModel(FaultSpec(spec.loss, spec.duplicate, spec.reorder, spec.delay_s,
                                       spec.jitter_s, spec.seed + 1))
        self.peer: Any = None  # the last autopilot-side sender
        self.ap_side = _Side(self._from_autopilot)
        self.comp_side = _Side(self._from_companion)

    def _schedule(self, pairs: list[tuple[float, bytes]], send: Any) -> None:
        for t, d in pairs:
            self.loop.call_at(self.t0 + t, send, d)

    def _to_companion(self, d: bytes) -> None:
        if self.comp_side.transport is not None:
            self.comp_side.transport.sendto(d)

    def _to_autopilot(self, d: bytes) -> None:
        if self.ap_side.transport is not None and self.peer is not None:
            self.ap_side.transport.sendto(d, self.peer)

    def _from_autopilot(self, data: bytes, addr: Any) -> None:
        self.peer = addr
        self._schedule(self.down.feed(data, self.loop.time() - self.t0), self._to_companion)

    def _from_companion(self, data: bytes, addr: Any) -> None:
        self._schedule(self.up.feed(data, self.loop.time() - self.t0), self._to_autopilot)

    def close(self) -> None:
        for side in (self.ap_side, self.comp_side):
            if side.transport is not None:
                side.transport.close()


async def run_proxy(listen: tuple[str, int], to: tuple[str, int], spec: FaultSpec,
                    stop: asyncio.Event, ready: asyncio.Event | None = None,
                    bound: list[int] | None = None) -> tuple[FaultCounts, FaultCounts]:
    """UDP proxy: datagrams arriving on ``listen`` (from the autopilot side) go to ``to`` (the
    companion's udpin), replies go back to the last autopilot-side sender. Returns the counts
    (autopilot -> companion, companion -> autopilot). ``bound``, if given, receives the port
    listened on before ``ready`` is set (listen on port 0 and read the one the OS chose)."""
    loop = asyncio.get_running_loop()
    proxy = _Proxy(loop, spec)
    t, _ = await loop.create_datagram_endpoint(lambda: proxy.ap_side, local_addr=listen)
    if bound is not None:
        bound.append(int(t.get_extra_info("sockname")[1]))
    await loop.create_datagram_endpoint(lambda: proxy.comp_side, remote_addr=to)
    if ready is not None:
        ready.set()
    try:
        await stop.wait()
    finally:
        proxy.close()
        with contextlib.suppress(Exception):
            await asyncio.sleep(0)
    return proxy.down.counts, proxy.up.counts
