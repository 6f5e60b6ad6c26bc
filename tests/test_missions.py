import json

import pytest

from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.path import Line, Orbit
from companion.flight.missions import (
    execution_order,
    items_to_mission,
    read_mission_file,
    waypoint,
    write_mission_file,
)
from companion.mavlink.wire import M, MissionItem

F = LocalFrame(-35.363261, 149.165230, 584.0)


def wp(seq, n, e, cmd=M.MAV_CMD_NAV_WAYPOINT, p3=0.0):
    lat, lon, _ = F.to_geodetic(n, e, 0)
    return waypoint(seq, lat, lon, 100.0, cmd, p3)


def jump(seq, target, repeat):
    return MissionItem(seq, 2, M.MAV_CMD_DO_JUMP, 0, 1, target, repeat, 0, 0, 0, 0, 0)


ITEMS = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 1000, 0), wp(3, 1000, 1000), jump(4, 2, 1),
         wp(5, 0, 1000), wp(6, 0, 1600, M.MAV_CMD_NAV_LOITER_UNLIM, -300)]


def test_execution_order_unrolls_do_jump() -> None:
    seqs = [it.seq for it in execution_order(ITEMS)]
    assert seqs == [1, 2, 3, 2, 3, 5, 6]


def test_items_to_mission_builds_legs_and_the_orbit() -> None:
    lm = items_to_mission(ITEMS, F)
    segs = lm.mission.segments
    assert isinstance(segs[0], Line) and segs[0].length_m == pytest.approx(1000, abs=0.5)
    assert isinstance(segs[-1], Orbit) and not segs[-1].clockwise
    assert segs[-1].radius_m == 300
    assert lm.item_seq[-1] == 6
    # the leg into the loiter ends on its edge
    assert isinstance(segs[-2], Line)
    assert segs[-2].e2_m == pytest.approx(1300, abs=0.5)


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_mission_files_round_trip(tmp_path, suffix) -> None:
    p = tmp_path / f"m{suffix}"
    write_mission_file(p, ITEMS)
    back = read_mission_file(p)
    assert len(back) == len(ITEMS)
    for a, b in zip(ITEMS, back, strict=True):
        assert (a.command, a.seq) == (b.command, b.seq)
        assert a.lat_deg == pytest.approx(b.lat_deg, abs=1e-9)
        assert a.param3 == pytest.approx(b.param3)
    if suffix == ".plan":
        doc = json.loads(p.read_text())
        assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2


@pytest.mark.parametrize("text, fragment", [
    ("QGC WPL 110\n0\t1\t0\n", "line 2: expected 12 fields"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tx\t1\t1\t1\n", "line 2: a field is not a number"),
    ("{\"mission\": 3}", "not a QGroundControl plan"),
    ("hello", "not a mission file"),
])
def test_bad_mission_files_are_one_line_errors(tmp_path, text, fragment) -> None:
    p = tmp_path / "bad.waypoints"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        read_mission_file(p)
    assert fragment in str(e.value) and "\n" not in str(e.value)
