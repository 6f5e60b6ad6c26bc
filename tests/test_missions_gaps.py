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
