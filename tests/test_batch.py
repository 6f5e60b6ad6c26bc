"""A batch of runs equals the same runs flown one by one (companion.sim.simulate), to 1e-9,
on 100 seeded runs of every law with every disturbance model in play."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest
from conftest import ROOT

from companion.core.laws import LAW_NAMES
from companion.sim.batch import run_batch
from companion.sim.scenario import parse_scenario
from companion.sim.simulate import run_scenario

S3 = tomllib.loads((ROOT / "configs" / "scenarios" / "s3_wind.toml").read_text())
PATHS = (
    [{"type": "orbit", "centre_m": [0.0, 0.0], "radius_m": 600.0, "direction": "ccw"}],
    [{"type": "orbit", "centre_m": [0.0, 0.0], "radius_m": 250.0, "direction": "cw"}],
    [{"type": "line", "from_m": [0.0, 0.0], "to_m": [900.0, 0.0]},
     {"type": "line", "from_m": [900.0, 0.0], "to_m": [900.0, 900.0]},
     {"type": "orbit", "centre_m": [900.0, 1200.0], "radius_m": 300.0, "direction": "cw"}],
)


def _scenarios(law: str, n: int = 100, duration_s: float = 12.0):
    """n seeded runs of ``law``: random wind, start, path and disturbances (a mix per run)."""
    rng = np.random.default_rng(LAW_NAMES.index(law))
    out = []
    for i in range(n):
        r = copy.deepcopy(S3)
        r.update(duration_s=duration_s, seed=1000 * LAW_NAMES.index(law) + i)
        r["guidance"]["law"] = law
        r["path"] = PATHS[i % 3]
        r["wind"] = {"speed_m_s": float(rng.uniform(0, 10)),
                     "from_deg": float(rng.uniform(0, 360))}
        r["start"] = {"north_m": float(rng.uniform(550, 700)) if i % 3 == 0 else
                      float(rng.uniform(-80, 80)), "east_m": float(rng.uniform(-60, 60)),
                      "alt_m": 100.0, "heading_deg": float(rng.uniform(-180, 180))}
        r["vehicle"] = {"airspeed_m_s": float(rng.uniform(18, 28)), "roll_limit_deg": 45.0}
        mix = i % 6
        if mix == 0:
            r["turbulence"] = {"intensity": ["light", "moderate", "severe"][i % 3]}
        elif mix == 1:
            r["noise"] = {"gps_sigma_m": 0.3, "latency_s": 0.02 * (i % 7), "pos_sigma_m": 0.1,
                          "vel_sigma_m_s": 0.1, "airspeed_bias_m_s": 1.0}
            r["vehicle"]["roll_preset"] = ["arduplane", "px4"][i % 2]
        elif mix == 2:
            r["gust"] = {"amplitude_m_s": 5.0, "length_m": 60.0, "start_s": 5.0,
                         "from_deg": float(rng.uniform(0, 360))}
            r["vehicle"].update(roll_delay_s=0.05, roll_rate_limit_deg_s=60.0)
        elif mix == 3:
            r["wind"]["gust_sigma_m_s"] = 1.0
        elif mix == 4:
            r["turbulence"] = {"intensity": "moderate"}
            r["noise"] = {"gps_sigma_m": 0.5, "latency_s": 0.1}
            r["vehicle"].update(roll_noise_deg=0.3, roll_delay_s=0.04)
        out.append(parse_scenario(r, f"{law}-{i}"))
    return out


@pytest.mark.parametrize("law", LAW_NAMES)
def test_batch_equals_one_by_one(law):
    scs = _scenarios(law)
    batch = run_batch(scs, [s.law() for s in scs])
    worst = 0.0
    for i, sc in enumerate(scs):
        one = run_scenario(sc)
        assert np.array_equal(one.column("t_s"), batch.t_s)
        for got, want in ((batch.ys_m[:, i], one.column("ys_m")),
                          (np.degrees(batch.bank_rad[:, i]), one.column("bank_deg")),
                          (np.degrees(batch.bank_cmd_rad[:, i]), one.column("bank_cmd_deg"))):
            worst = max(worst, float(np.max(np.abs(got - want))))
        for k, v in one.metrics.items():
            b = batch.metrics[i][k]
            assert (b is None) == (v is None), k
            if isinstance(v, float):
                assert b == pytest.approx(v, abs=1e-9), k
    assert worst <= 1e-9


def test_fast_ops_agree_with_math():
    """The batch's sin, cos (one vectorised tan: companion.sim.fastops) and hypot agree with
    math's to a few units in the last place, on angles up to 1e4 rad and the exact points."""
    import math

    from companion.sim.fastops import FAST, sincos

    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-math.pi, math.pi, 50_000), rng.uniform(-1e4, 1e4, 50_000),
                        [0.0, math.pi, -math.pi, 0.5 * math.pi, -0.5 * math.pi, 1e-300]])
    s, c = sincos(x)
    want_s = np.array([math.sin(v) for v in x])
    want_c = np.array([math.cos(v) for v in x])
    assert np.max(np.abs(s - want_s)) <= 4.5e-16
    assert np.max(np.abs(c - want_c)) <= 4.5e-16
    assert np.array_equal(FAST.sin(x), s) and np.array_equal(FAST.cos(x), c)
    assert FAST.sin(0.3) == math.sin(0.3) and FAST.cos(0.3) == math.cos(0.3)
    a, b = rng.uniform(-800, 800, (2, 50_000))
    want = np.array([math.hypot(p, q) for p, q in zip(a, b, strict=True)])
    assert np.max(np.abs(FAST.hypot(a, b) / want - 1.0)) <= 4.5e-16
