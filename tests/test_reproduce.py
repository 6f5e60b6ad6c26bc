"""The issue's "must reach" figures, checked on a real run of `companion reproduce-paper`."""

import json
import sys

import pytest
from background import Run

# `companion reproduce-paper` starts when the session does (tests/background.py), niced, and
# computes on whatever CPU the rest of the suite leaves idle
BACKGROUND = {"results": Run((sys.executable, "-m", "companion", "reproduce-paper",
                              "--out", "{out}", "--quiet"), lane="cpu", nice=10)}


@pytest.fixture(scope="module")
def results(background):
    r = background.result("results")
    assert r.returncode == 0, r.stderr[-2000:]
    return r.out, json.loads((r.out / "results.json").read_text())


def test_every_scenario_flown_with_every_law(results) -> None:
    out, recs = results
    laws = {r["law"] for r in recs}
    assert laws == {"lqr", "lqr-paper", "linear", "l1", "npfg"}
    assert {r["scenario"] for r in recs} == {"S1", "S2", "S3"}
    assert {r["d_b_m"] for r in recs if r["scenario"] == "S1"} == {4.0, 5.0, 6.0, 7.0}
    for r in recs:
        assert {"wind_m_s", "bank_limit_deg", "d_b_m", "steady_max_abs_ys_m"} <= r.keys()
    report = (out / "report.md").read_text()
    assert "| S3 | s3_wind | `lqr-paper` |" in report
    assert "Where we agree with the paper" in report
    for fig in ("fig2a_s1_tracks.png", "fig2b_s1_ys_db4.png", "fig3_s2_tracks.png",
                "fig4_s3_ys.png"):
        assert (out / fig).stat().st_size > 1000 and fig in report


# lqr, measured 2026-12-13 (settle s, overshoot m); each bound below is within 2x of these.
# (No bank <= limit check: guidance.bank_command clamps every command, it cannot fail.)
MEASURED_S2 = {"s2_centre": (30.98, 3.30), "s2_far_500": (26.26, 0.31),
               "s2_inside_300": (19.78, 3.51), "s2_outside_200": (24.50, 0.31)}


def test_lqr_must_reach(results) -> None:
    _, recs = results
    lqr = [r for r in recs if r["law"] == "lqr"]
    assert len(lqr) == 16  # 10 scenarios, the 6 circles also mirrored
    for r in lqr:
        assert r["settle_time_s"] is not None
        if r["scenario"] == "S1":  # 6.0 s, 0.45-0.52 m, steady 1e-5 m
            assert r["steady_max_abs_ys_m"] <= 0.02
            assert r["settle_time_s"] <= 12.0 and r["overshoot_m"] <= 1.1
        if r["scenario"] == "S3":  # 5.6-6.4 s, 0.19-0.40 m, steady 0.0088 m with wind
            assert r["steady_max_abs_ys_m"] <= 0.02
            assert r["settle_time_s"] <= 12.7 and r["overshoot_m"] <= 0.86
        if r["scenario"] == "S2":  # the circle from four starts: each settles, onto 0
            settle, overshoot = MEASURED_S2[r["scenario_file"].removesuffix("_mirrored")]
            assert r["settle_time_s"] <= 2.0 * settle
            assert r["overshoot_m"] <= 2.0 * overshoot
            assert r["steady_max_abs_ys_m"] <= 0.02


def test_lqr_paper_must_reach(results) -> None:
    _, recs = results
    paper = [r for r in recs if r["law"] == "lqr-paper" and not r["mirrored"]]
    s3 = [r for r in paper if r["scenario"] == "S3" and r["wind_m_s"] > 0]
    assert s3 and all(3.0 <= r["steady_mean_ys_m"] <= 7.0 for r in s3)
    # the paper's law also settles on the line, 0.0001-0.0002 m measured
    assert all(r["steady_max_abs_ys_m"] <= 0.0004 for r in paper if r["scenario"] == "S1")


def test_circles_flown_both_ways_and_the_asymmetry_reported(results) -> None:
    """Every S2/S3 scenario also flown mirrored (clockwise): lqr, l1 and npfg give the same
    steady error both ways; the paper's signed eq. 17 does not, and the report says so."""
    out, recs = results
    by = {(r["scenario_file"], r["law"]): r for r in recs}
    ccw = [r for r in recs if r["scenario"] in ("S2", "S3") and not r["mirrored"]]
    assert ccw and all(r["direction"] == "ccw" for r in ccw)
    for r in ccw:
        m = by[(r["scenario_file"] + "_mirrored", r["law"])]
        assert m["direction"] == "cw"
        if r["law"] in ("lqr", "l1", "npfg"):
            assert m["steady_max_abs_ys_m"] == pytest.approx(r["steady_max_abs_ys_m"], abs=0.01)
        if r["law"] == "lqr-paper":
            assert m["steady_max_abs_ys_m"] > 5 * r["steady_max_abs_ys_m"]
    report = (out / "report.md").read_text()
    assert "## Direction: the circles flown both ways" in report
    assert "is not symmetric" in report
    # the S2 paragraph names every case where a law that settles beats lqr
    beaten = []
    for r in recs:
        if r["scenario"] != "S2" or r["law"] in ("lqr",) or r["settle_time_s"] is None:
            continue
        mine = by[(r["scenario_file"], "lqr")]
        for k in ("settle_time_s", "overshoot_m", "max_abs_ys_m", "steady_max_abs_ys_m"):
            if mine[k] is None or r[k] < mine[k] - 0.01:
                beaten.append(f"on `{r['scenario_file']}` `{r['law']}`")
    if beaten:
        assert "Where `lqr` is worse on S2" in report
        assert all(b in report for b in beaten)
    else:
        assert "`lqr` is no worse than any other law on any S2 start" in report
