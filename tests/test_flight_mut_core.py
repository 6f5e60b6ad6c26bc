"""The flight logic's core (CompanionCore) through MAVLink frames packed by pymavlink into a
real sans-IO session, in milliseconds per test: the second fast stage of the mutation group
``flight`` (bench/mutation.py), after the parts' own tests in tests/test_flight_mut.py.
Expected values come from the config, the documented constants and the protocol."""

from __future__ import annotations

import math

import pytest
from test_flight_mut import (
    EAST_M,
    HOME_LL,
    LEG,
    roll_pitch_yaw,
    sent,
)
from test_missions import F, wp

from companion.core.guidance import BankLimits
from companion.core.hold import PiGains, PiState, pi_hold
from companion.core.path import Line as Leg
from companion.core.path import Mission, Orbit
from companion.flight.airborne import GroundReason
from companion.flight.autopilot_params import (
    param_names,
)
from companion.flight.config import (
    DEFAULT_TELEMETRY_HZ,
    CompanionConfig,
    FailsafeConfig,
)
from companion.flight.controller import CompanionCore
from companion.flight.shaping import Shaper
from companion.flight.states import EngageState
from companion.flight.tracking import WIND_TAU_S
from companion.mavlink.autopilots import (
    ARDUPLANE,
    ARDUPLANE_AUTO,
    ARDUPLANE_GUIDED,
    ARDUPLANE_LOITER,
    ARDUPLANE_RTL,
    PX4,
)
from companion.mavlink.session import (
    AutopilotRebooted,
    CancelReason,
    CommandCancelled,
    CommandTimedOut,
    LinkLost,
    LinkRestored,
    MavlinkSession,
    MissionDownloaded,
    MissionDownloadFailed,
    OtherControllerGone,
    SessionConfig,
    StatusText,
)
from companion.mavlink.signing import key_from_passphrase
from companion.mavlink.wire import (
    M,
    MissionItem,
)

PX4_OFFBOARD = 6 << 16


PX4_POSCTL = 3 << 16


class Rig:
    """A CompanionCore on a real MavlinkSession, fed the frames an autopilot (sysid 1,
    compid 1) sends, packed by pymavlink; everything the companion sends is decoded back."""

    def __init__(self, flavour: str = "arduplane", session_cfg: SessionConfig | None = None,
                 **cfg) -> None:
        cfg.setdefault("path_source", "items")
        cfg.setdefault("mission_items", LEG)
        cfg.setdefault("read_autopilot_params", False)
        cfg.setdefault("live_values_hz", 0.0)
        self.px4 = flavour == "px4"
        self.autopilot = M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.guided_mode = PX4_OFFBOARD if self.px4 else ARDUPLANE_GUIDED
        self.other_mode = PX4_POSCTL if self.px4 else ARDUPLANE_LOITER
        self.session = MavlinkSession(session_cfg)
        self.core = CompanionCore(CompanionConfig(**cfg), self.session)
        self.mav = M.MAVLink(None, 1, 1)
        self.t = 0.0
        self.n_m = 0.0
        self.msgs: list[tuple[float, object]] = []  # (time, decoded message sent)
        self.notices: list[tuple[float, str]] = []
        self.mode = self.guided_mode
        self.armed = True
        self.rel_alt_m = 100.0
        self.airspeed_m_s = 22.0
        self.east_m = EAST_M
        self.v_n = 20.0  # the ground velocity reported (north, down), m/s
        self.v_d = 0.0

    def feed(self, msg) -> None:
        self.core.handle(self.session.receive(msg.pack(self.mav), self.t), self.t)
        self.collect()

    def collect(self) -> None:
        mav = M.MAVLink(None)
        for f in self.session.outgoing():
            for m in mav.parse_buffer(f) or []:
                self.msgs.append((self.t, m))
        self.notices += [(self.t, n) for n in self.core.take_notices()]

    def heartbeat(self, mode: int | None = None, armed: bool | None = None) -> None:
        self.mode = self.mode if mode is None else mode
        self.armed = self.armed if armed is None else armed
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.feed(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, self.autopilot, base,
                                              self.mode, M.MAV_STATE_ACTIVE, 3))

    def fix(self, n_m: float | None = None, east_m: float | None = None, v_n: float = 20.0,
            v_e: float = 0.0, v_d: float = 0.0) -> None:
        n = self.n_m if n_m is None else n_m
        e = self.east_m if east_m is None else east_m
        lat, lon, _ = F.to_geodetic(n, e, 0)
        self.feed(M.MAVLink_global_position_int_message(
            int(self.t * 1000), round(lat * 1e7), round(lon * 1e7), int(self.rel_alt_m * 1000),
            int(self.rel_alt_m * 1000), int(v_n * 100), int(v_e * 100), int(v_d * 100), 65535))

    def vfr(self) -> None:
        self.feed(M.MAVLink_vfr_hud_message(self.airspeed_m_s, 20.0, 0, 50, self.rel_alt_m, 0))

    def tick(self) -> None:
        self.core.handle(self.session.poll(self.t), self.t)
        self.core.tick(self.t)
        self.collect()

    def fly(self, seconds: float, fixes: bool = True, hb: bool = True,
            fix_hz: float = 25.0) -> None:
        """Time on in 10 ms ticks: a HEARTBEAT each second, fixes at fix_hz (north at
        20 m/s), as an autopilot streams them."""
        end = self.t + seconds
        k = 0
        while self.t < end - 1e-9:
            self.t = round(self.t + 0.01, 6)
            k += 1
            self.n_m += 20.0 * 0.01
            if hb and k % 100 == 1:
                self.heartbeat()
            if fixes and k % round(100 / fix_hz) == 0:
                self.fix(v_n=self.v_n, v_d=self.v_d)
            self.tick()

    def run_timed(self, seconds: float, fix_hz: float = 0.0) -> None:
        """As the shell runs it: wake only for a frame (fixes at fix_hz, 0: none; a HEARTBEAT
        each second) or at the instants the core and the session ask for (get_timer)."""
        end = self.t + seconds
        next_fix = self.t + 1.0 / fix_hz if fix_hz > 0 else math.inf
        next_hb = self.t + 1.0
        while True:
            due = [next_fix, next_hb, self.session.get_timer(), self.core.get_timer()]
            t = min(d for d in due if d is not None)
            assert t >= self.t - 1e-9  # a timer never asks for the past
            if t > end:
                break
            self.t = t
            self.n_m = 20.0 * self.t
            if t == next_fix:
                self.fix(v_n=self.v_n, v_d=self.v_d)
                next_fix += 1.0 / fix_hz
            if t == next_hb:
                self.heartbeat()
                next_hb += 1.0
            self.core.handle(self.session.handle_timer(self.t), self.t)
            self.core.tick(self.t)
            self.collect()
        self.t = end

    def start(self) -> None:
        self.heartbeat()
        self.vfr()
        self.fly(0.2)

    def sent(self, kind: str, after_s: float = -1.0) -> list:
        return [m for t, m in self.msgs if m.get_type() == kind and t > after_s]

    def setpoint_times(self, after_s: float = -1.0) -> list[float]:
        return [t for t, m in self.msgs if m.get_type() == "SET_ATTITUDE_TARGET" and t > after_s]

    def said(self, after_s: float = -1.0) -> list[str]:
        return [n for t, n in self.notices if t >= after_s]

    def gcs_texts(self) -> list[str]:
        return [m.text for m in self.sent("STATUSTEXT")]

    def mode_asks(self, after_s: float = -1.0) -> list[float]:
        return [m.param2 for m in self.sent("COMMAND_LONG", after_s)
                if m.command == M.MAV_CMD_DO_SET_MODE]


def test_core_commands_in_guided_with_the_guidance_bank_at_the_stream_rate() -> None:
    r = Rig()
    assert r.core.stop_reason == "waiting for the autopilot"
    assert not r.core.commanding and r.core.get_timer() == 0.0
    r.start()
    assert r.core.commanding and r.core.stop_reason == ""
    assert r.said()[:4] == ["autopilot arduplane sysid 1 compid 1",
                            "mission file: 3 items, 1 segments", "mode GUIDED",
                            "commanding: GUIDED, armed, leg 0"]
    assert "companion: commanding: GUIDED, armed, leg 0" in r.gcs_texts()
    assert "companion: mode GUIDED" not in r.gcs_texts()  # the shell's only
    assert not any(t.startswith("companion: autopilot ") for t in r.gcs_texts())
    assert r.core.counters.engagements == 1
    t0 = r.t
    r.fly(2.0)
    sps = r.sent("SET_ATTITUDE_TARGET", t0)
    # one per fix at 25 Hz (fixes at the setpoint rate: none from the timer)
    assert len(sps) == 50
    res = r.core.result
    # + right; the fix's 1e-7 deg puts it 1.6 mm off
    assert res is not None and res.error.ys_m == pytest.approx(EAST_M, abs=0.01)
    assert r.core.leg == 0 and r.core.mission is r.core.paths.mission
    roll, _, _ = roll_pitch_yaw(sps[-1].q)
    assert roll == pytest.approx(res.bank_cmd_rad, abs=1e-6)
    assert roll < 0.0  # east of a leg north: bank left, towards it
    assert all(m.type_mask == ARDUPLANE.type_mask for m in sps)
    c = r.core.counters
    assert c.setpoints_sent == len(r.sent("SET_ATTITUDE_TARGET"))
    assert c.setpoints_outside_guided == 0 and c.prestream_setpoints == 0
    assert c.fixes == len(r.core.trace) and c.rejected_fixes == 0
    assert c.commanded_s == pytest.approx(r.t - 0.01 * round(
        min(t for t, n in r.notices if n.startswith("commanding")) / 0.01), abs=0.011)
    line = r.core.status_line(r.t)
    assert line.startswith("GUIDED     leg 0  ys ")
    assert line.endswith("fix 25.0 Hz sp 25.0 Hz | FLYING")
    assert f"bank {math.degrees(res.bank_cmd_rad):+5.1f} deg" in line
    assert f"ys {res.error.ys_m:+7.2f} m" in line


