"""The real autopilots' own figures for ``reproduce-paper``'s report, computed from the logs
in ``../shared/logs`` (their provenance is in the README there) through ``companion replay``.

Each log holds the autopilot's own cross-track error for the task it flew (ArduPlane
NTUN.XT, PX4 npfg_status.signed_track_error, both turned into our sign: + right of the path);
the same metrics as the simulated runs are taken on the leg of the task, timed from that leg's
start (:func:`companion.core.metrics.tracking_metrics`; settle band 1 m; steady window the
leg's last half).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.errors import InputError
from companion.core.metrics import tracking_metrics


@dataclass(frozen=True)
class RealTask:
    log: str
    autopilot: str
    task: str
    seq: int  # the mission item whose leg is the task


TASKS = (
    RealTask("arduplane_sitl_l1_line_offset50_w5.bin", "ArduPlane 4.7 SITL, L1 (NTUN.XT)",
             "3 km line entered 50 m off, 5 m/s wind", 4),
    RealTask("px4_sih_plane_npfg_orbit600_w5.ulg", "PX4 1.16 SIH, NPFG (signed_track_error)",
             "600 m orbit entered 50 m off, 5 m/s wind", 3),
)


SKIP_S = 0.5


def default_logs_dir() -> Path:
    return Path(__file__).resolve().parents[2].parent / "shared" / "logs"


def task_metrics(logs_dir: Path, task: RealTask) -> dict[str, Any] | None:
    """The autopilot's own metrics on the task's leg; None when the log (or its reader) is
    not there."""
    from companion.app.replay import replay

    path = logs_dir / task.log
    if not path.exists():
        return None
    try:
        res = replay(str(path), progress=False)
    except InputError:
        return None  # e.g. a .ulg without pyulog installed
    r = res.rows
    sel = (r["seq"] == task.seq) & np.isfinite(r["autopilot_ys_m"])
    if sel.sum() < 10:
        return None
    # ArduPlane announces the item ("Mission: 4") up to 0.12 s before its NTUN switches to
    # the new leg: the leg is measured from 0.5 s after the announcement
    sel &= r["t_s"] >= r["t_s"][sel][0] + SKIP_S
    t = r["t_s"][sel] - r["t_s"][sel][0]
    m = tracking_metrics(t, r["autopilot_ys_m"][sel], np.radians(r["roll_deg"][sel]), 1.0,
                         float(0.5 * t[-1]))
    m["speed_m_s"] = float(np.nanmedian(np.hypot(np.gradient(r["north_m"][sel], t),
                                                 np.gradient(r["east_m"][sel], t))))
    return m


def _f(v: Any, dec: int, unit: str) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isnan(v)) else \
        f"{v:.{dec}f} {unit}"


def real_autopilot_section(logs_dir: Path | None = None) -> str:
    """The report's "Against a real autopilot" paragraph, from the logs."""
    shown = "../shared/logs" if logs_dir is None else str(logs_dir)
    logs_dir = logs_dir or default_logs_dir()
    lines = ["- **Against a real autopilot.** The autopilots' own cross-track on the same kind "
             f"of task, from their logs in `{shown}` (replayed now; provenance in the README "
             "there), timed from the start of the task's leg:"]
    for task in TASKS:
        m = task_metrics(logs_dir, task)
        if m is None:
            lines.append(f"  - {task.autopilot}: `{task.log}` not available here, not computed.")
            continue
        lines.append(
            f"  - {task.autopilot}, {task.task}, ground speed {m['speed_m_s']:.1f} m/s: "
            f"overshoot {_f(m['overshoot_m'], 2, 'm')}, settle {_f(m['settle_time_s'], 1, 's')}"
            f", steady max {_f(m['steady_max_abs_ys_m'], 2, 'm')}, mean "
            f"{_f(m['steady_mean_ys_m'], 2, 'm')}.")
    lines.append("  Our simulated vehicle is ideal (no navigation lag, no roll-controller "
                 "error): treat the simulated `l1` rows as a lower bound on what a real one "
                 "does.")
    return "\n".join(lines)
