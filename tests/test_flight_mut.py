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
    DEFAULT_TELEMETRY_HZ,
    CompanionConfig,
    CompanionCounters,
    EngageConfig,
    FailsafeConfig,
)
from companion.flight.controller import CompanionCore, rate_hz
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
    ARDUPLANE_AUTO,
    ARDUPLANE_GUIDED,
    ARDUPLANE_LOITER,
    ARDUPLANE_RTL,
    ARDUPLANE_RULES,
    PX4,
    PX4_RULES,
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
    OtherControllerSeen,
    ParamsRead,
    SessionConfig,
    StatusText,
)
from companion.mavlink.signing import key_from_passphrase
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
    s, said = linked_session(), Said()
    mr = ModeRequests(s, said)
    mr.ask("LOITER", 1.0)  # no flavour yet: nothing
    assert sent(s) == [] and said.lines == [] and mr.requested is None
    mr.flavour = ARDUPLANE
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
    mr = ModeRequests(s, said)
    mr.flavour = ARDUPLANE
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
    mr = ModeRequests(s, said)
    mr.flavour = PX4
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
    v.rel_alt_m = 75.0  # then it sinks: the hold climbs back to 80 m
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
    assert times[-1] == pytest.approx(stale_at + 1.0, abs=0.05)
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
    assert ask and ask[0] - first_sp == pytest.approx(1.0, abs=0.05)  # prestream_s
    assert r.core.counters.prestream_setpoints >= 20
    assert "streaming setpoints before asking for OFFBOARD" in r.said()
    assert all(m.type_mask == PX4.type_mask for m in r.sent("SET_ATTITUDE_TARGET"))


def test_core_reports_when_the_autopilot_is_silent_for_signing() -> None:
    r = Rig()
    r.tick()
    assert r.said() == []
    assert r.core.status_line(0.0).endswith("| idle: waiting for the autopilot")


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
    w.current_seq = 1
    assert why(w, mode_name="AUTO") is GroundReason.TAKEOFF_ITEM
    w.current_seq = 2
    assert why(w, mode_name="AUTO") is None
    # PX4 flies seq 0: a take-off at seq 0
    px4 = watch()
    px4.on_items((wp(0, 0, 0, M.MAV_CMD_NAV_TAKEOFF), wp(1, 1000, 0)), home_item=False)
    assert px4.takeoff_seq == 0
    px4.current_seq = 0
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


def test_rate_over_the_last_two_seconds() -> None:
    assert rate_hz(deque(), 5.0) == 0.0
    assert rate_hz(deque([4.0]), 5.0) == 0.0  # one event: no rate
    assert rate_hz(deque([1.0, 2.0]), 2.0) == 1.0  # two: one interval
    assert rate_hz(deque([0.0, 1.0, 1.5, 2.0]), 2.0) == 1.5  # 2 s old still counts
    assert rate_hz(deque([-0.5, 0.0, 1.0, 2.0]), 2.0) == 1.0  # older: not
    assert rate_hz(deque([1.5, 2.0]), 2.0) == 2.0
    assert rate_hz(deque([2.0, 2.0]), 2.0) == pytest.approx(1e6)  # never a division by 0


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
    assert link_event_text(MissionDownloadFailed("x")) is None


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


# -- the core's timer, as the shell uses it ------------------------------------------------------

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


def test_reconcile_a_twentieth_off_a_whole_number_keeps_its_decimal() -> None:
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0)
    assert reconcile("arduplane", want, {**AP_OK, "AIRSPEED_CRUISE": 0.05}).notices == (
        "config cruise airspeed 25 m/s differs from the autopilot's AIRSPEED_CRUISE 0.1 m/s",)
