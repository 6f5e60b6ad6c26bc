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

ArduPlane flies each task beside a second SITL instance flying it with its own L1, and adds a
50 m parallel line start; truth from SIMSTATE and the DataFlash SIM. The exact command and
the measured figures: docs/sitl.md.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from companion.core.geo import LocalFrame
from companion.flight.missions import waypoint, write_mission_file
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

    def upload(self, items: list, skip: int | None = None) -> None:
        """The mission protocol from the GCS link; PX4 gets no home item (seq 0 flown): an
        ArduPilot-numbered list loses its item 0 unless ``skip`` = 0 (already PX4's)."""
        skip = (1 if self.flavour == "px4" else 0) if skip is None else skip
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
            # DO_SET_MODE from px4_map's (base, main, sub) ourselves: pymavlink's set_mode
            # picks PX4 or ArduPilot encoding by the last HEARTBEAT heard, and PX4 forwards
            # the companion's (autopilot INVALID) onto this link
            from pymavlink import mavutil

            base, main, sub = mavutil.px4_map[name]
            self.gcs.mav.command_long_send(self.gcs.target_system, self.gcs.target_component,
                                           M.MAV_CMD_DO_SET_MODE, 0, base, main, sub, 0, 0, 0,
                                           0)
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
    # GCS_MAVLink_Parameters.cpp) at 25 Hz on every link, so it is in the companion's tlog
    # (MAVn_: the n-th MAVLink channel, libraries/GCS_MAVLink/GCS.cpp; SRn_ before 4.7)
    "MAV1_EXTRA1": 25.0, "MAV2_EXTRA1": 25.0, "MAV3_EXTRA1": 25.0,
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

    def ready(self, timeout_s: float = 120.0) -> None:
        """Until the EKF uses GPS (STATUSTEXT "EKFn IMUm is using GPS"): before that, a
        mission upload is refused (MISSION_ACK NO_SPACE) and arming fails."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
            if m is not None and "is using GPS" in m.text:
                return
        pytest.fail(f"ArduPlane SITL in {self.tmp}: EKF not using GPS in {timeout_s:.0f} s")

    def arm_in_auto(self, timeout_s: float = 60.0) -> None:
        """AUTO and arm, asked again every 2 s until the HEARTBEAT says armed."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.mode("AUTO")
            self.gcs.arducopter_arm()
            m = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
            if (m is not None and m.get_srcComponent() == 1
                    and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED):
                return
        pytest.fail(f"ArduPlane SITL in {self.tmp} did not arm in AUTO in {timeout_s:.0f} s")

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
            ap.ready()
            ap.upload(items)
            ap.arm_in_auto()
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
    # measured (docs/sitl.md): 0.18 m steady max, 0.09 m RMS (both from SIMSTATE and from the
    # DataFlash SIM); L1 beside it 2.90 m, 1.92 m. The issue asks at most 1.0 m, below L1
    assert peak <= 0.36 and peak < l1_peak and abs(df_peak - peak) <= 0.05
    assert rms <= 0.18 and rms < l1_rms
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
            ap.ready()
            ap.upload(items)
            ap.arm_in_auto()
        # the companion flies the same geometry as the mission: the leg on east -50 m, then
        # the line (switching at the plane through the first leg's end), so its wind
        # estimate (5 s low-pass) has settled before the line starts
        assert _fly([ours, l1], 180.0, lambda n, e, h: h > 80.0), "no take-off to 80 m"
        comp = _ap_companion(ours, tmp_path, {
            "source": "config", "origin_lat_deg": HOME[0], "origin_lon_deg": HOME[1],
            "origin_alt_m": HOME[2]}, [
            {"type": "line", "from_m": [600.0, -50.0], "to_m": [1450.0, -50.0]},
            {"type": "line", "from_m": [1450.0, 0.0], "to_m": [4500.0, 0.0]},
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
    sim = f["sim"]
    guided = f["modes"][f["modes"][:, 1] == AP_GUIDED, 0]
    assert len(guided) and guided[0] < sim[np.argmax(sim[:, 1] >= 1300.0), 0]
    at_start = sim[np.argmax(sim[:, 1] >= 1450.0)]
    over, steady, settle = _line_figures(sim)
    l1_over, l1_steady, l1_settle = _line_figures(_truth_dataflash(l1.dataflash()))
    print(f"\narduplane line (SIMSTATE): at north {at_start[1]:.0f} m east "
          f"{at_start[2]:.1f} m; overshoot {over:.2f} m, steady max {steady:.2f} m, settled "
          f"in {settle:.1f} s; ArduPlane L1 beside it: overshoot {l1_over:.2f} m, steady max "
          f"{l1_steady:.2f} m, settled in {l1_settle:.1f} s")
    assert at_start[2] <= -45.0  # a 50 m parallel start
    # measured (docs/sitl.md): overshoot 0.11 m, steady 0.05 m, settled in 9.0 s (q2 = 4 in
    # configs/arduplane.toml; 2.2-3.0 m with q2 = 2); L1 4.64 m, 0.16 m, 18.0 s
    assert over <= 0.22 and over < l1_over  # the issue asks at most 2.0 m
    assert steady <= 0.10 and settle <= 18.0 and settle < l1_settle


# ---- PX4 SIH (airframe 10041) ----------------------------------------------------------------
# PX4 flies its own mission first (its NPFG on the same orbit, the same sitting), then the
# companion takes the orbit over in OFFBOARD. Figures come from PX4's own ULog: SIH's
# vehicle_global_position_groundtruth (SIH integrates in ECEF, so its lat/lon are WGS-84;
# distances by pyproj's geodesic, independently of the companion), vehicle_status.nav_state
# and airspeed_validated; the windows are marked on PX4's boot clock (time_boot_ms on the GCS
# link is hrt_absolute_time / 1000, the clock of the ULog's timestamps).

# vehicle_status.nav_state (msg/VehicleStatus.msg)
NAV_MISSION, NAV_LOITER, NAV_OFFBOARD = 3, 4, 14
PX4_ORBIT_SEQ = 2  # the loiter's seq in PX4's numbering (no home item)
SETTLE_S, WINDOW_S = 30.0, 150.0  # after entering the orbit / OFFBOARD; then measured
PX4_TRIM_M_S = 13.0


class Px4Sih(Autopilot):
    """PX4 SIH in ``tmp`` (its rootfs: parameters, log/), a GCS link on UDP 14550 that sends
    GCS heartbeats at 1 Hz and keeps PX4's latest state while the test waits on it."""

    def __init__(self, tmp: Path) -> None:  # not super().__init__: the generic start
        from pymavlink import mavutil

        binary = _need("PX4_SITL_BIN")
        etc = os.environ.get("PX4_SITL_ETC") or str(Path(binary).parents[1] / "etc")
        env = _env() | {"PX4_SIMULATOR": "sihsim", "PX4_SYS_AUTOSTART": "10041",
                        "LOOPBACK_SHIM_LOG": str(tmp / "loopback_shim.log")}
        self.flavour, self.tmp = "px4", tmp
        self._out = open(tmp / "px4.out", "w")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen([binary, "-d", "-i", "0", etc], cwd=tmp, env=env,
                                     stdin=subprocess.DEVNULL, stdout=self._out,
                                     stderr=subprocess.STDOUT)
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=255,
                                              source_component=190)
        self.companion_connect = "udpin:127.0.0.1:14540"
        self.last: dict[str, object] = {}
        self.texts: list[str] = []
        self.boot_s = 0.0
        self._hb_at = -1.0
        if not self.pump(60.0, lambda: "HEARTBEAT" in self.last):
            self.close()
            pytest.fail("PX4 SITL sent no heartbeat in 60 s")
        self.gcs.target_system, self.gcs.target_component = 1, 1
        # rc.fw_defaults sets MIS_TKO_LAND_REQ 2 (a mission needs a landing): these test
        # missions end in a loiter or at a waypoint, as the flights did
        self.param_set("MIS_TKO_LAND_REQ", 0, int32=True)
        # the SIH plane cannot fly its default FW_AIRSPD_TRIM (15 m/s) level: PX4's own TECS
        # sits at full throttle at 13.6 m/s CAS (tecs_status.throttle_sp 1.0, measured), so
        # both PX4 and the companion are given a trim it can fly
        self.param_set("FW_AIRSPD_TRIM", PX4_TRIM_M_S)

    def close(self) -> None:
        super().close()
        self._out.close()

    def pump(self, timeout_s: float, until=lambda: False) -> bool:
        """Read the link until ``until()`` or the timeout (False); GCS heartbeats meanwhile."""
        deadline = time.monotonic() + timeout_s
        while not until():
            now = time.monotonic()
            if now >= deadline:
                return False
            if now - self._hb_at >= 1.0:
                self._hb_at = now
                self.gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.gcs.recv_match(blocking=True, timeout=min(0.2, deadline - now))
            if m is not None and m.get_srcSystem() == 1 and m.get_type() != "BAD_DATA":
                self._take(m)
        return True

    def _take(self, m) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT" and (m.get_srcComponent() != 1
                                    or m.autopilot == M.MAV_AUTOPILOT_INVALID):
            return
        self.last[kind] = m
        if hasattr(m, "time_boot_ms"):
            self.boot_s = max(self.boot_s, m.time_boot_ms * 1e-3)
        if kind == "STATUSTEXT":
            self.texts.append(m.text)

    @property
    def custom_mode(self) -> int:
        return self.last["HEARTBEAT"].custom_mode  # type: ignore[attr-defined]

    @property
    def armed(self) -> bool:
        return bool(self.last["HEARTBEAT"].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def seq(self) -> int:
        mc = self.last.get("MISSION_CURRENT")
        return -1 if mc is None else mc.seq  # type: ignore[attr-defined]

    def home_frame(self) -> LocalFrame:
        """The local frame at SIH's start position (where PX4 arms: its home)."""
        assert self.pump(60.0, lambda: "GLOBAL_POSITION_INT" in self.last), "no position"
        g = self.last["GLOBAL_POSITION_INT"]
        return LocalFrame(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)  # type: ignore[attr-defined]

    def param(self, name: str) -> float:
        self.last.pop("PARAM_VALUE", None)
        for _ in range(5):
            self.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
            if self.pump(2.0, lambda: getattr(self.last.get("PARAM_VALUE"), "param_id", "")
                         == name):
                return float(self.last["PARAM_VALUE"].param_value)  # type: ignore[attr-defined]
        pytest.fail(f"PX4 did not answer PARAM_REQUEST_READ {name}")

    def param_set(self, name: str, value: float, int32: bool = False) -> None:
        """PARAM_SET, confirmed by PARAM_VALUE; an INT32 is sent as PX4 reads one: the int's
        bytes in param_value (mavlink_parameters.cpp copies MAV_PARAM_TYPE_INT32 bytewise)."""
        import struct

        wire_value = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 else value
        kind = M.MAV_PARAM_TYPE_INT32 if int32 else M.MAV_PARAM_TYPE_REAL32
        for _ in range(5):
            self.last.pop("PARAM_VALUE", None)
            self.gcs.mav.param_set_send(1, 1, name.encode(), wire_value, kind)
            if self.pump(2.0, lambda: getattr(self.last.get("PARAM_VALUE"), "param_id", "")
                         == name):
                return
        pytest.fail(f"PX4 did not confirm PARAM_SET {name}")

    def arm_in_mission(self) -> None:
        """MISSION, then arm; retried while PX4's preflight checks (EKF) still refuse."""
        for _ in range(36):
            self.mode("MISSION")
            self.gcs.arducopter_arm()
            if self.pump(5.0, lambda: self.armed):
                return
        pytest.fail(f"PX4 would not arm in MISSION in 180 s: {self.texts[-5:]}")

    def disarm_force(self) -> None:
        """Ends the flight so the logger closes the ULog (MAV_CMD_COMPONENT_ARM_DISARM,
        param2 21196 forces it in the air)."""
        self.gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                       0, 0, 0, 0, 0)
        self.pump(5.0, lambda: not self.armed)


