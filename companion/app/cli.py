"""The ``companion`` command line. Exit codes: 0 ok, 2 bad input (a one-line message, never a
traceback), 1 any other failure, 130 interrupted."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from companion import __version__
from companion.core.errors import InputError
from companion.core.laws import LAW_NAMES

log = logging.getLogger("companion")

EPILOG_EXIT = "exit codes: 0 ok, 2 bad input (config, scenario, mission or log file), 1 failure"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-level", default="warning",
                   choices=("debug", "info", "warning", "error"), help="log level (warning)")
    p.add_argument("--log-file", metavar="PATH", help="also write the log to this file")
    p.add_argument("--quiet", action="store_true", help="no progress or status output")


def _cmd(sub: Any, name: str, help_: str, examples: str) -> argparse.ArgumentParser:
    """One subcommand's parser, with the common options and the exit-code epilog."""
    p = sub.add_parser(name, help=help_, description=help_,
                       epilog=f"examples:\n{examples}\n\n{EPILOG_EXIT}",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_common(p)
    return p


def _add_simulate(sub: Any) -> None:
    p = _cmd(sub, "simulate", "fly one scenario offline in simulated time",
             "  companion simulate configs/scenarios/s3_wind.toml --out out/s3\n"
             "  companion simulate configs/scenarios/s1_db4.toml --law l1 --out out/s1_l1")
    p.add_argument("scenario", help="scenario file (TOML; every key in docs/formats.md, "
                   "examples in configs/scenarios/)")
    p.add_argument("--law", choices=LAW_NAMES, help="override the scenario's law")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _add_run(sub: Any) -> None:
    p = _cmd(sub, "run", "fly beside an autopilot over MAVLink",
             "  companion run --connect udpin:127.0.0.1:14550\n"
             "  companion run --config configs/arduplane.toml --connect tcp:127.0.0.1:5760\n"
             "  companion run --config configs/px4.toml --engage")
    p.add_argument("--config", metavar="FILE",
                   help="companion config (TOML; every key in configs/companion.toml)")
    p.add_argument("--connect", metavar="CONN",
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/ttyX:BAUD")
    p.add_argument("--engage", action="store_true", help="ask for GUIDED / OFFBOARD itself")
    p.add_argument("--handback", action="store_true",
                   help="the pilot hands the vehicle back: clear the 'pilot took over' latch "
                   "an earlier run left (engage.state_file)")
    p.add_argument("--law", choices=LAW_NAMES, help="override the config's law")
    p.add_argument("--mission", metavar="FILE", help="fly this .plan / .waypoints file")
    p.add_argument("--tlog", metavar="PATH",
                   help="record the link here (default: a new timestamped file in "
                   "~/.local/share/guidance-companion/tlogs; never overwrites a file)")
    p.add_argument("--no-tlog", action="store_true", help="do not record")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="timers N times faster (only against sitl-mock --speedup N)")
    p.add_argument("--signing-passphrase", metavar="TEXT",
                   help="MAVLink 2 signing key = sha256(TEXT), as MAVProxy")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file")


def _add_demo(sub: Any) -> None:
    p = _cmd(sub, "demo",
             "fly the built-in mock over loopback UDP: a leg and the 600 m orbit in wind",
             "  companion demo\n  companion demo --realtime\n  companion demo --out out/demo_px4 "
             "--flavour px4")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output directory")
    p.add_argument("--speedup", type=float, default=8.0, help="simulated seconds per second")
    p.add_argument("--realtime", action="store_true", help="fly at real time (--speedup 1)")
    p.add_argument("--duration", type=float, default=400.0, metavar="S",
                   help="simulated seconds to fly (400)")
    p.add_argument("--flavour", choices=("arduplane", "px4"), default="arduplane")
    p.add_argument("--law", choices=LAW_NAMES, help="guidance law (lqr)")
    p.add_argument("--config", metavar="FILE", help="companion config (TOML)")
    p.add_argument("--faults", type=float, default=0.0, metavar="P",
                   help="put the seeded fault proxy on the link: loss, duplication and "
                        "reordering each with probability P (e.g. 0.2)")
    p.add_argument("--signing-passphrase", metavar="TEXT",
                   help="sign the link both ways (companion and mock)")


def _add_proxy(sub: Any) -> None:
    p = _cmd(sub, "proxy", "a seeded loss/duplication/reordering/delay proxy for UDP MAVLink",
             "  sitl-mock --out udpout:127.0.0.1:14560 &\n"
             "  companion proxy --listen 127.0.0.1:14560 --to 127.0.0.1:14550 --loss 0.2 &\n"
             "  companion run --connect udpin:127.0.0.1:14550")
    p.add_argument("--listen", required=True, metavar="HOST:PORT",
                   help="where the autopilot side sends")
    p.add_argument("--to", required=True, metavar="HOST:PORT",
                   help="the companion's udpin address")
    for name in ("loss", "duplicate", "reorder"):
        p.add_argument(f"--{name}", type=float, default=0.0, metavar="P")
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")


def _add_replay(sub: Any) -> None:
    p = _cmd(sub, "replay",
             "replay a recorded flight (.tlog, DataFlash .bin, ULog .ulg) through the "
             "guidance code, offline",
             "  companion replay ../shared/tlogs/plane_sitl_cuav_mission_2018-08-05.tlog "
             "--out out/cuav\n"
             "  companion replay out/demo/flight.tlog --out out/demo_replay --law lqr --law l1\n"
             "  companion replay flight.tlog --out out/r --mission mission.plan --sysid 1")
    p.add_argument("log", help="the log: a tlog, an ArduPilot DataFlash .bin or a PX4 ULog "
                   ".ulg (told apart by content; .ulg needs pip install '.[ulog]')")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--mission", metavar="FILE", help="the path when the log holds no mission")
    p.add_argument("--law", action="append", choices=LAW_NAMES,
                   help="law(s) whose bank to compute at every fix (repeatable; lqr)")
    p.add_argument("--sysid", type=int, help="the vehicle, when the log holds several")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _add_reproduce_paper(sub: Any) -> None:
    p = _cmd(sub, "reproduce-paper",
             "run every paper scenario with all four laws; write the report",
             "  companion reproduce-paper --out out/paper")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--scenarios", metavar="DIR", help="scenario directory (configs/scenarios)")


def _add_campaign(sub: Any) -> None:
    p = _cmd(sub, "campaign",
             "fly a grid of scenario families offline; tables, worst/median, figures",
             "  companion campaign configs/campaigns/outside-the-paper.toml --out out/campaign\n"
             "  companion campaign configs/campaigns/smoke.toml --out out/smoke --jobs 1\n"
             "  companion campaign configs/campaigns/s3-monte-carlo.toml --out out/mc "
             "--scheduler tcp://127.0.0.1:8786")
    p.add_argument("spec", help="campaign spec (TOML), format in companion/app/campaign.py")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--jobs", type=int, metavar="N", help="worker processes (all cores)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="fly the tasks on this Dask cluster (pip install '.[campaign]'); "
                        "default: the spec's scheduler key, else the local cores")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="companion",
        description="Adaptive-optimal LQR lateral guidance for fixed-wing UAVs over MAVLink.",
        epilog=EPILOG_EXIT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"companion {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    _add_simulate(sub)
    _add_run(sub)
    _add_demo(sub)
    _add_proxy(sub)
    _add_replay(sub)
    _add_reproduce_paper(sub)
    _add_campaign(sub)
    return ap


