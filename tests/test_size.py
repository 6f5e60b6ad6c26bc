"""Size limits of the product (issue 11): no function over 60 lines, no class over 250 lines,
in companion/ and sitl_mock/. Complexity is ruff's C901 (max-complexity 12 in pyproject.toml),
checked by test_lint.test_ruff_clean."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from conftest import ROOT

MAX_FUNCTION_LINES = 60
MAX_CLASS_LINES = 250


def oversized(root: Path) -> list[str]:
    """Every function and class in the .py files below ``root`` longer than its limit, as
    'path:line name (N lines)'. Lengths count from the def/class line to the last line of the
    body, decorators and docstrings included."""
    out = []
    for p in sorted(root.rglob("*.py")):
        for n in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef):
                limit = MAX_FUNCTION_LINES
            elif isinstance(n, ast.ClassDef):
                limit = MAX_CLASS_LINES
            else:
                continue
            length = (n.end_lineno or n.lineno) - n.lineno + 1
            if length > limit:
                out.append(f"{p.relative_to(root.parent)}:{n.lineno} {n.name} ({length} lines)")
    return out


@pytest.mark.parametrize("package", ["companion", "sitl_mock"])
def test_no_function_or_class_over_its_limit(package) -> None:
    assert oversized(ROOT / package) == []


def test_the_check_sees_an_oversized_function(tmp_path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (pkg / "m.py").write_text(f"def long():\n{body}\n\n\ndef short():\n    return 1\n")
    assert oversized(pkg) == [f"pkg/m.py:1 long ({MAX_FUNCTION_LINES + 1} lines)"]
