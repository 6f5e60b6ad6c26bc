"""QGC WPL 110 against pymavlink's own reader (pymavlink.mavwp), as an independent oracle.

The hand-written reader is kept because it is measurably stricter than mavwp (issue 11 asked
for the comparison): mavwp accepts NaN and infinite coordinates and silently renumbers items
whose sequence numbers are out of order, and raises a bare ValueError on a non-numeric field;
ours refuses each with a one-line error naming the line. The cases below show both sides."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavwp

from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.flight.missions import read_mission_file, waypoint, write_mission_file
from companion.mavlink.wire import M

F = LocalFrame(-35.363261, 149.165230, 584.0)
HOME = "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.0\t1\n"


def _items():
    out = [waypoint(0, F.lat0_deg, F.lon0_deg, 584.0)]
    for i, (n, e) in enumerate([(0, 0), (1200, 0), (1200, 900)], start=1):
        lat, lon, _ = F.to_geodetic(n, e, 0.0)
        out.append(waypoint(i, lat, lon, 100.0))
    lat, lon, _ = F.to_geodetic(0, 900, 0.0)
    out.append(waypoint(4, lat, lon, 120.0, M.MAV_CMD_NAV_LOITER_TURNS, -250.0))
    return out


def test_written_waypoints_read_back_identically_by_pymavlink(tmp_path) -> None:
    items = _items()
    p = tmp_path / "m.waypoints"
    write_mission_file(p, items)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(p)) == len(items)
    for ours, theirs in zip(items, loader.wpoints, strict=True):
        assert (theirs.seq, theirs.command, theirs.frame) == (ours.seq, ours.command, ours.frame)
        assert theirs.x == pytest.approx(ours.lat_deg, abs=1e-9)
        assert theirs.y == pytest.approx(ours.lon_deg, abs=1e-9)
        assert theirs.z == pytest.approx(ours.alt_m, abs=1e-6)
        assert theirs.param3 == pytest.approx(ours.param3)


def test_comments_and_blank_lines_read_as_pymavlink_reads_them(tmp_path) -> None:
    """mavwp skips '#' lines and blank lines between items; so does ours, and an error names
    the line's number in the file (counted with the comments)."""
    second = "\t".join(["1", "0", "3", "16", "0", "0", "0", "0", "-35.36", "149.17", "100",
                        "1"])
    p = tmp_path / "commented.waypoints"
    p.write_text(f"QGC WPL 110\n# saved by hand\n{HOME}\n#  next: the first waypoint\n"
                 f"{second}\n")
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(p)) == 2
    back = read_mission_file(p)
    assert [(b.seq, b.command, b.lat_deg) for b in back] == [
        (w.seq, w.command, pytest.approx(w.x)) for w in loader.wpoints]
    bad = tmp_path / "bad.waypoints"
    bad.write_text(f"QGC WPL 110\n# c\n\n{HOME}# c\n{second.replace('100', 'x')}\n")
    with pytest.raises(InputError, match=r"line 6: a field is not a number"):
        read_mission_file(bad)


def test_pymavlink_written_waypoints_read_identically_by_ours(tmp_path) -> None:
    loader = mavwp.MAVWPLoader()
    for it in _items():
        loader.add(M.MAVLink_mission_item_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
            it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.alt_m))
    p = tmp_path / "theirs.waypoints"
    loader.save(str(p))
    back = read_mission_file(p)
    assert [(b.seq, b.command) for b in back] == [(w.seq, w.command) for w in loader.wpoints]
    for b, w in zip(back, loader.wpoints, strict=True):
        assert (b.lat_deg, b.lon_deg, b.alt_m, b.param3) == pytest.approx(
            (w.x, w.y, w.z, w.param3), abs=1e-6)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_coordinates_refused_where_pymavlink_accepts_them(tmp_path, bad) -> None:
    p = tmp_path / "bad.waypoints"
    p.write_text("QGC WPL 110\n" + HOME + f"1\t0\t3\t16\t0\t0\t0\t0\t{bad}\t149.17\t100\t1\n")
    loader = mavwp.MAVWPLoader()
    loader.load(str(p))
    assert not math.isfinite(loader.wpoints[1].x)  # pymavlink takes it as it is
    with pytest.raises(InputError) as e:
        read_mission_file(p)
    assert "line 3" in str(e.value) and "\n" not in str(e.value)


def test_non_numeric_field_is_one_line_where_pymavlink_raises_bare(tmp_path) -> None:
    p = tmp_path / "bad.waypoints"
    p.write_text("QGC WPL 110\n" + HOME + "1\t0\t3\t16\t0\t0\t0\t0\tabc\t149.17\t100\t1\n")
    with pytest.raises(ValueError):
        mavwp.MAVWPLoader().load(str(p))
    with pytest.raises(InputError) as e:
        read_mission_file(p)
    assert "line 3" in str(e.value)
