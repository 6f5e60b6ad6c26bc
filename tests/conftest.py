from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
SHARED_TLOGS = ROOT.parent / "shared" / "tlogs"


@pytest.fixture
def scenario_dir() -> Path:
    return SCENARIOS


@pytest.fixture(scope="session")
def jump_log(tmp_path_factory) -> Path:
    """A tlog the tests make: the mock flies a mission with a DO_JUMP loop in AUTO."""
    from flightlog import jump_mission_log

    path = tmp_path_factory.mktemp("logs") / "jump_mission.tlog"
    jump_mission_log(path)
    return path
