"""`companion demo` as the README runs it (shorter output dir), checked on its own outputs."""

import json
import subprocess
import sys
from collections import Counter

import pytest
from conftest import ROOT
from pymavlink import mavutil


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    r = subprocess.run([sys.executable, "-m", "companion", "demo", "--out", str(out),
                        "--speedup", "10", "--quiet"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return out, json.loads((out / "metrics.json").read_text())


def test_demo_must_reach(demo) -> None:
    _, m = demo
    orbit = m["segments"][-1]
    # README: "steady cross-track error on the orbit about 0.1 m" (0.092 m measured at load 7)
    assert orbit["steady_max_abs_ys_m"] <= 0.2
    assert m["steady_max_abs_ys_m"] <= 0.2  # the steady window (last half) is on the orbit
    assert m["setpoint_rate_hz"] >= 20.0
    assert m["setpoints_outside_guided"] == 0
    for k in ("law", "scenario", "duration_s", "max_abs_ys_m", "settle_time_s",
              "steady_mean_ys_m", "steady_rms_ys_m", "overshoot_m", "max_abs_bank_deg"):
        assert k in m


def test_demo_tlog_opens_with_pymavlink_and_holds_both_directions(demo) -> None:
    out, _ = demo
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    counts: Counter[str] = Counter()
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] += 1
    assert counts["SET_ATTITUDE_TARGET"] > 5000
    assert counts["GLOBAL_POSITION_INT"] > 5000 and counts["HEARTBEAT"] > 300
    for png in ("track.png", "ys.png", "bank.png"):
        assert (out / png).stat().st_size > 1000


def test_demo_tlog_replays_to_the_demos_own_metrics(demo) -> None:
    from companion.app.replay import replay

    out, m = demo
    r = replay(str(out / "flight.tlog"), progress=False)
    rm = r.metrics
    assert rm["path_source"] == "log mission"
    for k in ("steady_max_abs_ys_m", "steady_mean_ys_m", "steady_rms_ys_m", "overshoot_m"):
        assert rm[k] == pytest.approx(m[k], abs=0.1), k
    # the demo measures from its first commanded fix; the replay's max covers AUTO too (the
    # mock's own L1 turns toward the leg for the second before GUIDED): compare over GUIDED
    import numpy as np

    guided = r.rows["mode"] == "GUIDED"
    assert float(np.max(np.abs(r.rows["ys_m"][guided]))) == pytest.approx(m["max_abs_ys_m"],
                                                                          abs=0.1)


def test_demo_through_20_percent_loss_duplication_and_reordering(tmp_path) -> None:
    out = tmp_path / "faults"
    r = subprocess.run([sys.executable, "-m", "companion", "demo", "--out", str(out),
                        "--speedup", "10", "--duration", "260", "--faults", "0.2", "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["segments"][-1]["steady_max_abs_ys_m"] <= 2.0
    assert m["setpoints_outside_guided"] == 0
    assert m["link"]["proxy_to_companion"]["dropped"] > 100
    assert m["link"]["proxy_to_companion"]["reordered"] > 100


def test_demo_with_signing_and_with_mismatched_keys(tmp_path) -> None:
    import asyncio

    from companion.app.demo import run_demo

    ok = asyncio.run(run_demo(str(tmp_path / "signed"), speedup=10, duration_s=40,
                              passphrase="open sesame", quiet=True))
    assert ok["autopilot_found"] and ok["link"]["forged_frames"] == 0
    assert ok["setpoints_outside_guided"] == 0 and ok["setpoint_rate_hz"] > 20
    bad = asyncio.run(run_demo(str(tmp_path / "mismatch"), speedup=10, duration_s=15,
                               passphrase="open sesame", mock_passphrase="close sesame",
                               quiet=True))
    assert not bad["autopilot_found"] and bad["link"]["forged_frames"] > 0
