"""Guidance for a batch of runs (see companion.sim.batch)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from companion.core.guidance import guidance_update
from companion.core.laws import Law
from companion.core.path import track_mission
from companion.sim.scenario import Scenario


class BatchGuidance:
    """Each run's active leg, law memory and bank command."""

    def __init__(self, scs: Sequence[Scenario], laws: Sequence[Law]):
        self.scs, self.laws = list(scs), list(laws)
        r = len(scs)
        self.leg = np.zeros(r, int)
        self.ref_leg = np.zeros(r, int)
        self.memory = np.zeros(r)

    def update(self, meas, prev_bank: np.ndarray, dt: float, heading_rad: np.ndarray,
               airspeed_m_s: np.ndarray) -> np.ndarray:
        """One guidance step per run, as companion.sim.simulate: the wind estimate is the
        measured ground velocity minus the air velocity along the heading."""
        n, e, vn, ve = (np.asarray(x).tolist() for x in meas)
        out = np.empty(len(self.scs))
        prev = prev_bank.tolist()
        cos_h, sin_h = np.cos(heading_rad).tolist(), np.sin(heading_rad).tolist()
        va = np.asarray(airspeed_m_s).tolist()
        for i, (s, law) in enumerate(zip(self.scs, self.laws, strict=True)):
            w_n = vn[i] - va[i] * cos_h[i]
            w_e = ve[i] - va[i] * sin_h[i]
            res = guidance_update(s.mission, int(self.leg[i]), n[i], e[i], vn[i], ve[i], law,
                                  float(self.memory[i]), prev[i], dt, s.bank, w_n, w_e,
                                  s.turn_radius_m)
            self.leg[i] = res.error.leg_index
            self.memory[i] = res.memory
            out[i] = res.bank_cmd_rad
        return out

    def true_ys(self, n, e, vn, ve) -> np.ndarray:
        """ys against the reference path (the mission with its turn arcs), each run keeping
        its own reference leg, as companion.sim.simulate."""
        n, e, vn, ve = (np.asarray(x).tolist() for x in (n, e, vn, ve))
        out = np.empty(len(self.scs))
        for i, s in enumerate(self.scs):
            err = track_mission(s.mission, int(self.ref_leg[i]), n[i], e[i], vn[i], ve[i],
                                s.turn_radius_m)
            self.ref_leg[i] = err.leg_index
            out[i] = err.ys_m
        return out
