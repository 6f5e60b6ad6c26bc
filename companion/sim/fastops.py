"""The numpy namespace of :mod:`companion.core.xp` with cheaper sin, cos and hypot, for the
batched campaigns (companion.sim.batch, companion.sim.batchguide).

Why: on this project's machines numpy evaluates float64 ``sin`` and ``cos`` element by element
through the C library (about 5-15 ns an element, more for larger arguments), and ``hypot``
likewise (about 7 ns), while ``tan`` has a vectorised kernel (about 1.5 ns). With
t = tan(x / 2) (Weierstrass substitution; x / 2 is exact),

    sin x = 2 t / (1 + t^2),    cos x = (1 - t^2) / (1 + t^2),

and hypot(a, b) = sqrt(a^2 + b^2) (no overflow or underflow at the magnitudes of a flight:
metres and metres per second). Each agrees with the C library to a few units in the last
place (absolute error <= 4.5e-16 on sin and cos over |x| <= 1e4, checked in
tests/test_batch.py); a batch still equals the same runs flown one by one with ``math``
(companion.sim.simulate) to 1e-9. Python floats (a law's parameters, e.g. sin of its capture
angle) go to ``math``, exactly as in flight.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.core.xp import NUMPY, Ops

_tan = np.tan


def sincos(x: Any) -> tuple[Any, Any]:
    """(sin x, cos x) of an array from one vectorised tan (module docstring)."""
    t = _tan(0.5 * x)
    t2 = t * t
    d = 1.0 + t2
    return (t + t) / d, (1.0 - t2) / d


def _sin(x: Any) -> Any:
    if isinstance(x, float | int):
        return math.sin(x)
    t = _tan(0.5 * x)
    return (t + t) / (1.0 + t * t)


def _cos(x: Any) -> Any:
    if isinstance(x, float | int):
        return math.cos(x)
    t = _tan(0.5 * x)
    t2 = t * t
    return (1.0 - t2) / (1.0 + t2)


def _hypot(a: Any, b: Any) -> Any:
    if isinstance(a, float | int) and isinstance(b, float | int):
        return math.hypot(a, b)
    return np.sqrt(a * a + b * b)


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    return np.minimum(np.maximum(x, lo), hi)


class _FastNumpyOps(type(NUMPY)):  # type: ignore[misc]
    name = "numpy-fast"
    sin = staticmethod(_sin)
    cos = staticmethod(_cos)
    hypot = staticmethod(_hypot)
    clip = staticmethod(_clip)


FAST: Ops = _FastNumpyOps()
