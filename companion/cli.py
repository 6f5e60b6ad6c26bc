"""The ``companion`` command line. Exit codes: 0 ok, 2 bad input (a one-line message, never a
traceback), 1 any other failure, 130 interrupted."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from companion import __version__
from companion.errors import InputError
from companion.laws import LAW_NAMES

log = logging.getLogger("companion")

EPILOG_EXIT = "exit codes: 0 ok, 2 bad input (config, scenario, mission or log file), 1 failure"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-level", default="warning",
                   choices=("debug", "info", "warning", "error"), help="log level (warning)")
    p.add_argument("--log-file", metavar="PATH", help="also write the log to this file")
    p.add_argument("--quiet", action="store_true", help="no progress or status output")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="companion",
        description="Adaptive-optimal LQR lateral guidance for fixed-wing UAVs over MAVLink.",
        epilog=EPILOG_EXIT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"companion {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    def cmd(name: str, help_: str, examples: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_,
                           epilog=f"examples:\n{examples}\n\n{EPILOG_EXIT}",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        _add_common(p)
        return p

    p = cmd("simulate", "fly one scenario offline in simulated time",
            "  companion simulate configs/scenarios/s3_wind.toml --out out/s3\n"
            "  companion simulate configs/scenarios/s1_db4.toml --law l1 --out out/s1_l1")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--law", choices=LAW_NAMES, help="override the scenario's law")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")

    p = cmd("reproduce-paper", "run every paper scenario with all four laws; write the report",
            "  companion reproduce-paper --out out/paper")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--scenarios", metavar="DIR", help="scenario directory (configs/scenarios)")
    return ap


def _setup_logging(level: str, log_file: str | None) -> None:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        handlers.append(logging.FileHandler(log_file))
    logging.basicConfig(level=getattr(logging, level.upper()), handlers=handlers,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _simulate(args: argparse.Namespace) -> int:
    from companion.simulate_cli import simulate_command

    m = simulate_command(args.scenario, args.law, args.out, plots=not args.no_plots)
    if not args.quiet:
        print(f"{m['scenario']} [{m['law']}]: max |ys| {m['max_abs_ys_m']:.2f} m, settle "
              f"{m['settle_time_s'] if m['settle_time_s'] is not None else 'never'} s, steady "
              f"max {m['steady_max_abs_ys_m']:.3f} m, overshoot {m['overshoot_m']:.2f} m "
              f"-> {args.out}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from companion.reproduce import reproduce_command

    recs = reproduce_command(args.out, args.scenarios, progress=not args.quiet)
    if not args.quiet:
        print(f"{len(recs)} runs -> {args.out}/report.md, {args.out}/results.json")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "simulate": _simulate,
    "reproduce-paper": _reproduce,
}


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not args.command:
        ap.print_help()
        return 2
    _setup_logging(args.log_level, args.log_file)
    try:
        return COMMANDS[args.command](args)
    except InputError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("companion: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
