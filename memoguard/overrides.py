"""Settings from a file applied to a frozen config dataclass, every bad entry named by its path.

A sweep varies a world's constants by a TOML (or JSON) table whose keys are the dataclass's field
names (nested dataclasses and mappings as sub-tables). Unknown keys, wrong types and non-finite
numbers are refused with one line naming the setting, so a typo never silently runs the defaults.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import fields, is_dataclass, replace
from types import MappingProxyType
from typing import Any, Iterable, Mapping, TypeVar

from memoguard.errors import MemoGuardError, bounded

T = TypeVar("T")


def with_overrides(base: T, table: Mapping[str, Any], where: str) -> T:
    """A copy of the frozen dataclass `base` with `table`'s values; `where` names the table in errors."""
    if not isinstance(table, Mapping):
        raise MemoGuardError(f"{where}: expected a table of settings, got {type(table).__name__}")
    known = {f.name for f in fields(base)}
    changes = {}
    for key, value in table.items():
        if key not in known:
            raise MemoGuardError(f"{where}.{key}: unknown setting; {suggest(key, known)}")
        changes[key] = _value(getattr(base, key), value, f"{where}.{key}")
    try:
        return replace(base, **changes)
    except (TypeError, ValueError) as err:  # the dataclass's own validation
        raise MemoGuardError(f"{where}: {err}") from None


def _value(current: Any, value: Any, where: str) -> Any:
    if is_dataclass(current):
        return with_overrides(current, value, where)
    if isinstance(current, Mapping):
        if not isinstance(value, Mapping):
            raise MemoGuardError(f"{where}: expected a table, got {type(value).__name__}")
        merged = dict(current)
        for key, item in value.items():
            if key not in current:
                raise MemoGuardError(f"{where}.{key}: unknown key; {suggest(key, map(str, current))}")
            merged[key] = _value(current[key], item, f"{where}.{key}")
        return MappingProxyType(merged)
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise MemoGuardError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(current, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MemoGuardError(f"{where}: expected a number, got {value!r}")
        if isinstance(current, int) and not isinstance(value, int):
            raise MemoGuardError(f"{where}: expected a whole number, got {value!r}")
        if not math.isfinite(value):
            raise MemoGuardError(f"{where}: expected a finite number, got {value!r}")
        return type(current)(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise MemoGuardError(f"{where}: expected a string, got {value!r}")
        return type(current)(value) if type(current) is not str else value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            raise MemoGuardError(f"{where}: expected a list, got {value!r}")
        return _tuple(value)
    if current is None:
        return value
    raise MemoGuardError(f"{where}: this setting cannot be set from a file")


def _tuple(value: Any) -> Any:
    return tuple(_tuple(v) for v in value) if isinstance(value, (list, tuple)) else value


def suggest(key: str, known: Iterable[str]) -> str:
    """The closest known names, or a short list: one line, however many settings there are."""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=3)
    if close:
        return f"did you mean {' or '.join(close)}?"
    return f"known: {bounded(names)}"
