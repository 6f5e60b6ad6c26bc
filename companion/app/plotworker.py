"""Draw plots in a forked process, so the half second that importing matplotlib takes
overlaps the real work (replay's end-to-end time counts it). Jobs are plain data (arrays,
path segments) handed to functions of :mod:`companion.app.plots`; the figures of one job
list are drawn at the same time, in children forked from the worker once it has imported
matplotlib."""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import traceback
from typing import Any


def _run(job: tuple[str, tuple]) -> None:
    import importlib

    name, args = job
    module, _, func = name.partition(":")
    getattr(importlib.import_module(module), func)(*args)


def _forked(job: tuple[str, tuple]) -> int:
    """Run ``job`` in a child forked from this worker (matplotlib already imported, so the
    fork costs milliseconds); its pid."""
    pid = os.fork()
    if pid == 0:  # the child: draw, and leave without the parent's cleanup
        code = 0
        try:
            _run(job)
        except BaseException:
            traceback.print_exc()
            code = 1
        os._exit(code)
    return pid


def _main(conn: Any) -> None:
    import companion.app.plots  # noqa: F401  (the slow import, while the parent works)

    failed = False
    while (job := conn.recv()) is not None:
        # a list of figures: all but the first drawn at once in forked children (on a
        # multi-core machine the figures take the time of the slowest, not of all)
        jobs = job if isinstance(job, list) else [job]
        pids = [_forked(j) for j in jobs[1:]]
        try:
            _run(jobs[0])
        finally:
            for pid in pids:
                failed |= os.waitpid(pid, 0)[1] != 0
    if failed:
        sys.exit(1)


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

    def submit_all(self, jobs: list[tuple[str, tuple]]) -> None:
        """Several figures as one job: drawn at the same time (see _main)."""
        self._conns[self._next % len(self._conns)].send(list(jobs))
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
