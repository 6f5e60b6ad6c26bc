"""Benchmark: telemetry datagram in -> setpoint datagram out, over loopback UDP, against a
real `companion run` process; and the companion's CPU time.

    python bench/bench_link.py [--seconds 20] [--hz 25] [--runs 1]
    python bench/bench_link.py --baseline /work/wt-old --runs 3     # A/B, one command

This process plays the autopilot: the mock (sans-IO, always this tree's) at real time, its
frames sent to the companion over 127.0.0.1 one datagram each, the companion's frames fed
back to it (so mode and interval commands are answered and the vehicle flies). It sleeps
until the mock's next telemetry deadline or a datagram (no fixed polling of its own).

Latency: for every SET_ATTITUDE_TARGET, the time since the GLOBAL_POSITION_INT datagram that
triggered it (a setpoint within 20 ms of a fix). CPU: the companion process's user+system CPU
time over the measured window, per second of it (one core = 100%); process CPU time, unlike
wall-clock shares, survives a loaded machine fairly well.

``--baseline DIR``: DIR is another checkout (e.g. a ``git worktree`` of the commit before a
change). Each run then starts the companion from DIR and from this tree in turn (ABBA order,
so drift in the machine's load hits both alike), with the same mock, mission and config, and
prints the median and range of each figure for both and the ratio of the medians.
``--profile FILE``: run this tree's companion under cProfile (one run; FILE gets the stats).
``--calls FILE``: run this tree's companion with :mod:`cold_calls` (process CPU time per call
of the hot path, on the caches a real wake-up finds; one run; FILE gets the table).
``--hide MODULE``: every companion started as if MODULE were not installed (what an optional
package such as fastcrc buys: compare a run with and without it); ``--baseline-hide MODULE``:
the baseline's only (a package the baseline did not declare, as a fresh install would run it).
"""

from __future__ import annotations

import argparse
import os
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

# a 15 km leg: the aircraft stays on it (GUIDED, commanded) for the whole run, within the
# companion's max_leg_m (20 km)
MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 15000, 0))
PROFILE_RUN = """
import cProfile, runpy, sys, time
out = sys.argv[1]
sys.argv = ["companion", *sys.argv[2:]]
prof = cProfile.Profile(time.process_time)
try:
    prof.runcall(runpy.run_module, "companion", run_name="__main__")
except SystemExit:
    pass
finally:
    prof.dump_stats(out)
"""
CALLS_PATH: list[str] = []  # --calls: a folder whose sitecustomize is bench/cold_calls.py
HIDE_PATH: list[str] = []  # --hide: a folder of modules that refuse to import, first on the path
BASELINE_HIDE_PATH: list[str] = []  # --baseline-hide: the same for the baseline's companion
WARM_S = 5.0  # connect, read parameters, download the mission, engage: not measured


def msg_id(frame: bytes) -> int:
    if frame[0] == 0xFD:
        return int.from_bytes(frame[7:10], "little")
    return frame[5]


def _free_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    return port


def _start_companion(tree: Path, position_hz: float, port: int,
                     profile: str | None) -> subprocess.Popen[bytes]:
    cfg = Path(tempfile.mkdtemp()) / "bench.toml"
    cfg.write_text(f"[telemetry]\nposition_hz = {position_hz}\n[companion]\nengage = true\n")
    args = ["run", "--config", str(cfg), "--connect", f"udpin:127.0.0.1:{port}", "--no-tlog",
            "--quiet"]
    hide = HIDE_PATH + (BASELINE_HIDE_PATH if tree != ROOT else []) + CALLS_PATH
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([*hide, str(tree)]))
    if profile:  # CPU time, not wall time: time blocked in epoll or preempted is not cost
        return subprocess.Popen([sys.executable, "-c", PROFILE_RUN, profile, *args], cwd=tree,
                                env=env)
    return subprocess.Popen([sys.executable, "-m", "companion", *args], cwd=tree, env=env)