def _px4_companion(px: Px4Sih, tmp: Path, extra: list[str], name: str = "companion"):
    """``companion run`` with configs/px4.toml (PX4's own mission, engage), its tlog and log
    in tmp."""
    cmd = [sys.executable, "-m", "companion", "run", "--config",
           str(ROOT / "configs" / "px4.toml"), "--connect", px.companion_connect, "--engage",
           "--tlog", str(tmp / f"{name}.tlog"), "--log-level", "info",
           "--log-file", str(tmp / f"{name}.log"), "--quiet", *extra]
    err = open(tmp / f"{name}.err", "w")  # noqa: SIM115 (the child holds it; a pipe could fill)
    # each process its own state directory: a fresh process, no pilot latch from another
    env = dict(os.environ) | {"XDG_STATE_HOME": str(tmp / f"state-{name}")}
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=err,
                            stderr=subprocess.STDOUT, text=True)


def _stop(comp: subprocess.Popen) -> None:
    comp.send_signal(signal.SIGINT)
    try:
        comp.wait(20)
    except subprocess.TimeoutExpired:
        comp.kill()


def _px4_items(frame: LocalFrame, points: list[tuple[float, float, int, float]]) -> list:
    """PX4-numbered items (seq 0 flown) from (north, east, command, param3) in ``frame``."""
    out = []
    for seq, (n, e, cmd, p3) in enumerate(points):
        lat, lon, _ = frame.to_geodetic(n, e, 0.0)
        out.append(waypoint(seq, lat, lon, 100.0, cmd, p3))
    return out


