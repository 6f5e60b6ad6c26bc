import os
from pathlib import Path

import pytest
from hypothesis import settings

# Hypothesis: "ci" (the default run) is derandomised with a fixed budget, so a run is
# reproducible and its length known; "bench" (HYPOTHESIS_PROFILE=bench, bench/README.md)
# searches ten times longer with fresh random draws.
settings.register_profile("ci", derandomize=True, max_examples=200, deadline=None,
                          print_blob=True)
settings.register_profile("bench", max_examples=2000, deadline=None, print_blob=True)
# bench/mutation.py: the same derandomised draws, fewer of them, run once per mutant
settings.register_profile("mutation", derandomize=True, max_examples=40, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
SHARED_TLOGS = ROOT.parent / "shared" / "tlogs"


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path, monkeypatch) -> None:
    """The companion's state file (the pilot-took-over latch) goes to the test's tmp_path,
    never to the user's ~/.local/state."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg-state"))
    # and a run without --tlog records into tmp_path, never the user's ~/.local/share
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg-data"))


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
