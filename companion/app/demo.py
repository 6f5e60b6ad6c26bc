"""``companion demo``: the mock autopilot in the background on loopback UDP, the companion
against it over the real sockets, engaged, flying a straight leg into the paper's 600 m orbit
in a 5 m/s wind; then a summary, metrics.json, the tlog and plots."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.geo import LocalFrame
from companion.core.metrics import tracking_metrics
from companion.flight.controller import CompanionCore
from companion.flight.missions import waypoint, write_mission_file
from companion.mavlink.wire import M, MissionItem
from companion.shells.runconfig import load_run_config
from companion.shells.runner import run_companion
from companion.shells.transport import parse_endpoint

HOME = (-35.363261, 149.165230, 584.0)
START_NORTH_M, START_EAST_M = -1800.0, 60.0
ORBIT_RADIUS_M = 600.0
WIND_M_S, WIND_FROM_DEG = 5.0, 0.0
DEFAULT_DURATION_S = 400.0
DEFAULT_SPEEDUP = 8.0


def demo_mission() -> list[MissionItem]:
    """Home, a 1.8 km leg north ending on the circle, then the paper's 600 m orbit (clockwise,
    so the leg joins it on its tangent). The leg starts abeam the aircraft's start, within
    ArduPlane's WP_RADIUS (90 m): in AUTO ArduPlane reaches item 1 at once and flies the leg
    from it (verify_nav_wp), the same leg the companion flies once engaged."""
    frame = LocalFrame(*HOME)

    def at(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = frame.to_geodetic(n, e, 0.0)
        return lat, lon

    home = MissionItem(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, *at(0, 0), HOME[2])
    return [
        home,
        waypoint(1, *at(START_NORTH_M, 0.0), 100.0),
        waypoint(2, *at(0.0, 0.0), 100.0),
        waypoint(3, *at(0.0, ORBIT_RADIUS_M), 100.0, M.MAV_CMD_NAV_LOITER_UNLIM, ORBIT_RADIUS_M),
    ]


async def start_mock(cmd: list[str], timeout_s: float = 20.0) -> tuple[subprocess.Popen, int]:
    """Start ``sitl-mock`` listening on port 0 and read the port it announces on stdout
    ("sitl-mock: listening on udpin:HOST:PORT"); RuntimeError if it never does."""
    mock = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    assert mock.stdout is not None
    try:
        while True:
            line = await asyncio.wait_for(asyncio.to_thread(mock.stdout.readline), timeout_s)
            if not line:
                raise RuntimeError(f"sitl-mock exited ({mock.wait()}) before listening")
            if "listening on" in line:
                return mock, int(line.rsplit(":", 1)[1])
    except (TimeoutError, RuntimeError, ValueError):
        mock.kill()
        mock.wait()
        raise


def flight_metrics(core: CompanionCore, law_name: str) -> dict[str, Any]:
    """The first issue's metrics over the commanded flight (steady window: its last half),
    plus one block per segment, the setpoint rate and the setpoints sent outside guided.
    A flight longer than the trace buffer is measured over the fixes the buffer kept."""
    c = core.trace.columns()
    sel = c["commanding"] > 0.5
    out: dict[str, Any] = {"law": law_name, "scenario": "demo",
                           "trace_wrapped": core.trace.wrapped}
    if sel.sum() < 2:
        out.update(tracking_metrics(np.array([]), np.array([]), np.array([]), 1.0, 0.0))
        out.update(setpoint_rate_hz=0.0,
                   setpoints_outside_guided=core.counters.setpoints_outside_guided)
        return out
    t, ys, bank, leg = c["t_s"][sel], c["ys_m"][sel], c["bank_rad"][sel], c["leg"][sel]
    out.update(_metrics(t, ys, bank))
    out["segments"] = []
    for k in np.unique(leg):
        m = leg == k
        if m.sum() > 2:
            out["segments"].append({"leg": int(k), **_metrics(t[m], ys[m], bank[m])})
    sent = core.counters.setpoints_sent - core.counters.prestream_setpoints
    cs = core.counters.commanded_s
    out["setpoint_rate_hz"] = sent / cs if cs > 0 else 0.0
    out["setpoints_outside_guided"] = core.counters.setpoints_outside_guided
    out["prestream_setpoints"] = core.counters.prestream_setpoints
    out["fixes"] = core.counters.fixes
    out["rejected_fixes"] = core.counters.rejected_fixes
    return out


def _metrics(t: np.ndarray, ys: np.ndarray, bank: np.ndarray) -> dict[str, Any]:
    """Times from the start of the stretch measured (the segment's, or the commanding's):
    settle_time_s is how long after that start ys entered the 1 m band for good."""
    rel = t - t[0]
    return tracking_metrics(rel, ys, bank, 1.0, float(0.5 * rel[-1]))


def write_plots(out: Path, core: CompanionCore) -> list[str]:
    try:
        from companion.app import plots
    except ImportError:
        print("companion: plots skipped: matplotlib is not installed "
              "(python3 -m pip install -e '.[plots]')", file=sys.stderr)
        return []

    c = core.trace.columns()
    if not len(core.trace) or core.mission is None:
        return []
    t = c["t_s"]
    plots.ground_track(out / "track.png", core.mission.mission,
                       [(f"companion ({core.cfg.law.name})", c["north_m"], c["east_m"])],
                       "demo: ground track over the real UDP loop, 5 m/s wind")
    plots.time_series(out / "ys.png", [("ys", t, c["ys_m"])],
                      "ys (m, + right)", "demo: cross-track error", band=1.0)
    plots.time_series(out / "bank.png", [
        ("bank command", t, np.degrees(c["bank_cmd_rad"])),
        ("bank", t, np.degrees(c["bank_rad"]))], "bank (deg)", "demo: bank")
    return ["track.png", "ys.png", "bank.png"]


# the summary's columns: metric key, header, decimals (metres to the centimetre, seconds
# and degrees to a tenth); 14 + 7 x 12 = 98 columns
SUMMARY_COLUMNS = (("max_abs_ys_m", "max|ys| m", 2), ("settle_time_s", "settle s", 1),
                   ("steady_max_abs_ys_m", "steady m", 2), ("steady_mean_ys_m", "mean m", 2),
                   ("steady_rms_ys_m", "rms m", 2), ("overshoot_m", "overshoot m", 2),
                   ("max_abs_bank_deg", "bank deg", 1))


def summary_table(m: dict[str, Any]) -> str:
    """The demo's summary, within 100 columns: max|ys| over the stretch; settle, from the
    stretch's start until ys stays within 1 m (``never``: it did not); steady, mean and rms:
    max |ys|, mean ys and rms ys over the stretch's last half; overshoot: the largest
    excursion past the path on the far side; bank: max |bank| flown."""
    def f(v: Any, dec: int) -> str:
        return "never" if v is None else (f"{v:.{dec}f}" if isinstance(v, float) else str(v))

    def row(label: str, d: dict[str, Any]) -> str:
        return f"{label:>14}" + "".join(f"{f(d.get(k), dec):>12}" for k, _, dec in
                                        SUMMARY_COLUMNS)

    lines = [f"{'':>14}" + "".join(f"{h:>12}" for _, h, _ in SUMMARY_COLUMNS)]
    lines.append(row("whole flight", m))
    for seg in m.get("segments", []):
        lines.append(row(f"segment {seg['leg']}", seg))
    lines.append(f"setpoint rate {m['setpoint_rate_hz']:.1f} Hz, setpoints outside guided "
                 f"{m['setpoints_outside_guided']}")
    return "\n".join(lines)


def resource_summary(samples: list[dict[str, float]], warmup_s: float) -> dict[str, Any]:
    """Memory, tasks and descriptors at the start, after warm-up and at the end."""
    after = [s for s in samples if s["t_s"] >= warmup_s] or samples[-1:]
    warm, end = after[0], samples[-1]
    return {"start": samples[0], "after_warmup": warm, "end": end,
            "rss_growth_after_warmup_mb": round(end["rss_mb"] - warm["rss_mb"], 2),
            "task_growth_after_warmup": end["tasks"] - warm["tasks"],
            "fd_growth_after_warmup": end["fds"] - warm["fds"], "warmup_s": warmup_s}


async def run_demo(out_dir: str, *, speedup: float = DEFAULT_SPEEDUP,
                   duration_s: float = DEFAULT_DURATION_S, flavour: str = "arduplane",
                   law: str | None = None, quiet: bool = False, config: str | None = None,
                   faults: float = 0.0, fault_seed: int = 1, passphrase: str | None = None,
                   mock_passphrase: str | None = None,
                   extra_mock_args: tuple[str, ...] = ()) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mission_file = out / "mission.waypoints"
    write_mission_file(mission_file, demo_mission())
    # the demo's outputs are regenerated on every run: its own old tlog goes first (the
    # writer never overwrites a file)
    (out / "flight.tlog").unlink(missing_ok=True)
    cfg = load_run_config(config, {"law": law, "tlog": str(out / "flight.tlog"),
                                   "signing_passphrase": passphrase})
    # the mock listens on a port the OS picks (port 0) and says which; the companion (or the
    # fault proxy in front of it) connects there: no port is picked, closed and reused
    mock_key = mock_passphrase if mock_passphrase is not None else passphrase
    mock, mock_port = await start_mock(_mock_command(flavour, speedup, mission_file,
                                                     duration_s, extra_mock_args, mock_key))
    stop_proxy = asyncio.Event()
    proxy, port = await _start_proxy(faults, fault_seed, mock_port, stop_proxy)
    cfg = replace(cfg, endpoint=parse_endpoint(f"udpout:127.0.0.1:{port}"),
                  companion=replace(cfg.companion, engage=True, path_source="autopilot"),
                  record=True)
    try:
        outcome = await run_companion(cfg, speedup=speedup, duration_s=duration_s, quiet=quiet)
    finally:
        stop_proxy.set()
        _stop_mock(mock)
    metrics = flight_metrics(outcome.core, cfg.companion.law.name)
    metrics["flavour"] = flavour
    metrics["speedup"] = speedup
    metrics["wall_s"] = outcome.wall_duration_s
    metrics["tlog"] = outcome.tlog_path
    metrics["link"] = {"bad_frames": outcome.session.stats.bad_frames,
                       "foreign_frames": outcome.session.stats.foreign_frames,
                       "forged_frames": outcome.session.stats.forged_frames,
                       "unsigned_refused": outcome.session.stats.unsigned_refused,
                       "stale": outcome.session.stats.stale,
                       "stale_stops": outcome.core.counters.stale_events,
                       "faults": faults}
    if proxy is not None:
        up, down = await proxy  # its listening side faces the companion
        metrics["link"]["proxy_to_companion"] = vars(down)
        metrics["link"]["proxy_to_autopilot"] = vars(up)
    metrics["autopilot_found"] = outcome.core.flavour is not None
    metrics["resources"] = resource_summary(outcome.resources, min(600.0, 0.25 * duration_s))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    written = ["metrics.json", "flight.tlog", "mission.waypoints", *write_plots(out, outcome.core)]
    if not quiet:
        _print_summary(metrics, out, written)
    return metrics


def _mock_command(flavour: str, speedup: float, mission_file: Path, duration_s: float,
                  extra_mock_args: tuple[str, ...], mock_key: str | None) -> list[str]:
    """The sitl_mock command line: listening on a port the OS picks, flying the demo's
    mission in its wind from its start point, for 60 s longer than the companion."""
    mock_cmd = [
        sys.executable, "-m", "sitl_mock", "--flavour", flavour,
        "--listen", "udpin:127.0.0.1:0", "--speedup", str(speedup),
        "--mission", str(mission_file), "--wind-speed", str(WIND_M_S),
        "--wind-from", str(WIND_FROM_DEG), "--start-north", str(START_NORTH_M),
        "--start-east", str(START_EAST_M), "--heading", "0", "--mode", "AUTO",
        "--duration", str(duration_s + 60.0), "--quiet", *extra_mock_args,
    ]
    if mock_key:
        mock_cmd += ["--signing-passphrase", mock_key]
    return mock_cmd


async def _start_proxy(faults: float, fault_seed: int, mock_port: int,
                       stop_proxy: asyncio.Event) -> tuple[asyncio.Task | None, int]:
    """With faults > 0, the seeded fault proxy in front of the mock: its task and the port
    the companion connects to; else (None, the mock's port)."""
    if not faults > 0:
        return None, mock_port
    from companion.shells.faults import FaultSpec, run_proxy

    # the proxy listens for the companion and forwards to the mock
    spec = FaultSpec(loss=faults, duplicate=faults, reorder=faults, seed=fault_seed)
    ready, bound = asyncio.Event(), list[int]()
    proxy = asyncio.create_task(run_proxy(("127.0.0.1", 0), ("127.0.0.1", mock_port),
                                          spec, stop_proxy, ready, bound))
    await asyncio.wait_for(ready.wait(), 5)
    return proxy, bound[0]


def _stop_mock(mock: subprocess.Popen) -> None:
    """Terminate the mock; kill it if it has not gone after 5 s."""
    mock.terminate()
    with contextlib.suppress(subprocess.TimeoutExpired):
        mock.wait(timeout=5)
    if mock.poll() is None:
        mock.kill()


def _print_summary(metrics: dict[str, Any], out: Path, written: list[str]) -> None:
    print(summary_table(metrics))
    r = metrics["resources"]
    print(f"memory: {r['start']['rss_mb']:.1f} MB at start, "
          f"{r['after_warmup']['rss_mb']:.1f} MB after {r['warmup_s']:.0f} s warm-up, "
          f"{r['end']['rss_mb']:.1f} MB at the end ({r['rss_growth_after_warmup_mb']:+.2f} "
          "MB)")
    print(f"tasks {r['after_warmup']['tasks']:.0f} -> {r['end']['tasks']:.0f}, "
          f"open files {r['after_warmup']['fds']:.0f} -> {r['end']['fds']:.0f}")
    print(f"wrote {len(written)} files in {out}/:")
    print("  " + ", ".join(written))


def demo_command(out_dir: str, speedup: float, realtime: bool, duration_s: float,
                 flavour: str, law: str | None, quiet: bool, config: str | None,
                 faults: float = 0.0, passphrase: str | None = None) -> dict[str, Any]:
    if realtime:
        speedup = 1.0
    if not (speedup > 0 and math.isfinite(speedup)):
        from companion.core.errors import InputError

        raise InputError("--speedup must be a positive number")
    if not 0.0 <= faults < 1.0:
        from companion.core.errors import InputError

        raise InputError("--faults must be a probability in [0, 1)")
    return asyncio.run(run_demo(out_dir, speedup=speedup, duration_s=duration_s,
                                flavour=flavour, law=law, quiet=quiet, config=config,
                                faults=faults, passphrase=passphrase))

