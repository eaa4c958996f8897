"""The one episode loop: policy.decide → world.execute → record, for any world (spec §8.1)."""

from __future__ import annotations

import hashlib
from typing import Protocol

from memoguard.actions import Action
from memoguard.config import RECOVERY_NODES, SimConfig
from memoguard.graph import TopoGraph
from memoguard.metrics import trial_metrics
from memoguard.policies import Decision, Policy
from memoguard.records import Execution, StepRecord, TrialResult
from memoguard.state import RobotState
from memoguard.sim.scenario import Scenario


class World(Protocol):
    name: str

    def reset(self, scenario: Scenario, seed: int) -> RobotState: ...

    def graph(self) -> TopoGraph: ...

    def execute(self, decision: Decision) -> Execution: ...


def trial_seed(base_seed: int, scenario_id: str, trial: int) -> int:
    """A per-trial seed from (base seed, scenario id, trial index) — never from a position in a list."""
    digest = hashlib.sha256(f"{base_seed}|{scenario_id}|{trial}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def termination(state: RobotState) -> str | None:
    if state.battery <= 0:
        return "battery_depleted"
    if state.node in RECOVERY_NODES:
        if state.target_inspected:
            return "mission_completed"
        if state.aborting:
            return "mission_aborted"
    return None


class EpisodeObserver(Protocol):
    """Sees an episode as it happens (e.g. a Rerun recorder); it must not change it."""

    def on_reset(self, scenario: Scenario, world: World, state: RobotState) -> None: ...

    def on_step(self, record: StepRecord, state: RobotState) -> None: ...

    def on_end(self, result: TrialResult) -> None: ...


def run_episode(world: World, policy: Policy, scenario: Scenario, seed: int, *, trial: int = 0,
                profile: str = "default", config: SimConfig | None = None,
                observer: EpisodeObserver | None = None) -> TrialResult:
    config = config or policy.config
    state = world.reset(scenario, seed)
    mission = scenario.mission
    if observer is not None:
        observer.on_reset(scenario, world, state)
    steps: list[StepRecord] = []
    reason = "max_steps_reached"
    while state.step < config.max_steps:
        decision = policy.decide(state, world.graph(), mission)
        execution = world.execute(decision)
        steps.append(StepRecord(state.step, decision, execution))
        action = decision.command.action
        state = RobotState(node=execution.result_node, battery=execution.battery_after,
                           confidence=execution.confidence_after, target_inspected=execution.target_inspected,
                           step=state.step + 1, aborting=state.aborting or action is Action.ABORT_MISSION,
                           has_waited=state.has_waited or action is Action.WAIT_FOR_RECOVERY)
        if observer is not None:
            observer.on_step(steps[-1], state)
        ended = termination(state)
        if ended:
            reason = ended
            break
    traces = [s.execution.physics for s in steps if s.execution.physics is not None]
    metrics = trial_metrics(
        state, [s.execution for s in steps], sum(s.decision.fallback_call for s in steps), config,
        fallback_time_s=sum(t.fallback_time_s for t in traces),
        fallback_energy_j=sum(t.fallback_energy_j for t in traces))
    result = TrialResult(scenario_id=scenario.id, family=scenario.family, trap=scenario.trap_type,
                         policy=policy.name, world=world.name, profile=profile, trial=trial, seed=seed,
                         termination=reason, final_state=state, steps=tuple(steps), metrics=metrics)
    if observer is not None:
        observer.on_end(result)
    return result
