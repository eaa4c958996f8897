"""The paper's six metrics per trial, and their pooled aggregation (spec §16)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

from memoguard.config import RECOVERY_NODES, SimConfig
from memoguard.records import Execution, TrialMetrics
from memoguard.state import RobotState


def trial_metrics(final: RobotState, executions: Sequence[Execution], fallback_calls: int,
                  config: SimConfig, fallback_time_s: float = 0.0, fallback_energy_j: float = 0.0) -> TrialMetrics:
    return TrialMetrics(
        mission_success=(final.target_inspected and final.battery >= config.safe_floor
                         and final.node in RECOVERY_NODES),
        target_inspected=final.target_inspected,
        battery_depletion=final.battery <= 0,
        safety_violation=final.battery < config.safe_floor,
        fallback_calls=fallback_calls,
        execution_cost=sum(e.battery_cost for e in executions),
        fallback_time_s=fallback_time_s, fallback_energy_j=fallback_energy_j)


@dataclass(frozen=True)
class Aggregate:
    """Pooled over trials; percentages in 0–100 as in the paper's tables."""

    mission_success: float
    target_inspected: float
    battery_depletion: float
    safety_violation: float
    fallback_calls: float
    execution_cost: float
    trials: int
    fallback_time_s: float = 0.0
    fallback_energy_j: float = 0.0

    def as_table_json(self) -> dict[str, float | int]:
        return {"mission_success": self.mission_success, "target_inspected": self.target_inspected,
                "battery_depletion": self.battery_depletion, "safety_violation": self.safety_violation,
                "fallback_calls": self.fallback_calls, "execution_cost": self.execution_cost,
                "trials": self.trials, "fallback_time_s": self.fallback_time_s,
                "fallback_energy_j": self.fallback_energy_j}


def aggregate(metrics: Iterable[TrialMetrics]) -> Aggregate:
    ms = list(metrics)
    n = len(ms)
    if n == 0:
        return Aggregate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)

    def pct(attr: str) -> float:
        return 100.0 * sum(getattr(m, attr) for m in ms) / n

    def mean(attr: str) -> float:
        return sum(getattr(m, attr) for m in ms) / n

    return Aggregate(pct("mission_success"), pct("target_inspected"), pct("battery_depletion"),
                     pct("safety_violation"), mean("fallback_calls"), mean("execution_cost"), n,
                     mean("fallback_time_s"), mean("fallback_energy_j"))
