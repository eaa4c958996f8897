"""How a drive along a corridor ended: the physics room's outcome vocabulary, and the one place it
maps to the step records' `FailureReason`."""

from __future__ import annotations

from enum import StrEnum

from memoguard.vocabulary import FailureReason


class DriveOutcome(StrEnum):
    """An approach's or a traversal's end; the values are the strings calibration tables record."""

    SUCCESS = "success"
    BLOCKED = "blocked"
    """A full-width obstacle was seen across the corridor (a barrier: evidence it is closed)."""
    NO_PASSAGE = "no_passage"
    """The mapped debris left no gap the planner could fit, though nothing spans the width."""
    STUCK = "stuck"
    """Commanded forward, no progress despite backing off `unstick_attempts` times."""
    TIMEOUT = "timeout"

    @property
    def failure(self) -> FailureReason | None:
        """The step record's failure reason of a traversal that ended so; None on success."""
        return _FAILURE.get(self)

    @property
    def recoverable(self) -> bool:
        """Whether a recovery (back off, re-localize, clear the map ahead, re-approach) may undo it: what
        the robot mapped or pressed against, seen from a pose that may have drifted. A timeout is not."""
        return self in _RECOVERABLE


_FAILURE = {DriveOutcome.BLOCKED: FailureReason.BLOCKED, DriveOutcome.NO_PASSAGE: FailureReason.NO_PASSAGE,
            DriveOutcome.STUCK: FailureReason.STUCK, DriveOutcome.TIMEOUT: FailureReason.TIMEOUT}
_RECOVERABLE = frozenset({DriveOutcome.BLOCKED, DriveOutcome.NO_PASSAGE, DriveOutcome.STUCK})
