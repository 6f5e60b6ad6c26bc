"""Link behaviour that matters to the aircraft, companion against the mock in simulated time."""

import pytest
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
    # 25 Hz telemetry the setpoints and the live values (5 Hz) ride on the fixes (90b4922);
    # the deadlines that come due are the session's heartbeat (1 Hz) and a rare core timer,
    # never a fixed fast tick (the old shells woke every 10 ms: 200 times in these 2 s)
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
    assert 2 <= fired <= 2 * 3  # two heartbeats at least; measured 3 (2 heartbeats, 1 core)


def _stall_then_backlog(loop, stall_s: float) -> list[tuple[float, int, int, int, int]]:
    """The link to the companion stalls for stall_s (the radio keeps every frame), then the
    backlog arrives at once, frame by frame, each handled as a shell would (events, tick,
    the bytes out to the mock). Per GLOBAL_POSITION_INT of the backlog: (its age by the
    mock's stamp, s; setpoints sent after it; fixes believed after it; SET_MODEs sent after
    it; trace rows added after it)."""
    held: list[bytes] = []
    loop.to_companion = lambda f: held.append(f) and False
    loop.run(stall_s)
    loop.to_companion = lambda f: True
    out = []
    for f in held:
        (msg,) = M.MAVLink(None).parse_buffer(f)
        fixes, rows = loop.core.counters.fixes, len(loop.core.trace)
        loop.core.handle(loop.session.receive(f, loop.t), loop.t)
        loop.core.tick(loop.t)
        sent = loop.session.outgoing()
        for g in sent:
            loop.mock.receive(g, loop.t)
        n_sp = sum(msg_type(g) == "SET_ATTITUDE_TARGET" for g in sent)
        n_mode = sum(is_set_mode(g) for g in sent)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            out.append((loop.t - msg.time_boot_ms * 1e-3, n_sp, loop.core.counters.fixes - fixes,
                        n_mode, len(loop.core.trace) - rows))
        loop.notices += [(loop.t, n) for n in loop.core.take_notices()]
    return out


def test_a_fix_1_5_s_late_after_a_stall_is_never_steered_on() -> None:
    # old code (freshness by arrival): the first fix of the backlog, stamped 1.5 s before it
    # arrived, made the companion command again at once, with a setpoint built from it
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    n_before = len(loop.notices)
    backlog = _stall_then_backlog(loop, 1.5)
    limit = loop.session.config.max_age_s
    stale = [b for b in backlog if b[0] > limit + 0.01]
    assert max(b[0] for b in backlog) == pytest.approx(1.5, abs=0.05)  # the 1.5 s-late fix
    assert len(stale) >= 20  # 25 Hz: about (1.5 - 0.5) * 25 of them
    assert all(b[1] == 0 and b[2] == 0 and b[4] == 0 for b in stale), \
        "a setpoint (or the tracker) used a stale fix"
    assert all(b[3] == 0 for b in backlog)  # no mode asked for: the autopilot's mode stays
    assert loop.mock.mode_name == "GUIDED" and loop.session.stats.reboots == 0
    assert loop.session.stats.stale >= len(stale)
    said = [n for _, n in loop.notices[n_before:] if "by the autopilot's clock" in n]
    assert len(said) == 1  # once per run, not per message
    # the on-time fixes at the end of the backlog and after it: commanding again
    on_time = [b for b in backlog if b[0] <= limit - 0.01]
    assert on_time and all(b[2] == 1 for b in on_time)
    loop.run(1.0)
    assert loop.core.commanding


def test_a_stall_and_backlog_leave_the_pilots_control_untouched() -> None:
    # the pilot took the vehicle (LOITER): a 3.5 s stall (link lost) and its backlog, which
    # old code read as an autopilot reboot (3.5 s late > late_s), change nothing
    loop = engaged_loop("arduplane")
    loop.mock.set_mode(ARDUPLANE.fallback_mode("LOITER"), loop.t)
    assert loop.run_until(lambda: loop.core.pilot_has_control, 3.0)
    backlog = _stall_then_backlog(loop, 3.5)
    assert all(b[1] == 0 and b[3] == 0 for b in backlog)
    assert loop.session.stats.reboots == 0 and loop.session.stats.stale > 50
    set_modes: list[float] = []
    loop.to_mock = lambda f: not (is_set_mode(f) and set_modes.append(loop.t))
    loop.run(3.0)
    assert set_modes == [] and loop.mock.mode_name == "LOITER"
    assert loop.core.pilot_has_control and not loop.core.commanding
    assert [t for t in loop.sent_setpoint_times if t > loop.t - 3.0] == []
