#!/usr/bin/env bash
# Soak: one simulated hour of the demo at 20x (about 3 minutes), then the resource figures:
# resident memory at start, after the warm-up (600 s) and at the end, asyncio tasks and open
# file descriptors of the companion process.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/soak}
python3 -m companion demo --out "$out" --duration 3600 --speedup 20 --quiet
python3 - "$out/metrics.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
r = m["resources"]
print(f"RSS {r['start']['rss_mb']} MB start, {r['after_warmup']['rss_mb']} MB after "
      f"{r['warmup_s']:.0f} s, {r['end']['rss_mb']} MB end: growth "
      f"{r['rss_growth_after_warmup_mb']:+.2f} MB; tasks {r['after_warmup']['tasks']:.0f} -> "
      f"{r['end']['tasks']:.0f}; fds {r['after_warmup']['fds']:.0f} -> {r['end']['fds']:.0f}; "
      f"setpoint rate {m['setpoint_rate_hz']:.1f} Hz, outside guided "
      f"{m['setpoints_outside_guided']}, steady max {m['steady_max_abs_ys_m']:.3f} m")
PY
