"""Missions that cannot be flown are refused, the same way for `run`, `simulate`,
`sitl-mock --mission` and missions downloaded from the autopilot (issue 9). Each case failed on
the old code as noted."""

import json
import math

import pytest
from harness import Loop
from test_missions import wp

from companion.app.cli import main
from companion.core.path import min_turn_radius_m
from companion.flight.controller import CompanionConfig, FailsafeConfig
from companion.flight.failsafes import Failsafes
from companion.flight.missions import waypoint, write_mission_file
from companion.mavlink.wire import M, MissionItem
from sitl_mock.cli import main as mock_main
from sitl_mock.vehicle import MockConfig

HOME = (-35.363261, 149.165230)


def wpl(tmp_path, rows, name="m.waypoints"):
    p = tmp_path / name
    write_mission_file(p, rows)
    return p


def run_mission(path, capsys) -> tuple[int, str]:
    code = main(["run", "--mission", str(path), "--no-tlog", "--quiet"])
    err = capsys.readouterr().err.strip()
    return code, err


def one_line(err: str, fragment: str) -> None:
    assert fragment in err and len(err.splitlines()) == 1, err


def items(*pts) -> list[MissionItem]:
    out = [waypoint(0, *HOME, 584.0)]
    out += [waypoint(k + 1, lat, lon, 100.0) for k, (lat, lon) in enumerate(pts)]
    return out


@pytest.mark.parametrize("pts, fragment", [
    ([(95.0, 149.2), (-35.3, 149.2)], "outside -90..90"),  # old: flown, ys NaN
    ([(-35.36, 149.17), (-35.36, 59.0)], "beyond max_from_home_m"),  # 8,000 km: old: flown
    ([(-35.228, 149.165), (-35.498, 149.165)], "a 30.0 km leg, longer than max_leg_m"),
    ([(-35.36, 149.17), (0.0, 0.0)], "lat 0 lon 0: no position"),
])
def test_run_refuses_unflyable_waypoints(tmp_path, capsys, pts, fragment) -> None:
    code, err = run_mission(wpl(tmp_path, items(*pts)), capsys)
    assert code == 2
    one_line(err, fragment)


def test_home_at_lat_95_is_one_line_not_a_pyproj_traceback(tmp_path, capsys) -> None:
    rows = items((-35.36, 149.17), (-35.35, 149.17))
    rows[0] = waypoint(0, 95.0, 149.0, 584.0)
    code, err = run_mission(wpl(tmp_path, rows), capsys)
    assert code == 2
    one_line(err, "home (item 0) at lat 95")


def test_a_plan_latitude_null_is_not_read_as_0(tmp_path, capsys) -> None:
    # old code: read as 0, a 3,671 km leg, flown
    p = tmp_path / "m.plan"
    write_mission_file(p, items((-35.36, 149.17), (-35.35, 149.17)))
    doc = json.loads(p.read_text())
    doc["mission"]["items"][1]["params"][4] = None
    p.write_text(json.dumps(doc))
    code, err = run_mission(p, capsys)
    assert code == 2
    one_line(err, "latitude, longitude or altitude is null")
    doc["mission"]["items"][1]["params"][4] = -35.35
    doc["mission"]["plannedHomePosition"][0] = None
    p.write_text(json.dumps(doc))
    code, err = run_mission(p, capsys)
    assert code == 2
    one_line(err, "plannedHomePosition must be [lat, lon, alt]")
    del doc["mission"]["plannedHomePosition"]  # missing: refused as a home at (0, 0)
    p.write_text(json.dumps(doc))
    code, err = run_mission(p, capsys)
    assert code == 2
    one_line(err, "home (item 0) at lat 0 lon 0: no position")


def test_empty_and_home_only_waypoints_are_refused_alike(tmp_path, capsys) -> None:
    # old code: the empty file accepted, home-only refused
    empty = tmp_path / "e.waypoints"
    empty.write_text("QGC WPL 110\n")
    for path in (empty, wpl(tmp_path, items(), "h.waypoints")):
        code, err = run_mission(path, capsys)
        assert code == 2
        one_line(err, "no navigation items")


def test_out_of_order_sequence_numbers_say_so(tmp_path, capsys) -> None:
    # old code: "no navigation items", misleading
    rows = items((-35.36, 149.17), (-35.35, 149.17))
    p = tmp_path / "o.waypoints"
    write_mission_file(p, rows)
    lines = p.read_text().splitlines()
    lines[2] = "5" + lines[2][1:]
    p.write_text("\n".join(lines) + "\n")
    code, err = run_mission(p, capsys)
    assert code == 2
    one_line(err, "sequence numbers must run 0, 1, 2")


def test_simulate_refuses_an_orbit_below_r_min(tmp_path, capsys, scenario_dir) -> None:
    # old code: `simulate` flew a 100 m orbit at 30 m/s silently while `run` refused it
    r_min = min_turn_radius_m(30.0, math.radians(35.0))
    assert round(r_min) == 131  # V^2 / (g tan 35 deg), the figure
    text = (scenario_dir / "s2_centre.toml").read_text()
    text = text.replace("airspeed_m_s = 25.0", "airspeed_m_s = 30.0").replace(
        "radius_m = 600.0", "radius_m = 100.0")
    sc = tmp_path / "tight.toml"
    sc.write_text(text)
    assert main(["simulate", str(sc), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    one_line(capsys.readouterr().err.strip(), "tighter than R_min = 131 m")


def test_sitl_mock_mission_at_lat_95_is_one_line_exit_2(tmp_path, capsys) -> None:
    # old code: OverflowError traceback
    p = wpl(tmp_path, items((95.0, 149.2), (-35.3, 149.2)))
    assert mock_main(["--mission", str(p), "--quiet"]) == 2
    one_line(capsys.readouterr().err.strip(), "outside -90..90")


@pytest.mark.parametrize("mission, fragment", [
    ((wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0), wp(3, 3000, 60, M.MAV_CMD_NAV_LOITER_UNLIM, 60.0)),
     "tighter than R_min"),
    ((wp(0, 0, 0), wp(1, 0, 0), wp(2, 30_000, 0)), "longer than max_leg_m"),
])
def test_a_downloaded_unflyable_mission_refuses_to_engage(mission, fragment) -> None:
    # old code: the 30 km leg was flown; (the orbit was refused already: kept as a check)
    loop = Loop(MockConfig(mission=mission, start_east_m=40.0), CompanionConfig(engage=True))
    loop.run(10.0)
    assert loop.core.mission is None and not loop.core.commanding
    assert not loop.mock.in_guided and loop.core.counters.setpoints_sent == 0
    assert any("refusing the path, not engaging" in n and fragment in n
               for _, n in loop.notices)


def test_the_abort_fires_on_a_non_finite_cross_track() -> None:
    # old code: `abs(nan) > 1000` is False, the abort never fired
    fs = Failsafes(FailsafeConfig(abort_xtrack_m=1000.0))
    assert fs.abort_due(True, float("nan"))
    assert not Failsafes(FailsafeConfig()).abort_due(True, 999.0)
    assert Failsafes(FailsafeConfig()).abort_due(True, float("inf"))


def test_replay_with_a_missing_mission_file_is_an_error(jump_log, tmp_path, capsys) -> None:
    # old code: silently ignored when the log holds a mission
    code = main(["replay", str(jump_log), "--mission", str(tmp_path / "missing.plan"),
                 "--out", str(tmp_path / "r"), "--quiet", "--no-plots"])
    assert code == 2
    one_line(capsys.readouterr().err.strip(), "missing.plan: no such file")