def test_core_timer_fills_gaps_when_fixes_come_slower_than_the_setpoint_rate() -> None:
    r = Rig(stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.fly(2.0, fix_hz=10.0)
    times = r.setpoint_times(t0)
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    # fixes every 0.1 s send at once; the timer fills in after 1.25 periods (0.05 s)
    assert max(gaps) <= 0.05 + 0.011 and len(times) >= 2.0 / 0.06
    assert r.core.get_timer() is not None and r.core.get_timer() > r.t


def test_core_stops_at_once_on_each_reason_and_says_why() -> None:
    r = Rig()
    r.start()
    r.fly(0.5)
    t = r.t
    r.heartbeat(armed=False)
    assert not r.core.commanding and r.core.stop_reason == "disarmed"
    assert r.said(t - 1e-9)[-1] == "stopped commanding: disarmed"
    r.fly(0.5)
    assert r.setpoint_times(t) == []
    r.heartbeat(armed=True)
    assert r.core.commanding and r.core.counters.engagements == 2
    t = r.t
    r.heartbeat(mode=ARDUPLANE_LOITER)
    assert r.core.stop_reason == "not in guided mode (LOITER)"
    assert "stopped commanding: not in guided mode (LOITER)" in r.said(t - 1e-9)
    r.fly(1.0)
    assert r.setpoint_times(t) == [] and r.mode_asks() == []  # engage = false
    assert r.core.status_line(r.t).endswith("| idle: not in guided mode (LOITER)")


def test_core_never_starts_on_the_ground_and_touchdown_stops() -> None:
    r = Rig()
    r.rel_alt_m = 5.0  # below the 30 m engage height
    r.start()
    r.fly(1.0)
    assert not r.core.commanding and r.setpoint_times() == []
    assert r.core.stop_reason == "not airborne: below the engage height"
    r.rel_alt_m = 100.0
    r.fly(0.1)
    assert r.core.commanding
    # commanding: a lower height does not stop (a descent), the landed state does
    r.rel_alt_m = 5.0
    r.fly(0.2)
    assert r.core.commanding
    t = r.t
    r.feed(M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_ON_GROUND))
    assert not r.core.commanding
    r.tick()
    assert r.core.stop_reason == "not airborne: on the ground (landed state)"
    r.fly(0.5)
    assert r.setpoint_times(t) == []


def test_core_stale_telemetry_stops_and_fresh_resumes() -> None:
    r = Rig(stale_after_s=0.5)
    r.start()
    r.fly(1.0)
    t = r.t
    r.fly(1.0, fixes=False)
    assert not r.core.commanding and r.core.stop_reason == "telemetry stale"
    late = r.setpoint_times(t)
    assert late and late[-1] <= t + 0.5 + 0.011
    assert r.core.counters.stale_events == 1
    assert "stopped commanding: telemetry stale" in r.said(t)
    assert "telemetry stale: leaving it to the autopilot's own timeout" in r.said(t)
    r.fly(0.2)
    assert r.core.commanding and r.core.counters.engagements == 2


def test_core_stale_wings_level_then_nothing() -> None:
    r = Rig(stale_after_s=0.5, failsafe=FailsafeConfig(stale_action="wings_level",
                                                       wings_level_s=1.0))
    r.start()
    r.fly(1.0)
    t = r.t
    r.fly(3.0, fixes=False)
    stale_at = t + 0.5
    late = [m for tm, m in r.msgs
            if m.get_type() == "SET_ATTITUDE_TARGET" and tm > stale_at + 0.011]
    assert late and all(abs(roll_pitch_yaw(m.q)[0]) < 1e-6 for m in late)
    times = r.setpoint_times(stale_at + 0.011)
    assert times[-1] == pytest.approx(stale_at + 1.0, abs=0.011)  # to the 10 ms step
    n = r.core.counters.wings_level_setpoints
    assert 0.8 * 25 <= n <= 25 + 1  # 1 s at 25 Hz
    assert "telemetry stale: wings level for 1 s" in r.said(t)
    # wings level is sent only in guided and armed
    r2 = Rig(stale_after_s=0.5, failsafe=FailsafeConfig(stale_action="wings_level",
                                                        wings_level_s=1.0))
    r2.start()
    r2.fly(0.5)
    r2.fly(0.6, fixes=False)
    t2 = r2.t
    r2.heartbeat(armed=False)
    r2.fly(0.5, fixes=False, hb=False)
    assert r2.setpoint_times(t2) == []


def test_core_stale_mode_asks_for_the_stale_mode() -> None:
    r = Rig(stale_after_s=0.5, failsafe=FailsafeConfig(stale_action="mode", stale_mode="RTL"))
    r.start()
    r.fly(0.5)
    t = r.t
    r.fly(1.0, fixes=False)
    assert r.mode_asks(t) == [ARDUPLANE_RTL]
    assert "asking for RTL" in r.said(t)


def test_core_link_loss_stops_and_is_our_own_stop() -> None:
    r = Rig()
    r.start()
    r.fly(1.0)
    t = r.t
    r.fly(4.0, hb=False, fixes=False)  # silence: the link times out (3 s)
    assert not r.core.commanding and r.core.stop_reason == "link lost"
    assert any(n.startswith("link lost (") for n in r.said(t))
    r.heartbeat()
    assert "link restored" in r.said(t) and not r.core.commanding
    r.fly(0.1)
    assert r.core.commanding


def test_core_abort_beyond_the_distance_hands_back_and_never_again() -> None:
    r = Rig(failsafe=FailsafeConfig(abort_xtrack_m=100.0, abort_mode="LOITER"))
    r.start()
    r.fly(0.5)
    assert r.core.commanding
    t = r.t
    r.east_m = 130.0  # a step within what the jump check believes (100 m + speed)
    r.fly(0.1)
    assert not r.core.commanding and r.core.counters.aborts == 1
    assert r.core.stop_reason == "aborted (cross-track beyond the abort distance)"
    assert "abort: cross-track +130 m beyond 100 m, handing back" in r.said(t)
    assert r.mode_asks(t) == [ARDUPLANE_LOITER]
    r.east_m = 0.0
    r.fly(1.0)
    assert not r.core.commanding  # latched while still in guided
    r.heartbeat(mode=ARDUPLANE_LOITER)
    r.heartbeat(mode=ARDUPLANE_GUIDED)  # a fresh entry by the pilot may fly again
    r.fly(0.1)
    assert r.core.commanding and r.core.counters.aborts == 1


def test_core_engage_asks_for_guided_from_an_allowed_mode_when_airborne() -> None:
    r = Rig(engage=True)
    r.mode = ARDUPLANE_LOITER
    r.rel_alt_m = 10.0
    r.start()
    r.fly(1.0)
    assert r.mode_asks() == []  # low: never on the ground
    r.rel_alt_m = 100.0
    t = r.t
    r.fly(0.1)
    assert r.mode_asks(t) == [ARDUPLANE_GUIDED]
    assert "asking for GUIDED" in r.said(t)
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED))
    assert r.core.engage.state is EngageState.ACCEPTED
    assert not any("refused" in n for n in r.said())  # an accepted ack is no refusal
    r.heartbeat(mode=ARDUPLANE_GUIDED)
    r.fly(0.1)
    assert r.core.commanding
    # the pilot takes it: latched, never asked again
    t = r.t
    r.heartbeat(mode=ARDUPLANE_LOITER)
    assert r.core.pilot_has_control
    assert "pilot took over: not engaging again until handed back (LOITER)" in r.said(t)
    r.fly(5.0)
    assert r.mode_asks(t) == []


def test_core_engage_refused_asks_again_after_the_back_off() -> None:
    r = Rig(engage=True)
    r.mode = ARDUPLANE_LOITER
    r.start()
    (first,) = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
                and m.command == M.MAV_CMD_DO_SET_MODE]
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED))
    t_ref = r.t
    assert "guided mode refused (DENIED); asking again" in r.said(t_ref - 1e-9)
    assert not any("interval" in n for n in r.said())  # a mode refusal, not an interval's
    assert not any("guided mode refused" in t for t in r.gcs_texts())
    r.fly(1.5)
    again = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
             and m.command == M.MAV_CMD_DO_SET_MODE and t > t_ref]
    assert again and again[0] == pytest.approx(t_ref + 1.0, abs=0.011)
    assert first < t_ref


