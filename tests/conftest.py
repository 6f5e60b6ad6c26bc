import itertools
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


@pytest.fixture(scope="session")
def _state_base(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("xdg")


_TEST_NUMBER = itertools.count()


@pytest.fixture(autouse=True)
def _private_state_dir(_state_base, monkeypatch) -> None:
    """The companion's state file (the pilot-took-over latch) goes to a directory of the
    test's own under pytest's tmp, never to the user's ~/.local/state. Not made unless used
    (the companion makes the parents of what it writes): a tmp_path for each of the ~1500
    tests cost ~5 ms apiece (3.4 s CPU of test_laws' 14.5)."""
    mine = _state_base / str(next(_TEST_NUMBER))
    monkeypatch.setenv("XDG_STATE_HOME", str(mine / "xdg-state"))
    # and a run without --tlog records there, never into the user's ~/.local/share
    monkeypatch.setenv("XDG_DATA_HOME", str(mine / "xdg-data"))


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


@pytest.fixture(scope="session", autouse=True)
def background(request, tmp_path_factory):
    """The long runs (tests/background.py) that the selected tests need, started now, each
    into its own directory; their fixtures wait for them."""
    from background import Background

    wanted: dict = {}
    for item in request.session.items:
        declared = getattr(getattr(item, "module", None), "BACKGROUND", {})
        for name, run in declared.items():
            if name in item.fixturenames and name not in wanted:
                wanted[name] = (run, tmp_path_factory.mktemp(f"bg-{name}"))
    runs = Background()
    runs.start(wanted, ROOT)
    yield runs
    runs.close()


def pytest_collection_modifyitems(session, config, items) -> None:
    """Tests that read a background run (tests/background.py) go last, in their own order,
    so their runs have had the whole suite's time to finish."""
    def waits(item) -> bool:
        declared = getattr(getattr(item, "module", None), "BACKGROUND", {})
        return any(name in item.fixturenames for name in declared)

    items[:] = [i for i in items if not waits(i)] + [i for i in items if waits(i)]
