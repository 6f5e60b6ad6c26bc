"""ruff and mypy are part of the test command: the tree stays clean."""

import shutil
import subprocess
import sys

import pytest
from conftest import ROOT


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_clean() -> None:
    r = subprocess.run(["ruff", "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_clean() -> None:
    r = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_flying_process_imports_no_plotting_or_test_packages() -> None:
    code = (
        "import sys, companion.app.cli, companion.shells.runner, companion.shells.runconfig,"
        " companion.flight.controller;"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('matplotlib', 'PIL', 'pytest', 'hypothesis', 'scipy', 'dask', 'distributed', 'pyarrow')];"
        "print(','.join(bad)); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
