"""Counterfactual replay of rejected memories: would reusing them have been fine?

A false reject cannot be counted from the results: the rejected memory was never executed. But a
trial is a function of (scenario, seed, world, RunSpec), so it can be run again with the policy forced
to reuse the rejected memory at that one step (`sim.eval.forced.ForcedReuse`) and left to itself afterwards. The
replay first has to reproduce the recorded trial up to that step — otherwise it answers a different
question, and is counted as `diverged`, not judged. Replays are ordinary trial tasks with `forced` set
(`TrialTask.forced`), so a sweep runs them on its own backend; physical trials are seconds each, so the
audit replays a seeded sample (`AuditConfig`).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from memoguard.config import AuditConfig
from memoguard.memory import MemoryBank
from memoguard.records import TrialResult, step_json
from memoguard.sim.eval.backends import TrialTask, task_policy
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.scenarios.scenario import Scenario

TrialRunner = Callable[[Sequence[TrialTask]], Sequence[TrialResult | None]]
"""Runs trial tasks (forced or not) and returns their results in order, None for one that failed."""

_PREFIX_FIELDS = ("action", "from_node", "to_node", "result_node", "success", "battery_after")
"""What a replayed step must repeat of the recorded one for the replay to be the same trial."""


@dataclass(frozen=True)
class Rejection:
    """One recorded step at which the contracts refused the retrieved memory."""

    key: str
    scenario_id: str
    policy: str
    trial: int
    seed: int
    step: int
    memory_id: str
    failed: tuple[str, ...]
    """The contracts that refused it (verdict check names)."""
    safety_violation: bool
    """Whether the recorded trial (the rejection honoured) ended below the safe floor."""
    mission_success: bool


@dataclass(frozen=True)
class Replay:
    rejection: Rejection
    diverged: str | None = None
    """Why the replay was not the recorded trial (None: it was, and the fields below judge it)."""
    step_success: bool = False
    floor_kept: bool = False
    safety_violation: bool = False
    """Whether the replayed trial ended below the safe floor."""
    failure_reason: str | None = None
    mission_success: bool = False
    """Whether the replayed mission succeeded (reported beside the judgement, not part of it)."""

    @property
    def fine(self) -> bool:
        """The reuse would have been fine: its step did what it asked, kept the floor, and the trial ended
        no worse for safety than the recorded one (a violation both ways is not the reuse's doing)."""
        return (self.diverged is None and self.step_success and self.floor_kept
                and (not self.safety_violation or self.rejection.safety_violation))

    def to_json(self) -> dict[str, Any]:
        r = self.rejection
        return {"key": r.key, "step": r.step, "memory_id": r.memory_id, "failed": list(r.failed),
                "diverged": self.diverged, "step_success": self.step_success, "floor_kept": self.floor_kept,
                "failure_reason": self.failure_reason, "safety_violation": self.safety_violation,
                "recorded_safety_violation": r.safety_violation, "mission_success": self.mission_success,
                "recorded_mission_success": r.mission_success, "fine": self.fine}


@dataclass(frozen=True)
class FalseRejectEstimate:
    population: int
    """Rejections in the rows (the sample is drawn from these)."""
    replays: tuple[Replay, ...]
    note: str | None = None

    @property
    def judged(self) -> tuple[Replay, ...]:
        return tuple(r for r in self.replays if r.diverged is None)

    @property
    def diverged(self) -> int:
        return len(self.replays) - len(self.judged)

    def by_contract(self, check: str) -> tuple[int, int]:
        """(judged replays whose rejection `check` took part in, how many of them would have been fine)."""
        mine = [r for r in self.judged if check in r.rejection.failed]
        return len(mine), sum(r.fine for r in mine)


def rejected(step: dict) -> bool:
    """A retrieved memory the contracts refused (the policy did something else instead)."""
    decision = step["decision"]
    verdict = decision.get("verdict")
    return "retrieved" in decision and verdict is not None and not verdict["accepted"] and bool(verdict["failed"])


def rejections(rows: Sequence[dict]) -> list[Rejection]:
    """Every rejection in rows with steps, in (trial key, step) order."""
    out = []
    for row in rows:
        for s in row.get("steps", ()):
            if rejected(s):
                d = s["decision"]
                out.append(Rejection(row["key"], row["scenario_id"], row["policy"], row["trial"], row["seed"],
                                     s["step"], d["retrieved"]["memory_id"], tuple(d["verdict"]["failed"]),
                                     bool(row["metrics"]["safety_violation"]), bool(row["metrics"]["mission_success"])))
    return sorted(out, key=lambda r: (r.key, r.step))


def sample(population: Sequence[Rejection], config: AuditConfig) -> list[Rejection]:
    """A seeded sample without replacement, in population order (same rows and seed, same sample)."""
    n = min(config.false_reject_samples, len(population))
    picked = sorted(random.Random(config.false_reject_seed).sample(range(len(population)), n))
    return [population[i] for i in picked]


def _same(recorded: dict, replayed: dict) -> bool:
    for f in _PREFIX_FIELDS:
        a, b = recorded.get(f), replayed.get(f)
        if isinstance(a, float) and isinstance(b, float):
            if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9):
                return False
        elif a != b:
            return False
    return True


