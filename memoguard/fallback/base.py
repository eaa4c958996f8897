"""The reasoner interface: one bounded action per call, with the call's cost reported."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from memoguard.actions import Command
from memoguard.graph import TopoGraph
from memoguard.navigation import Navigator
from memoguard.state import Mission, RobotState

if TYPE_CHECKING:
    from memoguard.contracts import ContractVerdict
    from memoguard.memory import Retrieved


@dataclass(frozen=True)
class FallbackRequest:
    """Everything a reasoner may look at; the rejected memory and its verdict explain why it was called."""

    state: RobotState
    graph: TopoGraph
    mission: Mission
    navigator: Navigator
    include_reasoning_cost: bool = True
    """Whether the heuristic budgets its own future calls (the oracle plans without them)."""
    rejected: "Retrieved | None" = None
    verdict: "ContractVerdict | None" = None


@dataclass(frozen=True)
class FallbackResult:
    command: Command
    reasoner: str
    """Which reasoner actually decided (`planner`, `ollama`, ...)."""
    decision: str
    """The reasoner's decision label, e.g. execute_inspection_plan, wait_for_recovery, abort."""
    latency_s: float
    energy_j: float
    note: str = ""
    """Why a fallback-of-the-fallback happened, or other diagnostics."""
    details: dict[str, float | str | int | None] = field(default_factory=dict)


class Reasoner(Protocol):
    name: str

    def decide(self, request: FallbackRequest) -> FallbackResult: ...
