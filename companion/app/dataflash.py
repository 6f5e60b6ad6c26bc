"""ArduPilot DataFlash logs (``.bin`` from the autopilot's SD card) as a replay timeline.

Read with pymavlink's ``DFReader`` (the format is self-describing: FMT records give each
message's fields). What is taken, per ArduPlane's logging (ArduPlane/Log.cpp, AP_Logger):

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


def is_dataflash(head: bytes) -> bool:
    """A DataFlash log starts with a FMT record: 0xA3 0x95, then message type 128."""
    return head[:3] == b"\xa3\x95\x80"


def _collect(path: str) -> tuple[dict[str, list[Any]], int]:
    from pymavlink import DFReader

    out: dict[str, list[Any]] = {k: [] for k in WANTED}
    count = 0
    # DFReader prints what it skips ("bad header", "unknown msg type", partly from compiled
    # code, straight to the file descriptors): keep that off the user's terminal; the
    # records it could read are what counts
    with quiet_output():
        try:
            reader = DFReader.DFReader_binary(path, zero_time_base=True)
        except Exception as exc:  # a truncated or foreign file makes DFReader raise anything
            raise InputError(f"{path}: not a readable DataFlash log "
                             f"({type(exc).__name__})") from None
        while True:
            try:
                m = reader.recv_match(type=WANTED)
            except Exception as exc:
                raise InputError(f"{path}: DataFlash log damaged after {count} records "
                                 f"({type(exc).__name__})") from None
            if m is None:
                break
            count += 1
            if m.get_type() == "XKF1" and getattr(m, "C", 0) != 0:
                continue
            out[m.get_type()].append(m)
    return out, count


def read_dataflash(path: str) -> tuple[Any, float, LogStats]:
    """(Timeline, duration_s, log stats) for :func:`companion.app.replay.replay`."""
    from companion.app.replay import Timeline

    recs, count = _collect(path)
    if not recs["POS"]:
        raise InputError(f"{path}: no POS records (not an ArduPilot vehicle log?)")
    t0_us = min(int(recs[k][0].TimeUS) for k in WANTED if recs[k] and hasattr(recs[k][0],
                                                                             "TimeUS"))
    tl = Timeline(t0_us, ARDUPLANE, 1, 1)

    def ts(m: Any) -> float:
        return (int(m.TimeUS) - t0_us) * 1e-6

    _fixes(tl, recs, ts)
    tl.attitude = [(ts(m), math.radians(m.Roll)) for m in recs["ATT"]]
    _nav(tl, recs, ts)
    _modes_and_mission(tl, recs, ts)
    for m in recs["PARM"]:
        tl.params[m.Name] = float(m.Value)
    t_end = max(ts(m) for k in ("POS", "NTUN") for m in recs[k][-1:])
    stats = LogStats("DataFlash (.bin)", count, used_pymavlink=True)
    return tl, t_end, stats


def _fixes(tl: Any, recs: dict[str, list[Any]], ts: Any) -> None:
    pos = recs["POS"]
    t = np.array([ts(m) for m in pos])
    kf = recs["XKF1"]
    if kf:
        tk = np.array([ts(m) for m in kf])
        vel = [np.interp(t, tk, [getattr(m, f) for m in kf]) for f in ("VN", "VE", "VD")]
    else:
        vel = [np.full(t.size, np.nan)] * 3
    for k, m in enumerate(pos):
        if not (abs(m.Lat) <= 90.0 and abs(m.Lng) <= 180.0 and math.isfinite(m.Alt)):
            continue  # a damaged record
        v_n, v_e, v_d = (float(vel[0][k]), float(vel[1][k]), float(vel[2][k]))
        tl.fixes.append((float(t[k]), wire.GlobalPosition(
            float(t[k]), float(m.Lat), float(m.Lng), float(m.Alt),
            float(getattr(m, "RelHomeAlt", math.nan)), v_n, v_e, v_d, None)))


def _nav(tl: Any, recs: dict[str, list[Any]], ts: Any) -> None:
    nt = recs["NTUN"]
    if not nt:
        return
    t = np.array([ts(m) for m in nt])
    ct = recs["CTUN"]
    nav_roll = (np.interp(t, [ts(m) for m in ct], [m.NavRoll for m in ct]) if ct
                else np.full(t.size, np.nan))
    for k, m in enumerate(nt):
        tl.nav.append((float(t[k]), wire.NavOutput(
            math.radians(float(nav_roll[k])), math.nan, math.radians(m.NavBrg),
            math.radians(m.TBrg), float(m.Dist), float(m.AltE), float(m.XT))))
        tl.targets.append((float(t[k]), wire.PositionTarget(float(t[k]), float(m.TLat),
                                                            float(m.TLng), float(m.TAW))))


def _modes_and_mission(tl: Any, recs: dict[str, list[Any]], ts: Any) -> None:
    events: list[tuple[float, int, Any]] = [(ts(m), 0, m) for m in recs["MODE"]]
    events += [(ts(m), 1, m) for m in recs["MSG"]]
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
    for m in recs["CMD"]:  # the last upload wins, item by item
        tl.items[int(m.CNum)] = wire.MissionItem(
            int(m.CNum), int(m.Frame), int(m.CId), 0, 1, float(m.Prm1), float(m.Prm2),
            float(m.Prm3), float(m.Prm4), float(m.Lat), float(m.Lng), float(m.Alt))
    if recs["CMD"]:
        total = int(recs["CMD"][-1].CTot)
        tl.items = {k: v for k, v in tl.items.items() if k < total}
