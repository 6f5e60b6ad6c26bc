import json
import random
import struct
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, SHARED_TLOGS
from pymavlink import mavutil

from companion.app.cli import main
from companion.app.replay import replay
from companion.mavlink.tlogscan import scan_tlog

LOGS = sorted(SHARED_TLOGS.glob("*.tlog"))
CUAV = SHARED_TLOGS / "plane_sitl_cuav_mission_2018-08-05.tlog"
needs_shared = pytest.mark.skipif(
    not CUAV.exists(), reason=f"needs the shared recorded logs in {SHARED_TLOGS} (the "
    "project's shared/ directory checked out beside this clone; shared/tlogs/README.md names "
    "each log's public source). The essential cases run on logs the tests make themselves "
    "(test_replay_repair.py).")


def pymavlink_counts(path) -> tuple[int, int]:
    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    good = bad = 0
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
        else:
            good += 1
    return good, bad


def pymavlink_facts(path) -> dict:
    """What pymavlink's reader says of a log: the vehicle's MISSION_COUNT, the time span,
    and the median |NAV_CONTROLLER_OUTPUT.xtrack_error| while in AUTO."""
    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    count, times, xtrack, mode = None, [], [], None
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        times.append(m._timestamp)
        if m.get_srcSystem() != 1:
            continue
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            mode = mavutil.mode_string_v10(m)
        elif m.get_type() == "MISSION_COUNT":
            count = m.count
        elif m.get_type() == "NAV_CONTROLLER_OUTPUT" and mode == "AUTO":
            xtrack.append(abs(m.xtrack_error))
    return {"count": count, "duration_s": times[-1] - times[0],
            "median_abs_xtrack_m": float(np.median(xtrack))}