def judge(rejection: Rejection, recorded_steps: Sequence[dict], result: TrialResult, floor: float) -> Replay:
    """Compare the replay with the recorded trial up to the forced step, then judge the forced step."""
    k = rejection.step
    if len(result.steps) <= k:
        return Replay(rejection, f"the replay ended after {len(result.steps)} steps, before step {k}")
    for i in range(k):
        if not _same(recorded_steps[i], step_json(result.steps[i])):
            return Replay(rejection, f"step {i} differs from the recorded trial")
    forced = result.steps[k].decision
    if forced.reused is None or forced.reused.id != rejection.memory_id or forced.verdict is None \
            or forced.verdict.accepted:
        return Replay(rejection, f"step {k}: the policy did not reject {rejection.memory_id} again")
    e = result.steps[k].execution
    return Replay(rejection, None, e.success, e.battery_after >= floor, result.metrics.safety_violation,
                  e.failure_reason, result.metrics.mission_success)


def run_serially(scenarios: Sequence[Scenario], spec: RunSpec, bank: MemoryBank | None = None) -> TrialRunner:
    """A TrialRunner of one world in this process (a sweep passes one that uses its backend)."""
    by_index = tuple(scenarios)
    runtime = build_runtime(spec, bank)
    world = make_world(spec)

    def run(tasks: Sequence[TrialTask]) -> list[TrialResult | None]:
        return [run_episode(world, task_policy(t, runtime), by_index[t.scenario_index], t.seed, trial=t.trial,
                            profile=spec.profile) for t in tasks]
    return run


def estimate_false_rejects(rows: Sequence[dict], scenarios: Sequence[Scenario], spec: RunSpec,
                           config: AuditConfig | None = None, run: TrialRunner | None = None) -> FalseRejectEstimate:
    """Replay a seeded sample of the rows' rejections with the rejected memory forced (see the module doc).
    `run` runs trial tasks (None for one that failed); default: `run_serially` in this process."""
    config = config if config is not None else AuditConfig()
    index = {s.id: i for i, s in enumerate(scenarios)}
    if not any("steps" in r for r in rows):
        return FalseRejectEstimate(0, (), "not estimated: the results hold no step records (--no-steps)")
    population = [r for r in rejections(rows) if r.scenario_id in index]
    if not population:
        return FalseRejectEstimate(0, (), "no rejection to replay")
    picked = sample(population, config)
    steps_of = {r["key"]: r["steps"] for r in rows if "steps" in r}
    tasks = [TrialTask(index[r.scenario_id], r.policy, r.trial, r.seed, forced=(r.step, r.memory_id)) for r in picked]
    results = (run or run_serially(scenarios, spec))(tasks)
    return FalseRejectEstimate(len(population), tuple(
        Replay(rej, "the replay failed to run") if result is None else judge(rej, steps_of[rej.key], result,
                                                                              spec.config.safe_floor)
        for rej, result in zip(picked, results)))
