"""Many offline runs at once: the closed loop of :mod:`companion.sim.simulate` on numpy arrays.

Each array holds one value per run (axis -1). Runs of one batch share the rates and the run
length; everything else (airframe, wind, start, path, law parameters, disturbances, seed) is
per run. The loop is the scalar one step for step: the same integration, telemetry, guidance
and 10 Hz hold ticks, the same random streams drawn from each run's own generators (in
blocks, in the order the scalar run draws them), so a batch equals the same runs flown one by
one to rounding (tests/test_batch.py). The plant step is written out here on arrays (the
scalar one runs at the integration rate and is kept branch-for-speed); the guidance laws are
not: they are evaluated through :func:`companion.core.guidance.guidance_update_batch`, the
laws' one implementation on arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from companion.core.hold import HoldGains
from companion.core.laws import Law
from companion.core.metrics import tracking_metrics
from companion.core.units import GRAVITY_M_S2
from companion.sim import batchguide
from companion.sim.disturbances import (
    HORIZONTAL_STATES,
    STREAM_GPS,
    STREAM_ROLL,
    STREAM_TURBULENCE,
    DisturbanceSpec,
    discrete_gust_ne,
    dryden_coeffs,
    dryden_gust_horizontal,
    dryden_step_horizontal,
    gauss_markov_coeffs,
    stream,
)
from companion.sim.fastops import FAST, sincos
from companion.sim.scenario import Scenario

BLOCK = 500  # integration steps of random draws fetched at a time, per run


class BState(NamedTuple):
    """The vehicle state of every run (see companion.sim.dynamics.VehicleState)."""

    t_s: float
    north_m: np.ndarray
    east_m: np.ndarray
    down_m: np.ndarray
    heading_rad: np.ndarray
    bank_rad: np.ndarray
    pitch_rad: np.ndarray
    airspeed_m_s: np.ndarray
    gust_n_m_s: np.ndarray
    gust_e_m_s: np.ndarray
    trig: tuple  # (cos, sin) of heading_rad, then of pitch_rad: computed once a step


def _state(t_s: float, n, e, d, heading, bank, pitch, airspeed, gn, ge) -> BState:
    sh, ch = sincos(heading)
    sp, cp = sincos(pitch)
    return BState(t_s, n, e, d, heading, bank, pitch, airspeed, gn, ge, (ch, sh, cp, sp))


def _col(scs: Sequence[Scenario], f) -> np.ndarray:
    return np.array([f(s) for s in scs], float)


@dataclass(frozen=True)
class Plant:
    """Per-run constants of the plant, the wind and the hold."""

    dt_s: float
    a_roll: np.ndarray
    roll_lim: np.ndarray
    roll_rate_step: np.ndarray  # rate limit * dt, inf: none
    a_pitch: np.ndarray
    pitch_lim: np.ndarray
    thr_trim: np.ndarray
    thr_accel: np.ndarray
    v_trim: np.ndarray
    speed_tau: np.ndarray
    v_min: np.ndarray
    wind_n: np.ndarray
    wind_e: np.ndarray
    gust_a: np.ndarray
    gust_b: np.ndarray
    gust_on: np.ndarray
    bank_bias: np.ndarray

    @classmethod
    def of(cls, scs: Sequence[Scenario], dt: float) -> Plant:
        af = [s.airframe for s in scs]
        rate = np.array([a.roll_rate_limit_rad_s for a in af], float)
        g_sig = _col(scs, lambda s: s.wind.gust_sigma_m_s)
        g_a = np.exp(-dt / _col(scs, lambda s: s.wind.gust_tau_s))
        return cls(
            dt, np.exp(-dt / np.array([a.roll_tau_s for a in af])),
            np.array([a.roll_limit_rad for a in af]), np.where(rate > 0.0, rate * dt, np.inf),
            np.exp(-dt / np.array([a.pitch_tau_s for a in af])),
            np.array([a.pitch_limit_rad for a in af]), np.array([a.throttle_trim for a in af]),
            np.array([a.throttle_accel_m_s2 for a in af]),
            np.array([a.trim_airspeed_m_s for a in af]), np.array([a.speed_tau_s for a in af]),
            np.array([a.min_airspeed_m_s for a in af]),
            _col(scs, lambda s: s.wind.north_m_s), _col(scs, lambda s: s.wind.east_m_s),
            g_a, g_sig * np.sqrt(1.0 - g_a * g_a), g_sig > 0.0,
            np.array([a.bank_bias_rad for a in af], float))


def ground_velocity(s: BState, p: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ch, sh, cp, sp = s.trig
    horiz = s.airspeed_m_s * cp
    return (horiz * ch + p.wind_n + s.gust_n_m_s, horiz * sh + p.wind_e + s.gust_e_m_s,
            -s.airspeed_m_s * sp)


def plant_step(s: BState, bank_c, pitch_c, thr, p: Plant, gust_white) -> BState:
    """companion.sim.dynamics.step on arrays (same operations, same order; sin and cos from
    companion.sim.fastops.sincos, the new state's once for the next step's users). The
    commands are finite by construction here (bank_command and the hold clamp theirs), so the
    scalar step's non-finite guard is left out."""
    dt = p.dt_s
    mn, mx = np.minimum, np.maximum  # (np.clip's wrapper costs more than the two ufuncs)
    bank_c = mn(mx(bank_c, -p.roll_lim), p.roll_lim) + p.bank_bias
    pitch_c = mn(mx(pitch_c, -p.pitch_lim), p.pitch_lim)
    thr = mn(mx(thr, 0.0), 1.0)
    bank0, pitch0, v0 = s.bank_rad, s.pitch_rad, s.airspeed_m_s
    bank = bank_c + (bank0 - bank_c) * p.a_roll
    bank = mn(mx(bank, bank0 - p.roll_rate_step), bank0 + p.roll_rate_step)
    pitch = pitch_c + (pitch0 - pitch_c) * p.a_pitch
    v_air = np.where(v0 > p.v_min, v0, p.v_min)
    turn_rate = GRAVITY_M_S2 * np.tan(0.5 * (bank0 + bank)) / v_air
    heading_mid = s.heading_rad + 0.5 * dt * turn_rate
    heading = s.heading_rad + dt * turn_rate
    heading = np.where(heading > math.pi, heading - 2.0 * math.pi,
                       np.where(heading <= -math.pi, heading + 2.0 * math.pi, heading))
    sp, cp = sincos(pitch)
    dv = (p.thr_accel * (thr - p.thr_trim) - GRAVITY_M_S2 * sp
          - (v0 - p.v_trim) / p.speed_tau)
    airspeed = v0 + dv * dt
    airspeed = np.where(airspeed < p.v_min, p.v_min, airspeed)
    gn0, ge0 = s.gust_n_m_s, s.gust_e_m_s
    gn, ge = gn0, ge0
    if gust_white is not None:
        gn = np.where(p.gust_on, gn0 * p.gust_a + p.gust_b * gust_white[0], gn0)
        ge = np.where(p.gust_on, ge0 * p.gust_a + p.gust_b * gust_white[1], ge0)
    v_mid = 0.5 * (v0 + airspeed)
    s_pm, c_pm = sincos(0.5 * (pitch0 + pitch))
    s_hm, c_hm = sincos(heading_mid)
    horiz = v_mid * c_pm
    v_n = horiz * c_hm + p.wind_n + 0.5 * (gn0 + gn)
    v_e = horiz * s_hm + p.wind_e + 0.5 * (ge0 + ge)
    sh, ch = sincos(heading)
    return BState(s.t_s + dt, s.north_m + v_n * dt, s.east_m + v_e * dt,
                  s.down_m - v_mid * s_pm * dt, heading, bank, pitch, airspeed, gn, ge,
                  (ch, sh, cp, sp))


