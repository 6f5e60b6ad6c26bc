"""``companion campaign SPEC.toml --out DIR``: a grid of scenario families flown offline.

Every run is a scenario built from the spec, flown in batches (companion.sim.batch: the same
result as :func:`companion.sim.simulate.run_scenario`, many runs at once) spread over the
machine's cores (``--jobs``, default all) or a Dask cluster (``--scheduler``). Outputs in DIR:

runs.csv / runs.json    one row per run: family, run id, every axis value, the metrics below
                        (runs.parquet too when pyarrow is installed)
summary.json / .md      per family and law: runs, worst and median of each metric, the count of
                        full-swing bank reversals and of never-settled runs; summary.md ends
                        with the percentile table of stats.json
stats.json              per family and law: p50/p95/p99/max of steady |ys|, overshoot, settle
                        time and bank use (max |bank|)
fig_<family>.png        per family: each run's metrics per law (a strip per law)
cdf_<family>.png        per family: the CDF of each stats.json metric, a line per law
parts/                  the finished tasks (companion.app.campaign_exec): a rerun resumes

Spec format (TOML; every length in m, speed in m/s, angle in deg)
-----------------------------------------------------------------
::

    name = "outside-the-paper"
    duration_s = 240.0          # default run length (a family may override it)
    settle_band_m = 1.0         # settle: |ys| stays within this band to the end
    capture_band_m = 2.0        # capture: first crossing of the path or |ys| within this band
    laws = ["lqr", "l1"]        # an axis like any other (default: every law)

    [base]                      # scenario-file tables merged into every run (see
    rates = { integration_hz = 50.0 }          # configs/scenarios/*.toml): rates, vehicle,
    guidance = { bank_limit_deg = 35.0 }        # guidance, lqr, l1, linear, npfg, metrics

    [axes]                      # crossed with every family's own axes
    airspeed_m_s = [18.0, 26.0]
    wind_m_s = [0.0, 6.0, 12.0]
    wind_from_deg = [0.0, 270.0]  # runs that differ only by the direction of no wind: once

    [[family]]
    name = "orbit-inside"
    path = "orbit"              # "orbit", "line" or "mission"
    duration_s = 300.0
    [family.axes]
    radius_m = [150.0, 300.0]
    direction = ["cw", "ccw"]
    start_offset_m = [-40.0, "-0.8R"]   # + outside; "kR": k times the radius

Axes (a family's own override the global ones of the same name)
    all      airspeed_m_s, wind_m_s, wind_from_deg, law
    orbit    radius_m, direction ("cw"/"ccw"), start_offset_m, wrong_way (bool: start
             heading against the orbit's direction); the start is on the east side
    line     offset_m (start right of a line flown north), heading ("along", "toward",
             "away", "opposite")
    mission  (start on the first leg, flown north, the nose crabbed into the wind)
             turn_deg, turn_side ("right"/"left"), shape: "turn" (1500 m north, then the
             turn onto a 3000 m leg), "short_leg" (two turns of turn_deg joined by a leg of
             short_leg_r turn radii, default 0.5: shorter than the turn radius at the bank
             limit), "into_cw_orbit" (a 1500 m leg onto a clockwise orbit of
             orbit_radius_m, default 300, met tangentially)

An axis value is a list (a grid) or a distribution table (a random axis, e.g.
``{dist = "uniform", lo = 0, hi = 12}``; companion.app.randomaxes): a family with random
axes flies ``samples`` draws (top-level key, with ``seed``) at every point of its grid, each
law on the same draws. Disturbance axes (any family; absent: the [base] value):
turbulence, turbulence_scale, gps_sigma_m, gps_tau_s, latency_s, airspeed_bias_m_s,
pos_sigma_m, vel_sigma_m_s, telemetry_hz, roll_preset, roll_tau_s, roll_delay_s,
roll_rate_limit_deg_s, roll_noise_deg (scenario keys: companion.sim.scenario), and seed.
Top-level ``batch_size`` (runs flown at once per task, default 500) and ``scheduler`` (a Dask
address; ``--scheduler`` overrides it): companion.app.campaign_exec.

Metrics per run (from the recorded true ys and bank)
    max_abs_ys_m, capture_time_s (the first sample within the capture band or across the
    path), max_abs_ys_after_capture_m (the largest |ys| from the end of the approach, the
    first sample after the capture where |ys| stops falling, to the end of the run),
    overshoot_m, settle_time_s (None: never), steady_max_abs_ys_m, bank_reversals (full
    swings, the bank command from within 1 deg of +limit to within 1 deg of -limit or back,
    within 3 s), max_abs_bank_deg.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import statistics
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.app.progress import Progress
from companion.app.randomaxes import RandomAxis, parse_random_axis
from companion.config.schema import load_toml
from companion.core.errors import InputError
from companion.core.laws import LAW_NAMES
from companion.sim.scenario import parse_scenario
from companion.sim.simulate import run_scenario

PATH_KINDS = ("orbit", "line", "mission")
GLOBAL_AXES: dict[str, list[Any]] = {
    "airspeed_m_s": [25.0], "wind_m_s": [0.0], "wind_from_deg": [0.0]}
FAMILY_AXES: dict[str, dict[str, list[Any]]] = {
    "orbit": {"radius_m": [300.0], "direction": ["ccw"], "start_offset_m": [30.0],
              "wrong_way": [False]},
    "line": {"offset_m": [100.0], "heading": ["along"]},
    "mission": {"turn_deg": [90.0], "turn_side": ["right"], "shape": ["turn"],
                "short_leg_r": [0.5], "orbit_radius_m": [300.0]},
}
SUMMARY_KEYS = ("max_abs_ys_after_capture_m", "overshoot_m", "settle_time_s",
                "steady_max_abs_ys_m", "max_abs_ys_m")
REVERSAL_WINDOW_S = 3.0
TOP_KEYS = {"name", "description", "duration_s", "settle_band_m", "capture_band_m", "laws",
            "base", "axes", "family", "samples", "seed", "batch_size", "scheduler"}
# Disturbance axes (any family): axis -> (scenario table, key); absent: the [base] value.
DIST_AXES: dict[str, tuple[str, str]] = {
    "turbulence": ("turbulence", "intensity"), "turbulence_scale": ("turbulence", "scale"),
    "gps_sigma_m": ("noise", "gps_sigma_m"), "gps_tau_s": ("noise", "gps_tau_s"),
    "latency_s": ("noise", "latency_s"), "airspeed_bias_m_s": ("noise", "airspeed_bias_m_s"),
    "pos_sigma_m": ("noise", "pos_sigma_m"), "vel_sigma_m_s": ("noise", "vel_sigma_m_s"),
    "telemetry_hz": ("rates", "telemetry_hz"), "roll_preset": ("vehicle", "roll_preset"),
    "roll_tau_s": ("vehicle", "roll_tau_s"), "roll_delay_s": ("vehicle", "roll_delay_s"),
    "roll_rate_limit_deg_s": ("vehicle", "roll_rate_limit_deg_s"),
    "roll_noise_deg": ("vehicle", "roll_noise_deg"),
}
FAMILY_KEYS = {"name", "path", "duration_s", "axes", "description"}


@dataclass(frozen=True)
class Family:
    name: str
    path: str
    duration_s: float
    axes: dict[str, list[Any]]


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    settle_band_m: float
    capture_band_m: float
    base: dict[str, Any]
    families: tuple[Family, ...]
    origin: str = ""
    description: str = ""
    laws: tuple[str, ...] = field(default=LAW_NAMES)
    samples: int = 1  # draws per grid point of a family with random axes
    seed: int = 0  # of the random axes and of each draw's run seed
    batch_size: int = 500  # runs flown at once in one task (fixed: the table never depends
    # on how many workers fly the tasks)
    scheduler: str = ""  # a Dask scheduler address, tcp://HOST:PORT ("" local cores)


def axis_values(value: Any, where: str, origin: str) -> list[Any]:
    """The values of one axis: a non-empty list (grid), or a distribution table
    (companion.app.randomaxes), returned as a one-element list holding its RandomAxis."""
    if isinstance(value, list) and value:
        return list(value)
    if isinstance(value, dict):
        return [parse_random_axis(value, where, origin)]
    raise InputError(f"{origin}: {where} must be a non-empty list of values or a "
                     "distribution table")


def _int(raw: dict[str, Any], key: str, default: int, lo: int, hi: int, origin: str) -> int:
    v = raw.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InputError(f"{origin}: {key} must be an integer in [{lo}, {hi}], not {v!r}")
    return v


def _number(raw: dict[str, Any], key: str, default: float, origin: str) -> float:
    v = raw.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
        raise InputError(f"{origin}: {key} must be a positive number, not {v!r}")
    return float(v)


def parse_spec(raw: dict[str, Any], origin: str) -> CampaignSpec:
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise InputError(f"{origin}: unknown key {unknown[0]!r} (allowed: "
                         f"{', '.join(sorted(TOP_KEYS))})")
    duration = _number(raw, "duration_s", 240.0, origin)
    laws = axis_values(raw.get("laws", list(LAW_NAMES)), "laws", origin)
    for law in laws:
        if law not in LAW_NAMES:
            raise InputError(f"{origin}: unknown law {law!r} (choose from {', '.join(LAW_NAMES)})")
    top_axes = raw.get("axes", {})
    if not isinstance(top_axes, dict):
        raise InputError(f"{origin}: [axes] must be a table")
    fams = raw.get("family")
    if not isinstance(fams, list) or not fams:
        raise InputError(f"{origin}: needs at least one [[family]]")
    base = raw.get("base", {})
    if not isinstance(base, dict):
        raise InputError(f"{origin}: [base] must be a table")
    families = tuple(_parse_family(f, i, top_axes, laws, duration, origin)
                     for i, f in enumerate(fams))
    names = [f.name for f in families]
    if len(set(names)) != len(names):
        raise InputError(f"{origin}: family names must be unique")
    return CampaignSpec(
        name=str(raw.get("name", Path(origin).stem)), settle_band_m=_number(
            raw, "settle_band_m", 1.0, origin),
        capture_band_m=_number(raw, "capture_band_m", 2.0, origin), base=base,
        families=families, origin=origin, description=str(raw.get("description", "")),
        laws=tuple(laws), samples=_int(raw, "samples", 1, 1, 10_000_000, origin),
        seed=_int(raw, "seed", 0, 0, 2**32 - 1, origin),
        batch_size=_int(raw, "batch_size", 500, 1, 100_000, origin),
        scheduler=str(raw.get("scheduler", "")))


def _parse_family(f: Any, i: int, top_axes: dict[str, Any], laws: list[str],
                  duration: float, origin: str) -> Family:
    where = f"family[{i}]"
    if not isinstance(f, dict):
        raise InputError(f"{origin}: {where} must be a table")
    unknown = sorted(set(f) - FAMILY_KEYS)
    if unknown:
        raise InputError(f"{origin}: unknown key {where}.{unknown[0]} (allowed: "
                         f"{', '.join(sorted(FAMILY_KEYS))})")
    kind = f.get("path")
    if kind not in PATH_KINDS:
        raise InputError(f"{origin}: {where}.path must be one of {', '.join(PATH_KINDS)}")
    name = f.get("name")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_" for c in name):
        raise InputError(f"{origin}: {where}.name must be a word (letters, digits, - and _)")
    allowed = set(GLOBAL_AXES) | set(FAMILY_AXES[kind]) | {"law", "seed"} | set(DIST_AXES)
    axes: dict[str, list[Any]] = {k: list(v) for k, v in GLOBAL_AXES.items()}
    axes.update({k: list(v) for k, v in FAMILY_AXES[kind].items()})
    axes["law"] = list(laws)
    own = f.get("axes", {})
    for src, label in ((top_axes, "axes"), (own, f"{where}.axes")):
        if not isinstance(src, dict):
            raise InputError(f"{origin}: {label} must be a table")
        for k, v in src.items():
            if k not in allowed:
                if src is top_axes and any(k in fa for fa in FAMILY_AXES.values()):
                    continue  # a path axis given globally applies to the families it fits
                raise InputError(f"{origin}: unknown axis {label}.{k} for a {kind} family "
                                 f"(allowed: {', '.join(sorted(allowed))})")
            axes[k] = axis_values(v, f"{label}.{k}", origin)
    return Family(name, kind, _number(f, "duration_s", duration, origin), axes)


def load_spec(path: str | Path) -> CampaignSpec:
    return parse_spec(load_toml(path), str(path))


def expand(spec: CampaignSpec) -> list[dict[str, Any]]:
    """Every run of the grid as a flat dict: family, path, duration_s and one value per axis.
    Runs identical after normalisation (no wind from two directions) appear once."""
    runs: list[dict[str, Any]] = []
    seen: set[str] = set()
    for fi, fam in enumerate(spec.families):
        rand = {k: v[0] for k, v in fam.axes.items() if isinstance(v[0], RandomAxis)}
        keys = sorted(k for k in fam.axes if k not in rand)
        n = spec.samples if rand else 1
        draws = {k: a.draw(spec.seed, fi, k, n) for k, a in rand.items()}
        if rand and "seed" not in fam.axes:  # each draw's own random streams
            draws["seed"] = np.random.default_rng([spec.seed, fi, 0]).integers(
                0, 2**32 - 1, n).tolist()
        for combo in itertools.product(*(fam.axes[k] for k in keys)):
            for j in range(n):
                p = dict(zip(keys, combo, strict=True))
                p.update({k: v[j] for k, v in draws.items()})
                if rand:
                    p["draw"] = j
                if not p["wind_m_s"]:
                    p["wind_from_deg"] = 0.0
                key = json.dumps([fam.name, p], sort_keys=True, default=str)
                if key in seen:
                    continue
                seen.add(key)
                runs.append({"family": fam.name, "path": fam.path,
                             "duration_s": fam.duration_s, "run": f"{fam.name}-{len(runs):05d}",
                             **p})
    return runs


# --- geometry of each family ----------------------------------------------------------------

def _orbit(p: dict[str, Any], origin: str) -> tuple[list[dict[str, Any]], dict[str, float]]:
    r = float(p["radius_m"])
    off = p["start_offset_m"]
    if isinstance(off, str):
        text = off.strip()
        try:
            off_m = float(text[:-1]) * r if text.upper().endswith("R") else float(text)
        except ValueError:
            raise InputError(f"{origin}: start_offset_m {off!r}: a number or 'kR'") from None
    else:
        off_m = float(off)
    d = r + off_m
    if not d >= 0.0:
        raise InputError(f"{origin}: start_offset_m {off!r} puts the start past the centre")
    cw = p["direction"] == "cw"
    # On the east side (north 0, east d): CW flies south (180 deg), CCW north (0 deg).
    heading = 180.0 if cw else 0.0
    if p["wrong_way"]:
        heading = 180.0 - heading
    path: list[dict[str, Any]] = [{"type": "orbit", "centre_m": [0.0, 0.0], "radius_m": r,
             "direction": "cw" if cw else "ccw"}]
    return path, {"north_m": 0.0, "east_m": d, "heading_deg": heading}


_LINE_HEADINGS = {"along": 0.0, "toward": 270.0, "away": 90.0, "opposite": 180.0}


def _line(p: dict[str, Any], origin: str) -> tuple[list[dict[str, Any]], dict[str, float]]:
    h = p["heading"]
    if h not in _LINE_HEADINGS:
        raise InputError(f"{origin}: heading {h!r}: one of {', '.join(_LINE_HEADINGS)}")
    path: list[dict[str, Any]] = [
        {"type": "line", "from_m": [0.0, 0.0], "to_m": [40000.0, 0.0]}]
    return path, {"north_m": 0.0, "east_m": float(p["offset_m"]),
                  "heading_deg": _LINE_HEADINGS[h]}


def turn_radius_m(airspeed_m_s: float, bank_limit_deg: float) -> float:
    """V^2 / (g tan(phi_max)) at the bank limit, still air."""
    return airspeed_m_s**2 / (9.80665 * math.tan(math.radians(bank_limit_deg)))


def _mission(p: dict[str, Any], origin: str,
             bank_limit_deg: float) -> tuple[list[dict[str, Any]], dict[str, float]]:
    shape = p["shape"]
    sign = 1.0 if p["turn_side"] == "right" else -1.0
    turn = math.radians(float(p["turn_deg"])) * sign
    pts = [(0.0, 0.0), (1500.0, 0.0)]
    path: list[dict[str, Any]]
    # on the first leg with the nose crabbed into the wind, so the ground track starts along
    # the leg and the run measures the turn, not a start transient
    wind_east = -float(p["wind_m_s"]) * math.sin(math.radians(float(p["wind_from_deg"])))
    crab = math.degrees(math.asin(max(-0.99, min(0.99, -wind_east / float(p["airspeed_m_s"])))))
    start = {"north_m": 0.0, "east_m": 0.0, "heading_deg": crab}
    if shape == "into_cw_orbit":
        r = float(p["orbit_radius_m"])
        path = [{"type": "line", "from_m": [0.0, 0.0], "to_m": [1500.0, 0.0]},
                {"type": "orbit", "centre_m": [1500.0, r], "radius_m": r, "direction": "cw"}]
        return path, start
    if shape == "turn":
        lengths = [3000.0]
    elif shape == "short_leg":
        lengths = [float(p["short_leg_r"]) * turn_radius_m(float(p["airspeed_m_s"]),
                                                           bank_limit_deg), 3000.0]
    else:
        raise InputError(f"{origin}: shape {shape!r}: turn, short_leg or into_cw_orbit")
    course = 0.0
    for length in lengths:
        course += turn
        n, e = pts[-1]
        pts.append((n + length * math.cos(course), e + length * math.sin(course)))
    path = [{"type": "line", "from_m": list(a), "to_m": list(b)}
            for a, b in itertools.pairwise(pts)]
    return path, start


def scenario_raw(run: dict[str, Any], spec: CampaignSpec) -> dict[str, Any]:
    """The scenario-file dict of one run: [base] tables, then the run's own values."""
    raw: dict[str, Any] = {k: dict(v) if isinstance(v, dict) else v
                           for k, v in spec.base.items()}
    guid = dict(raw.get("guidance", {}))
    guid["law"] = run["law"]
    raw["guidance"] = guid
    bank_limit = float(guid.get("bank_limit_deg", 35.0))
    if run["path"] == "orbit":
        path, start = _orbit(run, spec.origin)
    elif run["path"] == "line":
        path, start = _line(run, spec.origin)
    else:
        path, start = _mission(run, spec.origin, bank_limit)
    veh = dict(raw.get("vehicle", {}))
    veh["airspeed_m_s"] = float(run["airspeed_m_s"])
    raw["vehicle"] = veh
    raw["wind"] = {**raw.get("wind", {}), "speed_m_s": float(run["wind_m_s"]),
                   "from_deg": float(run["wind_from_deg"])}
    raw["start"] = {**raw.get("start", {}), **start}
    raw["path"] = path
    for axis, (table, key) in DIST_AXES.items():
        if axis in run:
            raw[table] = {**raw.get(table, {}), key: run[axis]}
    if "seed" in run:
        raw["seed"] = int(run["seed"])
    raw["name"] = run["run"]
    raw["duration_s"] = run["duration_s"]
    raw["metrics"] = {**raw.get("metrics", {}), "settle_band_m": spec.settle_band_m}
    return raw