def _ulog(tmp: Path) -> dict[str, dict[str, np.ndarray]]:
    """PX4's own ULog of the flight (pyulog), topic -> fields, timestamps in s since boot."""
    pyulog = pytest.importorskip("pyulog", reason="pyulog reads PX4's ULog: pip install .[ulog]")
    logs = sorted(tmp.glob("log/**/*.ulg"), key=lambda p: p.stat().st_mtime)
    assert logs, "PX4 wrote no ULog"
    u = pyulog.ULog(str(logs[-1]), ["vehicle_global_position_groundtruth", "vehicle_status",
                                    "airspeed_validated"])
    out = {}
    for x in u.data_list:
        if x.multi_id == 0:
            out[x.name] = dict(x.data) | {"t": x.data["timestamp"] * 1e-6}
    return out


def _truth(ulg, a_s: float, b_s: float) -> dict[str, np.ndarray]:
    g = ulg["vehicle_global_position_groundtruth"]
    k = (g["t"] >= a_s) & (g["t"] <= b_s)
    return {"t": g["t"][k], "lat": g["lat"][k], "lon": g["lon"][k], "alt": g["alt"][k]}


def _orbit_error(tr, centre: tuple[float, float], radius_m: float) -> np.ndarray:
    """|d - R| on the WGS-84 ellipsoid (pyproj's geodesic), SIH's world."""
    from pyproj import Geod

    n = len(tr["lat"])
    _, _, d = Geod(ellps="WGS84").inv(np.full(n, centre[1]), np.full(n, centre[0]),
                                      tr["lon"], tr["lat"])
    return np.abs(d - radius_m)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _nav_changes(ulg, after_s: float) -> list[tuple[float, int]]:
    """(t, nav_state) at each change of PX4's navigation state after ``after_s``."""
    st = ulg["vehicle_status"]
    out, prev = [], None
    for t, s in zip(st["t"], st["nav_state"], strict=True):
        if s != prev:
            if t > after_s:
                out.append((float(t), int(s)))
            prev = s
    return out


