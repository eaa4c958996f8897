"""Conformance of every registered world × every map family (as dm_control's suite tests every task).

Each world must: start from the scenario's state, end every step at a node (the target, or the
source after a failure), keep the battery in [0, capacity], count steps, agree with the one step
semantics on termination and depletion, and give identical records for the same seed.
"""

from __future__ import annotations

import random

import pytest

from memoguard.actions import Action
from memoguard.config import SimConfig, profile_named
from memoguard.policies import make_policy
from memoguard.records import trial_json
from memoguard.step import termination
from memoguard.vocabulary import FailureReason, Termination
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.worlds.world import WORLDS, world_spec

POLICIES = ("always_reasoning", "follow_planner")


def _worlds() -> list:
    """Every registered world; a costly one (physics, calibration) is in the slow set."""
    return [pytest.param(name, marks=[pytest.mark.slow] if world_spec(name).costly_setup else [], id=name)
            for name in WORLDS]


@pytest.fixture(scope="module")
def scenarios():
    rng = random.Random(3)
    return {name: generate_family(FAMILIES[name], 2, rng) for name in FAMILIES}


_built: dict[str, object] = {}


def _world(name: str):
    """One world instance per name for the module (the physical one calibrates once)."""
    if name not in _built:
        _built[name] = make_world(RunSpec(world=name))
    return _built[name]


def _check_steps(result, scenario, world) -> None:
    cap = profile_named("default").battery_capacity
    config = SimConfig()
    graph = world.graph()
    assert result.steps, "a trial takes at least one step"
    first = result.steps[0].execution
    assert (first.from_node, first.battery_before) == (scenario.start_node, scenario.battery)
    for i, step in enumerate(result.steps):
        ex = step.execution
        assert step.step == i
        if i:
            prev = result.steps[i - 1].execution
            assert (ex.from_node, ex.battery_before) == (prev.result_node, prev.battery_after)
        assert ex.result_node in graph.nodes
        assert ex.result_node in {ex.from_node, ex.to_node}, "a step ends at a node: its target or its source"
        if ex.result_node != ex.from_node:
            assert graph.edge(ex.from_node, ex.result_node) is not None, "moves follow corridors"
        assert 0.0 <= ex.battery_after <= cap
        assert ex.predicted_cost >= 0 and ex.realized_cost >= 0
        if ex.success:
            assert ex.failure_reason is None
        if ex.failure_reason is FailureReason.INSUFFICIENT_BATTERY:
            assert ex.battery_after == 0.0 and not ex.success
        recharging = step.decision.command.action is Action.WAIT_FOR_RECOVERY
        if not recharging and ex.battery_after > 0:
            # nothing but a wait puts charge back: the battery falls by at least the action and the call
            assert ex.battery_after <= ex.battery_before - ex.action_cost - ex.reasoning_cost + 1e-9
    final = result.final_state
    assert final.step == len(result.steps)
    ended = termination(final)
    assert result.termination == (ended or Termination.MAX_STEPS_REACHED)
    if ended is None:
        assert len(result.steps) == world.max_steps
    for step in result.steps[:-1]:  # the trial did not go on past an end
        assert step.execution.battery_after > 0


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("family", sorted(FAMILIES))
@pytest.mark.parametrize("world_name", _worlds())
def test_world_conforms_and_is_deterministic(world_name, family, policy, scenarios):
    runtime = build_runtime(RunSpec(world=world_name))
    world = _world(world_name)
    scenario = scenarios[family][0]
    first = run_episode(world, make_policy(policy, runtime), scenario, 123, profile="default")
    _check_steps(first, scenario, world)
    assert first.world == world_name
    again = run_episode(world, make_policy(policy, runtime), scenario, 123, profile="default")
    assert trial_json(again) == trial_json(first), "same scenario, policy, world and seed → identical records"


@pytest.mark.parametrize("world_name", _worlds())
def test_registered_world_builds_with_its_spec(world_name):
    spec = world_spec(world_name)
    world = _world(world_name)
    assert world.name == world_name
    assert world.max_steps == (spec.max_steps or SimConfig().max_steps)
    assert (spec.default_config() is None) == (spec.config_type is None or spec.implicit_defaults)
