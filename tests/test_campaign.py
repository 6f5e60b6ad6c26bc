"""`companion campaign`: the spec format, the grid, the tables and the reversal count."""

import csv
import json
import math
import sys

import numpy as np
import pytest
from background import Run
from conftest import ROOT

from companion.app import campaign
from companion.app.cli import main
from companion.core.errors import InputError

SMOKE = ROOT / "configs" / "campaigns" / "smoke.toml"


# the smoke campaign starts when the session does (tests/background.py), niced, and computes
# on whatever CPU the rest of the suite leaves idle
BACKGROUND = {"smoke": Run((sys.executable, "-m", "companion", "campaign", str(SMOKE),
                            "--out", "{out}", "--quiet", "--jobs", "2"), lane="cpu", nice=10)}


@pytest.fixture(scope="module")
def smoke(background):
    r = background.result("smoke")
    assert r.returncode == 0, r.stderr[-2000:]
    return r.out


def test_smoke_tables_and_figures(smoke) -> None:
    rows = json.loads((smoke / "runs.json").read_text())
    spec = campaign.load_spec(SMOKE)
    # 2 laws x 2 winds x (2 orbit directions + 1 line + 1 mission)
    assert len(rows) == 16 == len(campaign.expand(spec))
    with (smoke / "runs.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 16
    summary = json.loads((smoke / "summary.json").read_text())
    assert {(s["family"], s["law"]) for s in summary} == {
        (f, law) for f in ("orbit-outside", "line", "mission-turns") for law in ("lqr", "l1")}
    for s in summary:
        mine = [r for r in rows if r["family"] == s["family"] and r["law"] == s["law"]]
        ys = [r["max_abs_ys_after_capture_m"] for r in mine]
        assert s["worst_max_abs_ys_after_capture_m"] == max(ys)
        assert s["median_max_abs_ys_after_capture_m"] == pytest.approx(float(np.median(ys)))
        assert s["never_settled"] == sum(r["settle_time_s"] is None for r in mine)
    md = (smoke / "summary.md").read_text()
    for fam in ("orbit-outside", "line", "mission-turns"):
        assert (smoke / f"fig_{fam}.png").stat().st_size > 1000
        assert f"## {fam}" in md


def test_orbit_starts_follow_the_spec(smoke) -> None:
    """The start is where the spec puts it: 30 m outside, so the first |ys| is 30 m (the
    recorded max |ys| is at least that, and the run is flown on the tangent, so not much
    more)."""
    rows = json.loads((smoke / "runs.json").read_text())
    for r in rows:
        if r["family"] == "orbit-outside":
            assert 30.0 <= r["max_abs_ys_m"] <= 45.0


def test_bank_reversals_closed_form() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    limit = 35.0
    # +limit until 5 s, a ramp to -limit over 2 s (a full swing), hold, then a slow ramp back
    # over 6 s (not one), then a jump to +limit and straight back within 1 s (one more).
    b = np.full_like(t, limit)
    b[(t >= 5) & (t < 7)] = limit - 2 * limit * (t[(t >= 5) & (t < 7)] - 5) / 2
    b[(t >= 7) & (t < 10)] = -limit
    slow = (t >= 10) & (t < 16)
    b[slow] = -limit + 2 * limit * (t[slow] - 10) / 6
    b[(t >= 16) & (t < 17)] = limit
    b[t >= 17] = -limit
    assert campaign.bank_reversals(t, b, limit) == 2
    assert campaign.bank_reversals(t, np.zeros_like(t), limit) == 0


def test_orbit_start_fraction_of_radius() -> None:
    path, start = campaign._orbit({"radius_m": 300.0, "start_offset_m": "-0.8R",
                                   "direction": "cw", "wrong_way": True}, "x")
    assert start["east_m"] == pytest.approx(60.0)
    assert start["heading_deg"] == 0.0  # CW on the east side flies south; wrong way: north
    assert path[0]["direction"] == "cw"


def test_mission_turn_geometry() -> None:
    path, _ = campaign._mission({"shape": "turn", "turn_side": "left", "turn_deg": 135.0,
                                 "airspeed_m_s": 20.0, "wind_m_s": 0.0,
                                 "wind_from_deg": 0.0}, "x", 35.0)
    a, b = path
    c1 = math.atan2(a["to_m"][1] - a["from_m"][1], a["to_m"][0] - a["from_m"][0])
    c2 = math.atan2(b["to_m"][1] - b["from_m"][1], b["to_m"][0] - b["from_m"][0])
    assert math.degrees(c2 - c1) == pytest.approx(-135.0)


@pytest.mark.parametrize("text, word", [
    ('name = "x"\n', "family"),
    ('[[family]]\nname = "a"\npath = "spiral"\n', "path"),
    ('[[family]]\nname = "a"\npath = "line"\n[family.axes]\nradius_m = [1.0]\n', "radius_m"),
    ('[[family]]\nname = "a"\npath = "line"\n[family.axes]\noffset_m = 3.0\n', "list"),
    ('laws = ["lqr", "pid"]\n[[family]]\nname = "a"\npath = "line"\n', "pid"),
])
def test_bad_specs_one_line_exit_2(tmp_path, capsys, text, word) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    with pytest.raises(InputError, match=word):
        campaign.load_spec(spec)
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_outside_the_paper_spec_is_the_issues_grid() -> None:
    spec = campaign.load_spec(ROOT / "configs" / "campaigns" / "outside-the-paper.toml")
    runs = campaign.expand(spec)
    laws = len(spec.laws)
    winds = 1 + 2 * 2  # calm once, 6 and 12 m/s from two directions
    cases = {"orbit-outside": 3 * 2, "orbit-wrong-way": 3 * 2, "orbit-inside": 3 * 2 * 2,
             "line": 3 * 4, "mission-turns": 3 * 2, "mission-short-leg": 2,
             "mission-into-cw-orbit": 2}
    for fam, n in cases.items():
        assert sum(r["family"] == fam for r in runs) == n * winds * 2 * laws
    assert {r["airspeed_m_s"] for r in runs} == {18.0, 26.0}
    assert {r["radius_m"] for r in runs if r["path"] == "orbit"} == {150.0, 300.0, 800.0}
    for r in runs:  # every run builds
        campaign.scenario_raw(r, spec)
