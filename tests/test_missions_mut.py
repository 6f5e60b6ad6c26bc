"""Missions, the cases mutation testing (bench/mutation.py, group ``missions``) found untested.

Expected values come from outside companion.flight.missions: pymavlink's mavwp reader for
QGC WPL 110, QGroundControl's own reader (MissionItem::load splits a line on tabs and wants
exactly 12 fields), the .plan format's documentation, the MAVLink spec for the loiter
commands (MAV_CMD_NAV_LOITER_TURNS p1 turns; LOITER_TIME p1 seconds, p2 > 0 heading
required; LOITER_TO_ALT p1 > 0 heading required, p2 radius), and plain geometry on legs laid
out along the axes. Every test is pure and takes milliseconds."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pytest
from pymavlink import mavwp
from test_missions import F, jump, wp

from companion.config.run_schema import COMPANION_SCHEMA, default
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.path import Line, Orbit
from companion.flight.missions import (
    HOME_FRAME,
    MAX_ORDER_STEPS,
    execution_order,
    items_to_mission,
    read_mission_file,
    waypoint,
    write_mission_file,
)
from companion.mavlink.autopilots import ARDUPLANE_RULES, PX4_RULES, LoiterRule
from companion.mavlink.wire import M, MissionItem

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
AMSL = M.MAV_FRAME_GLOBAL
TURNS, TIME, TO_ALT = (M.MAV_CMD_NAV_LOITER_TURNS, M.MAV_CMD_NAV_LOITER_TIME,
                       M.MAV_CMD_NAV_LOITER_TO_ALT)
# distinct from LoiterExit's own defaults (5 m, 5 m, 0 rad), heading only when asked (PX4-like)
RULES = dataclasses.replace(ARDUPLANE_RULES, loiter=LoiterRule(
    reach_margin_m=7.5, alt_tolerance_m=3.5, exit_heading_tol_rad=0.2, heading_always=False,
    turns_supported=True))
# the points are laid out with F.to_geodetic (ArduPilot's spherical offset) and read back with
# F.to_ned (WGS84): 1.2e-5 m apart at 1 km, measured, so twice that
TOL = 2.5e-5


def item(seq, n, e, cmd=M.MAV_CMD_NAV_WAYPOINT, p1=0.0, p2=0.0, p3=0.0, frame=REL, alt=100.0):
    lat, lon, _ = F.to_geodetic(n, e, 0.0)
    return MissionItem(seq, frame, cmd, 0, 1, p1, p2, p3, 0.0, lat, lon, alt)


def ends(seg):
    return (seg.n1_m, seg.e1_m, seg.n2_m, seg.e2_m)


# ---- execution order ------------------------------------------------------------------------

def test_a_huge_jump_repeat_stops_after_max_order_steps_items() -> None:
    # 1, 2, jump, 1, 2, jump, ...: 3 items visited a loop, 2 of them flown
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 0), jump(3, 1, 10**6)]
    loops, rest = divmod(MAX_ORDER_STEPS, 3)
    assert len(execution_order(items)) == 2 * loops + min(rest, 2)


# ---- items -> path: numbering, legs, take-off ------------------------------------------------

def test_arduplane_never_flies_home_px4_flies_item_0() -> None:
    items = [wp(0, -300, 0), wp(1, 0, 0), wp(2, 500, 0)]
    ap = items_to_mission(items, F)
    assert ap.item_seq == (2,)
    assert ends(ap.mission.segments[0]) == pytest.approx((0, 0, 500, 0), abs=TOL)
    px4 = items_to_mission(items, F, rules=PX4_RULES)
    assert px4.item_seq == (1, 2)
    assert ends(px4.mission.segments[0]) == pytest.approx((-300, 0, 0, 0), abs=TOL)


def test_every_leg_runs_from_the_previous_point_and_the_result_names_its_frame() -> None:
    corners = [(0, 0), (500, 0), (500, 500), (0, 500)]
    items = [wp(0, 0, 0)] + [wp(k, n, e) for k, (n, e) in enumerate(corners, start=1)]
    lm = items_to_mission(items, F)
    assert lm.frame is F and lm.exits == (None, None, None)
    assert lm.item_seq == (2, 3, 4)
    legs = list(zip(corners[:-1], corners[1:], strict=True))
    for seg, (a, b) in zip(lm.mission.segments, legs, strict=True):
        assert isinstance(seg, Line) and ends(seg) == pytest.approx((*a, *b), abs=TOL)


def test_the_first_leg_starts_at_start_ne() -> None:
    items = [wp(0, 0, 0), wp(1, 500, 0), wp(2, 500, 500)]
    lm = items_to_mission(items, F, start_ne=(-200.0, 100.0))
    assert lm.item_seq == (1, 2)
    assert ends(lm.mission.segments[0]) == pytest.approx((-200, 100, 500, 0), abs=TOL)


def test_a_repeated_point_off_the_north_axis_makes_no_leg() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, 500), wp(3, 500, 500), wp(4, 0, 500)]
    assert items_to_mission(items, F).item_seq == (2, 4)


@pytest.mark.parametrize("start_n, seqs", [(-0.5, (1, 2)), (-1e-3, (2,))])
def test_a_leg_is_kept_down_to_a_millimetre(start_n, seqs) -> None:
    # item 1 is the frame's origin, exactly (0, 0): the start is |start_n| from it
    items = [wp(0, 0, 0), waypoint(1, F.lat0_deg, F.lon0_deg, 100.0), wp(2, 500, 0)]
    assert items_to_mission(items, F, start_ne=(start_n, 0.0)).item_seq == seqs


def test_a_takeoff_without_a_position_is_skipped_and_the_mission_goes_on() -> None:
    takeoff = MissionItem(1, REL, M.MAV_CMD_NAV_TAKEOFF, 0, 1, 15.0, 0, 0, 0, 0.0, 0.0, 50.0)
    lm = items_to_mission([wp(0, 0, 0), takeoff, wp(2, 500, 0), wp(3, 500, 500)], F)
    assert lm.item_seq == (3,)
    assert ends(lm.mission.segments[0]) == pytest.approx((500, 0, 500, 500), abs=TOL)


def test_a_takeoff_with_a_position_is_flown_to() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 300, 0, M.MAV_CMD_NAV_TAKEOFF), wp(3, 800, 0)]
    assert items_to_mission(items, F).item_seq == (2, 3)


def test_a_waypoint_on_the_prime_meridian_is_flown() -> None:
    # longitude exactly 0.0 (Greenwich) is a position like any other
    g = LocalFrame(51.4769, -0.01, 40.0)
    items = [waypoint(0, 51.4769, -0.01, 40.0), waypoint(1, 51.4769, -0.005, 100.0),
             waypoint(2, 51.4800, 0.0, 100.0), waypoint(3, 51.4800, 0.005, 100.0)]
    assert items_to_mission(items, g).item_seq == (2, 3)


def test_the_default_origin_names_the_mission_in_each_error() -> None:
    with pytest.raises(InputError, match=r"^mission: no navigation items"):
        items_to_mission([wp(0, 0, 0), jump(1, 5, 1)], F)
    with pytest.raises(InputError, match=r"^mission: the mission needs at least two distinct"):
        items_to_mission([wp(0, 0, 0), wp(1, 0, 0)], F)


# ---- items -> path: loiters ----------------------------------------------------------------

@pytest.mark.parametrize("start, centre, edge", [
    ((-500.0, 0.0), (500, 0), (420, 0)),
    ((0.0, -500.0), (0, 500), (0, 420)),
    ((0.0, 500.0), (500, 500), (420, 500)),
])
def test_the_way_into_a_loiter_ends_on_the_circle_nearest_the_start(start, centre,
                                                                   edge) -> None:
    items = [wp(0, 0, 0), item(1, *centre, M.MAV_CMD_NAV_LOITER_UNLIM, p3=80.0)]
    lm = items_to_mission(items, F, start_ne=start)
    leg, orbit = lm.mission.segments
    assert ends(leg) == pytest.approx((*start, *edge), abs=TOL)
    assert lm.item_seq == (1, 1)
    assert (orbit.centre_n_m, orbit.centre_e_m, orbit.radius_m, orbit.clockwise) == (
        pytest.approx(centre[0], abs=TOL), pytest.approx(centre[1], abs=TOL), 80.0, True)


@pytest.mark.parametrize("start_n, leg_in", [(-80.5, False), (-81.0, False), (-81.5, True)])
def test_a_loiter_within_a_metre_of_its_circle_has_no_leg_in(start_n, leg_in) -> None:
    # the loiter is on the frame's origin, exactly (0, 0), radius 80 m
    unlim = MissionItem(1, REL, M.MAV_CMD_NAV_LOITER_UNLIM, 0, 1, 0, 0, 80.0, 0, F.lat0_deg,
                        F.lon0_deg, 100.0)
    segs = items_to_mission([wp(0, 0, 0), unlim], F, start_ne=(start_n, 0.0)).mission.segments
    assert [type(s) for s in segs] == ([Line, Orbit] if leg_in else [Orbit])


def test_a_sub_metre_positive_radius_is_clockwise() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), item(2, 0, 0.2, M.MAV_CMD_NAV_LOITER_UNLIM, p3=0.5)]
    orbit = items_to_mission(items, F).mission.segments[-1]
    assert orbit.radius_m == pytest.approx(0.5) and orbit.clockwise


def test_a_completing_loiter_is_followed_by_a_leg_from_its_centre() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), item(2, 50, 0, TURNS, p1=2.0, p3=100.0),
             wp(3, 1000, 0)]
    lm = items_to_mission(items, F)
    orbit, leg = lm.mission.segments
    assert isinstance(orbit, Orbit) and lm.item_seq == (2, 3)
    assert ends(leg) == pytest.approx((50, 0, 1000, 0), abs=TOL)
    ex = lm.exit_of(0)
    assert ex is not None and ex.kind == "turns" and ex.turns == 2.0
    assert ex.next_ne == pytest.approx((1000, 0), abs=TOL) and len(ex.next_ne) == 2
    assert lm.exit_of(1) is None and lm.exit_of(2) is None


def test_exit_of_out_of_range_is_none_even_when_the_last_exit_is_not() -> None:
    items = [wp(0, 0, 0), wp(1, 0, 0), item(2, 50, 0, TURNS, p1=1.0, p3=100.0)]
    lm = items_to_mission(items, F)
    assert lm.exit_of(0) is not None and lm.exit_of(0).next_ne is None
    assert lm.exit_of(-1) is None and lm.exit_of(1) is None


def _exit(loiter, rules=RULES):
    """The exit of ``loiter`` (at (600, 0)) flown from (0, 0) with two waypoints after it."""
    items = [wp(0, 0, 0), wp(1, 0, 0), loiter, wp(3, 600, 800), wp(4, 0, 800)]
    lm = items_to_mission(items, F, rules=rules)
    k = next(i for i, s in enumerate(lm.mission.segments) if isinstance(s, Orbit))
    assert lm.item_seq[k] == 2
    ex = lm.exit_of(k)
    assert ex is not None
    assert ex.next_ne == pytest.approx((600, 800), abs=TOL)  # the item after, not later
    assert (ex.reach_margin_m, ex.alt_tolerance_m) == (
        rules.loiter.reach_margin_m, rules.loiter.alt_tolerance_m)
    return ex


@pytest.mark.parametrize("loiter, kind, tol", [
    (item(2, 600, 0, TURNS, p1=0.5, p3=100.0), "turns", 0.0),
    (item(2, 600, 0, TIME, p1=0.5, p2=0.0, p3=100.0), "time", 0.0),
    (item(2, 600, 0, TIME, p1=0.5, p2=0.5, p3=100.0), "time", 0.2),
    (item(2, 600, 0, TO_ALT, p1=0.0, p2=100.0), "alt", 0.0),
    (item(2, 600, 0, TO_ALT, p1=0.5, p2=100.0), "alt", 0.2),
])
def test_each_loiter_exit_reads_its_own_params(loiter, kind, tol) -> None:
    ex = _exit(loiter)
    assert ex.kind == kind and ex.heading_tol_rad == tol
    if kind == "turns":
        assert ex.turns == 0.5
    if kind == "time":
        assert ex.time_s == 0.5
    if kind == "alt":
        assert ex.alt_m == 100.0


def test_arduplane_always_lines_up_with_the_next_waypoint() -> None:
    ex = _exit(item(2, 600, 0, TURNS, p1=1.0, p3=100.0), ARDUPLANE_RULES)
    assert ex.heading_tol_rad == pytest.approx(math.radians(10.0))


@pytest.mark.parametrize("frame, alt, rel_alt", [
    (REL, 100.0, 100.0), (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 100.0, 100.0),
    (AMSL, 700.0, 700.0 - 584.0), (M.MAV_FRAME_GLOBAL_INT, 700.0, 700.0 - 584.0)])
def test_a_loiter_to_alt_target_is_relative_to_home(frame, alt, rel_alt) -> None:
    ex = _exit(item(2, 600, 0, TO_ALT, p1=0.0, p2=100.0, frame=frame, alt=alt))
    assert ex.alt_m == pytest.approx(rel_alt)


# ---- files: reading ------------------------------------------------------------------------

HOME = "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.0\t1\n"
ROW = "1\t0\t3\t16\t0\t0\t0\t0\t-35.36\t149.17\t100\t1"


def _read_error(p: Path, text: str | bytes) -> str:
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    with pytest.raises(InputError) as e:
        read_mission_file(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and "\n" not in msg
    return msg


def test_unreadable_files_are_named(tmp_path) -> None:
    with pytest.raises(InputError, match="no such file") as e:
        read_mission_file(tmp_path / "gone.plan")
    assert str(e.value) == f"{tmp_path / 'gone.plan'}: no such file"
    assert "not a mission file" in _read_error(tmp_path / "bin.plan", b"\xff\xfe\x00\x81")
    with pytest.raises(InputError) as e:
        read_mission_file(tmp_path)
    assert str(e.value).startswith(f"{tmp_path}: not a mission file")


def test_leading_blank_lines_are_allowed(tmp_path) -> None:
    p = tmp_path / "m.waypoints"
    p.write_text("\n  \nQGC WPL 110\n" + HOME + ROW + "\n")
    assert [it.seq for it in read_mission_file(p)] == [0, 1]
    q = tmp_path / "m.plan"
    q.write_text("\n   " + json.dumps({"mission": {"items": [], "plannedHomePosition": [
        -35.0, 149.0, 584.0]}}))  # JSON allows whitespace before the value
    assert [(it.lat_deg, it.lon_deg) for it in read_mission_file(q)] == [(-35.0, 149.0)]


@pytest.mark.parametrize("text, fragment", [
    ("QGC WPL 100\n" + HOME, "line 1: expected 'QGC WPL 110', got 'QGC WPL 100'"),
    ("QGC WPL 110\n" + HOME + ROW + "\t\n", "line 3: expected 12 fields, found 13"),
    ("QGC WPL 110\n" + HOME + ROW[:-1] + "inf\n", "line 3: a field is not a number"),
    ("QGC WPL 110\n" + HOME + ROW[:-1] + "x\n", "line 3: a field is not a number"),
])
def test_bad_waypoint_files_name_the_line(tmp_path, text, fragment) -> None:
    """A trailing tab makes 13 fields, as QGroundControl counts them (split on tabs); an
    autocontinue of inf is no integer (it raised OverflowError, a traceback, before)."""
    assert fragment in _read_error(tmp_path / "bad.waypoints", text)


def test_a_space_separated_file_reads_as_pymavlink_reads_it(tmp_path) -> None:
    p = tmp_path / "spaces.waypoints"
    p.write_text("QGC WPL 110\n" + HOME.replace("\t", " ") + ROW.replace("\t", "  ") + "\n")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(p)) == 2
    ours = read_mission_file(p)
    assert [(it.seq, it.frame, it.command, it.lat_deg, it.alt_m) for it in ours] == [
        (w.seq, w.frame, w.command, w.x, w.z) for w in loader.wpoints]


def test_every_field_reads_as_pymavlink_reads_it(tmp_path) -> None:
    loader = mavwp.MAVWPLoader()
    rows = [(0, 1, 0, 16, 0, 1), (1, 0, 3, 17, 1, 0), (2, 0, 6, 31, 0, 1)]
    for seq, frame_, current, cmd, auto, k in [(r[0], r[2], r[1], r[3], r[4], r[5])
                                               for r in rows]:
        loader.add(M.MAVLink_mission_item_message(
            1, 1, seq, frame_, cmd, current, auto, 1.5 + k, 2.5 + seq, -3.5 - seq, 4.25 * seq,
            -35.36 - 0.01 * seq, 149.16 + 0.01 * seq, 100.0 + seq))
    p = tmp_path / "theirs.waypoints"
    loader.save(str(p))
    back = read_mission_file(p)
    fields = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
              "param3", "param4", "x", "y", "z")
    ours = [tuple(getattr(it, f) for f in fields[:9]) + (it.lat_deg, it.lon_deg, it.alt_m)
            for it in back]
    theirs = [tuple(getattr(w, f) for f in fields) for w in loader.wpoints]
    assert len(ours) == 3
    for a, b in zip(ours, theirs, strict=True):
        assert a == pytest.approx(b, abs=TOL)


def _plan(items, **mission) -> str:
    return json.dumps({"fileType": "Plan", "mission": {"version": 2, "items": items,
                                                       **mission}})


def _simple(cmd=16, params=(0, 0, 0, 0, -35.1, 149.1, 50)) -> dict:
    return {"type": "SimpleItem", "command": cmd, "frame": 3, "params": list(params)}


@pytest.mark.parametrize("home", [None, 5, [1.0, 2.0], ["a", 149.0, 584.0],
                                  [True, 149.0, 584.0], [-35.0, float("nan"), 584.0],
                                  [-35.0, 149.0, 10**400]])
def test_a_malformed_planned_home_is_refused(tmp_path, home) -> None:
    """null (never read as 0), not a list of 3, a string, a bool, NaN, too large a number."""
    text = _plan([_simple()], plannedHomePosition=home)
    msg = _read_error(tmp_path / "h.plan", text)
    assert "mission.plannedHomePosition must be [lat, lon, alt], found" in msg


def test_the_home_item_of_a_plan_has_no_params(tmp_path) -> None:
    p = tmp_path / "a.plan"
    p.write_text(_plan([_simple()], plannedHomePosition=[-35.0, 149.0, 584.0]))
    home = read_mission_file(p)[0]
    assert (home.frame, home.command, home.current, home.autocontinue) == (
        HOME_FRAME, M.MAV_CMD_NAV_WAYPOINT, 0, 1)
    assert (home.param1, home.param2, home.param3, home.param4) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("k", [4, 5, 6])
def test_a_navigation_item_with_a_null_position_is_refused(tmp_path, k) -> None:
    params = [0, 0, 0, 0, -35.1, 149.1, 50]
    params[k] = None
    for cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TURNS):
        msg = _read_error(tmp_path / "n.plan", _plan([_simple(cmd, params)]))
        assert "mission.items[0]: latitude, longitude or altitude is null" in msg


def test_other_items_read_null_params_as_0(tmp_path) -> None:
    p = tmp_path / "s.plan"
    p.write_text(_plan([_simple(M.MAV_CMD_DO_CHANGE_SPEED, (1, 18, -1, 0, None, None, None))]))
    speed = read_mission_file(p)[1]
    assert (speed.param1, speed.param2, speed.lat_deg, speed.lon_deg, speed.alt_m) == (
        1.0, 18.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("raw, fragment", [
    ('{"type": "SimpleItem", "command": 17, "frame": 3, "params": [0, 0, NaN, 0, -35, 149, 50]}',
     "a parameter is not finite"),
    ('{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, -35, 149, 1e400]}',
     "a parameter is not finite"),
    ('{"type": "SimpleItem", "command": 1e400, "frame": 3, "params": [0, 0, 0, 0, -35, 149, 5]}',
     "command must be a whole number 0-65535, found inf"),
])
def test_non_finite_plan_values_are_refused(tmp_path, raw, fragment) -> None:
    """Python's json reads NaN, Infinity and 1e400 (inf): before, a NaN loiter radius reached
    the path (a ValueError traceback there) and an infinite command an OverflowError."""
    text = '{"mission": {"plannedHomePosition": [-35, 149, 584], "items": [' + raw + "]}}"
    assert "mission.items[0]: " in (msg := _read_error(tmp_path / "f.plan", text))
    assert fragment in msg


@pytest.mark.parametrize("items", [5, None, {"type": "SimpleItem"}, "items"])
def test_plan_items_that_are_no_list_are_refused(tmp_path, items) -> None:
    """mission.items not a JSON array: iterating it raised TypeError (a traceback) for a
    number or null, and a dict or string was read key by key or letter by letter."""
    msg = _read_error(tmp_path / "i.plan", _plan(items, plannedHomePosition=[-35, 149, 584]))
    assert f"mission.items must be a list, found {items!r}" in msg


def test_a_huge_non_list_of_items_is_echoed_within_200_characters(tmp_path) -> None:
    """read_mission_file's documented cap: one line of at most 200 characters however large
    the value it echoes."""
    msg = _read_error(tmp_path / "big.plan", _plan("x" * 500,
                                                   plannedHomePosition=[-35, 149, 584]))
    assert len(msg) == 200 and "mission.items must be a list, found 'xxx" in msg


def test_the_largest_mavlink_command_and_frame_are_read(tmp_path) -> None:
    """command is MAVLink's uint16 (65535 the largest), frame its uint8 (255): both in range,
    in a .plan and in a QGC WPL 110 file."""
    p = tmp_path / "max.plan"
    p.write_text(_plan([{**_simple(), "command": 65535, "frame": 255}],
                       plannedHomePosition=[-35, 149, 584]))
    it = read_mission_file(p)[1]
    assert (it.command, it.frame) == (65535, 255)
    w = tmp_path / "max.waypoints"
    w.write_text("QGC WPL 110\n" + HOME + ROW.replace("\t3\t16\t", "\t255\t65535\t") + "\n")
    it = read_mission_file(w)[1]
    assert (it.command, it.frame) == (65535, 255)


def test_a_written_plan_says_qgroundcontrols_default_hover_speed(tmp_path) -> None:
    """hoverSpeed: QGroundControl's offline-editing default, 5 m/s (offlineEditingHoverSpeed
    in its src/Settings/App.SettingsGroup.json): a plan of ours reads as one of QGC's."""
    p = tmp_path / "h.plan"
    write_mission_file(p, [wp(0, 0, 0), wp(1, 100, 0)])
    assert json.loads(p.read_text())["mission"]["hoverSpeed"] == 5.0


