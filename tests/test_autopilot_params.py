"""The companion reads the autopilot's parameters before engaging: it adopts what its config
leaves unset, announces disagreements, and refuses a config beyond the autopilot's limits."""

from __future__ import annotations

import asyncio
import math

import pytest
from harness import Loop
from test_missions import wp
from test_sockets import fly

from companion.core.guidance import BankLimits
from companion.flight.autopilot_params import Wanted, reconcile
from companion.flight.controller import CompanionConfig
from companion.shells.transport import Endpoint
from sitl_mock.vehicle import MockAutopilot, MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))
ALL_UNSET = frozenset({"bank_limit", "cruise_airspeed", "loiter_radius"})


def test_reconcile_adopts_unset_values_and_announces_each():
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0, ALL_UNSET)
    got = reconcile("arduplane", want, {"ROLL_LIMIT_DEG": 45.0, "AIRSPEED_CRUISE": 22.0,
                                        "WP_LOITER_RAD": -60.0})
    assert got.refusal is None
    assert math.degrees(got.bank_limit_rad) == pytest.approx(45.0)
    assert (got.cruise_airspeed_m_s, got.loiter_radius_m) == (22.0, 60.0)
    assert got.notices == ("bank limit 45 deg from the autopilot's ROLL_LIMIT_DEG",
                           "cruise airspeed 22 m/s from the autopilot's AIRSPEED_CRUISE",
                           "loiter radius -60 m from the autopilot's WP_LOITER_RAD")


def test_adopted_values_stay_within_the_companions_own_ranges():
    """ArduPlane allows ROLL_LIMIT_DEG up to 90 (Parameters.cpp, @Range 0 90): the companion
    never adopts more than its own 60 deg maximum (the config schema's bound); a limit below
    its 5 deg minimum, or a cruise airspeed outside 5-100 m/s, refuses to engage; a loiter
    radius outside 10-10000 m falls back to the config's default."""
    want = Wanted(math.radians(35.0), 25.0, 80.0, 25.0, ALL_UNSET)
    steep = reconcile("arduplane", want, {"ROLL_LIMIT_DEG": 65.0, "AIRSPEED_CRUISE": 22.0,
                                          "WP_LOITER_RAD": 0.0})
    assert steep.refusal is None
    assert math.degrees(steep.bank_limit_rad) == pytest.approx(60.0)
    assert steep.loiter_radius_m == 80.0
    assert steep.notices[0] == ("bank limit 60 deg: the autopilot's ROLL_LIMIT_DEG 65 deg is "
                                "beyond the companion's 60 deg")
    assert steep.notices[2] == ("the autopilot's WP_LOITER_RAD 0 m is outside 10-10000 m: "
                                "loiter radius 80 m from the defaults")
    at_max = reconcile("arduplane", want, {"ROLL_LIMIT_DEG": 60.0})
    assert math.degrees(at_max.bank_limit_rad) == pytest.approx(60.0)
    assert at_max.notices[0] == "bank limit 60 deg from the autopilot's ROLL_LIMIT_DEG"
    flat = reconcile("px4", want, {"FW_R_LIM": 4.0, "FW_AIRSPD_TRIM": 15.0})
    assert flat.refusal == ("refusing to engage: the autopilot's FW_R_LIM 4 deg is below the "
                            "companion's minimum bank limit 5 deg")
    assert reconcile("px4", want, {"FW_R_LIM": 5.0, "FW_AIRSPD_TRIM": 5.0}).refusal is None
    for bad in (4.0, 101.0):
        slow = reconcile("px4", want, {"FW_R_LIM": 35.0, "FW_AIRSPD_TRIM": bad})
        assert slow.refusal == (f"refusing to engage: the autopilot's FW_AIRSPD_TRIM "
                                f"{bad:.0f} m/s is outside the companion's cruise airspeed "
                                "range 5-100 m/s")
    # a value the config sets is the config's, whatever the autopilot reports
    mine = reconcile("px4", Wanted(math.radians(35.0), 25.0, 80.0, 25.0, frozenset()),
                     {"FW_R_LIM": 4.0, "FW_AIRSPD_TRIM": 101.0})
    assert mine.refusal is not None and "config bank limit 35 deg" in mine.refusal


