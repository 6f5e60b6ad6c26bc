"""The parameter protocol of the mock, and the session's parameter client, through bytes."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.mavlink import wire
from companion.mavlink.session import MavlinkSession, ParamsRead, SessionConfig
from sitl_mock.vehicle import MockAutopilot, MockConfig


class Gcs:
    """A GCS made of pymavlink's own codec (an independent encoder and decoder)."""

    def __init__(self, mock: MockAutopilot) -> None:
        self.mock = mock
        self.mav = mav.MAVLink(None, 255, 190)
        self.rx = mav.MAVLink(None)
        self.rx.robust_parsing = True
        self.t = 0.0

    def send(self, msg) -> list:
        self.mock.receive(msg.pack(self.mav), self.t)
        return self.take()

    def take(self) -> list:
        out = []
        for f in self.mock.outgoing():
            out += self.rx.parse_buffer(f) or []
        return out

    def fly(self, seconds: float) -> list:
        out = []
        end = self.t + seconds
        while self.t < end:
            self.t += 0.02
            self.mock.advance(self.t)
            out += self.take()
        return out


def _values(msgs) -> list:
    return [m for m in msgs if m.get_type() == "PARAM_VALUE"]


ARDU = {"ROLL_LIMIT_DEG": (mav.MAV_PARAM_TYPE_REAL32, 45.0), "AIRSPEED_CRUISE":
        (mav.MAV_PARAM_TYPE_REAL32, 25.0), "WP_LOITER_RAD": (mav.MAV_PARAM_TYPE_INT16, 80.0),
        "WP_RADIUS": (mav.MAV_PARAM_TYPE_INT16, 90.0), "NAVL1_PERIOD":
        (mav.MAV_PARAM_TYPE_REAL32, 17.0), "NAVL1_DAMPING": (mav.MAV_PARAM_TYPE_REAL32, 0.75)}
PX4 = {"FW_R_LIM": (mav.MAV_PARAM_TYPE_REAL32, 45.0), "FW_AIRSPD_TRIM":
       (mav.MAV_PARAM_TYPE_REAL32, 25.0), "FW_AIRSPD_MAX": (mav.MAV_PARAM_TYPE_REAL32, 30.0),
       "NAV_LOITER_RAD": (mav.MAV_PARAM_TYPE_REAL32, 80.0), "NAV_ACC_RAD":
       (mav.MAV_PARAM_TYPE_REAL32, 10.0), "COM_OF_LOSS_T": (mav.MAV_PARAM_TYPE_REAL32, 1.0),
       "COM_OBL_RC_ACT": (mav.MAV_PARAM_TYPE_INT32, 0.0)}


@pytest.mark.parametrize("flavour,table", [("arduplane", ARDU), ("px4", PX4)])
def test_param_list_has_the_real_names_types_and_boot_values(flavour, table):
    """Boot values: firmware defaults (sitl_mock.params' sources) overlaid with the mock's
    airframe (45 deg bank, 25 m/s, 80 m loiter), as a SITL's defaults file does."""
    gcs = Gcs(MockAutopilot(MockConfig(flavour=flavour)))
    got = _values(gcs.send(mav.MAVLink_param_request_list_message(1, 1)))
    assert [m.param_index for m in got] == list(range(len(table)))
    assert {m.param_count for m in got} == {len(table)}
    for m in got:
        kind, value = table[m.param_id]
        assert m.param_type == kind
        if kind == mav.MAV_PARAM_TYPE_INT32:  # PX4 sends integers bytewise
            assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == value
        else:
            assert m.param_value == pytest.approx(value, abs=1e-4)


def test_param_set_rounds_integers_and_is_read_back():
    gcs = Gcs(MockAutopilot(MockConfig(flavour="arduplane")))
    back = _values(gcs.send(mav.MAVLink_param_set_message(1, 1, b"WP_RADIUS", 42.6,
                                                          mav.MAV_PARAM_TYPE_INT16)))
    assert [(m.param_id, m.param_value) for m in back] == [("WP_RADIUS", 43.0)]
    read = _values(gcs.send(mav.MAVLink_param_request_read_message(1, 1, b"", 3)))
    assert [(m.param_id, m.param_value) for m in read] == [("WP_RADIUS", 43.0)]
    assert _values(gcs.send(mav.MAVLink_param_request_read_message(1, 1, b"NOPE", -1))) == []


def test_roll_limit_parameter_clamps_the_forced_bank():
    """ArduPlane clamps a forced roll to ROLL_LIMIT_DEG: a 60 deg setpoint flies at the limit,
    whatever it is set to."""
    for limit in (45.0, 30.0):
        gcs = Gcs(MockAutopilot(MockConfig(flavour="arduplane", mode="GUIDED")))
        gcs.send(mav.MAVLink_param_set_message(1, 1, b"ROLL_LIMIT_DEG", limit,
                                               mav.MAV_PARAM_TYPE_REAL32))
        q = wire.euler_to_quaternion(math.radians(60.0), 0.0, 0.0)
        for _ in range(100):
            gcs.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0.5))
            gcs.fly(0.05)
        nav = [m for m in gcs.fly(0.5) if m.get_type() == "NAV_CONTROLLER_OUTPUT"]
        assert nav and nav[-1].nav_roll == pytest.approx(limit, abs=0.01)


