"""Flying a campaign: fixed batches (tasks), on the local cores or a Dask cluster, written as
they arrive, resumed from what was written.

Tasks: the runs, in spec order, grouped by (family, law, rates, run length) and cut into
``batch_size`` pieces; each task is one :func:`companion.sim.batch.run_batch`. The tasks are
fixed by the spec alone, so the table is the same byte for byte whatever the number of
workers or where they run.

Output DIR/parts/: ``manifest.json`` (the campaign's fingerprint and task count) and one
``task-NNNNN.json`` per finished task (written to a temporary name, then renamed, so a part is
whole or absent). Started again on the same DIR, a campaign flies only the missing tasks; a
DIR holding another campaign is refused. The table is put together from the parts in task
order at the end.

Dask (optional extra ``.[campaign]``) is imported only when a scheduler address is given.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from companion.app.progress import Progress
from companion.core.errors import InputError
from companion.sim.batch import run_batch
from companion.sim.scenario import parse_scenario

PCTS = (50, 95, 99)
STAT_KEYS = (("steady_max_abs_ys_m", "steady |ys| (m)"), ("overshoot_m", "overshoot (m)"),
             ("settle_time_s", "settle time (s)"),
             ("max_abs_bank_deg", "bank use: max |bank| (deg)"))
OnTask = Callable[[int, int], None]


def plan_tasks(spec: Any, runs: list[dict[str, Any]]) -> list[list[int]]:
    """Run indices per task. Builds (so validates) every run's scenario once."""
    from companion.app.campaign import scenario_raw

    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        sc = parse_scenario(scenario_raw(r, spec), f"{spec.origin} {r['run']}")
        key = (r["family"], r["law"], sc.integration_hz, sc.telemetry_hz, sc.guidance_hz,
               sc.duration_s)
        groups.setdefault(key, []).append(i)
    b = spec.batch_size
    return [g[j:j + b] for g in groups.values() for j in range(0, len(g), b)]


def fly_task(spec: Any, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One task (in a worker): the runs flown as one batch, a row each."""
    from companion.app.campaign import run_metrics, scenario_raw

    scs = [parse_scenario(scenario_raw(r, spec), f"{spec.origin} {r['run']}") for r in runs]
    res = run_batch(scs, [sc.law(r["law"]) for sc, r in zip(scs, runs, strict=True)])
    rows = []
    for i, (r, sc) in enumerate(zip(runs, scs, strict=True)):
        m = dict(res.metrics[i])
        m.pop("law", None)
        m.pop("scenario", None)
        m.update(run_metrics(res.t_s, res.ys_m[:, i], np.degrees(res.bank_cmd_rad[:, i]),
                             math.degrees(sc.bank.limit_rad), spec.capture_band_m))
        rows.append({**r, **m})
    return rows


def _fingerprint(runs: list[dict[str, Any]], tasks: list[list[int]]) -> str:
    text = json.dumps([runs, tasks], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _parts(out: Path, fp: str, n_tasks: int) -> Path:
    """DIR/parts, checked to belong to this campaign (or created for it)."""
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    man = parts / "manifest.json"
    want = {"fingerprint": fp, "tasks": n_tasks}
    if man.exists():
        try:
            have = json.loads(man.read_text())
        except (OSError, ValueError):
            have = None
        if have != want:
            raise InputError(f"{out}: holds the parts of another campaign; remove {parts} or "
                             "choose another --out")
    else:
        _atomic(man, json.dumps(want) + "\n")
    return parts


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _part(parts: Path, i: int) -> Path:
    return parts / f"task-{i:05d}.json"


def fly_tasks(spec: Any, runs: list[dict[str, Any]], out: Path, jobs: int, scheduler: str,
              progress: bool, on_task: OnTask | None = None) -> list[dict[str, Any]]:
    """Fly every task not yet written under out/parts; return all rows in task order."""
    tasks = plan_tasks(spec, runs)
    parts = _parts(out, _fingerprint(runs, tasks), len(tasks))
    todo = [i for i in range(len(tasks)) if not _part(parts, i).exists()]
    done_runs = sum(len(tasks[i]) for i in range(len(tasks)) if i not in set(todo))
    bar = Progress(len(runs), f"campaign {spec.name}", enabled=progress)
    bar.update(done_runs, f"resumed {len(tasks) - len(todo)}/{len(tasks)} tasks"
               if done_runs else "")
    t0 = time.monotonic()
    state = {"flown": 0, "tasks": len(tasks) - len(todo)}

    def arrived(i: int, rows: list[dict[str, Any]]) -> None:
        _atomic(_part(parts, i), json.dumps(rows) + "\n")
        state["flown"] += len(rows)
        state["tasks"] += 1
        rate = state["flown"] / max(time.monotonic() - t0, 1e-9)
        left = len(runs) - bar.done - len(rows)
        bar.update(len(rows), f"{rate:.0f} runs/s, ETA {left / rate:.0f} s")
        if on_task is not None:
            on_task(state["tasks"], len(tasks))

    work = [(i, [runs[j] for j in tasks[i]]) for i in todo]
    if scheduler:
        _fly_dask(spec, work, scheduler, arrived)
    else:
        _fly_local(spec, work, jobs, arrived)
    rows: list[dict[str, Any]] = []
    for i in range(len(tasks)):
        rows += json.loads(_part(parts, i).read_text())
    return rows


def _fly_local(spec: Any, work: list, jobs: int, arrived: Callable) -> None:
    if jobs <= 1 or len(work) <= 1:
        for i, rs in work:
            arrived(i, fly_task(spec, rs))
        return
    # the largest tasks first, so the last ones to finish are short (the table is put together
    # in task order whatever the order they fly in)
    work = sorted(work, key=lambda w: -len(w[1]))
    with ProcessPoolExecutor(max_workers=min(jobs, len(work))) as pool:
        pending = {pool.submit(fly_task, spec, rs): i for i, rs in work}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                arrived(pending.pop(f), f.result())


def _fly_dask(spec: Any, work: list, scheduler: str, arrived: Callable) -> None:
    """Each task a Dask future on the cluster at ``scheduler``; a worker lost mid-task has its
    tasks rescheduled by Dask, so the campaign still completes."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install '.[campaign]'") from None
    if not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise InputError(f"--scheduler {scheduler!r}: an address like tcp://HOST:PORT")
    try:
        client = Client(scheduler, timeout=10)
    except OSError as e:
        raise InputError(f"--scheduler {scheduler}: cannot reach it ({e})") from None
    try:
        futs = {client.submit(fly_task, spec, rs, pure=False, retries=2): i for i, rs in work}
        for f in as_completed(list(futs)):
            arrived(futs[f], f.result())
    finally:
        client.close()


