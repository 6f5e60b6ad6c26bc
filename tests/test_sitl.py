"""Opt-in: the companion against the real autopilots' SITL builds (``pytest -m sitl``).

Skipped unless an environment variable names the binary; never part of the default run or
CI. Build notes: ../shared/docs/real-sitl.md. Everything stays on loopback: set
``SITL_LOOPBACK_SO`` to the built ../shared/tools/loopback_only.c and it is preloaded into the
autopilot.

  PX4_SITL_BIN=/work/sitl/px4/build/px4_sitl_default/bin/px4   (PX4 SIH plane, airframe 10041)
  PX4_SITL_ETC=/work/sitl/px4/build/px4_sitl_default/etc        (default: BIN/../etc)
  ARDUPLANE_SITL_BIN=/work/sitl/ardupilot/build/sitl/bin/arduplane
  ARDUPLANE_SITL_DEFAULTS=.../Tools/autotest/models/plane.parm

Each flight: a GCS link (pymavlink) uploads a take-off, a leg into a 600 m orbit and arms in
AUTO; once the aircraft is up, ``companion run --engage`` flies the leg and the orbit; the
figures come from the companion's own tlog (the autopilot's GLOBAL_POSITION_INT, VFR_HUD,
HEARTBEAT), measured independently of the companion's trace:
- engage: the companion takes GUIDED / OFFBOARD once, no setpoint outside it;
- leg into an orbit: the steady orbit RMS and max of |d - R| (the issue's figures: PX4 NPFG
  1.31 m RMS; ArduPlane L1 2.94 m steady max), and on PX4 airspeed within 1 m/s of
  FW_AIRSPD_TRIM and height within 3 m of the hold;
- pilot takeover: the GCS switches to LOITER / Hold; the companion stops and never takes
  it back;
- stream freeze: the companion is SIGSTOPped 3 s; PX4 fails safe and returns to OFFBOARD
  by itself once the stream resumes, ArduPlane holds its GUIDED loiter; no height lost.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from companion.core.geo import LocalFrame
from companion.flight.missions import waypoint
from companion.mavlink.wire import M

pytestmark = pytest.mark.sitl

HOME = (-35.363261, 149.165230, 584.0)
ORBIT_R_M = 600.0


def _need(var: str) -> str:
    path = os.environ.get(var, "")
    if not path or not Path(path).exists():
        pytest.skip(f"{var} does not name a SITL binary (opt-in suite: ../shared/docs/"
                    "real-sitl.md)")
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    so = os.environ.get("SITL_LOOPBACK_SO")
    if so:
        env["LD_PRELOAD"] = so
    return env


def _mission(frame: LocalFrame) -> list:
    """Home, a take-off to 100 m, a 1.5 km leg north, then the 600 m orbit (ArduPilot
    numbering; PX4 is uploaded without the home item, as QGroundControl does)."""
    def at(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = frame.to_geodetic(n, e, 0.0)
        return lat, lon
    return [waypoint(0, *at(0, 0), 0.0),
            waypoint(1, *at(300, 0), 100.0, M.MAV_CMD_NAV_TAKEOFF),
            waypoint(2, *at(600, 0), 100.0),
            waypoint(3, *at(2100, 0), 100.0),
            waypoint(4, *at(2100, ORBIT_R_M), 100.0, M.MAV_CMD_NAV_LOITER_UNLIM, ORBIT_R_M)]


class Autopilot:
    """One SITL process and a GCS link to it (pymavlink)."""

    def __init__(self, flavour: str, tmp: Path) -> None:
        from pymavlink import mavutil

        self.flavour = flavour
        self.tmp = tmp
        if flavour == "px4":
            binary = _need("PX4_SITL_BIN")
            etc = os.environ.get("PX4_SITL_ETC") or str(Path(binary).parents[1] / "etc")
            env = _env() | {"PX4_SIMULATOR": "sihsim", "PX4_SYS_AUTOSTART": "10041"}
            self.proc = subprocess.Popen([binary, "-d", "-i", "0", etc], cwd=tmp, env=env,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550")
            self.companion_connect = "udpin:127.0.0.1:14540"
        else:
            binary = _need("ARDUPLANE_SITL_BIN")
            defaults = os.environ.get("ARDUPLANE_SITL_DEFAULTS", "")
            args = [binary, "--model", "plane", "--speedup", "1", "-w", "-I", "0",
                    "--home", ",".join(str(v) for v in HOME) + ",0"]
            if defaults:
                args += ["--defaults", defaults]
            self.proc = subprocess.Popen(args, cwd=tmp, env=_env(), stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL)
            self.gcs = self._tcp("tcp:127.0.0.1:5760", 60.0)
            self.companion_connect = "tcp:127.0.0.1:5762"
        if self.gcs.wait_heartbeat(timeout=60) is None:
            self.close()
            pytest.fail(f"{flavour} SITL sent no heartbeat in 60 s")

    @staticmethod
    def _tcp(conn: str, timeout_s: float):
        """Connect once the SITL's TCP port listens (it opens a few seconds after start)."""
        from pymavlink import mavutil

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return mavutil.mavlink_connection(conn, retries=0)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                select_wait = min(0.5, max(deadline - time.monotonic(), 0.0))
                time.sleep(select_wait)  # polling a port, with a deadline

    def close(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()

    def upload(self, items: list) -> None:
        """The mission protocol from the GCS link; PX4 gets no home item (seq 0 flown)."""
        skip = 1 if self.flavour == "px4" else 0
        msgs = [self.gcs.mav.mission_item_int_encode(
            self.gcs.target_system, self.gcs.target_component, it.seq - skip, it.frame,
            it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
            int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)), it.alt_m)
            for it in items[skip:]]
        self.gcs.waypoint_count_send(len(msgs))
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            msg = self.gcs.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT",
                                            "MISSION_ACK"], blocking=True, timeout=2)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                assert msg.type == M.MAV_MISSION_ACCEPTED, msg
                return
            self.gcs.mav.send(msgs[msg.seq])
        pytest.fail("mission upload not acknowledged")

    def mode(self, name: str) -> None:
        """A mode by pymavlink's name (PX4: its px4_map names, e.g. MISSION, LOITER = Hold)."""
        if self.flavour == "px4":
            self.gcs.set_mode(name)  # set_mode_px4 takes the name, not the mapping's tuple
        else:
            self.gcs.set_mode(self.gcs.mode_mapping()[name])

    def arm_and_take_off(self) -> None:
        self.mode("MISSION" if self.flavour == "px4" else "AUTO")
        self.gcs.arducopter_arm()
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            msg = self.gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
            if msg is not None and msg.relative_alt > 80_000:
                return
        pytest.fail("no take-off to 80 m in 180 s")