@pytest.mark.parametrize("key, value, hi", [
    ("command", 16.7, 65535), ("command", "16", 65535), ("command", True, 65535),
    ("command", -1, 65535), ("command", 65536, 65535), ("command", None, 65535),
    ("frame", 3.5, 255), ("frame", 256, 255), ("frame", "3", 255), ("frame", False, 255),
])
def test_a_plan_command_or_frame_that_is_no_mavlink_integer_is_refused(tmp_path, key, value,
                                                                        hi) -> None:
    """command and frame are MAVLink's uint16 and uint8: anything else is bad input (a command
    of 16.7 was read with int() and flown as a WAYPOINT, 16); a whole float is the integer
    (QGroundControl's QJsonValue::toInt takes 16.0)."""
    item = {**_simple(), key: value}
    msg = _read_error(tmp_path / "c.plan", _plan([item], plannedHomePosition=[-35, 149, 584]))
    assert f"mission.items[0]: {key} must be a whole number 0-{hi}, found {value!r}" in msg
    p = tmp_path / "whole.plan"
    p.write_text(_plan([{**_simple(), "command": 16.0, "frame": 3.0}],
                       plannedHomePosition=[-35, 149, 584]))
    it = read_mission_file(p)[1]
    assert (it.command, it.frame) == (16, 3)
    assert type(it.command) is int and type(it.frame) is int