@needs_shared
@pytest.mark.parametrize("log", LOGS, ids=[p.name for p in LOGS])
def test_every_shared_log_replays_and_counts_bad_frames_as_pymavlink(log, tmp_path) -> None:
    out = tmp_path / "r"
    assert main(["replay", str(log), "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    good, bad = pymavlink_counts(log)
    assert m["bad_frames"] == bad and m["messages"] == good
    assert (out / "replay.csv").stat().st_size > 1000
    assert (out / "track.png").exists()
    assert (out / "ys.png").exists() == ("ys.png" in m["plots"])
    assert ("ys.png" in m["plots"]) == (m["path_source"] != "none")
    assert sum(m["mode_time_s"].values()) == pytest.approx(m["duration_s"], rel=0.05)


@needs_shared
def test_cuav_mission_with_its_do_jump_and_the_autopilots_xtrack() -> None:
    r = replay(str(CUAV), progress=False, laws=["lqr", "l1"])
    m = r.metrics
    facts = pymavlink_facts(CUAV)
    assert m["mission_items"] == facts["count"] and m["path_source"] == "log mission"
    assert m["mode_time_s"] == {"AUTO": pytest.approx(facts["duration_s"], abs=0.1)}
    # our cross-track against ArduPilot's own: 0.044 m median measured
    assert m["xtrack_median_abs_diff_m"] <= 0.09
    # the autopilot's |xtrack| paired to the fixes, against its own NAV_CONTROLLER_OUTPUTs
    assert m["autopilot_median_abs_xtrack_m"] == pytest.approx(facts["median_abs_xtrack_m"],
                                                               rel=0.15)
    # the DO_JUMP loop was flown twice: the leg 5 -> 2 appears, and every seq 2..5 recurs
    seqs = r.rows["seq"].tolist()
    changes = [b for a, b in zip(seqs, seqs[1:], strict=False) if a != b]
    assert changes.count(2) >= 2


def _corrupt(src, dst, seed: int) -> None:
    rng = random.Random(seed)
    data = bytearray(src.read_bytes())
    for _ in range(40):  # bit flips inside frames: CRC failures
        data[rng.randrange(100, len(data))] ^= 1 << rng.randrange(8)
    dst.write_bytes(bytes(data))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_corrupted_logs_count_like_pymavlink(jump_log, tmp_path, seed) -> None:
    bad_log = tmp_path / "bad.tlog"
    _corrupt(jump_log, bad_log, seed)
    s = scan_tlog(bad_log)
    good, bad = pymavlink_counts(bad_log)
    assert (s.messages, s.bad_frames) == (good, bad)
    assert s.bad_frames > 0


def test_bogus_timestamps_are_counted_and_repaired(jump_log, tmp_path) -> None:
    data = bytearray(jump_log.read_bytes())
    # the first record's timestamp -> 0, a later one -> far future
    data[0:8] = struct.pack(">Q", 0)
    s0 = scan_tlog(jump_log)
    off = int(s0.payload_off[500]) - (10 if s0.v2[500] else 6) - 8
    data[off:off + 8] = struct.pack(">Q", 2**62)
    p = tmp_path / "ts.tlog"
    p.write_bytes(bytes(data))
    s = scan_tlog(p)
    assert s.timestamp_repairs == 2
    assert (s.t_us[1:] >= s.t_us[:-1]).all()
    assert (s.t_us.max() - s.t_us.min()) == pytest.approx(s0.t_us.max() - s0.t_us.min(),
                                                            abs=1_000_000)


def test_truncated_log_and_non_tlog(jump_log, tmp_path, capsys) -> None:
    p = tmp_path / "cut.tlog"
    p.write_bytes(jump_log.read_bytes()[:200000] + b"\x00\x01\x02")
    assert main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 0
    junk = tmp_path / "notes.tlog"
    junk.write_text("this is not a log\n" * 50)
    assert main(["replay", str(junk), "--out", str(tmp_path / "o2"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a tlog" in err[0]


def without_mission(src, dst) -> None:
    """A copy of a tlog without its MISSION_ITEM(_INT) records (ids 39 and 73)."""
    s = scan_tlog(src)
    keep = [s.frame(i) for i in range(s.messages) if int(s.msgid[i]) not in (39, 73)]
    times = [int(s.t_us[i]) for i in range(s.messages) if int(s.msgid[i]) not in (39, 73)]
    dst.write_bytes(b"".join(struct.pack(">Q", t) + f for t, f in zip(times, keep,
                                                                      strict=True)))


def test_picks_the_vehicle_and_refuses_an_absent_sysid(jump_log, tmp_path, capsys) -> None:
    # the log holds the mock (1:1) and the companion (1:191, an onboard controller)
    r = replay(str(jump_log), progress=False)
    assert (r.metrics["vehicle"]["sysid"], r.metrics["vehicle"]["compid"]) == (1, 1)
    rc = main(["replay", str(jump_log), "--out", str(tmp_path), "--sysid", "99", "--quiet"])
    assert rc == 2 and "--sysid 99" in capsys.readouterr().err


def test_mission_file_is_the_fallback_path(jump_log, tmp_path) -> None:
    # a log with no mission items: the mission file gives the path
    from flightlog import JUMP_MISSION

    from companion.flight.missions import write_mission_file

    bare = tmp_path / "bare.tlog"
    without_mission(jump_log, bare)
    assert replay(str(bare), progress=False).metrics["path_source"] != "log mission"
    mf = tmp_path / "m.plan"
    write_mission_file(mf, JUMP_MISSION)
    r = replay(str(bare), mission_file=str(mf), progress=False)
    assert r.metrics["path_source"] == "mission file"
    assert r.metrics["mission_items"] == len(JUMP_MISSION)


async def test_live_replay_serves_the_recorded_frames(jump_log) -> None:
    import asyncio
    import socket

    from companion.shells.transport import parse_endpoint
    from sitl_mock.replay import serve_replay

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    port = rx.getsockname()[1]
    stop = asyncio.Event()
    task = asyncio.create_task(serve_replay(str(jump_log), [parse_endpoint(
        f"udpout:127.0.0.1:{port}")], speed=20.0, quiet=True, stop=stop))
    loop = asyncio.get_running_loop()
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    types = set()
    t0 = loop.time()
    while loop.time() - t0 < 10 and not {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= types:
        data = await asyncio.wait_for(loop.sock_recv(rx, 4096), 5)
        for m in parser.parse_buffer(data) or []:
            types.add(m.get_type())
    stop.set()
    await asyncio.wait_for(task, 5)
    rx.close()
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= types


def test_sitl_mock_replay_cli_rejects_a_non_tlog(tmp_path) -> None:
    junk = tmp_path / "x.tlog"
    junk.write_bytes(b"\x00" * 100)
    r = subprocess.run([sys.executable, "-m", "sitl_mock", "--replay", str(junk), "--out",
                        "udpout:127.0.0.1:9"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "not a tlog" in r.stderr
