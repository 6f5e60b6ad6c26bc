"""The shell of ``companion run`` writes a fix's setpoint before anything else of its tick
(live values, notices), and still applies every frame heard before the fix first.

Driven through the shell's own callbacks (``on_datagram`` per UDP datagram, ``on_idle``
after a burst, ``on_timer``), in simulated time, the mock as the autopilot: every write the
shell makes to its link is recorded in order."""

import asyncio

from test_loop import MISSION

from companion.flight.config import DEFAULT_TELEMETRY_HZ
from companion.flight.controller import CompanionConfig, CompanionCore
from companion.mavlink.session import MavlinkSession
from companion.mavlink.wire import M
from companion.shells.runner import StatusLine, _Shell
from sitl_mock.vehicle import MockAutopilot, MockConfig

GPI = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HEARTBEAT = M.MAVLINK_MSG_ID_HEARTBEAT


def msg_ids(data: bytes) -> list[int]:
    """The message ids of the frames of one datagram, parsed by pymavlink."""
    return [m.get_msgId() for m in M.MAVLink(None).parse_buffer(data) or []]


class SimClock:
    speedup = 1.0

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def epoch(self, now_s: float) -> float:
        return now_s


class Recorder:
    """The link: every datagram the shell writes, with the simulated time."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, bytes]] = []

    def send(self, data: bytes) -> None:
        self.sent.append((self.clock.t, data))


class ShellRig:
    def __init__(self, **comp) -> None:
        self.loop = asyncio.get_running_loop()  # the shell's timer is armed on it
        self.clock = SimClock()
        self.mock = MockAutopilot(MockConfig(mission=MISSION, start_east_m=40.0))
        self.session = MavlinkSession()
        self.core = CompanionCore(CompanionConfig(engage=True, **comp), self.session)
        self.shell = _Shell(self.clock, self.session, self.core,  # type: ignore[arg-type]
                            StatusLine(None, False), None, None,  # type: ignore[arg-type]
                            asyncio.Event(), self.loop)
        self.link = Recorder(self.clock)
        self.shell.link = self.link  # type: ignore[assignment]
        self.fed = 0  # link.sent entries already given to the mock

    def step(self, dt_s: float = 0.01, burst=None) -> None:
        """One wake-up: the mock's frames (or ``burst(frames)`` of them) one datagram each,
        then the shell's timer if due; what the shell wrote goes back to the mock."""
        self.clock.t += dt_s
        self.mock.advance(self.clock.t)
        frames = self.mock.outgoing()
        if burst is not None:
            frames = burst(frames)
        for f in frames:
            self.shell.on_datagram(f)
        self.shell.on_idle()
        due = [d for d in (self.session.get_timer(), self.core.get_timer()) if d is not None]
        if self.clock.t >= min(due):  # what the shell's timer would do
            self.shell.on_timer()
        for _, data in self.link.sent[self.fed:]:
            self.mock.receive(data, self.clock.t)
        self.fed = len(self.link.sent)

    def run_until_commanding(self, timeout_s: float = 15.0) -> None:
        while not self.core.commanding:
            assert self.clock.t < timeout_s, "never commanded"
            self.step()

    def close(self) -> None:
        self.shell.cancel()


async def test_a_fixs_setpoint_is_written_before_the_live_values_of_its_tick() -> None:
    """Fixes at 24 Hz, live values at 5 Hz (they go with a fix's tick, test_wakeups): in
    every wake-up that writes both, the fix's setpoint datagram is written first and on its
    own, before the NAMED_VALUE_FLOAT datagram. (The single-frame datagrams here flushed
    the setpoint first before ``on_setpoint`` too: this guards the order, it does not show
    the change.)"""
    hz = dict(DEFAULT_TELEMETRY_HZ)
    hz[GPI] = 24.0
    r = ShellRig(live_values_hz=5.0, telemetry_hz=hz)
    try:
        r.run_until_commanding()
        start = len(r.link.sent)
        for _ in range(300):  # 3 s
            r.step()
        sent = r.link.sent[start:]
        by_time: dict[float, list[list[int]]] = {}
        for t, data in sent:
            by_time.setdefault(t, []).append(msg_ids(data))
        checked = 0
        for writes in by_time.values():
            flat = [i for w in writes for i in w]
            if M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT not in flat:
                continue
            if M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET not in flat:
                continue
            first_sp = next(k for k, w in enumerate(writes)
                            if M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET in w)
            first_nv = next(k for k, w in enumerate(writes)
                            if M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT in w)
            assert first_sp < first_nv, writes
            assert writes[first_sp] == [M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET]
            checked += 1
        # 15 live values in 3 s; on the rig's 10 ms steps about 9 share a fix's wake-up
        assert checked >= 7
        assert r.core.counters.setpoints_refused == 0
    finally:
        r.close()


class HoldHeartbeat:
    """A burst filter: from the first HEARTBEAT on, hold it back until a tick that has a
    fix, then that burst is the HEARTBEAT and the fix only (``got``), in this order."""

    def __init__(self) -> None:
        self.held: bytes | None = None
        self.got: list[bytes] = []

    def __call__(self, frames: list[bytes]) -> list[bytes]:
        if self.got:
            return frames
        if self.held is None:
            self.held = next((f for f in frames if msg_ids(f) == [HEARTBEAT]), None)
            if self.held is None:
                return frames
        fix = next((f for f in frames if msg_ids(f) == [GPI]), None)
        if fix is None:
            return [f for f in frames if msg_ids(f) != [HEARTBEAT]]
        self.got = [self.held, fix]
        return self.got


async def test_a_mode_change_heard_before_a_fix_in_one_burst_is_applied_first() -> None:
    """The pilot picks LOITER; the HEARTBEAT saying so and a fresh fix arrive in one burst
    (two datagrams; then one datagram holding both). No setpoint is written from that fix,
    none is counted as commanded, and the fix's trace row is not commanding."""
    for joined in (False, True):
        r = ShellRig()
        try:
            r.run_until_commanding()
            for _ in range(50):
                r.step()
            assert r.core.commanding
            r.mock.set_mode(r.mock._mode_from_name("LOITER"), r.clock.t)
            hold = HoldHeartbeat()
            burst = (lambda fs, h=hold: [b"".join(h(fs))]) if joined else hold
            for _ in range(200):  # until the burst of the heartbeat and a fix
                start = len(r.link.sent)
                rows = len(r.core.trace.columns()["t_s"])
                sent_before = r.core.counters.setpoints_sent
                r.step(burst=burst)
                if hold.got:
                    break
            assert [msg_ids(f) for f in hold.got] == [[HEARTBEAT], [GPI]]
            assert not r.core.commanding and not r.core.guided
            written = [i for _, d in r.link.sent[start:] for i in msg_ids(d)]
            assert M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET not in written
            assert r.core.counters.setpoints_sent == sent_before
            cols = r.core.trace.columns()
            assert len(cols["t_s"]) == rows + 1  # the fix was taken
            assert cols["commanding"][-1] == 0.0 and cols["guided"][-1] == 0.0
        finally:
            r.close()
