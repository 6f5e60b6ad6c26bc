"""Process CPU time per call of the companion's hot path, measured inside a running
``companion run`` (see ``bench_link.py --calls FILE``): what a wake-up after 20-40 ms asleep
costs, call by call, on the caches it finds.

cProfile (``--profile``) inflates small calls several times and hides this: on this kind of
machine the same code costs 3-4x more after a sleep than in a loop (the caches and TLB are
cold), so the per-datagram cost of a real run is not what an in-process loop shows. This
wraps the named functions with ``time.process_time`` around each call (about 1 us each),
from WARM_S on, and writes one line a function at exit: calls per second, us per call, % of
one core. Nested entries include their callees; ``loop._run_once`` is the whole of it.

Used as the companion's ``sitecustomize`` (first on its path): nothing here is imported by
the product.
"""

from __future__ import annotations

import atexit
import collections
import functools
import importlib
import os
import time
from typing import Any

WARM_S = 6.0  # as bench_link's warm-up (5 s) and a margin: connect, parameters, mission
TARGETS = (  # label: module, attribute path
    ("loop._run_once", "asyncio.base_events", "BaseEventLoop._run_once"),
    ("udp._readable", "companion.shells.transport", "UdpLink._readable"),
    ("shell.on_datagram", "companion.shells.runner", "_Shell.on_datagram"),
    ("shell.on_idle", "companion.shells.runner", "_Shell.on_idle"),
    ("shell.on_timer", "companion.shells.runner", "_Shell.on_timer"),
    ("shell._arm", "companion.shells.runner", "_Shell._arm"),
    ("session.receive_datagram", "companion.mavlink.session", "MavlinkSession.receive_datagram"),
    ("session._handle", "companion.mavlink.session", "MavlinkSession._handle"),
    ("wire.parse_frame", "companion.mavlink.wire", "parse_frame"),
    ("wire.decode", "companion.mavlink.wire", "decode"),
    ("core.handle", "companion.flight.controller", "CompanionCore.handle"),
    ("core._on_fix", "companion.flight.controller", "CompanionCore._on_fix"),
    ("core._send_setpoint", "companion.flight.controller", "CompanionCore._send_setpoint"),
    ("core.tick", "companion.flight.controller", "CompanionCore.tick"),
    ("core.get_timer", "companion.flight.controller", "CompanionCore.get_timer"),
    ("tracker.update", "companion.flight.tracking", "PathTracker.update"),
    ("paths.ne_of", "companion.flight.pathkeeper", "PathKeeper.ne_of"),
)
_acc: collections.Counter[str] = collections.Counter()
_calls: collections.Counter[str] = collections.Counter()
_start = [0.0]


def _wrap(owner: Any, name: str, label: str) -> None:
    f = getattr(owner, name)
    clock, mono = time.process_time, time.monotonic

    @functools.wraps(f)
    def timed(*a: Any, **k: Any) -> Any:
        t = clock()
        try:
            return f(*a, **k)
        finally:
            if mono() > _start[0]:
                _acc[label] += clock() - t
                _calls[label] += 1

    setattr(owner, name, timed)


def _dump(path: str) -> None:
    window = time.monotonic() - _start[0]
    with open(path, "w") as fh:
        fh.write(f"# {window:.1f} s measured; calls/s, us/call, % of one core\n")
        for label, v in sorted(_acc.items(), key=lambda kv: -kv[1]):
            n = _calls[label]
            fh.write(f"{label:28s} {n / window:7.1f}/s {1e6 * v / n:8.1f} us "
                     f"{100 * v / window:6.3f}%\n")


def install(path: str) -> None:
    _start[0] = time.monotonic() + WARM_S
    for label, module, attr in TARGETS:
        *outer, name = attr.split(".")
        try:
            owner: Any = importlib.import_module(module)
            for part in outer:
                owner = getattr(owner, part)
            _wrap(owner, name, label)
        except (ImportError, AttributeError):
            continue  # another tree's layout: measure what exists
    atexit.register(_dump, path)


if os.environ.get("BENCH_COLD_CALLS"):
    install(os.environ["BENCH_COLD_CALLS"])