def test_core_never_engages_from_a_mode_not_allowed_or_with_another_controller() -> None:
    r = Rig(engage=True)
    r.mode = ARDUPLANE_RTL  # a failsafe mode: not in the allowed list
    r.start()
    r.fly(1.0)
    assert r.mode_asks() == []
    other = M.MAVLink(None, 200, 191)
    r2 = Rig(engage=True)
    r2.mode = ARDUPLANE_LOITER
    r2.heartbeat()
    r2.vfr()
    r2.core.handle(r2.session.receive(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(other), 0.0), 0.0)
    r2.fly(1.0)
    assert r2.mode_asks() == []
    assert r2.core.stop_reason != ""


def test_core_px4_prestreams_then_asks_for_offboard() -> None:
    r = Rig("px4", engage=True)
    r.mode = PX4_POSCTL | 0
    r.mode = (4 << 16) | (3 << 24)  # AUTO_LOITER: allowed
    r.start()
    first_sp = r.setpoint_times()[0]
    r.fly(1.5)
    ask = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
           and m.command == M.MAV_CMD_DO_SET_MODE]
    assert ask and ask[0] - first_sp == pytest.approx(1.0, abs=0.011)  # prestream_s, to the step
    assert r.core.counters.prestream_setpoints >= 20
    assert "streaming setpoints before asking for OFFBOARD" in r.said()
    assert not any("streaming setpoints" in t for t in r.gcs_texts())  # the operator's
    assert all(m.type_mask == PX4.type_mask for m in r.sent("SET_ATTITUDE_TARGET"))


def test_core_reports_when_the_autopilot_is_silent_for_signing() -> None:
    r = Rig()
    r.tick()
    assert r.said() == []
    assert r.core.status_line(0.0).endswith("| idle: waiting for the autopilot")


T0_UNIX = 1.7e9  # the signing clock's start, the same on both sides


def test_core_says_once_when_signing_keeps_the_autopilot_out() -> None:
    key = key_from_passphrase("correct horse")
    # the target named in the config: a notice meant for the GCS would go out
    r = Rig(session_cfg=SessionConfig(signing_key=key, signing_unix_time_s=T0_UNIX,
                                      target_sysid=1, target_compid=1))
    r.tick()
    assert r.said() == []  # nothing heard yet: no reason to blame signing
    r.heartbeat()  # unsigned
    r.tick()
    assert r.said() == ["refusing unsigned frames (1 so far): the autopilot does not sign; "
                        "not flying"]
    r.heartbeat()
    r.tick()
    assert len(r.said()) == 1 and r.core.flavour is None
    assert r.gcs_texts() == []  # the operator's business, not the pilot's
    other = MavlinkSession(SessionConfig(own_sysid=1, own_compid=1,
                                         signing_key=key_from_passphrase("battery staple"),
                                         signing_unix_time_s=T0_UNIX))
    r2 = Rig(session_cfg=SessionConfig(signing_key=key, signing_unix_time_s=T0_UNIX,
                                       target_sysid=1, target_compid=1))
    other.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           0, 15, 4, 3))
    for f in other.outgoing():
        r2.core.handle(r2.session.receive(f, 0.0), 0.0)
    r2.tick()
    assert r2.said() == ["refusing frames signed with another key (1 so far): check "
                         "[signing]; not flying"]
    r2.tick()
    assert r2.gcs_texts() == [] and len(r2.said()) == 1


def test_core_a_setpoint_failing_its_check_stops_for_a_second_and_none_leaves() -> None:
    # a NaN altitude target makes the PX4 hold's pitch NaN (test_boundary's case)
    r = Rig("px4", cruise_alt_m=math.nan, stale_after_s=0.5)
    r.start()
    r.fly(3.5)
    assert r.sent("SET_ATTITUDE_TARGET") == []
    refused = [t for t, n in r.notices if n == "setpoint refused (pitch not finite): not sent"]
    # one each second: commanding again after REFUSED_STOP_S, refused again at once
    assert len(refused) == 4
    assert [b - a for a, b in zip(refused, refused[1:], strict=False)] == pytest.approx(
        [1.0, 1.0, 1.0], abs=0.011)
    assert r.core.counters.setpoints_refused >= 4
    assert r.core.counters.stale_events == 4  # each one the stale failsafe's business
    assert "stopped commanding: setpoint refused" in r.said()
    assert not r.core.commanding and r.core.stop_reason == "setpoint refused"


def test_core_announces_each_leg_and_the_path_it_flies() -> None:
    r = Rig(mission_items=(wp(0, 0, 0), *(wp(k + 1, *ne) for k, ne in enumerate(
        ((0, 0), (1000, 0), (1000, 1000))))))  # north 1000 m, then east 1000 m
    r.east_m, r.n_m = 0.0, 950.0
    r.start()
    assert r.said()[1] == "mission file: 4 items, 2 segments" and r.core.leg == 0
    r.fly(3.0)  # past the corner
    assert "leg 1" in r.said() and r.core.leg == 1
    assert "companion: leg 1" not in r.gcs_texts()
    assert r.core.status_line(r.t).startswith("GUIDED     leg 1  ")


def test_core_status_line_before_anything_is_known() -> None:
    r = Rig()
    assert r.core.status_line(0.0) == ("?          leg 0  ys     -   bank   -   deg | fix  0.0 Hz"
                                       " sp  0.0 Hz | idle: waiting for the autopilot")


def test_core_px4_commands_pitch_and_thrust_from_the_hold() -> None:
    r = Rig("px4")
    r.start()
    assert r.core.commanding
    sps = r.sent("SET_ATTITUDE_TARGET")
    # the first commanded setpoint: the hold's first step (dt 0) at the height engaged at
    first = pi_hold(100.0, 0.0, 22.0, 100.0, 25.0, 0.0, Shaper(25.0, None).trims, PiGains(),
                    PiState(), 0.0)
    _, pitch, _ = roll_pitch_yaw(sps[0].q)
    assert pitch == pytest.approx(first.pitch_rad, abs=1e-6)
    assert sps[0].thrust == pytest.approx(first.throttle, abs=1e-6)
    assert sps[0].type_mask == PX4.type_mask


def test_core_says_once_when_the_airspeed_cannot_be_reached() -> None:
    r = Rig("px4")
    r.start()
    r.airspeed_m_s = 19.0  # well below the 25 m/s cruise at full thrust: not reachable
    r.vfr()
    r.fly(8.0)
    limited = [n for n in r.said() if n.startswith("airspeed target")]
    assert limited == ["airspeed target 25.0 m/s not reached at full thrust: holding 18.7 m/s"]
    assert r.core.commanding


def test_core_px4_stream_before_offboard_learns_nothing_of_the_airspeed() -> None:
    """PX4 ignores the pre-OFFBOARD stream's thrust: 8 s of it at 19 m/s (25 asked) is not
    'full thrust failing'; once in OFFBOARD the same shortfall is learned and said once."""
    r = Rig("px4", engage=True)
    r.mode = (4 << 16) | (3 << 24)  # AUTO_LOITER: allowed; the ask is never answered
    r.airspeed_m_s = 19.0
    r.start()
    r.fly(8.0)
    assert r.core.counters.prestream_setpoints >= 100 and not r.core.commanding
    assert not [n for n in r.said() if n.startswith("airspeed target")]
    t_in = r.t
    r.heartbeat(mode=PX4_OFFBOARD)
    r.fly(8.0)
    assert r.core.commanding
    limited = [n for n in r.said(t_in) if n.startswith("airspeed target")]
    assert limited == ["airspeed target 25.0 m/s not reached at full thrust: holding 18.7 m/s"]


def test_core_estimates_the_wind_from_its_fixes_airspeed_and_heading() -> None:
    r = Rig()
    r.start()  # nose north (no ATTITUDE: yaw 0) at 22 m/s air, 20 m/s over the ground
    n0 = r.core.counters.fixes
    r.fly(2.0)
    n = r.core.counters.fixes
    # each fix after the first moves the low-pass by dt / 5 s towards (-2, 0) m/s
    a = 0.04 / WIND_TAU_S
    expect = -2.0 * (1.0 - (1.0 - a) ** (n - 1))
    assert n - n0 == 50
    assert r.core.tracker.wind_ne_m_s == pytest.approx((expect, 0.0), abs=1e-9)


def test_core_climb_rate_and_height_reach_the_px4_hold() -> None:
    r = Rig("px4")
    r.v_d = -2.0  # climbing at 2 m/s
    r.rel_alt_m = 120.0
    r.start()
    first = pi_hold(120.0, 2.0, 22.0, 120.0, 25.0, 0.0, Shaper(25.0, None).trims, PiGains(),
                    PiState(), 0.0)
    sp = r.sent("SET_ATTITUDE_TARGET")[0]
    assert roll_pitch_yaw(sp.q)[1] == pytest.approx(first.pitch_rad, abs=1e-6)
    assert sp.thrust == pytest.approx(first.throttle, abs=1e-6)


def test_core_says_when_the_path_cannot_be_flown_in_the_wind() -> None:
    """An orbit of 95 m at 25 m/s and 35 deg: flyable in calm air (33.9 deg), not with the
    estimated wind (ground speed 25 north against 20 m/s air: 5 m/s of wind)."""
    lat, lon = HOME_LL
    r = Rig(path_source="mission", local_mission=Mission((Orbit(0.0, 0.0, 95.0),)),
            origin=(lat, lon, 584.0))
    r.airspeed_m_s = 20.0
    r.v_n = 25.0
    r.east_m = 95.0
    r.start()
    assert not any(n.startswith("not flyable as drawn") for n in r.said())
    r.fly(4.0)
    found = [n for n in r.said() if n.startswith("not flyable as drawn: ")]
    assert found and found[0].startswith("not flyable as drawn: path[0]: ")
    assert len(found) == 1  # once per 2 m/s step of the wind


