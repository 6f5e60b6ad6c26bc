"""Flight logs the tests make themselves: the mock autopilot and the companion in the in-process
loop (tests/harness.py), every frame of both directions written to a tlog as a GCS would,
so the essential replay cases need nothing from ../shared."""

from __future__ import annotations

from pathlib import Path

from harness import Loop
from test_missions import jump, wp

from companion.flight.controller import CompanionConfig
from companion.mavlink.session import SessionConfig
from companion.mavlink.tlog import TlogWriter
from sitl_mock.vehicle import MockConfig

T0_S = 1.7e9  # the log's UNIX start time (s)

# A 400 m box flown twice: 1 -> 2 -> 3 -> 4, DO_JUMP back to 2 once, then 5 and a loiter.
JUMP_MISSION = (wp(0, 0, 0), wp(1, 0, 0), wp(2, 400, 0), wp(3, 400, 400), wp(4, 0, 400),
                jump(5, 2, 1), wp(6, -300, 400), wp(7, -300, 0, 17, 150.0))


def record_flight(path: Path, mock: MockConfig, comp: CompanionConfig | None = None,
                  seconds: float = 60.0, session: SessionConfig | None = None) -> Loop:
    """Fly ``seconds`` of simulated time and write every frame each way to ``path``."""
    loop = Loop(mock, comp or CompanionConfig(), session, dt_s=0.02)
    with TlogWriter(path) as w:
        def tap(f: bytes) -> bool:
            w.write(T0_S + loop.t, f)
            return True

        loop.to_companion = tap
        loop.to_mock = tap
        loop.run(seconds)
    return loop


def jump_mission_log(path: Path) -> Loop:
    """The mock flies JUMP_MISSION in AUTO; the companion (not engaging) downloads the
    mission, so the log holds the items as MISSION_ITEM_INT, as a GCS's log does."""
    return record_flight(path, MockConfig(mission=JUMP_MISSION, mode="AUTO"), seconds=190.0)


def write_records(path: Path, records: list[tuple[float, object]], sysid: int = 1,
                  compid: int = 1) -> None:
    """A tlog of pymavlink messages (t_s since T0_S, message), packed by pymavlink itself."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    packer = mav.MAVLink(None, sysid, compid)
    with TlogWriter(path) as w:
        for t, msg in records:
            w.write(T0_S + t, msg.pack(packer))
