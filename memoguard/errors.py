"""One exception type for bad input, so the CLI can turn it into a one-line message and exit 2."""

from __future__ import annotations

from typing import Iterable

LISTED_NAMES = 8
"""How many names an error line lists before "… and N more": a 2,000-node map must not print 17 KB."""


class MemoGuardError(Exception):
    """Invalid user input or an unusable resource; the message names the field or cause."""


def bounded(names: Iterable[object], limit: int = LISTED_NAMES) -> str:
    """`a, b, c` or `a, b, c, d, e … and 12 more`: a list for an error line, short however long the input."""
    items = [str(n) for n in names]
    shown = ", ".join(items[:limit])
    return shown + (f" … and {len(items) - limit} more" if len(items) > limit else "")