def test_core_loiter_turns_complete_then_the_next_leg_is_announced() -> None:
    # home, a 1-turn loiter of 60 m round (0, 0) m, then a waypoint 1 km east
    turns = MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_LOITER_TURNS, 0, 1,
                        1.0, 0.0, 60.0, 0.0, LEG[1].lat_deg, LEG[1].lon_deg, 100.0)
    r = Rig(mission_items=(LEG[0], turns, wp(2, 0, 1000)), cruise_airspeed_m_s=20.0)
    r.east_m = 0.0
    r.n_m = 60.0
    r.start()
    assert r.core.leg == 0
    # round the circle clockwise at 20 m/s, a fix each 0.1 s: 1 turn is 18.8 s
    step, done_t, k = 0.1, None, 0
    while r.t < 25.0 and done_t is None:
        k += 1
        r.t = round(r.t + step, 6)
        ang = 20.0 * k * step / 60.0
        if k % 10 == 0:
            r.heartbeat()
        r.fix(n_m=60.0 * math.cos(ang), east_m=60.0 * math.sin(ang),
              v_n=-20.0 * math.sin(ang), v_e=20.0 * math.cos(ang))
        r.tick()
        if any(n.startswith("loiter item") for n in r.said()):
            done_t = r.t
    # measured 50 ms after the closed form: within one 0.1 s step of the fixes
    assert done_t is not None and done_t == pytest.approx(0.2 + 2 * math.pi * 60 / 20, abs=0.1)
    assert [n for n in r.said() if n.startswith("loiter item")] == [
        "loiter item 1 complete (1 turns): leg 1"]
    assert not any("loiter item" in t for t in r.gcs_texts())  # the shell's line
    assert r.core.leg == 1


def param_value(name: str, value: float):
    return M.MAVLink_param_value_message(name.encode(), value, M.MAV_PARAM_TYPE_REAL32, 3, 0)


def test_core_reads_the_parameters_before_the_path_and_refuses_beyond_them() -> None:
    r = Rig(read_autopilot_params=True, bank=BankLimits(limit_rad=math.radians(50.0)))
    r.heartbeat()
    asked = sorted(m.param_id for m in r.sent("PARAM_REQUEST_READ"))
    assert asked == sorted(param_names("arduplane"))
    r.vfr()
    r.fly(0.2, hb=False)
    assert r.core.stop_reason == "reading the autopilot's parameters"
    assert r.core.mission is None  # the path waits for the limits it is checked against
    for name, v in (("ROLL_LIMIT_DEG", 45.0), ("AIRSPEED_CRUISE", 25.0),
                    ("WP_LOITER_RAD", 80.0)):
        r.feed(param_value(name, v))
    assert r.core.mission is not None
    refusal = ("refusing to engage: config bank limit 50 deg exceeds the autopilot's "
               "ROLL_LIMIT_DEG 45 deg")
    assert refusal in r.said() and r.core.stop_reason == refusal
    r.fly(1.0)
    assert not r.core.commanding and r.sent("SET_ATTITUDE_TARGET") == []


def test_core_flies_the_autopilots_bank_limit_when_its_own_is_unset() -> None:
    r = Rig(read_autopilot_params=True, unset=frozenset({"bank_limit"}),
            failsafe=FailsafeConfig(abort_xtrack_m=0.0))
    r.heartbeat()
    for name, v in (("ROLL_LIMIT_DEG", 20.0), ("AIRSPEED_CRUISE", 25.0),
                    ("WP_LOITER_RAD", 80.0)):
        r.feed(param_value(name, v))
    assert "bank limit 20 deg from the autopilot's ROLL_LIMIT_DEG" in r.said()
    r.east_m = 300.0  # far off the leg: the command saturates at the bank limit
    r.vfr()
    r.fly(2.0)
    assert r.core.commanding and r.core.stop_reason == ""
    rolls = [roll_pitch_yaw(m.q)[0] for m in r.sent("SET_ATTITUDE_TARGET")]
    assert min(rolls) == pytest.approx(-math.radians(20.0), abs=1e-6)
    assert r.core.cfg.bank.limit_rad == pytest.approx(math.radians(20.0))


def test_core_asks_for_each_telemetry_rate_on_finding_the_autopilot() -> None:
    r = Rig()
    r.heartbeat()
    asked: dict[int, float] = {}
    for _ in range(60):  # one request at a time, the next after the last one's ack
        new = [m for m in r.sent("COMMAND_LONG") if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
        r.msgs.clear()
        asked.update((int(m.param1), m.param2) for m in new)
        if new:
            r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                 M.MAV_RESULT_ACCEPTED))
        r.t = round(r.t + 0.01, 6)
        r.tick()
    assert set(asked) == set(DEFAULT_TELEMETRY_HZ)
    for mid, hz in DEFAULT_TELEMETRY_HZ.items():
        assert asked[mid] == pytest.approx(1e6 / hz)  # the interval in microseconds


def test_core_says_when_an_interval_is_refused() -> None:
    r = Rig()
    r.heartbeat()
    (m,) = [m for m in r.sent("COMMAND_LONG") if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
    name = M.mavlink_map[int(m.param1)].msgname
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_DENIED))
    assert r.said()[-1] == (f"the autopilot refused the {name} interval (DENIED); using its own "
                            "rate")
    n = len(r.said())
    r.fly(0.05, fixes=False, hb=False)
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                         M.MAV_RESULT_ACCEPTED))
    assert len(r.said()) == n  # an accepted one: nothing to say
    assert not any("refused" in t for t in r.gcs_texts())


def test_core_reboot_forgets_mode_and_arming_until_the_next_heartbeat() -> None:
    r = Rig()
    r.start()
    r.fly(0.5)
    assert r.core.commanding and r.core.guided and r.core.armed
    r.core.handle([AutopilotRebooted(0.5, 2.0)], r.t)
    assert not r.core.guided and not r.core.armed and not r.core.commanding
    assert "the autopilot rebooted (time_boot 0.5 s, expected 2.0 s)" in r.said() + \
        r.core.take_notices()
    assert r.core.link_up  # a reboot is not a lost link
    r.heartbeat()
    assert r.core.guided and r.core.armed


def test_core_link_events_announce_and_only_link_lost_drops_the_link() -> None:
    r = Rig()
    r.start()
    for ev in (LinkRestored(), StatusText(6, "hi"), OtherControllerGone(9, 9),
               CommandTimedOut(M.MAV_CMD_SET_MESSAGE_INTERVAL)):
        r.core.handle([ev], r.t)
        assert r.core.link_up
    r.core.handle([LinkLost(3.0)], r.t)
    assert not r.core.link_up and r.core.stop_reason == "link lost"
    notes = r.core.take_notices()
    assert "autopilot says: hi" in notes and "link lost (3.0 s without a heartbeat)" in notes
    assert "companion: autopilot says: hi" not in [m.text for m in sent(r.session)
                                                   if m.get_type() == "STATUSTEXT"]


def test_core_a_lost_mode_request_is_asked_again_and_a_cancel_stops_asking() -> None:
    r = Rig(engage=True)
    r.mode = ARDUPLANE_LOITER
    r.start()
    assert r.core.engage.state is EngageState.ASKED
    r.core.handle([CommandTimedOut(M.MAV_CMD_DO_SET_MODE)], r.t)
    assert r.core.engage.state is EngageState.IDLE  # ask again
    r.core.handle([CommandTimedOut(M.MAV_CMD_SET_MESSAGE_INTERVAL)], r.t)
    r.fly(0.05)
    assert r.core.engage.state is EngageState.ASKED
    r.core.handle([CommandCancelled(M.MAV_CMD_DO_SET_MODE, CancelReason.MODE_REACHED)], r.t)
    assert r.core.engage.state is EngageState.ASKED  # reached: not a reason to stop
    r.core.handle([CommandCancelled(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                    CancelReason.MODE_CHANGED)], r.t)
    assert r.core.engage.state is EngageState.ASKED
    r.core.handle([CommandCancelled(M.MAV_CMD_DO_SET_MODE, CancelReason.MODE_CHANGED)], r.t)
    assert r.core.engage.state is EngageState.OFF
    assert "the mode changed while asking for guided: not asking again" in \
        r.core.take_notices()
    assert not any("the mode changed while" in m.text for m in sent(r.session)
                   if m.get_type() == "STATUSTEXT")  # the operator's, not the pilot's
    r.core.handle([CommandCancelled(M.MAV_CMD_DO_SET_MODE, CancelReason.MODE_CHANGED)], r.t)
    assert r.core.take_notices() == []  # nothing pending: nothing to say


