"""DataFlash records as columns: pymavlink's ``DFReader_binary`` finds the records (its index
of offsets per message type, built while it checks every header) and gives each type's
layout (``msg_struct``, ``msg_mults``: the FMT record's format characters as struct codes and
their scale factors, e.g. ``L`` lat/lon int32 x 1e-7, ``c`` int16 x 0.01); the records of a
type are then decoded at once with numpy instead of one Python object per record (DFReader's
``recv_match`` makes one per record, which is what dominated reading a .bin).

Values equal DFReader's own (tests/test_replay_logs.py compares them field by field).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

_CODES = {"Q": "u8", "q": "i8", "I": "u4", "i": "i4", "H": "u2", "h": "i2", "B": "u1",
          "b": "i1", "f": "f4", "d": "f8", "s": "S", "c": "S1", "?": "u1"}


def struct_dtype(msg_struct: str, names: list[str]) -> np.dtype:
    """A little-endian struct format ("<QiiHH4s32h") -> a packed numpy dtype."""
    fields = []
    for count, code in re.findall(r"(\d*)([a-zA-Z?])", msg_struct.lstrip("<")):
        base = _CODES[code]
        n = int(count) if count else 1
        if code == "s":
            fields.append(f"S{n}")
        elif n > 1:
            fields.append(f"({n},)<{base}")
        else:
            fields.append(f"<{base}")
    if len(fields) != len(names):
        raise ValueError(f"format {msg_struct} does not match {len(names)} columns")
    return np.dtype({"names": names, "formats": fields})


def columns(reader: Any, name: str) -> dict[str, np.ndarray]:
    """Every record of message ``name`` as arrays by column name (scaled as DFReader scales
    them; strings as str). Empty dict when the log has none."""
    type_id = reader.name_to_id.get(name)
    if type_id is None:
        return {}
    fmt = reader.formats[type_id]
    offsets = np.asarray(reader.offsets[type_id], dtype=np.int64)
    data = np.frombuffer(reader.data_map, dtype=np.uint8)
    offsets = offsets[offsets + fmt.len <= data.size]
    if offsets.size == 0:
        return {}
    dt = struct_dtype(fmt.msg_struct, list(fmt.columns))
    rows = data[offsets[:, None] + 3 + np.arange(dt.itemsize)]
    rec = np.frombuffer(rows.tobytes(), dtype=dt)
    out: dict[str, np.ndarray] = {}
    for k, col in enumerate(fmt.columns):
        v = rec[col]
        mult = fmt.msg_mults[k] if k < len(fmt.msg_mults) else None
        if v.dtype.kind == "S":
            out[col] = np.array([b.split(b"\0", 1)[0].decode(errors="replace") for b in v],
                                dtype=object)
        elif mult is not None:
            out[col] = v.astype(np.float64) * mult
        else:
            out[col] = v.astype(np.float64) if v.dtype.kind == "f" else v
    return out
