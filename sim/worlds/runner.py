"""The one episode loop: policy.decide → world.step → record, for any world (spec §8.1)."""

from __future__ import annotations

import hashlib
from typing import Protocol

from memoguard.config import SimConfig
from memoguard.metrics import trial_metrics
from memoguard.policies import Decision, Policy
from memoguard.records import StepRecord, TrialResult
from memoguard.state import RobotState
from memoguard.step import FallbackCharge
from memoguard.vocabulary import Termination
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.worlds.world import World


def trial_seed(base_seed: int, scenario_id: str, trial: int) -> int:
    """A per-trial seed from (base seed, scenario id, trial index) — never from a position in a list."""
    digest = hashlib.sha256(f"{base_seed}|{scenario_id}|{trial}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def fallback_charge(decision: Decision, config: SimConfig) -> FallbackCharge | None:
    """What the decision's fallback call cost, for the world to charge (None: no call)."""
    if not decision.fallback_call:
        return None
    f = decision.fallback
    if f is None:  # a charged command without a reasoner result (the reference's charged oracle waits)
        return FallbackCharge(config.llm_call_latency_s, config.llm_call_energy_j)
    return FallbackCharge(f.latency_s, f.energy_j)


class EpisodeObserver(Protocol):
    """Sees an episode as it happens (e.g. a Rerun recorder); it must not change it."""

    def on_reset(self, scenario: Scenario, world: World, state: RobotState) -> None: ...

    def on_step(self, record: StepRecord, state: RobotState) -> None: ...

    def on_end(self, result: TrialResult) -> None: ...


def run_episode(world: World, policy: Policy, scenario: Scenario, seed: int, *, trial: int = 0,
                profile: str = "default", observer: EpisodeObserver | None = None) -> TrialResult:
    config = policy.config
    state = world.reset(scenario, seed)
    mission = scenario.mission
    if observer is not None:
        observer.on_reset(scenario, world, state)
    steps: list[StepRecord] = []
    reason = Termination.MAX_STEPS_REACHED
    while state.step < world.max_steps:
        decision = policy.decide(state, world.graph(), mission)
        outcome = world.step(decision.command, fallback_charge(decision, config))
        steps.append(StepRecord(state.step, decision, outcome.execution))
        state = outcome.state
        if observer is not None:
            observer.on_step(steps[-1], state)
        if outcome.done:  # terminated, or out of steps
            reason = outcome.termination or reason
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