def test_core_a_failed_download_is_retried_and_follows_the_autopilot_in_auto() -> None:
    r = Rig(path_source="autopilot")
    r.heartbeat()
    assert sum(m.get_type() == "MISSION_REQUEST_LIST" for _, m in r.msgs) == 1
    r.core.handle([MissionDownloadFailed("timed out")], r.t)
    assert "mission download failed: timed out; retrying" in r.core.take_notices()
    assert sum(m.get_type() == "MISSION_REQUEST_LIST" for m in sent(r.session)) == 1
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 1000, 0), wp(3, 1000, 1000))
    r.core.handle([MissionDownloaded(items)], r.t)
    assert r.core.mission is not None and r.core.paths.mission_total == 4
    # the autopilot flies its own mission (AUTO): the leg follows its item
    r.heartbeat(mode=ARDUPLANE_AUTO)
    r.core.take_notices()
    r.feed(M.MAVLink_mission_current_message(3))
    assert r.core.leg == 1 and "leg 1 (the autopilot's item 3)" in r.said()
    r.feed(M.MAVLink_mission_current_message(3))
    assert r.said().count("leg 1 (the autopilot's item 3)") == 1
    # in another mode it does not
    r.heartbeat(mode=ARDUPLANE_LOITER)
    r.feed(M.MAVLink_mission_current_message(2))
    assert r.core.leg == 1


def test_core_a_take_off_item_first_holds_engaging_in_auto() -> None:
    r = Rig(path_source="autopilot", engage=True)
    r.mode = ARDUPLANE_AUTO
    r.heartbeat()
    items = (wp(0, 0, 0), wp(1, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(2, 1000, 0), wp(3, 2000, 0))
    r.core.handle([MissionDownloaded(items)], r.t)
    r.vfr()
    r.feed(M.MAVLink_mission_current_message(1))
    r.fly(1.0)
    assert r.mode_asks() == []
    assert r.core.stop_reason == "not airborne: the take-off item is not done"
    assert r.core.ground_reason is GroundReason.TAKEOFF_ITEM
    r.feed(M.MAVLink_mission_current_message(2))
    r.fly(0.1)
    assert r.mode_asks() == [ARDUPLANE_GUIDED]


def test_core_timer_is_the_next_instant_something_is_due() -> None:
    r = Rig(stale_after_s=0.5)
    assert r.core.get_timer() == 0.0
    r.start()
    r.fly(0.5)
    t = r.core.get_timer()
    last_sp = r.setpoint_times()[-1]
    # commanding: never later than the gap-filling setpoint, 1.25 periods after the last one
    assert r.t < t <= last_sp + 1.25 / 25.0 + 1e-6 + 1e-12
    # idle on the ground, nothing pending: only staleness of the last fix
    g = Rig(stale_after_s=0.5)
    g.rel_alt_m = 5.0
    g.start()
    g.fly(0.3)
    assert g.core.get_timer() == pytest.approx(g.core.fixes.last_fix_s + 0.5 + 1e-6)
    g.fly(3.0, fixes=False)  # past every wait of the engage policy too
    assert g.core.get_timer() is None  # stale and idle: only an event can change anything


def test_timer_fills_gaps_between_slow_fixes_at_1_25_periods() -> None:
    r = Rig(stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.run_timed(2.0, fix_hz=10.0)
    times = r.setpoint_times(t0)
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    # a fix every 0.1 s sends at once; between them the timer, 1.25 periods (50 ms) on
    assert max(gaps) == pytest.approx(1.25 / 25.0, abs=1e-5)
    assert len(times) == pytest.approx(2.0 / 0.05, abs=2)


def test_timer_wakes_for_wings_level_and_for_the_stale_instant() -> None:
    r = Rig(stale_after_s=0.5, failsafe=FailsafeConfig(stale_action="wings_level",
                                                       wings_level_s=1.0))
    r.start()
    r.run_timed(0.5, fix_hz=25.0)
    last_fix = r.core.fixes.last_fix_s
    r.run_timed(3.0)  # no more fixes: only the timers wake it
    stop = [t for t, n in r.notices if n == "stopped commanding: telemetry stale"]
    assert stop == [pytest.approx(last_fix + 0.5, abs=1e-5)]
    wl = [t for t in r.setpoint_times(stop[0])]
    assert wl[-1] <= stop[0] + 1.0 + 1e-5 and wl[-1] > stop[0] + 1.0 - 0.05
    gaps = [b - a for a, b in zip(wl, wl[1:], strict=False)]
    assert max(gaps) == pytest.approx(1.0 / 25.0, abs=1e-5)  # at the stream's rate
    assert 24 <= r.core.counters.wings_level_setpoints <= 26


def test_core_freshness_is_the_fixs_stamp_not_its_arrival() -> None:
    # old code: stale 0.5 s after the fix arrived (t0 + 0.85 here), however old its stamp
    r = Rig(stale_after_s=0.5)
    r.start()
    r.run_timed(0.5, fix_hz=25.0)
    t0 = r.core.fixes.last_fix_s
    r.run_timed(0.35)  # a stall; then one fix, stamped 0.3 s before it arrives (on time)
    lat, lon, _ = F.to_geodetic(20.0 * r.t, r.east_m, 0)
    fixes = r.core.counters.fixes
    r.feed(M.MAVLink_global_position_int_message(round((t0 + 0.05) * 1000), round(lat * 1e7),
                                                 round(lon * 1e7), 100000, 100000, 2000, 0, 0,
                                                 65535))
    assert r.core.counters.fixes == fixes + 1 and r.core.commanding
    r.run_timed(1.0)  # no more fixes: only the timers wake it
    stop = [t for t, n in r.notices if n == "stopped commanding: telemetry stale"]
    # 0.5 s after its stamp; less the boot clock's drift allowance, 1e-3 s/s since the anchor
    assert stop == [pytest.approx(t0 + 0.05 + 0.5, abs=1e-3)]


def test_timer_runs_the_px4_prestream_and_the_ask_without_fixes() -> None:
    r = Rig("px4", engage=True, stale_after_s=5.0)
    r.mode = (4 << 16) | (3 << 24)  # AUTO_LOITER
    r.heartbeat()
    r.vfr()
    r.fix()
    r.tick()
    t0 = r.setpoint_times()[0]
    r.run_timed(1.5)
    times = r.setpoint_times()
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert max(gaps) == pytest.approx(1.0 / 25.0, abs=1e-5)
    ask = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
           and m.command == M.MAV_CMD_DO_SET_MODE]
    assert ask and ask[0] == pytest.approx(t0 + 1.0, abs=1e-5)  # prestream_s, to the tick


def test_timer_wakes_for_the_refused_back_off_and_the_accepted_wait() -> None:
    r = Rig(engage=True, stale_after_s=10.0)
    r.mode = ARDUPLANE_LOITER
    r.heartbeat()
    r.vfr()
    r.fix()
    r.tick()
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED))
    t_ref = r.t
    r.run_timed(1.5)
    asks = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
            and m.command == M.MAV_CMD_DO_SET_MODE and m.param2 == ARDUPLANE_GUIDED]
    assert [t for t in asks if t > t_ref] == [pytest.approx(t_ref + 1.0, abs=1e-5)]
    r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED))
    t_acc = r.t
    r.run_timed(4.5)  # accepted, never shown: asked again after the 3 s wait
    again = [t for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
             and m.command == M.MAV_CMD_DO_SET_MODE and t > t_acc + 0.5]
    # the timer ends the wait at 3 s; the ask goes with the next step (here the next
    # HEARTBEAT, 1 Hz in this rig; 10 Hz as the companion asks for it)
    assert r.core.engage.state is EngageState.ASKED
    assert again and t_acc + 3.0 < again[0] <= t_acc + 3.0 + 1.0


