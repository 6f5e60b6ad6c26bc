"""``sitl-mock``: a mock ArduPlane or PX4 fixed-wing autopilot serving MAVLink.

Exit codes: 0 ok, 2 bad input, 1 other failures."""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from collections.abc import Sequence

from companion import __version__
from companion.core.errors import InputError
from companion.flight.feasibility import check_items
from companion.flight.missions import read_mission_file
from companion.mavlink.signing import key_from_passphrase, load_key_file
from companion.shells.transport import Endpoint, parse_endpoint
from companion.sim.dynamics import AirframeParams, WindParams
from sitl_mock.vehicle import MockAutopilot, MockConfig

EXAMPLES = """examples:
  sitl-mock                                   # ArduPlane, sends to udp 14550 (like SITL --out)
  sitl-mock --tcp tcpin:127.0.0.1:5760        # also ArduPilot SITL's TCP port
  sitl-mock --flavour px4                     # PX4: binds 14580, sends to 14540
  sitl-mock --mission configs/missions/demo.waypoints --wind-speed 5 --speedup 10

exit codes: 0 ok, 2 bad input, 1 failure"""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sitl-mock", description=__doc__.splitlines()[0],
                                 epilog=EXAMPLES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"sitl-mock {__version__}")
    ap.add_argument("--flavour", choices=("arduplane", "px4"), default="arduplane")
    ap.add_argument("--out", action="append", default=[], metavar="udpout:HOST:PORT",
                    help="send to this UDP address (repeatable; default per flavour)")
    ap.add_argument("--listen", action="append", default=[], metavar="udpin:HOST:PORT",
                    help="listen on this UDP address (repeatable)")
    ap.add_argument("--tcp", action="append", default=[], metavar="tcpin:HOST:PORT",
                    help="accept TCP clients here, e.g. tcpin:127.0.0.1:5760")
    ap.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per second")
    ap.add_argument("--duration", type=float, metavar="S", help="stop after S simulated s")
    ap.add_argument("--mission", metavar="FILE", help="start with this .plan / .waypoints")
    ap.add_argument("--mode", default="AUTO", choices=("AUTO", "LOITER", "GUIDED", "RTL"))
    ap.add_argument("--disarmed", action="store_true", help="start disarmed")
    ap.add_argument("--lat", type=float, default=-35.363261, help="home latitude (deg)")
    ap.add_argument("--lon", type=float, default=149.165230, help="home longitude (deg)")
    ap.add_argument("--start-north", type=float, default=0.0, metavar="M")
    ap.add_argument("--start-east", type=float, default=0.0, metavar="M")
    ap.add_argument("--alt", type=float, default=100.0, metavar="M", help="above home")
    ap.add_argument("--heading", type=float, default=0.0, metavar="DEG")
    ap.add_argument("--airspeed", type=float, default=25.0, metavar="M_S")
    ap.add_argument("--wind-speed", type=float, default=0.0, metavar="M_S")
    ap.add_argument("--wind-from", type=float, default=0.0, metavar="DEG")
    ap.add_argument("--gust-sigma", type=float, default=0.0, metavar="M_S")
    ap.add_argument("--pos-noise", type=float, default=0.0, metavar="M")
    ap.add_argument("--vel-noise", type=float, default=0.0, metavar="M_S")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--replay", metavar="LOG.tlog", help="serve a recorded flight instead")
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed factor")
    ap.add_argument("--signing-passphrase", metavar="TEXT",
                    help="sign with sha256(TEXT) and refuse unsigned frames, as ArduPilot")
    ap.add_argument("--signing-key", metavar="FILE", help="signing key file (32 bytes / hex)")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--log-level", default="warning",
                    choices=("debug", "info", "warning", "error"), help="log level (warning)")
    ap.add_argument("--log-file", metavar="PATH", help="also write the log to this file")
    return ap


