"""Field-level fuzzer: every message type the companion consumes, each with one field set to
NaN, +/-inf, a type extreme, a wrong sign or a random value, into a commanding companion
(sans-IO: the mock, the session and the flight logic fed bytes and simulated time).

    python bench/fuzz_fields.py [--count 1000000] [--seed 1]

The fuzz comes from the autopilot's own sysid/compid, between the mock's real telemetry, so
it reaches the validation boundary and, when it passes, the flight logic. Every frame the
companion sends is decoded with pymavlink's own parser; every SET_ATTITUDE_TARGET must be
finite, a unit quaternion, roll within the bank limit, pitch within 45 deg and thrust 0..1.
Checked: no exception, no such setpoint. A run is split into segments, each a freshly
engaged companion (a fuzzed HEARTBEAT mode is a pilot's takeover: it would not fly again),
alternating ArduPlane and PX4 (PX4: pitch and thrust are the companion's own).
"""

from __future__ import annotations

import argparse
import math
import random
import struct
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_loop import engaged_loop  # noqa: E402

from companion.mavlink import wire  # noqa: E402
from companion.mavlink.wire import M  # noqa: E402

F32_MAX = 3.4028234e38
INT_RANGES = {"b": (-(2**7), 2**7 - 1), "B": (0, 2**8 - 1), "h": (-(2**15), 2**15 - 1),
              "H": (0, 2**16 - 1), "i": (-(2**31), 2**31 - 1), "I": (0, 2**32 - 1),
              "q": (-(2**63), 2**63 - 1), "Q": (0, 2**64 - 1)}


def templates(t_s: float) -> list[Any]:
    """A valid message of every type the companion consumes (the mock's own values)."""
    lat, lon = -35.3632, 149.1652
    return [
        wire.heartbeat(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, 15, 4),
        wire.global_position_int(t_s, lat, lon, 684.0, 100.0, 25.0, 0.0, 0.0, 0.0),
        wire.attitude(t_s, 0.1, 0.02, 0.0, 0.01, 0.0, 0.0),
        wire.vfr_hud(25.0, 25.0, 0.0, 0.5, 684.0, 0.0),
        wire.sys_status(12.6, 90),
        M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_IN_AIR),
        wire.home_position(lat, lon, 584.0),
        wire.mission_current(1, 3),
        M.MAVLink_mission_count_message(1, 191, 3, 0),
        M.MAVLink_mission_item_int_message(1, 191, 1, 6, 16, 0, 1, 0, 0, 0, float("nan"),
                                           int(lat * 1e7), int(lon * 1e7), 100.0, 0),
        M.MAVLink_mission_item_message(1, 191, 1, 6, 16, 0, 1, 0, 0, 0, 0, lat, lon, 100.0, 0),
        M.MAVLink_mission_ack_message(1, 191, 0, 0),
        wire.command_ack(M.MAV_CMD_DO_SET_MODE, 0, 1, 191),
        wire.statustext(6, "fuzz"),
        wire.nav_controller_output(0.1, 0.0, 0.0, 0.0, 100.0, 0.0, 1.0),
        wire.position_target_global_int(t_s, lat, lon, 100.0),
        M.MAVLink_param_value_message(b"ROLL_LIMIT_DEG", 45.0, 9, 6, 0),
    ]


def mutate(msg: Any, rng: random.Random) -> str:
    """Set one numeric field of ``msg`` to a hostile value; the field's name."""
    names = [n for n, length in zip(msg.fieldnames, msg.array_lengths, strict=True)
             if length == 0 and msg.fieldtypes[msg.fieldnames.index(n)] != "char"]
    name = rng.choice(names)
    ftype = msg.fieldtypes[msg.fieldnames.index(name)]
    v = getattr(msg, name)
    if ftype in ("float", "double"):
        choice = rng.randrange(7)
        new = [math.nan, math.inf, -math.inf, F32_MAX * rng.choice((-1, 1)), -v,
               rng.uniform(-1e6, 1e6), rng.uniform(-10, 10)][choice]
    else:
        code = _INT_CODES.get(ftype, "i")
        lo, hi = INT_RANGES[code]
        choice = rng.randrange(5)
        new = [lo, hi, 0, rng.randint(lo, hi), max(lo, min(hi, -int(v)))][choice]
    setattr(msg, name, new)
    return name