# --- statistics and figures ----------------------------------------------------------------

def _pct(vals: list[float | None]) -> dict[str, float | None]:
    """p50/p95/p99/max with None (never) as +inf; each an actual sample (inverted CDF)."""
    x = np.array([math.inf if v is None else float(v) for v in vals], float)
    if x.size == 0:
        return {}
    out: dict[str, float | None] = {}
    for p in PCTS:
        v = float(np.percentile(x, p, method="inverted_cdf"))
        out[f"p{p}"] = None if math.isinf(v) else v
    m = float(np.max(x))
    out["max"] = None if math.isinf(m) else m
    return out


def percentile_summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (family, law): runs and p50/p95/p99/max of each STAT_KEYS metric."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["family"], r["law"]), []).append(r)
    return [{"family": f, "law": law, "runs": len(rs),
             **{k: _pct([r.get(k) for r in rs]) for k, _ in STAT_KEYS}}
            for (f, law), rs in groups.items()]


def stats_markdown(stats: list[dict[str, Any]]) -> str:
    """The percentile table per family (appended to summary.md)."""
    def f(v: Any) -> str:
        return "never" if v is None else f"{v:.2f}"

    head = " | ".join(f"{label} p50 / p95 / p99 / max".replace("|", "\\|")
                      for _, label in STAT_KEYS)
    lines = ["## Percentiles per law", "", f"| family | law | runs | {head} |",
             "|" + "---|" * (3 + len(STAT_KEYS))]
    for s in stats:
        cells = [" / ".join(f(s[k].get(q)) for q in ("p50", "p95", "p99", "max"))
                 for k, _ in STAT_KEYS]
        lines.append(f"| {s['family']} | `{s['law']}` | {s['runs']} | " + " | ".join(cells)
                     + " |")
    return "\n".join(lines) + "\n"


def write_parquet(out: Path, rows: list[dict[str, Any]]) -> bool:
    """runs.parquet beside runs.csv when pyarrow is installed (optional)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    table = pa.table({c: [None if r.get(c) is None else str(r.get(c)) if isinstance(
        r.get(c), str) else r.get(c) for r in rows] for c in cols})
    pq.write_table(table, out / "runs.parquet")
    return True


def write_cdfs(out: Path, rows: list[dict[str, Any]], spec: Any) -> list[str]:
    """One PNG per family: the empirical CDF of each STAT_KEYS metric, a line per law
    (never-settled runs beyond the right edge: the curve stops below 1)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = []
    for fam in spec.families:
        rs = [r for r in rows if r["family"] == fam.name]
        if not rs:
            continue
        fig = Figure(figsize=(12, 3.4))
        FigureCanvasAgg(fig)
        laws = [law for law in spec.laws if any(r["law"] == law for r in rs)]
        for j, (key, label) in enumerate(STAT_KEYS):
            ax = fig.add_subplot(1, len(STAT_KEYS), j + 1)
            for law in laws:
                v = [r[key] for r in rs if r["law"] == law]
                x = np.sort([float(a) for a in v if a is not None])
                if x.size:
                    ax.step(x, np.arange(1, x.size + 1) / len(v), where="post", label=law)
            if key != "max_abs_bank_deg":
                ax.set_xscale("symlog", linthresh=0.01)
            ax.set_title(label, fontsize=9)
            ax.set_ylim(0, 1.01)
            ax.grid(True, alpha=0.3)
            if j == 0:
                ax.set_ylabel("fraction of runs")
                ax.legend(fontsize=7)
        fig.suptitle(f"{spec.name}: {fam.name}, {len(rs)} runs", fontsize=10)
        fig.subplots_adjust(left=0.05, right=0.99, top=0.85, bottom=0.15, wspace=0.25)
        name = f"cdf_{fam.name}.png"
        fig.savefig(out / name, dpi=90, pil_kwargs={"compress_level": 1})
        names.append(name)
    return names
