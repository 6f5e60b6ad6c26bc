"""Validation of TOML tables against small declarative schemas, with one-line errors.

Every error names the file, the dotted key and what was wrong, and is raised as
:class:`~companion.core.errors.InputError` (exit code 2 at the command line). Unknown keys are
refused so that a misspelt option never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.core.errors import InputError


@dataclass(frozen=True)
class Field:
    """kind: 'float', 'int', 'bool', 'str' or 'list2' (two floats); lo/hi: inclusive range;
    choices: allowed strings; required: no default."""

    kind: str
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    required: bool = False
    doc: str = ""


Schema = dict[str, Field]


def load_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file") from None


def check_keys(table: dict[str, Any], allowed: set[str], where: str, origin: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise InputError(
            f"{origin}: unknown key {where}{unknown[0]!r} (allowed: {', '.join(sorted(allowed))})"
        )


def validate(table: Any, schema: Schema, where: str, origin: str) -> dict[str, Any]:
    """Check ``table`` (a TOML table) against ``schema``; return the values with defaults."""
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise InputError(f"{origin}: {where.rstrip('.') or 'top level'} must be a table")
    check_keys(table, set(schema), where, origin)
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        name = f"{where}{key}"
        if key not in table:
            if spec.required:
                raise InputError(f"{origin}: missing required key {name}")
            out[key] = spec.default
            continue
        out[key] = _coerce(table[key], spec, name, origin)
    return out


def _coerce(value: Any, spec: Field, name: str, origin: str) -> Any:
    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(f"{origin}: {name} must be true or false, not {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise InputError(f"{origin}: {name} must be a string, not {value!r}")
        if spec.choices and value not in spec.choices:
            raise InputError(
                f"{origin}: {name} = {value!r} is not one of {', '.join(spec.choices)}"
            )
        return value
    if kind == "list2":
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(_is_number(v) for v in value)
            or not all(math.isfinite(float(v)) for v in value)
        ):
            raise InputError(f"{origin}: {name} must be two finite numbers [north_m, east_m]")
        return (float(value[0]), float(value[1]))
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{origin}: {name} must be an integer, not {value!r}")
        _check_range(value, spec, name, origin)
        return value
    if not _is_number(value):
        raise InputError(f"{origin}: {name} must be a number, not {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{origin}: {name} must be finite, not {value!r}")
    _check_range(v, spec, name, origin)
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_range(v: float, spec: Field, name: str, origin: str) -> None:
    if spec.lo is not None and v < spec.lo:
        raise InputError(f"{origin}: {name} = {v} is below its minimum {spec.lo}")
    if spec.hi is not None and v > spec.hi:
        raise InputError(f"{origin}: {name} = {v} is above its maximum {spec.hi}")