def test_timer_while_commanding_sends_live_values_at_their_rate() -> None:
    r = Rig(live_values_hz=5.0, stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.run_timed(2.0, fix_hz=2.0)
    ys = [t for t, m in r.msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "YS_M"
          and t > t0]
    gaps = [b - a for a, b in zip(ys, ys[1:], strict=False)]
    assert len(ys) >= 9 and max(gaps) == pytest.approx(0.2, abs=1e-5)


def test_core_trace_after_a_reboot_records_not_guided() -> None:
    r = Rig()
    r.start()
    r.fly(0.2)
    r.core.handle([AutopilotRebooted(0.5, 2.0)], r.t)
    r.t += 0.04
    r.fix()
    cols = r.core.trace.columns()
    assert cols["guided"][-1] == 0.0 and cols["commanding"][-1] == 0.0
    assert cols["guided"][-2] == 1.0


def test_core_in_a_take_off_mode_waits_for_the_climb_out() -> None:
    r = Rig(engage=True)
    r.mode = 13  # ArduPlane TAKEOFF
    r.v_d = -3.0  # climbing at 3 m/s
    r.start()
    r.fly(1.0)
    assert r.mode_asks() == []
    assert r.core.stop_reason == "not airborne: still climbing out"
    r.v_d = 0.0  # levelled off: the climb-out is over
    r.fly(0.2)
    assert r.mode_asks() == [ARDUPLANE_GUIDED]


def test_core_px4_cruise_altitude_survives_the_parameter_read() -> None:
    r = Rig("px4", read_autopilot_params=True, cruise_alt_m=150.0)
    r.heartbeat()
    r.vfr()
    for name in param_names("px4"):
        r.feed(param_value(name, {"FW_R_LIM": 35.0, "FW_AIRSPD_TRIM": 25.0,
                                  "FW_AIRSPD_MAX": 30.0, "NAV_LOITER_RAD": 80.0,
                                  "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}[name]))
    r.fly(0.2)
    assert r.core.commanding
    sp = r.sent("SET_ATTITUDE_TARGET")[0]
    first = pi_hold(100.0, 0.0, 22.0, 150.0, 25.0, 0.0, Shaper(25.0, None).trims, PiGains(),
                    PiState(), 0.0)
    assert roll_pitch_yaw(sp.q)[1] == pytest.approx(first.pitch_rad, abs=1e-6)



def test_core_follows_the_autopilots_item_only_for_its_own_mission() -> None:
    # a mission file flown while the autopilot is in AUTO: its MISSION_CURRENT counts nothing
    items = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 1000, 0), wp(3, 1000, 1000))
    r = Rig(mission_items=items)
    r.mode = ARDUPLANE_AUTO
    r.start()
    r.feed(M.MAVLink_mission_current_message(3))
    assert r.core.leg == 0
    # the autopilot's mission not read yet: nothing to follow (and no crash)
    a = Rig(path_source="autopilot")
    a.mode = ARDUPLANE_AUTO
    a.heartbeat()
    a.feed(M.MAVLink_mission_current_message(2))
    assert a.core.mission is None and a.core.leg == 0
    a.core.handle([MissionDownloaded(items)], a.t)
    a.feed(M.MAVLink_mission_current_message(3))
    assert a.core.leg == 1
    assert not any(t.startswith("companion: leg") for t in a.gcs_texts())  # the shell's


def test_core_px4_take_off_at_seq_0_is_known_from_its_mission() -> None:
    r = Rig("px4", path_source="autopilot")
    r.heartbeat()
    items = (wp(0, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(1, 1000, 0), wp(2, 2000, 0))
    r.core.handle([MissionDownloaded(items)], r.t)
    assert r.core.airborne.takeoff_seq == 0  # PX4 flies seq 0


def test_core_trace_rows_are_the_fixes_and_commands() -> None:
    r = Rig()
    r.start()
    r.fly(0.4)
    cols = r.core.trace.columns()
    res = r.core.result
    sp = r.sent("SET_ATTITUDE_TARGET")[-1]
    t_fix = max(t for t, m in r.msgs if m.get_type() == "SET_ATTITUDE_TARGET")
    assert cols["t_s"][-1] == pytest.approx(t_fix)
    assert cols["north_m"][-1] == pytest.approx(r.n_m, abs=0.01)
    assert cols["east_m"][-1] == pytest.approx(EAST_M, abs=0.01)
    assert cols["ys_m"][-1] == res.error.ys_m and cols["v_ys_m_s"][-1] == res.error.v_ys_m_s
    assert cols["bank_cmd_rad"][-1] == pytest.approx(roll_pitch_yaw(sp.q)[0], abs=1e-6)
    assert cols["leg"][-1] == 0.0 and cols["bank_rad"][-1] == 0.0
    assert cols["commanding"][-1] == 1.0 and cols["guided"][-1] == 1.0
    assert len(cols["t_s"]) == r.core.counters.fixes


def aborted_rig(flavour: str, abort_mode: str) -> Rig:
    """Commanding for 0.3 s, then 130 m off the leg: the 100 m abort hands back."""
    r = Rig(flavour, failsafe=FailsafeConfig(abort_xtrack_m=100.0, abort_mode=abort_mode))
    r.start()
    r.fly(0.3)
    r.east_m = 130.0
    r.fly(0.1)
    return r


def test_core_px4_abort_with_no_mode_offers_nothing_after_px4s_failsafe() -> None:
    r = aborted_rig("px4", "none")
    assert r.core.counters.aborts == 1
    r.heartbeat(mode=PX4_POSCTL)  # PX4's offboard-loss failsafe
    t = r.t
    r.fly(2.0)
    assert r.setpoint_times(t) == []  # a stream would put PX4 back in OFFBOARD


def test_core_our_own_abort_mode_is_no_takeover() -> None:
    r = aborted_rig("arduplane", "LOITER")
    t = r.t
    r.heartbeat(mode=ARDUPLANE_LOITER)  # the mode we asked for
    assert not any("pilot took over" in n for n in r.said(t))
    assert r.core.pilot_has_control is False


def test_core_each_leg_is_announced_once_and_a_mission_ack_reads_again() -> None:
    r = Rig(mission_items=(wp(0, 0, 0), *(wp(k + 1, *ne) for k, ne in enumerate(
        ((0, 0), (1000, 0), (1000, 1000))))))
    r.east_m, r.n_m = 0.0, 950.0
    r.start()
    r.fly(3.0)
    assert r.said().count("leg 1") == 1
    a = Rig(path_source="autopilot")
    a.heartbeat()
    a.core.handle([MissionDownloaded(LEG)], a.t)
    # a GCS's upload accepted (the session's first download still runs: no second one yet);
    # the record reaches the mission watch as it came
    a.feed(M.MAVLink_mission_ack_message(255, 0, M.MAV_MISSION_ACCEPTED,
                                         M.MAV_MISSION_TYPE_MISSION))
    assert a.core.mission is not None


def test_core_arduplane_idle_timer_has_no_stream_to_wake_for() -> None:
    r = Rig(stale_after_s=5.0)
    r.start()
    r.fly(1.5)
    r.heartbeat(mode=ARDUPLANE_LOITER)  # the pilot's: nothing streams for ArduPlane
    r.tick()
    t = r.core.get_timer()
    assert t is not None and t > r.t + 1.0  # the stale instant, not a setpoint period


def test_core_px4_resumes_the_stream_after_its_failsafe_following_our_stale_stop() -> None:
    r = Rig("px4", stale_after_s=0.5)
    r.start()
    r.fly(0.5)
    r.fly(0.8, fixes=False)  # our own stop: stale telemetry
    assert r.core.stop_reason == "telemetry stale"
    t = r.t
    r.heartbeat(mode=PX4_POSCTL)  # PX4's offboard-loss failsafe, not the pilot
    assert not any("pilot took over" in n for n in r.said(t))
    assert r.core.pilot_has_control is False
    r.fly(0.5)  # fixes again: stream for PX4 to return to OFFBOARD by itself
    assert "resuming the setpoint stream for PX4 to return to OFFBOARD" in r.said(t)
    assert r.setpoint_times(t) and r.core.counters.prestream_setpoints > 0
    assert not any("resuming" in x for x in r.gcs_texts())  # the operator's line


def test_core_a_new_path_restarts_at_its_first_leg() -> None:
    corner = (wp(0, 0, 0), *(wp(k + 1, *ne) for k, ne in enumerate(
        ((0, 0), (1000, 0), (1000, 1000)))))
    r = Rig(path_source="autopilot")
    r.east_m, r.n_m = 0.0, 950.0
    r.heartbeat()
    r.core.handle([MissionDownloaded(corner)], r.t)
    r.vfr()
    r.fly(3.0)
    assert r.core.leg == 1
    # another mission, whose first leg (north to 3000 m) the aircraft is on: leg 0 again
    longer = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0), wp(3, 3000, 1000))
    r.core.handle([MissionDownloaded(longer)], r.t)
    r.fly(0.1)
    assert r.core.leg == 0 and r.core.paths.generation == 2


# -- what mutation testing found untested in the core's decisions (bench/mutation.py flight) --


def download(r: Rig, items: tuple[MissionItem, ...]) -> None:
    """Answer the session's mission download as the autopilot does, frame by frame:
    MISSION_COUNT, then each MISSION_ITEM_INT the session asks for (MAVLink mission protocol)."""
    r.feed(M.MAVLink_mission_count_message(0, 0, len(items), M.MAV_MISSION_TYPE_MISSION))
    for _ in items:
        req = [m for _, m in r.msgs if m.get_type() == "MISSION_REQUEST_INT"][-1]
        it = items[req.seq]
        r.feed(M.MAVLink_mission_item_int_message(
            0, 0, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), it.alt_m,
            M.MAV_MISSION_TYPE_MISSION))


def test_core_an_autopilot_mission_waits_for_home_then_its_items_then_a_fix() -> None:
    r = Rig(path_source="autopilot", stale_after_s=5.0)
    r.heartbeat()  # at 0: the autopilot is found, its mission asked for
    r.tick()
    r.t = 0.25  # off the heartbeats' whole seconds: only the core's timer wakes at 3.0
    r.run_timed(3.5)
    assert r.core.stop_reason == "no path yet"
    # no home: HOME_POSITION asked for by MAV_CMD_REQUEST_MESSAGE (param1 = its id, 242)
    # HOME_REQUEST_S (3 s) after the autopilot was found, the timer waking for it
    asks = [(t, m.param1) for t, m in r.msgs if m.get_type() == "COMMAND_LONG"
            and m.command == M.MAV_CMD_REQUEST_MESSAGE]
    assert asks[0] == (pytest.approx(3.0, abs=1e-9), float(M.MAVLINK_MSG_ID_HOME_POSITION))
    assert "no home from the autopilot yet: asking for HOME_POSITION" in r.said()
    assert r.core.get_timer() == pytest.approx(6.0)  # and again 3 s later
    lat, lon = HOME_LL
    r.feed(M.MAVLink_home_position_message(round(lat * 1e7), round(lon * 1e7), 584000, 0, 0, 0,
                                           [1, 0, 0, 0], 0, 0, 0))
    assert any(n.startswith("home at ") for n in r.said())
    r.vfr()
    for _ in range(3):  # fixes before the mission is read: counted, nothing to fly yet
        r.t = round(r.t + 0.04, 6)
        r.fix()
        r.tick()
    assert r.core.counters.fixes == 3 and r.core.result is None
    assert r.core.stop_reason == "no path yet" and r.setpoint_times() == []
    download(r, LEG)
    assert r.core.mission is not None
    # a path and fresh fixes, but no fix flown through the guidance yet
    assert r.core.stop_reason == "no guidance yet" and not r.core.commanding
    r.fly(0.1)
    assert r.core.commanding


