"""Line charts drawn with Pillow: replay's figures, in a few hundredths of a second.

Why not matplotlib here: ``companion replay`` is measured end to end against
``mavlogdump.py`` on the same log, and a fresh process that only imports matplotlib and
saves one small figure takes 0.57 CPU-s on the project's 2-core machine (bench/bench_replay.py),
more than the whole budget of a replay at 5x mavlogdump's speed (0.44 s on the dronekit tlog).
Pillow (a dependency of matplotlib, so nothing new is installed) imports in 0.02 s. The
figures keep matplotlib's look: its sizes (inches at 100 dpi), font (DejaVu Sans, shipped with
matplotlib; Pillow's own font otherwise), tab10 colours, dash patterns, tick spacing and
margins. Drawn at ``SUPERSAMPLE`` times the size and reduced with a box filter: that is the
antialiasing.

Coordinates: data (x right, y up) -> pixels (x right, y down) of an axes box; a line leaving
the box is clipped by drawing it on the box's own image.
"""

from __future__ import annotations

import importlib.util
import math
import struct
import zlib
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

DPI = 100
SUPERSAMPLE = 2
PX_PER_PT = DPI / 72.0 * SUPERSAMPLE
# matplotlib's tab10 cycle
COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
          (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
# matplotlib's dash patterns (lines.dashed_pattern etc.), in line widths: on, off, ...
DASHES = {"-": (), "--": (3.7, 1.6), "-.": (6.4, 1.6, 1.0, 1.6), ":": (1.0, 1.65)}
GRID = (235, 235, 235)  # matplotlib's grid at alpha 0.3 on white
TICK_LEN_PT = 3.5
FRAME_PT = 0.8

Color = tuple[int, int, int]


@lru_cache(maxsize=16)
def font(size_pt: float) -> Any:
    """DejaVu Sans (matplotlib's font, from its package data, without importing it) at
    size_pt points, else Pillow's built-in font."""
    px = max(1, round(size_pt * PX_PER_PT))
    spec = importlib.util.find_spec("matplotlib")
    if spec is not None and spec.origin:
        ttf = Path(spec.origin).parent / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
        if ttf.exists():
            return ImageFont.truetype(str(ttf), px)
    return ImageFont.load_default(px)


def nice_ticks(lo: float, hi: float, max_ticks: int) -> tuple[np.ndarray, float]:
    """Tick values inside [lo, hi] and their step: the smallest of 1, 2, 2.5, 5 x 10^k that
    is at least the span over max_ticks - 1 intervals, or the next finer one while that
    leaves fewer than two ticks inside (matplotlib's MaxNLocator)."""
    span = hi - lo
    if not (math.isfinite(span) and span > 0):
        return np.array([lo]), 1.0
    raw = span / max(1, max_ticks - 1)
    exp = math.floor(math.log10(raw))
    steps = [m * 10.0 ** e for e in (exp - 1, exp) for m in (1.0, 2.0, 2.5, 5.0)]
    steps.append(10.0 ** (exp + 1))
    k = next(i for i, st in enumerate(steps) if st >= raw * (1 - 1e-12))
    for step in steps[k::-1]:
        ticks = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step
        if ticks.size >= 2:
            break
    return ticks, step


def tick_label(v: float, step: float) -> str:
    """v with as many decimals as the step needs; matplotlib's minus sign."""
    dec = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if step > 0 and abs(round(step / 10.0 ** -dec) * 10.0 ** -dec - step) > 1e-9 * step:
        dec += 1  # 2.5 x 10^k needs one more
    s = f"{0.0 if abs(v) < 1e-9 * max(step, 1e-300) else v:.{dec}f}"
    return s.replace("-", "\u2212")


def dash_pieces(xy: np.ndarray, pattern: tuple[float, ...]) -> list[np.ndarray]:
    """The drawn ('on') pieces of the polyline xy (N x 2, px) under a dash pattern of
    on/off lengths (px), the pattern running on along the whole line."""
    if not pattern or len(xy) < 2:
        return [xy]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    period = float(sum(pattern))
    starts = np.concatenate([[0.0], np.cumsum(pattern)[:-1]])
    n_per = int(s[-1] // period) + 1
    bounds = (np.arange(n_per)[:, None] * period + starts[None, :]).ravel()
    pos = np.union1d(s, bounds[bounds < s[-1]])
    pts = np.column_stack([np.interp(pos, s, xy[:, 0]), np.interp(pos, s, xy[:, 1])])
    mid = 0.5 * (pos[:-1] + pos[1:])
    on = (np.searchsorted(bounds, mid, side="right") - 1) % len(pattern) % 2 == 0
    edges = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
    out = []
    for a, b in zip(np.concatenate([[0], edges]), np.concatenate([edges, [on.size]]),
                    strict=True):
        if on[a]:
            out.append(pts[a: b + 1])
    return out


def finite_runs(x: np.ndarray, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The runs of consecutive points where both x and y are finite (a NaN breaks a line)."""
    ok = np.isfinite(x) & np.isfinite(y)
    edges = np.flatnonzero(np.diff(ok.astype(np.int8))) + 1
    out = []
    for a, b in zip(np.concatenate([[0], edges]), np.concatenate([edges, [ok.size]]),
                    strict=True):
        if ok.size and ok[a]:
            out.append((x[a:b], y[a:b]))
    return out


def text_image(s: str, size_pt: float, color: Color = (0, 0, 0)) -> Image.Image:
    """A transparent image of the text s, to paste rotated (a y label)."""
    f = font(size_pt)
    left, top, right, bottom = f.getbbox(s)
    img = Image.new("RGBA", (right - left + 2, bottom - top + 2), (255, 255, 255, 0))
    ImageDraw.Draw(img).text((1 - left, 1 - top), s, font=f, fill=color)
    return img


class Axes:
    """One axes box (pixels of ``canvas``: left, top, right, bottom) with data limits; data
    is drawn on the box's own image (clipped), pasted back by :meth:`finish`."""

    def __init__(self, canvas: Image.Image, box: tuple[int, int, int, int]) -> None:
        self.canvas = canvas
        self.box = box
        self.w, self.h = box[2] - box[0], box[3] - box[1]
        self.area = Image.new("RGB", (self.w, self.h), (255, 255, 255))
        self.draw = ImageDraw.Draw(self.area)
        self.xlim = (0.0, 1.0)
        self.ylim = (0.0, 1.0)
        self.legend: list[tuple[str, Color, float, str]] = []
        self.ytick_px = 0.0  # how far the y tick labels reach left of the frame

    def set_limits(self, xlim: tuple[float, float], ylim: tuple[float, float]) -> None:
        self.xlim, self.ylim = xlim, ylim

    def equal_datalim(self, xlim: tuple[float, float], ylim: tuple[float, float]) -> None:
        """Limits that contain xlim and ylim with one metre per pixel on both axes (the
        smaller range widened about its centre: matplotlib's aspect "equal", "datalim")."""
        sx = (xlim[1] - xlim[0]) / self.w
        sy = (ylim[1] - ylim[0]) / self.h
        s = max(sx, sy)
        cx, cy = 0.5 * (xlim[0] + xlim[1]), 0.5 * (ylim[0] + ylim[1])
        self.set_limits((cx - 0.5 * s * self.w, cx + 0.5 * s * self.w),
                        (cy - 0.5 * s * self.h, cy + 0.5 * s * self.h))

    def to_px(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        px = (np.asarray(x, float) - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.w
        py = (self.ylim[1] - np.asarray(y, float)) / (self.ylim[1] - self.ylim[0]) * self.h
        # far outside the box: bounded so the drawing's integers cannot overflow
        return np.clip(np.column_stack([px, py]), -1e6, 1e6)

    def line(self, x: np.ndarray, y: np.ndarray, color: Color, lw_pt: float, ls: str = "-",
             label: str | None = None) -> None:
        width = max(1, round(lw_pt * PX_PER_PT))
        pattern = tuple(v * lw_pt * PX_PER_PT for v in DASHES[ls])
        for rx, ry in finite_runs(np.asarray(x, float), np.asarray(y, float)):
            for piece in dash_pieces(self.to_px(rx, ry), pattern):
                if len(piece) == 1:
                    piece = np.vstack([piece, piece])
                # round joints (Pillow draws one pie slice per vertex, in Python) where a
                # corner could show a notch: a dense track's joints are a pixel apart
                joint = "curve" if width > 2 and len(piece) < 64 else None
                self.draw.line(piece.ravel().tolist(), fill=color, width=width, joint=joint)
        if label is not None:
            self.legend.append((label, color, lw_pt, ls))

    def marker(self, x: float, y: float, color: Color, size_pt: float) -> None:
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        (px, py), = self.to_px(np.array([x]), np.array([y]))
        r = 0.5 * size_pt * PX_PER_PT
        self.draw.ellipse((px - r, py - r, px + r, py + r), fill=color)

    def grid(self, max_ticks: tuple[int, int]) -> None:
        xt, _ = nice_ticks(*self.xlim, max_ticks[0])
        yt, _ = nice_ticks(*self.ylim, max_ticks[1])
        w = max(1, round(0.8 * PX_PER_PT))
        for px, _ in self.to_px(xt, np.zeros(xt.size)):
            self.draw.line((px, 0, px, self.h), fill=GRID, width=w)
        for _, py in self.to_px(np.zeros(yt.size), yt):
            self.draw.line((0, py, self.w, py), fill=GRID, width=w)

    def finish(self, max_ticks: tuple[int, int], tick_pt: float) -> None:
        """Paste the data on the canvas; the frame, the ticks and their labels around it."""
        l_, t_, r_, b_ = self.box
        self.canvas.paste(self.area, (l_, t_))
        d = ImageDraw.Draw(self.canvas)
        fw = max(1, round(FRAME_PT * PX_PER_PT))
        d.rectangle((l_, t_, r_, b_), outline=(0, 0, 0), width=fw)
        tl = TICK_LEN_PT * PX_PER_PT
        f = font(tick_pt)
        xt, xs = nice_ticks(*self.xlim, max_ticks[0])
        for v, (px, _) in zip(xt, self.to_px(xt, np.zeros(xt.size)), strict=True):
            d.line((l_ + px, b_, l_ + px, b_ + tl), fill=(0, 0, 0), width=fw)
            d.text((l_ + px, b_ + 1.6 * tl), tick_label(v, xs), font=f, fill=(0, 0, 0),
                   anchor="mt")
        yt, ys = nice_ticks(*self.ylim, max_ticks[1])
        for v, (_, py) in zip(yt, self.to_px(np.zeros(yt.size), yt), strict=True):
            d.line((l_ - tl, t_ + py, l_, t_ + py), fill=(0, 0, 0), width=fw)
            text = tick_label(v, ys)
            d.text((l_ - 1.6 * tl, t_ + py), text, font=f, fill=(0, 0, 0), anchor="rm")
            self.ytick_px = max(self.ytick_px, 1.6 * tl + f.getlength(text))

    def draw_legend(self, size_pt: float) -> None:
        """The legend, framed, in the upper right corner of the box (on the canvas)."""
        if not self.legend:
            return
        f = font(size_pt)
        em = size_pt * PX_PER_PT
        row = 1.4 * em
        handle = 2.0 * em
        text_w = max(f.getlength(label) for label, *_ in self.legend)
        w = 0.8 * em + handle + 0.8 * em + text_w + 0.8 * em
        h = 0.8 * em + row * len(self.legend)
        r_, t_ = self.box[2] - 0.5 * em, self.box[1] + 0.5 * em
        d = ImageDraw.Draw(self.canvas)
        d.rounded_rectangle((r_ - w, t_, r_, t_ + h), radius=0.3 * em, fill=(255, 255, 255),
                            outline=(204, 204, 204), width=max(1, round(0.8 * PX_PER_PT)))
        for k, (label, color, lw_pt, ls) in enumerate(self.legend):
            y = t_ + 0.4 * em + row * (k + 0.5)
            x0 = r_ - w + 0.8 * em
            xy = np.array([[x0, y], [x0 + handle, y]])
            pattern = tuple(v * lw_pt * PX_PER_PT for v in DASHES[ls])
            for piece in dash_pieces(xy, pattern):
                d.line(piece.ravel().tolist(), fill=color,
                       width=max(1, round(lw_pt * PX_PER_PT)))
            d.text((x0 + handle + 0.8 * em, y), label, font=f, fill=(0, 0, 0), anchor="lm")


def figure(w_in: float, h_in: float) -> Image.Image:
    return Image.new("RGB", (round(w_in * DPI * SUPERSAMPLE), round(h_in * DPI * SUPERSAMPLE)),
                     (255, 255, 255))


def box_of(fig: Image.Image, left: float, right: float, top: float,
           bottom: float) -> tuple[int, int, int, int]:
    """An axes box from figure fractions (matplotlib's subplots_adjust: from the lower left)."""
    return (round(left * fig.width), round((1 - top) * fig.height),
            round(right * fig.width), round((1 - bottom) * fig.height))


def labels(fig: Image.Image, ax: Axes, xlabel: str, ylabel: str, title: str,
           size_pt: float = 10.0, title_pt: float = 12.0) -> None:
    """Axis labels and title of ``ax`` on the figure (after :meth:`Axes.finish`); the y
    label rotated, left of the tick labels."""
    d = ImageDraw.Draw(fig)
    l_, t_, r_, b_ = ax.box
    em = size_pt * PX_PER_PT
    d.text((0.5 * (l_ + r_), b_ + 2.4 * em), xlabel, font=font(size_pt), fill=(0, 0, 0),
           anchor="mt")
    d.text((0.5 * (l_ + r_), t_ - 0.5 * title_pt * PX_PER_PT), title, font=font(title_pt),
           fill=(0, 0, 0), anchor="ms")
    img = text_image(ylabel, size_pt).rotate(90, expand=True)
    x = max(0, round(l_ - ax.ytick_px - 0.5 * em - img.width))
    fig.paste(img, (x, round(0.5 * (t_ + b_) - 0.5 * img.height)), img)


def png_bytes(img: Image.Image) -> bytes:
    """An RGB image as a PNG file (ISO/IEC 15948: signature, IHDR, one IDAT of zlib-deflated
    rows each with filter type 0, IEND; every chunk with its CRC-32). Written here, not by
    Pillow's PngImagePlugin: its import and adaptive filtering took 20 ms a figure, this
    takes 4 ms for a smaller file (line art on white deflates well unfiltered)."""
    rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    h, w = rgb.shape[:2]
    rows = np.zeros((h, 1 + 3 * w), dtype=np.uint8)  # a 0 (no filter) before each row
    rows[:, 1:] = rgb.reshape(h, 3 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)  # 8-bit RGB, deflate, no interlace
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), 3)) + chunk(b"IEND", b""))


def save(fig: Image.Image, path: Path) -> None:
    path.write_bytes(png_bytes(fig.reduce(SUPERSAMPLE)))


def color(k: int) -> Color:
    return COLORS[k % len(COLORS)]
