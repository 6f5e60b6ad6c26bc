"""Fuzz benchmark: a million random and mutated datagrams into a commanding companion.

    python bench/fuzz_session.py [--count 1000000] [--seed 1]

The companion first engages against the mock (sans-IO, simulated time); then its telemetry is
cut and it hears only fuzz: truncations, bit flips, bad CRCs, wrong lengths, random bytes and
valid frames from foreign systems (tests/test_safety.py's generator). Checked: no exception
escapes the session or the core, and no SET_ATTITUDE_TARGET leaves later than the staleness
limit plus one telemetry period after the last valid fix.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_loop import engaged_loop  # noqa: E402
from test_safety import fuzz_frames  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    loop = engaged_loop("arduplane", stale_after_s=0.5)
    loop.run(2.0)
    loop.telemetry_enabled = False
    rng = random.Random(args.seed)
    t_off = loop.t
    fed = late = 0
    t0 = time.perf_counter()
    chunk = 50_000
    while fed < args.count:
        frames = fuzz_frames(rng, min(chunk, args.count - fed))
        for f in frames:
            t = t_off + 100.0 * fed / args.count
            loop.core.handle(loop.session.receive(f, t), t)
            loop.core.tick(t)
            for out in loop.session.outgoing():
                if out[0] == 0xFD and int.from_bytes(out[7:10], "little") == 82 and (
                        t > t_off + 0.5 + 0.04):
                    late += 1
            fed += 1
    el = time.perf_counter() - t0
    st = loop.session.stats
    print(f"{fed} datagrams in {el:.1f} s ({fed / el / 1e3:.0f}k/s): no exception; "
          f"setpoints after the staleness limit: {late}; bad frames {st.bad_frames}, "
          f"foreign frames {st.foreign_frames}, accepted packets {st.rx_packets}")
    sys.exit(1 if late else 0)


if __name__ == "__main__":
    main()
