"""Disturbance and sensor models for the simulator (pure, seeded by the caller, numpy).

Every function takes its white-noise draws as arguments (the caller owns the seeded
generator) and works elementwise on floats or on numpy arrays of runs, so the same model
drives one run in ``companion simulate`` and many at once in a campaign.

Dryden turbulence (MIL-F-8785C, sec. 3.7.2; MIL-HDBK-1797 app. B)
-------------------------------------------------------------------
Gust velocities in the airspeed axes (u along the nose, v to the right, w down), m/s, with
the spectra of MIL-F-8785C (L: scale length, m; V: airspeed, m/s; Omega = omega / V)

    Phi_u(Omega) = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
    Phi_v(Omega) = sigma_v^2 (L_v / pi) (1 + 3 (L_v Omega)^2) / (1 + (L_v Omega)^2)^2

(w as v with L_w, sigma_w), i.e. the autocorrelations, with T = L / V,

    R_u(tau) = sigma_u^2 exp(-tau / T_u)
    R_v(tau) = sigma_v^2 (1 - tau / (2 T_v)) exp(-tau / T_v).

MIL-HDBK-1797 writes the lateral and vertical forms with 2 L_v, 2 L_w and halves those scale
lengths, which is the same process; this module uses the 8785C lengths.

Low altitude (h <= 1000 ft, h in feet): L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, with the wind at
20 ft W20 = 15 / 30 / 45 kt for light / moderate / severe. Medium/high altitude (h >= 2000 ft):
L = 1750 ft on every axis and sigma from the probability-of-exceedance chart of MIL-F-8785C
(fig. 7: light 1e-2, moderate 1e-3, severe 1e-5); between 1000 and 2000 ft both are
interpolated linearly (as the MathWorks Dryden block does). Below 10 ft h is held at 10 ft.

Exact discretisation: u is a first-order Gauss-Markov process, u+ = a u + sigma sqrt(1-a^2) n,
a = exp(-dt/T). v (and w) is the filter (1 + sqrt(3) T s) / (1 + T s)^2 on white noise; in
the normalised states s (each of unit stationary variance) its transition over dt is
Phi = exp(-r) [[1 + r, r], [-r, 1 - r]], r = dt/T, the output v = sigma (s1 + sqrt(3) s2) / 2,
and the process noise the exact Q = I - Phi Phi^T (stationary covariance minus what
propagates), so the sampled sequence has exactly the continuous autocorrelation at every lag
k dt, whatever dt.

Discrete gust: the "1 - cosine" shape of MIL-F-8785C sec. 3.7.4,
v(x) = (v_m / 2)(1 - cos(pi x / d_m)) for distance x flown into it; here it rises over d_m
and falls back over another d_m (0 outside [0, 2 d_m]).

GPS position error: per horizontal axis a first-order Gauss-Markov process (the usual model of
a GNSS/EKF position error: Gelb, Applied Optimal Estimation, ch. 3) with RMS sigma and time
constant tau, plus white noise. Default sigma 0.3 m from PX4 SIH's estimate against truth
(0.2-0.36 m RMS, guidance notes).

Roll loop: what the autopilot's attitude loop adds to the ideal first-order lag of the
plant: a rate limit, a transport delay and a tracking error (first-order Gauss-Markov on the
command). Presets below are fitted to the real autopilots (guidance notes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

FT_M = 0.3048
KT_M_S = 0.514444
_SQRT3 = math.sqrt(3.0)

# W20 (wind speed at 20 ft) per intensity, knots: MIL-F-8785C sec. 3.7.2.2 (low altitude).
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
# MIL-F-8785C fig. 7, RMS turbulence (ft/s) against altitude (ft), for exceedance
# probabilities 1e-2 (light), 1e-3 (moderate), 1e-5 (severe).
_POE_ALT_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0,
               65000.0, 75000.0, 80000.0)
_POE_SIGMA_FT_S = {
    "light": (4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "moderate": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    "severe": (11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1),
}
INTENSITIES = ("none", "light", "moderate", "severe")


@dataclass(frozen=True, slots=True)
class DrydenParams:
    """RMS gust (m/s) and scale length (m) per airspeed axis u (along), v (right), w (down)."""

    sigma_u_m_s: float = 0.0
    sigma_v_m_s: float = 0.0
    sigma_w_m_s: float = 0.0
    length_u_m: float = 200.0
    length_v_m: float = 200.0
    length_w_m: float = 50.0


def _low_altitude(h_ft: float, w20_kt: float) -> tuple[float, float, float, float]:
    """(sigma_uv, sigma_w) in ft/s and (L_uv, L_w) in ft below 1000 ft (MIL-F-8785C)."""
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_kt * KT_M_S / FT_M
    return sigma_w / k**0.4, sigma_w, h_ft / k**1.2, h_ft


def dryden_params(alt_m: float, intensity: str) -> DrydenParams:
    """Dryden RMS and scale lengths at altitude ``alt_m`` (above ground) for ``intensity`` in
    INTENSITIES (MIL-F-8785C; see the module docstring)."""
    if intensity not in INTENSITIES:
        raise ValueError(f"turbulence intensity must be one of {INTENSITIES}, not {intensity!r}")
    if intensity == "none":
        return DrydenParams()
    h_ft = max(alt_m / FT_M, 10.0)
    high_sigma = float(np.interp(max(h_ft, 2000.0), _POE_ALT_FT, _POE_SIGMA_FT_S[intensity]))
    if h_ft <= 1000.0:
        s_uv, s_w, l_uv, l_w = _low_altitude(h_ft, W20_KT[intensity])
    elif h_ft >= 2000.0:
        s_uv = s_w = high_sigma
        l_uv = l_w = 1750.0
    else:
        s_uv0, s_w0, l_uv0, l_w0 = _low_altitude(1000.0, W20_KT[intensity])
        f = (h_ft - 1000.0) / 1000.0
        s_uv = s_uv0 + f * (high_sigma - s_uv0)
        s_w = s_w0 + f * (high_sigma - s_w0)
        l_uv = l_uv0 + f * (1750.0 - l_uv0)
        l_w = l_w0 + f * (1750.0 - l_w0)
    return DrydenParams(s_uv * FT_M, s_uv * FT_M, s_w * FT_M, l_uv * FT_M, l_uv * FT_M,
                        l_w * FT_M)


@dataclass(frozen=True, slots=True)
class DrydenCoeffs:
    """The exact discrete filter of :func:`dryden_coeffs` (floats or arrays, one per run)."""

    a_u: object
    b_u: object
    sigma_u: object
    v: tuple  # (p11, p12, p21, p22, l11, l21, l22, sigma) of the second-order filter
    w: tuple


def _second_order(length_m, airspeed_m_s, dt_s, sigma) -> tuple:
    """Transition and Cholesky factor of the exact process noise of the normalised
    (1 + sqrt(3) T s) / (1 + T s)^2 filter (module docstring)."""
    r = dt_s * airspeed_m_s / length_m
    e = np.exp(-r)
    p11, p12, p21, p22 = e * (1.0 + r), e * r, -e * r, e * (1.0 - r)
    q11 = 1.0 - (p11 * p11 + p12 * p12)
    q12 = -(p11 * p21 + p12 * p22)
    q22 = 1.0 - (p21 * p21 + p22 * p22)
    l11 = np.sqrt(q11)
    l21 = q12 / l11
    l22 = np.sqrt(np.maximum(q22 - l21 * l21, 0.0))
    return (p11, p12, p21, p22, l11, l21, l22, sigma)


def dryden_coeffs(p: DrydenParams, airspeed_m_s, dt_s: float) -> DrydenCoeffs:
    """Discrete Dryden filter for step dt_s at airspeed ``airspeed_m_s`` (> 0; a float or an
    array of runs). The time constants are L / V: frozen turbulence flown through at V."""
    a_u = np.exp(-dt_s * np.asarray(airspeed_m_s, float) / p.length_u_m)
    return DrydenCoeffs(
        _plain(a_u), _plain(np.sqrt(1.0 - a_u * a_u)), p.sigma_u_m_s,
        tuple(map(_plain, _second_order(p.length_v_m, airspeed_m_s, dt_s, p.sigma_v_m_s))),
        tuple(map(_plain, _second_order(p.length_w_m, airspeed_m_s, dt_s, p.sigma_w_m_s))),
    )


def _plain(x):
    """A 0-d array as a Python float (fast scalar arithmetic in a run's loop)."""
    x = np.asarray(x, float)
    return float(x) if x.ndim == 0 else x


DRYDEN_STATES = 5  # (u, v1, v2, w1, w2), each of unit stationary variance
HORIZONTAL_STATES = 3  # (u, v1, v2): what the point-mass plant takes (it has no vertical gust)

DrydenState = tuple  # five floats, or five arrays of runs


def dryden_step_horizontal(c: DrydenCoeffs, x: Any, n: Any) -> tuple:
    """The (u, v1, v2) part of :func:`dryden_step` (x and n: three states and normals, or
    (3, runs) arrays)."""
    p11, p12, p21, p22, l11, l21, l22, _s = c.v
    return (
        c.a_u * x[0] + c.b_u * n[0],
        p11 * x[1] + p12 * x[2] + l11 * n[1],
        p21 * x[1] + p22 * x[2] + l21 * n[1] + l22 * n[2],
    )


def dryden_step(c: DrydenCoeffs, x: DrydenState, n: DrydenState) -> DrydenState:
    """Next normalised state from ``x`` and five independent unit normals ``n`` (floats, or
    arrays of runs: the same arithmetic either way). A stationary start is five unit normals
    (the normalised filter's stationary covariance is the identity)."""
    q11, q12, q21, q22, m11, m21, m22, _t = c.w
    return (
        *dryden_step_horizontal(c, x, n),
        q11 * x[3] + q12 * x[4] + m11 * n[3],
        q21 * x[3] + q22 * x[4] + m21 * n[3] + m22 * n[4],
    )


def dryden_gust_horizontal(c: DrydenCoeffs, x: Any) -> tuple:
    """(u, v) of :func:`dryden_gust` from the (u, v1, v2) states."""
    return c.sigma_u * x[0], c.v[7] * 0.5 * (x[1] + _SQRT3 * x[2])


def dryden_gust(c: DrydenCoeffs, x: DrydenState) -> tuple:
    """(u, v, w) gust velocities in the airspeed axes, m/s, from the normalised state."""
    return (
        *dryden_gust_horizontal(c, x),
        c.w[7] * 0.5 * (x[3] + _SQRT3 * x[4]),
    )


def airspeed_axes_to_ned(u, v, w, heading_rad):
    """(north, east, down) of a gust given along the nose (u), to the right (v), down (w)."""
    ch, sh = np.cos(heading_rad), np.sin(heading_rad)
    return u * ch - v * sh, u * sh + v * ch, w


def one_minus_cosine(x_m, amplitude_m_s, length_m):
    """Discrete gust speed after flying x_m into it: (v_m/2)(1 - cos(pi x / d_m)) on
    [0, 2 d_m], 0 outside (MIL-F-8785C sec. 3.7.4). Floats or arrays."""
    x = np.asarray(x_m, float)
    inside = (x >= 0.0) & (x <= 2.0 * length_m)
    return np.where(inside, 0.5 * amplitude_m_s * (1.0 - np.cos(np.pi * x / length_m)), 0.0)


def gauss_markov_coeffs(sigma, tau_s, dt_s) -> tuple:
    """(a, b) of the exact discrete first-order Gauss-Markov process x+ = a x + b n with
    stationary RMS sigma and correlation time tau_s (tau_s <= 0: white, a = 0)."""
    tau = np.asarray(tau_s, float)
    a = np.where(tau > 0.0, np.exp(-dt_s / np.where(tau > 0.0, tau, 1.0)), 0.0)
    return a, np.asarray(sigma, float) * np.sqrt(1.0 - a * a)


@dataclass(frozen=True, slots=True)
class RollLoop:
    """The autopilot's roll loop beyond the plant's first-order lag (roll_tau_s).
    rate_limit_rad_s: largest bank rate (0: none); delay_s: transport delay of the command;
    noise_rad / noise_tau_s: RMS and correlation time of the tracking error."""

    tau_s: float = 0.3
    rate_limit_rad_s: float = 0.0
    delay_s: float = 0.0
    noise_rad: float = 0.0
    noise_tau_s: float = 0.5


# ArduPlane SITL: a 20 deg roll step held to +/-0.2 deg, settling in 0.5-0.7 s; roll tracking
# 0.09-0.14 deg RMS. tau 0.12 s, 90 deg/s, 40 ms settle to 1% in 0.62 s (0.04 + the slew to
# 10.8 deg error in 0.10 s + 0.12 ln(54) = 0.48 s).
ARDUPLANE_ROLL = RollLoop(0.12, math.radians(90.0), 0.04, math.radians(0.12), 0.5)
# PX4 SIH: +/-20 deg steps settle to 0.5 deg in about 1 s; 0.27 deg RMS tracking. tau 0.2 s,
# FW_R_RMAX 70 deg/s, 50 ms: 0.05 + 0.37 s of slew + 0.2 ln(28) = 0.67 s -> 1.09 s.
PX4_ROLL = RollLoop(0.2, math.radians(70.0), 0.05, math.radians(0.27), 0.5)
ROLL_PRESETS = {"ideal": RollLoop(), "arduplane": ARDUPLANE_ROLL, "px4": PX4_ROLL}


@dataclass(frozen=True, slots=True)
class DisturbanceSpec:
    """Everything a scenario adds to the ideal loop (all off by default).

    turbulence: Dryden intensity (INTENSITIES) at the start altitude, flown through at the trim
    airspeed; turbulence_scale multiplies its RMS. gust_*: one 1-cosine gust of peak
    gust_amplitude_m_s over gust_length_m (rise; the fall is as long), starting at gust_start_s,
    blowing from gust_from_rad (NED, meteorological). gps_sigma_m / gps_tau_s: the correlated
    (Gauss-Markov) position error per horizontal axis. latency_s: age of each telemetry sample
    when guidance first sees it. airspeed_bias_m_s: added to the airspeed the hold reads.
    roll: the autopilot's roll loop (its tau_s is applied to the airframe by the loader)."""

    turbulence: str = "none"
    turbulence_scale: float = 1.0
    gust_amplitude_m_s: float = 0.0
    gust_length_m: float = 50.0
    gust_start_s: float = 0.0
    gust_from_rad: float = 0.0
    gps_sigma_m: float = 0.0
    gps_tau_s: float = 2.0
    latency_s: float = 0.0
    airspeed_bias_m_s: float = 0.0
    roll: RollLoop = RollLoop()

    @property
    def active(self) -> bool:
        r = self.roll
        return (self.turbulence != "none" or self.gust_amplitude_m_s > 0.0
                or self.gps_sigma_m > 0.0 or self.latency_s > 0.0
                or self.airspeed_bias_m_s != 0.0 or r.delay_s > 0.0 or r.noise_rad > 0.0)

    def dryden(self, alt_m: float) -> DrydenParams:
        p = dryden_params(alt_m, self.turbulence)
        k = self.turbulence_scale
        return DrydenParams(k * p.sigma_u_m_s, k * p.sigma_v_m_s, k * p.sigma_w_m_s,
                            p.length_u_m, p.length_v_m, p.length_w_m)


# Independent random streams of one run: numpy.random.default_rng([seed, stream]). The
# simulator's older streams (gust, white telemetry noise) keep default_rng(seed).
STREAM_TURBULENCE, STREAM_ROLL, STREAM_GPS = 1, 2, 3


def stream(seed: int, which: int) -> np.random.Generator:
    return np.random.default_rng([seed, which])


def discrete_gust_ne(spec: DisturbanceSpec, t_s, airspeed_m_s) -> tuple:
    """(north, east) of the 1-cosine gust at time t_s (float or array), m/s: it blows from
    gust_from_rad, x = V (t - start) the distance flown into it."""
    g = one_minus_cosine(airspeed_m_s * (np.asarray(t_s, float) - spec.gust_start_s),
                         spec.gust_amplitude_m_s, spec.gust_length_m)
    return -g * np.cos(spec.gust_from_rad), -g * np.sin(spec.gust_from_rad)


@dataclass(frozen=True)
class RunDisturbances:
    """One run's precomputed disturbance series (lists, for the scalar loop): turbulence in
    the airspeed axes and the discrete gust in NED per integration step, the roll tracking
    error per integration step, the GPS error per telemetry sample; the delays in steps."""

    turb_u: list
    turb_v: list
    gust_n: list
    gust_e: list
    roll_err: list
    gps_n: list
    gps_e: list
    roll_delay_steps: int
    latency_steps: int
    gusty: bool  # turbulence or a discrete gust: the state's gust is set every step


def gauss_markov_series(a, b, white: list) -> list:
    """x_0 = (b / sqrt(1 - a^2)) n_0 (stationary), x+ = a x + b n: one value per draw."""
    sigma = b / math.sqrt(1.0 - a * a) if a < 1.0 else 0.0
    x = sigma * white[0]
    out = [x]
    for w in white[1:]:
        x = a * x + b * w
        out.append(x)
    return out


def run_disturbances(spec: DisturbanceSpec, seed: int, n: int, dt_s: float, tel_every: int,
                     trim_airspeed_m_s: float, alt_m: float) -> RunDisturbances:
    """The series of one run of n integration steps of dt_s, telemetry every tel_every steps."""
    zeros = [0.0] * n
    u = v = zeros
    if spec.turbulence != "none":
        c = dryden_coeffs(spec.dryden(alt_m), trim_airspeed_m_s, dt_s)
        # the horizontal states only (w stays 0): the plant takes no vertical gust
        white = [(*w, 0.0, 0.0) for w in stream(seed, STREAM_TURBULENCE).standard_normal(
            (n, HORIZONTAL_STATES)).tolist()]
        x = white[0]
        u, v = [], []
        for k in range(n):
            gu, gv, _gw = dryden_gust(c, x)
            u.append(gu)
            v.append(gv)
            if k + 1 < n:
                x = dryden_step(c, x, white[k + 1])
    gn = ge = zeros
    if spec.gust_amplitude_m_s > 0.0:
        gn_a, ge_a = discrete_gust_ne(spec, np.arange(n) * dt_s, trim_airspeed_m_s)
        gn, ge = gn_a.tolist(), ge_a.tolist()
    r = spec.roll
    roll_err = zeros
    if r.noise_rad > 0.0:
        a, b = gauss_markov_coeffs(r.noise_rad, r.noise_tau_s, dt_s)
        roll_err = gauss_markov_series(float(a), float(b),
                                       stream(seed, STREAM_ROLL).standard_normal(n).tolist())
    n_tel = n // tel_every + 1
    gps_n = gps_e = [0.0] * n_tel
    if spec.gps_sigma_m > 0.0:
        a, b = gauss_markov_coeffs(spec.gps_sigma_m, spec.gps_tau_s, tel_every * dt_s)
        w = stream(seed, STREAM_GPS).standard_normal((n_tel, 2)).T.tolist()
        gps_n = gauss_markov_series(float(a), float(b), w[0])
        gps_e = gauss_markov_series(float(a), float(b), w[1])
    return RunDisturbances(u, v, gn, ge, roll_err, gps_n, gps_e,
                           int(round(r.delay_s / dt_s)), int(round(spec.latency_s / dt_s)),
                           spec.turbulence != "none" or spec.gust_amplitude_m_s > 0.0)
