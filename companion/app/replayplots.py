"""``companion replay``'s figures, drawn with Pillow (:mod:`companion.app.rasterplot`; why
not matplotlib: there). What they show is what :mod:`companion.app.plots` shows for the other
commands (:mod:`companion.app.plotdata`): the ground track coloured by flight mode on the
path, with a zoomed inset of the start where the approach is small against the whole, and our
ys beside the autopilot's over time. Metres; east to the right, north up."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from companion.app import rasterplot as rp
from companion.app.plotdata import STYLES, path_polyline, thin, zoom_half_width
from companion.core.path import Mission

PATH_COLOR = (204, 204, 204)  # matplotlib's "0.6" at alpha 0.5 on white
PATH_LW_PT = 4.0
ZOOM_EDGE = (77, 77, 77)  # "0.3"
MARGIN = 0.05  # matplotlib's axes.xmargin / ymargin


def _max_ticks(ax: rp.Axes, tick_pt: float) -> tuple[int, int]:
    """matplotlib's "auto" tick counts: the axis length over 3 (x) or 2 (y) label heights,
    at most 9 intervals."""
    w_pt, h_pt = ax.w / rp.PX_PER_PT, ax.h / rp.PX_PER_PT
    return (max(1, min(9, math.floor(w_pt / (3 * tick_pt)))) + 1,
            max(1, min(9, math.floor(h_pt / (2 * tick_pt)))) + 1)


def _limits(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """The finite range of all values, widened by MARGIN of it on each side."""
    finite = [v[np.isfinite(v)] for v in values]
    allv = np.concatenate(finite) if finite else np.array([])
    if not allv.size:
        return -1.0, 1.0
    lo, hi = float(allv.min()), float(allv.max())
    pad = MARGIN * (hi - lo) if hi > lo else max(1.0, 0.1 * abs(lo))
    return lo - pad, hi + pad


def _draw_path(ax: rp.Axes, mission: Mission | None, label: bool) -> None:
    # wide and light beneath the tracks: the path reads as a corridor, the track as a line
    for i, (e, n) in enumerate(path_polyline(mission) if mission else []):
        ax.line(e, n, PATH_COLOR, PATH_LW_PT, label="path" if label and i == 0 else None)


def _draw_tracks(ax: rp.Axes, tracks: Sequence[tuple[str, np.ndarray, np.ndarray]],
                 label: bool) -> None:
    for k, (name, n, e) in enumerate(tracks):
        n, e = thin(n, e)
        ax.line(e, n, rp.color(k), *_lw_ls(k), label=name if label else None)
        if label:
            ax.marker(float(e[0]), float(n[0]), rp.color(k), 4.0)


def _lw_ls(k: int) -> tuple[float, str]:
    """Series k's line width (pt) and style (:data:`companion.app.plotdata.STYLES`)."""
    ls, lw = STYLES[k % len(STYLES)]
    return lw, ls


