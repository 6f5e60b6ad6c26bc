import numpy as np
import pytest

from companion.core.metrics import tracking_metrics


def test_settle_overshoot_steady() -> None:
    t = np.arange(0, 10.0, 0.1)
    y = np.where(t < 2, 50 - 25 * t, np.where(t < 3, -2.0, 0.1))
    m = tracking_metrics(t, y, np.zeros_like(t), 1.0, 5.0)
    assert m["settle_time_s"] == pytest.approx(3.0)
    assert m["overshoot_m"] == pytest.approx(2.0)
    assert m["steady_max_abs_ys_m"] == pytest.approx(0.1)
    assert m["steady_mean_ys_m"] == pytest.approx(0.1)
    assert m["max_abs_ys_m"] == pytest.approx(50.0)


def test_never_settles_and_no_crossing() -> None:
    t = np.arange(0, 10.0, 0.1)
    y = 5.0 + 0 * t
    m = tracking_metrics(t, y, np.radians(np.full_like(t, 12.0)), 1.0, 5.0)
    assert m["settle_time_s"] is None
    assert m["overshoot_m"] == 0.0
    assert m["max_abs_bank_deg"] == pytest.approx(12.0)
    assert m["steady_rms_ys_m"] == pytest.approx(5.0)


def test_empty() -> None:
    m = tracking_metrics(np.array([]), np.array([]), np.array([]), 1.0, 0.0)
    assert m["max_abs_ys_m"] is None