def mock_config_from_args(args: argparse.Namespace) -> MockConfig:
    for name in ("speedup", "airspeed"):
        if not getattr(args, name) > 0:
            raise InputError(f"--{name} must be > 0")
    if not (-90.0 <= args.lat <= 90.0 and -180.0 <= args.lon <= 180.0):
        raise InputError(f"--lat {args.lat:g} --lon {args.lon:g}: outside -90..90 / -180..180")
    mission = tuple(read_mission_file(args.mission)) if args.mission else ()
    if mission:  # the companion's own feasibility check, at the mock's airspeed and roll limit
        check_items(mission, args.mission, speed_m_s=args.airspeed,
                    bank_limit_rad=MockConfig.roll_limit_rad, loiter_radius_m=80.0)
    key = None
    if args.signing_passphrase:
        key = key_from_passphrase(args.signing_passphrase)
    elif args.signing_key:
        key = load_key_file(args.signing_key)
    return MockConfig(
        flavour=args.flavour, sysid=args.sysid, lat_deg=args.lat, lon_deg=args.lon,
        start_north_m=args.start_north, start_east_m=args.start_east, alt_m=args.alt,
        heading_rad=math.radians(args.heading), mode=args.mode, armed=not args.disarmed,
        airframe=AirframeParams(trim_airspeed_m_s=args.airspeed),
        wind=WindParams(args.wind_speed, math.radians(args.wind_from), args.gust_sigma),
        pos_sigma_m=args.pos_noise, vel_sigma_m_s=args.vel_noise, seed=args.seed,
        mission=mission, signing_key=key, signing_unix_time_s=time.time())


def endpoints_from_args(args: argparse.Namespace) -> list:
    eps = [parse_endpoint(s) for s in args.out + args.listen + args.tcp]
    for s, want in [(s, "udpout") for s in args.out] + [(s, "udpin") for s in args.listen] + [
            (s, "tcpin") for s in args.tcp]:
        if parse_endpoint(s).kind != want:
            raise InputError(f"{s!r}: expected {want}:HOST:PORT")
    if not args.out and not args.listen:
        eps.insert(0, parse_endpoint("udpout:127.0.0.1:14550" if args.flavour == "arduplane"
                                     else "udpout:127.0.0.1:14540"))
    return eps


async def serve_announcing(mock: MockAutopilot, eps: list[Endpoint], speedup: float,
                           duration_s: float | None) -> None:
    """serve(), printing "sitl-mock: listening on KIND:HOST:PORT" on stdout for each listening
    endpoint once bound: with port 0 the OS picks the port, and this line says which."""
    from sitl_mock.server import serve

    ready, bound = asyncio.Event(), list[int]()
    task = asyncio.create_task(serve(mock, eps, speedup, duration_s, ready=ready, bound=bound))
    waiter = asyncio.create_task(ready.wait())
    await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
    waiter.cancel()
    listeners = [e for e in eps if e.kind in ("udpin", "tcpin")]
    for ep, port in zip(listeners, bound, strict=False):
        print(f"sitl-mock: listening on {ep.kind}:{ep.host}:{port}", flush=True)
    await task


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import logging

    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if args.log_file:
        handlers.append(logging.FileHandler(args.log_file))
    logging.basicConfig(level=getattr(logging, args.log_level.upper()), handlers=handlers,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        if args.replay:
            from sitl_mock.replay import serve_replay

            eps = endpoints_from_args(args)
            return asyncio.run(serve_replay(args.replay, eps, args.speed, quiet=args.quiet))
        cfg = mock_config_from_args(args)
        eps = endpoints_from_args(args)
        mock = MockAutopilot(cfg)
        if not args.quiet:
            print(f"sitl-mock: {cfg.flavour} sysid {cfg.sysid} on "
                  f"{', '.join(str(e) for e in eps)} at x{args.speedup:g}", file=sys.stderr)
        asyncio.run(serve_announcing(mock, eps, args.speedup, args.duration))
        return 0
    except InputError as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl-mock: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
