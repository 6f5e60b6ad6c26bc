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


def pymavlink_counts(path) -> tuple[int, int]:
    log = mavutil.mavlink_connection(str(path), robust_parsing=True, dialect="ardupilotmega")
    good = bad = 0
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
        else:
            good += 1
    return good, bad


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


def test_cuav_mission_with_its_do_jump_and_the_autopilots_xtrack() -> None:
    r = replay(str(CUAV), progress=False, laws=["lqr", "l1"])
    m = r.metrics
    assert m["mission_items"] == 12 and m["path_source"] == "log mission"
    assert m["mode_time_s"] == {"AUTO": pytest.approx(185, abs=1)}
    assert m["xtrack_median_abs_diff_m"] <= 0.3
    assert m["autopilot_median_abs_xtrack_m"] == pytest.approx(2.2, abs=0.3)
    # the DO_JUMP loop was flown twice: the leg 5 -> 2 appears, and every seq 2..5 recurs
    seqs = r.rows["seq"].tolist()
    changes = [b for a, b in zip(seqs, seqs[1:], strict=False) if a != b]
    assert changes.count(2) >= 2
    assert np.nanmax(np.abs(r.rows["bank_lqr_deg"])) <= 35.0 + 1e-9  # the bank limit


def _corrupt(src, dst, seed: int) -> None:
    rng = random.Random(seed)
    data = bytearray(src.read_bytes())
    for _ in range(40):  # bit flips inside frames: CRC failures
        data[rng.randrange(100, len(data))] ^= 1 << rng.randrange(8)
    dst.write_bytes(bytes(data))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_corrupted_logs_count_like_pymavlink(tmp_path, seed) -> None:
    bad_log = tmp_path / "bad.tlog"
    _corrupt(CUAV, bad_log, seed)
    s = scan_tlog(bad_log)
    good, bad = pymavlink_counts(bad_log)
    assert (s.messages, s.bad_frames) == (good, bad)
    assert s.bad_frames > 0


def test_bogus_timestamps_are_counted_and_repaired(tmp_path) -> None:
    data = bytearray(CUAV.read_bytes())
    # the first record's timestamp -> 0, a later one -> far future
    data[0:8] = struct.pack(">Q", 0)
    s0 = scan_tlog(CUAV)
    off = int(s0.payload_off[500]) - (10 if s0.v2[500] else 6) - 8
    data[off:off + 8] = struct.pack(">Q", 2**62)
    p = tmp_path / "ts.tlog"
    p.write_bytes(bytes(data))
    s = scan_tlog(p)
    assert s.bogus_timestamps >= 2
    assert (s.t_us[1:] >= s.t_us[:-1]).all()
    assert (s.t_us.max() - s.t_us.min()) * 1e-6 < 400


def test_truncated_log_and_non_tlog(tmp_path, capsys) -> None:
    p = tmp_path / "cut.tlog"
    p.write_bytes(CUAV.read_bytes()[:200000] + b"\x00\x01\x02")
    assert main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 0
    junk = tmp_path / "notes.tlog"
    junk.write_text("this is not a log\n" * 50)
    assert main(["replay", str(junk), "--out", str(tmp_path / "o2"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a tlog" in err[0]


def test_picks_the_vehicle_and_refuses_an_absent_sysid(tmp_path, capsys) -> None:
    dk = SHARED_TLOGS / "copter_real_dronekit_flight_replay_2015.tlog"
    r = replay(str(dk), progress=False)
    assert r.metrics["vehicle"]["sysid"] == 1
    rc = main(["replay", str(dk), "--out", str(tmp_path), "--sysid", "99", "--quiet"])
    assert rc == 2 and "--sysid 99" in capsys.readouterr().err


def test_mission_file_is_the_fallback_path(tmp_path) -> None:
    # a log with no mission items: the demo's mission file gives the path
    from companion.app.demo import demo_mission
    from companion.flight.missions import write_mission_file

    mf = tmp_path / "m.plan"
    write_mission_file(mf, demo_mission())
    dk = SHARED_TLOGS / "copter_real_dronekit_flight_replay_2015.tlog"
    r = replay(str(dk), mission_file=str(mf), progress=False)
    assert r.metrics["path_source"] == "mission file"


async def test_live_replay_serves_the_recorded_frames(tmp_path) -> None:
    import asyncio
    import socket

    from companion.shells.transport import parse_endpoint
    from sitl_mock.replay import serve_replay

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    port = rx.getsockname()[1]
    stop = asyncio.Event()
    task = asyncio.create_task(serve_replay(str(CUAV), [parse_endpoint(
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