@pytest.mark.parametrize("target", [18.0, 28.0])
def test_cruise_airspeed_parameter_moves_the_airspeed(target):
    """The mock's hold is proportional (companion.core.hold): it closes most of a step from
    the 25 m/s boot value, not all (measured 84 %; asserted at least 3/4)."""
    gcs = Gcs(MockAutopilot(MockConfig(flavour="px4", mode="LOITER")))
    gcs.send(mav.MAVLink_param_set_message(1, 1, b"FW_AIRSPD_TRIM", target,
                                           mav.MAV_PARAM_TYPE_REAL32))
    hud = [m for m in gcs.fly(40.0) if m.get_type() == "VFR_HUD"]
    assert abs(hud[-1].airspeed - target) < 0.25 * abs(target - 25.0)


def test_offboard_loss_action_parameter_picks_the_failsafe_mode():
    """COM_OBL_RC_ACT 3 (Return): the stream stopping for COM_OF_LOSS_T ends in AUTO_RTL."""
    gcs = Gcs(MockAutopilot(MockConfig(flavour="px4", mode="LOITER")))
    gcs.send(mav.MAVLink_param_set_message(
        1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 3))[0],
        mav.MAV_PARAM_TYPE_INT32))
    q = wire.euler_to_quaternion(0.0, 0.0, 0.0)
    for _ in range(40):
        gcs.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, q, 0, 0, 0, 0.5))
        gcs.fly(0.05)
    acks = gcs.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1,
                                                     6, 0, 0, 0, 0, 0))
    assert [a.result for a in acks if a.get_type() == "COMMAND_ACK"] == [0]
    assert gcs.mock.mode_name == "OFFBOARD"
    gcs.fly(1.5)
    assert gcs.mock.mode_name == "AUTO_RTL"


def test_sys_status_claims_no_failed_fence():
    """MAVProxy's fence module says "fence breach" when the GEOFENCE health bit is clear."""
    gcs = Gcs(MockAutopilot(MockConfig()))
    st = [m for m in gcs.fly(1.5) if m.get_type() == "SYS_STATUS"][-1]
    assert st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_present & mav.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_health & st.onboard_control_sensors_present == \
        st.onboard_control_sensors_present


@pytest.mark.parametrize("flavour", ["arduplane", "px4"])
def test_session_reads_params_and_reports_missing(flavour):
    mock = MockAutopilot(MockConfig(flavour=flavour))
    s = MavlinkSession(SessionConfig(param_timeout_s=2.0))
    names = ("COM_OBL_RC_ACT", "FW_R_LIM", "ROLL_LIMIT_DEG")
    events: list = []
    t = 0.0
    asked = False
    while t < 4.0:
        t += 0.02
        mock.advance(t)
        for f in mock.outgoing():
            events += s.receive(f, t)
        events += s.poll(t)
        if s.flavour is not None and not asked:
            s.read_params(names, t)
            asked = True
        for f in s.outgoing():
            mock.receive(f, t)
    got = [e for e in events if isinstance(e, ParamsRead)]
    assert len(got) == 1
    if flavour == "px4":
        assert got[0].values == {"COM_OBL_RC_ACT": 0.0, "FW_R_LIM": pytest.approx(45.0)}
        assert got[0].missing == ("ROLL_LIMIT_DEG",)
    else:
        assert got[0].values == {"ROLL_LIMIT_DEG": pytest.approx(45.0)}
        assert got[0].missing == ("COM_OBL_RC_ACT", "FW_R_LIM")


def test_statustext_chunks_reassemble():
    text = "companion: stopped commanding: telemetry stale (0.62 s since the last fix)!"
    msgs = wire.statustext_chunks(6, text, 7)
    rx = mav.MAVLink(None)
    dec = [rx.parse_buffer(m.pack(mav.MAVLink(None, 1, 191)))[0] for m in msgs]
    assert len(dec) == math.ceil(len(text.encode()) / 50)
    assert {d.id for d in dec} == {7} and [d.chunk_seq for d in dec] == list(range(len(dec)))
    raw = b"".join(d.text.encode() if isinstance(d.text, str) else d.text for d in dec)
    assert raw.decode() == text
    assert [m.id for m in wire.statustext_chunks(6, "short", 7)] == [0]
    accents = "é" * 30  # 60 bytes: the cut falls between characters, not inside one
    # the bytes as packed (pymavlink shows .text as ASCII with replacement characters)
    parts = [m._text_raw for m in wire.statustext_chunks(6, accents, 9)]
    assert [len(p) for p in parts] == [50, 10] and b"".join(parts).decode() == accents
    exact = wire.statustext_chunks(6, "x" * 100, 8)
    assert [len(m.text) for m in exact] == [50, 50, 0] and {m.id for m in exact} == {8}
