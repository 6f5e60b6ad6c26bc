"""How often the companion must wake: what the flight logic's timer asks for (get_timer)
between the frames that wake the shell anyway."""

import pytest
from test_flight_mut_core import Rig


def _live_times(r: Rig, after_s: float) -> list[float]:
    return [t for t, m in r.msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "YS_M"
            and t > after_s]


def test_live_values_go_with_the_fixes_ticks_when_fixes_come_often() -> None:
    """Fixes at 24 Hz (every 41.7 ms, within 1.25 setpoint periods of 40 ms): the live values
    (5 Hz) need no wake-up of their own: each goes out at a fix's instant, at most one fix
    interval after it fell due, and their rate is kept."""
    r = Rig(live_values_hz=5.0, stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.run_timed(4.0, fix_hz=24.0)
    fixes = {float(t) for t in r.core.trace.columns()["t_s"]}
    ys = _live_times(r, t0)
    assert len(ys) >= 19
    assert set(ys) <= fixes  # no instant of their own: the shell woke for the fix anyway
    gaps = [b - a for a, b in zip(ys, ys[1:], strict=False)]
    assert (ys[-1] - ys[0]) / (len(ys) - 1) == pytest.approx(0.2, abs=1.0 / 24 / len(gaps))
    assert min(gaps) >= 0.2 - 1.0 / 24 - 1e-9 and max(gaps) <= 0.2 + 1.0 / 24 + 1e-9


def test_live_values_keep_their_own_instants_when_fixes_are_slow() -> None:
    """Fixes at 10 Hz (100 ms, more than 1.25 setpoint periods): the timer still asks for the
    live values' own instants, every 0.2 s to the microsecond (after the first: start flies
    with fixes at 25 Hz, and the value due then went with the next tick)."""
    r = Rig(live_values_hz=5.0, stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.run_timed(3.0, fix_hz=10.0)
    ys = _live_times(r, t0)[1:]
    gaps = [b - a for a, b in zip(ys, ys[1:], strict=False)]
    assert len(ys) >= 14 and max(gaps) == pytest.approx(0.2, abs=1e-6)
    assert min(gaps) == pytest.approx(0.2, abs=1e-6)


def _fixes_at(times_s: list[float], live_values_hz: float = 25.0) -> Rig:
    """Commanding from the first fix (ArduPlane, guided), a fix and a tick at each instant."""
    r = Rig(live_values_hz=live_values_hz, stale_after_s=1.0)
    r.heartbeat()
    r.vfr()
    for t in times_s:
        r.t = t
        r.fix(v_n=r.v_n, v_d=r.v_d)
        r.core.handle(r.session.handle_timer(r.t), r.t)
        r.core.tick(r.t)
        r.collect()
    assert r.core.commanding
    return r


@pytest.mark.parametrize("times_s, live_hz, often", [
    ([0.0], 25.0, False),  # one fix: no interval yet
    ([0.0, 0.03], 25.0, True),  # 30 ms: within 1.25 setpoint periods (50 ms at 25 Hz)
    ([0.0, 0.05], 10.0, True),  # exactly 1.25 periods: still often
    ([0.0, 0.07], 10.0, False),  # 70 ms: slower (within 2.25 periods, 90 ms)
    ([0.0, 0.03, 0.09], 10.0, False),  # the last two count: 60 ms, the one before quick
])
def test_the_live_values_timer_only_when_fixes_are_slower_than_1_25_periods(
        times_s, live_hz, often) -> None:
    r = _fixes_at(times_s, live_hz)
    gap_fill_s = times_s[-1] + 1.25 * 0.04 + 1e-6  # the setpoint that fills a gap
    if len(times_s) == 1:  # the live value went with this tick, the next after the gap fill
        assert r.core.get_timer() == pytest.approx(gap_fill_s, abs=1e-9)
        return
    live_s = r.core.live.next_s
    assert times_s[-1] < live_s < gap_fill_s  # the case tells the two apart
    assert r.core.get_timer() == pytest.approx(gap_fill_s if often else live_s, abs=1e-9)
