"""The event loop the asyncio shells run on: uvloop's (libuv) when the optional ``uvloop``
package is installed (``pip install 'guidance-companion[fast]'``), else asyncio's own.

Why: ``companion run`` wakes for every datagram (about 60 a second at the default rates), and
on a loaded companion computer most of its CPU time is the wake-up itself rather than the
work; uvloop's wake-up costs about half of asyncio's selector loop (bench/bench_link.py has
the figures). Both are asyncio event loops with the same semantics (call_later, datagram
endpoints, streams, signal handlers), so nothing else changes."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


def run(main: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(main)``, on uvloop's loop where it is installed."""
    try:
        import uvloop
    except ImportError:
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        return runner.run(main)
