"""The flight logic's parts through their public inputs, in milliseconds (issue 10's mutation
score for the group ``flight`` in bench/mutation.py, whose fast first stage this is).

Each part is driven as the core drives it (its methods, with time as an argument) or, for the
core itself, with MAVLink frames packed by pymavlink into a real sans-IO session; outputs are
read back as the autopilot would see them (frames decoded by pymavlink) or as the operator
would (notices, counters, states). Expected values come from the config, the documented
constants and the protocol, never from running the code under test."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import pytest
from test_missions import F, wp

from companion.config.settings import PathLimits
from companion.core.errors import InputError
from companion.core.geo import LocalFrame
from companion.core.guidance import BankLimits, guidance_update
from companion.core.hold import HoldGains, PiGains, PiState, Trims, altitude_airspeed_hold, pi_hold
from companion.core.laws import L1Law, LqrLaw
from companion.core.loiter import LoiterExit, LoiterProgress, loiter_step
from companion.core.path import Line as Leg
from companion.core.path import Mission, Orbit
from companion.flight.adoption import ParamsAdoption, ParamsState, adopted_config
from companion.flight.airborne import AirborneWatch, GroundReason, takeoff_seq
from companion.flight.autopilot_params import (
    ADOPT_RANGES,
    Agreed,
    Wanted,
    param_names,
    reconcile,
)
from companion.flight.config import (
    CompanionConfig,
    CompanionCounters,
    EngageConfig,
    FailsafeConfig,
)
from companion.flight.controller import rate_hz
from companion.flight.dispatch import link_event_text
from companion.flight.engage import (
    ACCEPTED_WAIT_S,
    NOTHING,
    REFUSED_BACKOFF_S,
    RESUME_WINDOW_S,
    EngagePolicy,
    EngageStep,
)
from companion.flight.failsafes import Failsafes
from companion.flight.feasibility import PathVerdict, check_item_list, check_items, path_from_items
from companion.flight.mission_watch import HOME_MOVED_M, MissionWatch, valid_position
from companion.flight.missions import LocalMission
from companion.flight.modes import ModeRequests
from companion.flight.pathkeeper import PathKeeper
from companion.flight.plausibility import (
    ACCEPTED,
    REANCHOR_AFTER,
    FixGate,
    FixTracker,
    FixVerdict,
    why_implausible,
)
from companion.flight.shaping import Setpoint, SetpointStream, Shaper, VehicleView, shape
from companion.flight.states import EngageState, Rejection, StaleAction
from companion.flight.tracking import WIND_TAU_S, PathTracker
from companion.mavlink.autopilots import (
    ARDUPLANE,
    ARDUPLANE_GUIDED,
    ARDUPLANE_LOITER,
    ARDUPLANE_RTL,
    ARDUPLANE_RULES,
    PX4,
    PX4_RULES,
)
from companion.mavlink.session import (
    AutopilotRebooted,
    CommandTimedOut,
    LinkLost,
    LinkRestored,
    MavlinkSession,
    MissionDownloadFailed,
    OtherControllerGone,
    OtherControllerSeen,
    ParamsRead,
    StatusText,
    TelemetryOnTime,
    TelemetryStale,
)
from companion.mavlink.wire import (
    Attitude,
    GlobalPosition,
    HomePosition,
    M,
    MissionAck,
    MissionCurrent,
    MissionItem,
    VfrHud,
)

# -- the engage policy -------------------------------------------------------------------------

PRE_S = 0.5  # the pre-stream used below (PX4 needs a running stream before OFFBOARD)


def policy(engage: bool = True, pilot: bool = False, pre_s: float = PRE_S) -> EngagePolicy:
    return EngagePolicy(engage, pre_s, pilot)


def ready_step(p: EngagePolicy, t: float, px4: bool = False, guided: bool = False,
               ready: bool = True, may_ask: bool = True, airborne: bool = True) -> EngageStep:
    return p.step(t, ready, may_ask, airborne, guided, px4)


def test_engage_states_at_start() -> None:
    assert policy().state is EngageState.IDLE
    assert policy(engage=False).state is EngageState.OFF
    assert policy(pilot=True).state is EngageState.OFF  # a latched takeover: never ask
    p = policy(pilot=True)
    assert p.pilot_has_control and p.enabled
    assert p.resume_pending is False and p.offer_blocked is False
    assert policy(engage=False).enabled is False and policy().pilot_has_control is False
    assert EngagePolicy(True, PRE_S).pilot_has_control is False  # the default: nobody took it
    assert policy(pre_s=2.5).prestream_s == 2.5


def test_arduplane_asks_at_once_when_ready_and_never_on_the_ground() -> None:
    p = policy()
    assert ready_step(p, 1.0, may_ask=False) == NOTHING  # e.g. on the ground
    assert ready_step(p, 1.0, ready=False) == NOTHING
    assert p.state is EngageState.IDLE
    assert ready_step(p, 1.0) == EngageStep(ask=True)  # no pre-stream for ArduPlane
    p.asked()
    assert p.state is EngageState.ASKED
    # asked, not answered: nothing more (no stream for ArduPlane)
    assert ready_step(p, 1.1) == EngageStep(stream=False)


def test_px4_prestreams_for_prestream_s_then_asks() -> None:
    p = policy()
    first = ready_step(p, 10.0, px4=True)
    assert first == EngageStep(stream=True, ask=False,
                               notice="streaming setpoints before asking for OFFBOARD")
    assert p.state is EngageState.PRESTREAM
    assert ready_step(p, 10.0 + PRE_S - 0.01, px4=True) == EngageStep(stream=True)
    assert ready_step(p, 10.0 + PRE_S, px4=True) == EngageStep(stream=True, ask=True)
    p.asked()
    assert ready_step(p, 10.6, px4=True) == EngageStep(stream=True)  # until OFFBOARD shows
    # a deadline at the end of the pre-stream, so that the shell wakes for it
    assert p.deadlines()[1] == pytest.approx(10.0 + PRE_S + 1e-6)


def test_px4_prestream_starts_over_when_no_longer_allowed() -> None:
    p = policy()
    ready_step(p, 0.0, px4=True)
    assert ready_step(p, 0.3, px4=True, may_ask=False) == NOTHING
    assert p.state is EngageState.IDLE
    # allowed again: a fresh notice and a full pre-stream from here
    again = ready_step(p, 1.0, px4=True)
    assert again.stream and not again.ask and again.notice
    assert not ready_step(p, 1.0 + PRE_S - 0.01, px4=True).ask
    assert ready_step(p, 1.0 + PRE_S, px4=True).ask


def test_a_refused_request_backs_off_then_asks_again() -> None:
    p = policy()
    ready_step(p, 5.0)
    p.asked()
    assert p.on_mode_ack(False, 5.2) is True
    assert p.state is EngageState.IDLE
    assert ready_step(p, 5.2 + REFUSED_BACKOFF_S - 0.01) == NOTHING
    assert ready_step(p, 5.2 + REFUSED_BACKOFF_S) == EngageStep(ask=True)
    assert p.deadlines()[0] == pytest.approx(5.2 + REFUSED_BACKOFF_S)


def test_an_ack_counts_only_for_a_pending_request() -> None:
    p = policy()
    assert p.on_mode_ack(False, 1.0) is False and p.state is EngageState.IDLE
    assert p.on_mode_ack(True, 1.0) is False and p.state is EngageState.IDLE
    assert ready_step(p, 1.0) == EngageStep(ask=True)  # no back-off was set


def test_accepted_but_never_shown_asks_again_after_the_wait() -> None:
    p = policy()
    ready_step(p, 0.0, px4=True)
    ready_step(p, PRE_S, px4=True)
    p.asked()
    assert p.on_mode_ack(True, 2.0) is False
    assert p.state is EngageState.ACCEPTED
    assert p.deadlines()[2] == pytest.approx(2.0 + ACCEPTED_WAIT_S + 1e-6)
    assert ready_step(p, 2.0 + ACCEPTED_WAIT_S, px4=True) == EngageStep(stream=True)
    assert p.state is EngageState.ACCEPTED
    assert ready_step(p, 2.0 + ACCEPTED_WAIT_S + 0.01, px4=True) == EngageStep(stream=True)
    assert p.state is EngageState.IDLE
    # ArduPlane: the same wait, and no stream meanwhile
    q = policy()
    ready_step(q, 0.0)
    q.asked()
    q.on_mode_ack(True, 0.0)
    assert ready_step(q, 1.0) == EngageStep(stream=False)
    assert ready_step(q, ACCEPTED_WAIT_S + 0.01) == EngageStep(stream=False)
    assert q.state is EngageState.IDLE
    assert ready_step(q, ACCEPTED_WAIT_S + 0.02) == EngageStep(ask=True)


def test_guided_shown_is_done_and_nothing_is_asked() -> None:
    p = policy()
    ready_step(p, 0.0)
    p.asked()
    assert ready_step(p, 0.1, guided=True) == NOTHING
    assert p.state is EngageState.DONE
    assert ready_step(p, 0.2) == NOTHING  # done: a later drop out of guided asks nothing
    off = policy(engage=False)
    ready_step(off, 0.0, guided=True)
    assert off.state is EngageState.OFF  # guided never turns OFF into DONE


def test_px4_offers_ready_setpoints_when_not_engaging() -> None:
    """engage = false, or after a takeover: PX4 gets ready setpoints while airborne, so that
    the pilot can select OFFBOARD; never on the ground, never when not ready, never in
    OFFBOARD itself (the core streams then), never to ArduPlane."""
    for p in (policy(engage=False), policy(pilot=True)):
        assert ready_step(p, 0.0, px4=True) == EngageStep(stream=True)
        assert ready_step(p, 0.0, px4=True, airborne=False) == NOTHING
        assert ready_step(p, 0.0, px4=True, ready=False) == NOTHING
        assert ready_step(p, 0.0, px4=True, guided=True) == NOTHING
        assert ready_step(p, 0.0) == NOTHING
        assert p.streaming(True) and not p.streaming(False)
    # engaging by itself and done: no offer (the core commands instead)
    p = policy()
    ready_step(p, 0.0, guided=True, px4=True)
    assert ready_step(p, 1.0, px4=True) == NOTHING
    assert not p.streaming(True)


def test_the_offer_is_blocked_after_px4_keeps_offboard_until_the_pilot_chooses() -> None:
    p = policy(engage=False)
    p.on_abort(px4_keeps_offboard=True)
    assert p.offer_blocked and p.state is EngageState.OFF
    assert ready_step(p, 0.0, px4=True) == NOTHING
    assert not p.streaming(True)
    # PX4's failsafe takes it (a change out of OFFBOARD, not ours): the takeover latch
    # (conservative), and still blocked
    assert p.on_mode_change(False, True, False, False, False, True).startswith("pilot took")
    assert p.offer_blocked and p.pilot_has_control
    assert ready_step(p, 0.5, px4=True) == NOTHING
    # the pilot chooses a mode of their own: offering again, and the pilot has it
    text = p.on_mode_change(False, False, False, False, False, True)
    assert text == "the pilot has the vehicle after the abort"
    assert p.offer_blocked is False and p.pilot_has_control
    assert ready_step(p, 1.0, px4=True) == EngageStep(stream=True)
    # an abort that PX4 does not keep in OFFBOARD does not block, and never unblocks
    q = policy(engage=False)
    q.on_abort(px4_keeps_offboard=False)
    assert not q.offer_blocked
    p.on_abort(px4_keeps_offboard=True)
    p.on_abort(px4_keeps_offboard=False)
    assert p.offer_blocked


def test_abort_and_commanding_end_the_resume() -> None:
    p = policy()
    p.on_mode_change(False, True, True, True, False, True)  # PX4's failsafe after our stop
    assert p.resume_pending and p.streaming(False)
    p.on_commanding()
    assert p.resume_pending is False
    p.on_mode_change(False, True, True, True, False, True)
    p.on_abort(px4_keeps_offboard=False)
    assert p.resume_pending is False and p.state is EngageState.OFF


def test_pilot_takeover_latches_and_hands_back_only_by_selecting_guided() -> None:
    p = policy()
    ready_step(p, 0.0, guided=True)  # DONE
    # commanding, the pilot selects another mode (not ours, not our stop)
    text = p.on_mode_change(False, True, True, False, False, False)
    assert text == "pilot took over: not engaging again until handed back"
    assert p.pilot_has_control and p.state is EngageState.OFF and p.resume_pending is False
    assert ready_step(p, 1.0) == NOTHING
    # a second change while the pilot has it: no second announcement
    assert p.on_mode_change(False, False, False, False, False, False) is None
    assert p.pilot_has_control
    # our own request shown as guided does not hand back; the pilot's selection does
    assert p.on_mode_change(True, False, False, False, True, False) is None
    assert p.pilot_has_control
    assert p.on_mode_change(True, False, False, False, False, False) == \
        "the pilot handed the vehicle back"
    assert p.pilot_has_control is False
    assert p.on_mode_change(True, True, False, False, False, False) is None


@pytest.mark.parametrize("state_setup", ["prestream", "asked", "accepted", "done"])
def test_any_mode_change_while_trying_is_a_takeover(state_setup) -> None:
    p = policy()
    px4 = state_setup != "asked"
    ready_step(p, 0.0, px4=px4)
    if state_setup in ("asked", "accepted"):
        ready_step(p, PRE_S, px4=px4)
        p.asked()
    if state_setup == "accepted":
        p.on_mode_ack(True, PRE_S)
    if state_setup == "done":
        ready_step(p, 1.0, px4=True, guided=True)
        assert p.state is EngageState.DONE
    # neither guided before nor commanding: only "trying" makes it the pilot's
    text = p.on_mode_change(False, False, False, False, False, px4)
    assert text and text.startswith("pilot took over")
    assert p.state is EngageState.OFF


def test_a_mode_change_while_idle_is_nobodys_business() -> None:
    p = policy()
    assert p.on_mode_change(False, False, False, False, False, False) is None
    assert p.state is EngageState.IDLE and not p.pilot_has_control
    assert ready_step(p, 0.0) == EngageStep(ask=True)


def test_our_own_mode_change_is_no_takeover() -> None:
    p = policy()
    ready_step(p, 0.0, guided=True)
    # our abort mode shown (ours), out of guided: handed back for good
    assert p.on_mode_change(False, True, True, False, True, False) is None
    assert p.state is EngageState.OFF and not p.pilot_has_control
    # ours while not in guided before (e.g. a fallback while idle): state kept
    q = policy()
    assert q.on_mode_change(False, False, True, False, True, False) is None
    assert q.state is EngageState.IDLE and not q.pilot_has_control


def test_px4_failsafe_after_our_stop_resumes_within_the_window() -> None:
    p = policy()
    ready_step(p, 0.0, guided=True, px4=True)
    # our stop (stale), PX4's offboard-loss failsafe: not a takeover
    assert p.on_mode_change(False, True, False, True, False, True) is None
    assert p.resume_pending and not p.pilot_has_control
    assert p.resume_step(1.0, ready=False, guided=False) == NOTHING
    assert p.resume_step(1.0, ready=True, guided=True) == NOTHING  # back in OFFBOARD
    start = p.resume_step(2.0, ready=True, guided=False)
    assert start == EngageStep(stream=True, notice="resuming the setpoint stream for PX4 to "
                                                   "return to OFFBOARD")
    assert p.deadlines()[3] == pytest.approx(2.0 + RESUME_WINDOW_S + 1e-6)
    assert p.resume_step(2.0 + RESUME_WINDOW_S, True, False) == EngageStep(stream=True)
    end = p.resume_step(2.0 + RESUME_WINDOW_S + 0.01, True, False)
    assert end == EngageStep(notice="PX4 did not return to OFFBOARD: leaving the vehicle to "
                                    "the pilot")
    assert p.resume_pending is False
    assert p.resume_step(6.0, True, False) == NOTHING


def test_px4_resume_window_restarts_when_readiness_drops() -> None:
    p = policy()
    p.on_mode_change(False, True, False, True, False, True)
    p.resume_step(0.0, True, False)
    assert p.resume_step(2.0, False, False) == NOTHING
    again = p.resume_step(2.5, True, False)
    assert again.stream and again.notice  # a new window from 2.5
    assert p.resume_step(2.5 + RESUME_WINDOW_S - 0.01, True, False).stream
    # ArduPlane (no pre-stream): its own stop and a mode change is no resume
    q = policy()
    ready_step(q, 0.0, guided=True)
    q.on_mode_change(False, True, False, True, False, False)
    assert not q.resume_pending


def test_resume_is_not_pending_at_start_and_its_deadline_is_not_finite() -> None:
    p = policy()
    assert p.resume_step(0.0, True, False) == NOTHING
    d = p.deadlines()
    assert len(d) == 4 and d[0] == 0.0 and d[1] == pytest.approx(PRE_S + 1e-6)
    assert d[2] == pytest.approx(ACCEPTED_WAIT_S + 1e-6) and d[3] == -math.inf


def test_mode_changed_elsewhere_and_timeouts() -> None:
    p = policy()
    assert p.on_mode_changed_elsewhere() is False and p.state is EngageState.IDLE
    ready_step(p, 0.0)
    p.asked()
    p.on_mode_timeout()
    assert p.state is EngageState.IDLE  # a lost request: ask again
    ready_step(p, 0.0)
    p.asked()
    assert p.on_mode_changed_elsewhere() is True and p.state is EngageState.OFF
    q = policy()
    ready_step(q, 0.0)
    q.asked()
    q.on_mode_ack(True, 0.0)
    assert q.on_mode_changed_elsewhere() is True and q.state is EngageState.OFF
    r = policy()
    r.on_mode_timeout()
    assert r.state is EngageState.IDLE
    s = policy(engage=False)
    s.on_mode_timeout()
    assert s.state is EngageState.OFF


def test_streaming_states() -> None:
    p = policy()
    assert not p.streaming(True) and not p.streaming(False)
    ready_step(p, 0.0, px4=True)
    assert p.streaming(True) and p.streaming(False)  # PRESTREAM
    p.asked()
    assert p.streaming(False)
    p.on_mode_ack(True, 0.0)
    assert p.streaming(False)


def test_engage_deadlines_are_just_after_the_instant_each_wait_ends() -> None:
    """A tick at each deadline must act: the waits end strictly after their duration."""
    p = policy()
    ready_step(p, 0.0, px4=True)
    assert ready_step(p, p.deadlines()[1], px4=True).ask  # the pre-stream is over
    p.asked()
    p.on_mode_ack(True, 1.0)
    ready_step(p, p.deadlines()[2] - 2e-6, px4=True)
    assert p.state is EngageState.ACCEPTED
    ready_step(p, p.deadlines()[2], px4=True)
    assert p.state is EngageState.IDLE  # the wait is over at its deadline
    q = policy()
    q.on_mode_change(False, True, False, True, False, True)
    q.resume_step(3.0, True, False)
    assert q.resume_step(q.deadlines()[3] - 2e-6, True, False).stream
    assert not q.resume_step(q.deadlines()[3], True, False).stream  # the window is over


# -- failsafes ---------------------------------------------------------------------------------

def failsafes(**kw) -> Failsafes:
    return Failsafes(FailsafeConfig(**kw))


def test_abort_beyond_the_distance_once_then_latched_until_guided_is_left() -> None:
    f = failsafes(abort_xtrack_m=50.0)
    assert f.aborted is False
    assert not f.abort_due(True, 50.0)  # at the distance: not beyond
    assert not f.abort_due(True, -50.0)
    assert not f.abort_due(False, 80.0)  # not commanding: never
    assert f.aborted is False
    assert f.abort_due(True, -50.1)
    assert f.aborted is True
    assert not f.abort_due(True, 200.0)  # latched: once
    f.on_left_guided()
    assert f.aborted is False
    assert f.abort_due(True, 51.0)


def test_abort_on_a_non_finite_error_and_never_with_a_zero_distance() -> None:
    assert failsafes(abort_xtrack_m=50.0).abort_due(True, math.nan)
    assert failsafes(abort_xtrack_m=50.0).abort_due(True, math.inf)
    off = failsafes(abort_xtrack_m=0.0)
    assert not off.abort_due(True, 1e6) and not off.abort_due(True, math.nan)
    assert not failsafes(abort_xtrack_m=-1.0).abort_due(True, 1e6)
    assert failsafes(abort_xtrack_m=0.01).abort_due(True, 0.02)


def test_stale_actions_and_their_notices() -> None:
    wl = failsafes(stale_action="wings_level", wings_level_s=4.0)
    assert wl.stale_action is StaleAction.WINGS_LEVEL
    assert not wl.wings_level(0.0)  # nothing before any stale event
    assert wl.wings_level_until_s == -math.inf
    assert wl.on_stale(10.0) is StaleAction.WINGS_LEVEL
    assert wl.wings_level(10.0) and wl.wings_level(13.99)
    assert not wl.wings_level(14.0)  # wings_level_s after the stale instant
    assert wl.stale_notice() == ("telemetry stale: wings level for 4 s", True)
    wl.on_commanding()  # fresh telemetry, commanding again: wings level is over
    assert not wl.wings_level(10.5)
    stop = failsafes(stale_action="stop", wings_level_s=4.0)
    assert stop.on_stale(10.0) is StaleAction.STOP
    assert not stop.wings_level(10.5)
    assert stop.stale_notice() == ("telemetry stale: leaving it to the autopilot's own "
                                   "timeout", True)
    mode = failsafes(stale_action="mode")
    assert mode.on_stale(1.0) is StaleAction.MODE and not mode.wings_level(1.1)


# -- plausibility ------------------------------------------------------------------------------

FS = FailsafeConfig(max_ground_speed_m_s=50.0, max_jump_m=100.0)


def gfix(lat=47.0, lon=8.0, alt=500.0, vn=0.0, ve=20.0, vd=0.0, rel=100.0) -> GlobalPosition:
    return GlobalPosition(0.0, lat, lon, alt, rel, vn, ve, vd, None)


@pytest.mark.parametrize("field", ["lat", "lon", "alt", "vn", "ve", "vd"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_field_is_refused(field, bad) -> None:
    assert why_implausible(gfix(**{field: bad}), None, None, 0.0, FS) == (
        Rejection.NON_FINITE, "non-finite")


@pytest.mark.parametrize("lat, lon, ok", [(0.0, 0.0, False), (0.0, 1e-7, True),
                                          (1e-7, 0.0, True), (90.0, 180.0, True),
                                          (-90.0, -180.0, True), (90.0001, 8.0, False),
                                          (-90.0001, 8.0, False), (47.0, 180.0001, False),
                                          (47.0, -180.0001, False)])
def test_no_position_outside_the_globe_or_at_null_island(lat, lon, ok) -> None:
    why = why_implausible(gfix(lat=lat, lon=lon), None, None, 0.0, FS)
    assert why == (None if ok else (Rejection.NO_POSITION, "no position"))


def test_too_fast_over_the_ground_by_the_horizontal_speed_only() -> None:
    # 30-40-50: exactly the limit is believed, a hair more is not; the vertical is not counted
    assert why_implausible(gfix(vn=30.0, ve=40.0, vd=80.0), None, None, 0.0, FS) is None
    assert why_implausible(gfix(vn=30.0, ve=40.01), None, None, 0.0, FS) == (
        Rejection.TOO_FAST, "ground speed beyond the airframe's")
    assert why_implausible(gfix(vn=-30.01, ve=-40.0), None, None, 0.0, FS)[0] is Rejection.TOO_FAST


def test_a_jump_beyond_what_the_speed_explains_plus_the_margin() -> None:
    last = (0.0, 0.0, 10.0)
    # 2 s at 50 m/s plus 100 m: 200 m is believed, 200.5 m is not (3-4-5 geometry)
    assert why_implausible(gfix(), (120.0, 160.0), last, 12.0, FS) is None
    assert why_implausible(gfix(), (120.3, 160.4), last, 12.0, FS) == (
        Rejection.JUMP, "a jump of 200 m")
    assert why_implausible(gfix(), (-120.3, -160.4), last, 12.0, FS)[0] is Rejection.JUMP
    # a fix from before the last one gives no speed allowance, only the margin
    assert why_implausible(gfix(), (100.0, 0.0), last, 9.0, FS) is None
    assert why_implausible(gfix(), (100.1, 0.0), last, 9.0, FS)[0] is Rejection.JUMP
    # without a frame or a last fix there is nothing to compare
    assert why_implausible(gfix(), None, last, 12.0, FS) is None
    assert why_implausible(gfix(), (1e6, 0.0), None, 12.0, FS) is None
    assert why_implausible(gfix(), (math.nan, 0.0), last, 12.0, FS)[0] is Rejection.JUMP


def test_the_gate_remembers_the_last_believed_fix_and_reanchors_after_25() -> None:
    g = FixGate(FS)
    assert g.check(gfix(), (0.0, 0.0), 0.0) == ACCEPTED
    assert g.last_ne_t == (0.0, 0.0, 0.0) and g.rejected_in_a_row == 0
    assert g.check(gfix(), (10.0, 5.0), 1.0) == ACCEPTED
    assert g.last_ne_t == (10.0, 5.0, 1.0)
    far = (10.0 + 3000.0, 5.0)
    verdicts = [g.check(gfix(), far, 1.0 + 0.04 * k) for k in range(1, REANCHOR_AFTER + 1)]
    assert verdicts[0] == FixVerdict(Rejection.JUMP, "a jump of 3000 m", True, False)
    assert all(v.rejection is Rejection.JUMP and not v.first for v in verdicts[1:])
    assert [v.reanchored for v in verdicts] == [False] * (REANCHOR_AFTER - 1) + [True]
    assert g.rejected_in_a_row == 0 and g.last_ne_t is None
    assert g.check(gfix(), far, 2.1) == ACCEPTED  # the new position is believed
    assert g.last_ne_t == (far[0], far[1], 2.1)
    # a fix without a frame is believed but remembers nothing
    g2 = FixGate(FS)
    assert g2.check(gfix(), None, 0.0) == ACCEPTED and g2.last_ne_t is None


def test_the_gate_counts_only_rejections_in_a_row_and_never_reanchors_on_other_reasons() -> None:
    g = FixGate(FS)
    g.check(gfix(), (0.0, 0.0), 0.0)
    for k in range(3):
        assert g.check(gfix(), (5000.0, 0.0), 0.1 + k * 0.01).rejection is Rejection.JUMP
    assert g.rejected_in_a_row == 3
    assert g.check(gfix(), (1.0, 0.0), 0.2) == ACCEPTED
    assert g.rejected_in_a_row == 0
    first = g.check(gfix(), (5000.0, 0.0), 0.3)
    assert first.first  # a new run of rejections is announced again
    fast = [g.check(gfix(ve=99.0), (0.0, 0.0), 0.4 + k * 0.01) for k in range(40)]
    assert not any(v.reanchored for v in fast) and g.last_ne_t is not None
    assert g.rejected_in_a_row == 41


class Said:
    """A notify callback: what was announced, with the gcs flag."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, bool]] = []

    def __call__(self, text: str, gcs: bool = True) -> None:
        self.lines.append((text, gcs))

    @property
    def texts(self) -> list[str]:
        return [t for t, _ in self.lines]


