"""The `view` command: a recording opened in the Rerun viewer, refused at once where no viewer can show."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from memoguard.errors import MemoGuardError


def cmd_view(args: argparse.Namespace) -> None:
    path = Path(args.file)
    if not path.is_file():
        raise MemoGuardError(f"{path}: no such recording")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform == "darwin"):
        raise MemoGuardError("no display here: copy the .rrd to a machine with a screen and run `rerun FILE`")
    viewer = shutil.which("rerun")
    if viewer is None:
        raise MemoGuardError("the Rerun viewer is not on PATH (pip install rerun-sdk==0.41.0)")
    subprocess.run([viewer, str(path)], check=False)


def add_commands(sub) -> None:
    """`view` under the top-level sub-commands `sub`."""
    p = sub.add_parser("view", help="open a recording in the Rerun viewer")
    p.add_argument("file", help="a Rerun recording (.rrd)")
    p.set_defaults(func=cmd_view)
