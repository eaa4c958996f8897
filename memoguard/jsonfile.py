"""Reading a JSON (or TOML) input file: every way it can be unreadable becomes one line naming the path and cause.

Beyond malformed JSON that is a file that cannot be read (missing, a folder, no permission), bytes
that are not UTF-8 (a binary file), nesting too deep for the parser, and integers too long to convert
(Python refuses more than 4,300 digits).
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

from memoguard.errors import MemoGuardError


def parse_json(text: str, where: str) -> Any:
    """`json.loads(text)`; a bad document is a MemoGuardError prefixed with `where`."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise MemoGuardError(f"{where}: malformed JSON at line {err.lineno} column {err.colno}: {err.msg}") from None
    except RecursionError:
        raise MemoGuardError(f"{where}: JSON nested too deeply") from None
    except ValueError as err:  # e.g. an integer of more than 4,300 digits
        raise MemoGuardError(f"{where}: unreadable JSON value ({err})") from None


def read_json(path: str | os.PathLike, what: str) -> Any:
    """The JSON document in `path` (`what` it is, e.g. "scenario", names it in the error)."""
    path = Path(path)
    return decode_json(read_bytes(path, what), str(path), what)


def read_table(path: str | os.PathLike, what: str) -> Any:
    """The document in a `.toml` file (tomllib) or, any other suffix, a JSON one: inputs people write by hand."""
    path = Path(path)
    if path.suffix.lower() != ".toml":
        return read_json(path, what)
    text = _utf8(read_bytes(path, what), str(path), what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise MemoGuardError(f"{path}: malformed TOML ({err})") from None


def decode_json(raw: bytes, where: str, what: str) -> Any:
    """The JSON document in the bytes of a file (`where` names it in the error)."""
    return parse_json(_utf8(raw, where, what), where)


def read_bytes(path: str | os.PathLike, what: str) -> bytes:
    """The bytes of an input file (`what` it is names it in the error), for formats chosen by content."""
    try:
        return Path(path).read_bytes()
    except OSError as err:
        raise MemoGuardError(f"{path}: cannot read {what} ({err.strerror or err})") from None


def _utf8(raw: bytes, where: str, what: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise MemoGuardError(f"{where}: not a {what} (not UTF-8 text: byte 0x{raw[err.start]:02x} "
                             f"at offset {err.start})") from None
