"""PNG figures (matplotlib, Agg). Imported only by the commands that draw: never by
``companion run``. Degrees and metres at this edge; east to the right, north up."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from companion.core.path import Line, Mission, Orbit

# Figure + Agg canvas directly, without pyplot: no GUI backend probing and a faster import
# (replay's end-to-end time counts it).
MAX_POINTS = 4000


def _figure(w: float, h: float) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    return fig, ax


def _thin(*arrays: np.ndarray) -> list[np.ndarray]:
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


# series that may lie on top of one another stay visible: each next one thinner and in
# another dash pattern, so the ones beneath show through
STYLES = (("-", 2.4), ("--", 1.8), ("-.", 1.4), (":", 1.2), ("-", 0.8))


def _style(k: int) -> dict[str, Any]:
    ls, lw = STYLES[k % len(STYLES)]
    return {"ls": ls, "lw": lw}


def _draw_path(ax: Axes, mission: Mission) -> None:
    # wide and light beneath the tracks: the path reads as a corridor, the track as a line
    for i, (e, n) in enumerate(path_polyline(mission)):
        ax.plot(e, n, "-", color="0.6", lw=4.0, alpha=0.5, zorder=1,
                label="path" if i == 0 else None)


def _distance_to_path(mission: Mission, n: float, e: float) -> float:
    best = math.inf
    for pe, pn in path_polyline(mission):
        for k in range(len(pe) - 1):
            ax_, ay, bx, by = pe[k], pn[k], pe[k + 1], pn[k + 1]
            dx, dy = bx - ax_, by - ay
            len2 = dx * dx + dy * dy
            u = 0.0 if len2 == 0 else min(1.0, max(0.0, ((e - ax_) * dx + (n - ay) * dy) / len2))
            best = min(best, math.hypot(e - ax_ - u * dx, n - ay - u * dy))
    return best


def _zoom_inset(ax: Axes, mission: Mission,
                tracks: Sequence[tuple[str, np.ndarray, np.ndarray]], colors: list[Any]) -> None:
    """Where the approach (the track's start, d0 from the path) is under a twentieth of the
    figure's extent, an inset 8 d0 (at least 200 m) across around the start shows it."""
    n0, e0 = float(tracks[0][1][0]), float(tracks[0][2][0])
    if not (math.isfinite(n0) and math.isfinite(e0)):
        return
    d0 = _distance_to_path(mission, n0, e0)
    xl, yl = ax.get_xlim(), ax.get_ylim()
    extent = max(xl[1] - xl[0], yl[1] - yl[0])
    half = max(4.0 * d0, 100.0)
    if not math.isfinite(d0) or extent < 10.0 * half:
        return
    ins = ax.inset_axes((0.58, 0.06, 0.38, 0.38))
    _draw_path(ins, mission)
    for k, (_, n, e) in enumerate(tracks):
        n, e = _thin(n, e)
        ins.plot(e, n, color=colors[k], zorder=2, **_style(k))
    ins.set_xlim(e0 - half, e0 + half)
    ins.set_ylim(n0 - half, n0 + half)
    ins.set_aspect("equal", adjustable="box")
    ins.tick_params(labelsize=6)
    ins.set_title(f"start, {2 * half:.0f} m across", fontsize=7)
    ax.indicate_inset_zoom(ins, edgecolor="0.3")


def ground_track(
    path: Path, mission: Mission, tracks: Sequence[tuple[str, np.ndarray, np.ndarray]],
    title: str, zoom_to_tracks: bool = False,
) -> None:
    """tracks: (label, north_m, east_m)."""
    fig, ax = _figure(7, 6)
    _draw_path(ax, mission)
    colors: list[Any] = []
    for k, (label, n, e) in enumerate(tracks):
        n, e = _thin(n, e)
        (line,) = ax.plot(e, n, label=label, zorder=2, **_style(k))
        colors.append(line.get_color())
        ax.plot(e[:1], n[:1], "o", ms=4, color=colors[-1], zorder=3)
    if zoom_to_tracks and tracks:
        alln = np.concatenate([t[1] for t in tracks])
        alle = np.concatenate([t[2] for t in tracks])
        pad = 0.1 * max(np.ptp(alln), np.ptp(alle), 100.0)
        ax.set_xlim(alle.min() - pad, alle.max() + pad)
        ax.set_ylim(alln.min() - pad, alln.max() + pad)
    ax.set_aspect("equal", adjustable="box" if zoom_to_tracks else "datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")  # "best" scans every point: slow
    if tracks and not zoom_to_tracks:
        _zoom_inset(ax, mission, tracks, colors)
    # room on the left for tick labels of 5 digits and the axis label
    fig.subplots_adjust(left=0.15, right=0.97, top=0.92, bottom=0.1)
    # light zlib compression: a quarter of the drawing time, for files about 1.5x larger
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})


def time_series(
    path: Path, series: Sequence[tuple[str, np.ndarray, np.ndarray]], ylabel: str, title: str,
    ylim: tuple[float, float] | None = None, band: float | None = None,
) -> None:
    """series: (label, t_s, values)."""
    fig, ax = _figure(8, 4)
    for k, (label, t, y) in enumerate(series):
        t, y = _thin(t, y)
        ax.plot(t, y, label=label, **_style(k))
    if band is not None:
        ax.axhspan(-band, band, color="g", alpha=0.08, label=f"+/-{band:g} m")
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")  # "best" scans every point: slow
    fig.subplots_adjust(left=0.11, right=0.97, top=0.92, bottom=0.12)
    # light zlib compression: a quarter of the drawing time, for files about 1.5x larger
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})


def replay_figures(out: Path, rows: dict[str, np.ndarray], mission: Mission | None) -> None:
    """``companion replay``: the ground track coloured by flight mode, on the mission; our ys
    beside the autopilot's over time."""
    replay_track(out, rows, mission)
    replay_ys(out, rows)


def replay_track(out: Path, rows: dict[str, np.ndarray], mission: Mission | None) -> None:
    """track.png of :func:`replay_figures`."""
    modes = rows["mode"]
    tracks = []
    for name in sorted(set(modes.tolist())):
        sel = modes == name
        tracks.append((name, np.where(sel, rows["north_m"], np.nan),
                       np.where(sel, rows["east_m"], np.nan)))
    ground_track(out / "track.png", mission or Mission((Line(0.0, 0.0, 0.0, 0.0),)), tracks,
                 "replay: ground track by flight mode")


def replay_ys(out: Path, rows: dict[str, np.ndarray]) -> None:
    """ys.png of :func:`replay_figures` (none when the log gives no path)."""
    if not np.isfinite(rows["ys_m"]).any():
        return  # no path in this log (no mission, no targets): an ys plot would be empty
    time_series(out / "ys.png", [("ours", rows["t_s"], rows["ys_m"]),
                                 ("autopilot (our sign)", rows["t_s"], rows["autopilot_ys_m"])],
                "ys (m, + right)", "replay: cross-track error, ours beside the autopilot's")
