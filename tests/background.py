"""Long runs started as subprocesses when the session starts, so that they fly while the rest
of the suite computes (the suite's 4-minute budget on 2 cores, issue 10).

A test module declares its runs in a module-level ``BACKGROUND``: the name of the fixture that
reads the run -> ``Run``. When any selected test uses that fixture, conftest's session fixture
starts the run at once; the fixture later calls ``background.result(name)``, which waits for
it. Runs in one ``lane`` go one after another; lanes run side by side.

Two kinds of run, kept apart:
- real time (the demo's flights, nice 0): mostly waiting on the scaled clock, a few tenths
  of a core in all, so they keep the CPU their setpoint rate needs while the suite computes
  beside them;
- CPU-bound (reproduce-paper, the campaign smoke, lane "cpu", nice 10): they take only the CPU
  nothing else wants, so the suite's own real-time tests keep their timing. If a test needs
  one before it is done, the suite waits, and the run then has the machine.

A run writes only into its own directory from pytest's tmp_path_factory (``{out}`` in its
command line) and, for its per-user state and data (XDG_STATE_HOME, XDG_DATA_HOME), the
sibling ``<out>-xdg``. Runs still going when the session ends (``-x``, a ``-k`` selection)
are killed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Run:
    argv: tuple[str, ...]  # "{out}" in an argument becomes the run's own directory
    lane: str = "default"
    nice: int = 0
    timeout_s: float = 300.0


@dataclass(frozen=True)
class Finished:
    returncode: int | None  # None: killed after timeout_s, or at the session's end
    stdout: str
    stderr: str
    out: Path


class Background:
    def __init__(self) -> None:
        self._done: dict[str, Finished] = {}
        self._ready: dict[str, threading.Event] = {}
        self._procs: dict[str, subprocess.Popen] = {}
        self._timeouts: dict[str, float] = {}
        self._lock = threading.Lock()
        self._closing = False
        self._threads: list[threading.Thread] = []

    def start(self, runs: dict[str, tuple[Run, Path]], cwd: Path) -> None:
        """Start every lane's runs (in the order given) in its own thread."""
        lanes: dict[str, list[tuple[str, Run, Path]]] = {}
        for name, (run, out) in runs.items():
            self._ready[name] = threading.Event()
            self._timeouts[name] = run.timeout_s
            lanes.setdefault(run.lane, []).append((name, run, out))
        for lane in lanes.values():
            t = threading.Thread(target=self._lane, args=(lane, cwd), daemon=True)
            t.start()
            self._threads.append(t)

    def _lane(self, runs: list[tuple[str, Run, Path]], cwd: Path) -> None:
        for name, run, out in runs:
            try:
                self._done[name] = self._run(name, run, out, cwd)
            except Exception as exc:  # reported by the test that reads the run
                self._done[name] = Finished(None, "", f"not run: {exc!r}", out)
            finally:
                self._ready[name].set()

    def _run(self, name: str, run: Run, out: Path, cwd: Path) -> Finished:
        argv = [a.replace("{out}", str(out)) for a in run.argv]
        # the per-user state and data directories of the run's own (the pilot-took-over latch,
        # a tlog without --tlog): the session fixture starts the runs before any test's
        # _private_state_dir applies, so they would otherwise read and write the user's
        # ~/.local/state and ~/.local/share (and the two demo lanes share one latch)
        xdg = out.with_name(out.name + "-xdg")
        env = dict(os.environ, XDG_STATE_HOME=str(xdg / "state"),
                   XDG_DATA_HOME=str(xdg / "data"))
        with self._lock:
            if self._closing:
                return Finished(None, "", "not started: the session ended", out)
            # its own process group, so that a kill reaches its children too (the demo's
            # mock, reproduce-paper's workers)
            p = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 start_new_session=True, env=env)
            self._procs[name] = p
        if run.nice:
            # nicer than the suite itself (raising a child's niceness needs no privilege);
            # its workers inherit it
            mine = os.getpriority(os.PRIO_PROCESS, 0)
            os.setpriority(os.PRIO_PROCESS, p.pid, min(19, mine + run.nice))
        try:
            so, se = p.communicate(timeout=run.timeout_s)
        except subprocess.TimeoutExpired:
            _kill(p)
            so, se = p.communicate()
            return Finished(None, so, se + f"\nkilled after {run.timeout_s} s", out)
        return Finished(p.returncode, so, se, out)

    def result(self, name: str) -> Finished:
        """Wait for the run ``name`` (at most the timeouts of the runs before it in its lane,
        plus its own) and return how it ended."""
        if name not in self._ready:
            raise KeyError(f"background run {name!r} was not started (no selected test "
                           "uses its fixture)")
        if not self._ready[name].wait(sum(self._timeouts.values()) + 60.0):
            raise TimeoutError(f"background run {name!r} never finished")
        return self._done[name]

    def close(self) -> None:
        with self._lock:
            self._closing = True
            for p in self._procs.values():
                # the whole group, even when its leader has exited: a child it left (the
                # demo's mock) would live on until its own run length ends
                _kill(p)
        for t in self._threads:
            t.join(timeout=30)


def _kill(p: subprocess.Popen) -> None:
    """SIGKILL the run's whole process group (it leads it: start_new_session)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
