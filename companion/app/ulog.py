"""PX4 ULog (``.ulg``) logs as a replay timeline, read with pyulog (the optional extra
``pip install .[ulog]``; imported only when a ULog is replayed).

Topics taken (PX4 msg/*.msg):

- vehicle_global_position: lat, lon (deg), alt (m AMSL): the fixes; the NED velocity from
  vehicle_local_position (vx, vy, vz m/s, heading rad), interpolated to each fix, and the
  height above the local origin (alt - ref_alt).
- vehicle_attitude.q: the bank flown; vehicle_attitude_setpoint.q_d: the bank demanded.
- vehicle_status: nav_state (PX4's navigation state, mapped to the MAVLink custom mode as
  commander's ``get_px4_custom_mode`` does) and arming_state (2 = armed).
- mission_result.seq_current: the active mission item; navigator_mission_item: each item as
  the navigator started it (nav_cmd, lat/lon, loiter_radius, negative = counter-clockwise).
- position_setpoint_triplet.current: the navigator's target (lat/lon in double precision).
- npfg_status.signed_track_error (m): NPFG's own cross-track,
  ``unit_path_tangent.cross(path_pos_to_vehicle)`` (src/lib/npfg/npfg.cpp) in the north-east
  plane: + right of the direction of travel, on lines and loiters alike, which is our
  convention (companion.core.path), so it is compared as it is.
- the initial parameters (NAV_LOITER_RAD, FW_R_LIM, ...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.app.dataflash import LogStats, quiet_output
from companion.core.errors import InputError
from companion.mavlink import wire
from companion.mavlink.autopilots import PX4, px4_custom_mode
from companion.mavlink.wire import M

TOPICS = ["vehicle_global_position", "vehicle_local_position", "vehicle_attitude",
          "vehicle_attitude_setpoint", "vehicle_status", "mission_result",
          "navigator_mission_item", "position_setpoint_triplet", "npfg_status"]
# vehicle_status.nav_state -> (main, sub) custom mode (commander/px4_custom_mode.h)
NAV_STATE_MODES = {0: (1, 0), 1: (2, 0), 2: (3, 0), 3: (4, 4), 4: (4, 3), 5: (4, 5),
                   10: (5, 0), 12: (4, 6), 14: (6, 0), 15: (7, 0), 17: (4, 2), 18: (4, 6),
                   19: (4, 8), 20: (4, 9), 22: (3, 0)}


def _load(path: str) -> Any:
    try:
        from pyulog import ULog
    except ImportError:
        raise InputError(f"{path}: reading ULog needs pyulog: pip install '.[ulog]'") from None
    try:
        with quiet_output():
            return ULog(path, TOPICS, parse_header_only=False)  # it prints its warnings
    except Exception as exc:  # pyulog raises anything on a damaged file
        raise InputError(f"{path}: not a readable ULog ({type(exc).__name__})") from None


def read_ulog(path: str) -> tuple[Any, float, LogStats]:
    """(Timeline, duration_s, log stats) for :func:`companion.app.replay.replay`."""
    from companion.app.replay import Timeline

    ulog = _load(path)
    d = {x.name: x.data for x in ulog.data_list if x.multi_id == 0}
    gp = d.get("vehicle_global_position")
    if gp is None or len(gp["timestamp"]) == 0:
        raise InputError(f"{path}: no vehicle_global_position (not a vehicle log?)")
    t0_us = int(ulog.start_timestamp)
    st = d.get("vehicle_status")
    sysid = int(st["system_id"][0]) if st is not None and "system_id" in st else 1
    tl = Timeline(t0_us, PX4, sysid, 1)
    tl.xtrack_convention = "ours"

    def ts(arr: Any) -> np.ndarray:
        return (np.asarray(arr, dtype=np.float64) - t0_us) * 1e-6

    _fixes(tl, d, ts)
    _attitude(tl, d, ts)
    _modes(tl, st, ts)
    _mission(tl, d, ts)
    _track_error(tl, d, ts)
    tl.params = _numbers(ulog.initial_parameters)
    # the last fix, not the header's last_timestamp (garbage in a damaged file)
    t_end = tl.fixes[-1][0] if tl.fixes else 0.0
    n = sum(len(x.data["timestamp"]) for x in ulog.data_list)
    stats = LogStats("ULog (.ulg)", n)
    return tl, t_end, stats


def _numbers(params: dict[str, Any]) -> dict[str, float]:
    out = {}
    for k, v in params.items():
        if isinstance(v, int | float | np.number) and math.isfinite(float(v)):
            out[str(k)] = float(v)
    return out


def _good_fix(gp: Any, k: int, t: float, last: float) -> bool:
    """Finite, on the globe, and after the previous fix by less than an hour (a damaged
    record's time jumps anywhere)."""
    lat, lon, alt = float(gp["lat"][k]), float(gp["lon"][k]), float(gp["alt"][k])
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
            and abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(t)):
        return False
    return t > last and (last == -math.inf or t - last < 3600.0)