_INT_CODES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
              "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "uint8_t_mavlink_version": "B"}


@dataclass
class Report:
    messages: int = 0
    unpackable: int = 0  # values the wire format cannot hold (pymavlink refuses to pack)
    setpoints: int = 0
    bad_setpoints: int = 0
    exceptions: int = 0
    segments: int = 0
    dropped: Counter = field(default_factory=Counter)
    refused: Counter = field(default_factory=Counter)
    by_type: Counter = field(default_factory=Counter)
    first_error: str = ""


def check_setpoint(m: Any, roll_limit_rad: float) -> bool:
    """What the autopilot would receive: finite, unit q, roll and pitch within limits, thrust
    0..1 (independent of our codec: pymavlink decoded it; Euler angles from the quaternion)."""
    q = [float(v) for v in m.q]
    if not all(math.isfinite(v) for v in [*q, m.thrust]) or not 0.0 <= m.thrust <= 1.0:
        return False
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-5:
        return False
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return abs(roll) <= roll_limit_rad + 1e-5 and abs(pitch) <= math.radians(45) + 1e-5


def segment(report: Report, rng: random.Random, n: int, flavour: str) -> None:
    loop = engaged_loop(flavour)
    packer = M.MAVLink(None, 1, 1)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    limit = loop.core.cfg.bank.limit_rad
    fed = 0

    def tap(frame: bytes) -> bool:
        for m in parser.parse_buffer(frame) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                report.setpoints += 1
                if not check_setpoint(m, limit):
                    report.bad_setpoints += 1
        return True

    loop.to_mock = tap
    while fed < n:
        for _ in range(min(10, n - fed)):  # 10 per 10 ms step: 1 kHz of fuzz
            msg = rng.choice(templates(loop.t))
            fname = mutate(msg, rng)
            fed += 1
            try:
                data = msg.pack(packer)
            except (struct.error, OverflowError, ValueError, TypeError):
                report.unpackable += 1
                continue
            report.by_type[f"{msg.get_type()}.{fname}"] += 1
            loop.core.handle(loop.session.receive(data, loop.t), loop.t)
        loop.run(loop.dt)
    report.messages += fed
    report.segments += 1
    report.dropped.update(loop.session.stats.dropped)
    report.refused.update(loop.session.stats.setpoints_refused)


def fuzz(count: int, seed: int, per_segment: int = 2_000) -> Report:
    report = Report()
    rng = random.Random(seed)
    k = 0
    while report.messages < count:
        n = min(per_segment, count - report.messages)
        try:
            segment(report, rng, n, ("arduplane", "px4")[k % 2])
        except Exception:  # counted and shown: the fuzzer's verdict, not a crash
            report.exceptions += 1
            report.messages += n
            report.first_error = report.first_error or traceback.format_exc()
        k += 1
    return report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    t0 = time.perf_counter()
    r = fuzz(args.count, args.seed)
    el = time.perf_counter() - t0
    print(f"{r.messages} fuzzed messages in {el:.0f} s ({r.messages / el / 1e3:.1f}k/s), "
          f"{r.segments} engaged segments; {r.unpackable} values the wire cannot hold; "
          f"exceptions {r.exceptions}; setpoints on the wire {r.setpoints}, out of range or "
          f"non-finite {r.bad_setpoints}; setpoints refused before encoding "
          f"{sum(r.refused.values())}")
    print(f"dropped at the validation boundary: {sum(r.dropped.values())}, by reason:")
    for reason, n in r.dropped.most_common():
        print(f"  {n:8d}  {reason}")
    for reason, n in r.refused.most_common():
        print(f"  refused {n:8d}  {reason}")
    if r.first_error:
        print(r.first_error)
    sys.exit(1 if r.exceptions or r.bad_setpoints else 0)


if __name__ == "__main__":
    main()
