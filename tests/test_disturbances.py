"""Disturbance models against their own definitions (closed forms of MIL-F-8785C, not the
code's output)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.sim.disturbances import (
    DRYDEN_STATES,
    DrydenParams,
    dryden_coeffs,
    dryden_gust,
    dryden_params,
    dryden_step,
    gauss_markov_coeffs,
    one_minus_cosine,
)


def _fly(params: DrydenParams, airspeed: float, dt: float, steps: int, runs: int, seed: int):
    """u, v, w histories (steps, runs) of ``runs`` independent seeded stationary runs."""
    rng = np.random.default_rng(seed)
    c = dryden_coeffs(params, airspeed, dt)
    x = tuple(rng.standard_normal((DRYDEN_STATES, runs)))  # stationary start
    out = np.empty((3, steps, runs))
    for k in range(steps):
        out[:, k] = dryden_gust(c, x)
        x = dryden_step(c, x, tuple(rng.standard_normal((DRYDEN_STATES, runs))))
    return out


def _autocov(x: np.ndarray, lag: int) -> float:
    """Sample autocovariance at ``lag`` over time (axis 0), pooled over runs (known mean 0)."""
    return float(np.mean(x[: x.shape[0] - lag] * x[lag:])) if lag else float(np.mean(x * x))


@pytest.mark.parametrize("dt", [0.02, 0.5])
def test_dryden_variance_and_autocorrelation_match_the_mil_spec_forms(dt):
    """R_u = s^2 exp(-tau V/L), R_v = s^2 (1 - tau V/(2L)) exp(-tau V/L) (MIL-F-8785C): the
    pooled sample statistics of 400 seeded runs, each 40 correlation times long, within 10% of
    the closed form at lags up to 1.5 T (where R >= 0.2 s^2). Exact discretisation: the same at
    a 0.02 s and a 0.5 s step."""
    params = DrydenParams(2.0, 1.5, 1.0, 250.0, 125.0, 60.0)
    v_air = 25.0
    t_u = params.length_u_m / v_air  # 10 s; the longest correlation time
    steps = int(40 * t_u / dt)
    u, v, w = _fly(params, v_air, dt, steps, 400, seed=7)
    worst = 0.0
    for x, sigma, length, first in ((u, 2.0, 250.0, True), (v, 1.5, 125.0, False),
                                    (w, 1.0, 60.0, False)):
        t = length / v_air
        for frac in (0.0, 0.25, 0.5, 1.0, 1.5):
            lag = int(round(frac * t / dt))
            tau = lag * dt
            r = math.exp(-tau / t) * (1.0 if first else 1.0 - tau / (2.0 * t))
            if r < 0.2:
                continue
            got = _autocov(x, lag)
            want = sigma**2 * r
            worst = max(worst, abs(got / want - 1.0))
            assert got == pytest.approx(want, rel=0.10), (sigma, length, frac)
    print(f"dt {dt}: worst relative error {worst:.3f}")


def test_dryden_spectrum_matches_the_mil_spec_form():
    """The lateral spectrum of MIL-F-8785C, Phi_v(Omega) = s^2 (L/pi)(1 + 3 (L Omega)^2) /
    (1 + (L Omega)^2)^2, one-sided in Omega (rad/m; it integrates to s^2 over [0, inf)), is
    Phi_v(Omega)/V per rad/s and 2 pi Phi_v(Omega)/V per Hz at Omega = 2 pi f / V. Against
    scipy's Welch estimate (one-sided, per Hz), within 10% between 0.05 and 1 rad/s."""
    signal = pytest.importorskip("scipy.signal")
    params = DrydenParams(0.0, 1.0, 0.0, 100.0, 100.0, 50.0)
    v_air, dt = 20.0, 0.1
    _, v, _ = _fly(params, v_air, dt, 20000, 64, seed=11)
    f_hz, p = signal.welch(v.T, fs=1.0 / dt, nperseg=2048, axis=-1)
    p = p.mean(axis=0)  # one-sided PSD, (m/s)^2 per Hz
    omega = 2.0 * math.pi * f_hz
    lw = params.length_v_m * omega / v_air
    phi = (params.length_v_m / (math.pi * v_air)) * (1 + 3 * lw**2) / (1 + lw**2) ** 2
    want_per_hz = 2.0 * math.pi * phi
    band = (omega > 0.05) & (omega < 1.0)
    ratio = p[band] / want_per_hz[band]
    assert np.mean(ratio) == pytest.approx(1.0, rel=0.10)
    assert np.all(np.abs(ratio - 1.0) < 0.25)


