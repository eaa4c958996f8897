"""One vocabulary for the values that cross module boundaries and land in result files.

Every enum is a `StrEnum` whose values are the reference format's strings, so a member compares
equal to (and serialises as) the string a scenario or results file holds: reading files needs no
translation and old files stay valid.
"""

from __future__ import annotations

from enum import StrEnum


class Visibility(StrEnum):
    """A node's visibility (smoke, dust): sets move/inspect success and cost in the graph world."""

    HIGH = "high"
    LOW = "low"
    NEAR_ZERO = "near_zero"


class Obstacle(StrEnum):
    """A corridor's obstacle state."""

    NONE = "none"
    PARTIAL = "partial_blockage"
    BLOCKED = "blocked"


class ConfidenceLevel(StrEnum):
    """The paper's localization-confidence bands."""

    HIGH = "high"
    MEDIUM = "medium"
    LOW = "low"


class DecisionSource(StrEnum):
    """Why a policy chose its command."""

    MEMORY = "memory"
    FALLBACK = "fallback"
    PLANNER = "planner"
    INSPECTION = "inspection"
    FORCED_ABORT = "forced_abort"
    HEURISTIC = "heuristic"
    RETAINED = "retained"
    """MemoGuard+: a recharge decision of an earlier fallback call, still valid under its contract."""


class FailureReason(StrEnum):
    """Why a step did not do what its command asked (a step record's `failure_reason`)."""

    MOVEMENT_FAILED = "movement_failed"
    INSPECTION_FAILED = "inspection_failed"
    INSUFFICIENT_BATTERY = "insufficient_battery"
    INVALID_TRANSITION = "invalid_transition"
    NO_DESTINATION = "no_destination"
    NOTHING_TO_INSPECT = "nothing_to_inspect"
    # physical world: how a traversal failed
    BLOCKED = "blocked"
    """A full-width obstacle seen across the corridor (a barrier)."""
    NO_PASSAGE = "no_passage"
    """The debris as mapped left no gap wide enough, though nothing spans the corridor."""
    STUCK = "stuck"
    TIMEOUT = "timeout"
    LOST = "lost"
    """Arrived only in belief: the robot was not in the destination's room."""
    STRANDED = "stranded"
    """Ended mid-corridor, in no room."""


REFUSED_REASONS = frozenset({FailureReason.NO_DESTINATION, FailureReason.NOTHING_TO_INSPECT,
                             FailureReason.INVALID_TRANSITION})
"""Reasons of commands no world can execute (`step.StepKind`'s refusals); the reference records them as
no reason (spec §19.2)."""


class Termination(StrEnum):
    """How a trial ended."""

    MISSION_COMPLETED = "mission_completed"
    MISSION_ABORTED = "mission_aborted"
    BATTERY_DEPLETED = "battery_depleted"
    MAX_STEPS_REACHED = "max_steps_reached"
