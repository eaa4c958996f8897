"""What a step and a trial leave behind: typed records and their JSON form (results.jsonl lines)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Iterable, Mapping

from memoguard.contracts import ContractVerdict
from memoguard.policies import Decision
from memoguard.memory import Retrieved
from memoguard.state import RobotState
from memoguard.vocabulary import FailureReason

if TYPE_CHECKING:  # numpy loads with the first physics sample, not with the command line's --help
    import numpy as np


@dataclass(frozen=True, eq=False)
class PhysicsSamples:
    """The robot's state during one step, sampled by the drive loop (the recorder thins to ≤ 50 Hz).

    N samples; times are seconds since the step started (0 ≤ t ≤ the step's `sim_time_s`, not
    decreasing); poses are (x, y, yaw) in metres and radians in the map frame; `est_cov_xy` is the
    EKF's position covariance block in m²; `power_w` is the battery's electrical power draw in watts
    (negative while the pad charges it).
    """

    times_s: np.ndarray
    """(N,) float"""
    true_pose: np.ndarray
    """(N, 3) float: ground-truth x, y, yaw"""
    est_pose: np.ndarray
    """(N, 3) float: EKF x, y, yaw"""
    est_cov_xy: np.ndarray
    """(N, 2, 2) float: EKF covariance of (x, y)"""
    power_w: np.ndarray
    """(N,) float"""

    def __post_init__(self) -> None:
        import numpy as np
        shapes = {"times_s": (), "true_pose": (3,), "est_pose": (3,), "est_cov_xy": (2, 2), "power_w": ()}
        n = None
        for name, tail in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            n = value.shape[0] if n is None and value.ndim else n
            if value.shape != (n, *tail):
                raise ValueError(f"PhysicsSamples.{name}: shape {value.shape}, expected {(n, *tail)}")
            object.__setattr__(self, name, value)
        if n and np.any(np.diff(self.times_s) < 0):
            raise ValueError("PhysicsSamples.times_s must not decrease")

    def __len__(self) -> int:
        return len(self.times_s)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PhysicsSamples):
            return NotImplemented
        import numpy as np
        return all(np.array_equal(getattr(self, f), getattr(other, f))
                   for f in ("times_s", "true_pose", "est_pose", "est_cov_xy", "power_w"))

    __hash__ = None  # mutable-array payload: equal by value, so not hashable


@dataclass(frozen=True)
class PhysicsTrace:
    """Physical-world extras of one step (absent in the graph world)."""

    sim_time_s: float
    energy_j: float
    distance_m: float
    pose_error_m: float
    fallback_time_s: float = 0.0
    fallback_energy_j: float = 0.0
    samples: PhysicsSamples | None = None
    """The step as the drive loop sampled it (for recordings; not written to results.jsonl)."""


@dataclass(frozen=True)
class Execution:
    """A world's account of executing one command."""

    from_node: str
    to_node: str | None
    result_node: str
    success: bool
    battery_before: float
    action_cost: float
    reasoning_cost: float
    battery_after: float
    confidence_before: float
    confidence_after: float
    target_inspected: bool
    predicted_cost: float
    """Battery drain the graph model predicts for this attempt (action cost + per-step drain)."""
    realized_cost: float
    """Battery drain the world actually produced for the same (excluding recharge and fallback)."""
    success_probability: float | None = None
    failure_reason: str | None = None
    attempted_to_node: str | None = None
    obstacle: str | None = None
    """Obstacle state of the corridor a move attempted (None for steps that stay put)."""
    physics: PhysicsTrace | None = None

    @property
    def battery_cost(self) -> float:
        return self.action_cost + self.reasoning_cost

    @property
    def failed(self) -> bool:
        """The step did not do what its command asked. Its `failure_reason` says why — except in the paper
        profile, which drops the reason of a refused command (invalid transition, no destination, nothing
        to inspect): a failed step without a reason. A successful step never has one."""
        return not self.success


@dataclass(frozen=True)
class StepRecord:
    step: int
    decision: Decision
    execution: Execution


@dataclass(frozen=True)
class TrialMetrics:
    mission_success: bool
    target_inspected: bool
    battery_depletion: bool
    safety_violation: bool
    fallback_calls: int
    execution_cost: float
    fallback_time_s: float = 0.0
    fallback_energy_j: float = 0.0


@dataclass(frozen=True)
class TrialResult:
    scenario_id: str
    family: str
    trap: str
    policy: str
    world: str
    profile: str
    trial: int
    seed: int
    termination: str
    final_state: RobotState
    steps: tuple[StepRecord, ...]
    metrics: TrialMetrics
    error: str | None = None

    @property
    def key(self) -> str:
        return trial_key(self.scenario_id, self.policy, self.trial, self.world, self.profile)


def trial_key(scenario_id: str, policy: str, trial: int, world: str, profile: str) -> str:
    return f"{scenario_id}|{policy}|{trial}|{world}|{profile}"


# --- failed steps by reason ------------------------------------------------------------------------
_REASON_ORDER = {r.value: i for i, r in enumerate(FailureReason)}


def _reason_key(reason: str) -> tuple[int, str]:
    """FailureReason declaration order; a reason outside the set (an older results file) after them, by name."""
    return _REASON_ORDER.get(reason, len(_REASON_ORDER)), reason


def count_failures(reasons: Iterable[str]) -> dict[str, int]:
    """{reason: count} of the given failure reasons, only reasons that occur, in FailureReason order."""
    counts = Counter(str(r) for r in reasons)
    return {r: counts[r] for r in sorted(counts, key=_reason_key)}


