"""The one signal-handler setup of the asyncio shells (``companion run``, ``companion proxy``,
``sitl-mock`` live and replay): SIGINT and SIGTERM end the run by setting its stop event,
never by an exception through whatever was running."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def stop_on_signals(stop: asyncio.Event, caught: list[str] | None = None) -> Iterator[None]:
    """Inside: SIGINT or SIGTERM sets ``stop`` and appends its name to ``caught`` (so the
    caller can choose its exit code: 130 after Ctrl-C). The handlers are removed on leaving.
    Where the loop cannot take signal handlers (not the main thread, Windows) nothing is
    installed and the default behaviour stays."""
    loop = asyncio.get_running_loop()

    def on_signal(sig: signal.Signals) -> None:
        if caught is not None:
            caught.append(sig.name)
        stop.set()

    for sig in STOP_SIGNALS:
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(sig, on_signal, sig)
    try:
        yield
    finally:
        for sig in STOP_SIGNALS:
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)
