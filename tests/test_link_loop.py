"""Link behaviour that matters to the aircraft, companion against the mock in simulated time."""

from harness import Loop
from test_loop import MISSION, engaged_loop

from companion.flight.controller import CompanionConfig
from companion.mavlink import wire
from companion.mavlink.autopilots import ARDUPLANE
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockConfig


def msg_type(frame: bytes) -> str:
    m = M.MAVLink(None).parse_buffer(frame)
    return m[0].get_type() if m else "?"


def is_set_mode(frame: bytes) -> bool:
    m = M.MAVLink(None).parse_buffer(frame)
    return bool(m) and m[0].get_type() == "COMMAND_LONG" and m[0].command == 176


def test_a_lost_ack_retry_never_undoes_the_pilots_mode_change() -> None:
    # old code: acks lost, the companion saw GUIDED, the pilot chose LOITER, and the retry of
    # DO_SET_MODE put the aircraft back in GUIDED a second later
    loop = Loop(MockConfig(mission=MISSION, start_east_m=40.0), CompanionConfig(engage=True))
    loop.to_companion = lambda f: msg_type(f) != "COMMAND_ACK"
    assert loop.run_until(lambda: loop.core.guided, 10.0)
    loop.run(0.5)
    loop.mock.set_mode(ARDUPLANE.fallback_mode("LOITER"), loop.t)  # the pilot
    t_pilot = loop.t
    modes: list[str] = []
    set_modes: list[float] = []

    def to_mock(f: bytes) -> bool:
        if is_set_mode(f):
            set_modes.append(loop.t)
        return True

    loop.to_mock = to_mock
    for _ in range(60):
        loop.run(0.1)
        modes.append(loop.mock.mode_name)
    assert set(modes) == {"LOITER"}, "the aircraft was taken back from the pilot"
    assert set_modes == []
    # setpoints stop on the first heartbeat that shows LOITER (1 Hz)
    assert [t for t in loop.sent_setpoint_times if t > t_pilot + 1.0 + 0.02] == []
    assert not loop.core.commanding


def test_one_fix_9_s_ahead_does_not_silence_the_companion() -> None:
    # old code: every real fix after it was discarded as "older" for 9 s
    loop = engaged_loop("arduplane")
    n0 = len(loop.sent_setpoint_times)
    fix = wire.global_position_int(loop.t + 9.0, loop.mock.cfg.lat_deg, loop.mock.cfg.lon_deg,
                                   684.0, 100.0, 25.0, 0.0, 0.0, 0.0)
    loop.core.handle(loop.session.receive(fix.pack(M.MAVLink(None, 1, 1)), loop.t), loop.t)
    loop.run(3.0)
    assert len(loop.sent_setpoint_times) - n0 >= 70  # 25 Hz, barely interrupted
    assert loop.core.commanding and loop.session.stats.clock_jumps == 2
    assert loop.session.stats.reboots == 0




def test_timers_are_always_in_the_future_and_sparse_while_commanding() -> None:
    # issue 11: the shells sleep until a datagram or the earliest deadline. Commanding at
    # 25 Hz telemetry the setpoints ride on the fixes; the deadlines that come due are the
    # live values (5 Hz) and the session's heartbeat (1 Hz), never a fixed fast tick (the old
    # shells woke every 10 ms: 200 times in these 2 s)
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    fired, due = 0, None
    for _ in range(200):  # 2 s in 10 ms steps
        loop.run(loop.dt)
        if due is not None and loop.t >= due:
            fired += 1
        t_core, t_session = loop.core.get_timer(), loop.session.get_timer()
        assert t_core is not None and t_core > loop.t and t_session > loop.t
        due = min(t_core, t_session)
    assert loop.core.commanding
    assert 2 * (5 + 1) <= fired <= 2 * 2 * (5 + 1)  # measured 13
