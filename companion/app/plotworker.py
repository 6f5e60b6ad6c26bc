"""Draw plots in a forked process, so the half second that importing matplotlib takes
overlaps the real work (replay's end-to-end time counts it). Jobs are plain data (arrays,
path segments) handed to functions of :mod:`companion.app.plots`."""

from __future__ import annotations

import multiprocessing as mp
from typing import Any


def _main(conn: Any) -> None:
    import importlib

    import companion.app.plots  # noqa: F401  (the slow import, while the parent works)

    while (job := conn.recv()) is not None:
        name, args = job
        module, _, func = name.partition(":")
        getattr(importlib.import_module(module), func)(*args)


class PlotWorker:
    """``workers`` forked processes, one job (one figure) each."""

    def __init__(self, workers: int = 1) -> None:
        ctx = mp.get_context("fork")
        self._conns = []
        self._procs = []
        for _ in range(workers):
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_main, args=(child,), daemon=True)
            proc.start()
            self._conns.append(conn)
            self._procs.append(proc)
        self._next = 0

    def submit(self, fn: str, *args: Any) -> None:
        """fn: "module:function", resolved in the worker (so the caller need not import it)."""
        self._conns[self._next % len(self._conns)].send((fn, args))
        self._next += 1

    def finish(self, timeout_s: float = 120.0) -> bool:
        for conn in self._conns:
            conn.send(None)
        for proc in self._procs:
            proc.join(timeout_s)
        return all(p.exitcode == 0 for p in self._procs)

    def cancel(self) -> None:
        for conn in self._conns:
            conn.send(None)
        for proc in self._procs:
            proc.join(5)