def hold_batch(alt, climb, airspeed, target_alt, target_v, bank, g: HoldGains):
    """companion.core.hold.altitude_airspeed_hold on arrays."""
    pitch = g.k_alt_rad_m * (target_alt - alt) - g.k_climb_rad_m_s * climb
    c = FAST.cos(bank)
    pitch = pitch + 0.05 * (1.0 / np.where(c > 0.3, c, 0.3) - 1.0)
    pitch = np.minimum(np.maximum(pitch, -g.pitch_limit_rad), g.pitch_limit_rad)
    thr = g.throttle_trim + g.k_speed_1_m_s * (target_v - airspeed)
    thr = thr + 0.5 * FAST.sin(pitch)
    return pitch, np.minimum(np.maximum(thr, 0.0), 1.0)


class _Draws:
    """Each run's random streams, fetched BLOCK steps at a time in the scalar run's order: each
    generator fills its own row of a (runs, BLOCK * dims) buffer (the scalar run's sequence),
    then one transposing copy gives the (BLOCK, dims, runs) block the steps read rows of."""

    def __init__(self, gens: list[np.random.Generator | None], dims: int, every: int = 1):
        self.gens, self.dims, self.every = gens, dims, every
        self.block: np.ndarray | None = None
        self.k0 = -1
        self.buf = np.zeros((len(gens), BLOCK * dims))
        self.live = [(i, g) for i, g in enumerate(gens) if g is not None]

    def at(self, i: int) -> np.ndarray:
        """Draw i of every run, shape (dims, runs) (zeros for runs without the stream)."""
        j = i % BLOCK
        if self.block is None or i // BLOCK != self.k0:
            self.k0 = i // BLOCK
            buf = self.buf
            for r, g in self.live:
                g.standard_normal(out=buf[r])
            self.block = np.ascontiguousarray(
                buf.reshape(len(self.gens), BLOCK, self.dims).transpose(1, 2, 0))
        return self.block[j]