def _fly_orbit_flight(px: Px4Sih, tmp: Path, frame: LocalFrame) -> dict[str, float]:
    """PX4's mission: take-off, a leg north, the 600 m orbit entered on its tangent. PX4 flies
    it (NPFG) for SETTLE_S + WINDOW_S; then the companion takes it over in OFFBOARD for as
    long, is frozen 3 s (SIGSTOP), and the pilot takes over (Hold). Marks on PX4's clock."""
    items = _px4_items(frame, [(300.0, 0.0, M.MAV_CMD_NAV_TAKEOFF, 0.0),
                               (2100.0, 0.0, M.MAV_CMD_NAV_WAYPOINT, 0.0),
                               (2100.0, ORBIT_R_M, M.MAV_CMD_NAV_LOITER_UNLIM, ORBIT_R_M)])
    px.upload(items, skip=0)
    px.arm_in_mission()
    t: dict[str, float] = {}
    assert px.pump(400.0, lambda: px.seq == PX4_ORBIT_SEQ), "PX4 never reached its loiter"
    t["npfg"] = px.boot_s
    px.pump(SETTLE_S + WINDOW_S)
    comp = _px4_companion(px, tmp, [])
    try:
        assert px.pump(60.0, lambda: px.custom_mode == 393216), "the companion never engaged"
        t["companion"] = px.boot_s
        px.pump(SETTLE_S + WINDOW_S)
        comp.send_signal(signal.SIGSTOP)  # the stream freezes 3 s
        t["freeze"] = px.boot_s
        px.pump(3.0)
        comp.send_signal(signal.SIGCONT)
        t["resume"] = px.boot_s
        px.pump(40.0)
        px.mode("LOITER")  # the pilot takes over: Hold
        t["takeover"] = px.boot_s
        px.pump(25.0)
        t["end"] = px.boot_s
    finally:
        _stop(comp)
    px.disarm_force()
    return t