# --- metrics --------------------------------------------------------------------------------

def bank_reversals(t_s: np.ndarray, bank_cmd_deg: np.ndarray, limit_deg: float,
                   window_s: float = REVERSAL_WINDOW_S, tol_deg: float = 1.0) -> int:
    """Full swings: the command leaves +limit (within tol) and reaches -limit (or back)
    within window_s. Each saturated stretch ends at most one swing."""
    b = np.asarray(bank_cmd_deg, float)
    t = np.asarray(t_s, float)
    sat = np.where(b >= limit_deg - tol_deg, 1, np.where(b <= -limit_deg + tol_deg, -1, 0))
    idx = np.nonzero(sat)[0]
    if idx.size < 2:
        return 0
    s = sat[idx]
    change = np.nonzero(s[1:] != s[:-1])[0]  # idx[change] last of a run, idx[change+1] next
    dt = t[idx[change + 1]] - t[idx[change]]
    return int(np.count_nonzero(dt <= window_s))


def run_metrics(t: np.ndarray, ys: np.ndarray, bank_cmd_deg: np.ndarray, limit_deg: float,
                capture_band_m: float) -> dict[str, Any]:
    """The campaign's own metrics beside :func:`companion.core.metrics.tracking_metrics`.

    capture_time_s: the first sample within the capture band or across the path.
    max_abs_ys_after_capture_m: the largest |ys| once the approach has ended, from the first
    sample after the capture at which |ys| stops falling (the crossing of the path, or the
    nearest the approach comes) to the end of the run. Taken from the capture sample itself,
    a clean approach would score the band less one sample's closing (2 m - |V_ys| dt, the
    trace's phase), whatever the law did afterwards."""
    absy = np.abs(ys)
    inside = absy <= capture_band_m
    if ys.size and ys[0] != 0.0:
        inside |= np.sign(ys) != np.sign(ys[0])
    hit = np.nonzero(inside)[0]
    cap = int(hit[0]) if hit.size else None
    joined = None
    if cap is not None:
        rising = np.nonzero(np.diff(absy[cap:]) >= 0.0)[0]
        joined = cap + (int(rising[0]) if rising.size else absy.size - 1 - cap)
    return {
        "capture_time_s": None if cap is None else float(t[cap] - t[0]),
        "max_abs_ys_after_capture_m": None if joined is None else float(np.max(absy[joined:])),
        "bank_reversals": bank_reversals(t, bank_cmd_deg, limit_deg),
    }


