"""The README's commands: every one parses with its command's own parser, and the fast ones
run as shown (the quick start's install and test lines are what .ci/run runs)."""

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from companion.app.cli import build_parser
from sitl_mock.cli import build_parser as mock_parser

README = (ROOT / "README.md").read_text()
DOCS = (ROOT / "docs" / "real-autopilots.md").read_text()


def commands(text: str) -> list[str]:
    out = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split(" #")[0].strip()
            for part in line.split("&&"):
                part = part.strip()
                if part.startswith(("companion ", "sitl-mock")):
                    out.append(part)
    return out


ALL = commands(README) + commands(DOCS)
FAST = [c for c in commands(README) if c.split()[1] in ("--version", "simulate", "replay")]


def test_the_readme_shows_the_quick_start_and_ci_runs_it() -> None:
    assert "python3 -m pip install -e '.[plots]' && companion demo" in README
    test_cmd = "python3 -m pip install -e '.[test]' && python3 -m pytest"
    assert test_cmd in README
    assert test_cmd in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("cmd", ALL)
def test_every_documented_command_parses(cmd) -> None:
    argv = shlex.split(cmd)
    parser = build_parser() if argv[0] == "companion" else mock_parser()
    if argv[1:] == ["--version"]:
        return
    parser.parse_args(argv[1:])


def in_tmp(argv: list[str], tmp: Path) -> list[str] | None:
    """The command's arguments with its outputs under ``tmp`` (the README's ``out/...``) and
    its inputs resolved against the repository; None when an input is a shared log that is
    not beside this clone."""
    out = []
    for a in argv:
        if a.startswith("out/"):
            out.append(str(tmp / a))
        elif a.startswith("../shared/"):
            p = (ROOT / a).resolve()
            if not p.exists():
                return None
            out.append(str(p))
        elif (ROOT / a).exists() and not a.startswith("-"):
            out.append(str(ROOT / a))
        else:
            out.append(a)
    return out


@pytest.mark.parametrize("cmd", FAST)
def test_fast_readme_commands_run_as_shown(cmd, tmp_path, jump_log) -> None:
    # everything the command writes goes to tmp_path, never into the repository's out/
    words = shlex.split(cmd)
    args = in_tmp(words[1:], tmp_path)
    if args is None:
        pytest.skip(f"{cmd}: needs the shared logs beside the clone (../shared)")
    if "out/demo/flight.tlog" in cmd:
        # the README replays the demo's own log; test_demo checks that log replays to the
        # demo's metrics, so here a log the mock flew stands in for it
        (tmp_path / "out" / "demo").mkdir(parents=True)
        shutil.copy(jump_log, tmp_path / "out" / "demo" / "flight.tlog")
    r = subprocess.run([sys.executable, "-m", words[0].replace("-", "_"), *args],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-1500:]


def test_the_readme_replay_example_needs_nothing_beside_the_clone() -> None:
    replays = [c for c in commands(README.split("With the project's shared logs")[0])
               if c.split()[1] == "replay"]
    assert replays and all("../shared" not in c for c in replays)
    assert "companion replay out/demo/flight.tlog" in README


@pytest.mark.parametrize("sub", ["run", "demo", "simulate", "replay", "reproduce-paper",
                                 "proxy"])
def test_help_has_examples(sub) -> None:
    r = subprocess.run([sys.executable, "-m", "companion", sub, "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "examples:" in r.stdout and "exit codes" in r.stdout


@pytest.mark.parametrize("kind", ["a file", "under a file"])
def test_a_bad_out_dir_is_one_line_and_exit_2(tmp_path, kind) -> None:
    """issue 9: `replay --out` on an existing file or an uncreatable path gave a traceback."""
    f = tmp_path / "afile"
    f.write_text("x")
    out = f if kind == "a file" else f / "sub"
    r = subprocess.run([sys.executable, "-m", "companion", "simulate",
                        str(ROOT / "configs" / "scenarios" / "s3_wind.toml"), "--out", str(out)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("companion: error: --out ")
