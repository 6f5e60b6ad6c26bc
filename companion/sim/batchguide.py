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
        self.memory = np.zeros(r)

    def update(self, meas, prev_bank: np.ndarray, dt: float) -> np.ndarray:
        n, e, vn, ve = (np.asarray(x).tolist() for x in meas)
        out = np.empty(len(self.scs))
        prev = prev_bank.tolist()
        for i, (s, law) in enumerate(zip(self.scs, self.laws, strict=True)):
            res = guidance_update(s.mission, int(self.leg[i]), n[i], e[i], vn[i], ve[i], law,
                                  float(self.memory[i]), prev[i], dt, s.bank)
            self.leg[i] = res.error.leg_index
            self.memory[i] = res.memory
            out[i] = res.bank_cmd_rad
        return out

    def true_ys(self, n, e, vn, ve) -> np.ndarray:
        n, e, vn, ve = (np.asarray(x).tolist() for x in (n, e, vn, ve))
        return np.array([track_mission(s.mission, int(self.leg[i]), n[i], e[i], vn[i],
                                       ve[i]).ys_m for i, s in enumerate(self.scs)])
