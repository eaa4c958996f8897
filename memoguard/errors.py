"""One exception type for bad input, so the CLI can turn it into a one-line message and exit 2."""


class MemoGuardError(Exception):
    """Invalid user input or an unusable resource; the message names the field or cause."""
