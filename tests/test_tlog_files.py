"""Flight records are never lost: the default tlog lives in the per-user data directory, one
timestamped file per run, and no run ever truncates an existing tlog."""

from __future__ import annotations

import calendar
import re
import time

from companion.app.cli import main
from companion.mavlink.tlog import TlogWriter, default_tlog_dir, default_tlog_path


def test_default_dir_follows_xdg(tmp_path) -> None:
    # XDG base directory spec: $XDG_DATA_HOME, else $HOME/.local/share; relative values ignored
    assert default_tlog_dir({"XDG_DATA_HOME": str(tmp_path)}) == (
        tmp_path / "guidance-companion" / "tlogs")
    home = {"HOME": str(tmp_path), "XDG_DATA_HOME": "relative/dir"}
    assert default_tlog_dir(home) == tmp_path / ".local" / "share" / "guidance-companion" / "tlogs"


def test_name_is_the_utc_start_time(tmp_path) -> None:
    t = calendar.timegm((2026, 3, 4, 5, 6, 7)) + 0.25
    name = default_tlog_path(tmp_path, t).name
    m = re.fullmatch(r"companion-(\d{8}-\d{6})\.(\d{3})Z\.tlog", name)
    assert m is not None, name
    back = calendar.timegm(time.strptime(m.group(1), "%Y%m%d-%H%M%S")) + int(m.group(2)) / 1e3
    assert back == t


def test_an_existing_file_is_never_truncated(tmp_path) -> None:
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as first:
        first.write(1.0, b"\xfd" + bytes(20))
    before = path.read_bytes()
    with TlogWriter(path) as second:
        second.write(2.0, b"\xfd" + bytes(11))
    assert path.read_bytes() == before
    assert second.renamed and second.path == tmp_path / "flight-1.tlog"
    assert second.path.stat().st_size == 8 + 12


def test_a_restart_never_overwrites_a_tlog(tmp_path, monkeypatch) -> None:
    """Two runs of `companion run` with no --tlog, then two with the same --tlog: four files,
    the first run's record untouched, nothing written to the current directory."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    monkeypatch.chdir(tmp_path)
    args = ["run", "--connect", "udpin:127.0.0.1:0", "--duration", "0.3",
            "--quiet"]
    assert main(args) == 1  # no autopilot heard: exit 1 (README), the tlog is still kept
    tlogs = tmp_path / "data" / "guidance-companion" / "tlogs"
    first = sorted(tlogs.glob("*.tlog"))
    assert len(first) == 1
    first_bytes = first[0].read_bytes()
    assert main(args) == 1  # no autopilot heard: exit 1 (README), the tlog is still kept
    assert len(sorted(tlogs.glob("*.tlog"))) == 2
    assert first[0].read_bytes() == first_bytes
    named = tmp_path / "named.tlog"
    assert main(args + ["--tlog", str(named)]) == 1
    named_bytes = named.read_bytes()
    assert main(args + ["--tlog", str(named)]) == 1
    assert named.read_bytes() == named_bytes
    assert (tmp_path / "named-1.tlog").exists()
    assert not (tmp_path / "logs").exists()