def test_the_tracker_counts_fixes_announces_rejections_and_reports_dt() -> None:
    said, counters = Said(), CompanionCounters()
    tr = FixTracker(CompanionConfig(stale_after_s=0.5, failsafe=FS), counters, said)
    assert not tr.fresh(0.0) and tr.last_fix_s is None
    assert tr.take(gfix(), (0.0, 0.0), 1.0) == 0.0  # the first: no interval
    assert tr.take(gfix(), (1.0, 0.0), 1.25) == pytest.approx(0.25)
    assert counters.fixes == 2 and list(tr.times) == [1.0, 1.25]
    assert tr.fresh(1.75) and not tr.fresh(1.7501)
    assert tr.take(gfix(ve=80.0), (1.0, 0.0), 1.3) is None
    assert tr.take(gfix(ve=80.0), (1.0, 0.0), 1.35) is None
    assert counters.rejected_fixes == 2 and counters.fixes == 2
    assert said.lines == [("ignoring implausible telemetry: ground speed beyond the "
                           "airframe's", True)]
    assert tr.last_fix_s == 1.25  # a refused fix is not fresh telemetry
    assert tr.take(gfix(), (1.0, 0.0), 1.4) == pytest.approx(0.15)
    for k in range(REANCHOR_AFTER):
        assert tr.take(gfix(), (9000.0, 0.0), 1.5 + 0.01 * k) is None
    assert said.texts[1:] == ["ignoring implausible telemetry: a jump of 8999 m",
                              "position re-anchored after a sustained jump"]
    assert counters.rejected_fixes == 2 + REANCHOR_AFTER
    assert tr.take(gfix(), (9000.0, 0.0), 2.0) == pytest.approx(0.6)
    assert counters.fixes == 4
    assert tr.times.maxlen == 64


