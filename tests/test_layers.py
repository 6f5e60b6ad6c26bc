"""The architecture's layer contracts (pyproject.toml, [tool.importlinter]), checked with
import-linter: the product never imports the mock, lower layers never import higher ones, the
pure core does no I/O, nothing imports the CLI."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _lint(tree: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    code = "import sys; from importlinter.cli import lint_imports_command as c; c()"
    return subprocess.run([sys.executable, "-c", code, str(tree / "pyproject.toml"),
                           "--no-cache", "--no-logo"],
                          cwd=tree, env=env, capture_output=True, text=True)


def _lint_cmd_available() -> None:
    import importlinter.cli  # noqa: F401  (import-linter is in the test extra)


def test_layer_contracts_hold() -> None:
    _lint_cmd_available()
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout


def _copy_tree(tmp_path: Path) -> Path:
    for name in ("companion", "sitl_mock"):
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_contracts_catch_the_product_importing_the_mock(tmp_path: Path) -> None:
    tree = _copy_tree(tmp_path)
    target = tree / "companion" / "flight" / "controller.py"
    target.write_text(target.read_text() + "\nimport sitl_mock.vehicle  # noqa\n")
    r = _lint(tree)
    assert r.returncode != 0
    assert "the product never imports the mock BROKEN" in r.stdout


def test_contracts_catch_core_importing_a_shell(tmp_path: Path) -> None:
    tree = _copy_tree(tmp_path)
    target = tree / "companion" / "core" / "path.py"
    target.write_text(target.read_text() + "\nimport companion.shells.transport  # noqa\n")
    r = _lint(tree)
    assert r.returncode != 0
    assert "BROKEN" in r.stdout and "companion.core.path" in r.stdout
