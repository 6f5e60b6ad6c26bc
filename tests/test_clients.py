"""Real ground-station clients against the mock on loopback: MAVProxy (its own console, fed
commands on stdin) and MAVSDK (the gRPC ``mavsdk`` package with the mavsdk_server binary its
wheel ships). Each is skipped with the reason when it cannot be installed or started."""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
import shutil
import sys

import pytest
from test_missions import wp

from companion.shells.transport import parse_endpoint
from sitl_mock.params import specs_for
from sitl_mock.server import serve
from sitl_mock.vehicle import MockAutopilot, MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0), wp(3, 3000, 1000))


@contextlib.asynccontextmanager
async def mock_serving(mock: MockAutopilot):
    """The mock listening on 127.0.0.1 port 0 (udpin); yields the port the OS gave it. The
    client connects out to it (udpout) and the mock answers whoever sent to it."""
    stop, ready, bound = asyncio.Event(), asyncio.Event(), []
    task = asyncio.create_task(serve(mock, [parse_endpoint("udpin:127.0.0.1:0")], 1.0,
                                     stop=stop, ready=ready, bound=bound))
    await asyncio.wait_for(ready.wait(), 5)
    try:
        yield bound[0]
    finally:
        stop.set()
        await asyncio.wait_for(task, 5)


