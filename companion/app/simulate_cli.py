"""``companion simulate``: one scenario, one law, in simulated time -> metrics, trace, plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from companion.sim.scenario import load_scenario
from companion.sim.simulate import TRACE_COLUMNS, SimResult, run_scenario


def write_trace_csv(path: Path, result: SimResult) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRACE_COLUMNS)
        for row in result.trace:
            w.writerow([f"{v:.6g}" for v in row])


def write_run_plots(out: Path, result: SimResult) -> None:
    from companion.app import plots
    sc = result.scenario
    plots.ground_track(out / "track.png", sc.mission,
                       [(result.law_name, result.column("north_m"), result.column("east_m"))],
                       f"{sc.name}: ground track ({result.law_name})")
    plots.time_series(out / "ys.png", [(result.law_name, result.column("t_s"),
                                        result.column("ys_m"))],
                      "cross-track error ys (m, + right)", f"{sc.name}: ys",
                      band=sc.settle_band_m)
    plots.time_series(out / "bank.png", [
        ("bank command", result.column("t_s"), result.column("bank_cmd_deg")),
        ("bank", result.column("t_s"), result.column("bank_deg")),
    ], "bank (deg, + right)", f"{sc.name}: bank ({result.law_name})")


def simulate_command(scenario_path: str, law: str | None, out_dir: str,
                     plots: bool = True) -> dict[str, Any]:
    sc = load_scenario(scenario_path)
    result = run_scenario(sc, sc.law(law) if law else None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
    write_trace_csv(out / "trace.csv", result)
    if plots:
        write_run_plots(out, result)
    return result.metrics
