"""Loopback integration over real sockets (127.0.0.1 only), in accelerated time."""

import asyncio
import socket
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT
from test_missions import wp

from companion.shells.runconfig import load_run_config
from companion.shells.runner import run_companion
from companion.shells.transport import Endpoint
from sitl_mock.server import serve
from sitl_mock.vehicle import MockAutopilot, MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
# measured 2026-12-13 at load 7 on 2 cores: last 5 s on the TCP orbit 0.0072-0.0082 m (3 runs),
# last 10 s on the UDP leg 0.0091 m; the bounds are 2x the worst
ORBIT_BOUND_M = 0.017
LEG_BOUND_M = 0.019


async def fly(mock: MockAutopilot, listen: Endpoint, connect: str, cfg_path, overrides,
              speedup=10.0, duration=30.0):
    """The mock listens on ``listen`` (port 0: the OS picks one, and serve reports it), the
    companion connects to it: no port is picked, closed and reused."""
    stop = asyncio.Event()
    ready = asyncio.Event()
    bound: list[int] = []
    server = asyncio.create_task(serve(mock, [listen], speedup, stop=stop, ready=ready,
                                       bound=bound))
    await asyncio.wait_for(ready.wait(), 5)
    try:
        cfg = load_run_config(cfg_path, {**overrides,
                                         "connect": f"{connect}:127.0.0.1:{bound[0]}"})
        out = await asyncio.wait_for(
            run_companion(cfg, speedup=speedup, duration_s=duration, quiet=True), 60)
    finally:
        stop.set()
        await asyncio.wait_for(server, 5)
    return out


def steady_ys(out, last_s: float) -> np.ndarray:
    """ys over the last ``last_s`` seconds of the flight, from the companion's trace."""
    tr = out.core.trace.columns()
    return tr["ys_m"][tr["t_s"] >= tr["t_s"][-1] - last_s]


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
async def test_udp_loopback_engages_and_flies(tmp_path, flavour) -> None:
    mock = MockAutopilot(MockConfig(flavour=flavour, mission=MISSION, start_east_m=30.0))
    out = await fly(mock, Endpoint("udpin", "127.0.0.1", 0), "udpout", None,
                    {"engage": True, "tlog": str(tmp_path / "f.tlog")})
    c = out.core.counters
    assert c.engagements == 1 and c.setpoints_outside_guided == 0
    assert mock.in_guided and mock.stats.setpoints_applied > 300
    # on the leg after 30 s from 30 m off
    assert np.abs(steady_ys(out, 10.0)).max() < LEG_BOUND_M
    assert (tmp_path / "f.tlog").stat().st_size > 10000


async def test_arduplane_config_over_tcp_flies_the_configured_mission(tmp_path) -> None:
    mock = MockAutopilot(MockConfig(flavour="arduplane"))
    out = await fly(mock, Endpoint("tcpin", "127.0.0.1", 0), "tcp",
                    str(ROOT / "configs" / "arduplane.toml"), {"tlog": str(tmp_path / "t.tlog")},
                    duration=40.0)
    assert out.core.commanding and mock.mode_name == "GUIDED"
    assert out.core.mission is not None and len(out.core.mission.mission.segments) == 2
    assert out.core.leg == 1  # on the orbit of configs/missions/cmac_leg_orbit.waypoints
    ys = steady_ys(out, 5.0)
    assert ys.size > 50 and np.abs(ys).max() < ORBIT_BOUND_M


async def test_tcp_connection_refused_is_a_clean_error() -> None:
    # a port that is bound, and held, but not listening: a connection is refused, and no
    # other process can take the port meanwhile
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        cfg = load_run_config(None, {"connect": f"tcp:127.0.0.1:{port}"})
        cfg = replace(cfg, record=False)
        with pytest.raises(ConnectionError):
            await run_companion(cfg, duration_s=1.0, quiet=True)
