"""tests/background.py: a background run keeps its per-user state and data under pytest's tmp."""

import sys
from pathlib import Path

from background import Background, Run

ROOT = Path(__file__).resolve().parent.parent
SHOW = "import os; print(os.environ['XDG_STATE_HOME']); print(os.environ['XDG_DATA_HOME'])"


def test_a_run_gets_state_and_data_directories_of_its_own(tmp_path) -> None:
    # the session fixture starts the runs before any test's _private_state_dir applies: the
    # directories must come from the run itself (old code: inherited, so the demo flights
    # read and wrote the user's ~/.local/state pilot latch, one file for both demo lanes)
    runs = Background()
    outs = {name: tmp_path / name for name in ("a", "b")}
    for out in outs.values():
        out.mkdir()
    runs.start({name: (Run((sys.executable, "-c", SHOW), lane=name), out)
                for name, out in outs.items()}, ROOT)
    try:
        seen = {}
        for name, out in outs.items():
            r = runs.result(name)
            assert r.returncode == 0, r.stderr
            state, data = (Path(line) for line in r.stdout.split())
            assert state.parent == data.parent == out.with_name(out.name + "-xdg")
            seen[name] = state
    finally:
        runs.close()
    assert seen["a"] != seen["b"]  # one latch per run, never shared