def _companion(ap: Autopilot, tmp: Path, mission_file: Path, extra: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "companion", "run", "--connect", ap.companion_connect,
           "--engage", "--tlog", str(tmp / "flight.tlog"), "--quiet", *extra]
    if ap.flavour == "px4":
        cmd += ["--config", str(ROOT / "configs" / "px4.toml"), "--mission", str(mission_file)]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _flight(tlog: Path, frame: LocalFrame, ap_sysid: int = 1) -> dict[str, np.ndarray]:
    """The autopilot's own records in the companion's tlog, read by pymavlink."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    pos, hud, modes = [], [], []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() != ap_sysid:
            continue
        t = m._timestamp
        if m.get_type() == "GLOBAL_POSITION_INT":
            n, e, _ = frame.to_ned(m.lat * 1e-7, m.lon * 1e-7, frame.alt0_m)
            pos.append((t, n, e, m.relative_alt * 1e-3))
        elif m.get_type() == "VFR_HUD":
            hud.append((t, m.airspeed))
        elif m.get_type() == "HEARTBEAT" and m.autopilot != M.MAV_AUTOPILOT_INVALID:
            modes.append((t, m.custom_mode))
    return {"pos": np.array(pos), "hud": np.array(hud), "modes": np.array(modes)}


# ----------------------------------------------------------------------------------------
# ArduPlane: each flight beside ArduPlane's own L1 flying the same task in the same sitting
# (two SITL instances, -I N: MAVLink on TCP 5760 + 10 N), in 5 m/s wind.

AP_WIND = {"SIM_WIND_SPD": 5.0, "SIM_WIND_DIR": 90.0}  # SITL wind: 5 m/s from the east
AP_PARAMS = AP_WIND | {
    "NAVL1_LIM_BANK": 30.0,  # L1 flies a 600 m loiter at its radius (0: 641 m; real-sitl.md)
    "WP_RADIUS": 50.0,
    # SIMSTATE (the SITL's true position; STREAM_EXTRA1 in libraries/GCS_MAVLink/
    # GCS_MAVLink_Parameters.cpp) at 10 Hz on every link, so it is in the companion's tlog
    "SR0_EXTRA1": 10.0, "SR1_EXTRA1": 10.0, "SR2_EXTRA1": 10.0,
}
# ArduPilot SITL's world is ArduPilot's spherical flat-earth (libraries/AP_Common/
# Location.cpp, R = 6378100 m): the tasks are laid out and measured in it
SPHERE = LocalFrame(*HOME, model="spherical")
AP_GUIDED, AP_AUTO = 15, 10  # ArduPlane mode numbers (ArduPlane/mode.h)
ORBIT_CENTRE = (2100.0, ORBIT_R_M)
ORBIT_CAPTURE_S = 90.0  # after reaching the orbit: then one orbit (about 171 s at 22 m/s)
ORBIT_STEADY_S = 175.0


class ArduPlane(Autopilot):
    """One ArduPlane SITL instance (its own directory: eeprom, DataFlash logs/) with the
    parameters ``params`` on top of ARDUPLANE_SITL_DEFAULTS, and a GCS link to it."""

    def __init__(self, tmp: Path, instance: int, params: dict[str, float]) -> None:
        binary = _need("ARDUPLANE_SITL_BIN")
        self.flavour, self.tmp = "arduplane", tmp
        tmp.mkdir(parents=True, exist_ok=True)
        extra = tmp / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
        defaults = [os.environ.get("ARDUPLANE_SITL_DEFAULTS", ""), str(extra)]
        args = [binary, "--model", "plane", "--speedup", "1", "-w", "-I", str(instance),
                "--home", ",".join(str(v) for v in HOME) + ",0",
                "--defaults", ",".join(d for d in defaults if d)]
        with open(tmp / "sitl.out", "w") as out:
            self.proc = subprocess.Popen(args, cwd=tmp, env=_env(), stdout=out,
                                         stderr=subprocess.STDOUT)
        port = 5760 + 10 * instance
        self.gcs = self._tcp(f"tcp:127.0.0.1:{port}", 60.0)
        self.companion_connect = f"tcp:127.0.0.1:{port + 2}"
        if self.gcs.wait_heartbeat(timeout=60) is None:
            self.close()
            pytest.fail("ArduPlane SITL sent no heartbeat in 60 s")

    def position(self, timeout_s: float = 1.0) -> tuple[float, float, float] | None:
        """The next GLOBAL_POSITION_INT on the GCS link: (north, east, height) in SPHERE."""
        m = self.gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=timeout_s)
        if m is None:
            return None
        n, e, _ = SPHERE.to_ned(m.lat * 1e-7, m.lon * 1e-7, HOME[2])
        return n, e, m.relative_alt * 1e-3

    def dataflash(self) -> Path:
        """The newest DataFlash log the SITL wrote (logs/ in its directory)."""
        logs = sorted((self.tmp / "logs").glob("*.BIN"), key=lambda p: p.stat().st_mtime)
        assert logs, f"no DataFlash log in {self.tmp / 'logs'}"
        return logs[-1]


def _fly(aps: list[ArduPlane], seconds: float, until=None) -> bool:
    """Real time passes (SITL at 1x) while every GCS link is read; True as soon as
    ``until(north, east, height)`` holds for the first autopilot's position."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for other in aps[1:]:
            while other.gcs.recv_match(blocking=False) is not None:
                pass
        pos = aps[0].position(timeout_s=min(1.0, max(deadline - time.monotonic(), 0.01)))
        if until is not None and pos is not None and until(*pos):
            return True
    return False