def one_run(tree: Path, position_hz: float, seconds: float,
            profile: str | None = None) -> dict[str, float]:
    """One companion process from ``tree`` against this tree's mock for WARM_S + seconds."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = _free_port()
    proc = _start_companion(tree, position_hz, port, profile)
    ps = psutil.Process(proc.pid)
    mock = MockAutopilot(MockConfig(mission=MISSION))
    dest = ("127.0.0.1", port)
    t0 = time.perf_counter()
    last_fix_sent = -1.0
    latencies: list[float] = []
    setpoints = 0
    cpu0: tuple[float, float] | None = None
    try:
        while True:
            now = time.perf_counter() - t0
            if now > seconds + WARM_S:
                break
            if cpu0 is None and now >= WARM_S:
                c = ps.cpu_times()
                cpu0 = (c.user + c.system, now)
                split0 = (c.user, c.system, ps.num_ctx_switches().voluntary)
                setpoints = 0
            mock.advance(now)
            for f in mock.outgoing():
                sock.sendto(f, dest)
                if msg_id(f) == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                    last_fix_sent = time.perf_counter()
            wait = min(mock.next_deadline_s(), WARM_S + seconds) - (time.perf_counter() - t0)
            r, _, _ = select.select([sock], [], [], max(0.0, min(wait, 0.1)))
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
        window = time.perf_counter() - t0 - cpu0[1]
        cpu = (c.user + c.system - cpu0[0]) / window
        user, system = (c.user - split0[0]) / window, (c.system - split0[1]) / window
        wakes = (ps.num_ctx_switches().voluntary - split0[2]) / window
        threads = ps.num_threads()
    finally:
        proc.terminate()
        proc.wait(10)
        sock.close()
    if len(latencies) < 2:
        raise SystemExit(f"bench_link: {tree}: {len(latencies)} setpoints answered a fix "
                         f"(guided={mock.in_guided}); the companion did not command")
    lat_ms = sorted(x * 1e3 for x in latencies)
    q = statistics.quantiles(lat_ms, n=100)
    return {"position_hz": position_hz, "n": len(lat_ms), "p50_ms": statistics.median(lat_ms),
            "p99_ms": q[98], "max_ms": lat_ms[-1], "cpu_pct": 100.0 * cpu,
            "user_pct": 100.0 * user, "sys_pct": 100.0 * system, "wakes_hz": wakes,
            "threads": threads,
            "setpoint_rate_hz": setpoints / window, "guided": float(mock.in_guided)}


def _line(label: str, r: dict[str, float]) -> str:
    return (f"{label}telemetry {r['position_hz']:.0f} Hz: fix->setpoint latency p50 "
            f"{r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms "
            f"(n={r['n']:.0f}); setpoints {r['setpoint_rate_hz']:.1f} Hz; companion CPU "
            f"{r['cpu_pct']:.2f}% of one core (user {r['user_pct']:.2f}, sys {r['sys_pct']:.2f}; "
            f"{r['wakes_hz']:.0f} wake-ups/s, {r['threads']:.0f} threads); "
            f"guided={bool(r['guided'])}")


def _summary(label: str, runs: list[dict[str, float]]) -> dict[str, float]:
    out = {}
    parts = []
    for key, unit in (("cpu_pct", "%"), ("p50_ms", " ms"), ("p99_ms", " ms")):
        vals = [r[key] for r in runs]
        out[key] = statistics.median(vals)
        parts.append(f"{key} median {out[key]:.3f}{unit} (range {min(vals):.3f}-"
                     f"{max(vals):.3f})")
    print(f"{label:9s} {len(runs)} runs: " + "; ".join(parts))
    return out


def ab(baseline: Path, hz: float, seconds: float, runs: int) -> None:
    """Alternate baseline and this tree, ABBA, ``runs`` of each."""
    res: dict[str, list[dict[str, float]]] = {"baseline": [], "new": []}
    trees = {"baseline": baseline, "new": ROOT}
    for i in range(runs):
        for label in (("baseline", "new") if i % 2 == 0 else ("new", "baseline")):
            r = one_run(trees[label], hz, seconds)
            res[label].append(r)
            print(_line(f"[{i + 1}] {label:8s} ", r), flush=True)
    old = _summary("baseline", res["baseline"])
    new = _summary("new", res["new"])
    print(f"new/baseline: CPU {new['cpu_pct'] / old['cpu_pct']:.3f}; p50 "
          f"{new['p50_ms'] / old['p50_ms']:.3f}; p99 {new['p99_ms'] / old['p99_ms']:.3f} "
          f"(medians; baseline {baseline}, new {ROOT})")


def _shim(names: list[str]) -> str:
    """A folder whose modules ``names`` raise ImportError: first on a companion's path, it
    runs as if they were not installed."""
    shim = Path(tempfile.mkdtemp())
    for name in names:
        (shim / f"{name}.py").write_text(f"raise ImportError('{name}: hidden by bench_link')\n")
    return str(shim)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="measured seconds per run")
    ap.add_argument("--hz", type=float, action="append",
                    help="position_hz (repeatable; default 50 and 25, or 25 with --baseline)")
    ap.add_argument("--runs", type=int, default=1, help="runs per rate (of each tree in A/B)")
    ap.add_argument("--baseline", type=Path, help="a checkout to compare with (A/B)")
    ap.add_argument("--profile", help="cProfile this tree's companion into this file")
    ap.add_argument("--calls", help="time this tree's companion call by call (cold_calls.py) "
                    "into this file")
    ap.add_argument("--hide", action="append", default=[], metavar="MODULE",
                    help="make MODULE unimportable in every companion (e.g. fastcrc: what an "
                         "optional package buys)")
    ap.add_argument("--baseline-hide", action="append", default=[], metavar="MODULE",
                    help="the same for the baseline's companion only (e.g. a package the "
                         "baseline did not declare: as a fresh install of it would run)")
    args = ap.parse_args()
    for names, path in ((args.hide, HIDE_PATH), (args.baseline_hide, BASELINE_HIDE_PATH)):
        if names:
            path.append(_shim(names))
    if args.baseline is not None:
        for hz in args.hz or [25.0]:
            ab(args.baseline.resolve(), hz, args.seconds, args.runs)
        return
    if args.calls:
        shim = Path(tempfile.mkdtemp())
        (shim / "sitecustomize.py").write_text((ROOT / "bench" / "cold_calls.py").read_text())
        CALLS_PATH.append(str(shim))
        os.environ["BENCH_COLD_CALLS"] = str(Path(args.calls).resolve())
        print(_line("", one_run(ROOT, (args.hz or [25.0])[0], args.seconds)))
        return
    if args.profile:
        print(_line("", one_run(ROOT, (args.hz or [25.0])[0], args.seconds,
                                str(Path(args.profile).resolve()))))
        return
    for hz in args.hz or [50.0, 25.0]:
        for _ in range(args.runs):
            print(_line("", one_run(ROOT, hz, args.seconds)), flush=True)


if __name__ == "__main__":
    main()
