"""Draw plots in a forked process, so the half second that importing matplotlib takes
overlaps the real work (replay's end-to-end time counts it). Fork it once the parent's own
imports are done: the child inherits them and only adds matplotlib."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from typing import Any


def _main(conn: Any) -> None:
    import companion.plots  # noqa: F401  (the slow import, while the parent works)

    job = conn.recv()
    if job is not None:
        fn, args = job
        fn(*args)


class PlotWorker:
    def __init__(self) -> None:
        ctx = mp.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_main, args=(child,), daemon=True)
        self._proc.start()

    def submit(self, fn: Callable[..., None], *args: Any) -> None:
        self._conn.send((fn, args))

    def finish(self, timeout_s: float = 120.0) -> bool:
        self._proc.join(timeout_s)
        return self._proc.exitcode == 0

    def cancel(self) -> None:
        self._conn.send(None)
        self._proc.join(5)
