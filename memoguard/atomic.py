"""Atomic file writes and output checks: a crash, a full disk or Ctrl-C never leaves half a file where
a good one was, nor a temporary file behind; a location that cannot be written is found before any work.

Every file is written with the mode an ordinary `open(path, "w")` gives (0666 less the umask, 0644
typically), although the temporary file it starts as is created 0600.
"""

from __future__ import annotations

import errno
import json
import os
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any

from memoguard.errors import MemoGuardError


@lru_cache(maxsize=1)
def file_mode() -> int:
    """0666 less the process umask (read once: the umask can only be read by setting it)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), file_mode())
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, data: Any, indent: int | None = 2) -> None:
    write_text_atomic(path, json.dumps(data, indent=indent) + "\n")


def _os_cause(err: OSError) -> str:
    return err.strerror or errno.errorcode.get(err.errno or 0, str(err))


def _probe_dir(folder: Path, named: str) -> None:
    """Create and remove a file in the nearest existing ancestor of `folder`: writable, and room for a file."""
    existing = folder
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise MemoGuardError(f"{named}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".memoguard-probe.", suffix=".tmp")
    except OSError as err:
        raise MemoGuardError(f"{named}: cannot write in {existing} ({_os_cause(err)})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | os.PathLike, what: str = "output file") -> Path:
    """Refuse, before any work, an output file that is a folder or whose folder cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise MemoGuardError(f"{what} {path}: is a folder, not a file")
    if path.name in ("", ".", ".."):
        raise MemoGuardError(f"{what} {path}: names a folder, not a file")
    _probe_dir(path.parent, f"{what} {path}")
    return path


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Refuse, before any work, an output folder that is a file or cannot be written (nothing is created)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise MemoGuardError(f"{what} {path}: is a file, not a folder")
    _probe_dir(path, f"{what} {path}")
    return path