def test_dryden_low_altitude_at_1000_ft_is_the_plain_form():
    """At 1000 ft 0.177 + 0.000823 h = 1 exactly: sigma_u = sigma_v = sigma_w = 0.1 W20 and
    L_u = L_v = L_w = h (MIL-F-8785C), light W20 = 15 kt."""
    p = dryden_params(1000.0 * 0.3048, "light")
    sigma = 0.1 * 15.0 * 1852.0 / 3600.0
    for s in (p.sigma_u_m_s, p.sigma_v_m_s, p.sigma_w_m_s):
        assert s == pytest.approx(sigma, rel=1e-4)
    for length in (p.length_u_m, p.length_v_m, p.length_w_m):
        assert length == pytest.approx(304.8, rel=1e-9)
    # above 2000 ft the chart's values and 1750 ft scale lengths (severe at 3750 ft: 16 ft/s)
    hi = dryden_params(3750.0 * 0.3048, "severe")
    assert hi.sigma_v_m_s == pytest.approx(16.0 * 0.3048)
    assert hi.length_w_m == pytest.approx(1750.0 * 0.3048)
    # the 1000-2000 ft blend is continuous at both ends
    lo_edge = dryden_params(1000.0 * 0.3048 + 1e-6, "moderate")
    assert lo_edge.sigma_u_m_s == pytest.approx(dryden_params(304.8, "moderate").sigma_u_m_s)
    with pytest.raises(ValueError):
        dryden_params(100.0, "extreme")
    assert dryden_params(100.0, "none").sigma_v_m_s == 0.0