def test_core_waits_for_a_position_before_anything() -> None:
    r = Rig()
    assert (r.core.guided, r.core.armed, r.core.link_up, r.core.commanding) == (
        False, False, False, False)
    r.heartbeat()
    assert r.core.stop_reason == "no position yet"


def test_core_a_config_path_without_origin_is_placed_at_the_first_fix() -> None:
    """[[path]] with no origin: the frame's origin is the first fix's position (its home's
    height), so the aircraft starts at (0, 0) of a leg drawn 50 m east of it, going north."""
    r = Rig(path_source="mission", local_mission=Mission((Leg(0.0, 50.0, 3000.0, 50.0),)))
    r.start()
    assert "path from the config" in r.said()
    res = r.core.result
    assert res is not None and res.error.ys_m == pytest.approx(-50.0, abs=0.01)  # left of it
    assert r.core.commanding


def test_core_a_fix_that_jumps_is_ignored_and_said() -> None:
    r = Rig()
    r.start()
    r.fly(0.5)
    ys = r.core.result.error.ys_m
    r.t = round(r.t + 0.04, 6)
    r.fix(east_m=EAST_M + 2000.0)  # 2 km in 40 ms: beyond 80 m/s x 0.04 s + 100 m
    assert r.core.counters.rejected_fixes == 1
    assert r.said()[-1] == "ignoring implausible telemetry: a jump of 2000 m"
    assert r.core.result.error.ys_m == ys  # not flown


def test_core_never_asks_for_guided_while_disarmed_or_stale() -> None:
    r = Rig(engage=True)
    r.mode, r.armed = ARDUPLANE_LOITER, False
    r.start()
    r.fly(1.0)
    assert r.mode_asks() == [] and r.core.stop_reason == "disarmed"
    r.heartbeat(armed=True)
    r.fly(0.1)
    assert r.mode_asks() == [ARDUPLANE_GUIDED]  # armed: it asks
    s = Rig(engage=True, stale_after_s=0.5)
    s.mode = ARDUPLANE_RTL  # not an allowed mode while the fixes are fresh
    s.start()
    s.fly(0.5)
    s.fly(1.0, fixes=False)
    s.heartbeat(mode=ARDUPLANE_LOITER)  # allowed now, but the telemetry is stale
    t = s.t
    s.fly(1.0, fixes=False)
    assert s.mode_asks(t) == []
    s.fly(0.2)
    assert s.mode_asks(t) == [ARDUPLANE_GUIDED]


def test_core_px4_resume_waits_for_fresh_telemetry() -> None:
    r = Rig("px4", stale_after_s=0.5)
    r.start()
    r.fly(0.5)
    r.fly(0.8, fixes=False)  # our own stop
    r.heartbeat(mode=PX4_POSCTL)  # PX4's failsafe: a resume is pending
    t = r.t
    r.fly(1.0, fixes=False)  # still stale: nothing streams
    assert r.setpoint_times(t) == []
    assert not any(n.startswith("resuming") for n in r.said(t))
    r.fly(0.2)
    assert "resuming the setpoint stream for PX4 to return to OFFBOARD" in r.said(t)


def _other_controller_setpoint(r: Rig) -> None:
    other = M.MAVLink(None, 200, 191)  # another controller's setpoint
    r.core.handle(r.session.receive(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(other), r.t), r.t)


def test_core_px4_no_resume_stream_while_another_controller_commands() -> None:
    """After our stop and PX4's failsafe, a resumed stream brings PX4 back to OFFBOARD by
    itself: never while another controller is on the autopilot (found in review)."""
    r = Rig("px4", stale_after_s=0.5)
    r.start()
    r.fly(0.5)
    r.fly(0.8, fixes=False)  # our own stop
    r.heartbeat(mode=PX4_POSCTL)  # PX4's failsafe: a resume is pending
    _other_controller_setpoint(r)
    t = r.t
    r.fly(0.5, hb=False)  # fresh fixes again, within the other's link timeout
    assert r.session.other_controllers
    assert r.setpoint_times(t) == []
    assert not any(n.startswith("resuming") for n in r.said(t))


def test_core_px4_no_offered_stream_while_another_controller_commands() -> None:
    """After a takeover PX4 is offered setpoints so the pilot can select OFFBOARD: not with
    another controller on the autopilot."""
    r = Rig("px4")
    r.start()
    r.fly(0.5)
    r.heartbeat(mode=PX4_POSCTL)  # the pilot takes over
    r.fly(0.5)
    assert r.core.pilot_has_control and r.setpoint_times(r.t - 0.2)  # the offer streams
    _other_controller_setpoint(r)
    t = r.t
    r.fly(0.5, hb=False)
    assert r.session.other_controllers and r.setpoint_times(t) == []


def test_core_px4_resume_stream_ends_in_offboard_while_not_commanding_alone() -> None:
    """Back in OFFBOARD the resume is over, even when the companion cannot command there
    (here: the autopilot says it is on the ground), with no other controller about."""
    r = Rig("px4", stale_after_s=0.5)
    r.start()
    r.fly(0.5)
    r.fly(0.8, fixes=False)  # our own stop
    r.heartbeat(mode=PX4_POSCTL)  # PX4's failsafe: a resume is pending
    r.fly(0.2)  # resuming
    assert r.setpoint_times(r.t - 0.1)
    r.feed(M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_ON_GROUND))
    r.heartbeat(mode=PX4_OFFBOARD)
    t = r.t
    r.fly(0.5)
    assert not r.session.other_controllers and not r.core.commanding
    assert r.setpoint_times(t) == []


def test_core_px4_resume_stops_once_back_in_offboard_even_when_not_commanding() -> None:
    r = Rig("px4", stale_after_s=0.5)
    r.start()
    r.fly(0.5)
    r.fly(0.8, fixes=False)
    r.heartbeat(mode=PX4_POSCTL)
    r.fly(0.2)  # resuming
    assert r.setpoint_times(r.t - 0.1)
    other = M.MAVLink(None, 200, 191)  # another controller's setpoint
    r.core.handle(r.session.receive(M.MAVLink_set_attitude_target_message(
        0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(other), r.t), r.t)
    r.heartbeat(mode=PX4_OFFBOARD)  # back in OFFBOARD: the resume is over
    t = r.t
    r.fly(0.5)
    assert r.core.stop_reason == "another controller is commanding the autopilot"
    assert r.setpoint_times(t) == []


def test_core_px4_offers_setpoints_at_the_setpoint_rate_when_not_engaging() -> None:
    """engage = false on PX4: setpoints stream outside OFFBOARD (PX4 ignores them) so that the
    pilot can select it, at the setpoint rate (25 Hz) between fixes at 5 Hz."""
    r = Rig("px4", stale_after_s=1.0)
    r.mode = PX4_POSCTL
    r.start()
    t0 = r.t
    r.run_timed(2.0, fix_hz=5.0)
    assert not r.core.commanding
    times = r.setpoint_times(t0)
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert len(times) >= 2.0 * 25 - 2 and max(gaps) == pytest.approx(1 / 25.0, abs=1e-5)
    assert r.core.counters.prestream_setpoints >= len(times)


def test_core_a_pilot_who_has_control_hands_back_by_selecting_guided() -> None:
    r = Rig(engage=True, pilot_has_control=True)
    r.mode = ARDUPLANE_LOITER
    r.start()
    r.fly(1.0)
    assert r.mode_asks() == [] and r.core.pilot_has_control is True
    t = r.t
    r.heartbeat(mode=ARDUPLANE_GUIDED)
    assert "the pilot handed the vehicle back (GUIDED)" in r.said(t)
    assert r.core.pilot_has_control is False
    r.fly(0.1)
    assert r.core.commanding


def test_core_without_vfr_hud_the_airspeed_is_taken_as_the_cruise_airspeed() -> None:
    r = Rig()
    r.heartbeat()
    r.fly(0.5)  # no VFR_HUD at all
    assert r.core.commanding and r.core.ground_reason is None


def test_core_turn_radius_flies_the_arc_before_a_corner() -> None:
    """turn_radius_m = 200 at a right-angle turn north then east at 1000 m north: the arc
    starts 200 m before the corner (R tan 45 deg), centre (800, 200). On the leg at n m north
    the cross-track error is to the arc: hypot(n - 800, 200) - 200, outside it (left)."""
    corner = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 1000, 0), wp(3, 1000, 1000))
    for radius in (0.0, 200.0):
        r = Rig(mission_items=corner, turn_radius_m=radius)
        r.east_m, r.n_m = 0.0, 900.0
        r.start()
        ys = r.core.result.error.ys_m
        want = math.hypot(r.n_m - 800.0, 200.0) - 200.0 if radius else 0.0
        assert abs(ys) == pytest.approx(want, abs=0.01)
        assert ys <= 0.01  # left of the path, or on it


