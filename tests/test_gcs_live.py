"""What a ground station sees of the companion: NAMED_VALUE_FLOAT live values and STATUSTEXT
(chunked past 50 bytes) on engage, stop and failsafe, decoded with pymavlink's own parser."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from harness import Loop
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_missions import wp

from companion.core.guidance import BankLimits
from companion.flight.controller import CompanionConfig
from sitl_mock.vehicle import MockConfig

MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 3000, 0))


def _capture(loop: Loop) -> list:
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    got: list = []

    def tap(frame: bytes) -> bool:
        for m in rx.parse_buffer(frame) or []:
            got.append((loop.t, m))
        return True

    loop.to_mock = tap
    return got


def got2_id(got: list) -> int:
    """The id of the last chunked text (the refusal)."""
    return [m.id for _, m in got if m.get_type() == "STATUSTEXT" and m.id][-1]


def _texts(got: list) -> list[str]:
    """STATUSTEXT reassembled as a GCS does (chunks of one id in chunk_seq order)."""
    out: list[str] = []
    pending: dict[int, list] = {}
    for _, m in got:
        if m.get_type() != "STATUSTEXT":
            continue
        raw = m._text_raw.split(b"\0", 1)[0]
        if m.id == 0:
            out.append(raw.decode())
            continue
        pending.setdefault(m.id, []).append((m.chunk_seq, raw))
        if len(raw) < 50:
            out.append(b"".join(r for _, r in sorted(pending.pop(m.id))).decode())
    return out


@pytest.mark.parametrize("hz", [5.0, 2.0])
def test_named_values_at_the_configured_rate_match_the_guidance(hz):
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION, start_east_m=40.0),
                CompanionConfig(engage=True, live_values_hz=hz))
    got = _capture(loop)
    loop.run(30.0)
    nv = [(t, m) for t, m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
    names = {m.name for _, m in nv}
    assert names == {"YS_M", "V_YS_M_S", "Q1", "BANK_DEG", "LEG"}
    ys = [(t, m.value) for t, m in nv if m.name == "YS_M"]
    span = ys[-1][0] - ys[0][0]
    assert (len(ys) - 1) / span == pytest.approx(hz, rel=0.05)
    tr = loop.core.trace.columns()
    # each value is the guidance's at the last fix before it was sent
    for t, v in ys[::10]:
        k = int(np.searchsorted(tr["t_s"], t, side="right")) - 1
        assert v == pytest.approx(float(tr["ys_m"][k]), abs=1e-4)
    bank = [(t, m.value) for t, m in nv if m.name == "BANK_DEG"]
    for t, v in bank[::10]:
        k = int(np.searchsorted(tr["t_s"], t, side="right")) - 1
        assert v == pytest.approx(math.degrees(float(tr["bank_cmd_rad"][k])), abs=1e-3)
    assert ys[0][1] > 30.0 and abs(ys[-1][1]) < 1.0  # it converged from 40 m off


def test_no_named_values_when_off_or_not_guiding():
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION),
                CompanionConfig(engage=False))
    got = _capture(loop)
    loop.run(10.0)
    assert not [m for _, m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
    loop2 = Loop(MockConfig(flavour="arduplane", mission=MISSION),
                 CompanionConfig(engage=True, live_values_hz=0.0))
    got2 = _capture(loop2)
    loop2.run(10.0)
    assert loop2.core.commanding
    assert not [m for _, m in got2 if m.get_type() == "NAMED_VALUE_FLOAT"]


def test_statustext_on_engage_stop_and_failsafe_long_ones_chunked():
    cfg = CompanionConfig(engage=True)
    cfg = replace(cfg, failsafe=replace(cfg.failsafe, stale_action="wings_level"))
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION, start_east_m=40.0), cfg)
    got = _capture(loop)
    loop.run(10.0)
    loop.telemetry_enabled = False  # telemetry stops reaching the companion
    tap = loop.to_mock
    loop.run(1.0)
    loop.telemetry_enabled = True
    loop.to_mock = tap
    loop.run(5.0)
    texts = _texts(got)
    assert "companion: commanding: GUIDED, armed, leg 0" in texts
    assert "companion: stopped commanding: telemetry stale" in texts
    assert "companion: telemetry stale: wings level for 5 s" in texts
    # a refusal is longer than one STATUSTEXT: the GCS gets it whole, in chunks
    loop2 = Loop(MockConfig(flavour="arduplane", mission=MISSION),
                 CompanionConfig(engage=True, bank=BankLimits(math.radians(50.0))))
    got2 = _capture(loop2)
    loop2.run(3.0)
    want = ("companion: refusing to engage: config bank limit 50 deg exceeds the autopilot's "
            "ROLL_LIMIT_DEG 45 deg")
    texts2 = _texts(got2)
    assert texts2 == ["companion: config bank limit 50 deg differs from the autopilot's "
                      "ROLL_LIMIT_DEG 45 deg", want]
    chunks = [m for _, m in got2 if m.get_type() == "STATUSTEXT" and m.id == got2_id(got2)]
    n = math.ceil(len(want.encode()) / 50)
    assert len(chunks) == n and len({m.id for m in chunks}) == 1 and chunks[0].id > 0
    assert [m.chunk_seq for m in chunks] == list(range(n))


def test_mavproxy_graph_plots_the_live_values(monkeypatch):
    """MAVProxy's own graph code takes ``graph NAMED_VALUE_FLOAT[YS_M].value`` (its pattern
    wants upper-case names) and evaluates it, as it does on every packet, to the value the
    companion sent; its plotting window is replaced by a stub (no display in tests)."""
    graph_mod = pytest.importorskip("MAVProxy.modules.mavproxy_graph",
                                    reason="MAVProxy (pip install MAVProxy) not installed")
    from types import SimpleNamespace

    from pymavlink import mavutil

    monkeypatch.setattr(graph_mod.live_graph, "LiveGraph", lambda *a, **k: None)
    loop = Loop(MockConfig(flavour="arduplane", mission=MISSION, start_east_m=40.0),
                CompanionConfig(engage=True))
    got = _capture(loop)
    loop.run(15.0)
    messages: dict = {}
    last: dict[str, float] = {}
    for _, m in got:
        if m.get_type() == "NAMED_VALUE_FLOAT":
            mavutil.add_message(messages, "NAMED_VALUE_FLOAT", m)
            last[m.name] = m.value
    state = SimpleNamespace(legend={}, timespan=20.0, tickresolution=0.2)
    fields = [f"NAMED_VALUE_FLOAT[{n}].value" for n in ("YS_M", "V_YS_M_S", "Q1", "BANK_DEG",
                                                         "LEG")]
    g = graph_mod.Graph(state, fields)
    for f, name in zip(g.fields, ("YS_M", "V_YS_M_S", "Q1", "BANK_DEG", "LEG"), strict=True):
        assert mavutil.evaluate_expression(f, messages) == pytest.approx(last[name])
