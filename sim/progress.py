"""Progress of long work on stderr (trials, rollouts, calibration scenes): nothing is silent for long.

On a TTY a carriage-return bar redrawn at most every 0.2 s; otherwise (a log file, CI) a line at most
every 10 s, so a 90-second calibration shows it is alive without flooding a log.
"""

from __future__ import annotations

import sys
import time

TTY_REDRAW_S = 0.2
LOG_LINE_S = 10.0


def announce(message: str) -> None:
    """One line on stderr before work that takes a while (e.g. a first-use calibration)."""
    print(message, file=sys.stderr, flush=True)


class Progress:
    """Trials done, trials/s and ETA on stderr; a carriage-return bar on a TTY, sparse lines otherwise."""

    def __init__(self, total: int, label: str = "trials", enabled: bool = True):
        self.total, self.label, self.done = total, label, 0
        self.start = self.last = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.enabled = enabled and total > 0

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if not self.enabled or (now - self.last < (TTY_REDRAW_S if self.tty else LOG_LINE_S) and self.done < self.total):
            return
        self.last = now
        rate = self.done / max(now - self.start, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        filled = int(width * self.done / self.total)
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {self.label} "
                f"{rate:.1f}/s ETA {eta:.0f}s")
        sys.stderr.write(("\r" + line + ("\n" if self.done >= self.total else "")) if self.tty else line + "\n")
        sys.stderr.flush()
