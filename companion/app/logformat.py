"""Which reader a log needs, from its first bytes (not its name); a module of its own so that
replaying a tlog imports neither the DataFlash nor the ULog reader."""

from __future__ import annotations

DATAFLASH_MAGIC = b"\xa3\x95\x80"  # a FMT record: 0xA3 0x95, then message type 128
ULOG_MAGIC = b"ULog\x01\x12\x35"


def is_dataflash(head: bytes) -> bool:
    """A DataFlash log starts with a FMT record."""
    return head[:3] == DATAFLASH_MAGIC


def is_ulog(head: bytes) -> bool:
    return head[:7] == ULOG_MAGIC
