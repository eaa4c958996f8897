"""What the supervisor knows of the robot and of its mission at one decision step."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mission:
    """The task, as the scenario states it (independent of which world executes it)."""

    target: str
    alt_viewpoints: tuple[str, ...]
    """The first entry is the alternate inspection node planners consider; empty after the trap removes it."""
    inspect_cost: float
    map_id: str
    map_class: str

    @property
    def alt_viewpoint(self) -> str | None:
        return self.alt_viewpoints[0] if self.alt_viewpoints else None


@dataclass(frozen=True)
class RobotState:
    node: str
    battery: float
    """State of charge in the paper's 0–100 units."""
    confidence: float
    """Localization confidence in [0, 1]."""
    target_inspected: bool = False
    step: int = 0
    aborting: bool = False
    """Sticky: set once any abort_mission step was taken (the wrapper then walks home)."""
    has_waited: bool = False
    """Any wait_for_recovery step in the history (the reasoner's anti ping-pong test)."""
