"""Loopback integration over real sockets (127.0.0.1 only), in accelerated time."""

import asyncio
import contextlib
import logging
import random
import socket
import time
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
# last 10 s on the UDP leg 0.0091 m; the bounds are 2x the worst. Since lqr's bank trim
# (issue 15) the UDP leg's last 10 s hold the trim's decaying capture tail: ArduPlane
# flavour 0.036-0.045 m, PX4 flavour 0.091 m (21:28-21:30 at load 12), falling to
# 0.009-0.018 m by the end of the run
# configs/arduplane.toml flies q2 = 4 since 8040670 (chosen on ArduPlane SITL): the mock's TCP
# orbit, last 5 s, 0.024-0.027 m (4 runs, 00:10 at load 17; 0.006-0.008 m with q2 = 2 in
# the same sitting); the bound is 2x the worst
ORBIT_BOUND_M = 0.055
LEG_BOUND_M = 0.18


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


class WatchedMock(MockAutopilot):
    """The mock, with an asyncio event set once it has applied ``want`` setpoints."""

    def __init__(self, cfg: MockConfig, want: int) -> None:
        super().__init__(cfg)
        self.want = want
        self.flying = asyncio.Event()

    def receive(self, data: bytes, now_s: float) -> None:
        super().receive(data, now_s)
        if self.stats.setpoints_applied >= self.want:
            self.flying.set()


async def test_a_stranger_sending_junk_at_50_hz_does_not_steal_the_setpoints() -> None:
    # old code: replies went to whoever sent last, so the stranger drew the companion's
    # datagrams (85 of 150 setpoints reached the autopilot in 6 s); a 1-byte b"\xfd" also
    # swallowed the next datagram
    mock = WatchedMock(MockConfig(mission=MISSION, start_east_m=30.0), want=10)
    cfg = replace(load_run_config(None, {"connect": "udpin:127.0.0.1:0", "engage": True}),
                  record=False)  # the companion listens on a port the OS picks
    comp_stop, comp_ready, bound = asyncio.Event(), asyncio.Event(), []
    comp = asyncio.create_task(run_companion(cfg, quiet=True, stop=comp_stop,
                                             ready=comp_ready, bound=bound))
    await asyncio.wait_for(comp_ready.wait(), 5)
    port = bound[0]
    stop = asyncio.Event()
    server = asyncio.create_task(serve(mock, [Endpoint("udpout", "127.0.0.1", port)], 1.0,
                                       stop=stop))
    await asyncio.wait_for(mock.flying.wait(), 20)
    rng = random.Random(9)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    received0 = mock.stats.setpoints_received
    for k in range(300):  # 6 s at 50 Hz
        junk = b"\xfd" if k % 3 == 0 else rng.randbytes(rng.randrange(1, 120))
        stranger.sendto(junk, ("127.0.0.1", port))
        await asyncio.sleep(0.02)  # the stranger's pace, not a synchronisation
    received = mock.stats.setpoints_received - received0
    comp_stop.set()
    out = await asyncio.wait_for(comp, 10)
    stop.set()
    await asyncio.wait_for(server, 5)
    drawn = 0
    with contextlib.suppress(BlockingIOError):
        while stranger.recv(4096):
            drawn += 1
    stranger.close()
    assert out.ignored_datagrams == 300 and drawn == 0  # nothing went to the stranger
    sent = out.core.counters.setpoints_sent
    assert mock.stats.setpoints_received >= 0.95 * sent  # the whole run, mostly under junk
    assert received >= 0.95 * 25.0 * 6.0 * 0.8  # and the stream kept its rate (loaded CI)


async def test_tcp_reconnects_within_2_s_of_the_autopilot_coming_back(caplog) -> None:
    # old code: the closed connection went unnoticed and was never made again
    caplog.set_level(logging.INFO, logger="companion.run")
    first = WatchedMock(MockConfig(mission=MISSION, start_east_m=30.0), want=10)
    stop1, ready1, bound = asyncio.Event(), asyncio.Event(), []
    server1 = asyncio.create_task(serve(first, [Endpoint("tcpin", "127.0.0.1", 0)], 1.0,
                                        stop=stop1, ready=ready1, bound=bound))
    await asyncio.wait_for(ready1.wait(), 5)
    port = bound[0]
    ep = Endpoint("tcpin", "127.0.0.1", port)  # the second listens where the first did
    cfg = replace(load_run_config(None, {"connect": f"tcp:127.0.0.1:{port}", "engage": True}),
                  record=False)
    comp_stop = asyncio.Event()
    comp = asyncio.create_task(run_companion(cfg, quiet=True, stop=comp_stop))
    await asyncio.wait_for(first.flying.wait(), 20)
    stop1.set()  # the autopilot goes away (its connections closed)...
    await asyncio.wait_for(server1, 5)
    await asyncio.sleep(1.5)  # ... stays away a while (the scenario's time, not a sync)
    # it comes back (a restart: its boot time starts again) still in GUIDED
    second = WatchedMock(MockConfig(mission=MISSION, start_east_m=30.0, mode="GUIDED"),
                         want=10)
    stop2, ready2 = asyncio.Event(), asyncio.Event()
    server2 = asyncio.create_task(serve(second, [ep], 1.0, stop=stop2, ready=ready2))
    await asyncio.wait_for(ready2.wait(), 5)
    t_back = time.time()
    await asyncio.wait_for(second.flying.wait(), 20)  # and the companion flies it again
    comp_stop.set()
    await asyncio.wait_for(comp, 10)
    stop2.set()
    await asyncio.wait_for(server2, 5)
    texts = [(r.created, r.getMessage()) for r in caplog.records]
    lost = [t for t, m in texts if "connection closed by the other end; reconnecting" in m]
    back = [t for t, m in texts if "reconnected after" in m]
    assert len(lost) == 1 and len(back) == 1
    assert 0.0 <= back[0] - t_back < 2.0
    reboot = [t for t, m in texts if "the autopilot rebooted" in m]
    commanding = [t for t, m in texts if m.startswith("commanding")]
    # announced, and nothing commanded on the old autopilot's mode and arming
    assert len(reboot) == 1 and len(commanding) == 2 and commanding[1] >= reboot[0]