def test_the_tracker_judges_freshness_by_the_fixs_stamp() -> None:
    said, counters = Said(), CompanionCounters()
    tr = FixTracker(CompanionConfig(stale_after_s=0.5, failsafe=FS), counters, said)
    assert tr.stale_at_s == -math.inf
    # arrived at 1.0 s, stamped 0.25 s before: stale 0.5 s after the stamp, at 1.25 s
    assert tr.take(gfix(), (0.0, 0.0), 1.0, age_s=0.25) == 0.0
    assert tr.last_fix_s == 1.0 and tr.stale_at_s == 1.25
    assert tr.fresh(1.25) and not tr.fresh(1.2501)
    assert tr.take(gfix(), (1.0, 0.0), 1.5) == 0.5  # the interval is the arrivals'
    assert tr.stale_at_s == 2.0  # age 0: the arrival
    assert tr.take(gfix(ve=80.0), (1.0, 0.0), 1.75, age_s=0.0) is None  # refused
    assert tr.stale_at_s == 2.0


# -- mode requests -----------------------------------------------------------------------------

def sent(session: MavlinkSession) -> list:
    """The frames the session queued, decoded by pymavlink."""
    mav = M.MAVLink(None)
    out = []
    for f in session.outgoing():
        out += mav.parse_buffer(f) or []
    return out


def linked_session(autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA) -> MavlinkSession:
    s = MavlinkSession()
    s.receive(heartbeat(custom_mode=0, autopilot=autopilot), 0.0)
    sent(s)
    return s


def heartbeat(custom_mode: int = ARDUPLANE_GUIDED, armed: bool = True,
              autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA, sysid: int = 1) -> bytes:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, autopilot, base, custom_mode,
                                       M.MAV_STATE_ACTIVE, 3).pack(M.MAVLink(None, sysid, 1))


def set_mode_commands(msgs: list) -> list[tuple[float, float, float]]:
    return [(m.param1, m.param2, m.param3) for m in msgs
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE]


def test_mode_requests_send_do_set_mode_and_announce() -> None:
    s, said = MavlinkSession(), Said()
    mr = ModeRequests(s, said)
    mr.ask("LOITER", 1.0)  # no autopilot heard yet: nothing
    assert sent(s) == [] and said.lines == [] and mr.requested is None
    s.receive(heartbeat(custom_mode=0), 0.5)  # ArduPilot's HEARTBEAT: the flavour
    sent(s)
    assert mr.flavour is ARDUPLANE
    mr.ask("none", 1.0)
    assert sent(s) == [] and said.lines == []
    mr.ask("RTL", 1.0)
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert set_mode_commands(sent(s)) == [(custom, ARDUPLANE_RTL, 0.0)]
    assert said.lines == [("asking for RTL", True)] and mr.requested == ARDUPLANE_RTL
    mr.ask_guided(2.0)
    assert set_mode_commands(sent(s)) == [(custom, ARDUPLANE_GUIDED, 0.0)]
    assert said.lines[-1] == ("asking for GUIDED", False)  # the pilot hears of it on arrival
    assert mr.requested == ARDUPLANE_GUIDED


def test_a_mode_change_ends_the_pending_request_and_says_whose_it_was() -> None:
    s, said = linked_session(), Said()
    mr = ModeRequests(s, said)  # the session heard ArduPilot's HEARTBEAT
    mr.ask_guided(1.0)
    sent(s)
    assert mr.on_mode(ARDUPLANE_GUIDED) is True  # ours
    assert mr.requested is None and said.lines == [("asking for GUIDED", False)]
    assert s.cancel_command(M.MAV_CMD_DO_SET_MODE) is False  # nothing pending any more
    mr.ask_guided(2.0)
    assert mr.on_mode(ARDUPLANE_LOITER) is False  # the pilot's
    assert said.lines[-1] == ("cancelled the pending mode request: the mode changed to "
                              "LOITER", False)
    assert mr.requested is None
    # nothing pending, a mode we never asked for: nothing said
    n = len(said.lines)
    assert mr.on_mode(ARDUPLANE_RTL) is False and len(said.lines) == n
    # the session stops resending it (the pilot keeps the vehicle)
    assert set_mode_commands(sent(s)) == [(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                           ARDUPLANE_GUIDED, 0.0)]
    s.poll(60.0)
    assert set_mode_commands(sent(s)) == []


def test_px4_mode_requests_use_main_and_sub_modes() -> None:
    s, said = linked_session(M.MAV_AUTOPILOT_PX4), Said()
    mr = ModeRequests(s, said)  # the session heard PX4's HEARTBEAT
    assert mr.flavour is PX4
    mr.ask_guided(0.0)
    assert set_mode_commands(sent(s)) == [(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6.0, 0.0)]
    assert said.texts == ["asking for OFFBOARD"]
    mr.ask("RTL", 0.5)  # AUTO (4), RTL (5)
    assert set_mode_commands(sent(s)) == [(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4.0, 5.0)]
    assert said.texts[-1] == "asking for AUTO_RTL"


# -- setpoint shaping --------------------------------------------------------------------------

def roll_pitch_yaw(q) -> tuple[float, float, float]:
    """Euler angles (rad) of a unit quaternion (w, x, y, z), the aerospace 3-2-1 closed form."""
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def test_vehicle_view_takes_attitude_and_airspeed_only() -> None:
    v = VehicleView()
    assert (v.bank_rad, v.pitch_rad, v.yaw_rad, v.airspeed_m_s, v.rel_alt_m, v.climb_m_s) == (
        0.0, 0.0, 0.0, 25.0, 0.0, 0.0)
    v.update(Attitude(1.0, 0.1, -0.2, 0.3))
    assert (v.bank_rad, v.pitch_rad, v.yaw_rad) == (0.1, -0.2, 0.3)
    v.update(VfrHud(17.0, 19.0, 1.0, 0.5, 120.0, 2.0))
    assert v.airspeed_m_s == 17.0 and v.climb_m_s == 0.0 and v.rel_alt_m == 0.0
    v.update(gfix())  # other records: ignored
    assert (v.bank_rad, v.airspeed_m_s) == (0.1, 17.0)


def test_arduplane_setpoint_is_the_roll_alone() -> None:
    v = VehicleView(bank_rad=0.2, pitch_rad=0.1, yaw_rad=1.2, airspeed_m_s=15.0,
                    rel_alt_m=80.0, climb_m_s=1.0)
    assert shape(0.3, v, ARDUPLANE, 100.0, 20.0, HoldGains()) == Setpoint(0.3, 0.0, 1.2, 0.0)
    sh = Shaper(20.0, 100.0)
    assert sh.shape(-0.3, v, ARDUPLANE, 5.0) == Setpoint(-0.3, 0.0, 1.2, 0.0)
    assert sh.limited is None


def test_px4_stateless_shape_is_the_height_airspeed_hold() -> None:
    v = VehicleView(bank_rad=0.4, yaw_rad=-0.5, airspeed_m_s=18.0, rel_alt_m=90.0,
                    climb_m_s=0.5)
    g = HoldGains()
    p, t = altitude_airspeed_hold(90.0, 0.5, 18.0, 100.0, 20.0, 0.4, g)
    assert shape(0.1, v, PX4, 100.0, 20.0, g) == Setpoint(0.1, p, -0.5, t)
    p0, t0 = altitude_airspeed_hold(90.0, 0.5, 18.0, 90.0, 20.0, 0.4, g)  # hold where it is
    assert shape(0.1, v, PX4, None, 20.0, g) == Setpoint(0.1, p0, -0.5, t0)
    assert Shaper(20.0, 100.0).shape(0.1, v, PX4) == Setpoint(0.1, p, -0.5, t)  # no time


def test_px4_shaper_runs_the_pi_hold_with_the_time_step_and_default_trims() -> None:
    cruise = 20.0
    trims = Trims(airspeed_trim_m_s=cruise, airspeed_min_m_s=0.6 * cruise,
                  airspeed_max_m_s=1.3 * cruise)
    sh = Shaper(cruise, None)
    assert sh.trims == trims and sh.hold_alt_m is None and sh.limited is None
    assert sh.gains == HoldGains() and sh.pi_gains == PiGains() and sh.state == PiState()
    v = VehicleView(bank_rad=0.3, yaw_rad=0.7, airspeed_m_s=17.0, rel_alt_m=80.0, climb_m_s=-1)
    sh.on_engaged(v)
    assert sh.hold_alt_m == 80.0  # the height at engaging
    # then it sinks: the hold climbs back to 80 m (the vehicle as heard next)
    v = VehicleView(bank_rad=0.3, yaw_rad=0.7, airspeed_m_s=17.0, rel_alt_m=75.0, climb_m_s=-1)
    st, pg = PiState(), PiGains()
    # binary-exact instants: the first step, 0.25 s, a gap (held to 0.5 s), back in time, 1/8 s
    for now, dt in ((1.0, 0.0), (1.25, 0.25), (3.0, 0.5), (2.5, 0.0), (2.625, 0.125)):
        out = pi_hold(75.0, -1.0, 17.0, 80.0, cruise, 0.3, trims, pg, st, dt)
        st = out.state
        assert sh.shape(0.2, v, PX4, now) == Setpoint(0.2, out.pitch_rad, 0.7, out.throttle)
        assert sh.state == st
    assert st.i_alt_rad > 0.0 and st.i_speed > 0.0  # the integrals acted: dt was not all 0
    # a configured cruise altitude is kept at engaging; the integrators restart, what full
    # thrust was shown to reach is kept
    held = Shaper(cruise, 150.0, trims=Trims(airspeed_max_m_s=22.0))
    held.on_engaged(v)
    assert held.hold_alt_m == 150.0 and held.trims == Trims(airspeed_max_m_s=22.0)
    # full thrust for over 3 s and still 5 m/s short: it learns what it can reach
    slow = VehicleView(airspeed_m_s=15.0, rel_alt_m=80.0)
    for k in range(10):
        sh.shape(0.0, slow, PX4, 10.0 + 0.5 * k)
    reach = sh.state.reachable_m_s
    assert reach == max(15.0 - 0.3, 0.6 * cruise)
    sh.on_engaged(v)
    assert sh.state == PiState(reachable_m_s=reach)
    first = pi_hold(75.0, -1.0, 17.0, 80.0, cruise, 0.3, trims, pg, PiState(reachable_m_s=reach),
                    0.0)
    assert sh.shape(0.0, v, PX4, 99.0) == Setpoint(0.0, first.pitch_rad, 0.7, first.throttle)


def test_px4_shaper_says_when_the_airspeed_is_limited() -> None:
    sh = Shaper(30.0, 100.0, trims=Trims(airspeed_trim_m_s=20.0, airspeed_min_m_s=15.0,
                                         airspeed_max_m_s=25.0))
    sh.shape(0.0, VehicleView(airspeed_m_s=24.0, rel_alt_m=100.0), PX4, 0.0)
    assert sh.limited == "airspeed target 30.0 m/s beyond FW_AIRSPD_MAX: holding 25.0 m/s"


def test_px4_stream_before_offboard_neither_integrates_nor_learns() -> None:
    """Before OFFBOARD, PX4 ignores the stream's pitch and thrust: 10 s of it 5 m/s short of
    the target at the hold's thrust limit must not wind the integrators up, learn a
    'reachable' airspeed or announce one; the same 10 s while holding does all three."""
    cruise = 20.0
    slow = VehicleView(airspeed_m_s=15.0, rel_alt_m=80.0)
    before = Shaper(cruise, 100.0)
    first = pi_hold(80.0, 0.0, 15.0, 100.0, cruise, 0.0, before.trims, PiGains(), PiState(), 0.0)
    for k in range(21):
        sp = before.shape(0.0, slow, PX4, 10.0 + 0.5 * k, holding=False)
        assert (sp.pitch_rad, sp.thrust) == (first.pitch_rad, first.throttle)
    assert before.state == PiState() and before.limited is None
    held = Shaper(cruise, 100.0)
    for k in range(21):
        held.shape(0.0, slow, PX4, 10.0 + 0.5 * k)
    assert held.state.reachable_m_s == 15.0 - 0.3  # max(15 - 0.3, 0.6 * 20 = 12)
    assert held.limited is not None and "not reached at full thrust" in held.limited
    # handed back (the resume stream): the output is the held state's, no step taken
    st = held.state
    again = pi_hold(80.0, 0.0, 15.0, 100.0, cruise, 0.0, held.trims, PiGains(), st, 0.0)
    sp = held.shape(0.0, slow, PX4, 20.5, holding=False)
    assert (sp.pitch_rad, sp.thrust) == (again.pitch_rad, again.throttle) and held.state == st


def test_setpoint_stream_sends_checked_setpoints_and_counts_them() -> None:
    s, counters = linked_session(), CompanionCounters()
    st = SetpointStream(s, counters, 20.0)
    assert st.period_s == pytest.approx(0.05) and st.last_s == -math.inf
    assert st.due(0.0) and st.due(-1e9)
    assert st.send(Setpoint(0.3, 0.05, 1.0, 0.6), PX4, 1.0, guided=True,
                   roll_limit_rad=0.5) is None
    (m,) = sent(s)
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask == PX4.type_mask
    assert m.time_boot_ms == 1000 and m.thrust == pytest.approx(0.6)
    assert roll_pitch_yaw(m.q) == pytest.approx((0.3, 0.05, 1.0), abs=1e-6)
    assert (m.target_system, m.target_component) == (1, 1)
    assert st.last_s == 1.0 and list(st.times) == [1.0] and st.times.maxlen == 64
    assert (counters.setpoints_sent, counters.setpoints_outside_guided,
            counters.prestream_setpoints, counters.wings_level_setpoints) == (1, 0, 0, 0)
    assert not st.due(1.0499) and st.due(1.05)
    assert not st.due(1.02, 0.6) and st.due(1.03, 0.6)
    st.send(Setpoint(0.0, 0.0, 0.0, 0.0), ARDUPLANE, 1.1, guided=False, roll_limit_rad=0.5,
            prestream=True)
    assert sent(s)[0].type_mask == ARDUPLANE.type_mask
    assert (counters.setpoints_sent, counters.setpoints_outside_guided,
            counters.prestream_setpoints) == (2, 0, 1)
    st.send(Setpoint(0.0, 0.0, 0.0, 0.0), ARDUPLANE, 1.2, guided=False, roll_limit_rad=0.5,
            wings_level=True)
    assert (counters.setpoints_sent, counters.setpoints_outside_guided,
            counters.wings_level_setpoints, counters.prestream_setpoints) == (3, 1, 1, 1)
    st.send(Setpoint(0.0, 0.0, 0.0, 0.0), ARDUPLANE, 1.3, guided=True, roll_limit_rad=0.5,
            wings_level=True)
    assert (counters.setpoints_sent, counters.setpoints_outside_guided,
            counters.wings_level_setpoints) == (4, 1, 2)