def fly(job: tuple[dict[str, Any], CampaignSpec]) -> dict[str, Any]:
    """One run (in a worker process): build the scenario, fly it, return its row."""
    run, spec = job
    sc = parse_scenario(scenario_raw(run, spec), f"{spec.origin} {run['run']}")
    res = run_scenario(sc, sc.law(run["law"]))
    t = res.column("t_s")
    m = dict(res.metrics)
    m.pop("law", None)
    m.pop("scenario", None)
    m.update(run_metrics(t, res.column("ys_m"), res.column("bank_cmd_deg"),
                         math.degrees(sc.bank.limit_rad), spec.capture_band_m))
    return {**run, **m}


def fly_all(spec: CampaignSpec, runs: list[dict[str, Any]], jobs: int,
            progress: bool) -> list[dict[str, Any]]:
    bar = Progress(len(runs), f"campaign {spec.name}", enabled=progress)
    work = [(r, spec) for r in runs]
    out: list[dict[str, Any]] = []
    if jobs <= 1 or len(runs) <= 1:
        for w in work:
            out.append(fly(w))
            bar.update(1, w[0]["run"])
        return out
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for row in pool.map(fly, work, chunksize=max(1, len(work) // (jobs * 8))):
            out.append(row)
            bar.update(1, row["run"])
    return out


# --- summary --------------------------------------------------------------------------------

def _worst(vals: Sequence[float | None]) -> float | None:
    """The largest value, None (never) counting as the worst."""
    if any(v is None for v in vals):
        return None
    return max(v for v in vals if v is not None) if vals else None


def _median(vals: Sequence[float | None]) -> float | None:
    """The median with None as +inf; None when the median itself is never."""
    xs = sorted(math.inf if v is None else float(v) for v in vals)
    if not xs:
        return None
    m = statistics.median(xs)
    return None if math.isinf(m) else m


def summarise(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (family, law): runs, worst_* and median_* of SUMMARY_KEYS, reversal and
    never-settled counts. Ordered as the rows first name them."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["family"], r["law"]), []).append(r)
    out = []
    for (fam, law), rs in groups.items():
        s: dict[str, Any] = {"family": fam, "law": law, "runs": len(rs)}
        for k in SUMMARY_KEYS:
            vals = [r.get(k) for r in rs]
            s[f"worst_{k}"] = _worst(vals)
            s[f"median_{k}"] = _median(vals)
        s["bank_reversals"] = int(sum(r["bank_reversals"] for r in rs))
        s["runs_with_reversals"] = int(sum(1 for r in rs if r["bank_reversals"]))
        s["never_settled"] = int(sum(1 for r in rs if r["settle_time_s"] is None))
        out.append(s)
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.2f}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


MD_COLUMNS = (("law", "law"), ("runs", "runs"),
              ("worst_max_abs_ys_after_capture_m", "worst max|ys| after capture (m)"),
              ("median_max_abs_ys_after_capture_m", "median"),
              ("worst_overshoot_m", "worst overshoot (m)"), ("median_overshoot_m", "median"),
              ("worst_settle_time_s", "worst settle (s)"), ("median_settle_time_s", "median"),
              ("bank_reversals", "full-swing reversals"), ("never_settled", "never settled"))


def summary_markdown(spec: CampaignSpec, summary: list[dict[str, Any]]) -> str:
    lines = [f"# Campaign `{spec.name}`", "", spec.description, "",
             f"Generated by `companion campaign {spec.origin}`. Settle: |ys| within "
             f"{spec.settle_band_m:g} m to the end of the run; capture: the first crossing of "
             f"the path or |ys| within {spec.capture_band_m:g} m; max |ys| after capture: "
             "from the end of the approach (the first sample after the capture where |ys| "
             "stops falling) to the end of the run; \"never\" counts as the worst.", ""]
    for fam in spec.families:
        rows = [s for s in summary if s["family"] == fam.name]
        if not rows:
            continue
        lines += [f"## {fam.name} ({fam.path})", "",
                  "| " + " | ".join(h for _, h in MD_COLUMNS) + " |",
                  "|" + "---|" * len(MD_COLUMNS)]
        for s in rows:
            lines.append("| " + " | ".join(
                f"`{s[k]}`" if k == "law" else _fmt(s[k]) for k, _ in MD_COLUMNS) + " |")
        lines += ["", f"![{fam.name}](fig_{fam.name}.png)", ""]
    return "\n".join(lines) + "\n"


def write_tables(out: Path, rows: list[dict[str, Any]], summary: list[dict[str, Any]],
                 spec: CampaignSpec) -> None:
    (out / "runs.json").write_text(json.dumps(rows, indent=1) + "\n")
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with (out / "runs.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.md").write_text(summary_markdown(spec, summary))


def write_figures(out: Path, rows: list[dict[str, Any]], spec: CampaignSpec) -> list[str]:
    """One PNG per family: max |ys| after capture, overshoot and settle time of every run, a
    strip per law (log scale; never-settled runs drawn at the run length)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = []
    for fam in spec.families:
        rs = [r for r in rows if r["family"] == fam.name]
        if not rs:
            continue
        laws = [law for law in spec.laws if any(r["law"] == law for r in rs)]
        fig = Figure(figsize=(11, 3.6))
        FigureCanvasAgg(fig)
        keys = (("max_abs_ys_after_capture_m", "max |ys| after capture (m)"),
                ("overshoot_m", "overshoot (m)"), ("settle_time_s", "settle time (s)"))
        for j, (key, label) in enumerate(keys):
            ax = fig.add_subplot(1, 3, j + 1)
            for i, law in enumerate(laws):
                v = [r[key] if r[key] is not None else r["duration_s"]
                     for r in rs if r["law"] == law]
                v = [max(x, 1e-3) for x in v]
                jitter = np.linspace(-0.25, 0.25, len(v)) if len(v) > 1 else [0.0]
                ax.plot(i + np.asarray(jitter), v, ".", ms=3, alpha=0.6)
                ax.plot([i - 0.3, i + 0.3], [max(v)] * 2, "k-", lw=1.0)
                ax.plot([i - 0.3, i + 0.3], [float(np.median(v))] * 2, "r-", lw=1.0)
            ax.set_xticks(range(len(laws)), laws, rotation=30, fontsize=8)
            ax.set_yscale("log")
            ax.set_title(label, fontsize=9)
            ax.grid(True, alpha=0.3, which="both")
        fig.suptitle(f"{spec.name}: {fam.name} ({len(rs)} runs; black worst, red median)",
                     fontsize=10)
        fig.subplots_adjust(left=0.06, right=0.99, top=0.86, bottom=0.2, wspace=0.25)
        name = f"fig_{fam.name}.png"
        fig.savefig(out / name, dpi=90, pil_kwargs={"compress_level": 1})
        names.append(name)
    return names


def campaign_command(spec_path: str, out_dir: str, jobs: int | None = None,
                     plots: bool = True, progress: bool = True, scheduler: str | None = None,
                     on_task: Any = None) -> list[dict[str, Any]]:
    """Fly the campaign (tasks of companion.app.campaign_exec, resumed from out_dir/parts)
    locally on ``jobs`` processes (default all cores) or on the Dask cluster at
    ``scheduler`` (default the spec's ``scheduler`` key); write the tables and figures."""
    from companion.app import campaign_exec as ex

    spec = load_spec(spec_path)
    runs = expand(spec)
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be >= 1, not {jobs}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = ex.fly_tasks(spec, runs, out, jobs or os.cpu_count() or 1,
                        spec.scheduler if scheduler is None else scheduler, progress, on_task)
    summary = summarise(rows)
    write_tables(out, rows, summary, spec)
    stats = ex.percentile_summary(rows)
    (out / "stats.json").write_text(json.dumps(stats, indent=1) + "\n")
    with (out / "summary.md").open("a") as f:
        f.write("\n" + ex.stats_markdown(stats))
    ex.write_parquet(out, rows)
    if plots:
        write_figures(out, rows, spec)
        ex.write_cdfs(out, rows, spec)
    return summary
