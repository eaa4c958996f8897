"""The bounded supervisory action set, the concrete command a world executes, and phase masks."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Action(str, enum.Enum):
    FOLLOW_PLANNER = "follow_planner"
    INSPECT_TARGET = "inspect_target"
    RETURN_TO_SAFE_WAYPOINT = "return_to_safe_waypoint"
    INSPECT_ALTERNATE_VIEWPOINT = "inspect_alternate_viewpoint"
    WAIT_FOR_RECOVERY = "wait_for_recovery"
    ABORT_MISSION = "abort_mission"

    @classmethod
    def parse(cls, name: str) -> "Action":
        from memoguard.errors import MemoGuardError
        try:
            return cls(name)
        except ValueError:
            raise MemoGuardError(
                f"unknown action {name!r}; allowed: {', '.join(a.value for a in cls)}") from None


ALL_ACTIONS: tuple[Action, ...] = tuple(Action)


@dataclass(frozen=True)
class Command:
    """What a world executes for one supervisory step: an action type and its one-hop destination.

    `to_node` is the next node for moves, the current node for inspections and waits, and None when
    no executable destination exists (the world then records a blocked step).
    """

    action: Action
    to_node: str | None
    charged: bool = False
    """True when a fallback call produced this command; the world charges its cost."""


def allowed_actions(target_inspected: bool) -> frozenset[Action]:
    """Actions a memory may carry in the current mission phase (spec §10.5)."""
    if target_inspected:
        return frozenset({Action.RETURN_TO_SAFE_WAYPOINT, Action.WAIT_FOR_RECOVERY, Action.ABORT_MISSION})
    return frozenset(ALL_ACTIONS) - {Action.ABORT_MISSION}
