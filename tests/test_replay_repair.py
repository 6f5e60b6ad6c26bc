"""Replay on logs the tests make themselves (no ../shared): the DO_JUMP mission, corrupt
record times, the vehicle's own mode names, fixes without a position. Expected values come
from pymavlink's reader and the log's own fields, never from the replay's output."""

import json
import math
import struct

import numpy as np
import pytest
from flightlog import T0_S, write_records
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.app.cli import main
from companion.app.replay import replay
from companion.mavlink.tlogscan import scan_tlog


def pymavlink_read(path):
    """(good messages, bad frames, first and last record time s, MISSION_COUNT.count of the
    vehicle), by pymavlink's own tlog reader."""
    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    good = bad = 0
    times = []
    count = None
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        good += 1
        times.append(m._timestamp)
        if m.get_type() == "MISSION_COUNT" and m.get_srcSystem() == 1:
            count = m.count
    return good, bad, times[0], times[-1], count


def record_starts(path) -> list[int]:
    """File offsets of every record, by walking the frame lengths here (not the scanner)."""
    data = path.read_bytes()
    out, i = [], 0
    while i + 10 <= len(data):
        out.append(i)
        magic, plen = data[i + 8], data[i + 9]
        i += 8 + (12 + plen + (13 if data[i + 10] & 1 else 0) if magic == 0xFD else 8 + plen)
    return out


def set_times(src, dst, changes: dict[int, int]) -> None:
    """Copy a tlog, XOR-ing the timestamp of record k with changes[k] (bit flips)."""
    data = bytearray(src.read_bytes())
    starts = record_starts(src)
    for k, flip in changes.items():
        o = starts[k]
        (t,) = struct.unpack(">Q", data[o:o + 8])
        data[o:o + 8] = struct.pack(">Q", t ^ flip)
    dst.write_bytes(bytes(data))


