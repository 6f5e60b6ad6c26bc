"""Failsafes, signing, fuzzed input and bad files."""

import random

import pytest
from harness import Loop
from test_loop import MISSION, engaged_loop
from test_missions import wp

from companion.app.cli import main
from companion.flight.controller import CompanionConfig, FailsafeConfig
from companion.flight.plausibility import why_implausible
from companion.flight.states import Rejection
from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, SessionConfig
from companion.mavlink.signing import key_from_passphrase
from companion.mavlink.wire import M
from sitl_mock.vehicle import MockConfig

KEY = key_from_passphrase("correct horse")
OTHER = key_from_passphrase("battery staple")
T0 = 1.7e9  # the signing clock's start (a UNIX time), the same on both sides


def signed_loop(mock_key, comp_key, require=True) -> Loop:
    return Loop(MockConfig(mission=MISSION, start_east_m=30.0, signing_key=mock_key,
                           signing_unix_time_s=T0),
                CompanionConfig(engage=True),
                SessionConfig(signing_key=comp_key, require_signing=require,
                              signing_unix_time_s=T0))


def test_signed_link_flies_and_refuses_injected_frames() -> None:
    loop = signed_loop(KEY, KEY)
    assert loop.run_until(lambda: loop.core.commanding, 10.0)
    # an intruder: unsigned and wrongly signed frames at both ends
    intruders = []
    for key in (None, OTHER):
        s = MavlinkSession(SessionConfig(own_sysid=1, own_compid=1, signing_key=key,
                                         signing_unix_time_s=T0))
        s.send(wire.set_attitude_target(0, 1, 1, 198, 0.6, 0, 0, 0))
        s.send(wire.command_long(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0))
        s.send(wire.heartbeat(1, 3, 0, 11, 4))  # "RTL", to fool the companion
        s.send(wire.global_position_int(99, 10, 10, 0, 0, 0, 0, 0, None))
        intruders += s.outgoing()
    for f in intruders:
        loop.mock.receive(f, loop.t)
        loop.core.handle(loop.session.receive(f, loop.t), loop.t)
    loop.run(2.0)
    assert loop.mock.armed and loop.mock.in_guided and loop.core.commanding
    assert loop.mock.stats.refused_unsigned_or_forged == len(intruders)
    st = loop.session.stats
    assert st.unsigned_refused == 4 and st.forged_frames == 4
    assert loop.core.counters.rejected_fixes == 0  # the forged fix never reached the core


def test_mismatched_keys_do_not_fly_and_are_reported() -> None:
    loop = signed_loop(KEY, OTHER)
    loop.run(5.0)
    assert loop.core.flavour is None and not loop.core.commanding
    assert loop.session.stats.forged_frames > 0
    assert any("signed with another key" in n for _, n in loop.notices)
    assert loop.mock.stats.refused_unsigned_or_forged > 0
    assert not loop.mock.in_guided


def test_companion_requiring_signing_refuses_an_unsigned_autopilot() -> None:
    loop = signed_loop(None, KEY)
    loop.run(3.0)
    assert loop.core.flavour is None and loop.session.stats.unsigned_refused > 0


def test_signing_not_required_accepts_unsigned_but_never_forged() -> None:
    loop = signed_loop(None, KEY, require=False)
    assert loop.run_until(lambda: loop.core.flavour is not None, 5.0)
    assert loop.session.stats.unsigned_accepted > 0
    s = MavlinkSession(SessionConfig(own_sysid=1, own_compid=1, signing_key=OTHER,
                                     signing_unix_time_s=T0))
    s.send(wire.heartbeat(1, 3, 0, 11, 4))
    before = loop.core.mode_name
    for f in s.outgoing():
        loop.core.handle(loop.session.receive(f, loop.t), loop.t)
    assert loop.session.stats.forged_frames == 1 and loop.core.mode_name == before


def fuzz_frames(rng: random.Random, n: int) -> list[bytes]:
    """Mutations of valid frames (truncations, bit flips, bad CRCs, wrong lengths), random
    bytes, and valid frames from foreign systems."""
    good = []
    for sysid in (1, 7, 255):
        mav = M.MAVLink(None, sysid, 1)
        for msg in (wire.heartbeat(1, 3, 217, 15, 4),
                    wire.global_position_int(5, -35.36, 149.16, 700, 100, 25, 0, 0, 0.0),
                    wire.command_ack(176, 0), wire.mission_current(1, 3),
                    wire.attitude(5, 0.1, 0, 0)):
            good.append((sysid, msg.pack(mav)))
    out = []
    for _ in range(n):
        sysid, orig = rng.choice(good)
        f = bytearray(orig)
        op = rng.randrange(6)
        if op == 0:
            f = f[: rng.randrange(len(f))]
        elif op == 1:
            for _ in range(rng.randrange(1, 4)):
                f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
        elif op == 2:
            f[-1] ^= 0xFF  # bad CRC
        elif op == 3:
            f[1] = rng.randrange(256)  # wrong length
        elif op == 4:
            f = bytearray(rng.randbytes(rng.randrange(1, 280)))
        if sysid == 1 and bytes(f) == orig:
            continue  # a mutation that undid itself, or the target's own frame: not fuzz
        out.append(bytes(f))
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_fuzzed_datagrams_never_raise_and_never_cause_a_setpoint(seed) -> None:
    loop = engaged_loop("arduplane", stale_after_s=0.5)
    loop.run(2.0)
    loop.telemetry_enabled = False  # from here on the companion hears only the fuzz
    rng = random.Random(seed)
    frames = fuzz_frames(rng, 20000)
    t_off = loop.t
    for k, f in enumerate(frames):
        t = t_off + 2.0 * k / len(frames)
        loop.core.handle(loop.session.receive(f, t), t)
        loop.core.tick(t)
        for out in loop.session.outgoing():
            assert not (out[0] == 0xFD and int.from_bytes(out[7:10], "little") == 82
                        and t > t_off + 0.5 + 0.04), "a setpoint on the strength of fuzz"
    assert loop.session.stats.bad_frames + loop.session.stats.foreign_frames > 10000