def _setup_logging(level: str, log_file: str | None) -> None:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        handlers.append(logging.FileHandler(log_file))
    logging.basicConfig(level=getattr(logging, level.upper()), handlers=handlers,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _simulate(args: argparse.Namespace) -> int:
    from companion.app.simulate_cli import simulate_command

    m = simulate_command(args.scenario, args.law, args.out, plots=not args.no_plots)
    for why in m.get("infeasible", []):
        print(f"companion: warning: not flyable as drawn: {why}", file=sys.stderr)
    if not args.quiet:
        settle = m["settle_time_s"]
        print(f"{m['scenario']} [{m['law']}]: max |ys| {m['max_abs_ys_m']:.2f} m, settle "
              f"{'never' if settle is None else f'{settle:.1f} s'}, steady max "
              f"{m['steady_max_abs_ys_m']:.2f} m, overshoot {m['overshoot_m']:.2f} m")
        files = ["metrics.json", "trace.csv"] + ([] if args.no_plots else
                                                 ["track.png", "ys.png", "bank.png"])
        print(f"wrote {len(files)} files in {args.out}/: {', '.join(files)}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from companion.app.reproduce import reproduce_command

    t0 = time.time() - 1.0
    recs = reproduce_command(args.out, args.scenarios, progress=not args.quiet)
    if not args.quiet:
        # the figures this run wrote (an old run's in the same directory are left out)
        figs = sorted(p.name for p in Path(args.out).glob("*.png") if p.stat().st_mtime >= t0)
        print(f"{len(recs)} runs; wrote {2 + len(figs)} files in {args.out}/:")
        print("  " + ", ".join(["report.md", "results.json", *figs]))
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from companion.app.campaign import campaign_command

    summary = campaign_command(args.spec, args.out, jobs=args.jobs, plots=not args.no_plots,
                               progress=not args.quiet, scheduler=args.scheduler)
    if not args.quiet:
        runs = sum(s["runs"] for s in summary)
        print(f"{runs} runs -> {args.out}/runs.csv, {args.out}/summary.md")
    return 0


def _run(args: argparse.Namespace) -> int:
    import asyncio

    from companion.shells.runconfig import load_run_config
    from companion.shells.runner import run_companion

    cfg = load_run_config(args.config, {
        "connect": args.connect, "engage": args.engage, "law": args.law,
        "mission_file": args.mission, "tlog": args.tlog,
        "signing_passphrase": args.signing_passphrase, "signing_key_file": args.signing_key,
        "handback": args.handback})
    if args.no_tlog:
        from dataclasses import replace

        cfg = replace(cfg, record=False)
    if not args.speedup > 0:
        raise InputError("--speedup must be > 0")
    try:
        out = asyncio.run(run_companion(cfg, speedup=args.speedup, duration_s=args.duration,
                                        quiet=args.quiet))
    except ConnectionError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 1
    c = out.core.counters
    if not args.quiet:
        print(f"companion: {out.sim_duration_s:.1f} s, {c.fixes} fixes, {c.setpoints_sent} "
              f"setpoints, {c.engagements} engagements"
              + (f", tlog {out.tlog_path}" if out.tlog_path else ""), file=sys.stderr)
    return _run_exit_code(out, str(cfg.endpoint))


def _run_exit_code(out: Any, endpoint: str) -> int:
    """README: 130 after Ctrl-C (SIGINT); 1 when no autopilot was ever heard (a signing-key
    mismatch included: nothing it sent was believed); 0 otherwise (SIGTERM, --duration)."""
    if out.interrupted == "SIGINT":
        print("companion: interrupted", file=sys.stderr)
        return 130
    if out.core.flavour is None:
        st = out.session.stats
        why = (f": {st.forged_frames} frames signed with another key" if st.forged_frames
               else f": {st.unsigned_refused} unsigned frames refused" if st.unsigned_refused
               else "")
        print(f"companion: error: no autopilot heard on {endpoint}{why}", file=sys.stderr)
        return 1
    return 0


def _replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from companion.app.replay import replay, write_outputs

    res = replay(args.log, mission_file=args.mission, laws=args.law, sysid=args.sysid,
                 progress=not args.quiet)
    write_outputs(Path(args.out), res, args.log, plots=not args.no_plots)
    m = res.metrics
    if not args.quiet:
        for line in replay_summary(args.log, args.out, m, plots=not args.no_plots):
            print(line)
    return 0


def replay_summary(log: str, out: str, m: dict, plots: bool) -> list[str]:
    """What replay tells the user: the log, what was in it, the agreement with the
    autopilot's own cross-track, and every file written (lines within 100 columns)."""
    modes = ", ".join(f"{k} {v:.0f} s" for k, v in m["mode_time_s"].items())
    lines = [f"{log} ({m.get('log_format', 'tlog')}):",
             f"  {m['messages']} messages, {m['bad_frames']} bad frames, "
             f"{m['duration_s']:.0f} s; modes: {modes}",
             f"  path from the {m['path_source']} ({m['mission_items']} items); "
             f"{m['fixes']} fixes, {m['compared_fixes']} compared with the autopilot's own"]
    off = m.get("xtrack_off_path") or {}
    if m["xtrack_median_abs_diff_m"] is not None:
        lines.append(f"  |ys - autopilot| median {m['xtrack_median_abs_diff_m']:.2f} m, "
                     f"95th percentile {m['xtrack_p95_abs_diff_m']:.2f} m")
        if off.get("median_abs_diff_m") is not None:
            lines.append(f"  where the autopilot is >= 1 m off its path ({off['fixes']} fixes):"
                         f" median {off['median_abs_diff_m']:.2f} m, 95th percentile "
                         f"{off['p95_abs_diff_m']:.2f} m")
    files = ["metrics.json", "replay.csv"] + (m["plots"] if plots else [])
    lines.append(f"wrote {len(files)} files in {out}/: {', '.join(files)}")
    return lines


def _demo(args: argparse.Namespace) -> int:
    from companion.app.demo import demo_command

    m = demo_command(args.out, args.speedup, args.realtime, args.duration, args.flavour,
                     args.law, args.quiet, args.config, args.faults, args.signing_passphrase)
    if not m.get("autopilot_found"):
        print("companion: error: no autopilot heard (signing key mismatch?"
              f" forged/unsigned frames refused: {m['link']['forged_frames']}"
              f"/{m['link']['unsigned_refused']})", file=sys.stderr)
        return 1
    return 0


def _proxy(args: argparse.Namespace) -> int:
    import asyncio

    from companion.shells.faults import FaultSpec, run_proxy
    from companion.shells.signals import stop_on_signals

    def hostport(text: str, opt: str) -> tuple[str, int]:
        host, _, port = text.rpartition(":")
        if not port.isdigit():
            raise InputError(f"{opt} {text!r}: expected HOST:PORT")
        return host or "127.0.0.1", int(port)

    for name in ("loss", "duplicate", "reorder"):
        if not 0.0 <= getattr(args, name) < 1.0:
            raise InputError(f"--{name} must be a probability in [0, 1)")
    spec = FaultSpec(args.loss, args.duplicate, args.reorder, args.delay_ms / 1e3,
                     args.jitter_ms / 1e3, args.seed)

    async def go() -> None:
        stop = asyncio.Event()
        if args.duration:
            asyncio.get_running_loop().call_later(args.duration, stop.set)
        with stop_on_signals(stop):
            down, up = await run_proxy(hostport(args.listen, "--listen"),
                                       hostport(args.to, "--to"), spec, stop)
        if not args.quiet:
            print(f"proxy: to companion {vars(down)}; to autopilot {vars(up)}", file=sys.stderr)

    asyncio.run(go())
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": _run,
    "demo": _demo,
    "replay": _replay,
    "proxy": _proxy,
    "simulate": _simulate,
    "reproduce-paper": _reproduce,
    "campaign": _campaign,
}


def _check_out_dir(out: str | None) -> None:
    """``--out DIR`` made (or found) writable before any work, so that a bad one is a
    one-line error (exit 2), not a traceback after the work is done."""
    if not out:
        return
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: the directory is not writable")


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not args.command:
        ap.print_help()
        return 2
    _setup_logging(args.log_level, args.log_file)
    try:
        _check_out_dir(getattr(args, "out", None))
        return COMMANDS[args.command](args)
    except InputError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name != "matplotlib":
            raise
        print("companion: error: this command draws plots and needs matplotlib: "
              "python3 -m pip install -e '.[plots]' (or pass --no-plots)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("companion: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
