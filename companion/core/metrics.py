"""Tracking metrics of a run (pure, numpy), the keys every report and test uses.

max_abs_ys_m        largest |ys| over the run
settle_time_s       earliest time after which |ys| stays within the settle band (None: never)
steady_*_ys_m       max |ys|, mean ys (signed), RMS ys over the steady window [t0, end]
overshoot_m         largest excursion past the path to the side opposite the initial error,
                    after the first crossing (0 if it never crosses)
max_abs_bank_deg    largest |bank| actually flown
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def tracking_metrics(
    t_s: np.ndarray,
    ys_m: np.ndarray,
    bank_rad: np.ndarray,
    settle_band_m: float,
    steady_from_s: float,
) -> dict[str, Any]:
    t = np.asarray(t_s, float)
    y = np.asarray(ys_m, float)
    if t.size == 0:
        return {
            "duration_s": 0.0, "max_abs_ys_m": None, "settle_time_s": None,
            "steady_max_abs_ys_m": None, "steady_mean_ys_m": None, "steady_rms_ys_m": None,
            "overshoot_m": None, "max_abs_bank_deg": None,
        }
    absy = np.abs(y)
    outside = np.nonzero(absy > settle_band_m)[0]
    if outside.size == 0:
        settle: float | None = float(t[0])
    elif outside[-1] == y.size - 1:
        settle = None
    else:
        settle = float(t[outside[-1] + 1])
    steady = y[t >= steady_from_s]
    if steady.size == 0:
        steady = y[-1:]
    y0 = y[0]
    overshoot = 0.0
    if y0 != 0.0:
        s = math.copysign(1.0, y0)
        crossed = np.nonzero(s * y <= 0.0)[0]
        if crossed.size:
            overshoot = float(max(0.0, np.max(-s * y[crossed[0]:])))
    return {
        "duration_s": float(t[-1] - t[0]),
        "max_abs_ys_m": float(np.max(absy)),
        "settle_time_s": settle,
        "steady_max_abs_ys_m": float(np.max(np.abs(steady))),
        "steady_mean_ys_m": float(np.mean(steady)),
        "steady_rms_ys_m": float(np.sqrt(np.mean(steady * steady))),
        "overshoot_m": overshoot,
        "max_abs_bank_deg": float(np.degrees(np.max(np.abs(bank_rad)))) if len(bank_rad) else None,
    }
