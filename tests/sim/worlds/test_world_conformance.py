"""Conformance of every registered world × every map family (as dm_control's suite tests every task), through
the public `check_world` a plug-in world's author runs; and `check_world` rejecting broken toy worlds, each
for the rule it breaks."""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

from memoguard.config import SimConfig, profile_named
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.worlds.conformance import RULES, ConformanceError, check_world
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.worlds.world import WORLDS, WorldSpec, make_world, register_world, world_spec


def _worlds() -> list:
    """Every registered world; a costly one (physics, calibration) is in the slow set."""
    return [pytest.param(name, marks=[pytest.mark.slow] if world_spec(name).costly_setup else [], id=name)
            for name in WORLDS]


@pytest.fixture(scope="module")
def scenarios():
    rng = random.Random(3)
    return {name: generate_family(FAMILIES[name], 2, rng)[0] for name in FAMILIES}


_built: dict[str, object] = {}


def _world(name: str):
    """One world instance per name for the module (the physical one calibrates once)."""
    if name not in _built:
        _built[name] = make_world(name, SimConfig(), profile_named("default"))
    return _built[name]


@pytest.mark.parametrize("family", sorted(FAMILIES))
@pytest.mark.parametrize("world_name", _worlds())
def test_registered_world_conforms_on_every_family(world_name, family, scenarios):
    results = check_world(_world(world_name), scenarios[family])
    assert [r.policy for r in results] == ["always_reasoning", "follow_planner"]
    assert all(r.world == world_name and r.steps for r in results)


@pytest.mark.parametrize("world_name", _worlds())
def test_registered_world_builds_with_its_spec(world_name, scenarios):
    spec = world_spec(world_name)
    assert (spec.default_config() is None) == (spec.config_type is None or spec.implicit_defaults)
    check_world(world_name, scenarios["Linear_Corridor"], policies=("follow_planner",))


class _Broken(GraphWorld):
    """The graph world with one promise broken, chosen by `fault`."""

    fault = ""
    resets = 0

    def reset(self, scenario, seed):
        self.resets += 1  # "deterministic": each trial draws other dice than the seed says
        state = super().reset(scenario, seed + self.resets if self.fault == "deterministic" else seed)
        if self.fault == "start":
            self.state = state = replace(state, battery=state.battery - 1.0)
        return state

    def step(self, command, charge):
        out = super().step(command, charge)
        ex = out.execution
        if self.fault == "battery":
            ex = replace(ex, battery_after=ex.battery_after + 500.0)
        elif self.fault == "node":
            ex = replace(ex, result_node="Nowhere")
        elif self.fault == "recharge" and ex.battery_after > 0:
            ex = replace(ex, battery_after=ex.battery_before)
            self.state = replace(out.state, battery=ex.battery_before)
            return replace(out, state=self.state, execution=ex)
        return replace(out, execution=ex)


@pytest.mark.parametrize("fault", ["start", "node", "battery", "recharge", "deterministic"])
def test_check_world_rejects_a_broken_world_naming_the_rule(fault, scenarios):
    assert fault in RULES
    world = type(f"Broken_{fault}", (_Broken,), {"fault": fault})(SimConfig(), profile_named("default"))
    with pytest.raises(ConformanceError) as err:
        check_world(world, scenarios["Alternate_Path"])
    assert err.value.rule == fault and f"rule {fault!r}" in str(err.value)


def test_check_world_rejects_a_registered_world_that_is_not_what_its_spec_says(scenarios):
    """A spec whose entry point builds a world under another name (here: the graph world's)."""
    spec = register_world(WorldSpec("conformance_probe", "memoguard.sim.worlds.graph_world:GraphWorld"))
    try:
        with pytest.raises(ConformanceError, match="rule 'spec'") as err:
            check_world(spec.name, scenarios["Linear_Corridor"])
        assert err.value.rule == "spec"
    finally:
        WORLDS._entries.pop(spec.name)
