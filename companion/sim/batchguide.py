"""Guidance for a batch of runs (companion.sim.batch): the same laws, geometry and bank
shaping as one run's :func:`companion.core.guidance.guidance_update`, evaluated on arrays.

The maths is not copied: the laws (``law.step(..., xp=FAST)``; FAST is numpy with cheaper
sin, cos and hypot, companion.sim.fastops), the segment errors
(:func:`companion.core.path.line_error_at`, :func:`~companion.core.path.orbit_error_at`), the
corners (:func:`companion.core.path.corner`, per run at the start) and the bank command
(:func:`companion.core.guidance.bank_command`) are the flying code's own functions. What is
written here is the bookkeeping the scalar code does with ``if`` and ``while``: which segment
of each run's mission is active (the leg-switch tests of ``track_mission``), the fillet arcs'
entry and exit, the law memory reset on a leg change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np

from companion.core.guidance import BankLimits, bank_command
from companion.core.laws import Law
from companion.core.path import (
    SHRUNK_TURN_LEAD_S,
    TURN_LEAD_S,
    Line,
    PathError,
    _corner_at,
    line_error_at,
    orbit_error_at,
)
from companion.sim.fastops import FAST
from companion.sim.scenario import Scenario

_SEG = ("kind", "n1", "e1", "n2", "e2", "length", "acc", "cn", "ce", "radius", "cw")
_CORNER = ("valid", "angle", "tangent", "radius", "cn", "ce", "bis_n", "bis_e")


def stack_laws(laws: Sequence[Law]) -> Any:
    """One law object whose numeric fields are arrays over the runs (scalars where every run
    agrees); flags and names must agree across the batch."""
    first = laws[0]
    if not is_dataclass(first) or any(type(x) is not type(first) for x in laws):
        raise ValueError("a batch flies one law")
    vals: dict[str, Any] = {}
    for f in fields(first):
        col = [getattr(x, f.name) for x in laws]
        same = all(v == col[0] for v in col)
        if same:
            vals[f.name] = col[0]
        elif all(isinstance(v, int | float) and not isinstance(v, bool) for v in col):
            vals[f.name] = np.array(col, float)
        else:
            raise ValueError(f"a batch needs one {f.name} for every run")
    obj = object.__new__(type(first))
    for k, v in vals.items():
        object.__setattr__(obj, k, v)
    return obj


class _Missions:
    """Every run's segments (padded to the longest mission) and the corners at the end of
    each leg, with and without a fillet, as (runs, segments) arrays."""

    def __init__(self, scs: Sequence[Scenario], fillet_m: np.ndarray):
        r = len(scs)
        s = max(len(sc.mission.segments) for sc in scs)
        self.n_seg = s
        self.last = np.array([len(sc.mission.segments) - 1 for sc in scs])
        self.seg = {k: np.zeros((r, s)) for k in _SEG}
        self.seg["radius"][:] = 1.0
        self.fil = {k: np.zeros((r, s)) for k in _CORNER}
        self.sharp = {k: np.zeros((r, s)) for k in _CORNER}
        for i, sc in enumerate(scs):
            segs = sc.mission.segments
            for j, g in enumerate(segs):
                self._segment(i, j, g)
                for table, radius in ((self.fil, float(fillet_m[i])), (self.sharp, 0.0)):
                    c = _corner_at(segs, j, radius) if radius > 0.0 or table is self.sharp \
                        else None
                    if c is not None:
                        for k, v in zip(_CORNER, (1.0, *c[:3], *c[3:]), strict=True):
                            table[k][i, j] = v
        self.fillet_m = np.asarray(fillet_m, float)
        self.rows = np.arange(r)
        self.any_fillet = bool(np.any(self.fil["valid"] > 0.0))
        self.any_sharp = bool(np.any(self.sharp["valid"] > 0.0))
        # one segment each: gathers are the first column (no fancy indexing on every tick)
        self._first = {id(t): {k: v[:, 0] for k, v in t.items()}
                       for t in (self.seg, self.fil, self.sharp)} if s == 1 else None
        # one orbit each (a campaign's orbit family): the reference error's ys is the orbit's
        self.one_orbit = s == 1 and bool(np.all(self.seg["kind"] == 1.0))

    def _segment(self, i: int, j: int, g: Any) -> None:
        t = self.seg
        if isinstance(g, Line):
            vals = (0.0, g.n1_m, g.e1_m, g.n2_m, g.e2_m, g.length_m, g.acceptance_radius_m)
            for k, v in zip(_SEG[:7], vals, strict=True):
                t[k][i, j] = v
        else:
            t["kind"][i, j] = 1.0
            t["cn"][i, j], t["ce"][i, j] = g.centre_n_m, g.centre_e_m
            t["radius"][i, j], t["cw"][i, j] = g.radius_m, float(g.clockwise)

    def at(self, table: dict[str, np.ndarray], idx: np.ndarray,
           keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        if self._first is not None:
            return self._first[id(table)]
        return {k: table[k][self.rows, idx] for k in (keys or table)}


def _leg_done(m: _Missions, i, n, e, fillet_on: bool, switch_m) -> np.ndarray:
    """track_mission's leg-switch test for each run's leg i (companion.core.path._leg_done)."""
    g = m.at(m.seg, i, ("n1", "e1", "n2", "e2", "acc"))
    to_end = FAST.hypot(n - g["n2"], e - g["e2"])
    accept = (g["acc"] > 0.0) & (to_end <= g["acc"])
    plane = (n - g["n2"]) * (g["n2"] - g["n1"]) + (e - g["e2"]) * (g["e2"] - g["e1"]) >= 0.0
    done = accept | plane
    if switch_m is not None and m.any_sharp:
        c0 = m.at(m.sharp, i, ("valid", "angle"))
        turn = np.minimum(np.abs(c0["angle"]), 0.5 * math.pi) / (0.5 * math.pi)
        done = done | ((c0["valid"] > 0.0) & (to_end <= switch_m * turn))
    if fillet_on and m.any_fillet:
        c = m.at(m.fil, i, ("valid", "bis_n", "bis_e"))
        past = (n - g["n2"]) * c["bis_n"] + (e - g["e2"]) * c["bis_e"] >= 0.0
        done = np.where(c["valid"] > 0.0, past | accept, done)
    return done


# PathError, BankLimits and the law functions are typed for floats; here they hold arrays
_ARRAY_ERROR: Any = PathError


def _select(cond: np.ndarray, a: Any, b: Any) -> Any:
    return _ARRAY_ERROR(*(np.where(cond, x, y) for x, y in zip(a, b, strict=True)))


def _arc(c: dict[str, np.ndarray], n, e, vn, ve, i) -> Any:
    return orbit_error_at(c["cn"], c["ce"], np.where(c["valid"] > 0.0, c["radius"], 1.0),
                          c["angle"] > 0.0, n, e, vn, ve, i, FAST)


def track_batch(m: _Missions, active, n, e, vn, ve, fillet_on: bool, switch_m) -> Any:
    """companion.core.path.track_mission for every run (fillet_on: the runs' fillet radius;
    switch_m: their switch distance, None for none)."""
    i = np.minimum(np.maximum(active, 0), m.last)
    for _ in range(m.n_seg - 1):
        line = m.at(m.seg, i, ("kind",))["kind"] == 0.0
        i = i + ((i < m.last) & line & _leg_done(m, i, n, e, fillet_on, switch_m))
    g = m.at(m.seg, i)
    if m.one_orbit:
        return orbit_error_at(g["cn"], g["ce"], g["radius"], g["cw"] > 0.0, n, e, vn, ve, i,
                              FAST)
    orbit = g["kind"] == 1.0
    all_orbit = bool(np.all(orbit))
    if all_orbit or bool(np.all(g["kind"] == 0.0)):  # the common case: one kind per batch
        if all_orbit:
            return orbit_error_at(g["cn"], g["ce"], g["radius"], g["cw"] > 0.0, n, e, vn, ve,
                                  i, FAST)
    err: Any = line_error_at(g["n1"], g["e1"], g["n2"], g["e2"], n, e, vn, ve, i, FAST)
    if fillet_on and m.any_fillet:
        lead = err.ground_speed_m_s * TURN_LEAD_S
        along = err.along_track_m
        end = m.at(m.fil, i)
        begin = m.at(m.fil, np.maximum(i - 1, 0))
        begin_ok = (begin["valid"] > 0.0) & (i > 0)
        shrunk = end["radius"] < m.fillet_m - 1e-6  # needs more than the limit: earlier
        lead_in = np.where(shrunk, err.ground_speed_m_s * SHRUNK_TURN_LEAD_S, lead)
        near_end = (end["valid"] > 0.0) & (along >= g["length"] - end["tangent"] - lead_in)
        on_end = along >= g["length"] - end["tangent"]
        on_begin = begin_ok & (along <= begin["tangent"])
        end_k = np.where(end["angle"] > 0.0, 1.0, -1.0) / np.where(
            end["valid"] > 0.0, end["radius"], 1.0)
        a_end = _arc(end, n, e, vn, ve, i)
        a_begin = _arc(begin, n, e, vn, ve, i)
        a_begin = a_begin._replace(curvature_1_m=np.where(
            along > begin["tangent"] - lead, 0.0, a_begin.curvature_1_m))
        lead_in = err._replace(curvature_1_m=np.where(near_end, end_k, err.curvature_1_m))
        err = _select(near_end, _select(on_end, a_end, lead_in),
                      _select(on_begin, a_begin, err))
    if not bool(np.any(orbit)):
        return err
    o = orbit_error_at(g["cn"], g["ce"], g["radius"], g["cw"] > 0.0, n, e, vn, ve, i, FAST)
    return _select(orbit, o, err)


def _law_key(law: Law) -> tuple:
    """Runs flown together: the same law class with the same flags and names."""
    return (type(law), *(getattr(law, f.name) for f in fields(law)  # type: ignore[arg-type]
                         if not isinstance(getattr(law, f.name), int | float)
                         or isinstance(getattr(law, f.name), bool)))


class BatchGuidance:
    """The runs of a batch grouped by law (each group one stacked law, see stack_laws)."""

    def __init__(self, scs: Sequence[Scenario], laws: Sequence[Law]):
        groups: dict[tuple, list[int]] = {}
        for i, law in enumerate(laws):
            groups.setdefault(_law_key(law), []).append(i)
        self.groups = [(np.array(ix), _LawGroup([scs[i] for i in ix], [laws[i] for i in ix]))
                       for ix in groups.values()]
        self.n = len(scs)

    def update(self, meas, prev_bank: np.ndarray, dt: float, heading_cs: tuple,
               airspeed_m_s: np.ndarray) -> np.ndarray:
        """The bank command of every run (see _LawGroup.update; heading_cs: the cosine and
        sine of each run's heading)."""
        if len(self.groups) == 1:
            return self.groups[0][1].update(meas, prev_bank, dt, heading_cs, airspeed_m_s)
        out = np.empty(self.n)
        for ix, g in self.groups:
            out[ix] = g.update(tuple(x[ix] for x in meas), prev_bank[ix], dt,
                               (heading_cs[0][ix], heading_cs[1][ix]), airspeed_m_s[ix])
        return out

    def true_ys(self, n, e, vn, ve) -> np.ndarray:
        if len(self.groups) == 1:
            return self.groups[0][1].true_ys(n, e, vn, ve)
        out = np.empty(self.n)
        for ix, g in self.groups:
            out[ix] = g.true_ys(n[ix], e[ix], vn[ix], ve[ix])
        return out


class _LawGroup:
    """Each run's active leg, law memory and reference leg (the true ys is measured against
    the filleted mission, as companion.sim.simulate records it)."""

    def __init__(self, scs: Sequence[Scenario], laws: Sequence[Law]):
        r = len(scs)
        self.law = stack_laws(laws)
        turns = getattr(self.law, "turns", "")
        self.turn_r = np.array([sc.turn_radius_m for sc in scs], float)
        self.fillet = turns == "fillet"
        self.switch = turns == "switch"
        self.missions = _Missions(scs, self.turn_r)
        limits: Any = (np.array([sc.bank.limit_rad for sc in scs]),
                       np.array([sc.bank.slew_rad_s for sc in scs]))
        self.limits = BankLimits(*limits)
        self.leg: Any = np.zeros(r, int)
        self.ref_leg: Any = np.zeros(r, int)
        self.memory: Any = np.zeros(r)

    def update(self, meas, prev_bank: np.ndarray, dt: float, heading_cs: tuple,
               airspeed_m_s: np.ndarray) -> np.ndarray:
        """guidance_update on every run; the wind estimate is the measured ground velocity
        minus the air velocity along the heading, as companion.sim.simulate gives it."""
        n, e, vn, ve = meas
        switch = self.law.switch_distance_m(FAST.hypot(vn, ve), FAST) if self.switch else None
        err: Any = track_batch(self.missions, self.leg, n, e, vn, ve, self.fillet, switch)
        err = err._replace(wind_n_m_s=vn - airspeed_m_s * heading_cs[0],
                           wind_e_m_s=ve - airspeed_m_s * heading_cs[1])
        memory = np.where(err.leg_index != self.leg, 0.0, self.memory)
        out = self.law.step(err, memory, dt, FAST)
        prev: Any = prev_bank
        bank: Any = bank_command(out.accel_m_s2, prev, dt, self.limits, FAST)
        self.leg = err.leg_index
        self.memory = out.memory + np.zeros_like(memory)
        return bank

    def true_ys(self, n, e, vn, ve) -> np.ndarray:
        m = self.missions
        if m.one_orbit:  # the ys of orbit_error_at alone (its other fields are not used)
            g = m.at(m.seg, self.ref_leg)
            d = FAST.hypot(n - g["cn"], e - g["ce"])
            return np.where(g["cw"] > 0.0, g["radius"] - d, d - g["radius"])
        return self.reference(n, e, vn, ve).ys_m

    def reference(self, n, e, vn, ve) -> Any:
        """The true error against the filleted mission from each run's reference leg."""
        err = track_batch(self.missions, self.ref_leg, n, e, vn, ve, True, None)
        self.ref_leg = err.leg_index
        return err