def _write_toml(path: Path, tables: dict) -> None:
    """A config of plain tables (and [[path]] arrays of tables) with scalar / list values."""
    def val(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)
    out = []
    for name, table in tables.items():
        for t in (table if isinstance(table, list) else [table]):
            out.append(f"[[{name}]]" if isinstance(table, list) else f"[{name}]")
            out += [f"{k} = {val(v)}" for k, v in t.items()]
    path.write_text("\n".join(out) + "\n")


def _ap_companion(ap: ArduPlane, tmp: Path, mission: dict, path: list | None = None
                  ) -> subprocess.Popen:
    """``companion run --engage`` with configs/arduplane.toml and what these flights change:
    geodesy spherical (ArduPilot SITL's world) and the mission."""
    import tomllib

    cfg = tomllib.loads((ROOT / "configs" / "arduplane.toml").read_text())
    cfg["connection"]["connect"] = ap.companion_connect
    cfg["companion"]["geodesy"] = "spherical"
    cfg["mission"] = mission
    if path:
        cfg["path"] = path
    _write_toml(tmp / "companion.toml", cfg)
    cmd = [sys.executable, "-m", "companion", "run", "--config", str(tmp / "companion.toml"),
           "--engage", "--tlog", str(tmp / "flight.tlog"), "--log-file", str(tmp / "companion.log")]
    with open(tmp / "companion.err", "w") as err:
        return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)


