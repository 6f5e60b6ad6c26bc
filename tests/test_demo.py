"""`companion demo` as the README runs it (shorter output dir), checked on its own outputs."""

import json
import sys
from collections import Counter

import pytest
from background import Run
from pymavlink import mavutil

DEMO = (sys.executable, "-m", "companion", "demo", "--out", "{out}", "--quiet",
        "--speedup", "5")
# the mismatched-keys flight: the mock signs with another key (no such CLI option)
MISMATCH = ("import asyncio, sys; from companion.app.demo import run_demo; "
            "asyncio.run(run_demo(sys.argv[1], speedup=5, duration_s=15, "
            "passphrase='open sesame', mock_passphrase='close sesame', quiet=True))")
# The flights start when the session does (tests/background.py), in two lanes side by side,
# and fly while the rest of the suite runs; each test below waits for its own. At 5x (not
# 10x): the setpoint rate is a figure of the companion, not of the machine's load (at load 10
# on 2 cores, measured 20.4 and 22.0 Hz at 10x, 24.6 and 23.4 Hz at 5x); the overlap hides
# the longer flights.
BACKGROUND = {
    "demo": Run(DEMO, lane="demo"),
    "faults_demo": Run((*DEMO, "--duration", "260", "--faults", "0.2"), lane="demo-2"),
    "signed_demo": Run((*DEMO, "--duration", "40", "--signing-passphrase", "open sesame"),
                       lane="demo-2"),
    "mismatched_demo": Run((sys.executable, "-c", MISMATCH, "{out}"), lane="demo-2"),
}


def _flown(background, name: str) -> dict:
    r = background.result(name)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((r.out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def demo(background):
    return background.result("demo").out, _flown(background, "demo")


@pytest.fixture
def faults_demo(background):
    return _flown(background, "faults_demo")


@pytest.fixture
def signed_demo(background):
    return _flown(background, "signed_demo")


@pytest.fixture
def mismatched_demo(background):
    return _flown(background, "mismatched_demo")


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


def test_demo_through_20_percent_loss_duplication_and_reordering(faults_demo) -> None:
    m = faults_demo
    assert m["segments"][-1]["steady_max_abs_ys_m"] <= 2.0
    assert m["setpoints_outside_guided"] == 0
    assert m["link"]["proxy_to_companion"]["dropped"] > 100
    assert m["link"]["proxy_to_companion"]["reordered"] > 100


def test_demo_with_signing_and_with_mismatched_keys(signed_demo, mismatched_demo) -> None:
    ok = signed_demo
    assert ok["autopilot_found"] and ok["link"]["forged_frames"] == 0
    assert ok["setpoints_outside_guided"] == 0 and ok["setpoint_rate_hz"] > 20
    bad = mismatched_demo
    assert not bad["autopilot_found"] and bad["link"]["forged_frames"] > 0
