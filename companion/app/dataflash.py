"""ArduPilot DataFlash logs (``.bin`` from the autopilot's SD card) as a replay timeline.

Read with pymavlink's ``DFReader`` (the format is self-describing: FMT records give each
message's fields), decoded by columns (:mod:`companion.app.dfcolumns`). What is taken, per
ArduPlane's logging (ArduPlane/Log.cpp, AP_Logger):

- POS (Lat, Lng deg, Alt m AMSL, RelHomeAlt m): the position fixes; the NED velocity from the
  EKF's XKF1 (core C 0: VN, VE, VD m/s), interpolated to each POS time.
- ATT.Roll (deg): the bank flown. CTUN.NavRoll (deg): the autopilot's own bank demand.
- NTUN: the navigation state, logged with the position each loop: XT, the L1 controller's
  ``crosstrack_error()`` (the value NAV_CONTROLLER_OUTPUT.xtrack_error carries: + left of the
  leg, d - R on loiters), Dist, TBrg, NavBrg, AltE, and TLat/TLng, the target waypoint.
- MODE.ModeNum: the flight mode (ArduPlane numbering); MSG "Throttle armed/disarmed": arming.
- CMD: the mission as uploaded (CNum = seq, CId = command, Prm1..4, Lat/Lng, Alt, Frame).
- MSG "Mission: N ...": AP_Mission's announcement of the item it starts, the active seq.
- PARM: the parameters (WP_LOITER_RAD and so on).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.core.errors import InputError
from companion.mavlink import wire
from companion.mavlink.autopilots import ARDUPLANE


@dataclass(frozen=True)
class LogStats:
    """What replay reports of how a non-tlog log was read (the tlog scan's fields)."""

    format: str
    messages: int
    bad_frames: int = 0
    bogus_timestamps: int = 0
    timestamp_repairs: int = 0
    timestamp_back_steps: int = 0
    used_pymavlink: bool = False


WANTED = ["POS", "XKF1", "ATT", "CTUN", "NTUN", "MODE", "MSG", "CMD", "PARM"]
MISSION_MSG = re.compile(r"^Mission: (\d+)")


@contextlib.contextmanager
def quiet_output() -> Iterator[None]:
    """Silence stdout and stderr at the descriptor level while a third-party reader runs."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


Cols = dict[str, dict[str, np.ndarray]]


def _collect(path: str) -> tuple[Cols, int]:
    """The wanted messages as columns (:mod:`companion.app.dfcolumns`), and how many records
    of every type DFReader indexed."""
    from pymavlink import DFReader

    from companion.app.dfcolumns import columns

    # DFReader prints what it skips ("bad header", "unknown msg type", partly from compiled
    # code, straight to the file descriptors): keep that off the user's terminal; the
    # records it could read are what counts
    with quiet_output():
        try:
            reader = DFReader.DFReader_binary(path, zero_time_base=True)
            out = {k: columns(reader, k) for k in WANTED}
        except Exception as exc:  # a truncated or foreign file makes DFReader raise anything
            raise InputError(f"{path}: not a readable DataFlash log "
                             f"({type(exc).__name__})") from None
    count = int(sum(len(o) for o in reader.offsets))
    kf = out["XKF1"]
    if kf and "C" in kf:  # the first EKF core only
        keep = kf["C"] == 0
        out["XKF1"] = {k: v[keep] for k, v in kf.items()}
    return out, count


def _rows(table: dict[str, np.ndarray]) -> list[Any]:
    """A small table (MODE, MSG, CMD) as records with attributes, in log order."""
    from types import SimpleNamespace

    n = len(table.get("TimeUS", ()))
    return [SimpleNamespace(**{k: v[i] for k, v in table.items()}) for i in range(n)]


def read_dataflash(path: str) -> tuple[Any, float, LogStats]:
    """(Timeline, duration_s, log stats) for :func:`companion.app.replay.replay`."""
    from companion.app.replay import Timeline

    recs, count = _collect(path)
    pos = recs["POS"]
    if not pos or not len(pos["TimeUS"]):
        raise InputError(f"{path}: no POS records (not an ArduPilot vehicle log?)")
    t0_us = int(min(int(recs[k]["TimeUS"].min()) for k in WANTED
                    if recs[k] and len(recs[k]["TimeUS"])))
    tl = Timeline(t0_us, ARDUPLANE, 1, 1)

    def ts(table: dict[str, np.ndarray]) -> np.ndarray:
        return (table["TimeUS"].astype(np.int64) - t0_us) * 1e-6

    _fixes(tl, recs, ts)
    if recs["ATT"]:
        tl.attitude = list(zip(ts(recs["ATT"]).tolist(),
                               np.radians(recs["ATT"]["Roll"]).tolist(), strict=True))
    _nav(tl, recs, ts)
    _modes_and_mission(tl, recs, t0_us)
    if recs["PARM"]:
        for name, value in zip(recs["PARM"]["Name"], recs["PARM"]["Value"], strict=True):
            tl.params[str(name)] = float(value)
    t_end = max(float(ts(recs[k])[-1]) for k in ("POS", "NTUN") if recs[k])
    stats = LogStats("DataFlash (.bin)", count, used_pymavlink=True)
    return tl, t_end, stats


def _fixes(tl: Any, recs: Cols, ts: Any) -> None:
    pos = recs["POS"]
    t = ts(pos)
    kf = recs["XKF1"]
    if kf and len(kf["TimeUS"]):
        tk = ts(kf)
        vel = [np.interp(t, tk, kf[f]) for f in ("VN", "VE", "VD")]
    else:
        vel = [np.full(t.size, np.nan)] * 3
    lat, lon, alt = pos["Lat"], pos["Lng"], pos["Alt"]
    rel = pos.get("RelHomeAlt", np.full(t.size, np.nan))
    ok = (np.abs(lat) <= 90.0) & (np.abs(lon) <= 180.0) & np.isfinite(alt)  # damaged records
    # columns as Python floats, a record at a time (numpy scalars cost 3x as much)
    cols = [np.asarray(c, dtype=np.float64)[ok].tolist() for c in (t, lat, lon, alt, rel, *vel)]
    for tk, la, lo, al, re_, vn, ve, vd in zip(*cols, strict=True):
        tl.fixes.append((tk, wire.GlobalPosition(tk, la, lo, al, re_, vn, ve, vd, None)))


def _nav(tl: Any, recs: Cols, ts: Any) -> None:
    nt = recs["NTUN"]
    if not nt or not len(nt["TimeUS"]):
        return
    t = ts(nt)
    ct = recs["CTUN"]
    nav_roll = (np.interp(t, ts(ct), ct["NavRoll"]) if ct and len(ct["TimeUS"])
                else np.full(t.size, np.nan))
    nav_roll, brg, tbrg = np.radians(nav_roll), np.radians(nt["NavBrg"]), np.radians(nt["TBrg"])
    cols = [np.asarray(c, dtype=np.float64).tolist() for c in
            (t, nav_roll, brg, tbrg, nt["Dist"], nt["AltE"], nt["XT"], nt["TLat"], nt["TLng"],
             nt["TAW"])]
    for tk, roll, b, tb, dist, alt_e, xt, tlat, tlng, taw in zip(*cols, strict=True):
        tl.nav.append((tk, wire.NavOutput(roll, math.nan, b, tb, dist, alt_e, xt)))
        tl.targets.append((tk, wire.PositionTarget(tk, tlat, tlng, taw)))


def _modes_and_mission(tl: Any, recs: Cols, t0_us: int) -> None:
    def ts(m: Any) -> float:
        return (int(m.TimeUS) - t0_us) * 1e-6

    events: list[tuple[float, int, Any]] = [(ts(m), 0, m) for m in _rows(recs["MODE"])]
    events += [(ts(m), 1, m) for m in _rows(recs["MSG"])]
    events.sort(key=lambda e: (e[0], e[1]))
    armed, mode = False, None
    for t, kind, m in events:
        if kind == 0:
            mode = ARDUPLANE.mode_name(int(m.ModeNum))
        else:
            text = str(m.Message)
            if text.startswith("Throttle armed") or text.startswith("Arming motors"):
                armed = True
            elif text.startswith("Throttle disarmed") or text.startswith("Disarming motors"):
                armed = False
            hit = MISSION_MSG.match(text)
            if hit:
                tl.mission_current.append((t, int(hit.group(1))))
        if mode is not None and (not tl.modes or tl.modes[-1][1:] != (mode, armed)):
            tl.modes.append((t, mode, armed))
    cmds = _rows(recs["CMD"])
    for m in cmds:  # the last upload wins, item by item
        tl.items[int(m.CNum)] = wire.MissionItem(
            int(m.CNum), int(m.Frame), int(m.CId), 0, 1, float(m.Prm1), float(m.Prm2),
            float(m.Prm3), float(m.Prm4), float(m.Lat), float(m.Lng), float(m.Alt))
    if cmds:
        total = int(cmds[-1].CTot)
        tl.items = {k: v for k, v in tl.items.items() if k < total}
