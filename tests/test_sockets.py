"""Loopback integration over real sockets (127.0.0.1 only), in accelerated time."""

import asyncio
import socket
from dataclasses import replace

import pytest
from conftest import ROOT
from test_missions import wp

from companion.shells.runconfig import load_run_config
from companion.shells.runner import run_companion
from companion.shells.transport import parse_endpoint
from sitl_mock.server import serve
from sitl_mock.vehicle import MockAutopilot, MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def fly(mock: MockAutopilot, mock_eps, cfg, speedup=10.0, duration=30.0):
    stop = asyncio.Event()
    ready = asyncio.Event()
    server = asyncio.create_task(serve(mock, mock_eps, speedup, stop=stop, ready=ready))
    await asyncio.wait_for(ready.wait(), 5)
    try:
        out = await asyncio.wait_for(
            run_companion(cfg, speedup=speedup, duration_s=duration, quiet=True), 60)
    finally:
        stop.set()
        await asyncio.wait_for(server, 5)
    return out


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
async def test_udp_loopback_engages_and_flies(tmp_path, flavour) -> None:
    port = free_port(socket.SOCK_DGRAM)
    mock = MockAutopilot(MockConfig(flavour=flavour, mission=MISSION, start_east_m=30.0))
    cfg = load_run_config(None, {"connect": f"udpin:127.0.0.1:{port}", "engage": True,
                                 "tlog": str(tmp_path / "f.tlog")})
    out = await fly(mock, [parse_endpoint(f"udpout:127.0.0.1:{port}")], cfg)
    c = out.core.counters
    assert c.engagements == 1 and c.setpoints_outside_guided == 0
    assert mock.in_guided and mock.stats.setpoints_applied > 300
    assert abs(out.core.result.error.ys_m) < 1.0
    assert (tmp_path / "f.tlog").stat().st_size > 10000


async def test_arduplane_config_over_tcp_flies_the_configured_mission(tmp_path) -> None:
    port = free_port(socket.SOCK_STREAM)
    mock = MockAutopilot(MockConfig(flavour="arduplane"))
    cfg = load_run_config(str(ROOT / "configs" / "arduplane.toml"),
                          {"connect": f"tcp:127.0.0.1:{port}",
                           "tlog": str(tmp_path / "t.tlog")})
    out = await fly(mock, [parse_endpoint(f"tcpin:127.0.0.1:{port}")], cfg, duration=40.0)
    assert out.core.commanding and mock.mode_name == "GUIDED"
    assert out.core.mission is not None and len(out.core.mission.mission.segments) == 2
    assert out.core.leg == 1  # on the orbit of configs/missions/cmac_leg_orbit.waypoints
    assert abs(out.core.result.error.ys_m) < 5.0


async def test_tcp_connection_refused_is_a_clean_error() -> None:
    port = free_port(socket.SOCK_STREAM)
    cfg = load_run_config(None, {"connect": f"tcp:127.0.0.1:{port}"})
    cfg = replace(cfg, record=False)
    with pytest.raises(ConnectionError):
        await run_companion(cfg, duration_s=1.0, quiet=True)
