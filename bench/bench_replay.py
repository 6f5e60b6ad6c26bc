"""Benchmark: `companion replay` against `mavlogdump.py` on the same file, same run, and the
scan's own throughput.

    python bench/bench_replay.py [--repeats 5] [--log PATH] [--bin PATH]

Both the dronekit tlog and the ArduPlane DataFlash log of ../shared/logs (``--bin``; "" to
skip) are measured in the same run, alternating.

End to end: wall time of each command as a fresh process (interpreter start included),
alternating the two so machine load hits both alike; the replay with its plots, and once more
with --no-plots. Scan: messages per second through companion.mavlink.tlogscan.scan_tlog, in process.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEFAULT_LOG = ROOT.parent / "shared" / "tlogs" / "copter_real_dronekit_flight_replay_2015.tlog"
DEFAULT_BIN = ROOT.parent / "shared" / "logs" / "arduplane_sitl_l1_line_offset50_w5.bin"


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - t0


def spread(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.3f} s (min {min(xs):.3f}, max {max(xs):.3f})"


def compare(log: str, repeats: int, dump: Path, out: str) -> None:
    ours, ours_np, theirs = [], [], []
    for _ in range(repeats):
        ours.append(timed([sys.executable, "-m", "companion", "replay", log, "--out", out,
                           "--quiet"]))
        theirs.append(timed([sys.executable, str(dump), log]))
        ours_np.append(timed([sys.executable, "-m", "companion", "replay", log, "--out",
                              out, "--quiet", "--no-plots"]))
    ratios = [t / o for t, o in zip(theirs, ours, strict=True)]
    ratios_np = [t / o for t, o in zip(theirs, ours_np, strict=True)]
    print(f"log: {log}")
    print(f"mavlogdump.py          {spread(theirs)}")
    print(f"companion replay       {spread(ours)}   ratio {statistics.median(ratios):.1f}x "
          f"(min {min(ratios):.1f}, max {max(ratios):.1f})")
    print(f"  ... --no-plots       {spread(ours_np)}   ratio {statistics.median(ratios_np):.1f}x "
          f"(min {min(ratios_np):.1f}, max {max(ratios_np):.1f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--log", default=str(DEFAULT_LOG))
    ap.add_argument("--bin", default=str(DEFAULT_BIN), help="a DataFlash log (\"\" = skip)")
    args = ap.parse_args()
    import pymavlink

    dump = Path(pymavlink.__file__).parent / "tools" / "mavlogdump.py"
    out = tempfile.mkdtemp()
    compare(args.log, args.repeats, dump, out)
    if args.bin and Path(args.bin).exists():
        compare(args.bin, args.repeats, dump, out)

    from companion.mavlink.tlogscan import scan_tlog

    rates = []
    for _ in range(max(5, args.repeats)):
        t0 = time.perf_counter()
        s = scan_tlog(args.log)
        rates.append(s.messages / (time.perf_counter() - t0))
    print(f"scan: {s.messages} messages, {s.bad_frames} bad; median "
          f"{statistics.median(rates) / 1e3:.0f}k msg/s (min {min(rates) / 1e3:.0f}k, "
          f"max {max(rates) / 1e3:.0f}k)")


if __name__ == "__main__":
    main()
