"""Benchmarks of the pure core (outside the default test run).

    python bench/bench_core.py [--repeats N]

1. One guidance update (geometry + law + bank) on a leg and on an orbit: median and spread
   over many timed batches. Goal: median <= 10 us.
2. One 300 s closed-loop run at 50 Hz (integration, telemetry and guidance at 50 Hz)
   on the windy S3 orbit: speed-up over real time. Goal: >= 1000x.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.core.guidance import BankLimits, guidance_update  # noqa: E402
from companion.core.laws import LqrLaw  # noqa: E402
from companion.core.path import Line, Mission, Orbit  # noqa: E402
from companion.sim.scenario import load_scenario  # noqa: E402
from companion.sim.simulate import run_scenario  # noqa: E402


def bench_update(mission: Mission, batches: int = 50, per_batch: int = 2000) -> list[float]:
    law = LqrLaw()
    limits = BankLimits()
    per_call_us = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for i in range(per_batch):
            guidance_update(mission, 0, 640.0 + 0.001 * i, 3.0, -1.0, -24.0, law, 0.0, 0.1,
                            0.02, limits)
        per_call_us.append((time.perf_counter() - t0) / per_batch * 1e6)
    return per_call_us


def summary(xs: list[float]) -> str:
    q = statistics.quantiles(xs, n=20)
    return f"median {statistics.median(xs):.2f}  p5 {q[0]:.2f}  p95 {q[-1]:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    line = Mission((Line(0.0, 0.0, 5000.0, 0.0),))
    orbit = Mission((Orbit(0.0, 0.0, 600.0, clockwise=False),))
    print("guidance update, us/call:")
    print("  leg  ", summary(bench_update(line)))
    print("  orbit", summary(bench_update(orbit)))

    sc = load_scenario(ROOT / "configs/scenarios/s3_wind.toml")
    sc = dataclasses.replace(sc, integration_hz=50.0, telemetry_hz=50.0, guidance_hz=50.0,
                             duration_s=300.0)
    ratios = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run_scenario(sc)
        ratios.append(sc.duration_s / (time.perf_counter() - t0))
    print(f"300 s closed loop at 50 Hz, x real time: {summary(ratios)}"
          f"  (n={len(ratios)})")


if __name__ == "__main__":
    main()
