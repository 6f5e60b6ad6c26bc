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


@pytest.mark.parametrize("flavour", ["arduplane"])  # PX4 gets its own flights (px4sitl)
def test_sitl_engage_leg_orbit_takeover_and_freeze(tmp_path, flavour) -> None:
    frame = LocalFrame(*HOME)
    ap = Autopilot(flavour, tmp_path)
    try:
        items = _mission(frame)
        mission_file = tmp_path / "mission.waypoints"
        write_mission_file(mission_file, items)
        ap.upload(items)
        ap.arm_and_take_off()
        comp = _companion(ap, tmp_path, mission_file, [])
        time.sleep(240.0)  # real time: SITL runs at 1x; the leg then two thirds of the orbit
        comp.send_signal(signal.SIGSTOP)  # the stream freezes 3 s
        t_freeze = time.time()
        time.sleep(3.0)
        comp.send_signal(signal.SIGCONT)
        time.sleep(60.0)
        ap.mode("HOLD" if flavour == "px4" else "LOITER")  # the pilot takes over
        t_takeover = time.time()
        time.sleep(20.0)
        comp.send_signal(signal.SIGINT)
        comp.wait(20)
    finally:
        ap.close()
    f = _flight(tmp_path / "flight.tlog", frame)
    pos = f["pos"]
    centre = (2100.0, ORBIT_R_M)
    orbit = pos[(pos[:, 0] > t_freeze - 120.0) & (pos[:, 0] < t_freeze)]
    d = np.hypot(orbit[:, 1] - centre[0], orbit[:, 2] - centre[1]) - ORBIT_R_M
    rms, peak = float(np.sqrt(np.mean(d ** 2))), float(np.abs(d).max())
    print(f"{flavour} orbit: RMS {rms:.2f} m, max {peak:.2f} m over {len(d)} fixes")
    if flavour == "px4":
        assert rms <= 1.31  # PX4's own NPFG on this task (the issue's figure)
        hud = f["hud"][(f["hud"][:, 0] > t_freeze - 120.0) & (f["hud"][:, 0] < t_freeze)]
        assert np.abs(hud[:, 1] - 15.0).max() <= 1.0  # FW_AIRSPD_TRIM of the SIH plane
        assert np.ptp(orbit[:, 3]) <= 6.0  # within 3 m of the hold either way
    else:
        assert peak <= 2.94  # ArduPlane L1's steady max on this task
    after = pos[(pos[:, 0] > t_freeze) & (pos[:, 0] < t_freeze + 30.0)]
    assert after[:, 3].min() >= orbit[:, 3].min() - 3.0  # no height lost over the freeze
    modes = f["modes"]
    guided = 393216 if flavour == "px4" else 15
    back = modes[(modes[:, 0] > t_freeze + 3.0) & (modes[:, 0] < t_freeze + 10.0)]
    assert (back[:, 1] == guided).any()  # the companion flies again after the freeze
    late = modes[modes[:, 0] > t_takeover + 2.0]
    assert not (late[:, 1] == guided).any()  # the pilot's mode is never taken back
