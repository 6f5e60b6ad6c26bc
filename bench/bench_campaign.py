"""Benchmark: a 10,000-run Monte Carlo campaign (300 s runs, 100 Hz integration, 50 Hz
guidance) on all local cores, against the single-process scalar rate in the same run.

    python bench/bench_campaign.py [--repeats 3] [--spec configs/campaigns/s3-monte-carlo.toml]
                                   [--scalar-runs 40] [--jobs N]

Campaign: wall time of ``companion.app.campaign.campaign_command`` (spec parse, task plan,
batched flying on every core, tables; no figures, except the first run with ``--out``, which
is kept there with its figures), in a fresh output directory each time;
median and spread of ``--repeats``. Scalar: ``run_scenario`` one run after another in this
process on the first ``--scalar-runs`` runs of the same spec (a slice of every law), as runs
per second; the ratio is the scalar time for the whole campaign over the campaign's median.
The load average is printed before and after: the machine may be shared. Beside the wall
times, CPU times (user + sys: the campaign's workers and its main process, and the scalar
loop's), which a shared machine inflates far less: the campaign's CPU over the core count is
what its wall time would be on an idle machine with perfect balance, and the CPU ratio
(scalar CPU for the whole campaign over the campaign's CPU) is the same-run speed-up per core.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.app import campaign  # noqa: E402
from companion.sim.scenario import parse_scenario  # noqa: E402
from companion.sim.simulate import run_scenario  # noqa: E402

SPEC = ROOT / "configs" / "campaigns" / "s3-monte-carlo.toml"


def load() -> str:
    la = os.getloadavg()
    return f"load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} on {os.cpu_count()} cores"


def cpu_s() -> tuple[float, float]:
    """(this process's, its waited-for children's) user + sys CPU seconds so far."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, ch.ru_utime + ch.ru_stime


def scalar_rate(spec_path: Path, n: int) -> tuple[float, float]:
    """(runs per wall second, CPU seconds per run) of run_scenario one after another."""
    spec = campaign.load_spec(spec_path)
    runs = campaign.expand(spec)
    step = max(1, len(runs) // n)
    pick = runs[::step][:n]
    scs = [parse_scenario(campaign.scenario_raw(r, spec), r["run"]) for r in pick]
    t0, c0 = time.perf_counter(), time.process_time()
    for sc, r in zip(scs, pick, strict=True):
        run_scenario(sc, sc.law(r["law"]))
    return len(pick) / (time.perf_counter() - t0), (time.process_time() - c0) / len(pick)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--spec", default=str(SPEC))
    ap.add_argument("--scalar-runs", type=int, default=40)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", default=None, help="keep the first run here, with its figures")
    a = ap.parse_args()
    spec = campaign.load_spec(a.spec)
    n_runs = len(campaign.expand(spec))
    print(f"spec {a.spec}: {n_runs} runs; before: {load()}")
    times, cpus = [], []
    for i in range(a.repeats):
        with tempfile.TemporaryDirectory() as d:
            keep = a.out is not None and i == 0
            out = a.out if keep else d
            if keep:
                shutil.rmtree(a.out, ignore_errors=True)
            (m0, w0), t0 = cpu_s(), time.perf_counter()
            campaign.campaign_command(a.spec, out, jobs=a.jobs, plots=keep, progress=False)
            times.append(time.perf_counter() - t0)
            (m1, w1) = cpu_s()
            cpus.append((w1 - w0, m1 - m0))
        print(f"campaign {i + 1}/{a.repeats}: {times[-1]:.1f} s; cpu {sum(cpus[-1]):.1f} s "
              f"(workers {cpus[-1][0]:.1f}, main {cpus[-1][1]:.1f}) ({load()})")
    med = statistics.median(times)
    cpu = statistics.median(sum(c) for c in cpus)
    cores = a.jobs or os.cpu_count() or 1
    rate, cpu_run = scalar_rate(Path(a.spec), a.scalar_runs)
    scalar_total = n_runs / rate
    print(f"campaign: median {med:.1f} s (min {min(times):.1f}, max {max(times):.1f}) for "
          f"{n_runs} runs = {n_runs / med:.0f} runs/s; cpu median {cpu:.1f} s "
          f"(/ {cores} cores = {cpu / cores:.1f} s)")
    print(f"scalar, one process: {rate:.2f} runs/s -> {scalar_total:.0f} s for {n_runs} runs; "
          f"cpu {cpu_run * 1e3:.0f} ms a run -> {cpu_run * n_runs:.0f} s")
    print(f"ratio (scalar time / campaign median): {scalar_total / med:.1f}x; cpu ratio "
          f"(scalar cpu / campaign cpu, per core): {cpu_run * n_runs / cpu:.1f}x; "
          f"after: {load()}")


if __name__ == "__main__":
    main()