def sum_failures(many: Iterable[Mapping[str, int]]) -> dict[str, int]:
    """The sum of several {reason: count} maps, in FailureReason order."""
    total: Counter[str] = Counter()
    for counts in many:
        total.update(counts)
    return {r: total[r] for r in sorted(total, key=_reason_key) if total[r]}


def step_failures(executions: Iterable[Execution]) -> tuple[dict[str, int], int]:
    """The failed steps of a trial: ({reason: count} of those with a reason, how many failed in all)."""
    failed = [e for e in executions if e.failed]
    return count_failures(e.failure_reason for e in failed if e.failure_reason is not None), len(failed)


# --- JSON ------------------------------------------------------------------------------------------
def _num(x: float | None) -> float | str | None:
    if x is None or (isinstance(x, float) and math.isfinite(x)) or isinstance(x, int):
        return x
    return str(x)  # inf / nan as strings keep the JSON valid


def retrieved_json(r: Retrieved) -> dict[str, Any]:
    m = r.memory
    return {"memory_id": m.id, "scenario_id": m.intent.scenario_id, "node": m.key.node, "action": m.action.value,
            "to_node": m.to_node, "score": r.score, "one_step": r.one_step, "agent_status": r.agent_status,
            "battery_range": [m.key.battery_low, m.key.battery_high],
            "success_count": m.outcome.successes, "failure_count": m.outcome.failures}


def verdict_json(v: ContractVerdict) -> dict[str, Any]:
    return {"accepted": v.accepted, "failed": list(v.failed),
            "checks": [{"name": c.name, "score": _num(c.score), "threshold": c.threshold, "passed": c.passed,
                        "margin": _num(c.signed_margin), "reason": c.reason, **{k: _num(val) if isinstance(val, float) else val
                                               for k, val in c.details.items()}}
                       for c in v.checks]}


def decision_json(d: Decision) -> dict[str, Any]:
    out: dict[str, Any] = {"source": d.source, "fallback_call": d.fallback_call}
    if d.retrieved:
        out["retrieved"] = retrieved_json(d.retrieved[0])
    if d.explanation is not None:
        out["explanation"] = d.explanation.to_json()
    if d.verdict is not None:
        out["verdict"] = verdict_json(d.verdict)
    if d.fallback is not None:
        f = d.fallback
        out["fallback"] = {"reasoner": f.reasoner, "decision": f.decision, "latency_s": f.latency_s,
                           "energy_j": f.energy_j, "note": f.note,
                           **({"details": {k: _num(v) if isinstance(v, float) else v for k, v in f.details.items()}}
                              if f.details else {})}
    return out


def step_json(s: StepRecord) -> dict[str, Any]:
    e = s.execution
    out: dict[str, Any] = {
        "step": s.step, "action": s.decision.command.action.value, "from_node": e.from_node,
        "to_node": e.to_node, "result_node": e.result_node, "success": e.success,
        "battery_before": e.battery_before, "battery_cost": e.battery_cost, "action_cost": e.action_cost,
        "reasoning_cost": e.reasoning_cost, "battery_after": e.battery_after,
        "confidence_before": e.confidence_before, "confidence_after": e.confidence_after,
        "target_inspected": e.target_inspected, "predicted_cost": e.predicted_cost,
        "realized_cost": e.realized_cost, "decision": decision_json(s.decision)}
    if e.success_probability is not None:
        out["success_probability"] = e.success_probability
    if e.failure_reason is not None:
        out["failure_reason"] = e.failure_reason
    if e.attempted_to_node is not None:
        out["attempted_to_node"] = e.attempted_to_node
    if e.obstacle is not None:
        out["obstacle"] = e.obstacle
    if e.physics is not None:
        out["physics"] = {f.name: getattr(e.physics, f.name) for f in fields(e.physics) if f.name != "samples"}
    return out


def trial_json(t: TrialResult, with_steps: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {
        "key": t.key, "scenario_id": t.scenario_id, "family": t.family, "trap": t.trap, "policy": t.policy,
        "world": t.world, "profile": t.profile, "trial": t.trial, "seed": t.seed, "termination": t.termination,
        "final_state": asdict(t.final_state), "metrics": asdict(t.metrics), "error": t.error,
        "reused_memories": [m.id for s in t.steps if (m := s.decision.reused) is not None]}
    out["failures"], out["steps_failed"] = step_failures(s.execution for s in t.steps)  # with or without steps
    if with_steps:
        out["steps"] = [step_json(s) for s in t.steps]
    return out


@dataclass(frozen=True)
class TrialSummary:
    """The part of a results.jsonl line that aggregation needs (steps are not re-parsed)."""

    key: str
    scenario_id: str
    family: str
    trap: str
    policy: str
    metrics: TrialMetrics
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)
    """Failed steps with a reason, {FailureReason value: count} in FailureReason order (only reasons that occur)."""
    steps_failed: int = 0
    """All failed steps, with or without a reason (≥ the sum of `failures`)."""

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "TrialSummary":
        """A line's head. A line written before lines carried `failures` counts its steps when it has them
        and none otherwise (a `--no-steps` line of an older run), so old results files still summarise."""
        if "failures" in d:
            failures = sum_failures([d["failures"]])
            steps_failed = d.get("steps_failed", sum(failures.values()))
        else:
            bad = [s for s in d.get("steps", ()) if not s.get("success", True)]
            failures = count_failures(s["failure_reason"] for s in bad if s.get("failure_reason") is not None)
            steps_failed = len(bad)
        return cls(d["key"], d["scenario_id"], d["family"], d["trap"], d["policy"],
                   TrialMetrics(**d["metrics"]), d.get("error"), failures=failures, steps_failed=steps_failed)
