"""The issue's "must reach" figures, checked on a real run of `companion reproduce-paper`."""

import json

import pytest

from companion.app.cli import main


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["reproduce-paper", "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_every_scenario_flown_with_every_law(results) -> None:
    out, recs = results
    laws = {r["law"] for r in recs}
    assert laws == {"lqr", "lqr-paper", "linear", "l1"}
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


def test_lqr_must_reach(results) -> None:
    _, recs = results
    for r in recs:
        assert r["max_abs_bank_deg"] <= r["bank_limit_deg"] + 1e-9
        if r["law"] != "lqr":
            continue
        if r["scenario"] == "S1":
            assert r["steady_max_abs_ys_m"] <= 0.02
        if r["scenario"] == "S3" and r["wind_m_s"] > 0:
            assert r["steady_max_abs_ys_m"] <= 0.5
        if r["scenario"] in ("S1", "S3"):
            assert r["settle_time_s"] is not None and r["settle_time_s"] <= 20
            assert r["overshoot_m"] <= 1.0


def test_lqr_paper_must_reach(results) -> None:
    _, recs = results
    paper = [r for r in recs if r["law"] == "lqr-paper"]
    s3 = [r for r in paper if r["scenario"] == "S3" and r["wind_m_s"] > 0]
    assert s3 and all(3.0 <= r["steady_mean_ys_m"] <= 7.0 for r in s3)
    assert all(r["steady_max_abs_ys_m"] <= 0.2 for r in paper if r["scenario"] == "S1")
