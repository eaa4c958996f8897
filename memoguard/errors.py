"""One exception type for bad input, so the CLI can turn it into a one-line message and exit 2."""

from __future__ import annotations

from typing import Any, Iterable

LISTED_NAMES = 8
"""How many names an error line lists before "… and N more": a 2,000-node map must not print 17 KB."""


class MemoGuardError(Exception):
    """Invalid user input or an unusable resource; the message names the field or cause."""


QUOTED_CHARS = 60
"""How much of a bad value an error line quotes."""


def quoted(value: Any, limit: int = QUOTED_CHARS) -> str:
    """repr(value), cut to `limit` characters: an error line quotes the bad value, not a megabyte of it."""
    if isinstance(value, int) and value.bit_length() >= 200:
        return f"an integer of ~{int(value.bit_length() * 0.30103)} digits"
    try:
        text = repr(value)
    except RecursionError:
        return f"a deeply nested {type(value).__name__}"
    return text if len(text) <= limit else text[:limit] + "…"


def bounded(names: Iterable[object], limit: int = LISTED_NAMES) -> str:
    """`a, b, c` or `a, b, c, d, e … and 12 more`: a list for an error line, short however long the input."""
    items = [str(n) for n in names]
    shown = ", ".join(items[:limit])
    return shown + (f" … and {len(items) - limit} more" if len(items) > limit else "")
