"""Offline closed loop in simulated time: the guidance core flying the point-mass vehicle.

No sockets, no sleeping, no clock: time advances by the integration step. The vehicle is
integrated at ``integration_hz``; telemetry is sampled (with optional noise) at
``telemetry_hz`` and held; guidance runs at ``guidance_hz`` on the latest sample. Height and
airspeed are held by the mock's TECS stand-in, as ArduPlane does while roll is forced.
Every random draw comes from ``numpy.random.default_rng(scenario.seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.guidance import guidance_update
from companion.laws import Law
from companion.metrics import tracking_metrics
from companion.path import PathError, track_mission
from companion.scenario import Scenario
from sitl_mock.dynamics import (
    Controls,
    VehicleState,
    ground_velocity,
    measure,
    start_state,
    step,
)
from sitl_mock.tecs import HoldGains, altitude_airspeed_hold

TRACE_COLUMNS = (
    "t_s", "north_m", "east_m", "alt_m", "course_deg", "ys_m", "v_ys_m_s", "leg",
    "bank_cmd_deg", "bank_deg", "q1",
)


@dataclass(frozen=True)
class SimResult:
    scenario: Scenario
    law_name: str
    trace: np.ndarray  # rows of TRACE_COLUMNS
    metrics: dict[str, Any]

    def column(self, name: str) -> np.ndarray:
        return self.trace[:, TRACE_COLUMNS.index(name)]


def run_scenario(sc: Scenario, law: Law | None = None) -> SimResult:
    law = law or sc.law()
    dt = 1.0 / sc.integration_hz
    n = int(round(sc.duration_s * sc.integration_hz))
    tel_every = max(1, int(round(sc.integration_hz / sc.telemetry_hz)))
    guid_every = max(1, int(round(sc.integration_hz / sc.guidance_hz)))
    guid_dt = guid_every * dt
    rng = np.random.default_rng(sc.seed)
    gust_on = sc.wind.gust_sigma_m_s > 0.0
    noise_on = sc.pos_sigma_m > 0.0 or sc.vel_sigma_m_s > 0.0
    gusts = [(a, b) for a, b in rng.standard_normal((n, 2)).tolist()] if gust_on else None
    noise = rng.standard_normal((n // tel_every + 1, 4)).tolist() if noise_on else None

    airframe, wind, mission, limits = sc.airframe, sc.wind, sc.mission, sc.bank
    hold = HoldGains(throttle_trim=airframe.throttle_trim)
    state = start_state(sc.start_north_m, sc.start_east_m, sc.start_alt_m,
                        sc.start_heading_rad, airframe)
    target_alt = sc.start_alt_m
    target_speed = airframe.trim_airspeed_m_s
    meas = measure(state, wind)
    leg, memory, bank_cmd = 0, 0.0, 0.0
    controls = Controls(0.0, 0.0, airframe.throttle_trim)
    rows: list[tuple[VehicleState, PathError, float, float]] = []
    zero2 = (0.0, 0.0)
    for k in range(n):
        fresh = k % tel_every == 0
        if fresh:
            if noise is not None:
                nz = noise[k // tel_every]
                meas = measure(state, wind, sc.pos_sigma_m, sc.vel_sigma_m_s,
                               (nz[0], nz[1], nz[2], nz[3]))
            else:
                meas = measure(state, wind)
        if k % guid_every == 0:
            res = guidance_update(mission, leg, meas.north_m, meas.east_m, meas.v_n_m_s,
                                  meas.v_e_m_s, law, memory, bank_cmd, guid_dt, limits)
            leg, memory, bank_cmd = res.error.leg_index, res.memory, res.bank_cmd_rad
            if fresh and noise is None:
                true_err = res.error
                v_d = meas.v_d_m_s
            else:
                v_n, v_e, v_d = ground_velocity(state, wind)
                true_err = track_mission(mission, leg, state.north_m, state.east_m, v_n, v_e)
            rows.append((state, true_err, bank_cmd, res.q1))
            pitch_c, thr = altitude_airspeed_hold(
                -state.down_m, -v_d, state.airspeed_m_s, target_alt, target_speed,
                state.bank_rad, hold)
            controls = Controls(bank_cmd, pitch_c, thr)
        state = step(state, controls, airframe, wind, dt, gusts[k] if gusts else zero2)
    return SimResult(sc, law.name, *_trace_and_metrics(sc, law.name, rows))


def _trace_and_metrics(
    sc: Scenario, law_name: str, rows: list[tuple[VehicleState, PathError, float, float]]
) -> tuple[np.ndarray, dict[str, Any]]:
    """Unpack the recorded (state, error, bank command, q1) rows into the trace, with degrees
    and altitude-up at this edge, in one vectorised pass after the run."""
    trace = np.array(
        [
            (st.t_s, st.north_m, st.east_m, -st.down_m, er.path_course_rad + er.course_error_rad,
             er.ys_m, er.v_ys_m_s, er.leg_index, cmd, st.bank_rad, q1)
            for st, er, cmd, q1 in rows
        ],
        float,
    ).reshape(-1, len(TRACE_COLUMNS))
    trace[:, 4] = np.degrees(np.angle(np.exp(1j * trace[:, 4])))
    trace[:, 8] = np.degrees(trace[:, 8])
    trace[:, 9] = np.degrees(trace[:, 9])
    return trace, scenario_metrics(sc, law_name, trace)


def scenario_metrics(sc: Scenario, law_name: str, trace: np.ndarray) -> dict[str, Any]:
    cols = TRACE_COLUMNS
    m = tracking_metrics(
        trace[:, cols.index("t_s")],
        trace[:, cols.index("ys_m")],
        np.radians(trace[:, cols.index("bank_deg")]),
        sc.settle_band_m,
        sc.steady_from_s,
    )
    return {"law": law_name, "scenario": sc.name, **m}
