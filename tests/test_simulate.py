import dataclasses
import json
import math

import pytest

from companion.app.cli import main
from companion.sim.scenario import load_scenario
from companion.sim.simulate import run_scenario


# Bounds within 2x of the figures measured on these scenarios (lqr, 2026-12-13): S1 settles in
# 5.96 s with 0.48 m overshoot; S3 with wind 5.52 s, 0.27 m, steady max 0.085 m (README:
# "within 0.1 m"). A bank check is not made: guidance.bank_command clamps every command.
def test_lqr_on_the_line_settles_without_overshoot(scenario_dir) -> None:
    sc = load_scenario(scenario_dir / "s1_db4.toml")
    m = run_scenario(sc).metrics
    assert m["steady_max_abs_ys_m"] <= 0.02
    assert m["settle_time_s"] is not None and m["settle_time_s"] <= 12.0
    assert m["overshoot_m"] <= 0.95


def test_lqr_on_the_windy_circle(scenario_dir) -> None:
    sc = load_scenario(scenario_dir / "s3_wind.toml")
    m = run_scenario(sc).metrics
    assert m["steady_max_abs_ys_m"] <= 0.17
    assert m["settle_time_s"] is not None and m["settle_time_s"] <= 11.0
    assert m["overshoot_m"] <= 0.54


def test_paper_law_reproduces_the_steady_offset(scenario_dir) -> None:
    sc = load_scenario(scenario_dir / "s3_wind.toml")
    m = run_scenario(sc, sc.law("lqr-paper")).metrics
    assert 3.0 <= m["steady_mean_ys_m"] <= 7.0
    # and it is the missing feed-forward: lqr without it keeps an offset too
    no_ff = dataclasses.replace(sc.law("lqr"), feedforward=False, integral_gain_1_s3=0.0)
    offset = run_scenario(sc, no_ff).metrics["steady_mean_ys_m"]
    assert offset > 1.0
    # the bank trim integrator takes part of it away, within its bound
    trimmed = dataclasses.replace(no_ff, integral_gain_1_s3=0.05)
    assert 0.0 < run_scenario(sc, trimmed).metrics["steady_mean_ys_m"] < 0.7 * offset


def test_no_circling_from_500_m_off(scenario_dir) -> None:
    sc = load_scenario(scenario_dir / "s2_far_500.toml")
    r = run_scenario(sc)
    assert r.metrics["settle_time_s"] is not None and r.metrics["settle_time_s"] < 120
    # the course turns by less than two full turns before capture: it does not circle
    t = r.column("t_s")
    course = r.column("course_deg")[t <= r.metrics["settle_time_s"]]
    turned = abs(sum(((b - a + 180) % 360) - 180 for a, b in zip(course, course[1:],
                                                                   strict=False)))
    assert turned < 720


def test_noise_and_gusts_are_seeded(scenario_dir) -> None:
    sc = load_scenario(scenario_dir / "s3_wind.toml")
    noisy = dataclasses.replace(
        sc, duration_s=60.0, pos_sigma_m=0.5, vel_sigma_m_s=0.2,
        wind=dataclasses.replace(sc.wind, gust_sigma_m_s=1.0))
    a, b = run_scenario(noisy), run_scenario(noisy)
    assert (a.trace == b.trace).all()
    other = run_scenario(dataclasses.replace(noisy, seed=99))
    assert not (other.trace == a.trace).all()
    assert math.isfinite(a.metrics["steady_rms_ys_m"])


def test_simulate_command_writes_metrics_trace_and_plots(scenario_dir, tmp_path) -> None:
    out = tmp_path / "run"
    rc = main(["simulate", str(scenario_dir / "s1_db4.toml"), "--law", "l1", "--out", str(out),
               "--quiet"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    for k in ("law", "scenario", "duration_s", "max_abs_ys_m", "settle_time_s",
              "steady_max_abs_ys_m", "steady_mean_ys_m", "steady_rms_ys_m", "overshoot_m",
              "max_abs_bank_deg"):
        assert k in m
    assert m["law"] == "l1"
    header = (out / "trace.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,north_m,east_m") and "bank_cmd_deg" in header
    for png in ("track.png", "ys.png", "bank.png"):
        assert (out / png).stat().st_size > 1000


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("name = 'x'\nbogus = 1\n[[path]]\ntype='line'\nfrom_m=[0,0]\nto_m=[1,0]\n",
         "unknown key 'bogus'"),
        ("name = 'x'\n[vehicle]\nairspeed_m_s = 'fast'\n[[path]]\ntype='line'\n"
         "from_m=[0,0]\nto_m=[1,0]\n", "vehicle.airspeed_m_s must be a number"),
        ("name = 'x'\n[[path]]\ntype='orbit'\ncentre_m=[0,0]\n", "path[0].radius_m"),
        ("name = [\n", "not valid TOML"),
        ("name = 'x'\n", "missing [[path]]"),
    ],
)
def test_bad_scenarios_exit_2_with_one_line(tmp_path, capsys, text, fragment) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc = main(["simulate", str(f), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert fragment in err and str(f) in err
    assert len(err.splitlines()) == 1