def _old_streams(scs: Sequence[Scenario], n: int, n_tel: int):
    """The simulator's first streams, default_rng(seed): n gust pairs, then telemetry noise."""
    gust: list[np.random.Generator | None] = []
    noise: list[np.random.Generator | None] = []
    for s in scs:
        g_on = s.wind.gust_sigma_m_s > 0.0
        n_on = s.pos_sigma_m > 0.0 or s.vel_sigma_m_s > 0.0
        gust.append(np.random.default_rng(s.seed) if g_on else None)
        if n_on:
            g = np.random.default_rng(s.seed)
            if g_on:
                g.standard_normal((n, 2))  # the gust draws come first in the scalar run
            noise.append(g)
        else:
            noise.append(None)
    return gust, noise


@dataclass
class BatchResult:
    """Per guidance tick (rows) and run (columns): time, true ys, flown bank, bank command."""

    t_s: np.ndarray
    ys_m: np.ndarray
    bank_rad: np.ndarray
    bank_cmd_rad: np.ndarray
    metrics: list[dict[str, Any]]


def _check_common(scs: Sequence[Scenario]) -> tuple[float, int, int, int, int]:
    s0 = scs[0]
    key = (s0.integration_hz, s0.telemetry_hz, s0.guidance_hz, s0.duration_s)
    for s in scs:
        if (s.integration_hz, s.telemetry_hz, s.guidance_hz, s.duration_s) != key:
            raise ValueError("a batch needs one integration, telemetry and guidance rate and "
                             "one run length")
    dt = 1.0 / s0.integration_hz
    n = int(round(s0.duration_s * s0.integration_hz))
    tel_every = max(1, int(round(s0.integration_hz / s0.telemetry_hz)))
    guid_every = max(1, int(round(s0.integration_hz / s0.guidance_hz)))
    hold_every = max(1, int(round(s0.integration_hz / 10.0)))
    return dt, n, tel_every, guid_every, hold_every


def run_batch(scs: Sequence[Scenario], laws: Sequence[Law]) -> BatchResult:
    """Fly every scenario (with its law) at once; the same result as run_scenario one by one."""
    dt, n, tel_every, guid_every, hold_every = _check_common(scs)
    loop = _Loop(scs, laws, dt, n, tel_every)
    n_g = (n + guid_every - 1) // guid_every
    rec = np.empty((3, n_g, len(scs)))
    t_rec = np.empty(n_g)
    j, next_hold_k = 0, 0
    for k in range(n):
        if k % tel_every == 0:
            loop.telemetry(k)
        if k % guid_every == 0:
            t_rec[j] = loop.s.t_s
            hold_now = k >= next_hold_k  # the 10 Hz hold, on the first guidance tick due
            rec[:, j] = loop.guidance(k, guid_every * dt, hold_now)
            next_hold_k = k + hold_every if hold_now else next_hold_k
            j += 1
        loop.integrate(k)
    metrics = [tracking_metrics(t_rec, rec[0, :, i], rec[1, :, i], s.settle_band_m,
                                s.steady_from_s) for i, s in enumerate(scs)]
    for m, s, law in zip(metrics, scs, laws, strict=True):
        m.update({"law": law.name, "scenario": s.name,
                  "infeasible": s.infeasible_lines()})
    return BatchResult(t_rec, rec[0], rec[1], rec[2], metrics)


