"""The field-level fuzzer (bench/fuzz_fields.py), seeded, 20,000 messages: every consumed
message type with one field NaN, +/-inf, extreme, sign-flipped or random, into a commanding
companion. No exception; no non-finite or out-of-range setpoint on the wire (decoded with
pymavlink)."""

import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))

from fuzz_fields import fuzz  # noqa: E402


def test_20000_fuzzed_fields_no_exception_and_no_bad_setpoint() -> None:
    r = fuzz(20_000, seed=7)
    assert r.exceptions == 0, r.first_error
    assert r.messages == 20_000 and r.segments == 10
    assert r.bad_setpoints == 0
    assert r.setpoints > 200  # it was commanding: the checks saw real setpoints
    # every consumed type was fuzzed, and the boundary dropped what it must
    types = {k.split(".")[0] for k in r.by_type}
    assert len(types) == 17
    assert sum(r.dropped.values()) > 2000
    assert {k.split(".")[0] for k in r.dropped} >= {
        "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "HEARTBEAT", "SYS_STATUS",
        "EXTENDED_SYS_STATE", "HOME_POSITION", "COMMAND_ACK", "STATUSTEXT", "MISSION_ITEM",
        "MISSION_ACK", "NAV_CONTROLLER_OUTPUT", "POSITION_TARGET_GLOBAL_INT"}