@pytest.mark.parametrize("sp, why", [(Setpoint(0.6, 0.0, 0.0, 0.5), "roll 34.4 deg beyond "
                                                                     "the bank limit"),
                                     (Setpoint(math.nan, 0.0, 0.0, 0.5), "roll not finite"),
                                     (Setpoint(0.1, 0.0, 0.0, 1.5), "thrust 1.5 outside 0..1")])
def test_a_setpoint_that_fails_its_check_is_never_sent(sp, why) -> None:
    s, counters = linked_session(), CompanionCounters()
    st = SetpointStream(s, counters, 25.0)
    assert st.send(sp, PX4, 2.0, guided=True, roll_limit_rad=0.5) == why
    assert sent(s) == [] and st.last_s == -math.inf and list(st.times) == []
    assert counters.setpoints_refused == 1 and counters.setpoints_sent == 0


# -- the core, through frames ------------------------------------------------------------------
# A straight leg north from home (0, 0) to (3000, 0) m, 100 m up; the aircraft flies north at
# 20 m/s, EAST_M east of the leg. Cruise 25 m/s (the default): the engage checks want at least
# 30 m above home and 0.75 x 25 m/s (config defaults).

LEG = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
EAST_M = 40.0


# -- path tracking -----------------------------------------------------------------------------

def local(*segments, seqs=None, exits=()) -> LocalMission:
    return LocalMission(Mission(tuple(segments)), tuple(seqs or range(1, len(segments) + 1)),
                        F, exits)


def test_tracker_wind_estimate_is_a_low_pass_of_ground_minus_air_velocity() -> None:
    tr = PathTracker(LqrLaw(), BankLimits())
    assert tr.wind_ne_m_s == (0.0, 0.0)
    # nose north at 20 m/s, ground 22 north, 3 east: wind (2, 3); 1 s of the 5 s low-pass
    tr.observe_wind((22.0, 3.0), 0.0, 20.0, 25.0, 1.0)
    assert tr.wind_ne_m_s == pytest.approx((2.0 / WIND_TAU_S, 3.0 / WIND_TAU_S))
    for _ in range(200):
        tr.observe_wind((22.0, 3.0), 0.0, 20.0, 25.0, 1.0)
    assert tr.wind_ne_m_s == pytest.approx((2.0, 3.0), abs=1e-9)
    # nose east (yaw 90 deg): the air velocity is east
    east = PathTracker(LqrLaw(), BankLimits())
    east.observe_wind((1.0, 25.0), math.pi / 2, 20.0, 25.0, 10.0)  # dt beyond tau: a = 1
    assert east.wind_ne_m_s == pytest.approx((1.0, 5.0))
    # a negative dt does nothing
    east.observe_wind((9.0, 9.0), 0.0, 20.0, 25.0, -1.0)
    assert east.wind_ne_m_s == pytest.approx((1.0, 5.0))


def test_tracker_wind_from_a_bad_airspeed_decays_and_is_held_within_1_5_airspeeds() -> None:
    tr = PathTracker(LqrLaw(), BankLimits())
    tr.observe_wind((22.0, 3.0), 0.0, 20.0, 25.0, 100.0)
    assert tr.wind_ne_m_s == pytest.approx((2.0, 3.0))
    tr.observe_wind((22.0, 3.0), 0.0, 14.9, 25.0, 100.0)  # below 60% of cruise: none
    assert tr.wind_ne_m_s == (0.0, 0.0)
    ok = PathTracker(LqrLaw(), BankLimits())
    ok.observe_wind((17.0, 0.0), 0.0, 15.0, 25.0, 100.0)  # exactly 60%: believed
    assert ok.wind_ne_m_s == pytest.approx((2.0, 0.0))
    for bad in (math.nan, math.inf):
        t2 = PathTracker(LqrLaw(), BankLimits())
        t2.observe_wind((22.0, 3.0), 0.0, bad, 25.0, 100.0)
        assert t2.wind_ne_m_s == (0.0, 0.0)
        t3 = PathTracker(LqrLaw(), BankLimits())
        t3.observe_wind((22.0, 3.0), bad, 20.0, 25.0, 100.0)
        assert t3.wind_ne_m_s == (0.0, 0.0)
    # ground 100 m/s north, nose south at 20: 120 m/s of "wind" held to 30 m/s, same direction
    cap = PathTracker(LqrLaw(), BankLimits())
    cap.observe_wind((100.0, 0.0), math.pi, 20.0, 25.0, 100.0)
    assert cap.wind_ne_m_s == pytest.approx((30.0, 0.0))
    cap.observe_wind((0.0, 29.0), math.pi / 2, 20.0, 25.0, 100.0)  # 9 m/s: not capped
    assert cap.wind_ne_m_s == pytest.approx((0.0, 9.0))


def test_tracker_update_is_the_guidance_step_on_the_leg_flown() -> None:
    law, bank = LqrLaw(), BankLimits()
    m = local(Leg(0.0, 0.0, 1000.0, 0.0), Leg(1000.0, 0.0, 1000.0, 1000.0))
    tr = PathTracker(law, bank)
    assert tr.leg == 0 and tr.memory == 0.0 and tr.result is None and tr.completed is None
    # not commanding: the previous bank is the one flown
    assert tr.update(m, 1, (100.0, 30.0), (20.0, 0.0), 0.04, 0.1, False) is False
    ref = guidance_update(m.mission, 0, 100.0, 30.0, 20.0, 0.0, law, 0.0, 0.1, 0.04, bank)
    assert tr.result == ref and tr.memory == ref.memory
    # commanding: from the last command
    tr.update(m, 1, (101.0, 30.0), (20.0, 0.0), 0.04, 0.3, True)
    ref2 = guidance_update(m.mission, 0, 101.0, 30.0, 20.0, 0.0, law, ref.memory,
                           ref.bank_cmd_rad, 0.04, bank)
    assert tr.result == ref2
    # past the leg's end: the next leg, reported once
    assert tr.update(m, 1, (1001.0, 2.0), (20.0, 0.0), 0.04, 0.0, True) is True
    assert tr.leg == 1
    assert tr.update(m, 1, (1001.0, 3.0), (20.0, 0.0), 0.04, 0.0, True) is False
    # a new path restarts at its first leg, with no memory
    assert tr.update(m, 2, (1001.0, 4.0), (20.0, 0.0), 0.04, 0.0, False) is True
    assert tr.leg == 0 or tr.leg == 1
    fresh = PathTracker(law, bank)
    fresh.update(m, 2, (1001.0, 4.0), (20.0, 0.0), 0.04, 0.0, False)
    assert tr.result == fresh.result


def test_tracker_wind_and_turn_radius_reach_the_guidance() -> None:
    law, bank = L1Law(), BankLimits()
    m = local(Leg(0.0, 0.0, 1000.0, 0.0), Leg(1000.0, 0.0, 1000.0, 1000.0))
    tr = PathTracker(law, bank, turn_radius_m=50.0)
    tr.observe_wind((22.0, 3.0), 0.0, 20.0, 25.0, 100.0)
    tr.update(m, 1, (100.0, 30.0), (22.0, 3.0), 0.04, 0.0, False)
    w = tr.wind_ne_m_s
    assert tr.result == guidance_update(m.mission, 0, 100.0, 30.0, 22.0, 3.0, law, 0.0, 0.0,
                                        0.04, bank, w[0], w[1], 50.0)


def test_tracker_feasibility_is_checked_once_per_path_and_wind_step() -> None:
    bank = BankLimits(limit_rad=math.radians(30.0))
    m = local(Orbit(0.0, 0.0, 60.0))  # R_min at 25 m/s and 30 deg: 110 m
    tr = PathTracker(LqrLaw(), bank)
    found = tr.infeasible(m, 1, 25.0)
    assert found and all(w.startswith("path[0]: ") for w in found)
    assert tr.infeasible(m, 1, 25.0) == ()  # said once
    assert tr.infeasible(m, 2, 25.0) == found  # a new path: again
    # the wind, nose north at 20 m/s (dt beyond the low-pass: taken whole)
    tr.observe_wind((21.9, 0.0), 0.0, 20.0, 25.0, 100.0)
    assert tr.infeasible(m, 2, 25.0) == ()  # the same 2 m/s step
    tr.observe_wind((20.0, 2.0), 0.0, 20.0, 25.0, 100.0)
    assert tr.infeasible(m, 2, 25.0) != ()  # the next step
    ok = local(Leg(0.0, 0.0, 1000.0, 0.0))
    assert PathTracker(LqrLaw(), bank).infeasible(ok, 1, 25.0) == ()
    calm = PathTracker(LqrLaw(), bank)
    calm.observe_wind((50.0, 0.0), 0.0, 20.0, 25.0, 100.0)  # 30 m/s: above the airspeed
    assert calm.infeasible(ok, 1, 25.0) and not calm.infeasible(ok, 2, 25.0)[0].startswith(
        "path[")


def test_tracker_loiter_exit_after_the_turns_then_the_next_leg() -> None:
    rule = LoiterExit("turns", turns=1.0)
    m = local(Orbit(0.0, 0.0, 100.0, clockwise=True), Leg(0.0, 100.0, 1000.0, 100.0),
              seqs=(2, 3), exits=(rule, None))
    tr = PathTracker(LqrLaw(), BankLimits())
    tr.update(m, 1, (100.0, 0.0), (0.0, 20.0), 0.04, 0.0, True)
    assert tr.leg == 0
    done_at = None
    prog = LoiterProgress()
    for k in range(1, 400):  # round the circle clockwise, 1 deg a step
        a = math.radians(k)
        ne = (100.0 * math.cos(a), 100.0 * math.sin(a))
        v = (-20.0 * math.sin(a), 20.0 * math.cos(a))
        prog, ref_done = loiter_step(rule, prog, 0.0, 0.0, 100.0, True, ne[0], ne[1], v[0],
                                     v[1], 100.0, 0.1 * k)
        if tr.loiter_exit(m, ne, v, 100.0, 0.1 * k):
            done_at = k
            break
        assert not ref_done
    assert done_at is not None and ref_done
    assert tr.leg == 1 and tr.completed == "1 turns" and tr.memory == 0.0
    # no rule (a leg): never
    assert tr.loiter_exit(m, (0.0, 100.0), (20.0, 0.0), 100.0, 99.0) is False
    # the last segment never completes into nothing
    last = local(Orbit(0.0, 0.0, 100.0), exits=(LoiterExit("time", time_s=0.0),))
    t2 = PathTracker(LqrLaw(), BankLimits())
    for k in range(5):
        assert t2.loiter_exit(last, (100.0, 0.0), (0.0, 20.0), 100.0, float(k)) is False
    assert t2.leg == 0


@pytest.mark.parametrize("rule, text", [(LoiterExit("time", time_s=2.5), "2.5 s"),
                                        (LoiterExit("alt", alt_m=120.4), "altitude 120 m")])
def test_tracker_loiter_exit_says_what_completed(rule, text) -> None:
    m = local(Orbit(0.0, 0.0, 100.0), Leg(0.0, 100.0, 1000.0, 100.0), exits=(rule, None))
    tr = PathTracker(LqrLaw(), BankLimits())
    for k in range(200):
        if tr.loiter_exit(m, (100.0, 0.0), (0.0, 20.0), 121.0, 0.1 * k):
            break
    assert tr.leg == 1 and tr.completed == text


def test_tracker_follows_the_autopilots_item() -> None:
    m = local(Leg(0.0, 0.0, 1000.0, 0.0), Leg(1000.0, 0.0, 1000.0, 1000.0),
              Leg(1000.0, 1000.0, 0.0, 1000.0), seqs=(2, 3, 5))
    tr = PathTracker(LqrLaw(), BankLimits())
    assert tr.follow_autopilot(m, 2) is False  # the leg flown already
    assert tr.follow_autopilot(m, 4) is False  # not a leg's end
    assert tr.follow_autopilot(m, 5) is True and tr.leg == 2 and tr.memory == 0.0
    assert tr.follow_autopilot(m, 5) is False
    assert tr.follow_autopilot(m, 3) is True and tr.leg == 1
    assert tr.follow_autopilot(m, 2) is True and tr.leg == 0


# -- the path keeper ---------------------------------------------------------------------------

def keeper(source: str = "autopilot", **cfg) -> tuple[PathKeeper, MavlinkSession, Said]:
    s, said = linked_session(), Said()
    return PathKeeper(CompanionConfig(path_source=source, **cfg), s, said), s, said


def requests_list(s: MavlinkSession) -> int:
    return sum(m.get_type() == "MISSION_REQUEST_LIST" for m in sent(s))


HOME_LL = F.to_geodetic(0.0, 0.0, 0.0)[:2]
CORNER = (wp(0, 0, 0), wp(1, 1000, 0), wp(2, 1000, 1000))


def test_keeper_reads_the_autopilot_mission_and_anchors_on_its_home_item() -> None:
    k, s, said = keeper()
    assert k.frame is None and k.mission is None and k.generation == 0 and k.mission_total is None
    k.on_autopilot(1.0)
    assert requests_list(s) == 1 and said.lines == []
    k.on_downloaded(LEG)
    lat, lon = HOME_LL
    assert said.lines == [(f"home at {lat:.7f} {lon:.7f}: the local frame is anchored there",
                           False), ("autopilot mission: 3 items, 1 segments", False)]
    assert k.mission_total == 3 and k.generation == 1
    assert k.frame is not None and k.frame.to_ned(lat, lon, 100.0) == pytest.approx(
        (0.0, 0.0, 0.0), abs=1e-6)
    seg = k.mission.mission.segments[0]
    end = LocalFrame(lat, lon, 100.0).to_ned(LEG[2].lat_deg, LEG[2].lon_deg, 100.0)
    assert (seg.n1_m, seg.e1_m, seg.n2_m, seg.e2_m) == pytest.approx(
        (0.0, 0.0, end[0], end[1]), abs=1e-6)
    k.on_downloaded(LEG)  # the same path again keeps the leg
    assert k.generation == 1
    # HOME_POSITION at the same place: nothing; moved 200 m east: re-anchored and rebuilt
    assert k.on_home(HomePosition(lat, lon, 584.0)) is False
    lat2, lon2, _ = F.to_geodetic(0.0, 200.0, 0.0)
    assert k.on_home(HomePosition(lat2, lon2, 584.0)) is True
    assert said.texts[-2] == (f"home moved to {lat2:.7f} {lon2:.7f}: the local frame is "
                              "anchored there")
    assert said.texts[-1] == "autopilot mission: 3 items, 1 segments"
    seg = k.mission.mission.segments[0]
    # within 1e-7 deg of the fix and the home (measured 4.5 mm)
    assert (seg.n1_m, seg.e1_m) == pytest.approx((0.0, -200.0), abs=0.01)
    assert k.generation == 2
    assert k.ne_of(gfix(lat=lat, lon=lon)) == pytest.approx((0.0, -200.0), abs=0.01)


