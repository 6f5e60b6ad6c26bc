"""Missions: the DO_JUMP and loiter rules of companion.flight.missions' docstring, case by
case (ArduPilot: a DO_JUMP repeat of -1 loops forever; a loiter radius of 0 takes
WP_LOITER_RAD, whose default is positive: clockwise)."""

import dataclasses

import pytest
from test_missions import F, jump, wp

from companion.core.path import Line, Orbit
from companion.flight.missions import MAX_JUMP_UNROLL, execution_order, items_to_mission
from companion.mavlink.wire import M


def seqs(items) -> list[int]:
    return [it.seq for it in execution_order(items)]


def test_an_infinite_do_jump_is_unrolled_max_jump_unroll_times() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), wp(3, 500, 500), jump(4, 2, -1),
             wp(5, 0, 500)]
    # the first pass, then the loop 2-3 again once per unrolled jump, then on
    assert seqs(items) == [1, 2, 3] + [2, 3] * MAX_JUMP_UNROLL + [5]
    assert MAX_JUMP_UNROLL >= 1


@pytest.mark.parametrize("repeat, loops", [(0, 0), (1, 1), (2, 2)])
def test_a_counted_do_jump_repeats_as_asked(repeat, loops) -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), jump(3, 1, repeat), wp(4, 500, 500)]
    assert seqs(items) == [1, 2] + [1, 2] * loops + [4]


def test_two_jumps_keep_their_own_counts() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), jump(2, 1, 1), wp(3, 500, 0), jump(4, 3, 2),
             wp(5, 500, 500)]
    assert seqs(items) == [1, 1, 3, 3, 3, 5]


def test_a_jump_to_a_missing_item_ends_the_mission() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), jump(3, 40, 1), wp(4, 500, 500)]
    assert seqs(items) == [1, 2]


def test_execution_stops_at_an_unlimited_loiter_and_skips_non_navigation_items() -> None:
    speed = wp(3, 0, 0, M.MAV_CMD_DO_CHANGE_SPEED)
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), speed,
             wp(4, 500, 500, M.MAV_CMD_NAV_LOITER_UNLIM, 100.0), wp(5, 0, 0)]
    assert seqs(items) == [1, 2, 4]
    # home alone: nothing to fly, ArduPilot never flies item 0 (AP_Mission.h
    # AP_MISSION_FIRST_REAL_COMMAND 1); a home-only mission is announced, not a path
    assert seqs([wp(0, 0, 0)]) == []
    assert seqs([]) == []
    assert [it.seq for it in execution_order(items, skip_home=False)][:2] == [0, 1]


@pytest.mark.parametrize("p3, clockwise, radius", [(0.0, True, 80.0), (120.0, True, 120.0),
                                                    (-120.0, False, 120.0)])
def test_loiter_radius_sign_gives_the_direction_and_0_the_default(p3, clockwise,
                                                                  radius) -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 1000, 0, M.MAV_CMD_NAV_LOITER_UNLIM, p3)]
    segs = items_to_mission(items, F, default_loiter_radius_m=80.0).mission.segments
    orbit = segs[-1]
    assert isinstance(orbit, Orbit)
    assert orbit.clockwise is clockwise and orbit.radius_m == pytest.approx(radius)
    # the way in ends on the circle's edge, on the line to its centre
    assert isinstance(segs[-2], Line)
    assert segs[-2].n2_m == pytest.approx(orbit.centre_n_m - radius, abs=1e-6)


def test_loiter_to_alt_takes_its_radius_from_param2() -> None:
    it = dataclasses.replace(wp(2, 1000, 0, M.MAV_CMD_NAV_LOITER_TO_ALT), param2=-150.0,
                             param3=99.0)
    orbit = items_to_mission([wp(0, 0, 0), wp(1, 0, 0), it], F).mission.segments[-1]
    assert isinstance(orbit, Orbit) and orbit.radius_m == pytest.approx(150.0)
    assert not orbit.clockwise


def test_a_loiter_already_within_reach_has_no_leg_in() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 50, 0, M.MAV_CMD_NAV_LOITER_TURNS, 100.0)]
    segs = items_to_mission(items, F).mission.segments
    assert len(segs) == 1 and isinstance(segs[0], Orbit)
    lm = items_to_mission(items, F)
    assert lm.item_seq == (2,)


def test_item_seq_names_the_item_each_segment_ends_at() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), wp(3, 500, 0), wp(4, 500, 500)]
    lm = items_to_mission(items, F)
    # the repeated point 3 makes no zero-length leg
    assert lm.item_seq == (2, 4)
    assert [type(s) for s in lm.mission.segments] == [Line, Line]


