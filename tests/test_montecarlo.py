"""Monte Carlo campaigns: random axes, fixed tasks (same table whatever the workers), resume,
and a Dask cluster on 127.0.0.1 (skipped without the .[campaign] extra)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal

import numpy as np
import pytest

from companion.app import campaign
from companion.app.cli import main

SPEC = """
name = "mc-small"
duration_s = 20.0
laws = ["lqr", "l1"]
samples = {samples}
seed = {seed}
batch_size = 3

[base]
rates = {{ integration_hz = 50.0, telemetry_hz = 10.0 }}
guidance = {{ bank_limit_deg = 35.0, rate_hz = 25.0 }}

[axes]
airspeed_m_s = [22.0]
wind_m_s = {{ dist = "uniform", lo = 0.0, hi = 8.0 }}
wind_from_deg = {{ dist = "uniform", lo = 0.0, hi = 360.0 }}
turbulence = {{ dist = "choice", values = ["light", "moderate"] }}
gps_sigma_m = {{ dist = "normal", mean = 0.3, sd = 0.1, lo = 0.0 }}
latency_s = {{ dist = "loguniform", lo = 0.02, hi = 0.2 }}

[[family]]
name = "s3"
path = "orbit"
[family.axes]
radius_m = [300.0]
direction = ["ccw"]
start_offset_m = [30.0]
"""


def _spec(tmp_path, samples=6, seed=1, name="spec.toml"):
    p = tmp_path / name
    p.write_text(SPEC.format(samples=samples, seed=seed))
    return p


def _table(out):
    return (out / "runs.csv").read_bytes()


def test_random_axes_follow_their_distributions(tmp_path):
    """4000 draws: uniform mean/variance (lo+hi)/2, (hi-lo)^2/12; log-uniform's log is
    uniform; the clipped normal never below lo; choice hits both values; each law flies the
    same draws (paired), and the same spec gives the same draws."""
    spec = campaign.load_spec(_spec(tmp_path, samples=4000))
    runs = campaign.expand(spec)
    assert len(runs) == 8000
    lqr = [r for r in runs if r["law"] == "lqr"]
    l1 = [r for r in runs if r["law"] == "l1"]
    keys = ("wind_m_s", "wind_from_deg", "turbulence", "gps_sigma_m", "latency_s", "seed")
    assert [[r[k] for k in keys] for r in lqr] == [[r[k] for k in keys] for r in l1]
    w = np.array([r["wind_m_s"] for r in lqr])
    assert w.min() >= 0.0 and w.max() <= 8.0
    assert w.mean() == pytest.approx(4.0, abs=3 * 8.0 / math.sqrt(12 * 4000))
    assert w.var() == pytest.approx(64.0 / 12.0, rel=0.05)
    lat = np.log(np.array([r["latency_s"] for r in lqr]))
    assert lat.mean() == pytest.approx(0.5 * (math.log(0.02) + math.log(0.2)), abs=0.03)
    assert lat.var() == pytest.approx((math.log(0.2) - math.log(0.02)) ** 2 / 12, rel=0.05)
    g = np.array([r["gps_sigma_m"] for r in lqr])
    assert g.min() >= 0.0 and g.mean() == pytest.approx(0.3, abs=0.01)
    assert {r["turbulence"] for r in lqr} == {"light", "moderate"}
    assert len({r["seed"] for r in lqr}) == 4000
    assert campaign.expand(campaign.load_spec(_spec(tmp_path, samples=4000))) == runs


@pytest.mark.parametrize("text, word", [
    ('wind_m_s = { dist = "gamma", lo = 0.0 }', "dist"),
    ('wind_m_s = { dist = "uniform", lo = 3.0, hi = 1.0 }', "hi"),
    ('wind_m_s = { dist = "loguniform", lo = 0.0, hi = 1.0 }', "lo > 0"),
    ('wind_m_s = { dist = "normal", mean = 1.0 }', "takes"),
])
def test_bad_random_axis_one_line_exit_2(tmp_path, capsys, text, word):
    p = tmp_path / "bad.toml"
    p.write_text(SPEC.format(samples=2, seed=0).replace(
        'wind_m_s = { dist = "uniform", lo = 0.0, hi = 8.0 }', text))
    assert main(["campaign", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_same_table_whatever_the_workers_and_resumed(tmp_path):
    """jobs 1 and 2 write the same runs.csv byte for byte; a campaign whose runs.csv and two
    parts are gone resumes: it flies only those two tasks (the others untouched) and writes
    the same table again."""
    spec = _spec(tmp_path)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["campaign", str(spec), "--out", str(a), "--quiet", "--jobs", "1",
                 "--no-plots"]) == 0
    assert main(["campaign", str(spec), "--out", str(b), "--quiet", "--jobs", "2",
                 "--no-plots"]) == 0
    assert _table(a) == _table(b)
    rows = list(csv.DictReader(_table(a).decode().splitlines()))
    assert len(rows) == 12
    parts = sorted((a / "parts").glob("task-*.json"))
    assert len(parts) == 4  # 6 draws x 2 laws in tasks of 3
    table = _table(a)
    (a / "runs.csv").unlink()
    parts[1].unlink()
    parts[3].unlink()
    kept = {p: os.stat(p).st_mtime_ns for p in (parts[0], parts[2])}
    assert main(["campaign", str(spec), "--out", str(a), "--quiet", "--jobs", "2",
                 "--no-plots"]) == 0
    assert _table(a) == table
    assert {p: os.stat(p).st_mtime_ns for p in kept} == kept
    stats = json.loads((a / "stats.json").read_text())
    assert {s["law"] for s in stats} == {"lqr", "l1"}
    lqr = [float(r["steady_max_abs_ys_m"]) for r in rows if r["law"] == "lqr"]
    s = next(s for s in stats if s["law"] == "lqr")["steady_max_abs_ys_m"]
    assert s["max"] == max(lqr) and s["p50"] == sorted(lqr)[2]  # inverted CDF of 6


def test_another_campaign_in_the_same_dir_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["campaign", str(_spec(tmp_path, samples=2)), "--out", str(out), "--quiet",
                 "--no-plots", "--jobs", "1"]) == 0
    other = _spec(tmp_path, samples=2, seed=9, name="other.toml")
    assert main(["campaign", str(other), "--out", str(out), "--quiet", "--no-plots"]) == 2
    assert "another campaign" in capsys.readouterr().err


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed", reason="the .[campaign] extra (Dask)")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", scheduler_port=0, dashboard_address=None,
                                  worker_dashboard_address=None) as c:
        yield c


def test_dask_cluster_gives_the_local_table(tmp_path, cluster):
    spec = _spec(tmp_path)
    loc, dsk = tmp_path / "local", tmp_path / "dask"
    assert main(["campaign", str(spec), "--out", str(loc), "--quiet", "--no-plots"]) == 0
    assert main(["campaign", str(spec), "--out", str(dsk), "--quiet", "--no-plots",
                 "--scheduler", cluster.scheduler_address]) == 0
    assert _table(loc) == _table(dsk)


def test_dask_worker_killed_mid_campaign_still_completes(tmp_path, cluster):
    """After the first task arrives one worker process is killed (SIGKILL): Dask reschedules
    its tasks and the campaign ends with the same table as the local run."""
    from distributed import Client

    spec = _spec(tmp_path, samples=9)
    loc, dsk = tmp_path / "local", tmp_path / "dask"
    assert main(["campaign", str(spec), "--out", str(loc), "--quiet", "--no-plots"]) == 0
    with Client(cluster.scheduler_address) as client:
        pids = client.run(os.getpid)
    killed = []

    def kill_one(done, total):
        if not killed and done < total:
            pid = sorted(pids.values())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    campaign.campaign_command(str(spec), str(dsk), plots=False, progress=False,
                              scheduler=cluster.scheduler_address, on_task=kill_one)
    assert killed
    assert _table(loc) == _table(dsk)
