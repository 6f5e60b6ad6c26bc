"""`companion run` stopped by SIGTERM: exit 0, and the tlog holds whole records only."""

import asyncio
import selectors
import signal
import subprocess
import sys
import threading
import time

from conftest import ROOT

from companion.mavlink.tlogscan import _walk, scan_tlog
from companion.shells.transport import Endpoint
from sitl_mock.server import serve
from sitl_mock.vehicle import MockAutopilot, MockConfig


class MockThread:
    """The mock autopilot served from a thread of this process, listening on a port the OS
    picked (port 0, reported by serve): nothing is picked, closed and reused."""

    def __init__(self, speedup: float) -> None:
        self.bound: list[int] = []
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main(speedup)),
                                        daemon=True)
        self._thread.start()
        assert self._ready.wait(10), "the mock did not start"

    async def _main(self, speedup: float) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        ready = asyncio.Event()
        task = asyncio.create_task(serve(MockAutopilot(MockConfig()),
                                         [Endpoint("udpin", "127.0.0.1", 0)], speedup,
                                         stop=self._stop, ready=ready, bound=self.bound))
        await ready.wait()
        self._ready.set()
        await task

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)


def test_sigterm_keeps_every_record_whole(tmp_path) -> None:
    mock = MockThread(speedup=5.0)
    tlog = tmp_path / "run.tlog"
    comp = subprocess.Popen([sys.executable, "-m", "companion", "run", "--connect",
                             f"udpout:127.0.0.1:{mock.bound[0]}", "--tlog", str(tlog),
                             "--speedup", "5"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        # wait on the companion's own announcement that the mission is read (an event, with a
        # deadline), then stop it mid-flight
        sel = selectors.DefaultSelector()
        assert comp.stderr is not None
        sel.register(comp.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + 60
        seen = ""
        while "autopilot mission" not in seen and time.monotonic() < deadline:
            if sel.select(timeout=deadline - time.monotonic()):
                line = comp.stderr.readline()
                if not line:
                    break
                seen += line
        assert "autopilot mission" in seen, seen[-500:]
        comp.send_signal(signal.SIGTERM)
        assert comp.wait(timeout=20) == 0
    finally:
        mock.stop()
        if comp.poll() is None:
            comp.kill()
    data = tlog.read_bytes()
    starts, framing_ok = _walk(data)
    assert framing_ok
    s = scan_tlog(tlog)
    assert s.bad_frames == 0 and s.messages == len(starts)
    last = starts[-1]
    # the last record ends exactly at the end of the file: nothing half-written
    flen = 12 + data[last + 9] + (13 if data[last + 10] & 1 else 0) if data[last + 8] == 0xFD \
        else 8 + data[last + 9]
    assert last + 8 + flen == len(data)
