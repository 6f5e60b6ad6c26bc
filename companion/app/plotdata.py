"""What a plot shows, apart from how it is drawn: shared by the matplotlib figures
(:mod:`companion.app.plots`) and replay's Pillow figures (:mod:`companion.app.rasterplot`).
Metres, east and north; no plotting library imported here."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.core.path import Line, Mission, Orbit

MAX_POINTS = 4000

# series that may lie on top of one another stay visible: each next one thinner and in
# another dash pattern, so the ones beneath show through (matplotlib line styles, widths in pt)
STYLES = (("-", 2.4), ("--", 1.8), ("-.", 1.4), (":", 1.2), ("-", 0.8))


def style(k: int) -> dict[str, Any]:
    ls, lw = STYLES[k % len(STYLES)]
    return {"ls": ls, "lw": lw}


def thin(*arrays: np.ndarray) -> list[np.ndarray]:
    """Every k-th point so a series has at most MAX_POINTS (plots only)."""
    n = len(arrays[0])
    k = max(1, n // MAX_POINTS)
    return [np.asarray(a)[::k] for a in arrays]


def path_polyline(mission: Mission) -> list[tuple[np.ndarray, np.ndarray]]:
    """(east, north) arrays for each segment, for drawing."""
    out = []
    for seg in mission.segments:
        if isinstance(seg, Line):
            out.append((np.array([seg.e1_m, seg.e2_m]), np.array([seg.n1_m, seg.n2_m])))
        elif isinstance(seg, Orbit):
            a = np.linspace(0.0, 2.0 * np.pi, 361)
            out.append((seg.centre_e_m + seg.radius_m * np.sin(a),
                        seg.centre_n_m + seg.radius_m * np.cos(a)))
    return out


def distance_to_path(mission: Mission, n: float, e: float) -> float:
    """Distance (m) from (n, e) to the drawn path (its polylines)."""
    best = math.inf
    for pe, pn in path_polyline(mission):
        for k in range(len(pe) - 1):
            ax_, ay, bx, by = pe[k], pn[k], pe[k + 1], pn[k + 1]
            dx, dy = bx - ax_, by - ay
            len2 = dx * dx + dy * dy
            u = 0.0 if len2 == 0 else min(1.0, max(0.0, ((e - ax_) * dx + (n - ay) * dy) / len2))
            best = min(best, math.hypot(e - ax_ - u * dx, n - ay - u * dy))
    return best


def zoom_half_width(mission: Mission, n0: float, e0: float, extent_m: float) -> float | None:
    """Half the width (m) of the zoomed view around a track's start (n0, e0), d0 from the
    path: 4 d0, at least 100 m; None when that view would be over a tenth of the figure's
    extent (the approach is visible as it is) or the start is not finite."""
    if not (math.isfinite(n0) and math.isfinite(e0)):
        return None
    d0 = distance_to_path(mission, n0, e0)
    half = max(4.0 * d0, 100.0)
    if not math.isfinite(d0) or extent_m < 10.0 * half:
        return None
    return half
