"""``companion demo``: the mock autopilot in the background on loopback UDP, the companion
against it over the real sockets, engaged, flying a straight leg into the paper's 600 m orbit
in a 5 m/s wind; then a summary, metrics.json, the tlog and plots."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.controller import CompanionCore, TraceRow
from companion.geo import LocalFrame
from companion.metrics import tracking_metrics
from companion.missions import waypoint, write_mission_file
from companion.runconfig import RunConfig, load_run_config
from companion.runner import run_companion
from companion.transport import parse_endpoint
from companion.wire import M, MissionItem

HOME = (-35.363261, 149.165230, 584.0)
START_NORTH_M, START_EAST_M = -1800.0, 60.0
ORBIT_RADIUS_M = 600.0
WIND_M_S, WIND_FROM_DEG = 5.0, 0.0
DEFAULT_DURATION_S = 400.0
DEFAULT_SPEEDUP = 8.0


def demo_mission() -> list[MissionItem]:
    """Home, a 1.5 km leg north ending on the circle, then the paper's 600 m orbit (clockwise,
    so the leg joins it on its tangent)."""
    frame = LocalFrame(*HOME)

    def at(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = frame.to_geodetic(n, e, 0.0)
        return lat, lon

    home = MissionItem(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, *at(0, 0), HOME[2])
    return [
        home,
        waypoint(1, *at(-1500.0, 0.0), 100.0),
        waypoint(2, *at(0.0, 0.0), 100.0),
        waypoint(3, *at(0.0, ORBIT_RADIUS_M), 100.0, M.MAV_CMD_NAV_LOITER_UNLIM, ORBIT_RADIUS_M),
    ]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def flight_metrics(core: CompanionCore, law_name: str) -> dict[str, Any]:
    """The first issue's metrics over the commanded flight (steady window: its last half),
    plus one block per segment, the setpoint rate and the setpoints sent outside guided."""
    rows = [r for r in core.trace if r.commanding]
    out: dict[str, Any] = {"law": law_name, "scenario": "demo"}
    if len(rows) < 2:
        out.update(tracking_metrics(np.array([]), np.array([]), np.array([]), 1.0, 0.0))
        out.update(setpoint_rate_hz=0.0,
                   setpoints_outside_guided=core.counters.setpoints_outside_guided)
        return out
    out.update(_metrics(rows))
    out["segments"] = []
    for leg in sorted({r.leg for r in rows}):
        seg = [r for r in rows if r.leg == leg]
        if len(seg) > 2:
            out["segments"].append({"leg": leg, **_metrics(seg)})
    span = rows[-1].t_s - rows[0].t_s
    sent = core.counters.setpoints_sent - core.counters.prestream_setpoints
    out["setpoint_rate_hz"] = sent / span if span > 0 else 0.0
    out["setpoints_outside_guided"] = core.counters.setpoints_outside_guided
    out["prestream_setpoints"] = core.counters.prestream_setpoints
    out["fixes"] = core.counters.fixes
    return out


def _metrics(rows: list[TraceRow]) -> dict[str, Any]:
    t = np.array([r.t_s for r in rows])
    return tracking_metrics(t, np.array([r.ys_m for r in rows]),
                            np.array([r.bank_rad for r in rows]), 1.0,
                            float(t[0] + 0.5 * (t[-1] - t[0])))


def write_plots(out: Path, core: CompanionCore) -> None:
    from companion import plots

    rows = core.trace
    if not rows or core.mission is None:
        return
    t = np.array([r.t_s for r in rows])
    plots.ground_track(out / "track.png", core.mission.mission,
                       [("companion (lqr)", np.array([r.north_m for r in rows]),
                         np.array([r.east_m for r in rows]))],
                       "demo: ground track over the real UDP loop, 5 m/s wind")
    plots.time_series(out / "ys.png", [("ys", t, np.array([r.ys_m for r in rows]))],
                      "ys (m, + right)", "demo: cross-track error", band=1.0)
    plots.time_series(out / "bank.png", [
        ("bank command", t, np.degrees([r.bank_cmd_rad for r in rows])),
        ("bank", t, np.degrees([r.bank_rad for r in rows]))], "bank (deg)", "demo: bank")


def summary_table(m: dict[str, Any]) -> str:
    def f(v: Any) -> str:
        return "never" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))

    keys = ("max_abs_ys_m", "settle_time_s", "steady_max_abs_ys_m", "steady_mean_ys_m",
            "steady_rms_ys_m", "overshoot_m", "max_abs_bank_deg")
    lines = [f"{'':>14}" + "".join(f"{k:>22}" for k in keys)]
    lines.append(f"{'whole flight':>14}" + "".join(f"{f(m.get(k)):>22}" for k in keys))
    for seg in m.get("segments", []):
        lines.append(f"{'segment ' + str(seg['leg']):>14}"
                     + "".join(f"{f(seg.get(k)):>22}" for k in keys))
    lines.append(f"setpoint rate {m['setpoint_rate_hz']:.1f} Hz, setpoints outside guided "
                 f"{m['setpoints_outside_guided']}")
    return "\n".join(lines)


async def run_demo(out_dir: str, *, speedup: float = DEFAULT_SPEEDUP,
                   duration_s: float = DEFAULT_DURATION_S, flavour: str = "arduplane",
                   law: str | None = None, quiet: bool = False, config: str | None = None,
                   extra_mock_args: tuple[str, ...] = ()) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mission_file = out / "mission.waypoints"
    write_mission_file(mission_file, demo_mission())
    port = free_udp_port()
    cfg = load_run_config(config, {"law": law, "tlog": str(out / "flight.tlog")})
    cfg = replace(cfg, endpoint=parse_endpoint(f"udpin:127.0.0.1:{port}"),
                  companion=replace(cfg.companion, engage=True, path_source="autopilot"),
                  record=True)
    mock_cmd = [
        sys.executable, "-m", "sitl_mock", "--flavour", flavour,
        "--out", f"udpout:127.0.0.1:{port}", "--speedup", str(speedup),
        "--mission", str(mission_file), "--wind-speed", str(WIND_M_S),
        "--wind-from", str(WIND_FROM_DEG), "--start-north", str(START_NORTH_M),
        "--start-east", str(START_EAST_M), "--heading", "0", "--mode", "AUTO",
        "--duration", str(duration_s + 60.0), "--quiet", *extra_mock_args,
    ]
    mock = subprocess.Popen(mock_cmd, stdin=subprocess.DEVNULL)
    try:
        outcome = await run_companion(cfg, speedup=speedup, duration_s=duration_s, quiet=quiet)
    finally:
        mock.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            mock.wait(timeout=5)
        if mock.poll() is None:
            mock.kill()
    metrics = flight_metrics(outcome.core, cfg.companion.law.name)
    metrics["flavour"] = flavour
    metrics["speedup"] = speedup
    metrics["wall_s"] = outcome.wall_duration_s
    metrics["tlog"] = outcome.tlog_path
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    write_plots(out, outcome.core)
    if not quiet:
        print(summary_table(metrics))
        print(f"-> {out}/metrics.json, {out}/flight.tlog, {out}/track.png")
    return metrics


def demo_command(out_dir: str, speedup: float, realtime: bool, duration_s: float,
                 flavour: str, law: str | None, quiet: bool,
                 config: str | None) -> dict[str, Any]:
    if realtime:
        speedup = 1.0
    if not (speedup > 0 and math.isfinite(speedup)):
        from companion.errors import InputError

        raise InputError("--speedup must be a positive number")
    return asyncio.run(run_demo(out_dir, speedup=speedup, duration_s=duration_s,
                                flavour=flavour, law=law, quiet=quiet, config=config))


__all__ = ["RunConfig", "demo_command", "run_demo"]
