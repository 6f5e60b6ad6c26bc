"""`companion run` exit codes and one-line errors, as the README states them: 1 when no
autopilot was ever heard (a signing-key mismatch too), 130 on Ctrl-C, one line (no
traceback) for a port in use, an address not of this machine and an unwritable tlog."""

import os
import re
import signal
import socket
import subprocess
import sys

from conftest import ROOT


def run(state_dir, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """`companion run` with its pilot latch file under state_dir (a tmp_path)."""
    env = dict(os.environ, XDG_STATE_HOME=str(state_dir))
    return subprocess.run([sys.executable, "-m", "companion", "run", "--no-tlog", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def one_line_error(r: subprocess.CompletedProcess, fragment: str) -> None:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in r.stderr
    assert len(lines) == 1 and lines[0].startswith("companion: error:"), r.stderr
    assert fragment in lines[0]


def test_no_autopilot_heard_exits_1(tmp_path) -> None:
    # old code: exit 0
    r = run(tmp_path, "--connect", "udpin:127.0.0.1:0", "--duration", "1.5", "--quiet")
    assert r.returncode == 1
    one_line_error(r, "no autopilot heard on udpin:127.0.0.1:0")


def listening_mock(*args: str) -> tuple[subprocess.Popen, int]:
    """sitl-mock listening on 127.0.0.1 port 0, and the port it reports having bound."""
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--listen", "udpin:127.0.0.1:0",
                             *args], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert mock.stdout is not None
    for line in mock.stdout:
        if line.startswith("sitl-mock: listening on udpin:127.0.0.1:"):
            return mock, int(line.rsplit(":", 1)[1])
    raise AssertionError("sitl-mock never said where it listens")


def test_a_signing_key_mismatch_exits_1(tmp_path) -> None:
    mock, port = listening_mock("--signing-passphrase", "theirs", "--duration", "30", "--quiet")
    try:
        r = run(tmp_path, "--connect", f"udpout:127.0.0.1:{port}", "--duration", "4", "--quiet",
                "--signing-passphrase", "ours")
    finally:
        mock.terminate()
        mock.wait(10)
    assert r.returncode == 1
    one_line_error(r, "frames signed with another key")


def test_ctrl_c_exits_130(tmp_path) -> None:
    # old code: exit 0
    env = dict(os.environ, XDG_STATE_HOME=str(tmp_path))
    p = subprocess.Popen([sys.executable, "-m", "companion", "run", "--no-tlog", "--connect",
                          "udpin:127.0.0.1:0"], cwd=ROOT, stderr=subprocess.PIPE,
                         text=True, env=env)
    assert p.stderr is not None
    for line in p.stderr:  # started once it names its link, with the port it was given
        if re.match(r"companion: udpin:127\.0\.0\.1:[1-9]\d* \(law lqr\)", line):
            break
    p.send_signal(signal.SIGINT)
    rest = p.communicate(timeout=30)[1]
    assert p.returncode == 130 and "Traceback" not in rest


def test_a_port_in_use_is_one_line_and_exit_1(tmp_path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        r = run(tmp_path, "--connect", f"udpin:127.0.0.1:{port}", "--duration", "1", "--quiet")
    assert r.returncode == 1
    one_line_error(r, "the port is in use")


def test_an_address_not_of_this_machine_is_bad_input(tmp_path) -> None:
    # 192.0.2.1: TEST-NET-1, never an address of this machine
    r = run(tmp_path, "--connect", "udpin:192.0.2.1:14550", "--duration", "1", "--quiet")
    assert r.returncode == 2
    one_line_error(r, "192.0.2.1 is not an address of this machine")


def test_an_unwritable_tlog_is_bad_input(tmp_path) -> None:
    (tmp_path / "file").write_text("not a directory")
    bad = tmp_path / "file" / "x.tlog"
    r = subprocess.run([sys.executable, "-m", "companion", "run", "--connect",
                        "udpin:127.0.0.1:0", "--tlog", str(bad), "--duration", "1",
                        "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, XDG_STATE_HOME=str(tmp_path)))
    assert r.returncode == 2
    one_line_error(r, f"tlog {bad}: cannot write it")