def test_one_minus_cosine_gust_shape():
    """Zero at 0 and 2 d_m, peak v_m at d_m, area v_m d_m (integral of (v/2)(1 - cos))."""
    x = np.linspace(-10.0, 110.0, 120001)
    g = one_minus_cosine(x, 4.0, 50.0)
    assert g[np.searchsorted(x, 50.0)] == pytest.approx(4.0)
    assert float(one_minus_cosine(0.0, 4.0, 50.0)) == 0.0
    assert float(one_minus_cosine(100.0, 4.0, 50.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(one_minus_cosine(-1.0, 4.0, 50.0)) == 0.0
    assert np.trapezoid(g, x) == pytest.approx(4.0 * 50.0, rel=1e-6)


def test_gauss_markov_variance_and_correlation():
    """x+ = a x + b n: stationary variance sigma^2 and lag-k correlation exp(-k dt/tau)."""
    a, b = gauss_markov_coeffs(0.3, 2.0, 0.1)
    rng = np.random.default_rng(3)
    x = 0.3 * rng.standard_normal(2000)
    hist = np.empty((4000, 2000))
    for k in range(4000):
        hist[k] = x
        x = a * x + b * rng.standard_normal(2000)
    assert np.mean(hist * hist) == pytest.approx(0.09, rel=0.02)
    lag = 20  # 2 s = tau
    assert np.mean(hist[:-lag] * hist[lag:]) / 0.09 == pytest.approx(math.exp(-1.0), rel=0.03)
    a0, b0 = gauss_markov_coeffs(0.3, 0.0, 0.1)
    assert float(a0) == 0.0 and float(b0) == pytest.approx(0.3)


# --- in the simulator ---------------------------------------------------------------------

def _s3(duration_s: float = 300.0, seed: int = 3, **sections):
    import copy
    import tomllib

    from conftest import ROOT

    from companion.sim.scenario import parse_scenario

    raw = tomllib.loads((ROOT / "configs" / "scenarios" / "s3_wind.toml").read_text())
    raw = copy.deepcopy(raw)
    raw["duration_s"], raw["seed"] = duration_s, seed
    for name, table in sections.items():
        raw.setdefault(name, {}).update(table)
    return parse_scenario(raw, "test")


def test_roll_rate_limit_is_a_ramp():
    """tau 1 ms and a 70 deg/s limit: a 40 deg step is the ramp min(70 t, 40) deg (to the
    lag's e^-10 of a step at the corner)."""
    from companion.sim.dynamics import AirframeParams, Controls, WindParams, start_state, step

    p = AirframeParams(roll_tau_s=0.001, roll_rate_limit_rad_s=math.radians(70.0))
    s = start_state(0.0, 0.0, 100.0, 0.0, p)
    for k in range(1, 101):
        s = step(s, Controls(math.radians(40.0)), p, WindParams(), 0.01)
        assert math.degrees(s.bank_rad) == pytest.approx(min(70.0 * 0.01 * k, 40.0), abs=1e-4)


def test_roll_delay_is_the_lag_of_the_command_shifted_by_the_delay():
    """The flown bank, from the trace's own columns: bank_{j+1} = c + (bank_j - c) e^(-h/tau)
    with c the command of 0.2 s earlier (10 guidance steps of h = 0.02 s), tau = 0.3 s."""
    from companion.sim.simulate import run_scenario

    res = run_scenario(_s3(vehicle={"roll_delay_s": 0.2}, duration_s=60.0))
    cmd = np.radians(res.column("bank_cmd_deg"))
    bank = np.radians(res.column("bank_deg"))
    a = math.exp(-0.02 / 0.3)
    pred = cmd[:-11] + (bank[10:-1] - cmd[:-11]) * a
    assert np.max(np.abs(pred - bank[11:])) < 1e-9
    # without the delay the same prediction is wrong by a visible margin
    assert np.max(np.abs(cmd[10:-1] + (bank[10:-1] - cmd[10:-1]) * a - bank[11:])) > 1e-3


def test_turbulence_runs_are_seeded_and_disturb_the_track():
    """Same seed, same run (bit for bit); another seed, another run; light turbulence moves
    the steady track off the calm run's 0.1 m."""
    from companion.sim.simulate import run_scenario

    calm = run_scenario(_s3()).metrics
    a = run_scenario(_s3(turbulence={"intensity": "light"}))
    b = run_scenario(_s3(turbulence={"intensity": "light"}))
    c = run_scenario(_s3(turbulence={"intensity": "light"}, seed=4))
    assert np.array_equal(a.trace, b.trace)
    assert not np.array_equal(a.trace, c.trace)
    assert a.metrics["steady_rms_ys_m"] > 4 * calm["steady_rms_ys_m"]
    assert calm["steady_max_abs_ys_m"] < 0.1


@pytest.mark.parametrize("preset, start_deg, step_deg, band_deg, lo_s, hi_s", [
    ("arduplane", 0.0, 20.0, 0.2, 0.5, 0.7),  # ArduPlane SITL: +20 deg held to 0.2 deg, 0.5-0.7 s
    ("px4", -20.0, 20.0, 0.5, 0.8, 1.2),  # PX4 SIH: +/-20 deg steps, about 1 s to settle
])
def test_roll_presets_settle_as_the_real_autopilots(preset, start_deg, step_deg, band_deg,
                                                    lo_s, hi_s):
    """A bank step through the preset's delay, lag and rate limit (no noise) settles within
    the band in the time the guidance notes measured on the real autopilot's SITL."""
    from companion.sim.disturbances import ROLL_PRESETS
    from companion.sim.dynamics import AirframeParams, Controls, WindParams, start_state, step

    r = ROLL_PRESETS[preset]
    p = AirframeParams(roll_tau_s=r.tau_s, roll_rate_limit_rad_s=r.rate_limit_rad_s)
    s = start_state(0.0, 0.0, 100.0, 0.0, p)._replace(bank_rad=math.radians(start_deg))
    dt, delay = 0.001, int(round(r.delay_s / 0.001))
    last_out = 0.0
    for k in range(3000):
        cmd = math.radians(step_deg if k >= delay else start_deg)
        s = step(s, Controls(cmd), p, WindParams(), dt)
        if abs(math.degrees(s.bank_rad) - step_deg) > band_deg:
            last_out = (k + 1) * dt
    print(preset, last_out)
    assert lo_s <= last_out <= hi_s