@pytest.mark.parametrize("change, fragment", [
    ({"params": [0, "5", 0, 0, -35.1, 149.1, 50]}, "a parameter is not a number: '5'"),
    ({"params": [True, 0, 0, 0, -35.1, 149.1, 50]}, "a parameter is not a number: True"),
    ({"params": [0, 0, [1], 0, -35.1, 149.1, 50]}, "a parameter is not a number: [1]"),
    ({"autoContinue": "false"}, "autoContinue must be true or false, found 'false'"),
    ({"autoContinue": 0}, "autoContinue must be true or false, found 0"),
])
def test_a_plan_field_of_the_wrong_json_type_is_refused(tmp_path, change, fragment) -> None:
    """QGroundControl writes params as numbers (null for NaN) and autoContinue as a bool:
    float() took "5" and true as numbers, and a string "false" read as autocontinue on."""
    text = _plan([{**_simple(), **change}], plannedHomePosition=[-35, 149, 584])
    assert f"mission.items[0]: {fragment}" in _read_error(tmp_path / "t.plan", text)
    p = tmp_path / "ok.plan"
    p.write_text(_plan([{**_simple(), "autoContinue": False}], plannedHomePosition=[-35, 149,
                                                                                  584]))
    assert read_mission_file(p)[1].autocontinue == 0


