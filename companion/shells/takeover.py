"""The "pilot took over" latch across processes: a small JSON state file, so that a restarted
companion (a crash, the systemd unit's restart) never takes the vehicle from a pilot who took
it from an earlier process. The flight logic is sans-IO; this shell reads the file at start
and writes it whenever the latch changes.

Default place: ``$XDG_STATE_HOME/guidance-companion/pilot.json`` (XDG base directory
specification; default ``$HOME/.local/state``). A file that cannot be read or parsed counts as
"the pilot has control": the safe side.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

from companion.flight.config import CompanionConfig
from companion.shells.runconfig import RunConfig


def default_state_path(env: Mapping[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    base = env.get("XDG_STATE_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path(env.get(
        "HOME", str(Path.home()))) / ".local" / "state"
    return root / "guidance-companion" / "pilot.json"


def read_pilot_has_control(path: str | Path) -> tuple[bool, str | None]:
    """(the latch, a problem to announce or None). No file: the pilot has not taken over."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
        return bool(doc["pilot_has_control"]), None
    except FileNotFoundError:
        return False, None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return True, (f"{p}: unreadable ({exc.__class__.__name__}): taking it that a pilot has "
                      "control (--handback to clear)")


def write_pilot_has_control(path: str | Path, value: bool, now_epoch_s: float | None = None
                            ) -> str | None:
    """Write the latch atomically (rename); the problem as one line, or None."""
    p = Path(path)
    doc = {"pilot_has_control": value,
           "since_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                      time.gmtime(time.time() if now_epoch_s is None
                                                  else now_epoch_s))}
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(doc) + "\n")
        os.replace(tmp, p)
    except OSError as exc:
        return f"cannot write {p}: {exc.strerror or exc}"
    return None


class PilotLatch:
    """The shell's side of the latch for one run: the state file named by the config (or the
    default), read once at start (``handback`` clears it), written when the latch changes."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.path = Path(cfg.state_file) if cfg.state_file else default_state_path()
        self.notices: list[str] = []
        self.value = False
        if cfg.handback:
            self._write(False)
            self.notices.append(f"handed back: {self.path} cleared")
            return
        self.value, problem = read_pilot_has_control(self.path)
        if problem:
            self.notices.append(problem)
        elif self.value:
            self.notices.append(f"a pilot took over from an earlier run ({self.path}): not "
                                "engaging until handed back (select GUIDED/OFFBOARD, or "
                                "--handback)")

    def companion_config(self) -> CompanionConfig:
        return replace(self.cfg.companion, pilot_has_control=self.value)

    def keep(self, value: bool) -> None:
        if value != self.value:
            self.value = value
            self._write(value)

    def _write(self, value: bool) -> None:
        problem = write_pilot_has_control(self.path, value)
        if problem:
            self.notices.append(problem)

    def take_notices(self) -> list[str]:
        out, self.notices = self.notices, []
        return out