def test_core_px4_leaving_offboard_we_never_commanded_is_the_pilots() -> None:
    r = Rig("px4")
    r.heartbeat()  # in OFFBOARD, never commanded (no position yet)
    t = r.t
    r.heartbeat(mode=PX4_POSCTL)
    assert "pilot took over: not engaging again until handed back (POSCTL)" in r.said(t)
    assert r.core.pilot_has_control is True
    p = Rig("px4")
    p.start()
    p.fly(0.5)
    assert p.core.commanding
    t = p.t
    p.heartbeat(mode=PX4_POSCTL)  # commanding, not our stop: the pilot's
    assert "pilot took over: not engaging again until handed back (POSCTL)" in p.said(t)
    p.fly(1.0)
    assert not any(n.startswith("resuming") for n in p.said(t))


def test_core_aborts_again_after_the_pilot_re_enters_guided() -> None:
    r = Rig(failsafe=FailsafeConfig(abort_xtrack_m=100.0, abort_mode="LOITER"))
    r.start()
    r.fly(0.5)
    for _ in range(2):
        for e in (EAST_M + 45.0, EAST_M + 90.0):  # steps the jump check believes
            r.east_m = e
            r.fly(0.1)
        assert not r.core.commanding
        r.east_m = EAST_M
        r.heartbeat(mode=ARDUPLANE_LOITER)
        r.heartbeat(mode=ARDUPLANE_GUIDED)
        r.fly(2.0)
        assert r.core.commanding
    assert r.core.counters.aborts == 2
    assert r.said().count("abort: cross-track +130 m beyond 100 m, handing back") == 2


def test_core_arduplane_abort_with_no_mode_says_nothing_of_px4s_failsafe() -> None:
    r = aborted_rig("arduplane", "none")
    assert r.core.counters.aborts == 1 and r.mode_asks() == []
    r.heartbeat(mode=ARDUPLANE_LOITER)  # the pilot's
    n = len(r.notices)
    r.heartbeat(mode=ARDUPLANE_RTL)
    assert [x for _, x in r.notices[n:]] == ["mode RTL"]


def test_core_a_0_hz_telemetry_rate_leaves_the_autopilots_rate_alone() -> None:
    gpi, att = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE
    r = Rig(telemetry_hz={att: 0.0, gpi: 25.0})
    r.heartbeat()
    asked = []
    for _ in range(20):
        new = [m for m in r.sent("COMMAND_LONG") if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
        r.msgs.clear()
        asked += [int(m.param1) for m in new]
        if new:
            r.feed(M.MAVLink_command_ack_message(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                 M.MAV_RESULT_ACCEPTED))
        r.t = round(r.t + 0.01, 6)
        r.tick()
    assert asked == [gpi]


def test_core_the_gap_filling_setpoint_waits_1_25_periods() -> None:
    """At 10 ms ticks and fixes at 10 Hz, a setpoint from the timer (not at a fix) comes no
    sooner than 1.25 periods (50 ms at 25 Hz) after the one before."""
    r = Rig(stale_after_s=1.0)
    r.start()
    t0 = r.t
    r.fly(2.0, fix_hz=10.0)
    times = r.setpoint_times(t0)
    timer = [b - a for a, b in zip(times, times[1:], strict=False)
             if abs(b * 10 - round(b * 10)) > 1e-6]
    assert timer and min(timer) >= 1.25 / 25.0 - 1e-9


def test_core_refused_setpoints_retry_exactly_at_the_end_of_the_stop() -> None:
    """run as the shell runs it (fixes at 7 Hz: never at the instant the 1 s stop ends),
    commanding resumes at the timer's instant, REFUSED_STOP_S after each refusal."""
    r = Rig("px4", cruise_alt_m=math.nan, stale_after_s=0.5)
    r.heartbeat()
    r.vfr()
    r.run_timed(3.5, fix_hz=7.0)
    refused = [t for t, n in r.notices if n == "setpoint refused (pitch not finite): not sent"]
    assert len(refused) >= 3
    assert [b - a for a, b in zip(refused, refused[1:], strict=False)] == pytest.approx(
        [1.0] * (len(refused) - 1), abs=1e-6)


def test_core_a_mission_changed_on_the_autopilot_is_read_again() -> None:
    r = Rig(path_source="autopilot")
    r.heartbeat()
    download(r, LEG)
    assert r.core.mission is not None
    n = sum(m.get_type() == "MISSION_REQUEST_LIST" for _, m in r.msgs)
    # MISSION_CURRENT.total 4: ArduPilot's num_commands - 1 (home left out), so 5 items
    # where 3 are held: read again
    r.feed(M.MAVLink_mission_current_message(1, 4))
    assert "the autopilot's mission changed (MISSION_CURRENT implies 5 items, 3 held): " \
        "reading it again" in r.said()
    assert sum(m.get_type() == "MISSION_REQUEST_LIST" for _, m in r.msgs) == n + 1
    download(r, LEG)
    # a GCS's upload accepted: read again
    r.feed(M.MAVLink_mission_ack_message(255, 0, M.MAV_MISSION_ACCEPTED,
                                         M.MAV_MISSION_TYPE_MISSION))
    assert sum(m.get_type() == "MISSION_REQUEST_LIST" for _, m in r.msgs) == n + 2
    assert any("(a mission upload to system 255 was accepted)" in x for x in r.said())


def test_core_a_reboot_and_a_new_mode_in_one_batch_while_commanding_is_a_takeover() -> None:
    """One datagram can carry the frame that shows the reboot and the next HEARTBEAT: the
    reboot forgets guided before the mode change is seen, yet we were commanding, so the
    change is the pilot's (engage off: the policy itself was not trying anything)."""
    r = Rig()
    r.start()
    r.fly(0.5)
    assert r.core.commanding
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, r.autopilot, base,
                                     ARDUPLANE_LOITER, M.MAV_STATE_ACTIVE, 3).pack(r.mav)
    t = r.t
    r.core.handle([AutopilotRebooted(0.5, 2.0), *r.session.receive(hb, t)], t)
    assert "pilot took over: not engaging again until handed back (LOITER)" in \
        r.core.take_notices()
    assert r.core.pilot_has_control is True and not r.core.commanding


def test_core_each_new_path_is_checked_again_in_the_wind() -> None:
    """As test_core_says_when_the_path_cannot_be_flown_in_the_wind (an orbit of 95 m in 5 m/s
    of estimated wind), for the autopilot's mission: a new mission (an orbit of 96 m, no more
    flyable) is checked again and said again; the same wind step alone says nothing twice."""
    def orbit(radius_m: float) -> tuple[MissionItem, ...]:
        return (wp(0, 0, 0), MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                         M.MAV_CMD_NAV_LOITER_UNLIM, 0, 1, 0.0, 0.0, radius_m,
                                         0.0, LEG[1].lat_deg, LEG[1].lon_deg, 100.0))
    r = Rig(path_source="autopilot")
    r.airspeed_m_s, r.v_n, r.east_m = 20.0, 25.0, 95.0
    r.heartbeat()
    r.vfr()
    r.core.handle([MissionDownloaded(orbit(95.0))], r.t)
    r.fly(5.0)
    said = [n for n in r.said() if n.startswith("not flyable as drawn: path[0]: ")]
    # the estimate 5 (1 - exp(-t / 5 s)) m/s stays in its 2-4 m/s step from 2.2 s to 8 s
    assert len(said) == 1
    r.core.handle([MissionDownloaded(orbit(96.0))], r.t)
    r.fly(1.0)
    said = [n for n in r.said() if n.startswith("not flyable as drawn: path[0]: ")]
    assert len(said) == 2


def test_core_a_loiter_to_altitude_completes_at_its_altitude() -> None:
    """MAV_CMD_NAV_LOITER_TO_ALT (p1 0: no exit heading, p2 radius 60 m) at 100 m: on the
    circle at 100 m above home it is done, on to the next leg (the fix's height decides)."""
    to_alt = MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_LOITER_TO_ALT, 0, 1,
                         0.0, 60.0, 0.0, 0.0, LEG[1].lat_deg, LEG[1].lon_deg, 100.0)
    r = Rig(mission_items=(LEG[0], to_alt, wp(2, 0, 1000)), cruise_airspeed_m_s=20.0)
    r.rel_alt_m = 150.0  # well above it: circling down
    r.start()
    r.fly(0.2, fixes=False)
    for _ in range(10):
        r.t = round(r.t + 0.1, 6)
        r.fix(n_m=60.0, east_m=0.0, v_n=0.0, v_e=20.0)
        r.tick()
    assert r.core.leg == 0 and not any(n.startswith("loiter item") for n in r.said())
    r.rel_alt_m = 104.0  # within ArduPlane's 5 m of 100 m (ARDUPLANE_RULES), 150 m was not
    r.t = round(r.t + 0.1, 6)
    r.fix(n_m=60.0, east_m=0.0, v_n=0.0, v_e=20.0)
    assert r.core.leg == 1
    assert "loiter item 1 complete (altitude 100 m): leg 1" in r.said()


def test_on_setpoint_is_called_with_each_setpoint_sent_and_its_time() -> None:
    # the shell's hook (runner: a setpoint is written the moment it is queued): once per
    # setpoint that left, with its instant
    r = Rig()
    calls: list[float] = []
    r.core.on_setpoint = calls.append
    r.start()
    r.fly(1.0)
    assert len(calls) >= 25 and calls == r.setpoint_times()