@pytest.mark.parametrize("row, fragment", [
    (ROW.replace("\t3\t16\t", "\t3\t65536\t"), "command must be a whole number 0-65535"),
    (ROW.replace("\t3\t16\t", "\t3\t-16\t"), "command must be a whole number 0-65535"),
    (ROW.replace("\t3\t16\t", "\t256\t16\t"), "frame must be a whole number 0-255"),
])
def test_a_waypoint_file_command_or_frame_out_of_range_is_refused(tmp_path, row,
                                                                  fragment) -> None:
    msg = _read_error(tmp_path / "r.waypoints", "QGC WPL 110\n" + HOME + row + "\n")
    assert f"line 3: {fragment}" in msg


# ---- files: writing ------------------------------------------------------------------------

def test_a_written_plan_keeps_every_item_but_home_and_says_who_wrote_it(tmp_path) -> None:
    items = [wp(0, 0, 0), wp(1, 100, 0), wp(2, 200, 50), wp(3, 300, 100)]
    p = tmp_path / "m.plan"
    write_mission_file(p, items)
    text = p.read_text()
    doc = json.loads(text)
    assert [tuple(raw["params"][4:6]) for raw in doc["mission"]["items"]] == [
        (it.lat_deg, it.lon_deg) for it in items[1:]]
    # indented, one value a line, as QGroundControl writes plans (diffable)
    assert len(text.splitlines()) > 7 * len(items)
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert doc["groundStation"] == project["project"]["name"]
    assert doc["mission"]["cruiseSpeed"] == default(COMPANION_SCHEMA, "cruise_airspeed_m_s")


def test_waypoint_makes_a_plain_pass_through_waypoint() -> None:
    """MAV_CMD_NAV_WAYPOINT: p1 hold 0 s, p2 acceptance radius 0 (the autopilot's), p3 0 (pass
    through), p4 yaw 0; not the current item; continue after it."""
    w = waypoint(7, -35.0, 149.0, 120.0)
    assert (w.seq, w.frame, w.command, w.current, w.autocontinue) == (
        7, REL, M.MAV_CMD_NAV_WAYPOINT, 0, 1)
    assert (w.param1, w.param2, w.param3, w.param4) == (0.0, 0.0, 0.0, 0.0)
    assert (w.lat_deg, w.lon_deg, w.alt_m) == (-35.0, 149.0, 120.0)
