"""Benchmark: telemetry datagram in -> setpoint datagram out, over loopback UDP, against a
real `companion run` process; and the companion's CPU share.

    python bench/bench_link.py [--seconds 20]

This process plays the autopilot: the mock (sans-IO) at real time, its frames sent to the
companion over 127.0.0.1, the companion's frames fed back to it (so mode and interval commands
are answered and the vehicle flies). Latency: for every SET_ATTITUDE_TARGET, the time since
the GLOBAL_POSITION_INT datagram that triggered it (a setpoint within 20 ms of a fix).
CPU share: the companion process's user+system CPU time over the wall time (one core = 100%).
"""

from __future__ import annotations

import argparse
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_missions import wp  # noqa: E402

from companion.mavlink.wire import M  # noqa: E402
from sitl_mock.vehicle import MockAutopilot, MockConfig  # noqa: E402

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 30000, 0))


def msg_id(frame: bytes) -> int:
    if frame[0] == 0xFD:
        return int.from_bytes(frame[7:10], "little")
    return frame[5]


def one_run(position_hz: float, seconds: float) -> dict[str, float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port_comp = probe.getsockname()[1]
    probe.close()
    cfg = Path(tempfile.mkdtemp()) / "bench.toml"
    cfg.write_text(f"[telemetry]\nposition_hz = {position_hz}\n[companion]\nengage = true\n")
    proc = subprocess.Popen([sys.executable, "-m", "companion", "run", "--config", str(cfg),
                             "--connect", f"udpin:127.0.0.1:{port_comp}", "--no-tlog",
                             "--quiet"], cwd=ROOT)
    ps = psutil.Process(proc.pid)
    mock = MockAutopilot(MockConfig(mission=MISSION))
    dest = ("127.0.0.1", port_comp)
    t0 = time.perf_counter()
    last_fix_sent = -1.0
    latencies: list[float] = []
    setpoints = 0
    cpu0 = None
    warm = 5.0
    try:
        while True:
            now = time.perf_counter() - t0
            if now > seconds + warm:
                break
            if cpu0 is None and now >= warm:
                c = ps.cpu_times()
                cpu0 = (c.user + c.system, now)
                setpoints = 0
            mock.advance(now)
            for f in mock.outgoing():
                sock.sendto(f, dest)
                if msg_id(f) == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                    last_fix_sent = time.perf_counter()
            r, _, _ = select.select([sock], [], [], 0.002)
            while r:
                data, _ = sock.recvfrom(4096)
                t_rx = time.perf_counter()
                if msg_id(data) == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                    setpoints += 1
                    lat = t_rx - last_fix_sent
                    if cpu0 is not None and 0 <= lat < 0.02:
                        latencies.append(lat)
                mock.receive(data, time.perf_counter() - t0)
                r, _, _ = select.select([sock], [], [], 0)
        c = ps.cpu_times()
        assert cpu0 is not None
        cpu = (c.user + c.system - cpu0[0]) / (time.perf_counter() - t0 - cpu0[1])
    finally:
        proc.terminate()
        proc.wait(5)
    lat_ms = sorted(x * 1e3 for x in latencies)
    q = statistics.quantiles(lat_ms, n=100)
    return {"position_hz": position_hz, "n": len(lat_ms), "p50_ms": statistics.median(lat_ms),
            "p99_ms": q[98], "max_ms": lat_ms[-1], "cpu_share": cpu,
            "setpoint_rate_hz": setpoints / seconds, "guided": float(mock.in_guided)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    for hz in (50.0, 25.0):
        r = one_run(hz, args.seconds)
        print(f"telemetry {r['position_hz']:.0f} Hz: fix->setpoint latency p50 "
              f"{r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms "
              f"(n={r['n']}); setpoints {r['setpoint_rate_hz']:.1f} Hz; companion CPU "
              f"{100 * r['cpu_share']:.1f}% of one core; guided={bool(r['guided'])}")


if __name__ == "__main__":
    main()