def test_reconcile_refuses_beyond_the_limits_with_both_values():
    set_all = Wanted(math.radians(50.0), 25.0, 80.0, 25.0)
    ap = reconcile("arduplane", set_all, {"ROLL_LIMIT_DEG": 45.0, "AIRSPEED_CRUISE": 22.0,
                                          "WP_LOITER_RAD": 80.0})
    assert ap.refusal == ("refusing to engage: config bank limit 50 deg exceeds the autopilot's "
                          "ROLL_LIMIT_DEG 45 deg")
    assert ap.notices == ("config bank limit 50 deg differs from the autopilot's "
                          "ROLL_LIMIT_DEG 45 deg",
                          "config cruise airspeed 25 m/s differs from the autopilot's "
                          "AIRSPEED_CRUISE 22 m/s")
    px4 = reconcile("px4", Wanted(math.radians(35.0), 25.0, 80.0, 25.0),
                    {"FW_R_LIM": 50.0, "FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MAX": 20.0,
                     "NAV_LOITER_RAD": 80.0, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0})
    assert px4.refusal == ("refusing to engage: cruise airspeed 25 m/s exceeds the autopilot's "
                           "FW_AIRSPD_MAX 20 m/s")
    slow = reconcile("px4", Wanted(math.radians(35.0), 15.0, 80.0, 2.0),
                     {"FW_R_LIM": 50.0, "COM_OF_LOSS_T": 0.5})
    assert slow.refusal is not None and "COM_OF_LOSS_T 0.50 s" in slow.refusal
    missing = reconcile("px4", Wanted(math.radians(35.0), 15.0, 80.0, 25.0, ALL_UNSET), {})
    assert missing.refusal is None and math.degrees(missing.bank_limit_rad) == pytest.approx(35)
    assert missing.notices[0] == ("the autopilot did not report FW_R_LIM: bank limit 35 deg "
                                  "from the defaults")


def _refusals(loop: Loop) -> list[str]:
    return [n for _, n in loop.notices if n.startswith("refusing to engage")]


def test_bank_limit_above_the_autopilots_never_engages():
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION, start_east_m=30.0),
                CompanionConfig(bank=BankLimits(math.radians(50.0)), engage=True))
    loop.run(20.0)
    assert _refusals(loop) == ["refusing to engage: config bank limit 50 deg exceeds the "
                               "autopilot's ROLL_LIMIT_DEG 45 deg"]
    assert loop.core.counters.engagements == 0 and loop.core.counters.setpoints_sent == 0
    assert loop.mock.mode_name == "AUTO"  # never asked for GUIDED
    assert loop.core.stop_reason == _refusals(loop)[0]


def test_parameter_set_on_the_autopilot_is_what_the_unset_config_flies():
    """The bank limit left unset: the companion flies with ROLL_LIMIT_DEG as set on the
    autopilot (30 deg here), so its bank commands never exceed it."""
    mock_cfg = MockConfig(flavour="arduplane", mission=MISSION, start_east_m=300.0,
                          roll_limit_rad=math.radians(30.0))
    loop = Loop(mock_cfg, CompanionConfig(engage=True, unset=frozenset({"bank_limit"})))
    loop.run(40.0)
    assert loop.core.counters.engagements == 1
    assert math.degrees(loop.core.cfg.bank.limit_rad) == pytest.approx(30.0)
    banks = [abs(b) for b in loop.core.trace.columns()["bank_cmd_rad"]]
    assert max(banks) == pytest.approx(math.radians(30.0), abs=1e-6)
    assert ("bank limit 30 deg from the autopilot's ROLL_LIMIT_DEG"
            in [n for _, n in loop.notices])


def test_parameters_never_answered_time_out_and_fly_the_config():
    loop = Loop(MockConfig(flavour="px4", mission=MISSION, start_east_m=30.0),
                CompanionConfig(engage=True))
    loop.to_mock = lambda f: not (f[0] == 0xFD and int.from_bytes(f[7:10], "little") == 20)
    loop.run(30.0)
    notes = [n for _, n in loop.notices]
    assert "the autopilot did not report FW_R_LIM: bank limit 35 deg from the config" in notes
    assert loop.core.counters.engagements == 1


@pytest.mark.parametrize("bank_line,engages", [("bank_limit_deg = 50.0", False), ("", True)])
async def test_companion_run_against_the_mock(tmp_path, bank_line, engages) -> None:
    conf = tmp_path / "c.toml"
    conf.write_text(f"[companion]\nengage = true\n[guidance]\nlaw = \"lqr\"\n{bank_line}\n")
    mock = MockAutopilot(MockConfig(flavour="px4", mission=MISSION, start_east_m=30.0))
    out = await fly(mock, Endpoint("udpin", "127.0.0.1", 0), "udpout", str(conf),
                    {"tlog": str(tmp_path / "f.tlog")}, duration=20.0)
    core = out.core
    if engages:
        assert core.counters.engagements == 1 and mock.in_guided
        assert math.degrees(core.cfg.bank.limit_rad) == pytest.approx(45.0)  # FW_R_LIM
    else:
        assert core.counters.engagements == 0 and not mock.in_guided
        assert core.stop_reason == ("refusing to engage: config bank limit 50 deg exceeds the "
                                    "autopilot's FW_R_LIM 45 deg")
    await asyncio.sleep(0)