async def until(cond, timeout_s: float = 10.0) -> None:
    """Wait for a condition on the in-process mock (checked every event-loop turn)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        assert loop.time() < end, "condition never met"
        await asyncio.sleep(0.01)


class Console:
    """A MAVProxy process; ``expect`` reads its output, line by line, until one matches (the
    lines before it are consumed, the ones after are kept for the next ``expect``)."""

    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.seen: list[str] = []
        self._lines: list[str] = []
        self._partial = ""

    async def say(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())
        await self.proc.stdin.drain()

    async def _read(self, timeout_s: float) -> None:
        assert self.proc.stdout is not None
        try:
            chunk = await asyncio.wait_for(self.proc.stdout.read(4096), timeout_s)
        except TimeoutError:
            return
        if not chunk:
            raise AssertionError("MAVProxy exited; it printed:\n" + "".join(self.seen))
        text = chunk.decode(errors="replace")
        self.seen.append(text)
        # the prompt ("AUTO> ") shares lines with the output: split on it as well
        parts = (self._partial + text).replace("> ", ">\n").split("\n")
        self._partial = parts.pop()
        self._lines += parts

    async def expect(self, pattern: str, timeout_s: float = 20.0) -> re.Match[str]:
        rx = re.compile(pattern)
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while True:
            while self._lines:
                if (m := rx.search(self._lines.pop(0))) is not None:
                    return m
            left = end - loop.time()
            if left <= 0:
                raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n"
                                     + "".join(self.seen)[-3000:])
            await self._read(left)


async def test_mavproxy_param_fetch_set_wp_list_and_mode(tmp_path) -> None:
    exe = shutil.which("mavproxy.py")
    if exe is None:
        pytest.skip("MAVProxy (pip install MAVProxy) not installed")
    mock = MockAutopilot(MockConfig(flavour="arduplane", mission=MISSION))
    async with mock_serving(mock) as port:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, exe, f"--master=udpout:127.0.0.1:{port}", "--no-state",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        con = Console(proc)
        try:
            await con.expect(r"Mode AUTO")
            await con.say("param fetch")  # MAVProxy tries MAVFTP first; the mock NAKs it
            got = await con.expect(r"Received (\d+) parameters")
            assert int(got.group(1)) == len(specs_for("arduplane")) == len(mock.params.values)
            await con.say("param set ROLL_LIMIT_DEG 30")
            await until(lambda: mock.params["ROLL_LIMIT_DEG"] == 30.0)
            await con.say("param show ROLL_LIMIT_DEG")  # MAVProxy's copy, from PARAM_VALUE
            await con.expect(r"ROLL_LIMIT_DEG\s+30\.0")
            await con.say("param show WP_RADIUS")
            await con.expect(r"WP_RADIUS\s+90")
            await con.say("wp list")
            await con.expect(rf"Requesting {len(MISSION)} waypoints")
            for it in mock.items:  # each item as MAVProxy prints it: command frame lat lon alt
                lat, lon = round(it.lat_deg * 1e7) / 1e7, round(it.lon_deg * 1e7) / 1e7
                await con.expect(rf"^{it.command} {it.frame} {lat:.7f}\d* {lon:.7f}\d* "
                                 rf"{it.alt_m:.1f}")
            await con.say("mode GUIDED")
            await con.expect(r"DO_SET_MODE: ACCEPTED")
            await con.expect(r"Mode GUIDED")
            assert mock.mode_name == "GUIDED"
            await con.say("exit")
            assert proc.stdin is not None
            proc.stdin.close()  # its console thread reads stdin until EOF
            rest, _ = await asyncio.wait_for(proc.communicate(), 20)  # drains its output
            con.seen.append(rest.decode(errors="replace"))
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
    out = "".join(con.seen)
    assert "fence breach" not in out  # SYS_STATUS: no fence, none failed


# ---- MAVSDK ---------------------------------------------------------------------------

def _mavsdk():
    """mavsdk >= 4: the MAVSDK C++ library itself ships in the wheel (libcmavsdk), driven
    through ctypes; no separate server process."""
    try:
        import mavsdk.asyncio as sdk
    except ImportError:
        pytest.skip("mavsdk >= 4 (pip install mavsdk) not installed")
    except OSError as exc:  # the bundled library cannot load on this machine
        pytest.skip(f"mavsdk's bundled library does not load: {exc}")
    return sdk


async def _first_fix(tel, timeout_s: float = 10.0):
    async def one():
        async for pos in tel.subscribe_position():
            if math.isfinite(pos.latitude_deg):
                return pos

    return await asyncio.wait_for(one(), timeout_s)


@pytest.mark.parametrize("flavour", ["px4", "arduplane"])
async def test_mavsdk_telemetry_mission_params_and_mode(flavour) -> None:
    sdk = _mavsdk()
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    mock = MockAutopilot(MockConfig(flavour=flavour, mission=MISSION))
    async with mock_serving(mock) as port:
        cfg = sdk.Configuration.create_with_component_type(sdk.ComponentType.GROUND_STATION)
        async with sdk.Mavsdk(cfg) as client:
            await client.add_any_connection(f"udpout://127.0.0.1:{port}")
            system = await client.first_autopilot(timeout_s=10.0)
            assert system is not None
            pos = await _first_fix(TelemetryAsync(system))
            lat, lon, _ = mock.frame.to_geodetic(mock.state.north_m, mock.state.east_m, 0.0)
            # the mock flies on at 25 m/s: within 1 s of its position now
            assert pos.latitude_deg == pytest.approx(lat, abs=25.0 / 111e3)
            assert pos.longitude_deg == pytest.approx(lon, abs=25.0 / 90e3)
            assert pos.relative_altitude_m == pytest.approx(-mock.state.down_m, abs=2.0)
            await _check_params(ParamAsync(system), mock, flavour)
            plan = await asyncio.wait_for(MissionRawAsync(system).download_mission(), 20)
            # PX4 holds no home item: the file's mission less its home (sitl_mock.mission_exec)
            assert [it.seq for it in plan] == list(range(len(mock.items)))
            assert len(mock.items) == len(MISSION) - (flavour == "px4")
            assert [it.x for it in plan] == [round(it.lat_deg * 1e7) for it in mock.items]
            await asyncio.wait_for(ActionAsync(system).return_to_launch(), 10)
            assert mock.mode_name == ("AUTO_RTL" if flavour == "px4" else "RTL")


async def _check_params(param, mock: MockAutopilot, flavour: str) -> None:
    allp = await asyncio.wait_for(param.get_all_params(), 30)
    got = {p.name: p.value for p in allp.float_params} | {p.name: p.value
                                                           for p in allp.int_params}
    assert set(got) == {s.name for s in specs_for(flavour)}
    assert len(got) == len(mock.params.values)
    assert all(got[k] == pytest.approx(v, abs=1e-4) for k, v in mock.params.values.items())
    if flavour == "px4":  # INT32 bytewise, as PX4 sends it and MAVSDK reads it
        await param.set_param_int("COM_OBL_RC_ACT", 3)  # Return
        assert await param.get_param_int("COM_OBL_RC_ACT") == 3
        assert mock.params["COM_OBL_RC_ACT"] == 3.0
        name = "FW_R_LIM"
    else:
        name = "ROLL_LIMIT_DEG"
    await param.set_param_float(name, 40.0)
    assert await param.get_param_float(name) == pytest.approx(40.0)
    assert mock.params[name] == pytest.approx(40.0)