def test_px4_orbit_against_npfg_freeze_and_takeover(tmp_path) -> None:
    px = Px4Sih(tmp_path)
    try:
        frame = px.home_frame()
        trim_m_s = px.param("FW_AIRSPD_TRIM")
        t = _fly_orbit_flight(px, tmp_path, frame)
    finally:
        px.close()
    ulg = _ulog(tmp_path)
    clat, clon, _ = frame.to_geodetic(2100.0, ORBIT_R_M, 0.0)
    npfg = _truth(ulg, t["npfg"] + SETTLE_S, t["npfg"] + SETTLE_S + WINDOW_S)
    ours = _truth(ulg, t["companion"] + SETTLE_S, t["freeze"])
    e_npfg = _orbit_error(npfg, (clat, clon), ORBIT_R_M)
    e_ours = _orbit_error(ours, (clat, clon), ORBIT_R_M)
    hold_alt = _truth(ulg, t["companion"] - 0.3, t["companion"] + 0.3)["alt"].mean()
    asp = ulg["airspeed_validated"]
    k = (asp["t"] >= t["companion"] + SETTLE_S) & (asp["t"] <= t["freeze"])
    cas = asp["calibrated_airspeed_m_s"][k]
    nav = _nav_changes(ulg, t["freeze"])
    left = next(tt for tt, s in nav if s != NAV_OFFBOARD)
    back = next(tt for tt, s in nav if s == NAV_OFFBOARD and tt > left)
    after = _truth(ulg, t["freeze"], t["resume"] + 30.0)
    alt_at_freeze = _truth(ulg, t["freeze"] - 1.0, t["freeze"])["alt"].mean()
    lost_m = alt_at_freeze - after["alt"].min()
    st = ulg["vehicle_status"]
    late = set(st["nav_state"][st["t"] > t["takeover"] + 2.0].tolist())
    print(f"\nPX4 NPFG orbit: RMS {_rms(e_npfg):.2f} m, max {e_npfg.max():.2f} m "
          f"({len(e_npfg)} truth samples); companion: RMS {_rms(e_ours):.2f} m, max "
          f"{e_ours.max():.2f} m ({len(e_ours)})")
    print(f"airspeed (CAS) mean {cas.mean():.2f} m/s, max |err| {np.abs(cas - trim_m_s).max():.2f}"
          f" vs FW_AIRSPD_TRIM {trim_m_s:.1f}; altitude max |err| "
          f"{np.abs(ours['alt'] - hold_alt).max():.2f} m vs {hold_alt - frame.alt0_m:.1f} m")
    print(f"freeze: failsafe {left - t['freeze']:.2f} s after the stop, OFFBOARD again "
          f"{back - t['resume']:.2f} s after the resume; height lost {lost_m:.2f} m (from "
          f"{alt_at_freeze - frame.alt0_m:.1f} m), lowest {hold_alt - after['alt'].min():.2f} m "
          f"below the hold; after the takeover: {late}")
    # bounds: the issue's, or within 2x of what was measured (docs/sitl.md: 3 flights)
    assert _rms(e_ours) <= _rms(e_npfg)  # no worse than PX4's own NPFG, same orbit, same sitting
    assert _rms(e_ours) <= 2.5 and e_ours.max() <= 6.0  # measured 0.96-1.44 m, 2.87-4.14 m
    assert np.abs(cas - trim_m_s).max() <= 1.0  # measured 0.72 m/s (airspeed_validated, 5 Hz)
    assert np.abs(ours["alt"] - hold_alt).max() <= 3.0  # measured 1.20-1.75 m
    assert 0.9 <= left - t["freeze"] <= 2.0  # COM_OF_LOSS_T 1 s: measured 1.00-1.07 s
    assert back - t["resume"] <= 2.0  # PX4 returns to OFFBOARD by itself: 0.04-0.93 s
    assert hold_alt - after["alt"].min() <= 3.0  # measured 0.78-1.72 m: the steady band
    assert late == {NAV_LOITER}  # the pilot's Hold, never taken back