def _fixes(tl: Any, d: dict[str, Any], ts: Any) -> None:
    gp, lp = d["vehicle_global_position"], d.get("vehicle_local_position")
    t = ts(gp["timestamp"])
    if lp is not None and len(lp["timestamp"]):
        tl_ = ts(lp["timestamp"])
        vn, ve, vd = (np.interp(t, tl_, lp[k]) for k in ("vx", "vy", "vz"))
        hdg = np.interp(t, tl_, np.unwrap(lp["heading"]))
        rel = np.asarray(gp["alt"]) - np.interp(t, tl_, lp["ref_alt"])
    else:
        vn = ve = vd = hdg = rel = np.full(t.size, np.nan)
    last = -math.inf
    for k in range(t.size):
        if not _good_fix(gp, k, float(t[k]), last):
            continue  # a damaged record: left out, as the tlog scan leaves bad frames out
        last = float(t[k])
        tl.fixes.append((float(t[k]), wire.GlobalPosition(
            float(t[k]), float(gp["lat"][k]), float(gp["lon"][k]), float(gp["alt"][k]),
            float(rel[k]), float(vn[k]), float(ve[k]), float(vd[k]),
            float(hdg[k]) % (2 * math.pi) if math.isfinite(hdg[k]) else None)))


def _roll(data: Any, prefix: str) -> np.ndarray:
    w, x, y, z = (np.asarray(data[f"{prefix}[{i}]"], dtype=np.float64) for i in range(4))
    return np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def _attitude(tl: Any, d: dict[str, Any], ts: Any) -> None:
    att = d.get("vehicle_attitude")
    if att is not None:
        tl.attitude = list(zip(ts(att["timestamp"]).tolist(), _roll(att, "q").tolist(),
                               strict=True))


def _modes(tl: Any, st: Any, ts: Any) -> None:
    if st is None:
        return
    t = ts(st["timestamp"])
    for k in range(t.size):
        main, sub = NAV_STATE_MODES.get(int(st["nav_state"][k]), (0, 0))
        name = PX4.mode_name(px4_custom_mode(main, sub))
        armed = int(st["arming_state"][k]) == 2
        if not tl.modes or tl.modes[-1][1:] != (name, armed):
            tl.modes.append((float(t[k]), name, armed))


def _mission(tl: Any, d: dict[str, Any], ts: Any) -> None:
    mr = d.get("mission_result")
    if mr is not None:
        for t, seq in zip(ts(mr["timestamp"]).tolist(), mr["seq_current"].tolist(),
                          strict=True):
            if not tl.mission_current or tl.mission_current[-1][1] != seq:
                tl.mission_current.append((t, int(seq)))
    mi = d.get("navigator_mission_item")
    if mi is not None:
        for k in range(len(mi["timestamp"])):
            cmd = int(mi["nav_cmd"][k])
            r = float(mi["loiter_radius"][k])
            tl.items[int(mi["sequence_current"][k])] = wire.MissionItem(
                int(mi["sequence_current"][k]), M.MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 1,
                0.0, 0.0, r, 0.0, float(mi["latitude"][k]), float(mi["longitude"][k]),
                float(mi["altitude"][k]))
    sp = d.get("position_setpoint_triplet")
    if sp is not None:
        for k, t in enumerate(ts(sp["timestamp"]).tolist()):
            lat, lon = float(sp["current.lat"][k]), float(sp["current.lon"][k])
            if sp["current.valid"][k] and math.isfinite(lat) and math.isfinite(lon):
                tl.targets.append((t, wire.PositionTarget(t, lat, lon,
                                                          float(sp["current.alt"][k]))))


def _track_error(tl: Any, d: dict[str, Any], ts: Any) -> None:
    ns = d.get("npfg_status")
    if ns is None:
        return
    t = ts(ns["timestamp"])
    sp = d.get("vehicle_attitude_setpoint")
    demand = (np.interp(t, ts(sp["timestamp"]), _roll(sp, "q_d")) if sp is not None
              else np.full(t.size, np.nan))
    for k in range(t.size):
        tl.nav.append((float(t[k]), wire.NavOutput(
            float(demand[k]), math.nan, float(ns["bearing"][k]), math.nan, math.nan, math.nan,
            float(ns["signed_track_error"][k]))))