def _truth_tlog(tlog: Path) -> dict[str, np.ndarray]:
    """From the companion's tlog (pymavlink's reader): the SITL's true position (SIMSTATE)
    as (t, north, east) in SPHERE, the estimate (GLOBAL_POSITION_INT: t, n, e, height), the
    autopilot's modes (t, custom_mode), and the companion's MISSION_REQUEST_LIST times."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    sim, pos, modes, downloads = [], [], [], []
    while (m := log.recv_match()) is not None:
        t, kind = m._timestamp, m.get_type()
        if kind == "MISSION_REQUEST_LIST" and m.get_srcComponent() == 191:
            downloads.append(t)
        elif m.get_srcComponent() != 1:
            continue
        elif kind == "SIMSTATE":
            sim.append((t, *SPHERE.to_ned(m.lat * 1e-7, m.lng * 1e-7, HOME[2])[:2]))
        elif kind == "GLOBAL_POSITION_INT":
            n, e, _ = SPHERE.to_ned(m.lat * 1e-7, m.lon * 1e-7, HOME[2])
            pos.append((t, n, e, m.relative_alt * 1e-3))
        elif kind == "HEARTBEAT" and m.autopilot != M.MAV_AUTOPILOT_INVALID:
            modes.append((t, m.custom_mode))
    return {"sim": np.array(sim), "pos": np.array(pos), "modes": np.array(modes),
            "downloads": np.array(downloads)}


def _truth_dataflash(path: Path) -> np.ndarray:
    """The SITL's true position from its own DataFlash log (SIM.Lat/Lng): (t, n, e)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match(type="SIM")) is not None:
        out.append((m.TimeUS * 1e-6, *SPHERE.to_ned(m.Lat, m.Lng, HOME[2])[:2]))
    return np.array(out)


def _orbit_steady(track: np.ndarray) -> tuple[float, float, float]:
    """|d - R| over one orbit after the capture: (steady max, RMS, the window's start time).
    The orbit is reached when the track first passes the leg's end (north >= 2095 m)."""
    t_in = track[np.argmax(track[:, 1] >= ORBIT_CENTRE[0] - 5.0), 0]
    win = track[(track[:, 0] >= t_in + ORBIT_CAPTURE_S)
                & (track[:, 0] <= t_in + ORBIT_CAPTURE_S + ORBIT_STEADY_S)]
    assert len(win) > 0.8 * ORBIT_STEADY_S * 5, "less than one orbit recorded"
    d = np.hypot(win[:, 1] - ORBIT_CENTRE[0], win[:, 2] - ORBIT_CENTRE[1]) - ORBIT_R_M
    return float(np.abs(d).max()), float(np.sqrt(np.mean(d ** 2))), float(win[0, 0])