def test_keeper_waits_for_a_valid_home_before_building_the_path() -> None:
    k, s, said = keeper()
    k.set_rules(PX4_RULES)
    k.on_autopilot(0.0)
    k.on_downloaded(CORNER)  # PX4: no home item; no HOME_POSITION yet
    assert k.mission is None and k.frame is None
    assert said.lines == [("autopilot mission: 3 items; waiting for a valid home to anchor "
                           "the path", False)]
    assert k.on_home(HomePosition(0.0, 0.0, 0.0)) is False  # lat 0 / lon 0: no home
    assert k.on_home(HomePosition(*HOME_LL, math.nan)) is False
    assert k.on_home(HomePosition(*HOME_LL, 584.0)) is True
    assert k.mission is not None and k.generation == 1
    # PX4 flies seq 0: three points, two legs
    assert len(k.mission.mission.segments) == 2
    assert said.texts[-1] == "autopilot mission: 3 items, 2 segments"


def test_keeper_home_item_of_zero_is_no_anchor() -> None:
    k, s, said = keeper()
    items = (MissionItem(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0),
             *LEG[1:])
    k.on_downloaded(items)
    assert k.frame is None and k.mission is None
    assert said.texts == ["autopilot mission: 3 items; waiting for a valid home to anchor "
                          "the path"]


