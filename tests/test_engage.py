"""The engage policy against the mock, from the ground up (issue 9): never on the ground, only
after the take-off, never again after a pilot took over (also across a restart), pending mode
requests end when the pilot changes mode, takeover seen within 200 ms."""

import pytest
from harness import Loop
from test_ground import TAKEOFF_MISSION, arm
from test_loop import MISSION, engaged_loop, pilot_selects

from companion.flight.controller import CompanionConfig
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockConfig


def mode_requests(loop: Loop) -> list[float]:
    """Times the companion sent DO_SET_MODE, read off its own frames."""
    return [t for t, n in loop.notices if n.startswith("asking for")]


def watch_setpoints(loop: Loop) -> list[tuple[float, float, bool]]:
    """(time, the mock's height above home, on the ground) for every setpoint that reaches
    the mock."""
    seen: list[tuple[float, float, bool]] = []

    def to_mock(b: bytes) -> bool:
        if b[0] == 0xFD and int.from_bytes(b[7:10], "little") == 82:
            g = loop.mock.ground
            seen.append((loop.t, -loop.mock.state.down_m, g is not None and not g.flying))
        return True

    loop.to_mock = to_mock
    return seen


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_started_before_arming_it_engages_only_after_the_take_off(flavour) -> None:
    # issue 9: ArduPlane GUIDED asked for 0.7 s after arming on the runway, PX4 OFFBOARD 2.7 s
    # after arming during the take-off (old code: both)
    loop = Loop(MockConfig(flavour=flavour, mission=TAKEOFF_MISSION, on_ground=True,
                           armed=False), CompanionConfig(engage=True))
    sp = watch_setpoints(loop)
    loop.run(10.0)
    assert loop.core.mission is not None and loop.core.stop_reason == "disarmed"
    t_arm = loop.t
    arm(loop.mock, loop.t)
    loop.run(5.0)  # on the roll
    assert loop.core.stop_reason.startswith("not airborne")
    assert loop.run_until(lambda: loop.mock.ground.flying, 60.0)
    t_flying = loop.t
    assert loop.run_until(lambda: loop.core.commanding, 30.0)
    asks = [t for t in mode_requests(loop) if t > t_arm]
    assert asks and asks[0] >= t_flying - 0.1  # never on the runway or in the climb
    assert sp and not any(on_ground for _, _, on_ground in sp)
    assert min(h for _, h, _ in sp) >= 30.0 - 1.0  # the engage height, one fix of climb
    loop.run(20.0)
    assert loop.core.counters.setpoints_outside_guided == 0 and loop.mock.in_guided