def test_arduplane_own_mission_orbit_freeze_and_takeover(tmp_path) -> None:
    """The autopilot's own mission (a leg into a 600 m orbit, [mission] source = autopilot)
    flown to the end, read once; steady orbit max at most 1.0 m and below L1's beside it; a
    3 s freeze survived in GUIDED with no height lost; the pilot's LOITER respected."""
    items = _mission(SPHERE)
    ours = ArduPlane(tmp_path / "companion", 0, AP_PARAMS)
    l1 = ArduPlane(tmp_path / "l1", 1, AP_PARAMS)
    try:
        for ap in (ours, l1):
            ap.upload(items)
            ap.mode("AUTO")
            ap.gcs.arducopter_arm()
        assert _fly([ours, l1], 180.0, lambda n, e, h: h > 80.0), "no take-off to 80 m"
        comp = _ap_companion(ours, tmp_path, {"source": "autopilot"})
        assert _fly([ours, l1], 240.0, lambda n, e, h: n >= ORBIT_CENTRE[0] - 5.0), \
            "the leg's end not reached"
        _fly([ours, l1], ORBIT_CAPTURE_S + ORBIT_STEADY_S + 5.0)
        comp.send_signal(signal.SIGSTOP)  # the stream freezes 3 s
        t_freeze = time.time()
        _fly([ours, l1], 3.0)
        comp.send_signal(signal.SIGCONT)
        _fly([ours, l1], 40.0)
        ours.mode("LOITER")  # the pilot takes over
        t_takeover = time.time()
        _fly([ours, l1], 20.0)
        comp.send_signal(signal.SIGINT)
        comp.wait(20)
    finally:
        ours.close()
        l1.close()
    f = _truth_tlog(tmp_path / "flight.tlog")
    peak, rms, t0 = _orbit_steady(f["sim"])
    l1_peak, l1_rms, _ = _orbit_steady(_truth_dataflash(l1.dataflash()))
    df_peak, _, _ = _orbit_steady(_truth_dataflash(ours.dataflash()))
    print(f"\narduplane orbit (SIMSTATE, companion tlog): steady max {peak:.2f} m, RMS "
          f"{rms:.2f} m; same flight from DataFlash SIM: max {df_peak:.2f} m; ArduPlane L1 "
          f"beside it: max {l1_peak:.2f} m, RMS {l1_rms:.2f} m; mission downloads "
          f"{len(f['downloads'])}")
    modes, pos = f["modes"], f["pos"]
    assert len(f["downloads"]) == 1  # read once: no re-download loop (issue 15: 185 in 189 s)
    steady = modes[(modes[:, 0] >= t0) & (modes[:, 0] <= t_freeze)]
    assert len(steady) and (steady[:, 1] == AP_GUIDED).all()  # the orbit flown in GUIDED
    assert peak <= 1.0 and peak < l1_peak
    assert rms <= l1_rms
    around = modes[(modes[:, 0] > t_freeze) & (modes[:, 0] < t_freeze + 20.0)]
    assert len(around) and (around[:, 1] == AP_GUIDED).all()  # ArduPlane held GUIDED
    before = pos[(pos[:, 0] > t_freeze - 30.0) & (pos[:, 0] < t_freeze)]
    after = pos[(pos[:, 0] > t_freeze) & (pos[:, 0] < t_freeze + 30.0)]
    print(f"height over the freeze: before {before[:, 3].min():.1f}-{before[:, 3].max():.1f} m,"
          f" after {after[:, 3].min():.1f}-{after[:, 3].max():.1f} m")
    assert after[:, 3].min() >= before[:, 3].min() - 3.0  # no height lost over the freeze
    late = modes[modes[:, 0] > t_takeover + 2.0]
    assert len(late) and not (late[:, 1] == AP_GUIDED).any()  # never taken back