def test_a_written_plan_is_qgroundcontrols_plan_format(tmp_path) -> None:
    """The fields QGroundControl's Plan File Format (docs.qgroundcontrol.com, "Plan File
    Format") requires: fileType Plan, version 1, a mission of version 2 with firmwareType
    (MAV_AUTOPILOT) and vehicleType (MAV_TYPE), SimpleItems with 7 params and doJumpId from 1,
    an empty geoFence and rallyPoints of version 2."""
    import json

    from companion.flight.missions import write_mission_file

    items = [wp(0, 0, 0), wp(1, 0, 0), jump(2, 1, 2), wp(3, 500, 0, M.MAV_CMD_NAV_LOITER_UNLIM,
                                                        -90.0)]
    p = tmp_path / "m.plan"
    write_mission_file(p, items)
    doc = json.loads(p.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert isinstance(doc["groundStation"], str) and doc["groundStation"]
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    mission = doc["mission"]
    assert mission["version"] == 2
    assert mission["firmwareType"] == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mission["vehicleType"] == M.MAV_TYPE_FIXED_WING
    assert mission["cruiseSpeed"] > 0 and mission["hoverSpeed"] > 0
    assert mission["plannedHomePosition"] == pytest.approx(
        [items[0].lat_deg, items[0].lon_deg, items[0].alt_m])
    assert [it["doJumpId"] for it in mission["items"]] == [1, 2, 3]
    for raw, it in zip(mission["items"], items[1:], strict=True):
        assert raw["type"] == "SimpleItem" and raw["autoContinue"] is True
        assert (raw["command"], raw["frame"]) == (it.command, it.frame)
        assert raw["params"] == pytest.approx([it.param1, it.param2, it.param3, it.param4,
                                               it.lat_deg, it.lon_deg, it.alt_m])
    # without a home item the first item's position is the planned home, at altitude 0
    write_mission_file(p, items[1:])
    doc = json.loads(p.read_text())
    assert doc["mission"]["plannedHomePosition"] == pytest.approx(
        [items[1].lat_deg, items[1].lon_deg, 0.0])
    assert len(doc["mission"]["items"]) == 3


def _plan(items=None, home=None, **extra) -> str:
    import json

    mission = {"version": 2, "items": items if items is not None else []}
    if home is not None:
        mission["plannedHomePosition"] = home
    return json.dumps({"fileType": "Plan", "mission": mission, **extra})


def _simple(cmd=16, frame=3, params=None, **kw) -> dict:
    return {"type": "SimpleItem", "command": cmd, "frame": frame,
            "params": params if params is not None else [0, 0, 0, 0, -35.1, 149.1, 50], **kw}


def test_reading_a_plan_item_by_item(tmp_path) -> None:
    from companion.flight.missions import HOME_FRAME, read_mission_file

    p = tmp_path / "a.plan"
    p.write_text(_plan([_simple(), _simple(params=[None, 2, None, 4, -35.2, 149.2, 60],
                                           autoContinue=False)], home=[-35.0, 149.0, 584.0]))
    items = read_mission_file(p)
    home, first, second = items
    assert (home.seq, home.frame, home.command) == (0, HOME_FRAME, M.MAV_CMD_NAV_WAYPOINT)
    assert (home.lat_deg, home.lon_deg, home.alt_m) == (-35.0, 149.0, 584.0)
    assert (first.seq, first.frame, first.command, first.autocontinue) == (1, 3, 16, 1)
    assert (first.lat_deg, first.lon_deg, first.alt_m) == (-35.1, 149.1, 50.0)
    assert second.seq == 2 and second.autocontinue == 0
    assert (second.param1, second.param2, second.param3, second.param4) == (0.0, 2.0, 0.0, 4.0)
    assert first.current == 0 and home.current == 0 and home.autocontinue == 1
    p.write_text(_plan([_simple()]))  # no planned home: (0, 0, 0)
    assert [(it.lat_deg, it.lon_deg, it.alt_m) for it in read_mission_file(p)][0] == (0, 0, 0)


@pytest.mark.parametrize("text, fragment", [
    (_plan([{"type": "ComplexItem"}]), "mission.items[0]: only SimpleItem is supported"),
    (_plan([_simple(), "x"]), "mission.items[1]: only SimpleItem is supported"),
    (_plan([_simple(params=[1, 2, 3])]), "mission.items[0]: params must hold 7 values"),
    (_plan([{"type": "SimpleItem", "frame": 3, "params": [0] * 7}]), "mission.items[0]: "),
    (_plan([_simple(params=[0, 0, 0, 0, "north", 0, 0])]), "mission.items[0]: "),
    ('{"fileType": "Plan"}', "not a QGroundControl plan (KeyError: 'mission')"),
    ('{"mission": {"version": 2}}', "not a QGroundControl plan (KeyError: 'items')"),
    ("{not json", "not a QGroundControl plan (JSONDecodeError: "),
])
def test_bad_plans_name_the_item_and_the_fault(tmp_path, text, fragment) -> None:
    from companion.core.errors import InputError
    from companion.flight.missions import read_mission_file

    p = tmp_path / "b.plan"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        read_mission_file(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: ") and fragment in msg and "\n" not in msg
