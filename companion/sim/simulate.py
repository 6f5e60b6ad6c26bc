"""Offline closed loop in simulated time: the guidance core flying the point-mass vehicle.

No sockets, no sleeping, no clock: time advances by the integration step. The vehicle is
integrated at ``integration_hz``; telemetry is sampled (with optional noise) at
``telemetry_hz`` and held; guidance runs at ``guidance_hz`` on the latest sample. Height and
airspeed are held by the mock's TECS stand-in, as ArduPlane does while roll is forced.
Every random draw comes from ``numpy.random.default_rng(scenario.seed)``. The laws get the
wind an autopilot would estimate (the ground velocity measured minus the air velocity along
the heading) and the scenario's turn radius for their fillets; the metrics carry the
scenario's infeasibilities (:meth:`Scenario.infeasible`). The height/airspeed
hold runs at 10 Hz, the rate of ArduPlane's TECS pitch and throttle update.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import cached_property
from itertools import chain
from typing import Any

import numpy as np

from companion.core.guidance import guidance_update
from companion.core.hold import HoldGains, altitude_airspeed_hold
from companion.core.laws import Law
from companion.core.metrics import tracking_metrics
from companion.core.path import PathError, track_mission
from companion.sim.disturbances import RunDisturbances, run_disturbances
from companion.sim.dynamics import (
    Controls,
    VehicleState,
    WindParams,
    ground_velocity,
    measure,
    start_state,
    step,
)
from companion.sim.scenario import Scenario

TRACE_COLUMNS = (
    "t_s", "north_m", "east_m", "alt_m", "course_deg", "ys_m", "v_ys_m_s", "leg",
    "bank_cmd_deg", "bank_deg", "q1",
)


Row = tuple[VehicleState, PathError, float, float]  # state, error, bank command, q1


@dataclass(frozen=True)
class SimResult:
    """metrics at once; the trace (rows of TRACE_COLUMNS) unpacked on first use."""

    scenario: Scenario
    law_name: str
    rows: list[Row]
    metrics: dict[str, Any]

    @cached_property
    def trace(self) -> np.ndarray:
        return _trace(self.rows)

    def column(self, name: str) -> np.ndarray:
        return self.trace[:, TRACE_COLUMNS.index(name)]


def run_scenario(sc: Scenario, law: Law | None = None) -> SimResult:
    law = law or sc.law()
    dt = 1.0 / sc.integration_hz
    n = int(round(sc.duration_s * sc.integration_hz))
    tel_every = max(1, int(round(sc.integration_hz / sc.telemetry_hz)))
    gusts, noise = _random_draws(sc, n, tel_every)
    dist = (run_disturbances(sc.disturbances, sc.seed, n, dt, tel_every,
                             sc.airframe.trim_airspeed_m_s, sc.start_alt_m)
            if sc.disturbances.active else None)
    rows = _fly(sc, law, n, dt, tel_every, gusts, noise, dist)
    metrics = tracking_metrics(
        np.fromiter((r[0].t_s for r in rows), float, len(rows)),
        np.fromiter((r[1].ys_m for r in rows), float, len(rows)),
        np.fromiter((r[0].bank_rad for r in rows), float, len(rows)),
        sc.settle_band_m, sc.steady_from_s)
    infeasible = sc.infeasible_lines()
    return SimResult(sc, law.name, rows, {"law": law.name, "scenario": sc.name, **metrics,
                                          "infeasible": infeasible})


def _random_draws(sc: Scenario, n: int, tel_every: int
                  ) -> tuple[list[tuple[float, float]] | None, list[list[float]] | None]:
    """The seeded unit-normal draws: per integration step the gust's (north, east) white
    noise, per telemetry sample the 4 measurement noise samples; None where off."""
    gust_on = sc.wind.gust_sigma_m_s > 0.0
    noise_on = sc.pos_sigma_m > 0.0 or sc.vel_sigma_m_s > 0.0
    rng = np.random.default_rng(sc.seed) if gust_on or noise_on else None
    gusts = ([(a, b) for a, b in rng.standard_normal((n, 2)).tolist()]
             if rng is not None and gust_on else None)
    noise = (rng.standard_normal((n // tel_every + 1, 4)).tolist()
             if rng is not None and noise_on else None)
    return gusts, noise


def _fly(sc: Scenario, law: Law, n: int, dt: float, tel_every: int,
         gusts: list[tuple[float, float]] | None, noise: list[list[float]] | None,
         dist: RunDisturbances | None) -> list[Row]:
    """The integration loop: n steps of dt seconds; one row per guidance update."""
    guid_every = max(1, int(round(sc.integration_hz / sc.guidance_hz)))
    guid_dt = guid_every * dt
    airframe, wind, mission, limits = sc.airframe, sc.wind, sc.mission, sc.bank
    bias = sc.disturbances.airspeed_bias_m_s
    queue: deque = deque()  # telemetry samples in flight: (step seen, sample)
    cmds: deque = deque()  # bank commands in the autopilot's delay: (step applied, command)
    hold = HoldGains(throttle_trim=airframe.throttle_trim)
    state = start_state(sc.start_north_m, sc.start_east_m, sc.start_alt_m,
                        sc.start_heading_rad, airframe)
    m_n, m_e, m_vn, m_ve, v_d = seen = _sample(state, wind, sc, None, 0)
    applied = 0.0  # the bank command the autopilot is applying
    leg, memory, bank_cmd, ref_leg = 0, 0.0, 0.0, 0
    controls = Controls(0.0, 0.0, airframe.throttle_trim)
    rows: list[Row] = []
    zero2 = (0.0, 0.0)
    hold_every = max(1, int(round(sc.integration_hz / 10.0)))
    next_hold_k, pitch_c, thr = 0, 0.0, airframe.throttle_trim
    # guidance's own error is the recorded one with exact telemetry on the same path
    exact_same_ref = noise is None and dist is None and getattr(law, "turns", "") == "fillet"
    cos, sin = math.cos, math.sin
    for k in range(n):
        fresh = k % tel_every == 0
        if fresh:
            m_n, m_e, m_vn, m_ve, v_d = _sample(state, wind, sc, noise, k // tel_every)
            if dist is not None:
                i = k // tel_every
                queue.append((k + dist.latency_steps,
                              (m_n + dist.gps_n[i], m_e + dist.gps_e[i], m_vn, m_ve, v_d)))
        if dist is not None:  # guidance sees the newest sample whose latency has passed
            while queue and queue[0][0] <= k:
                seen = queue.popleft()[1]
            m_n, m_e, m_vn, m_ve, v_d = seen
        if k % guid_every == 0:
            # the wind estimate an autopilot would report: ground minus air velocity
            w_n = m_vn - (state.airspeed_m_s + bias) * cos(state.heading_rad)
            w_e = m_ve - (state.airspeed_m_s + bias) * sin(state.heading_rad)
            res = guidance_update(mission, leg, m_n, m_e, m_vn, m_ve, law, memory, bank_cmd,
                                  guid_dt, limits, w_n, w_e, sc.turn_radius_m)
            leg, memory, bank_cmd = res.error.leg_index, res.memory, res.bank_cmd_rad
            true_err, v_d = _true_error(res, state, sc, ref_leg, v_d, fresh and exact_same_ref)
            ref_leg = true_err.leg_index
            rows.append((state, true_err, bank_cmd, res.q1))
            if k >= next_hold_k:
                # the height/airspeed hold at 10 Hz, as ArduPlane's TECS pitch/throttle update
                pitch_c, thr = altitude_airspeed_hold(
                    -state.down_m, -v_d, state.airspeed_m_s + bias, sc.start_alt_m,
                    airframe.trim_airspeed_m_s, state.bank_rad, hold)
                next_hold_k = k + hold_every
            controls = Controls(bank_cmd, pitch_c, thr)
            if dist is not None:
                cmds.append((k + dist.roll_delay_steps, bank_cmd))
        if dist is not None:  # the autopilot applies the command after its delay, plus noise
            state, controls, applied = _disturbed(state, controls, dist, cmds, applied, k)
        state = step(state, controls, airframe, wind, dt, gusts[k] if gusts else zero2)
    return rows


def _sample(state: VehicleState, wind: WindParams, sc: Scenario,
            noise: list[list[float]] | None, i: int
            ) -> tuple[float, float, float, float, float]:
    """Telemetry sample i: (north m, east m, v_n m/s, v_e m/s, v_d m/s), measured with the
    scenario's noise, or (noise None: exact telemetry) the state itself, without building a
    Measurement."""
    if noise is not None:
        nz = noise[i]
        meas = measure(state, wind, sc.pos_sigma_m, sc.vel_sigma_m_s,
                       (nz[0], nz[1], nz[2], nz[3]))
        return (meas.north_m, meas.east_m, meas.v_n_m_s, meas.v_e_m_s, meas.v_d_m_s)
    m_vn, m_ve, v_d = ground_velocity(state, wind)
    return state.north_m, state.east_m, m_vn, m_ve, v_d


def _true_error(res: Any, state: VehicleState, sc: Scenario, ref_leg: int, v_d: float,
                reuse: bool) -> tuple[PathError, float]:
    """The recorded tracking error against the reference path, the same for every law: the
    mission with its turns filleted at the scenario's turn radius (what lqr, npfg, linear and
    lqr-paper fly; l1 switches legs early, ArduPlane's way, and is measured against the same
    arcs). It is guidance's own when it saw the exact state on the same path (reuse), else
    measured from the true state. Also the down velocity (m/s) the height hold then uses: the
    true one when measured again."""
    if reuse:
        return res.error, v_d
    v_n, v_e, v_d = ground_velocity(state, sc.wind)
    return (track_mission(sc.mission, ref_leg, state.north_m, state.east_m, v_n, v_e,
                          sc.turn_radius_m), v_d)


def _disturbed(state: VehicleState, controls: Controls, dist: RunDisturbances, cmds: deque,
               applied: float, k: int) -> tuple[VehicleState, Controls, float]:
    """Step k's state, controls and applied bank command (rad) under the disturbances: the
    autopilot applies the newest command whose roll delay has passed, plus its roll error."""
    while cmds and cmds[0][0] <= k:
        applied = cmds.popleft()[1]
    if dist.gusty:
        state = _gusted(state, dist, k)
    return state, controls._replace(bank_cmd_rad=applied + dist.roll_err[k]), applied


def _gusted(state: VehicleState, dist: RunDisturbances, k: int) -> VehicleState:
    """Step k's turbulence (airspeed axes turned to NED by the heading) and discrete gust,
    held over the step, as the state's gust velocity."""
    u, v = dist.turb_u[k], dist.turb_v[k]
    ch, sh = math.cos(state.heading_rad), math.sin(state.heading_rad)
    return state._replace(gust_n_m_s=u * ch - v * sh + dist.gust_n[k],
                          gust_e_m_s=u * sh + v * ch + dist.gust_e[k])


