"""tlog recording: each record an 8-byte big-endian microsecond timestamp (UNIX epoch) then one
raw MAVLink packet, the format pymavlink, mavlogdump.py and MAVExplorer read.

Each record goes to the file in one ``os.write`` call, so a record is whole or absent and
nothing already written is lost if the process is stopped by a signal.

Flight records are never lost: by default a run records into a per-user data directory
(``$XDG_DATA_HOME/guidance-companion/tlogs``, else ``~/.local/share/guidance-companion/tlogs``,
the XDG base directory rule), not the current directory; each run gets its own file named by
the UTC start time to the millisecond, and a file that already exists is never truncated:
the writer takes the next free name (``NAME-1.tlog``, ``NAME-2.tlog``, ...) instead.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Mapping
from pathlib import Path

_HEADER = struct.Struct(">Q")
APP_DIR = "guidance-companion"


def default_tlog_dir(env: Mapping[str, str]) -> Path:
    """The per-user directory for flight records, from the environment handed in (XDG base
    directory specification: $XDG_DATA_HOME, default $HOME/.local/share)."""
    base = env.get("XDG_DATA_HOME", "")
    if not base or not os.path.isabs(base):  # the spec says relative values are ignored
        base = os.path.join(env.get("HOME") or os.path.expanduser("~"), ".local", "share")
    return Path(base) / APP_DIR / "tlogs"


def default_tlog_path(directory: str | Path, start_epoch_s: float,
                      prefix: str = "companion") -> Path:
    """``DIR/PREFIX-YYYYMMDD-HHMMSS.mmmZ.tlog``, the run's start in UTC."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(start_epoch_s))
    ms = int((start_epoch_s % 1.0) * 1000.0)
    return Path(directory) / f"{prefix}-{stamp}.{ms:03d}Z.tlog"


def _create_new(path: Path) -> tuple[int, Path]:
    """Open a file that did not exist (O_EXCL: an existing record is never truncated); if the
    name is taken, the first free ``STEM-N.SUFFIX``."""
    for n in range(10000):
        cand = path if n == 0 else path.with_name(f"{path.stem}-{n}{path.suffix}")
        try:
            return os.open(cand, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644), cand
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free name for a new tlog")


class TlogWriter:
    """Writes a new tlog. ``path`` is where it was asked for; ``self.path`` where it went (a
    different name when that file already existed: see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        asked = Path(path)
        asked.parent.mkdir(parents=True, exist_ok=True)
        fd, self.path = _create_new(asked)
        self._fd: int | None = fd
        self.renamed = self.path != asked
        self.records = 0

    def write(self, t_epoch_s: float, packet: bytes) -> None:
        if self._fd is None:
            return
        os.write(self._fd, _HEADER.pack(int(t_epoch_s * 1e6)) + packet)
        self.records += 1

    def close(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
