"""Replay's Pillow figures (companion.app.rasterplot): ticks as matplotlib places them, dashes
of the right lengths, lines broken at NaN and clipped to their axes."""

from __future__ import annotations

import numpy as np
import pytest

from companion.app import rasterplot as rp

ticker = pytest.importorskip("matplotlib.ticker")


def test_ticks_are_matplotlibs() -> None:
    rng = np.random.default_rng(14)
    for _ in range(300):
        lo = float(rng.uniform(-1e4, 1e4))
        hi = lo + float(10.0 ** rng.uniform(-2, 4))
        n = int(rng.integers(3, 11))
        ours, _ = rp.nice_ticks(lo, hi, n)
        loc = ticker.MaxNLocator(nbins=n - 1, steps=[1, 2, 2.5, 5, 10])
        theirs = loc.tick_values(lo, hi)
        theirs = theirs[(theirs >= lo - 1e-9 * abs(hi - lo)) & (theirs <= hi + 1e-9 * (hi - lo))]
        np.testing.assert_allclose(ours, theirs, atol=1e-9 * (hi - lo), err_msg=f"{lo} {hi} {n}")


def test_tick_labels_carry_the_steps_decimals() -> None:
    assert [rp.tick_label(v, 2.5) for v in (-5.0, 0.0, 2.5)] == ["\u22125.0", "0.0", "2.5"]
    assert rp.tick_label(-3000.0, 1000.0) == "\u22123000"
    assert rp.tick_label(0.25, 0.05) == "0.25"
    assert rp.tick_label(1e-17, 0.1) == "0.0"  # no "-0.0" from rounding


def test_dashes_cover_the_on_fraction_of_the_line() -> None:
    # a 1000 px polyline in three bends, pattern 6 on / 4 off: 100 periods, 600 px drawn
    xy = np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 400.0], [0.0, 400.0]])
    pieces = rp.dash_pieces(xy, (6.0, 4.0))
    drawn = sum(float(np.hypot(*np.diff(p, axis=0).T).sum()) for p in pieces)
    assert len(pieces) == 100
    assert drawn == pytest.approx(600.0, abs=1e-9)
    # a dash that runs round a corner keeps the corner
    assert any((np.abs(p - [300.0, 0.0]).sum(axis=1) < 1e-9).any() for p in pieces)


def test_nan_breaks_a_line_into_finite_runs() -> None:
    x = np.array([0.0, 1.0, np.nan, 3.0, 4.0, 5.0, np.nan])
    y = np.arange(7.0)
    runs = rp.finite_runs(x, y)
    assert [r[0].tolist() for r in runs] == [[0.0, 1.0], [3.0, 4.0, 5.0]]


def test_a_line_is_drawn_where_its_data_is_and_clipped_to_its_axes() -> None:
    fig = rp.figure(2, 2)  # 400 x 400 px drawn (200 x 200 saved)
    ax = rp.Axes(fig, (100, 100, 300, 300))
    ax.set_limits((0.0, 10.0), (0.0, 10.0))
    # a horizontal line at y = 5 from x = -10 to 20: beyond the box on both sides
    ax.line(np.array([-10.0, 20.0]), np.array([5.0, 5.0]), (255, 0, 0), 1.0)
    ax.finish((3, 3), 6.0)
    a = np.asarray(fig)
    red = (a[:, :, 0] == 255) & (a[:, :, 1] == 0)
    rows, cols = np.nonzero(red)
    assert abs(rows.mean() - 200.0) <= 2.0  # y = 5 is the box's middle row
    assert cols.min() >= 100 and cols.max() <= 300  # nothing outside the box
    assert cols.max() - cols.min() >= 190


def test_png_is_read_back_pixel_for_pixel_by_pillow(tmp_path) -> None:
    from PIL import Image

    rng = np.random.default_rng(9)
    src = Image.fromarray(rng.integers(0, 256, (37, 53, 3), dtype=np.uint8), "RGB")
    path = tmp_path / "x.png"
    path.write_bytes(rp.png_bytes(src))
    with Image.open(path) as back:
        back.load()
        assert back.format == "PNG" and back.mode == "RGB" and back.size == (53, 37)
        assert np.array_equal(np.asarray(back), np.asarray(src))