def test_keeper_mission_file_is_anchored_on_its_own_home() -> None:
    k, s, said = keeper("items", mission_items=CORNER)
    k.set_rules(PX4_RULES)  # a file is ArduPilot-numbered whatever the autopilot
    k.on_autopilot(0.0)
    assert requests_list(s) == 0
    assert said.lines == [("mission file: 3 items, 1 segments", False)]  # home not flown
    assert k.frame is not None and k.generation == 1
    lat2, lon2, _ = F.to_geodetic(0.0, 500.0, 0.0)
    assert k.on_home(HomePosition(lat2, lon2, 584.0)) is False
    assert k.ne_of(gfix(lat=HOME_LL[0], lon=HOME_LL[1])) == pytest.approx((0.0, 0.0), abs=1e-6)
    k.on_mission_ack(MissionAck(1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert requests_list(s) == 0  # a file is not read again from the autopilot


def test_keeper_mission_file_without_a_home_waits_for_home_position() -> None:
    items = (MissionItem(0, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0),
             *LEG[1:])
    k, s, said = keeper("items", mission_items=items)
    k.on_autopilot(0.0)
    assert k.frame is None and k.mission is None
    assert k.on_home(HomePosition(*HOME_LL, 584.0)) is True
    assert k.mission is not None and said.texts[-1] == "mission file: 3 items, 1 segments"


def test_keeper_config_path_in_its_origin_or_at_the_first_fix() -> None:
    path = Mission((Leg(0.0, 0.0, 500.0, 0.0),))
    lat, lon = HOME_LL
    k, s, said = keeper("mission", local_mission=path, origin=(lat, lon, 584.0))
    assert k.frame is not None
    k.on_autopilot(0.0)
    assert requests_list(s) == 0 and said.lines == [("path from the config", False)]
    assert k.mission.mission == path and k.generation == 1
    assert k.on_home(HomePosition(*F.to_geodetic(0.0, 300.0, 0.0)[:2], 584.0)) is False
    k.on_first_fix(gfix(lat=0.001, lon=0.001))
    assert k.ne_of(gfix(lat=lat, lon=lon)) == pytest.approx((0.0, 0.0), abs=1e-6)
    # no origin: the first fix's home (its altitude minus its height above home)
    k2, _, said2 = keeper("mission", local_mission=path)
    k2.on_autopilot(0.0)
    assert k2.mission is None and k2.frame is None and said2.lines == []
    n, e = 100.0, 50.0
    la, lo, _ = F.to_geodetic(n, e, 0.0)
    k2.on_first_fix(gfix(lat=la, lon=lo, alt=700.0, rel=100.0))
    assert k2.frame.to_ned(la, lo, 600.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    assert k2.mission.mission == path and said2.texts == ["path from the config"]
    k2.on_first_fix(gfix(lat=HOME_LL[0], lon=HOME_LL[1]))  # only the first
    assert k2.ne_of(gfix(lat=la, lon=lo)) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert k2.generation == 1
    # an autopilot path is never anchored at a fix
    k3, _, _ = keeper()
    k3.on_first_fix(gfix())
    assert k3.frame is None


def test_keeper_reads_again_when_the_mission_changes_or_the_download_fails() -> None:
    k, s, said = keeper()
    k.on_autopilot(0.0)
    sent(s)
    k.on_mission_ack(MissionAck(1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert requests_list(s) == 0  # a download is already running
    k.on_downloaded(LEG)
    # the session still runs the first download: one with nothing active is what counts
    s2 = linked_session()
    k2 = PathKeeper(CompanionConfig(), s2, Said())
    k2.on_downloaded(LEG)
    k2.on_mission_ack(MissionAck(255, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION), 2.0)
    assert requests_list(s2) == 1
    assert k2.notify.texts[-1] == ("the autopilot's mission changed (a mission upload to "
                                   "system 255 was accepted): reading it again")
    k3, s3, said3 = keeper()
    k3.on_downloaded(LEG)
    k3.on_mission_ack(MissionAck(1, M.MAV_MISSION_ERROR, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert requests_list(s3) == 0
    # MISSION_CURRENT implying another count (ArduPilot's total leaves home out)
    k3.on_mission_current(MissionCurrent(1, 2, None), 1.0)
    assert requests_list(s3) == 0  # 2 + home = the 3 held
    k3.on_mission_current(MissionCurrent(1, 5, None), 2.0)
    assert requests_list(s3) == 1
    assert said3.texts[-1] == ("the autopilot's mission changed (MISSION_CURRENT implies 6 "
                               "items, 3 held): reading it again")
    k4, s4, said4 = keeper()
    k4.on_download_failed("timed out", 3.0)
    assert said4.lines == [("mission download failed: timed out; retrying", False)]
    assert requests_list(s4) == 1


def test_keeper_refuses_an_unflyable_or_empty_mission_with_the_reason() -> None:
    k, s, said = keeper()
    k.on_downloaded(())
    assert said.lines == [("autopilot mission is empty: nothing to fly", False)]
    assert k.mission_total == 0 and k.mission is None
    k.on_downloaded(LEG)
    bad = (LEG[0], LEG[1], wp(2, 0, 1))  # a 1 m leg
    k.on_downloaded(bad)
    assert k.mission is None and k.generation == 1
    text, gcs = said.lines[-1]
    assert gcs and text.startswith("refusing the path, not engaging: autopilot mission: ")


def test_keeper_ne_of_needs_a_frame_and_a_finite_position() -> None:
    k, s, said = keeper()
    assert k.ne_of(gfix()) is None
    k.on_downloaded(LEG)
    la, lo, _ = F.to_geodetic(120.0, -40.0, 0.0)
    # F is 484 m higher than home (item 0 at 100 m): its metres are 1.6 mm longer here
    assert k.ne_of(gfix(lat=la, lon=lo)) == pytest.approx((120.0, -40.0), abs=3e-3)
    for bad in ({"lat": math.nan}, {"lon": math.inf}, {"alt": math.nan}):
        assert k.ne_of(gfix(**bad)) is None


def test_more_edges_of_the_gate_the_stream_and_the_shaper() -> None:
    # a fresh gate: the very first fix refused is the first of its run
    g = FixGate(FS)
    v = g.check(gfix(ve=99.0), None, 0.0)
    assert v.first and g.rejected_in_a_row == 1
    # the jump is measured in both axes from the last believed fix
    g2 = FixGate(FS)
    g2.check(gfix(), (0.0, 300.0), 0.0)
    assert g2.check(gfix(), (0.0, 399.0), 0.0) == ACCEPTED  # 99 m east
    assert g2.check(gfix(), (0.0, 500.0), 0.0).rejection is Rejection.JUMP  # 101 m east
    # binary-exact periods: due at exactly one period (16 Hz: 0.0625 s)
    s, counters = linked_session(), CompanionCounters()
    st = SetpointStream(s, counters, 16.0)
    assert st.send(Setpoint(0.0, 0.0, 0.0, 0.0), PX4, 1.0, guided=True,
                   roll_limit_rad=0.5) is None
    assert st.due(1.0625) and not st.due(1.0624)
    assert st.due(1.03125, 0.5) and not st.due(1.03124, 0.5)
    for k in range(2):
        st.send(Setpoint(0.0, 0.0, 0.0, 0.0), PX4, 2.0 + k, guided=False, roll_limit_rad=0.5)
        st.send(Setpoint(0.0, 0.0, 0.0, 0.0), PX4, 2.5 + k, guided=False, roll_limit_rad=0.5,
                prestream=True)
        st.send(Setpoint(0.9, 0.0, 0.0, 0.0), PX4, 2.7 + k, guided=True, roll_limit_rad=0.5)
    assert (counters.setpoints_outside_guided, counters.prestream_setpoints,
            counters.setpoints_refused, counters.setpoints_sent) == (2, 2, 2, 5)
    # a PX4 hold never engaged holds the height it is at
    sh = Shaper(20.0, None)
    view = VehicleView(airspeed_m_s=20.0, rel_alt_m=60.0)
    out = pi_hold(60.0, 0.0, 20.0, 60.0, 20.0, 0.0, sh.trims, PiGains(), PiState(), 0.0)
    assert sh.shape(0.1, view, PX4, 1.0) == Setpoint(0.1, out.pitch_rad, 0.0, out.throttle)


# -- feasibility -------------------------------------------------------------------------------

def item(seq: int, lat: float, lon: float, alt: float = 100.0,
         cmd: int = M.MAV_CMD_NAV_WAYPOINT, p2: float = 0.0, p3: float = 0.0) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 1, 0.0, p2, p3, 0.0, lat,
                       lon, alt)


def refusal(items, home_item: bool = True, check_home: bool = True) -> str:
    with pytest.raises(InputError) as exc:
        check_item_list(items, "m.plan", home_item, check_home)
    return str(exc.value)


def test_item_checks_say_which_item_and_why() -> None:
    home = item(0, 47.0, 8.0)
    assert refusal(()) == "m.plan: no navigation items (waypoints or loiters): it is empty"
    assert refusal((home,)) == "m.plan: no navigation items (waypoints or loiters): home only"
    assert refusal((item(0, 47.0, 8.0, cmd=M.MAV_CMD_DO_JUMP),), home_item=False) == (
        "m.plan: no navigation items (waypoints or loiters)")
    assert refusal((home, item(2, 47.1, 8.0))) == (
        "m.plan: item 1 has seq 2: sequence numbers must run 0, 1, 2, ... in order")
    assert refusal((item(0, math.nan, 8.0), item(1, 47.1, 8.0))) == (
        "m.plan: home (item 0): latitude, longitude or altitude is not a number "
        "(nan, 8.0, 100.0)")
    assert refusal((home, item(1, 47.1, 8.0, alt=math.inf))) == (
        "m.plan: item 1: latitude, longitude or altitude is not a number (47.1, 8.0, inf)")
    assert refusal((home, item(1, 47.1, math.nan))).startswith("m.plan: item 1: latitude")
    assert refusal((home, item(1, 95.0, 8.0))) == (
        "m.plan: item 1 at lat 95 lon 8: outside -90..90 / -180..180")
    for lat, lon in ((-90.5, 8.0), (47.0, 180.5), (47.0, -180.5)):
        assert "outside -90..90 / -180..180" in refusal((home, item(1, lat, lon)))
    assert refusal((home, item(1, 0.0, 0.0))) == (
        "m.plan: item 1 at lat 0 lon 0: no position (a null?)")
    assert refusal((item(0, 0.0, 0.0), item(1, 47.1, 8.0))).startswith(
        "m.plan: home (item 0) at lat 0 lon 0")


def test_item_checks_accept_the_edges_and_skip_what_is_not_flown() -> None:
    ok = (item(0, 47.0, 8.0), item(1, 90.0, 180.0), item(2, -90.0, -180.0),
          item(3, 0.0, 0.0, cmd=M.MAV_CMD_NAV_TAKEOFF),  # ArduPlane ignores its position
          item(4, 0.0, 0.0, cmd=M.MAV_CMD_DO_JUMP), item(5, 0.0, 1e-7), item(6, 1e-7, 0.0),
          item(7, 47.0, 8.0, cmd=M.MAV_CMD_NAV_LOITER_UNLIM))
    check_item_list(ok, "m.plan")
    # home from elsewhere (HOME_POSITION): item 0 may read 0 / 0
    check_item_list((item(0, 0.0, 0.0), item(1, 47.1, 8.0)), "m", check_home=False)
    # PX4: no home item, seq 0 is flown and checked
    assert refusal((item(0, 0.0, 0.0), item(1, 47.1, 8.0)), home_item=False).startswith(
        "m.plan: home (item 0) at lat 0 lon 0")
    check_item_list((item(0, 47.0, 8.0),), "m", home_item=False)
    # a loiter is a navigation item: a mission of home and one loiter is flyable
    check_item_list((item(0, 47.0, 8.0), item(1, 47.0, 8.0, cmd=M.MAV_CMD_NAV_LOITER_TURNS)),
                    "m")
    assert refusal((item(0, 47.0, 8.0), item(1, 0.0, 0.0, cmd=M.MAV_CMD_NAV_LOITER_TIME)))\
        == "m.plan: item 1 at lat 0 lon 0: no position (a null?)"


def test_check_items_builds_the_path_in_homes_frame_or_the_one_given() -> None:
    lm = check_items(LEG, "m", speed_m_s=25.0, bank_limit_rad=math.radians(35.0),
                     loiter_radius_m=80.0)
    seg = lm.mission.segments[0]
    home = LocalFrame(LEG[0].lat_deg, LEG[0].lon_deg, LEG[0].alt_m)
    end = home.to_ned(LEG[2].lat_deg, LEG[2].lon_deg, 100.0)
    assert (seg.n2_m, seg.e2_m) == pytest.approx((end[0], end[1]), abs=1e-6)
    assert lm.item_seq == (2,)
    shifted = LocalFrame(*F.to_geodetic(-100.0, 0.0, 0.0)[:2], 100.0)
    lm2 = check_items(LEG, "m", speed_m_s=25.0, bank_limit_rad=math.radians(35.0),
                      loiter_radius_m=80.0, frame=shifted)
    assert lm2.mission.segments[0].n1_m == pytest.approx(100.0, abs=0.01)
    # R_min = V^2 / (g tan 35 deg) = 91 m at 25 m/s; the default loiter radius stands for 0
    orbit = (*LEG[:2], item(2, LEG[1].lat_deg, LEG[1].lon_deg, cmd=M.MAV_CMD_NAV_LOITER_UNLIM))
    with pytest.raises(InputError, match="orbit radius 80 m is tighter than R_min = 91 m"):
        check_items(orbit, "m", speed_m_s=25.0, bank_limit_rad=math.radians(35.0),
                    loiter_radius_m=80.0)
    assert isinstance(check_items(orbit, "m", speed_m_s=25.0, bank_limit_rad=math.radians(35.0),
                                  loiter_radius_m=92.0).mission.segments[-1], Orbit)
    with pytest.raises(InputError, match="longer than max_leg_m = 2000 m"):
        check_items(LEG, "m", speed_m_s=25.0, bank_limit_rad=0.6, loiter_radius_m=80.0,
                    limits=PathLimits(max_leg_m=2000.0))
    # PX4's rules: seq 0 flown
    assert len(check_items(CORNER, "m", speed_m_s=25.0, bank_limit_rad=0.6, loiter_radius_m=80,
                           rules=PX4_RULES).mission.segments) == 2
    assert len(check_items(CORNER, "m", speed_m_s=25.0, bank_limit_rad=0.6,
                           loiter_radius_m=80).mission.segments) == 1


def test_path_from_items_never_raises_and_says_why() -> None:
    home = LocalFrame(LEG[0].lat_deg, LEG[0].lon_deg, LEG[0].alt_m)
    assert path_from_items((), home, 80.0, 25.0, 0.6, "what") == PathVerdict(
        None, "what is empty: nothing to fly")
    assert path_from_items(LEG, None, 80.0, 25.0, 0.6, "what") == PathVerdict(
        None, "what: 3 items; waiting for a valid home to anchor the path")
    v = path_from_items(LEG, home, 80.0, 25.0, 0.6, "what")
    assert v.notice == "what: 3 items, 1 segments" and v.gcs is False
    assert v.mission == check_items(LEG, "what", speed_m_s=25.0, bank_limit_rad=0.6,
                                    loiter_radius_m=80.0, frame=home)
    bad = path_from_items(LEG, home, 80.0, 25.0, 0.6, "what", limits=PathLimits(max_leg_m=10))
    assert bad.mission is None and bad.gcs is True
    assert bad.notice.startswith("refusing the path, not engaging: what: path[0] is a 3.0 km "
                                 "leg")
    orbit = (*LEG[:2], item(2, LEG[1].lat_deg, LEG[1].lon_deg, cmd=M.MAV_CMD_NAV_LOITER_UNLIM))
    # the loiter radius, speed, bank limit and rules reach the check
    assert path_from_items(orbit, home, 80.0, 25.0, math.radians(35.0), "o").mission is None
    assert path_from_items(orbit, home, 92.0, 25.0, math.radians(35.0), "o").mission
    assert path_from_items(orbit, home, 80.0, 20.0, math.radians(35.0), "o").mission
    assert path_from_items(orbit, home, 80.0, 25.0, math.radians(40.0), "o").mission
    px4 = path_from_items(CORNER, home, 80.0, 25.0, 0.6, "p", PX4_RULES)
    assert px4.notice == "p: 3 items, 2 segments"


# -- airborne: never on the ground, only after the take-off --------------------------------------

def watch(**cfg) -> AirborneWatch:
    return AirborneWatch(EngageConfig(**cfg))


FLYING = dict(height_m=100.0, airspeed_m_s=22.0, climb_m_s=0.0, cruise_airspeed_m_s=25.0,
              mode_name="LOITER")


def why(w: AirborneWatch, **kw) -> GroundReason | None:
    return w.why_not(**{**FLYING, **kw})


def test_airborne_landed_state_decides_first_and_undefined_is_ignored() -> None:
    w = watch()
    assert w.landed_state is None and not w.on_ground() and why(w) is None
    for state, reason in ((M.MAV_LANDED_STATE_ON_GROUND, GroundReason.LANDED),
                          (M.MAV_LANDED_STATE_TAKEOFF, GroundReason.TAKING_OFF),
                          (M.MAV_LANDED_STATE_LANDING, GroundReason.LANDING)):
        w.on_landed_state(state)
        assert w.landed_state == state and why(w) is reason
    assert not w.on_ground()  # LANDING: not on the ground yet
    w.on_landed_state(M.MAV_LANDED_STATE_ON_GROUND)
    assert w.on_ground()
    w.on_landed_state(M.MAV_LANDED_STATE_UNDEFINED)  # ignored: still on the ground
    assert w.on_ground() and why(w) is GroundReason.LANDED
    w.on_landed_state(M.MAV_LANDED_STATE_IN_AIR)
    assert not w.on_ground() and why(w) is None
    assert why(w, height_m=0.0) is GroundReason.LOW  # in air says nothing of the height


def test_airborne_height_and_airspeed_margins() -> None:
    w = watch(min_height_m=30.0, min_airspeed_frac=0.75)
    assert why(w, height_m=30.0) is None and why(w, height_m=29.99) is GroundReason.LOW
    assert why(w, height_m=math.nan) is GroundReason.LOW
    assert why(w, airspeed_m_s=18.75) is None  # 0.75 x 25
    assert why(w, airspeed_m_s=18.74) is GroundReason.SLOW
    assert why(w, airspeed_m_s=math.nan) is GroundReason.SLOW
    assert why(w, height_m=0.0, airspeed_m_s=0.0) is GroundReason.LOW  # the first reason
    assert why(watch(min_height_m=5.0), height_m=6.0) is None
    assert why(watch(min_airspeed_frac=0.5), airspeed_m_s=13.0) is None


def test_airborne_in_the_mission_mode_waits_for_the_take_off_item() -> None:
    takeoff = (wp(0, 0, 0), wp(1, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(2, 1000, 0))
    w = watch()
    w.on_items(takeoff)
    assert w.takeoff_seq == 1
    assert why(w, mode_name="AUTO") is GroundReason.TAKEOFF_ITEM  # no MISSION_CURRENT yet
    assert why(w, mode_name="AUTO_MISSION") is GroundReason.TAKEOFF_ITEM
    assert why(w, mode_name="LOITER") is None  # another mode: not the mission's take-off
    w.on_mission_current(MissionCurrent(1, 3))  # flying the take-off item
    assert why(w, mode_name="AUTO") is GroundReason.TAKEOFF_ITEM
    w.on_mission_current(MissionCurrent(2, 3))  # past it
    assert why(w, mode_name="AUTO") is None
    w.on_mission_current(MissionCurrent(0, 3))  # a restarted mission: not past it any more
    assert why(w, mode_name="AUTO") is GroundReason.TAKEOFF_ITEM
    # PX4 flies seq 0: a take-off at seq 0
    px4 = watch()
    px4.on_items((wp(0, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(1, 1000, 0)), home_item=False)
    assert px4.takeoff_seq == 0
    px4.on_mission_current(MissionCurrent(0, 2))
    assert why(px4, mode_name="AUTO_MISSION") is GroundReason.TAKEOFF_ITEM
    # no take-off first: nothing to wait for
    plain = watch()
    plain.on_items(LEG)
    assert plain.takeoff_seq is None and why(plain, mode_name="AUTO") is None
    assert takeoff_seq((wp(0, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(1, 1000, 0))) is None
    assert takeoff_seq(()) is None


def test_airborne_in_a_take_off_mode_waits_for_the_climb_out() -> None:
    w = watch(climb_done_m_s=1.0)
    for mode in ("TAKEOFF", "AUTO_TAKEOFF"):
        assert why(w, mode_name=mode, climb_m_s=3.0) is GroundReason.CLIMBING
        assert why(w, mode_name=mode, climb_m_s=1.0) is GroundReason.CLIMBING
        assert why(w, mode_name=mode, climb_m_s=math.nan) is GroundReason.CLIMBING
        assert why(w, mode_name=mode, climb_m_s=0.99) is None
        assert why(w, mode_name=mode, climb_m_s=-2.0) is None
    assert why(w, mode_name="LOITER", climb_m_s=5.0) is None
    assert why(watch(climb_done_m_s=4.0), mode_name="TAKEOFF", climb_m_s=3.0) is None


# -- the core: what the operator hears -----------------------------------------------------------


def test_rate_over_the_last_two_seconds() -> None:
    assert rate_hz(deque(), 5.0) == 0.0
    assert rate_hz(deque([4.0]), 5.0) == 0.0  # one event: no rate
    assert rate_hz(deque([1.0, 2.0]), 2.0) == 1.0  # two: one interval
    assert rate_hz(deque([0.0, 1.0, 1.5, 2.0]), 2.0) == 1.5  # 2 s old still counts
    assert rate_hz(deque([-0.5, 0.0, 1.0, 2.0]), 2.0) == 1.0  # older: not
    assert rate_hz(deque([1.5, 2.0]), 2.0) == 2.0
    assert rate_hz(deque([2.0, 2.0]), 2.0) == pytest.approx(1e6)  # never a division by 0


def test_tracker_follows_a_shorter_new_mission_from_a_leg_beyond_its_end() -> None:
    long = local(*(Leg(0.0, 100.0 * k, 0.0, 100.0 * (k + 1)) for k in range(4)),
                 seqs=(1, 2, 3, 4))
    short = local(*(Leg(0.0, 100.0 * k, 0.0, 100.0 * (k + 1)) for k in range(3)),
                  seqs=(1, 2, 3))
    tr = PathTracker(LqrLaw(), BankLimits())
    assert tr.follow_autopilot(long, 4) and tr.leg == 3
    assert tr.follow_autopilot(short, 2) and tr.leg == 1


def test_keeper_frame_model_and_reread_notices_stay_off_the_gcs() -> None:
    k, _, _ = keeper(geodesy="spherical")
    k.on_downloaded(LEG)
    assert k.frame.model == "spherical"
    lat2, lon2, _ = F.to_geodetic(0.0, 200.0, 0.0)
    k.on_home(HomePosition(lat2, lon2, 584.0))
    assert k.frame.model == "spherical"
    k2, s2, said2 = keeper()
    k2.on_downloaded(LEG)
    sent(s2)
    k2.on_mission_ack(MissionAck(255, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION), 2.0)
    assert said2.lines[-1][1] is False


# -- the mission watch: when the autopilot's mission or home changed ------------------------------

def test_valid_position_refuses_the_null_island_and_beyond_the_globe() -> None:
    assert valid_position(47.0, 8.0) and valid_position(90.0, 180.0)
    assert valid_position(-90.0, -180.0) and valid_position(0.0, 1e-7)
    assert valid_position(1e-7, 0.0)
    for lat, lon in ((0.0, 0.0), (90.1, 0.0), (-90.1, 0.0), (0.0, 180.1), (0.0, -180.1),
                     (math.nan, 8.0), (47.0, math.inf)):
        assert not valid_position(lat, lon)


def test_watch_asks_to_read_again_when_the_count_changes_once_per_signal() -> None:
    w = MissionWatch(ARDUPLANE_RULES)
    assert w.on_mission_current(MissionCurrent(1, 2, None)) is None  # nothing held yet
    assert w.last_signal is None
    w.on_items(LEG)
    assert w.held_count == 3
    assert w.on_mission_current(MissionCurrent(1, 2, None)) is None  # 2 + home: agrees
    assert w.last_signal == (3, None) and w.disagreements == 0
    assert w.on_mission_current(MissionCurrent(1, 4, None)) == (
        "MISSION_CURRENT implies 5 items, 3 held")
    assert w.disagreements == 1
    assert w.on_mission_current(MissionCurrent(2, 4, None)) is None  # the same signal: once
    assert w.disagreements == 1
    assert w.on_mission_current(MissionCurrent(2, 5, None)) == (
        "MISSION_CURRENT implies 6 items, 3 held")
    assert w.disagreements == 2
    w.on_items(LEG)
    assert w.on_mission_current(MissionCurrent(2, 2, None)) is None


def test_watch_px4_mission_id_changes_ask_to_read_again() -> None:
    w = MissionWatch(PX4_RULES)
    w.on_items(LEG)
    assert w.on_mission_current(MissionCurrent(0, 3, 0xAB)) is None  # first sight, agrees
    assert w.on_mission_current(MissionCurrent(0, 3, 0xAB)) is None
    assert w.on_mission_current(MissionCurrent(0, 3, 0xCD)) == "mission id 0xab -> 0xcd"
    assert w.disagreements == 0
    assert w.on_mission_current(MissionCurrent(0, 3, None)) is None  # no id: nothing to tell
    assert w.on_mission_current(MissionCurrent(0, 3, 0xEF)) is None  # from "no id": no change
    assert w.on_mission_current(MissionCurrent(0, 0, 0x11)) == "mission id 0xef -> 0x11"
    assert w.on_mission_current(MissionCurrent(0, 65535, 0x11)) == (
        "MISSION_CURRENT implies 0 items, 3 held")


def test_watch_mission_ack_and_home() -> None:
    w = MissionWatch(ARDUPLANE_RULES)
    assert w.on_mission_ack(MissionAck(42, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)) \
        == "a mission upload to system 42 was accepted"
    assert w.on_mission_ack(MissionAck(42, M.MAV_MISSION_ERROR,
                                       M.MAV_MISSION_TYPE_MISSION)) is None
    assert w.on_mission_ack(MissionAck(42, M.MAV_MISSION_ACCEPTED,
                                       M.MAV_MISSION_TYPE_FENCE)) is None
    lat, lon = HOME_LL
    assert w.home is None
    assert not w.on_home(0.0, 0.0, 584.0) and not w.on_home(lat, lon, math.nan)
    assert w.on_home(lat, lon, 584.0) and w.home == (lat, lon, 584.0)
    assert not w.on_home(lat, lon, 584.0)  # the same home again (every HOME_POSITION)
    assert not w.on_home(lat, lon, 600.0)  # only the altitude: nothing moves
    la, lo, _ = F.to_geodetic(0.9, 0.0, 0.0)
    assert not w.on_home(la, lo, 584.0)  # within HOME_MOVED_M
    la, lo, _ = F.to_geodetic(0.0, 1.1, 0.0)
    assert w.on_home(la, lo, 584.0) and w.home == (la, lo, 584.0)
    assert HOME_MOVED_M == 1.0
    # ArduPilot's item 0 is home; PX4 has none; a list not starting at 0 has none either
    w2 = MissionWatch(ARDUPLANE_RULES)
    assert w2.home_from_items(LEG) and w2.home == (LEG[0].lat_deg, LEG[0].lon_deg, 100.0)
    assert not MissionWatch(PX4_RULES).home_from_items(LEG)
    assert not MissionWatch(ARDUPLANE_RULES).home_from_items(())
    assert not MissionWatch(ARDUPLANE_RULES).home_from_items(LEG[1:])


# -- adopting the autopilot's parameters --------------------------------------------------------

def test_adoption_reads_only_when_asked_and_once() -> None:
    said = Said()
    off = ParamsAdoption(CompanionConfig(read_autopilot_params=False), said)
    s = linked_session()
    assert off.state is ParamsState.OFF and off.refusal is None and off.values == {}
    assert off.start(s, "arduplane", 0.0) is False and sent(s) == []
    assert off.on_read(ParamsRead({"ROLL_LIMIT_DEG": 45.0}, ()), CompanionConfig(),
                       "arduplane") is None
    a = ParamsAdoption(CompanionConfig(), said)
    assert a.state is ParamsState.WAITING
    assert a.start(s, "arduplane", 0.0) is True and a.state is ParamsState.READING
    asked = sorted(m.param_id for m in sent(s) if m.get_type() == "PARAM_REQUEST_READ")
    assert asked == sorted(param_names("arduplane"))
    assert a.start(s, "arduplane", 1.0) is False and sent(s) == []  # once


def test_adoption_flies_the_autopilots_unset_values_and_refuses_beyond_its_limits() -> None:
    said = Said()
    cfg = CompanionConfig(unset=frozenset({"bank_limit", "cruise_airspeed"}))
    a = ParamsAdoption(cfg, said)
    a.start(linked_session(), "arduplane", 0.0)
    values = {"ROLL_LIMIT_DEG": 40.0, "AIRSPEED_CRUISE": 21.0, "WP_LOITER_RAD": 80.0}
    got = a.on_read(ParamsRead(values, ()), cfg, "arduplane")
    assert a.state is ParamsState.DONE and a.values == values and a.refusal is None
    assert got.bank.limit_rad == pytest.approx(math.radians(40.0))
    assert got.cruise_airspeed_m_s == 21.0 and got.default_loiter_radius_m == 80.0
    # the law's capture budget keeps its share of g tan(bank limit)
    acc = cfg.law.capture_accel_m_s2
    assert got.law.capture_accel_m_s2 == pytest.approx(
        acc * math.tan(math.radians(40.0)) / math.tan(cfg.bank.limit_rad))
    assert said.lines == [("bank limit 40 deg from the autopilot's ROLL_LIMIT_DEG", False),
                          ("cruise airspeed 21 m/s from the autopilot's AIRSPEED_CRUISE",
                           False)]
    assert a.on_read(ParamsRead(values, ()), cfg, "arduplane") is None  # once
    # a config beyond the autopilot's limit: refused, announced to the GCS as well
    said2 = Said()
    cfg2 = CompanionConfig(bank=BankLimits(limit_rad=math.radians(50.0)))
    b = ParamsAdoption(cfg2, said2)
    b.start(linked_session(), "arduplane", 0.0)
    got2 = b.on_read(ParamsRead({"ROLL_LIMIT_DEG": 45.0, "AIRSPEED_CRUISE": 25.0,
                                 "WP_LOITER_RAD": 80.0}, ()), cfg2, "arduplane")
    assert got2.bank.limit_rad == pytest.approx(math.radians(50.0))
    assert b.refusal == ("refusing to engage: config bank limit 50 deg exceeds the autopilot's "
                         "ROLL_LIMIT_DEG 45 deg")
    assert said2.lines[-1] == (b.refusal, True)
    assert ("config bank limit 50 deg differs from the autopilot's ROLL_LIMIT_DEG 45 deg",
            True) in said2.lines
    # the same limit: the law is kept as it is
    c = ParamsAdoption(cfg2, Said())
    c.start(linked_session(), "arduplane", 0.0)
    same = c.on_read(ParamsRead({"ROLL_LIMIT_DEG": 50.0}, ("AIRSPEED_CRUISE",)), cfg2,
                     "arduplane")
    assert same.law == cfg2.law
    # what the autopilot did not report goes to the GCS too: the pilot should know
    assert c.notify.lines == [
        ("the autopilot did not report AIRSPEED_CRUISE: cruise airspeed 25 m/s from the "
         "config", True),
        ("the autopilot did not report WP_LOITER_RAD: loiter radius 80 m from the config",
         True)]


def test_adopted_config_with_a_law_without_a_capture_budget() -> None:
    cfg = CompanionConfig(law=L1Law())
    agreed = Agreed(math.radians(40.0), 20.0, 90.0, (), None)
    got = adopted_config(cfg, agreed)
    assert got.law == cfg.law and got.bank.limit_rad == pytest.approx(math.radians(40.0))
    assert got.bank == replace(cfg.bank, limit_rad=math.radians(40.0))
    assert (got.cruise_airspeed_m_s, got.default_loiter_radius_m) == (20.0, 90.0)


# -- the autopilot's parameters against the config ----------------------------------------------

UNSET_ALL = frozenset({"bank_limit", "cruise_airspeed", "loiter_radius"})
AP_OK = {"ROLL_LIMIT_DEG": 35.0, "AIRSPEED_CRUISE": 25.0, "WP_LOITER_RAD": 80.0}


def test_reconcile_names_per_autopilot_and_none_for_others() -> None:
    assert param_names("arduplane") == ("ROLL_LIMIT_DEG", "AIRSPEED_CRUISE", "WP_LOITER_RAD")
    assert param_names("px4") == ("FW_R_LIM", "FW_AIRSPD_TRIM", "FW_AIRSPD_MAX",
                                  "NAV_LOITER_RAD", "COM_OF_LOSS_T", "COM_OBL_RC_ACT")
    assert param_names("arducopter") == ()
    assert ADOPT_RANGES == {"bank_limit": (5.0, 60.0), "cruise_airspeed": (5.0, 100.0),
                            "loiter_radius": (10.0, 10000.0)}
    want = Wanted(0.5, 21.0, 70.0, 25.0, UNSET_ALL)
    assert reconcile("arducopter", want, {"ROLL_LIMIT_DEG": 10.0}) == Agreed(
        0.5, 21.0, 70.0, (), None)


def test_reconcile_px4_loiter_radius_and_offboard_loss_notice() -> None:
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0, UNSET_ALL)
    got = reconcile("px4", want, {"FW_R_LIM": 35.0, "FW_AIRSPD_TRIM": 25.0,
                                  "NAV_LOITER_RAD": 120.0, "COM_OF_LOSS_T": 1.0,
                                  "COM_OBL_RC_ACT": 3.0})
    assert got.loiter_radius_m == 120.0 and got.refusal is None
    assert got.notices[-1] == ("PX4 acts 1.0 s after the last setpoint (COM_OF_LOSS_T), then "
                               "Return mode (COM_OBL_RC_ACT 3)")
    default_act = reconcile("px4", want, {"COM_OF_LOSS_T": 0.5})
    assert default_act.notices[-1] == ("PX4 acts 0.5 s after the last setpoint "
                                       "(COM_OF_LOSS_T), then Position mode (COM_OBL_RC_ACT 0)")
    odd = reconcile("px4", want, {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 9.0})
    assert odd.notices[-1].endswith("then 9 mode (COM_OBL_RC_ACT 9)")
    # ArduPlane has no such notice, even with a parameter of that name
    ap = reconcile("arduplane", want, {"COM_OF_LOSS_T": 1.0})
    assert not any(n.startswith("PX4 acts") for n in ap.notices)
    assert reconcile("px4", want, {}).notices[-1] == (
        "the autopilot did not report NAV_LOITER_RAD: loiter radius 80 m from the defaults")


def test_reconcile_loiter_radius_range_is_inclusive_and_the_sign_is_dropped() -> None:
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0, UNSET_ALL)
    for r in (10.0, 10000.0, -10.0):
        got = reconcile("arduplane", want, {"WP_LOITER_RAD": r})
        assert got.loiter_radius_m == abs(r)
    for r in (9.9, 10000.1):
        assert reconcile("arduplane", want, {"WP_LOITER_RAD": r}).loiter_radius_m == 80.0


def test_reconcile_disagreement_tolerance_and_number_format() -> None:
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0)  # all set by the config
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 25.025}).notices == ()
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 25.03}).notices == (
        "config cruise airspeed 25 m/s differs from the autopilot's AIRSPEED_CRUISE 25 m/s",)
    # small values: an absolute 1e-3
    small = Wanted(math.radians(35.0), 0.5, 80.0, 25.0)
    assert reconcile("arduplane", small, {**AP_OK, "AIRSPEED_CRUISE": 0.5009}).notices == ()
    assert reconcile("arduplane", small, {**AP_OK, "AIRSPEED_CRUISE": 0.5015}).notices != ()
    zero = Wanted(math.radians(35.0), 0.0, 80.0, 25.0)  # exactly 1e-3 off: not beyond it
    assert reconcile("arduplane", zero, {**AP_OK, "AIRSPEED_CRUISE": 0.001}).notices == ()
    # whole numbers without decimals, others with one; 0.05 off a whole number is not whole
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 22.5}).notices == (
        "config cruise airspeed 25 m/s differs from the autopilot's AIRSPEED_CRUISE 22.5 m/s",)
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 22.04}).notices[0].endswith(
        "AIRSPEED_CRUISE 22 m/s")
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 22.05}).notices[0].endswith(
        "AIRSPEED_CRUISE 22.1 m/s")
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 21.95}).notices[0].endswith(
        "AIRSPEED_CRUISE 21.9 m/s")


