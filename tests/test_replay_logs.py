"""Replay of the autopilots' own logs: ArduPilot DataFlash (.bin) and PX4 ULog (.ulg), chosen
by content; the autopilot's own cross-track is read back independently (pymavlink's DFReader,
pyulog) and compared with what replay reports."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import ROOT

from companion.app.cli import main
from companion.app.replay import replay
from companion.core.path import Orbit

LOGS = ROOT.parent / "shared" / "logs"
BIN = LOGS / "arduplane_sitl_l1_line_offset50_w5.bin"
ULG = LOGS / "px4_sih_plane_npfg_orbit600_w5.ulg"
need_logs = pytest.mark.skipif(not BIN.exists() or not ULG.exists(),
                               reason="../shared/logs (real autopilot logs) not present")


def _run(log, out, *extra) -> dict:
    assert main(["replay", str(log), "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "metrics.json").read_text())


@need_logs
def test_dataflash_replays_with_ntun_xt_as_the_autopilots_figure(tmp_path) -> None:
    from pymavlink import DFReader

    # the log's own records, read independently
    r = DFReader.DFReader_binary(str(BIN))
    recs: dict[str, list] = {"NTUN": [], "CMD": [], "POS": []}
    while (m := r.recv_match(type=list(recs))) is not None:
        recs[m.get_type()].append(m)
    ntun, cmd = recs["NTUN"], recs["CMD"]
    m = _run(BIN, tmp_path / "r")
    assert m["log_format"] == "DataFlash (.bin)" and m["vehicle"]["flavour"] == "arduplane"
    assert m["mission_items"] == cmd[-1].CTot == 7
    assert m["path_source"] == "log mission" and (tmp_path / "r" / "track.png").exists()
    assert (tmp_path / "r" / "replay.csv").stat().st_size > 100_000
    rows = replay(str(BIN), progress=False).rows
    t = rows["t_s"]
    assert t.size == len(recs["POS"])
    t0 = recs["POS"][0].TimeUS * 1e-6 - t[0]  # replay's time origin
    t_xt = np.array([x.TimeUS * 1e-6 - t0 for x in ntun])
    ap = rows["autopilot_xtrack_m"]
    ok = np.isfinite(ap)
    assert ok.sum() > 9000
    # the column is NTUN.XT at the fix times (logged in the same loop)
    want = np.interp(t[ok], t_xt, [x.XT for x in ntun])
    assert np.max(np.abs(ap[ok] - want)) < 1e-6
    # agreement where the autopilot is off its path (measured: median 0.10 m, p95 1.23 m)
    off = m["xtrack_off_path"]
    assert off["fixes"] > 1000
    assert off["median_abs_diff_m"] < 0.2 and off["p95_abs_diff_m"] < 2.5
    # the 3 km northbound leg (seq 4, at the home longitude) entered from the leg 50 m west
    # of it: ys starts at -50 m (left of the leg) and ends within 0.1 m
    ys = rows["ys_m"]
    leg = (rows["seq"] == 4) & np.isfinite(ys)
    assert ys[leg][0] == pytest.approx(-50.0, abs=1.0) and abs(ys[leg][-50:]).max() < 0.1


@need_logs
def test_ulog_replays_with_npfg_track_error_and_the_600m_orbit(tmp_path) -> None:
    pyulog = pytest.importorskip("pyulog", reason="pyulog (the [ulog] extra) not installed")
    u = pyulog.ULog(str(ULG), ["npfg_status"])
    ns = u.get_dataset("npfg_status").data
    m = _run(ULG, tmp_path / "u", "--no-plots")
    assert m["log_format"] == "ULog (.ulg)" and m["vehicle"]["flavour"] == "px4"
    res = replay(str(ULG), progress=False)
    orbits = [s for s in res.mission.segments if isinstance(s, Orbit)]
    assert [(o.radius_m, o.clockwise) for o in orbits] == [(600.0, False)]
    rows = res.rows
    orbit = (rows["seq"] == 3) & np.isfinite(rows["ys_m"])
    t = rows["t_s"][orbit]
    track = np.interp(t, (ns["timestamp"] - u.start_timestamp) * 1e-6,
                      ns["signed_track_error"])
    diff = np.abs(rows["ys_m"][orbit] - track)
    assert orbit.sum() > 3000
    assert np.median(diff) < 2.0  # measured 0.69 m on the 600 m orbit
    off = m["xtrack_off_path"]
    assert off["median_abs_diff_m"] < 0.4 and off["p95_abs_diff_m"] < 3.7  # 0.19, 1.83


@need_logs
def test_format_is_chosen_by_content_not_name(tmp_path) -> None:
    as_tlog = tmp_path / "flight.tlog"
    shutil.copy(BIN, as_tlog)
    assert _run(as_tlog, tmp_path / "a", "--no-plots")["log_format"] == "DataFlash (.bin)"
    as_bin = tmp_path / "flight.bin"
    shutil.copy(ULG, as_bin)
    assert _run(as_bin, tmp_path / "b", "--no-plots")["log_format"] == "ULog (.ulg)"


@need_logs
@pytest.mark.parametrize("src,cut", [(BIN, 3000), (ULG, 5000)])
def test_damaged_logs_are_one_line_and_exit_2(tmp_path, capsys, src, cut) -> None:
    bad = tmp_path / f"cut{src.suffix}"
    bad.write_bytes(src.read_bytes()[:cut])
    junk = tmp_path / f"junk{src.suffix}"
    junk.write_bytes(src.read_bytes()[:8] + bytes(range(256)) * 40)
    for p in (bad, junk):
        assert main(["replay", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"companion: error: {p}:")


@need_logs
def test_report_real_autopilot_numbers_are_the_logs_own(tmp_path) -> None:
    """reproduce-paper's "Against a real autopilot" figures for ArduPlane: recomputed here
    from the raw NTUN.XT records between the "Mission: 4" and "Mission: 5" announcements
    (0.5 s after the first), in our sign (+ right: -XT on a leg)."""
    from pymavlink import DFReader

    from companion.app.realref import TASKS, real_autopilot_section, task_metrics
    from companion.core.metrics import tracking_metrics

    r = DFReader.DFReader_binary(str(BIN))
    xt, starts = [], {}
    while (m := r.recv_match(type=["NTUN", "MSG"])) is not None:
        if m.get_type() == "MSG" and m.Message.startswith("Mission: "):
            starts[int(m.Message.split()[1])] = m.TimeUS * 1e-6
        elif m.get_type() == "NTUN":
            xt.append((m.TimeUS * 1e-6, -m.XT))
    t = np.array([a for a, _ in xt])
    y = np.array([b for _, b in xt])
    sel = (t >= starts[4] + 0.5) & (t < starts[5])
    want = tracking_metrics(t[sel] - t[sel][0], y[sel], np.zeros(sel.sum()), 1.0,
                            0.5 * (t[sel][-1] - t[sel][0]))
    got = task_metrics(LOGS, TASKS[0])
    assert got is not None
    assert got["overshoot_m"] == pytest.approx(want["overshoot_m"], abs=0.05)
    assert got["settle_time_s"] == pytest.approx(want["settle_time_s"], abs=0.1)
    assert got["steady_max_abs_ys_m"] == pytest.approx(want["steady_max_abs_ys_m"], abs=0.05)
    text = real_autopilot_section(LOGS)
    assert f"overshoot {want['overshoot_m']:.2f} m" in text


@need_logs
def test_column_decoding_equals_dfreaders_own_records() -> None:
    """companion.app.dfcolumns decodes every record of a type at once; each value equals the
    one DFReader's recv_match gives for that record."""
    from pymavlink import DFReader

    from companion.app.dataflash import WANTED
    from companion.app.dfcolumns import columns

    cols = {n: columns(DFReader.DFReader_binary(str(BIN)), n) for n in WANTED}
    ref: dict[str, list] = {n: [] for n in WANTED}
    r = DFReader.DFReader_binary(str(BIN))
    while (m := r.recv_match(type=WANTED)) is not None:
        ref[m.get_type()].append(m)
    for name, msgs in ref.items():
        c = cols[name]
        assert len(msgs) == len(c["TimeUS"]) > 0, name
        for col, got in c.items():
            want = [getattr(m, col) for m in msgs]
            if got.dtype == object:
                assert list(got) == want, (name, col)
            else:
                np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float),
                                           rtol=0, atol=1e-9, err_msg=f"{name}.{col}")
