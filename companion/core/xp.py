"""Two numeric namespaces with one interface, so a law is written once (pure).

Law and geometry code that takes ``xp`` evaluates on floats with :data:`SCALAR` (``math`` and
plain conditionals: what flies, at its speed) and on numpy arrays of runs with :data:`NUMPY`
(the batched campaigns, companion.sim.batch). The rules that make one text serve both:
data-dependent choices are ``xp.where(cond, a, b)`` (both sides are evaluated, so each side
must be safe for every input: guard square roots, divisions and arcsines), boolean
combinations use ``&``, ``|`` and ``~``-free comparisons, and only *parameters* (a law's
configuration, uniform over a batch) may steer a Python ``if``. The one exception:
``if xp.any(mask):`` / ``if xp.all(mask):`` may skip the work of a branch that no element
takes (e.g. the excess-wind law when no run is in excess wind). The result is the same as
evaluating it and discarding it with ``xp.where``; floats skip it whenever it is not taken,
arrays only when no run takes it, so neither pays for a branch nobody uses.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _minimum(a: Any, b: Any) -> Any:
    return a if a < b else b


def _maximum(a: Any, b: Any) -> Any:
    return a if a > b else b


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    return lo if x < lo else (hi if x > hi else x)


class Ops:
    """The namespace interface (see the module docstring)."""

    name: str
    sqrt: Any
    sin: Any
    cos: Any
    tan: Any
    atan: Any
    atan2: Any
    asin: Any
    exp: Any
    hypot: Any
    abs: Any
    floor: Any
    isfinite: Any
    where: Any
    minimum: Any
    maximum: Any
    clip: Any
    any: Any
    all: Any


class _ScalarOps(Ops):
    name = "scalar"
    sqrt = staticmethod(math.sqrt)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    tan = staticmethod(math.tan)
    atan = staticmethod(math.atan)
    atan2 = staticmethod(math.atan2)
    asin = staticmethod(math.asin)
    exp = staticmethod(math.exp)
    hypot = staticmethod(math.hypot)
    abs = staticmethod(abs)
    floor = staticmethod(math.floor)
    isfinite = staticmethod(math.isfinite)
    where = staticmethod(_where)
    minimum = staticmethod(_minimum)
    maximum = staticmethod(_maximum)
    clip = staticmethod(_clip)
    any = staticmethod(bool)
    all = staticmethod(bool)


class _NumpyOps(Ops):
    name = "numpy"
    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    tan = staticmethod(np.tan)
    atan = staticmethod(np.arctan)
    atan2 = staticmethod(np.arctan2)
    asin = staticmethod(np.arcsin)
    exp = staticmethod(np.exp)
    hypot = staticmethod(np.hypot)
    abs = staticmethod(np.abs)
    floor = staticmethod(np.floor)
    isfinite = staticmethod(np.isfinite)
    where = staticmethod(np.where)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    clip = staticmethod(np.clip)
    any = staticmethod(np.any)
    all = staticmethod(np.all)


SCALAR: Ops = _ScalarOps()
NUMPY: Ops = _NumpyOps()