def test_reconcile_refusal_edges() -> None:
    set_all = Wanted(math.radians(45.0), 20.0, 80.0, 25.0)
    assert reconcile("arduplane", set_all, {"ROLL_LIMIT_DEG": 45.0}).refusal is None
    assert reconcile("px4", set_all, {"FW_AIRSPD_MAX": 20.0}).refusal is None
    assert reconcile("px4", set_all, {"FW_AIRSPD_MAX": 19.9}).refusal == (
        "refusing to engage: cruise airspeed 20 m/s exceeds the autopilot's FW_AIRSPD_MAX "
        "19.9 m/s")
    # ArduPlane has no FW_AIRSPD_MAX: a parameter of that name means nothing there
    assert reconcile("arduplane", set_all, {"FW_AIRSPD_MAX": 10.0}).refusal is None
    assert reconcile("arduplane", Wanted(0.5, 20.0, 80.0, 0.5),
                     {"COM_OF_LOSS_T": 1.0}).refusal is None
    # the setpoint period against PX4's offboard timeout: at it is refused, below is not
    assert reconcile("px4", Wanted(0.5, 20.0, 80.0, 2.0), {"COM_OF_LOSS_T": 0.5}).refusal == (
        "refusing to engage: setpoint period 0.50 s is not below the autopilot's "
        "COM_OF_LOSS_T 0.50 s")
    assert reconcile("px4", Wanted(0.5, 20.0, 80.0, 2.5), {"COM_OF_LOSS_T": 0.5}).refusal is None
    assert reconcile("px4", Wanted(0.5, 20.0, 80.0, 2.0), {"COM_OF_LOSS_T": 0.0}).refusal is None
    # an unset bank limit is never refused against the autopilot's (it is the autopilot's)
    unset = Wanted(math.radians(35.0), 20.0, 80.0, 25.0, frozenset({"bank_limit"}))
    assert reconcile("arduplane", unset, {"ROLL_LIMIT_DEG": 30.0}).refusal is None
    # adopted values in range: at the minimum bank and the range ends of the airspeed
    assert reconcile("px4", Wanted(0.5, 20.0, 80.0, 25.0, UNSET_ALL),
                     {"FW_R_LIM": 5.0, "FW_AIRSPD_TRIM": 100.0}).refusal is None
    assert reconcile("px4", Wanted(0.5, 20.0, 80.0, 25.0, UNSET_ALL),
                     {"FW_R_LIM": 4.99}).refusal is not None
    # an out-of-range airspeed the autopilot did not report is not refused
    assert reconcile("px4", Wanted(0.5, 200.0, 80.0, 25.0, UNSET_ALL), {}).refusal is None
    assert reconcile("px4", Wanted(0.01, 20.0, 80.0, 25.0, UNSET_ALL), {}).refusal is None


def test_reconcile_limits_allow_exactly_the_documented_1e_6_margin() -> None:
    # 45.000001 deg against ROLL_LIMIT_DEG 45: at the margin, not beyond it (exact in floats)
    at = Wanted(math.radians(45.0 + 1e-6), 20.0 + 1e-6, 80.0, 25.0)
    assert math.degrees(at.bank_limit_rad) == 45.0 + 1e-6
    assert reconcile("arduplane", at, {"ROLL_LIMIT_DEG": 45.0}).refusal is None
    assert reconcile("px4", at, {"FW_AIRSPD_MAX": 20.0}).refusal is None
    over = Wanted(math.radians(45.5), 20.5, 80.0, 25.0)
    assert reconcile("arduplane", over, {"ROLL_LIMIT_DEG": 45.0}).refusal is not None
    assert reconcile("px4", over, {"FW_AIRSPD_MAX": 20.0}).refusal is not None


def test_watch_home_moved_is_measured_horizontally_in_both_axes() -> None:
    w = MissionWatch(ARDUPLANE_RULES)
    w.on_home(*HOME_LL, 584.0)
    la, lo, _ = F.to_geodetic(0.0, 0.8, 0.0)  # 0.8 m east: not moved
    assert not w.on_home(la, lo, 584.0)
    la, lo, _ = F.to_geodetic(1.1, 0.0, 0.0)  # 1.1 m north: moved
    assert w.on_home(la, lo, 584.0)


def test_adoption_px4_checks_the_setpoint_rate_against_the_offboard_timeout() -> None:
    cfg = CompanionConfig(setpoint_rate_hz=25.0)
    a = ParamsAdoption(cfg, Said())
    a.start(linked_session(M.MAV_AUTOPILOT_PX4), "px4", 0.0)
    a.on_read(ParamsRead({"COM_OF_LOSS_T": 1.0}, ()), cfg, "px4")
    assert a.refusal is None
    slow = CompanionConfig(setpoint_rate_hz=2.0)
    b = ParamsAdoption(slow, Said())
    b.start(linked_session(M.MAV_AUTOPILOT_PX4), "px4", 0.0)
    b.on_read(ParamsRead({"COM_OF_LOSS_T": 0.5}, ()), slow, "px4")
    assert b.refusal == ("refusing to engage: setpoint period 0.50 s is not below the "
                         "autopilot's COM_OF_LOSS_T 0.50 s")


