"""Benchmark: `companion replay` against `mavlogdump.py` on the same file, same run, and the
scan's own throughput.

    python bench/bench_replay.py [--repeats 5] [--log PATH] [--bin PATH]

Both the dronekit tlog and the ArduPlane DataFlash log of ../shared/logs (``--bin``; "" to
skip) are measured in the same run, alternating.

End to end: wall time of each command as a fresh process (interpreter start included),
alternating the two so machine load hits both alike; the replay with its plots, and once more
with --no-plots. Beside each wall time its CPU time (user + sys of the process and its
children), and the ratio of those: on a shared machine the CPU ratio is what the load does not
move. On an idle machine the wall ratio is the headline figure (both commands are a single
process, so there it equals the CPU ratio). Both run with Python's default bytecode caching
(PYTHONDONTWRITEBYTECODE dropped from their environment), after one untimed run each.
Scan: messages per second through companion.mavlink.tlogscan.scan_tlog, in process.
"""

from __future__ import annotations

import argparse
import os
import resource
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


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# Both commands run as on a default Python install, which caches bytecode: this machine's
# environment sets PYTHONDONTWRITEBYTECODE=1, under which every run recompiles the
# companion's sources from this (editable) tree (~35 ms a run) while pymavlink's and numpy's
# were compiled when pip installed them. One untimed run of each command first (compare()).
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the process and everything it waited for)."""
    c0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT, env=CHILD_ENV)
    return time.perf_counter() - t0, _children_cpu_s() - c0


def spread(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.3f} s (min {min(xs):.3f}, max {max(xs):.3f})"


def ratio(theirs: list[float], ours: list[float]) -> str:
    r = [t / o for t, o in zip(theirs, ours, strict=True)]
    return f"{statistics.median(r):.1f}x (min {min(r):.1f}, max {max(r):.1f})"


def compare(log: str, repeats: int, dump: Path, out: str) -> None:
    runs: dict[str, list[tuple[float, float]]] = {"ours": [], "theirs": [], "ours_np": []}
    replay = [sys.executable, "-m", "companion", "replay", log, "--out", out, "--quiet"]
    for warm in (replay, [sys.executable, str(dump), log]):
        timed(warm)  # bytecode cached, files in the page cache: as every later run finds them
    for _ in range(repeats):
        runs["ours"].append(timed(replay))
        runs["theirs"].append(timed([sys.executable, str(dump), log]))
        runs["ours_np"].append(timed([*replay, "--no-plots"]))
    wall = {k: [w for w, _ in v] for k, v in runs.items()}
    cpu = {k: [c for _, c in v] for k, v in runs.items()}
    print(f"log: {log}")
    print(f"mavlogdump.py          wall {spread(wall['theirs'])}; cpu {spread(cpu['theirs'])}")
    for key, label in (("ours", "companion replay    "), ("ours_np", "  ... --no-plots    ")):
        print(f"{label}   wall {spread(wall[key])}; cpu {spread(cpu[key])}")
        print(f"{' ' * len(label)}   ratio: wall {ratio(wall['theirs'], wall[key])}, "
              f"cpu {ratio(cpu['theirs'], cpu[key])}")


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