def _trace(rows: list[Row]) -> np.ndarray:
    """Unpack the recorded rows into the trace, with degrees and altitude-up at this edge, in
    one vectorised pass."""
    if not rows:
        return np.empty((0, len(TRACE_COLUMNS)))
    states, errors, cmds, q1s = zip(*rows, strict=True)
    n = len(rows)
    # fromiter over the flattened tuples: ten times faster than np.array on NamedTuples
    st = np.fromiter(chain.from_iterable(states), float, n * len(VehicleState._fields))
    st = st.reshape(n, -1)
    er = np.fromiter(chain.from_iterable(errors), float, n * len(PathError._fields))
    er = er.reshape(n, -1)

    def s_(name: str) -> np.ndarray:
        return st[:, VehicleState._fields.index(name)]

    def e_(name: str) -> np.ndarray:
        return er[:, PathError._fields.index(name)]

    trace = np.column_stack([
        s_("t_s"), s_("north_m"), s_("east_m"), -s_("down_m"),
        e_("path_course_rad") + e_("course_error_rad"), e_("ys_m"), e_("v_ys_m_s"),
        e_("leg_index"), np.asarray(cmds, float), s_("bank_rad"), np.asarray(q1s, float)])
    trace[:, 4] = np.degrees(np.angle(np.exp(1j * trace[:, 4])))
    trace[:, 8] = np.degrees(trace[:, 8])
    trace[:, 9] = np.degrees(trace[:, 9])
    return trace