def _ahead(px: Px4Sih, frame: LocalFrame) -> tuple[float, float, float]:
    """(north, east, course rad) of the aircraft now, in ``frame``."""
    g = px.last["GLOBAL_POSITION_INT"]
    n, e, _ = frame.to_ned(g.lat * 1e-7, g.lon * 1e-7, frame.alt0_m)  # type: ignore[attr-defined]
    return n, e, float(np.arctan2(g.vy, g.vx))  # type: ignore[attr-defined]


def _pt(n: float, e: float, course: float, dist: float, turn: float = 0.0) -> tuple[float, float]:
    return n + dist * np.cos(course + turn), e + dist * np.sin(course + turn)


def _until_near(px: Px4Sih, frame: LocalFrame, ne: tuple[float, float], within_m: float,
                timeout_s: float) -> bool:
    def near() -> bool:
        n, e, _ = _ahead(px, frame)
        return bool(np.hypot(n - ne[0], e - ne[1]) < within_m)
    return px.pump(timeout_s, near)


def _companion_flies(px: Px4Sih, tmp: Path, name: str, extra: list[str], goal, within_m: float,
                     timeout_s: float, frame: LocalFrame) -> tuple[float, float]:
    """A companion process (its own state directory) engages from PX4's MISSION and flies until
    the aircraft is within ``within_m`` of ``goal``; (t engaged, t at the goal) on PX4's
    clock. The process is stopped after it."""
    px.mode("MISSION")
    comp = _px4_companion(px, tmp, extra, name)
    try:
        assert px.pump(60.0, lambda: px.custom_mode == 393216), f"{name}: never engaged"
        t0 = px.boot_s
        assert _until_near(px, frame, goal, within_m, timeout_s), f"{name}: never reached"
        return t0, px.boot_s
    finally:
        _stop(comp)


def _xtrack(frame: LocalFrame, tr, a: tuple[float, float], b: tuple[float, float]):
    """(along-track, cross-track) of truth samples on the line a -> b, in ``frame``."""
    ne = np.array([frame.to_ned(la, lo, frame.alt0_m)[:2] for la, lo in zip(tr["lat"],
                                                                           tr["lon"], strict=True)])
    u = np.subtract(b, a) / np.hypot(*np.subtract(b, a))
    rel = ne - np.asarray(a)
    return rel @ u, rel @ np.array([-u[1], u[0]])


def _fly_missions(px: Px4Sih, tmp: Path, frame: LocalFrame) -> dict:
    """Take-off into a loiter by PX4; then, each uploaded ahead of the aircraft and flown by a
    fresh companion process: PX4's 2-waypoint mission, PX4's 3-item mission, and a mission
    file with LOITER_TURNS 2 (PX4 refuses that item, so the companion flies it by PX4's rules)."""
    px.upload(_px4_items(frame, [(300.0, 0.0, M.MAV_CMD_NAV_TAKEOFF, 0.0),
                                 (800.0, 0.0, M.MAV_CMD_NAV_LOITER_UNLIM, 150.0)]), skip=0)
    px.arm_in_mission()
    assert px.pump(300.0, lambda: px.seq == 1), "PX4 never reached its loiter"
    out: dict = {}
    n, e, c = _ahead(px, frame)
    two = [_pt(n, e, c, 250.0), _pt(*_pt(n, e, c, 250.0), c, 900.0, np.pi / 4)]
    px.upload(_px4_items(frame, [(*p, M.MAV_CMD_NAV_WAYPOINT, 0.0) for p in two]), skip=0)
    out["two"] = (two, *_companion_flies(px, tmp, "two", [], two[1], 60.0, 200.0, frame))
    n, e, c = _ahead(px, frame)
    three = [_pt(n, e, c, 250.0), _pt(n, e, c, 850.0)]
    three.append(_pt(*three[1], c, 700.0, np.pi / 2))
    px.upload(_px4_items(frame, [(*p, M.MAV_CMD_NAV_WAYPOINT, 0.0) for p in three]), skip=0)
    out["three"] = (three, *_companion_flies(px, tmp, "three", [], three[2], 60.0, 250.0,
                                             frame))
    n, e, c = _ahead(px, frame)
    a, centre = _pt(n, e, c, 250.0), _pt(n, e, c, 650.0)
    d = _pt(*centre, c, 900.0, np.pi / 2)
    def at(ne: tuple[float, float]) -> tuple[float, float]:
        return frame.to_geodetic(ne[0], ne[1], 0.0)[:2]
    items = [waypoint(0, frame.lat0_deg, frame.lon0_deg, 0.0), waypoint(1, *at(a), 100.0),
             replace(waypoint(2, *at(centre), 100.0, M.MAV_CMD_NAV_LOITER_TURNS, 150.0),
                     param1=2.0),
             waypoint(3, *at(d), 100.0)]
    mission_file = tmp / "turns.waypoints"
    write_mission_file(mission_file, items)
    out["turns"] = ((a, centre, d), *_companion_flies(
        px, tmp, "turns", ["--mission", str(mission_file)], d, 100.0, 400.0, frame))
    px.disarm_force()
    return out


