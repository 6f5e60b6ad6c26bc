"""PNG figures (matplotlib, Agg). Imported only by the commands that draw: never by
``companion run``. Degrees and metres at this edge; east to the right, north up."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from companion.app.plotdata import path_polyline, zoom_half_width
from companion.app.plotdata import style as _style
from companion.app.plotdata import thin as _thin
from companion.core.path import Mission

# Figure + Agg canvas directly, without pyplot: no GUI backend probing and a faster import
# (replay's end-to-end time counts it).


def _figure(w: float, h: float) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    return fig, ax


def _draw_path(ax: Axes, mission: Mission) -> None:
    # wide and light beneath the tracks: the path reads as a corridor, the track as a line
    for i, (e, n) in enumerate(path_polyline(mission)):
        ax.plot(e, n, "-", color="0.6", lw=4.0, alpha=0.5, zorder=1,
                label="path" if i == 0 else None)


def _zoom_inset(ax: Axes, mission: Mission,
                tracks: Sequence[tuple[str, np.ndarray, np.ndarray]], colors: list[Any]) -> None:
    """Where the approach (the track's start, d0 from the path) is under a twentieth of the
    figure's extent, an inset 8 d0 (at least 200 m) across around the start shows it."""
    n0, e0 = float(tracks[0][1][0]), float(tracks[0][2][0])
    xl, yl = ax.get_xlim(), ax.get_ylim()
    half = zoom_half_width(mission, n0, e0, max(xl[1] - xl[0], yl[1] - yl[0]))
    if half is None:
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