def test_implausible_telemetry_is_ignored_and_counted() -> None:
    # driven through the wire: the autopilot's own sysid/compid, GLOBAL_POSITION_INT frames
    loop = engaged_loop("arduplane")
    loop.run(2.0)
    core = loop.core
    before = core.counters.rejected_fixes
    spoof = MavlinkSession(SessionConfig(own_sysid=1, own_compid=1))
    tb = loop.t + 0.001  # newer than the autopilot's last fix (the session drops repeats)
    spoof.send(wire.global_position_int(tb, -35.0, 150.0, 600, 100, 25, 0, 0, None))  # 90 km
    spoof.send(wire.global_position_int(tb + 0.001, -35.363, 149.165, 600, 100, 100, 0, 0,
                                        None))  # 100 m/s: beyond the airframe's 80
    for f in spoof.outgoing():
        core.handle(loop.session.receive(f, loop.t), loop.t)
    assert core.counters.rejected_fixes == before + 2
    assert any("implausible telemetry" in n for n in core.notices)
    loop.run(1.0)
    assert core.commanding


def test_non_finite_fixes_are_implausible() -> None:
    # NaN cannot travel in GLOBAL_POSITION_INT's integers: the check itself, on a record
    fs = FailsafeConfig()
    nan = float("nan")
    for bad in (wire.GlobalPosition(1.0, nan, 149.0, 600, 100, 25, 0, 0, None),
                wire.GlobalPosition(1.0, -35.0, 149.0, 600, 100, 25, float("inf"), 0, None)):
        assert why_implausible(bad, None, None, 1.0, fs)[0] is Rejection.NON_FINITE
    ok = wire.GlobalPosition(1.0, -35.0, 149.0, 600, 100, 25, 0, 0, None)
    assert why_implausible(ok, (0.0, 0.0), (0.0, 0.0, 0.0), 1.0, fs) is None
    # a NaN position in the local frame is a jump, never "no further than allowed"
    assert why_implausible(ok, (nan, 0.0), (0.0, 0.0, 0.0), 1.0, fs)[0] is Rejection.JUMP


def test_abort_beyond_the_distance_hands_back() -> None:
    far = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
    loop = Loop(MockConfig(mission=far, start_east_m=400.0),
                CompanionConfig(engage=True, failsafe=FailsafeConfig(abort_xtrack_m=300.0)))
    loop.run(5.0)
    assert loop.core.counters.aborts == 1
    assert loop.mock.mode_name == "LOITER" and not loop.core.commanding
    loop.run(5.0)
    assert loop.mock.mode_name == "LOITER"  # handed back for good: no re-engaging
    assert loop.core.counters.setpoints_outside_guided == 0


@pytest.mark.parametrize("action, expect", [("mode", "LOITER"), ("wings_level", "GUIDED")])
def test_stale_actions(action, expect) -> None:
    loop = engaged_loop("arduplane", failsafe=FailsafeConfig(stale_action=action))
    loop.run(2.0)
    loop.telemetry_enabled = False  # cut towards the companion only: the mock still hears it
    loop.run(0.3)
    t = loop.t
    loop.run(2.0)
    assert loop.mock.mode_name == expect
    if action == "wings_level":
        # stale 0.5 s after the cut, then wings level at the setpoint rate (the loop's 10 ms
        # ticks make 25 Hz 20-25 Hz) until the end of the run: 1.8 s
        n = loop.core.counters.wings_level_setpoints
        assert 0.75 * 1.8 * 25 <= n <= 1.8 * 25 + 1
        assert loop.mock.forced_roll is not None and loop.mock.forced_roll[0] == 0.0
        assert loop.mock.forced_roll[1] > t


def test_unflyable_orbit_is_refused_with_the_reason(tmp_path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[mission]\nsource = "config"\n[[path]]\ntype = "orbit"\n'
                   'centre_m = [0.0, 0.0]\nradius_m = 40.0\n')
    assert main(["run", "--config", str(cfg), "--no-tlog", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "tighter than R_min" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("text, fragment", [
    ("[connection]\nconnect = \"udp:1.2.3\"\n", "connection 'udp:1.2.3'"),
    ("[companion]\nsetpoint_hz = 25\n", "unknown key companion.'setpoint_hz'"),
    ("[failsafe]\nstale_action = \"panic\"\n", "failsafe.stale_action"),
    ("[guidance]\nbank_limit_deg = 90\n", "guidance.bank_limit_deg = 90.0 is above"),
    ("[mission]\nsource = \"file\"\nfile = \"nope.plan\"\n", "nope.plan: no such file"),
    ("[signing]\nkey_file = \"/nonexistent/k\"\n", "cannot read the signing key"),
])
def test_bad_configs_exit_2_with_one_line(tmp_path, capsys, text, fragment) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    assert main(["run", "--config", str(cfg), "--no-tlog", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1