# -- dispatch: how the core answers each session event ------------------------------------------

def test_link_event_texts() -> None:
    assert link_event_text(CommandTimedOut(M.MAV_CMD_DO_SET_MODE)) == (
        "command DO_SET_MODE not acknowledged")
    assert link_event_text(LinkLost(3.04)) == "link lost (3.0 s without a heartbeat)"
    assert link_event_text(LinkRestored()) == "link restored"
    assert link_event_text(StatusText(6, "Throttle armed")) == "autopilot says: Throttle armed"
    assert link_event_text(AutopilotRebooted(1.25, 361.0)) == (
        "the autopilot rebooted (time_boot 1.2 s, expected 361.0 s)")
    assert link_event_text(OtherControllerSeen(200, 191, "SET_ATTITUDE_TARGET", False)) == (
        "another controller, sysid 200 compid 191, is sending SET_ATTITUDE_TARGET to the "
        "autopilot")
    assert link_event_text(OtherControllerSeen(255, 191, "COMMAND_LONG", True)) == (
        "another controller, sysid 255 compid 191 (our own sysid/compid!), is sending "
        "COMMAND_LONG to the autopilot")
    assert link_event_text(OtherControllerGone(200, 191)) == (
        "the other controller sysid 200 compid 191 went quiet")
    assert link_event_text(TelemetryStale("ATTITUDE", 1.46, 0.5)) == (
        "telemetry 1.5 s old by the autopilot's clock (ATTITUDE, limit 0.5 s): not steering "
        "on it")
    assert link_event_text(TelemetryOnTime(28)) == (
        "telemetry on time again (28 stale messages dropped)")
    assert link_event_text(MissionDownloadFailed("x")) is None


# -- the core's timer, as the shell uses it ------------------------------------------------------


def test_reconcile_a_twentieth_off_a_whole_number_keeps_its_decimal() -> None:
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0)
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 0.05}).notices == (
        "config cruise airspeed 25 m/s differs from the autopilot's AIRSPEED_CRUISE 0.1 m/s",)


# -- what the first stage left alive ---------------------------------------------------------------

def request_messages(s: MavlinkSession) -> list[float]:
    return [m.param1 for m in sent(s) if m.get_type() == "COMMAND_LONG"
            and m.command == M.MAV_CMD_REQUEST_MESSAGE]


def test_keeper_asks_for_home_every_3_s_until_one_comes() -> None:
    k, s, said = keeper()
    assert k.home_requests == 0 and k.next_home_request_s == math.inf
    k.request_home(100.0)  # the autopilot not known yet: nothing
    assert request_messages(s) == [] and said.lines == []
    k.on_autopilot(10.0)
    sent(s)
    assert k.next_home_request_s == 13.0
    k.request_home(12.99)
    assert request_messages(s) == []
    k.request_home(13.0)
    assert request_messages(s) == [float(M.MAVLINK_MSG_ID_HOME_POSITION)]
    assert said.lines == [("no home from the autopilot yet: asking for HOME_POSITION", False)]
    assert k.home_requests == 1 and k.next_home_request_s == 16.0
    k.on_autopilot(14.0)  # a second AutopilotFound does not postpone the next request
    assert k.next_home_request_s == 16.0
    s.handle_timer(15.0)
    sent(s)
    k.request_home(16.0)
    assert request_messages(s) == [float(M.MAVLINK_MSG_ID_HOME_POSITION)]
    assert len(said.lines) == 1 and k.home_requests == 2  # announced once
    k.on_home(HomePosition(*HOME_LL, 584.0))
    k.request_home(30.0)
    assert request_messages(s) == [] and k.home_requests == 2  # a home: no more requests
    # a path from the config or a file never waits for the autopilot's home
    f, fs, _ = keeper("items", mission_items=LEG)
    f.on_autopilot(0.0)
    sent(fs)
    f.request_home(10.0)
    assert request_messages(fs) == []


def test_keeper_home_before_any_download_anchors_without_a_path() -> None:
    k, s, said = keeper()
    assert k.on_home(HomePosition(*HOME_LL, 584.0)) is True
    assert k.mission is None and len(said.lines) == 1 and said.texts[0].startswith("home at")


def test_keeper_frames_use_the_configured_geodesy_and_the_files_home() -> None:
    lat, lon = HOME_LL
    k, _, _ = keeper("mission", local_mission=Mission((Leg(0.0, 0.0, 500.0, 0.0),)),
                     origin=(lat, lon, 584.0), geodesy="spherical")
    assert k.frame.model == "spherical"
    k.on_autopilot(0.0)
    assert k.mission.frame is k.frame and k.mission.item_seq == ()
    k.load_configured()
    assert k.generation == 2  # each load is a new path
    k2, _, _ = keeper("mission", local_mission=Mission((Leg(0.0, 0.0, 500.0, 0.0),)),
                      geodesy="spherical")
    k2.on_first_fix(gfix(lat=lat, lon=lon, alt=684.0))
    assert k2.frame.model == "spherical"
    # a file's frame: its item 0, with its altitude (a 2nd item elsewhere changes nothing)
    items = (wp(0, 0, 0), wp(1, 500, 300), wp(2, 1000, 300))
    k3, _, _ = keeper("items", mission_items=items, geodesy="spherical")
    k3.on_autopilot(0.0)
    assert k3.frame.model == "spherical"
    assert k3.frame.to_ned(items[0].lat_deg, items[0].lon_deg, 100.0) == pytest.approx(
        (0.0, 0.0, 0.0), abs=1e-6)


def test_keeper_passes_the_loiter_radius_and_path_limits_to_the_check() -> None:
    orbit = (*LEG[:2], item(2, LEG[1].lat_deg, LEG[1].lon_deg, cmd=M.MAV_CMD_NAV_LOITER_UNLIM))
    k, _, said = keeper(default_loiter_radius_m=150.0)
    k.on_downloaded(orbit)
    assert k.mission is not None and k.mission.mission.segments[-1].radius_m == 150.0
    k2, _, said2 = keeper(path_limits=PathLimits(max_leg_m=1000.0))
    k2.on_downloaded(LEG)
    assert k2.mission is None and "longer than max_leg_m = 1000 m" in said2.texts[-1]


def test_feasibility_edges_left_alive() -> None:
    home = item(0, 47.0, 8.0)
    assert "outside -90..90" in refusal((home, item(1, 90.5, 8.0)))
    with pytest.raises(InputError, match="home \\(item 0\\) at lat 0 lon 0"):
        check_item_list((item(0, 0.0, 0.0), item(1, 47.1, 8.0)), "m")  # the defaults check home
    with pytest.raises(InputError, match="^m.plan: home \\(item 0\\) at lat 0 lon 0"):
        check_items((item(0, 0.0, 0.0), item(1, 47.1, 8.0), item(2, 47.2, 8.0)), "m.plan",
                    speed_m_s=25.0, bank_limit_rad=0.6, loiter_radius_m=80.0)
    # PX4 (no home item): seq 0 is a waypoint and is checked even with a frame given
    with pytest.raises(InputError, match="^p: home \\(item 0\\) at lat 95"):
        check_items((item(0, 95.0, 8.0), item(1, 47.1, 8.0), item(2, 47.2, 8.0)), "p",
                    speed_m_s=25.0, bank_limit_rad=0.6, loiter_radius_m=80.0, frame=F,
                    rules=PX4_RULES)
    # the frame is home's (item 0), not item 1's
    lm = check_items(CORNER, "m", speed_m_s=25.0, bank_limit_rad=0.6, loiter_radius_m=80.0)
    home_frame = LocalFrame(CORNER[0].lat_deg, CORNER[0].lon_deg, CORNER[0].alt_m)
    n1 = home_frame.to_ned(CORNER[1].lat_deg, CORNER[1].lon_deg, 100.0)[0]
    assert lm.mission.segments[0].n1_m == pytest.approx(n1, abs=1e-6) and n1 > 999.0


def test_airborne_and_tracker_edges_left_alive() -> None:
    w = watch()
    assert w.takeoff_seq is None
    assert why(w, mode_name="AUTO") is None  # no mission known: no take-off to wait for
    w.on_landed_state(M.MAV_LANDED_STATE_IN_AIR)
    assert why(w) is None  # IN_AIR is no reason
    tr = PathTracker(LqrLaw(), BankLimits())
    assert tr.turn_radius_m == 0.0
    m = local(Leg(0.0, 0.0, 1000.0, 0.0))
    tr.update(m, 0, (10.0, 5.0), (20.0, 0.0), 0.04, 0.0, False)  # generation 0: the first
    assert tr.leg == 0 and tr.result is not None
    # the feasibility key steps every 2 m/s: 2.9 and 3.9 m/s are different steps
    bank = BankLimits(limit_rad=math.radians(30.0))
    orbit = local(Orbit(0.0, 0.0, 60.0))
    t2 = PathTracker(LqrLaw(), bank)
    t2.observe_wind((22.9, 0.0), 0.0, 20.0, 25.0, 100.0)
    assert t2.infeasible(orbit, 1, 25.0)
    t2.observe_wind((23.9, 0.0), 0.0, 20.0, 25.0, 100.0)
    assert t2.infeasible(orbit, 1, 25.0) == ()  # 3.9 // 2 == 2.9 // 2
    # the bank limit and the turn radius reach the feasibility check
    legs = local(Leg(0.0, 0.0, 100.0, 0.0), Leg(100.0, 0.0, 100.0, 100.0))
    assert PathTracker(LqrLaw(), BankLimits(), turn_radius_m=80.0).infeasible(legs, 1, 25.0)
    assert PathTracker(LqrLaw(), BankLimits()).infeasible(legs, 1, 25.0) == ()
    wide = local(Orbit(0.0, 0.0, 100.0))
    assert PathTracker(LqrLaw(), BankLimits(limit_rad=math.radians(20.0))).infeasible(
        wide, 1, 25.0)
    assert PathTracker(LqrLaw(), BankLimits(limit_rad=math.radians(40.0))).infeasible(
        wide, 1, 25.0) == ()
    # the wind cap: exactly 1.5 airspeeds is kept, and each axis is scaled alike
    cap = PathTracker(LqrLaw(), BankLimits())
    cap.observe_wind((50.0, 0.0), 0.0, 20.0, 25.0, 100.0)  # 30 m/s: at the cap
    assert cap.wind_ne_m_s == pytest.approx((30.0, 0.0))
    diag = PathTracker(LqrLaw(), BankLimits())
    diag.observe_wind((20.0 + 30.0, 40.0), 0.0, 20.0, 25.0, 100.0)  # (30, 40): 50 -> 30
    assert diag.wind_ne_m_s == pytest.approx((18.0, 24.0))


def test_tracker_loiter_edges_left_alive() -> None:
    # an orbit that is held (LOITER_UNLIM: no rule) never completes
    held = local(Orbit(0.0, 0.0, 100.0), Leg(0.0, 100.0, 1000.0, 100.0), exits=(None, None))
    tr = PathTracker(LqrLaw(), BankLimits())
    assert tr.loiter_exit(held, (100.0, 0.0), (0.0, 20.0), 100.0, 50.0) is False
    # the exit heading (towards the next waypoint) needs the velocity as it is
    rule = LoiterExit("turns", turns=0.25, heading_tol_rad=0.2, next_ne=(0.0, 1000.0))
    m = local(Orbit(0.0, 0.0, 100.0, clockwise=True), Leg(0.0, 100.0, 0.0, 1000.0),
              exits=(rule, None))
    t2 = PathTracker(LqrLaw(), BankLimits())
    prog, ref_k, got_k = LoiterProgress(), None, None
    for k in range(1, 720):
        a = math.radians(0.5 * k)
        ne = (100.0 * math.cos(a), 100.0 * math.sin(a))
        v = (-20.0 * math.sin(a), 20.0 * math.cos(a))
        prog, done = loiter_step(rule, prog, 0.0, 0.0, 100.0, True, ne[0], ne[1], v[0], v[1],
                                 100.0, 0.1 * k)
        if done and ref_k is None:
            ref_k = k
        if got_k is None and t2.loiter_exit(m, ne, v, 100.0, 0.1 * k):
            got_k = k
    assert ref_k is not None and got_k == ref_k
    # a leg change into a loiter starts its progress afresh (then it can complete)
    into = local(Leg(0.0, 0.0, 100.0, 0.0), Orbit(200.0, 0.0, 100.0),
                 Leg(300.0, 0.0, 1000.0, 0.0), exits=(None, LoiterExit("time", time_s=0.0),
                                                      None))
    t3 = PathTracker(LqrLaw(), BankLimits())
    t3.update(into, 1, (50.0, 0.0), (20.0, 0.0), 0.04, 0.0, True)
    assert t3.update(into, 1, (101.0, 0.0), (20.0, 0.0), 0.04, 0.0, True) is True
    assert t3.leg == 1
    for k in range(50):
        if t3.loiter_exit(into, (100.0, 0.0), (0.0, 20.0), 100.0, float(k)):
            break
    assert t3.leg == 2


def test_tracker_turn_radius_reaches_the_guidance_near_a_corner() -> None:
    law, bank = LqrLaw(), BankLimits()
    m = local(Leg(0.0, 0.0, 1000.0, 0.0), Leg(1000.0, 0.0, 1000.0, 1000.0))
    tr = PathTracker(law, bank, turn_radius_m=100.0)
    tr.update(m, 1, (950.0, 0.0), (20.0, 0.0), 0.04, 0.0, False)
    ref = guidance_update(m.mission, 0, 950.0, 0.0, 20.0, 0.0, law, 0.0, 0.0, 0.04, bank,
                          0.0, 0.0, 100.0)
    flat = guidance_update(m.mission, 0, 950.0, 0.0, 20.0, 0.0, law, 0.0, 0.0, 0.04, bank)
    assert tr.result == ref and ref.bank_cmd_rad != flat.bank_cmd_rad


def test_feasibility_and_keeper_edges_left_alive() -> None:
    with pytest.raises(InputError, match="^x.plan: the mission needs at least two distinct"):
        check_items((wp(0, 0, 0), wp(1, 0, 0), wp(2, 0, 0)), "x.plan", speed_m_s=25.0,
                    bank_limit_rad=0.6, loiter_radius_m=80.0)
    # a file's frame is at its item 0's altitude, not item 1's
    low = MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0,
                      0, LEG[1].lat_deg, LEG[1].lon_deg, 300.0)
    k, _, _ = keeper("items", mission_items=(LEG[0], low, LEG[2]))
    k.on_autopilot(0.0)
    assert k.frame.alt0_m == LEG[0].alt_m