def _line_mission(frame: LocalFrame) -> list:
    """Take-off, northbound on east -50 m to (1500, -50), a zero-turn LOITER_TURNS at
    (1500, 0) (done at once), then the line east 0 to (4500, 0): ArduPlane draws that leg
    from the loiter point, so the aircraft starts it 50 m parallel-offset (west)."""
    def at(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = frame.to_geodetic(n, e, 0.0)
        return lat, lon
    return [waypoint(0, *at(0, 0), 0.0),
            waypoint(1, *at(300, 0), 100.0, M.MAV_CMD_NAV_TAKEOFF),
            waypoint(2, *at(600, -50), 100.0),
            waypoint(3, *at(1500, -50), 100.0),
            waypoint(4, *at(1500, 0), 100.0, M.MAV_CMD_NAV_LOITER_TURNS, 60.0),
            waypoint(5, *at(4500, 0), 100.0),
            waypoint(6, *at(4500, 600), 100.0, M.MAV_CMD_NAV_LOITER_UNLIM, ORBIT_R_M)]


def _line_figures(track: np.ndarray) -> tuple[float, float, float]:
    """On the line east = 0 from north 1300 to 4300 m, entered from east -50: (overshoot
    beyond the line, max |east| over the last 1000 m, time from north 1450 m (where both
    laws start the line) to |east| < 1 m for good)."""
    on = track[(track[:, 1] >= 1300.0) & (track[:, 1] <= 4300.0)]
    overshoot = max(0.0, float(on[:, 2].max()))
    steady = float(np.abs(on[on[:, 1] >= 3300.0, 2]).max())
    outside = np.nonzero(np.abs(on[:, 2]) >= 1.0)[0]
    t_start = on[np.argmax(on[:, 1] >= 1450.0), 0]
    settle = float(on[outside[-1], 0] - t_start) if len(outside) else 0.0
    return overshoot, steady, settle


def test_arduplane_line_parallel_start(tmp_path) -> None:
    """A line entered 50 m parallel-offset in 5 m/s cross wind: overshoot at most 2.0 m,
    beside ArduPlane L1 on the same line."""
    items = _line_mission(SPHERE)
    ours = ArduPlane(tmp_path / "companion", 2, AP_PARAMS)
    l1 = ArduPlane(tmp_path / "l1", 3, AP_PARAMS)
    try:
        for ap in (ours, l1):
            ap.upload(items)
            ap.mode("AUTO")
            ap.gcs.arducopter_arm()
        # engage (3 s parameter read, 1 s of setpoints, the mode change) near north 1450 m
        assert _fly([ours, l1], 300.0, lambda n, e, h: n >= 1330.0), "north 1330 m not reached"
        comp = _ap_companion(ours, tmp_path, {
            "source": "config", "origin_lat_deg": HOME[0], "origin_lon_deg": HOME[1],
            "origin_alt_m": HOME[2]}, [
            {"type": "line", "from_m": [1000.0, 0.0], "to_m": [4500.0, 0.0]},
            {"type": "orbit", "centre_m": [4500.0, ORBIT_R_M], "radius_m": ORBIT_R_M,
             "direction": "cw"}])
        assert _fly([ours, l1], 240.0, lambda n, e, h: n >= 4350.0), "north 4350 m not reached"
        _fly([ours, l1], 10.0)
        comp.send_signal(signal.SIGINT)
        comp.wait(20)
    finally:
        ours.close()
        l1.close()
    f = _truth_tlog(tmp_path / "flight.tlog")
    engaged = f["modes"][f["modes"][:, 1] == AP_GUIDED, 0]
    assert len(engaged)
    sim = f["sim"]
    at_engage = sim[np.argmin(np.abs(sim[:, 0] - engaged[0]))]
    over, steady, settle = _line_figures(sim)
    l1_over, l1_steady, l1_settle = _line_figures(_truth_dataflash(l1.dataflash()))
    print(f"\narduplane line (SIMSTATE): engaged at north {at_engage[1]:.0f} m east "
          f"{at_engage[2]:.1f} m; overshoot {over:.2f} m, steady max {steady:.2f} m, settled "
          f"in {settle:.1f} s; ArduPlane L1 beside it: overshoot {l1_over:.2f} m, steady max "
          f"{l1_steady:.2f} m, settled in {l1_settle:.1f} s")
    assert at_engage[2] <= -45.0  # a 50 m parallel start
    assert over <= 2.0