def test_arduplane_takeoff_mode_then_engages_after_the_climb() -> None:
    # issue 9: after the pilot selected TAKEOFF the companion never asked again (old code)
    loop = Loop(MockConfig(mission=TAKEOFF_MISSION, on_ground=True, armed=False),
                CompanionConfig(engage=True))
    loop.run(5.0)
    pilot_selects(loop, "TAKEOFF")
    arm(loop.mock, loop.t)
    assert loop.run_until(lambda: loop.core.commanding, 120.0)
    assert loop.mock.ground.flying and loop.mock.in_guided
    assert loop.core.counters.setpoints_outside_guided == 0


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_pilot_takeover_is_seen_within_200_ms_and_latched(flavour) -> None:
    loop = engaged_loop(flavour)
    loop.run(3.0)
    t_change = loop.t
    pilot_selects(loop, "LOITER")
    loop.run(3.0)
    late = [t for t in loop.sent_setpoint_times if t > t_change + 0.2]
    # old code: up to 1 s (1 Hz HEARTBEAT); PX4 goes on receiving the stream that lets the
    # pilot select OFFBOARD again, which it ignores in LOITER
    assert (late == [] or flavour == "px4") and loop.core.pilot_has_control
    assert not loop.core.commanding
    loop.run(10.0)
    assert not loop.mock.in_guided and mode_requests(loop)[-1] < t_change
    # the pilot hands back by selecting the guided mode
    pilot_selects(loop, "GUIDED")
    assert loop.run_until(lambda: loop.core.commanding, 2.0)
    assert not loop.core.pilot_has_control


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_a_restarted_process_does_not_take_the_vehicle_after_a_takeover(flavour) -> None:
    loop = engaged_loop(flavour)
    loop.run(2.0)
    pilot_selects(loop, "LOITER")
    loop.run(1.0)
    assert loop.core.pilot_has_control
    # the shell restarts the process with the persisted latch (companion/shells/takeover.py)
    again = Loop(MockConfig(flavour=flavour, mission=MISSION, start_east_m=40.0),
                 CompanionConfig(engage=True, pilot_has_control=True))
    again.mock = loop.mock  # the same vehicle, still in the pilot's LOITER
    again.t = loop.t
    applied = loop.mock.stats.setpoints_applied
    modes = []
    again.to_mock = lambda b: modes.append(loop.mock.mode_name) or True
    again.run(10.0)
    assert mode_requests(again) == [] and set(modes) == {"LOITER" if flavour == "arduplane"
                                                         else "AUTO_LOITER"}
    assert loop.mock.stats.setpoints_applied == applied
    assert flavour == "px4" or again.core.counters.setpoints_sent == 0


def test_a_retried_mode_request_does_not_survive_the_pilots_mode_change() -> None:
    # issue 9: acks lost, GUIDED seen at 1.01 s, the pilot selects LOITER at 1.5 s, the retry put
    # the aircraft back in GUIDED at 2.05 s (old code)
    loop = Loop(MockConfig(mission=MISSION, start_east_m=40.0), CompanionConfig(engage=True))

    def no_acks(b: bytes) -> bool:
        return not (b[0] == 0xFD and int.from_bytes(b[7:10], "little") == 77
                    and int.from_bytes(b[10:12], "little") == M.MAV_CMD_DO_SET_MODE)

    loop.to_companion = no_acks
    assert loop.run_until(lambda: loop.mock.in_guided, 10.0)
    loop.run(0.3)  # never acked: the old code went on retrying
    pilot_selects(loop, "LOITER")
    loop.run(5.0)
    assert loop.mock.mode_name == "LOITER" and not loop.core.commanding
    assert not loop.session.command_pending(M.MAV_CMD_DO_SET_MODE)


