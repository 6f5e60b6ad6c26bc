"""tlog recording: each record an 8-byte big-endian microsecond timestamp (UNIX epoch) then one
raw MAVLink packet, the format pymavlink, mavlogdump.py and MAVExplorer read.

Each record goes to the file in one ``os.write`` call, so a record is whole or absent and
nothing already written is lost if the process is stopped by a signal.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

_HEADER = struct.Struct(">Q")


def default_tlog_path(directory: str | Path = "logs", prefix: str = "companion") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime())
    return Path(directory) / f"{prefix}-{stamp}.tlog"


class TlogWriter:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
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
