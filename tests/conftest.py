from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "configs" / "scenarios"
SHARED_TLOGS = ROOT.parent / "shared" / "tlogs"


@pytest.fixture
def scenario_dir() -> Path:
    return SCENARIOS
