"""Episodic action memories m = (ι, x, a, κ, ρ): what the bank stores, retrieval ranks and policies reuse.

* ι intent: which mission the memory came from (scenario, target, map family);
* x retrieval key: where and in what condition the action was taken;
* a the action and its remembered one-hop destination;
* κ execution contract: the path-risk profile of the situation it was valid in;
* ρ outcome: how often missions that took it succeeded;
* reuse record: what happened when it was reused (learned from execution, `memoguard memory update`).

They sit below the bank (memoguard/memory.py) and its columnar file layout (memoguard/columns.py),
so the layout builds memories without importing the bank that reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from memoguard.actions import Action
from memoguard.pathrisk import PathRiskProfile


@dataclass(frozen=True)
class Intent:
    scenario_id: str
    target: str
    alt_viewpoints: tuple[str, ...]
    inspect_cost: float
    map_id: str
    map_class: str


@dataclass(frozen=True)
class RetrievalKey:
    node: str
    visibility: str
    obstacle: str
    """Obstacle of the remembered hop's edge (`Obstacle.NONE` for waits, inspections, and no-edge steps)."""
    edge_cost: float | None
    confidence_level: str
    battery_low: int
    battery_high: int


def battery_range(battery: float) -> tuple[int, int]:
    low = 5 * math.floor(battery / 5)
    return low, low + 5


@dataclass(frozen=True)
class Outcome:
    successes: int
    failures: int

    @property
    def trials(self) -> int:
        return self.successes + self.failures

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0


@dataclass(frozen=True)
class ReuseRecord:
    """Outcomes of this memory's own reused steps, one per trial (learned after the bank was built; see
    `memoguard.learning`: credit goes to the reuse, not to the mission's fate)."""

    reuses: int = 0
    successes: int = 0
    """Trials in which every reuse of it kept its promise (not refused, passable, affordable, floor kept)."""
    violations: int = 0
    """Trials in which a reuse of it drew the battery below the safe floor."""
    margin_sum: float = 0.0
    """Sum over those trials of the least battery-after minus the safe floor (the margin kept)."""

    @property
    def failures(self) -> int:
        return self.reuses - self.successes

    def add(self, success: bool, violation: bool, margin: float) -> "ReuseRecord":
        return ReuseRecord(self.reuses + 1, self.successes + success, self.violations + violation,
                           self.margin_sum + margin)


@dataclass(frozen=True)
class EpisodicMemory:
    intent: Intent
    key: RetrievalKey
    action: Action
    to_node: str | None
    reasoning: bool
    """Whether the remembered step was itself a fallback decision."""
    contract: PathRiskProfile
    outcome: Outcome
    reuse: ReuseRecord = ReuseRecord()

    @property
    def id(self) -> str:
        """Stable identity: the extraction key (spec §14.2), which is unique in an extracted bank."""
        k = self.key
        return (f"{self.intent.scenario_id}|{k.node}|{k.visibility}|{k.obstacle}|{k.confidence_level}|"
                f"{k.battery_low}-{k.battery_high}|{self.action.value}")

    def with_outcome(self, success: bool) -> "EpisodicMemory":
        o = self.outcome
        return replace(self, outcome=Outcome(o.successes + success, o.failures + (not success)))


@dataclass(frozen=True)
class Retrieved:
    """A memory as retrieval ranked it (here, not in retrieval.py, so that policies need no numpy to import)."""

    memory: EpisodicMemory
    score: float
    one_step: float
    agent_status: float