async def test_the_takeover_latch_survives_a_restart_of_the_process(tmp_path) -> None:
    """Over UDP through the shell, one mock, three companion processes in turn: run 1 engages
    and the pilot takes over; run 2 (a restart) never asks for GUIDED; run 3 with --handback
    engages again. Old code: run 2 took the vehicle within 3 s (issue 9)."""
    import asyncio
    from dataclasses import replace

    from companion.shells.runconfig import load_run_config
    from companion.shells.runner import run_companion
    from companion.shells.takeover import read_pilot_has_control
    from companion.shells.transport import Endpoint
    from sitl_mock.server import serve
    from sitl_mock.vehicle import MockAutopilot

    SPEEDUP = 5.0  # noqa: N806  (x10 went stale on a loaded 2-core machine)
    state = tmp_path / "pilot.json"
    mock = MockAutopilot(MockConfig(mission=MISSION, start_east_m=30.0))
    stop, ready, bound = asyncio.Event(), asyncio.Event(), []
    # the mock listens on a port the OS picks; each companion process connects to it
    server = asyncio.create_task(serve(mock, [Endpoint("udpin", "127.0.0.1", 0)],
                                       SPEEDUP, stop=stop, ready=ready, bound=bound))
    await asyncio.wait_for(ready.wait(), 5)
    port = bound[0]

    async def pilot_takes_over() -> None:
        while mock.stats.setpoints_applied < 50:  # the companion flies
            await asyncio.sleep(0.01)
        mock.set_mode(mock._mode_from_name("LOITER"), mock.state.t_s)

    async def flight(n: int, **ov):
        cfg = load_run_config(None, {"connect": f"udpout:127.0.0.1:{port}", "engage": True,
                                     "tlog": str(tmp_path / f"{n}.tlog"), **ov})
        cfg = replace(cfg, state_file=str(state))
        return await asyncio.wait_for(run_companion(cfg, speedup=SPEEDUP, duration_s=15.0,
                                                    quiet=True), 60)

    try:
        pilot = asyncio.ensure_future(pilot_takes_over())
        first = await flight(1)
        await pilot
        assert first.core.counters.engagements >= 1 and first.core.pilot_has_control
        assert read_pilot_has_control(state) == (True, None)
        second = await flight(2)
        assert second.core.counters.fixes > 100  # it heard the vehicle all along
        assert second.core.counters.engagements == 0 and mock.mode_name == "LOITER"
        # the latch held it back, and it asked for nothing: no mode command and no setpoint
        # in its own tlog (its final stop_reason is only the last instant's: a fix late by
        # stale_after_s / SPEEDUP of wall time at the end, in mutmut's instrumented run,
        # made it "telemetry stale")
        assert second.core.pilot_has_control
        assert read_pilot_has_control(state) == (True, None)
        asks = {"SET_MODE", f"COMMAND_LONG:{M.MAV_CMD_DO_SET_MODE}", "SET_ATTITUDE_TARGET"}
        assert not sent_by_us(tmp_path / "2.tlog") & asks
        assert sent_by_us(tmp_path / "1.tlog") >= asks - {"SET_MODE"}  # the check can fail
        third = await flight(3, handback=True)
        assert third.core.counters.engagements >= 1 and mock.in_guided
        assert read_pilot_has_control(state) == (False, None)
    finally:
        stop.set()
        await asyncio.wait_for(server, 5)


def sent_by_us(tlog) -> set[str]:
    """The message types a companion's tlog holds from the companion itself (not from the
    autopilot, sysid 1 compid 1), read with pymavlink's reader; a command with its number."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (m := log.recv_match()) is not None:
        if (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
            kinds.add(m.get_type() + (f":{m.command}" if hasattr(m, "command") else ""))
    return kinds


def other_controller_frames(t: float) -> list[bytes]:
    """Setpoints from another companion (sysid 1, compid 192) to the autopilot, as a router
    shows them to everyone on the link."""
    from companion.mavlink import wire as w
    from companion.mavlink.session import MavlinkSession, SessionConfig

    other = MavlinkSession(SessionConfig(own_sysid=1, own_compid=192))
    other.send(w.set_attitude_target(t, 1, 1, 198, 0.1, 0.0, 0.0, 0.5))
    return other.outgoing()


def test_another_controller_seen_stops_commanding_and_blocks_engaging() -> None:
    # issue 9: two companions on one autopilot both engaged and streamed (old code: no notice)
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    for f in other_controller_frames(loop.t):
        loop.core.handle(loop.session.receive(f, loop.t), loop.t)
    loop.run(0.2)
    assert not loop.core.commanding
    assert loop.core.stop_reason == "another controller is commanding the autopilot"
    assert any("another controller" in n for _, n in loop.notices)
    # a fresh companion does not ask for GUIDED while the other one is active
    fresh = Loop(MockConfig(mission=MISSION, start_east_m=40.0), CompanionConfig(engage=True))
    while fresh.core.flavour is None:  # the target is known from its first heartbeat
        fresh.run(0.01)
    for _ in range(20):  # the other controller streams at 5 Hz for 4 s
        for f in other_controller_frames(fresh.t):
            fresh.core.handle(fresh.session.receive(f, fresh.t), fresh.t)
        fresh.run(0.2)
    assert mode_requests(fresh) == [] and not fresh.mock.in_guided
