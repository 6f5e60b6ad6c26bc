"""Random campaign axes: a distribution in place of a list of values.

In a campaign spec an axis is either a list (a grid, crossed with the other grid axes) or a
table naming a distribution; a family with random axes flies ``samples`` draws for every
combination of its grid axes (so the laws are compared on the same draws)::

    samples = 2500
    seed = 1
    [axes]
    wind_m_s = { dist = "uniform", lo = 0.0, hi = 10.0 }
    wind_from_deg = { dist = "uniform", lo = 0.0, hi = 360.0 }
    gps_sigma_m = { dist = "normal", mean = 0.3, sd = 0.05, lo = 0.0 }   # lo/hi: clipped
    latency_s = { dist = "loguniform", lo = 0.02, hi = 0.3 }
    turbulence = { dist = "choice", values = ["light", "moderate"] }

Draw j of axis ``name`` in family i is element j of one vector drawn from
``numpy.random.default_rng([seed, i, crc32(name)])``: it depends on the spec alone, never on
the order of flying or the number of workers.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.core.errors import InputError

DISTS = {"uniform": ("lo", "hi"), "normal": ("mean", "sd"), "loguniform": ("lo", "hi"),
         "choice": ("values",)}
OPTIONAL = {"normal": ("lo", "hi"), "choice": ("weights",)}


@dataclass(frozen=True)
class RandomAxis:
    dist: str
    args: tuple[tuple[str, Any], ...]

    def arg(self, key: str, default: Any = None) -> Any:
        return dict(self.args).get(key, default)

    def draw(self, seed: int, family_index: int, name: str, n: int) -> list[Any]:
        """n draws (plain Python values) for this axis of this family."""
        rng = np.random.default_rng([seed, family_index, zlib.crc32(name.encode())])
        d = self.dist
        if d == "uniform":
            x = rng.uniform(self.arg("lo"), self.arg("hi"), n)
        elif d == "loguniform":
            x = np.exp(rng.uniform(math.log(self.arg("lo")), math.log(self.arg("hi")), n))
        elif d == "normal":
            x = rng.normal(self.arg("mean"), self.arg("sd"), n)
            x = np.clip(x, self.arg("lo", -np.inf), self.arg("hi", np.inf))
        else:
            vals = list(self.arg("values"))
            w = self.arg("weights")
            p = None if w is None else np.asarray(w, float) / float(np.sum(w))
            return [vals[i] for i in rng.choice(len(vals), n, p=p).tolist()]
        return [float(v) for v in x.tolist()]


def _num(t: dict[str, Any], key: str, where: str, origin: str) -> float:
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"{origin}: {where}.{key} must be a finite number, not {v!r}")
    return float(v)


def parse_random_axis(t: dict[str, Any], where: str, origin: str) -> RandomAxis:
    """A distribution table -> RandomAxis, every argument checked (one-line InputError)."""
    d = t.get("dist")
    if d not in DISTS:
        raise InputError(f"{origin}: {where}.dist must be one of {', '.join(DISTS)}")
    allowed = {"dist", *DISTS[d], *OPTIONAL.get(d, ())}
    extra = sorted(set(t) - allowed)
    missing = [k for k in DISTS[d] if k not in t]
    if extra or missing:
        raise InputError(f"{origin}: {where}: a {d} axis takes {', '.join(sorted(allowed))}")
    if d == "choice":
        vals = t["values"]
        if not isinstance(vals, list) or not vals:
            raise InputError(f"{origin}: {where}.values must be a non-empty list")
        args: dict[str, Any] = {"values": tuple(vals)}
        if "weights" in t:
            w = t["weights"]
            if (not isinstance(w, list) or len(w) != len(vals)
                    or not all(isinstance(x, int | float) and x >= 0 for x in w) or not sum(w)):
                raise InputError(f"{origin}: {where}.weights: one non-negative number per value")
            args["weights"] = tuple(float(x) for x in w)
        return RandomAxis(d, tuple(args.items()))
    nums = {k: _num(t, k, where, origin) for k in allowed - {"dist"} if k in t}
    if d in ("uniform", "loguniform") and not nums["hi"] > nums["lo"]:
        raise InputError(f"{origin}: {where}: hi must be above lo")
    if d == "loguniform" and not nums["lo"] > 0.0:
        raise InputError(f"{origin}: {where}: a loguniform axis needs lo > 0")
    if d == "normal" and not nums["sd"] > 0.0:
        raise InputError(f"{origin}: {where}.sd must be > 0")
    return RandomAxis(d, tuple(sorted(nums.items())))
