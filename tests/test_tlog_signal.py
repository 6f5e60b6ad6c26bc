"""`companion run` stopped by SIGTERM: exit 0, and the tlog holds whole records only."""

import selectors
import signal
import socket
import subprocess
import sys
import time

from conftest import ROOT

from companion.mavlink.tlogscan import _walk, scan_tlog


def test_sigterm_keeps_every_record_whole(tmp_path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tlog = tmp_path / "run.tlog"
    comp = subprocess.Popen([sys.executable, "-m", "companion", "run", "--connect",
                             f"udpin:127.0.0.1:{port}", "--tlog", str(tlog),
                             "--speedup", "5"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--out",
                             f"udpout:127.0.0.1:{port}", "--speedup", "5", "--quiet"], cwd=ROOT)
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
        mock.terminate()
        mock.wait(timeout=10)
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
