"""`check_world`: does a world keep the World interface's promises? (As Gymnasium's `check_env`.)

Every world — built-in or a plug-in registered with a `WorldSpec` — must mean the same by a step, or
the policies, the records and every table built from them compare different things. `check_world`
runs a few episodes through the one episode runner and checks each rule of `RULES` on what the world
reported; the first broken rule raises a `ConformanceError` that names it.
"""

from __future__ import annotations

from typing import Iterable

from memoguard.actions import Action
from memoguard.config import SimConfig, profile_named
from memoguard.errors import MemoGuardError
from memoguard.fallback.registry import make_reasoner
from memoguard.policies import Runtime, make_policy
from memoguard.records import TrialResult, trial_json
from memoguard.step import termination
from memoguard.vocabulary import FailureReason, Termination
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.worlds.world import World, make_world, world_spec

RULES = {
    "spec": "a registered world is built with its spec's name and step limit",
    "named": "the trial's records carry the world's name",
    "steps": "a trial takes at least one step, and steps are numbered 0, 1, … in order",
    "start": "the first step starts at the scenario's start node with the scenario's battery",
    "chain": "each step starts where, and with the battery, the step before it ended",
    "node": "a step ends at a node of the graph: its target, or its source after a failure",
    "corridor": "a move follows a corridor of the graph",
    "battery": "the battery stays within [0, the profile's capacity]",
    "costs": "predicted and realized costs are non-negative",
    "failure": "a successful step has no failure reason; an unaffordable one fails and empties the battery",
    "recharge": "only a wait puts charge back: otherwise the battery falls by at least the action and the call",
    "count": "the final state counts the steps taken",
    "end": "the trial ends as the step semantics say (memoguard.step.termination), or at the step limit",
    "after-end": "no step follows an empty battery",
    "deterministic": "the same scenario, policy, world and seed give identical records",
}
"""Rule name → what it promises; a `ConformanceError` names one of these."""

POLICIES = ("always_reasoning", "follow_planner")
"""Policies that need no memory bank: one asks the fallback every step, one follows the planner."""


class ConformanceError(MemoGuardError):
    """A world broke the rule `rule` (a key of `RULES`)."""

    def __init__(self, rule: str, detail: str):
        super().__init__(f"world breaks rule {rule!r} ({RULES[rule]}): {detail}")
        self.rule = rule


def _require(ok: bool, rule: str, detail: str) -> None:
    if not ok:
        raise ConformanceError(rule, detail)


def check_world(world: World | str, scenario: Scenario, *, policies: Iterable[str] = POLICIES, seed: int = 123,
                profile: str = "default", config: SimConfig | None = None) -> list[TrialResult]:
    """Run `scenario` in `world` once per policy (twice, for determinism) and check every rule of `RULES`.

    `world` is a World instance, or the name of a registered world, which is then built from its spec
    (with `config` and `profile`) and also checked against it. Policies are named from the registry
    and must need no memory bank. Returns the first trial of each policy; raises `ConformanceError`
    naming the first rule broken. A plug-in's author runs it on a scenario of each map family the
    world supports, e.g. `check_world("my_world", load_scenario("corridor.json"))`.
    """
    config = config or SimConfig()
    if isinstance(world, str):
        spec = world_spec(world)
        world = make_world(world, config, profile_named(profile))
        _require(world.name == spec.name, "spec", f"registered as {spec.name!r}, built as {world.name!r}")
        limit = spec.max_steps or config.max_steps
        _require(world.max_steps == limit, "spec", f"max_steps {world.max_steps}, its spec says {limit}")
    runtime = Runtime(config, profile_named(profile), make_reasoner("planner", config=config))
    results = []
    for policy in policies:
        first = run_episode(world, make_policy(policy, runtime), scenario, seed, profile=profile)
        _check_trial(first, scenario, world, profile_named(profile).battery_capacity)
        again = run_episode(world, make_policy(policy, runtime), scenario, seed, profile=profile)
        _require(trial_json(again) == trial_json(first), "deterministic",
                 f"{policy} on {scenario.id} with seed {seed} gave different records twice")
        results.append(first)
    return results


def _check_trial(result: TrialResult, scenario: Scenario, world: World, capacity: float | None) -> None:
    graph = world.graph()
    _require(result.world == world.name, "named", f"records say {result.world!r}, the world is {world.name!r}")
    _require(bool(result.steps), "steps", "the trial took no step")
    first = result.steps[0].execution
    _require((first.from_node, first.battery_before) == (scenario.start_node, scenario.battery), "start",
             f"started at {first.from_node} with {first.battery_before}, "
             f"the scenario at {scenario.start_node} with {scenario.battery}")
    for i, step in enumerate(result.steps):
        ex, at = step.execution, f"step {i}"
        _require(step.step == i, "steps", f"{at} is numbered {step.step}")
        if i:
            prev = result.steps[i - 1].execution
            _require((ex.from_node, ex.battery_before) == (prev.result_node, prev.battery_after), "chain",
                     f"{at} starts at {ex.from_node} with {ex.battery_before}, "
                     f"step {i - 1} ended at {prev.result_node} with {prev.battery_after}")
        _require(ex.result_node in graph.nodes and ex.result_node in {ex.from_node, ex.to_node}, "node",
                 f"{at} from {ex.from_node} to {ex.to_node} ended at {ex.result_node}")
        _require(ex.result_node == ex.from_node or graph.edge(ex.from_node, ex.result_node) is not None,
                 "corridor", f"{at} moved {ex.from_node} → {ex.result_node} without a corridor")
        _require(0.0 <= ex.battery_after and (capacity is None or ex.battery_after <= capacity), "battery",
                 f"{at} left the battery at {ex.battery_after} (capacity {capacity})")
        _require(ex.predicted_cost >= 0 and ex.realized_cost >= 0, "costs",
                 f"{at} predicted {ex.predicted_cost}, realized {ex.realized_cost}")
        _require(not (ex.success and ex.failure_reason is not None), "failure",
                 f"{at} succeeded with failure reason {ex.failure_reason}")
        if ex.failure_reason is FailureReason.INSUFFICIENT_BATTERY:
            _require(ex.battery_after == 0.0 and not ex.success, "failure",
                     f"{at} was unaffordable but left {ex.battery_after} (success {ex.success})")
        if step.decision.command.action is not Action.WAIT_FOR_RECOVERY and ex.battery_after > 0:
            spent = ex.action_cost + ex.reasoning_cost
            _require(ex.battery_after <= ex.battery_before - spent + 1e-9, "recharge",
                     f"{at} ({step.decision.command.action.value}) went {ex.battery_before} → {ex.battery_after} "
                     f"spending {spent}")
    final = result.final_state
    _require(final.step == len(result.steps), "count", f"final state at step {final.step}, {len(result.steps)} taken")
    ended = termination(final)
    _require(result.termination == (ended or Termination.MAX_STEPS_REACHED), "end",
             f"the trial ended {result.termination.value}, its final state says {ended}")
    _require(ended is not None or len(result.steps) == world.max_steps, "end",
             f"unterminated after {len(result.steps)} of {world.max_steps} steps")
    for step in result.steps[:-1]:
        _require(step.execution.battery_after > 0, "after-end", f"step {step.step + 1} follows an empty battery")