def _zoom_inset(ax: rp.Axes, mission: Mission,
                tracks: Sequence[tuple[str, np.ndarray, np.ndarray]]) -> None:
    """Where the approach (the first track's start, d0 from the path) is small against the
    figure (:func:`companion.app.plotdata.zoom_half_width`), an inset 8 d0 (at least 200 m)
    across around the start, and its outline on the main axes joined to the inset."""
    n0, e0 = float(tracks[0][1][0]), float(tracks[0][2][0])
    extent = max(ax.xlim[1] - ax.xlim[0], ax.ylim[1] - ax.ylim[0])
    half = zoom_half_width(mission, n0, e0, extent)
    if half is None:
        return
    # axes fraction (0.58, 0.06, 0.38, 0.38) from the lower left, made square about its centre
    side = round(0.38 * min(ax.w, ax.h))
    cx, cy = (0.58 + 0.19) * ax.w, (1 - 0.06 - 0.19) * ax.h
    box = (round(cx - side / 2), round(cy - side / 2), round(cx + side / 2), round(cy + side / 2))
    ins = rp.Axes(ax.area, box)
    ins.set_limits((e0 - half, e0 + half), (n0 - half, n0 + half))
    ticks = _max_ticks(ins, 6.0)
    ins.grid(ticks)
    _draw_path(ins, mission, label=False)
    _draw_tracks(ins, tracks, label=False)
    ins.finish(ticks, 6.0)
    ax.draw.text((0.5 * (box[0] + box[2]), box[1] - 0.4 * 7 * rp.PX_PER_PT),
                 f"start, {2 * half:.0f} m across", font=rp.font(7.0), fill=(0, 0, 0),
                 anchor="ms")
    (x0, y0), (x1, y1) = ax.to_px(np.array([e0 - half, e0 + half]),
                                  np.array([n0 + half, n0 - half]))
    w = max(1, round(0.8 * rp.PX_PER_PT))
    ax.draw.rectangle((x0, y0, x1, y1), outline=ZOOM_EDGE, width=w)
    # join the outline's corners to the inset's nearest ones
    for (ox, oy), (ix, iy) in (((x0, y1), (box[0], box[3])), ((x1, y0), (box[2], box[1]))):
        ax.draw.line((ox, oy, ix, iy), fill=ZOOM_EDGE, width=w)


def replay_track(out: Path, rows: dict[str, np.ndarray], mission: Mission | None) -> None:
    """track.png: the ground track by flight mode (one series per mode, NaN elsewhere), on
    the path (the mission, when there is one)."""
    modes = rows["mode"]
    tracks = []
    for name in sorted(set(modes.tolist())):
        sel = modes == name
        tracks.append((name, np.where(sel, rows["north_m"], np.nan),
                       np.where(sel, rows["east_m"], np.nan)))
    fig = rp.figure(7, 6)
    ax = rp.Axes(fig, rp.box_of(fig, 0.15, 0.97, 0.92, 0.1))
    poly = path_polyline(mission) if mission else []
    ax.equal_datalim(_limits([rows["east_m"]] + [p[0] for p in poly]),
                     _limits([rows["north_m"]] + [p[1] for p in poly]))
    ticks = _max_ticks(ax, 10.0)
    ax.grid(ticks)
    _draw_path(ax, mission, label=True)
    _draw_tracks(ax, tracks, label=True)
    if tracks and mission is not None:
        _zoom_inset(ax, mission, tracks)
    ax.finish(ticks, 10.0)
    ax.draw_legend(8.0)
    rp.labels(fig, ax, "east (m)", "north (m)", "replay: ground track by flight mode")
    rp.save(fig, out / "track.png")


def replay_ys(out: Path, rows: dict[str, np.ndarray]) -> None:
    """ys.png: our ys beside the autopilot's (our sign) over time; none when the log gives
    no path (an ys plot would be empty)."""
    if not np.isfinite(rows["ys_m"]).any():
        return
    t = rows["t_s"]
    series = [("ours", rows["ys_m"]), ("autopilot (our sign)", rows["autopilot_ys_m"])]
    fig = rp.figure(8, 4)
    ax = rp.Axes(fig, rp.box_of(fig, 0.11, 0.97, 0.92, 0.12))
    ax.set_limits(_limits([t]), _limits([y for _, y in series]))
    ticks = _max_ticks(ax, 10.0)
    ax.grid(ticks)
    for k, (label, y) in enumerate(series):
        tt, yy = thin(t, y)
        ax.line(tt, yy, rp.color(k), *_lw_ls(k), label=label)
    ax.finish(ticks, 10.0)
    ax.draw_legend(8.0)
    rp.labels(fig, ax, "time (s)", "ys (m, + right)",
              "replay: cross-track error, ours beside the autopilot's")
    rp.save(fig, out / "ys.png")


def replay_figures(out: Path, rows: dict[str, np.ndarray], mission: Mission | None) -> None:
    replay_track(out, rows, mission)
    replay_ys(out, rows)