def test_jump_mission_replays_as_flown_and_counts_like_pymavlink(jump_log, tmp_path) -> None:
    out = tmp_path / "r"
    assert main(["replay", str(jump_log), "--out", str(out), "--quiet", "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    good, bad, t_first, t_last, count = pymavlink_read(jump_log)
    assert (m["messages"], m["bad_frames"]) == (good, bad)
    assert m["mission_items"] == count == 8
    assert m["duration_s"] == pytest.approx(t_last - t_first, abs=1e-3)
    assert m["timestamp_repairs"] == 0 and m["timestamp_back_steps"] == 0
    assert m["vehicle"]["flavour"] == "arduplane"
    assert set(m["mode_time_s"]) == {"AUTO"}
    r = replay(str(jump_log), progress=False)
    seqs = r.rows["seq"][r.rows["seq"] >= 0].tolist()
    runs = [s for k, s in enumerate(seqs) if k == 0 or s != seqs[k - 1]]
    # DO_JUMP (item 5) back to 2 once: the box 2-3-4 is flown twice, then 6 and the loiter 7
    assert runs == [2, 3, 4, 2, 3, 4, 6, 7]


@pytest.mark.parametrize("which", ["first", "second", "middle", "last"])
@pytest.mark.parametrize("bit", [20, 33, 62])
def test_one_corrupt_record_time_moves_nothing(jump_log, tmp_path, which, bit) -> None:
    n = len(record_starts(jump_log))
    k = {"first": 0, "second": 1, "middle": n // 2, "last": n - 1}[which]
    bad = tmp_path / "t.tlog"
    set_times(jump_log, bad, {k: 1 << bit})  # bit 33: +2.4 h, the case seen
    clean, s = replay(str(jump_log), progress=False), scan_tlog(bad)
    r = replay(str(bad), progress=False)
    assert abs(r.metrics["duration_s"] - clean.metrics["duration_s"]) <= 1.0
    assert s.timestamp_repairs == 1 and r.metrics["timestamp_repairs"] == 1
    assert r.metrics["xtrack_median_abs_diff_m"] == pytest.approx(
        clean.metrics["xtrack_median_abs_diff_m"], abs=1e-3)
    assert r.metrics["mode_time_s"]["AUTO"] == pytest.approx(
        clean.metrics["mode_time_s"]["AUTO"], abs=1.0)


# (after the last record that carries a boot time, only the 9 neighbours vote: a run there is
# caught up to 4 long, so the last run here ends well before the log does)
@pytest.mark.parametrize("start", [0, 1000, -60])
def test_a_run_of_corrupt_times_is_caught_by_the_boot_clock(jump_log, tmp_path, start) -> None:
    n = len(record_starts(jump_log))
    first = start % n
    bad = tmp_path / "t.tlog"
    set_times(jump_log, bad, {k: 1 << 35 for k in range(first, first + 12)})
    s, s0 = scan_tlog(bad), scan_tlog(jump_log)
    assert s.timestamp_repairs == 12
    assert abs((s.t_us[-1] - s.t_us[0]) - (s0.t_us[-1] - s0.t_us[0])) <= 1_000_000


def test_a_real_gap_in_the_log_is_kept(jump_log, tmp_path) -> None:
    # every record of the second half 60 s later (a pause in recording, a GCS clock step):
    # a step shared by hundreds of records is not a corrupt record, and must stay
    good, _, t_first, t_last, _ = pymavlink_read(jump_log)
    data = bytearray(jump_log.read_bytes())
    starts = record_starts(jump_log)
    half = len(starts) // 2
    for o in starts[half:]:
        (t,) = struct.unpack(">Q", data[o:o + 8])
        data[o:o + 8] = struct.pack(">Q", t + 60_000_000)
    p = tmp_path / "gap.tlog"
    p.write_bytes(bytes(data))
    s = scan_tlog(p)
    assert s.timestamp_repairs == 0
    assert (s.t_us[-1] - s.t_us[0]) * 1e-6 == pytest.approx(t_last - t_first + 60.0, abs=1e-3)


# ---- the vehicle's own mode names, and fixes without a position ---------------------------

def _fix(t_s: float, lat_deg: float, lon_deg: float):
    return mav.MAVLink_global_position_int_message(int(t_s * 1000), int(lat_deg * 1e7),
                                                   int(lon_deg * 1e7), 600000, 100000,
                                                   2000, 0, 0, 0)


def _hb(vtype: int, autopilot: int, custom: int):
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    return mav.MAVLink_heartbeat_message(vtype, autopilot, base, custom, 4, 3)


def _flight(hb, seconds: float = 20.0, gps=None, position=None):
    """Records of a straight northward flight at 20 m/s with a 1 Hz heartbeat and 5 Hz fixes;
    gps(t) -> GPS_RAW_INT.fix_type (None: no GPS_RAW_INT), position(t) -> (lat, lon)."""
    lat0, lon0 = -35.36, 149.16
    recs = []
    for k in range(int(seconds * 5)):
        t = 0.2 * k
        if k % 5 == 0:
            recs.append((t, hb))
        if gps is not None:
            recs.append((t, mav.MAVLink_gps_raw_int_message(int(t * 1e6), gps(t), 0, 0, 0,
                                                            65535, 65535, 65535, 65535, 10)))
        lat, lon = position(t) if position else (lat0 + 20.0 * t / 111_000.0, lon0)
        recs.append((t + 0.01, _fix(t, lat, lon)))
    return recs


@pytest.mark.parametrize("vtype, custom, flavour", [
    (mav.MAV_TYPE_QUADROTOR, 3, "arducopter"),  # AUTO (it was read as ArduPlane's TRAINING)
    (mav.MAV_TYPE_HEXAROTOR, 6, "arducopter"),  # RTL
    (mav.MAV_TYPE_SUBMARINE, 19, "ardusub"),  # MANUAL
    (mav.MAV_TYPE_FIXED_WING, 10, "arduplane"),  # AUTO
    (mav.MAV_TYPE_VTOL_QUADROTOR, 17, "arduplane"),  # QSTABILIZE: a QuadPlane
])
def test_ardupilot_mode_names_follow_the_vehicle_type(tmp_path, vtype, custom, flavour) -> None:
    hb = _hb(vtype, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, custom)
    p = tmp_path / "v.tlog"
    write_records(p, _flight(hb))
    m = replay(str(p), progress=False).metrics
    assert m["vehicle"]["flavour"] == flavour
    # pymavlink's own naming of the same heartbeat
    assert list(m["mode_time_s"]) == [mavutil.mode_string_v10(hb)]


def test_px4_mode_names(tmp_path) -> None:
    # PX4's custom_mode: main mode in byte 2, sub mode in byte 3 (px4_custom_mode.h):
    # AUTO (4) / MISSION (4)
    hb = _hb(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_PX4, (4 << 16) | (4 << 24))
    p = tmp_path / "px4.tlog"
    write_records(p, _flight(hb))
    m = replay(str(p), progress=False).metrics
    assert m["vehicle"]["flavour"] == "px4" and list(m["mode_time_s"]) == ["AUTO_MISSION"]
    assert mavutil.mode_string_v10(hb) == "MISSION"  # pymavlink names the sub mode alone


def test_fixes_without_a_3d_fix_or_at_0_0_are_left_out(tmp_path) -> None:
    hb = _hb(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 10)

    def gps(t):  # 2D fix from 4 s to 8 s
        return 2 if 4.0 <= t < 8.0 else 3

    def position(t):  # no position (zeros) for the first 2 s
        return (0.0, 0.0) if t < 2.0 else (-35.36 + 20.0 * t / 111_000.0, 149.16)

    recs = _flight(hb, 20.0, gps, position)
    p = tmp_path / "nofix.tlog"
    write_records(p, recs)
    r = replay(str(p), progress=False)
    n_fix = sum(1 for _, msg in recs if msg.get_type() == "GLOBAL_POSITION_INT")
    assert r.metrics["fixes_left_out"] == {"no_position": 10, "no_3d_fix": 20}
    assert r.metrics["fixes"] == n_fix - 30 == r.rows["t_s"].size
    assert (np.abs(r.rows["lat_deg"]) > 1.0).all()
    # the track spans the flight flown (20 m/s for 18 s), not 5,900 km to (0, 0)
    span = math.hypot(np.ptp(r.rows["north_m"]), np.ptp(r.rows["east_m"]))
    assert span == pytest.approx(20.0 * (19.8 - 2.0), abs=1.0)
    assert T0_S > 0


def test_a_clean_log_at_a_sitl_speed_up_with_a_sparse_start_needs_no_repair(jump_log,
                                                                            tmp_path) -> None:
    # recorded at 10x: record times advance a tenth as fast as the vehicle's boot clock, and
    # a GCS's 1 Hz heartbeats come first, seconds before the vehicle is heard (as the demo's
    # own log does)
    data = jump_log.read_bytes()
    starts = record_starts(jump_log) + [len(data)]
    (t0,) = struct.unpack(">Q", data[:8])
    gcs = mav.MAVLink(None, 255, 190)
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    out = b"".join(struct.pack(">Q", t0 - (6 - k) * 1_000_000) + hb.pack(gcs) for k in range(6))
    for a, b in zip(starts, starts[1:], strict=False):
        (t,) = struct.unpack(">Q", data[a:a + 8])
        out += struct.pack(">Q", t0 + (t - t0) // 10) + data[a + 8:b]
    p = tmp_path / "fast.tlog"
    p.write_bytes(out)
    s = scan_tlog(p)
    assert (s.timestamp_repairs, s.timestamp_back_steps) == (0, 0)
    _, _, t_first, t_last, _ = pymavlink_read(p)
    assert (s.t_us[-1] - s.t_us[0]) * 1e-6 == pytest.approx(t_last - t_first, abs=1e-3)