def _ring_turns(frame: LocalFrame, tr, centre: tuple[float, float], radius_m: float) -> float:
    """Turns swept about ``centre`` (unwrapped, clockwise positive) by the truth samples from
    the circle reached (within PX4's NAV_ACC_RAD, 10 m, outside it) until the aircraft leaves
    it inwards (more than 30 m inside: the leg after a PX4 loiter starts at its centre)."""
    ne = np.array([frame.to_ned(la, lo, frame.alt0_m)[:2] for la, lo in zip(tr["lat"],
                                                                           tr["lon"], strict=True)])
    rel = ne - np.asarray(centre)
    r = np.hypot(rel[:, 0], rel[:, 1])
    first = int(np.argmax(r <= radius_m + 10.0))
    settled = first + int(np.argmax(r[first:] >= radius_m - 10.0))  # a cut inside on entry
    left = settled + int(np.argmax(r[settled:] < radius_m - 30.0))
    ang = np.unwrap(np.arctan2(rel[first:left + 1, 1], rel[first:left + 1, 0]))
    return float((ang[-1] - ang[0]) / (2.0 * np.pi))


def test_px4_missions_two_three_items_and_loiter_turns(tmp_path) -> None:
    px = Px4Sih(tmp_path)
    try:
        frame = px.home_frame()
        out = _fly_missions(px, tmp_path, frame)
    finally:
        px.close()
    ulg = _ulog(tmp_path)
    (a, b), t0, t1 = out["two"]
    along, ys = _xtrack(frame, _truth(ulg, t0, t1), a, b)
    two = np.abs(ys[(along > 300.0) & (along < 850.0)])
    (a3, b3, c3), t0, t1 = out["three"]
    along0, ys0 = _xtrack(frame, _truth(ulg, t0, t1), a3, b3)
    along1, ys1 = _xtrack(frame, _truth(ulg, t0, t1), b3, c3)
    leg0 = np.abs(ys0[(along0 > 150.0) & (along0 < 550.0)])
    leg1 = np.abs(ys1[(along1 > 300.0) & (along1 < 650.0)])
    (_, centre, _), t0, t1 = out["turns"]
    turns = _ring_turns(frame, _truth(ulg, t0, t1), centre, 150.0)
    logs = {k: (tmp_path / f"{k}.log").read_text() for k in ("two", "three")}
    print(f"\n2-waypoint mission: |xtrack| max {two.max():.2f} m RMS {_rms(two):.2f} m "
          f"({len(two)}); 3-item: leg 0 max {leg0.max():.2f} m, leg 1 max {leg1.max():.2f} m; "
          f"LOITER_TURNS 2 left after {turns:.3f} turns")
    # item 0 flown: PX4's seq 0 starts the path (the issue: "needs at least two distinct
    # waypoints" for two, one leg lost for three)
    assert "autopilot mission: 2 items, 1 segments" in logs["two"]
    assert "autopilot mission: 3 items, 2 segments" in logs["three"]
    # bounds within 2x of the worst of two real flights (docs/sitl.md): 2.45 m; legs 2.82 m;
    # 2.035-2.037 turns
    assert len(two) > 100 and two.max() <= 4.9  # the leg from item 0 to item 1, flown
    assert len(leg0) > 100 and leg0.max() <= 5.2 and len(leg1) > 100 and leg1.max() <= 5.2
    assert 2.0 <= turns <= 2.08  # PX4's rules: no exit heading without force_heading