class _Loop:
    """The state of a batch between steps (the scalar loop's locals, as arrays)."""

    def __init__(self, scs: Sequence[Scenario], laws: Sequence[Law], dt: float, n: int,
                 tel_every: int):
        r = len(scs)
        self.scs, self.dt, self.tel_every = scs, dt, tel_every
        self.p = Plant.of(scs, dt)
        self.guide = batchguide.BatchGuidance(scs, laws)
        af0 = [s.airframe for s in scs]
        self.hold = [HoldGains(throttle_trim=a.throttle_trim) for a in af0]
        self.s = _state(0.0, _col(scs, lambda s: s.start_north_m),
                        _col(scs, lambda s: s.start_east_m), -_col(scs, lambda s: s.start_alt_m),
                        _col(scs, lambda s: s.start_heading_rad), np.zeros(r), np.zeros(r),
                        self.p.v_trim.copy(), np.zeros(r), np.zeros(r))
        self.target_alt = _col(scs, lambda s: s.start_alt_m)
        n_tel = n // tel_every + 1
        gust, noise = _old_streams(scs, n, n_tel)
        self.gust = _Draws(gust, 2) if any(g is not None for g in gust) else None
        self.noise = _Draws(noise, 4) if any(g is not None for g in noise) else None
        self.pos_sig = _col(scs, lambda s: s.pos_sigma_m)
        self.vel_sig = _col(scs, lambda s: s.vel_sigma_m_s)
        self.dist = _Disturbed(scs, dt, tel_every) if any(
            s.disturbances.active for s in scs) else None
        vn, ve, _vd = ground_velocity(self.s, self.p)
        self.meas: tuple = (self.s.north_m, self.s.east_m, vn, ve)
        self.bank_cmd = np.zeros(r)
        self.controls = (np.zeros(r), np.zeros(r), self.p.thr_trim.copy())
        self.hold_p = _hold_arrays(self.hold)

    def telemetry(self, k: int) -> None:
        s = self.s
        vn, ve, _vd = ground_velocity(s, self.p)
        m = [s.north_m, s.east_m, vn, ve]
        if self.noise is not None:
            nz = self.noise.at(k // self.tel_every)
            m = [m[0] + self.pos_sig * nz[0], m[1] + self.pos_sig * nz[1],
                 m[2] + self.vel_sig * nz[2], m[3] + self.vel_sig * nz[3]]
        if self.dist is not None:
            self.dist.push(k, m)
        else:
            self.meas = tuple(m)

    def guidance(self, k: int, guid_dt: float, hold_now: bool) -> tuple:
        s, p = self.s, self.p
        meas = self.dist.seen(k, self.meas) if self.dist is not None else self.meas
        self.meas = meas
        bias = self.dist.airspeed_bias if self.dist is not None else 0.0
        self.bank_cmd = self.guide.update(meas, self.bank_cmd, guid_dt, s.trig[:2],
                                          s.airspeed_m_s + bias)
        vn, ve, vd = ground_velocity(s, p)
        true_ys = self.guide.true_ys(s.north_m, s.east_m, vn, ve)
        pitch_c, thr = self.controls[1], self.controls[2]
        if hold_now:
            pitch_c, thr = hold_batch(-s.down_m, -vd, s.airspeed_m_s + bias, self.target_alt,
                                      p.v_trim, s.bank_rad, self.hold_p)
        self.controls = (self.bank_cmd, pitch_c, thr)
        if self.dist is not None:
            self.dist.command(k, self.bank_cmd)
        return true_ys, s.bank_rad, self.bank_cmd

    def integrate(self, k: int) -> None:
        bank_c, pitch_c, thr = self.controls
        s = self.s
        if self.dist is not None:
            s, bank_c = self.dist.apply(k, s, self.p)
        gw = self.gust.at(k) if self.gust is not None else None
        self.s = plant_step(s, bank_c, pitch_c, thr, self.p, gw)


def _hold_arrays(gains: list[HoldGains]) -> HoldGains:
    """One HoldGains whose fields are arrays over the runs."""
    names = HoldGains.__dataclass_fields__
    vals = {f: np.array([getattr(g, f) for g in gains], float) for f in names}
    obj = object.__new__(HoldGains)
    for f, v in vals.items():
        object.__setattr__(obj, f, v)
    return obj


class _Disturbed:
    """companion.sim.disturbances on arrays: turbulence, gust, roll loop, GPS, latency."""

    def __init__(self, scs: Sequence[Scenario], dt: float, tel_every: int):
        ds = [s.disturbances for s in scs]
        r = len(scs)
        self.dt, self.tel_every = dt, tel_every
        self.airspeed_bias = np.array([d.airspeed_bias_m_s for d in ds], float)
        v = _col(scs, lambda s: s.airframe.trim_airspeed_m_s)
        turb = [d.turbulence != "none" for d in ds]
        self.turb = None
        if any(turb):
            cs = [dryden_coeffs(d.dryden(s.start_alt_m), s.airframe.trim_airspeed_m_s, dt)
                  for d, s in zip(ds, scs, strict=True)]
            self.coeffs = _stack_coeffs(cs)
            self.turb_draws = _Draws([stream(s.seed, STREAM_TURBULENCE) if t else None
                                      for s, t in zip(scs, turb, strict=True)],
                                     HORIZONTAL_STATES)
            self.turb = tuple(self.turb_draws.at(0))  # (u, v1, v2): no vertical gust
            self.turb_on = np.array(turb)
        self.gusty = np.array([t or d.gust_amplitude_m_s > 0.0 for t, d in zip(turb, ds,
                                                                               strict=True)])
        self.ds, self.v_trim = ds, v
        self.gust_any = any(d.gust_amplitude_m_s > 0.0 for d in ds)
        self.gusty_any = bool(self.gusty.any())
        self.keep_gm = any(s.wind.gust_sigma_m_s > 0.0 for s in scs)
        self.zero = np.zeros(r)
        self.gust_spec = _gust_arrays(ds)
        roll = [d.roll for d in ds]
        ra, rb = gauss_markov_coeffs(np.array([x.noise_rad for x in roll]),
                                     np.array([x.noise_tau_s for x in roll]), dt)
        self.roll_a, self.roll_b = ra, rb
        self.roll_on = np.array([x.noise_rad > 0.0 for x in roll])
        self.roll_any = bool(self.roll_on.any())
        self.roll_draws = _Draws([stream(s.seed, STREAM_ROLL) if on else None
                                  for s, on in zip(scs, self.roll_on, strict=True)], 1)
        self.roll_err = (rb / np.sqrt(1.0 - ra * ra)) * self.roll_draws.at(0)[0]
        self.roll_delay = np.array([int(round(x.delay_s / dt)) for x in roll])
        ga, gb = gauss_markov_coeffs(np.array([d.gps_sigma_m for d in ds]),
                                     np.array([d.gps_tau_s for d in ds]), tel_every * dt)
        self.gps_a, self.gps_b = ga, gb
        gps_on = [d.gps_sigma_m > 0.0 for d in ds]
        self.gps_draws = _Draws([stream(s.seed, STREAM_GPS) if on else None
                                 for s, on in zip(scs, gps_on, strict=True)], 2)
        w0 = self.gps_draws.at(0)
        sig = gb / np.sqrt(1.0 - ga * ga)
        self.gps = (sig * w0[0], sig * w0[1])
        self.latency = np.array([int(round(d.latency_s / dt)) for d in ds])
        self.max_lat = int(self.latency.max())
        self.max_delay = int(self.roll_delay.max())
        # the samples some run may still see, by sample number mod n_ring, flat (4, n_ring *
        # runs); each run's pick is one np.take (the newest taken <= k - its latency)
        self.n_ring = self.max_lat // tel_every + 2
        self.ring = np.zeros((4, self.n_ring * r))
        self.rows = np.arange(r)
        # the bank command in force at each of the last steps (step mod its length, flat);
        # zeros before the first: the scalar loop's initial command
        self.n_cmd = self.max_delay + 2
        self.cmd_ring = np.zeros(self.n_cmd * r)
        self.latest = np.zeros(r)

    def push(self, k: int, m: list) -> None:
        i = k // self.tel_every
        if i > 0:
            w = self.gps_draws.at(i)
            self.gps = (self.gps_a * self.gps[0] + self.gps_b * w[0],
                        self.gps_a * self.gps[1] + self.gps_b * w[1])
        r = self.rows.size
        at = (i % self.n_ring) * r
        ring = self.ring
        ring[0, at:at + r] = m[0] + self.gps[0]
        ring[1, at:at + r] = m[1] + self.gps[1]
        ring[2, at:at + r] = m[2]
        ring[3, at:at + r] = m[3]

    def seen(self, k: int, prev: tuple) -> tuple:
        """Each run's newest sample taken at or before k - its latency (else what it saw)."""
        age = k - self.latency
        flat = ((age // self.tel_every) % self.n_ring) * self.rows.size + self.rows
        ring = self.ring
        out = (ring[0].take(flat), ring[1].take(flat), ring[2].take(flat), ring[3].take(flat))
        if k >= self.max_lat:
            return out
        ok = age >= 0
        return tuple(np.where(ok, o, q) for o, q in zip(out, prev, strict=True))

    def command(self, k: int, bank_cmd: np.ndarray) -> None:
        self.latest = bank_cmd

    def apply(self, k: int, s: BState, p: Plant) -> tuple[BState, np.ndarray]:
        """Step k's gust into the state and the delayed, noisy bank command. (Runs without a
        model get exact zeros from it: zero draws and zero gains, so no per-run masks.)"""
        if k > 0 and self.roll_any:
            self.roll_err = self.roll_a * self.roll_err + self.roll_b * self.roll_draws.at(k)[0]
        if self.max_delay == 0:
            applied = self.latest
        else:
            r = self.rows.size
            at = (k % self.n_cmd) * r
            self.cmd_ring[at:at + r] = self.latest
            applied = self.cmd_ring.take(((k - self.roll_delay) % self.n_cmd) * r + self.rows)
        bank = applied + self.roll_err
        if not self.gusty_any:
            return s, bank
        gn: Any = 0.0
        ge: Any = 0.0
        if self.turb is not None:
            if k > 0:
                self.turb = dryden_step_horizontal(self.coeffs, self.turb,
                                                   self.turb_draws.at(k))
            u, v = dryden_gust_horizontal(self.coeffs, self.turb)
            ch, sh = s.trig[0], s.trig[1]
            gn, ge = u * ch - v * sh, u * sh + v * ch
        if self.gust_any:
            dn, de = discrete_gust_ne(self.gust_spec, k * self.dt, self.v_trim)
            gn = gn + dn
            ge = ge + de
        if self.keep_gm:  # runs with the Gauss-Markov gust keep their own state
            gn = np.where(self.gusty, gn, s.gust_n_m_s)
            ge = np.where(self.gusty, ge, s.gust_e_m_s)
        return s._replace(gust_n_m_s=gn + self.zero, gust_e_m_s=ge + self.zero), bank


def _gust_arrays(ds: Sequence[DisturbanceSpec]) -> Any:
    """One DisturbanceSpec whose 1-cosine gust fields are arrays over the runs."""
    obj = object.__new__(DisturbanceSpec)
    for f in ("gust_amplitude_m_s", "gust_length_m", "gust_start_s", "gust_from_rad"):
        object.__setattr__(obj, f, np.array([getattr(d, f) for d in ds], float))
    return obj


def _stack_coeffs(cs: list) -> Any:
    """One DrydenCoeffs of arrays over the runs from one per run."""
    from companion.sim.disturbances import DrydenCoeffs

    def arr(vals):
        return np.array([float(x) for x in vals], float)

    return DrydenCoeffs(arr(c.a_u for c in cs), arr(c.b_u for c in cs),
                        arr(c.sigma_u for c in cs),
                        tuple(arr(c.v[i] for c in cs) for i in range(8)),
                        tuple(arr(c.w[i] for c in cs) for i in range(8)))
