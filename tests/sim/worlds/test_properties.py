"""Properties over every map family × every policy × both profiles (registries, as dm_control does)."""

import math

import pytest

from memoguard.actions import Action
from memoguard.config import PROFILES, SimConfig
from memoguard.policies import MEMORY_POLICIES, POLICIES, make_policy
from memoguard.records import trial_json
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime


@pytest.fixture(scope="module")
def family_sets():
    import random
    from memoguard.sim.scenarios.generate import generate_family
    rng = random.Random(11)
    out = {}
    for name, fam in FAMILIES.items():
        clean = generate_family(fam, 3, rng)
        out[name] = (clean, make_traps(clean, 5))
    return out


@pytest.fixture(scope="module")
def runtimes(family_sets):
    clean = [s for c, _ in family_sets.values() for s in c]
    out = {}
    for profile in PROFILES:
        spec = RunSpec(profile=profile)
        bank = build_bank(clean, NOMINAL_BANK_POLICIES, 4, 0, spec, progress=False)
        out[profile] = build_runtime(spec, bank)
    return out


def _trials(runtime, scenarios, policy, seeds=(0, 1)):
    for s in scenarios:
        for seed in seeds:
            world = GraphWorld(runtime.config, runtime.profile)
            yield s, run_episode(world, make_policy(policy, runtime), s, trial_seed(seed, s.id, 0),
                                 profile=runtime.profile.name)


@pytest.mark.parametrize("profile", sorted(PROFILES))
@pytest.mark.parametrize("policy", sorted(POLICIES))
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_episode_invariants(family_sets, runtimes, family, policy, profile):
    config = SimConfig()
    clean, traps = family_sets[family]
    for scenario, result in _trials(runtimes[profile], clean[:1] + traps, policy):
        graph = scenario.graph(SimConfig())
        previous = scenario.start_node
        cap = runtimes[profile].profile.battery_capacity
        for step in result.steps:
            e = step.execution
            assert e.from_node == previous, "each step starts where the last one ended"
            assert e.result_node in graph.nodes and e.result_node in (e.from_node, e.to_node)
            assert e.battery_after >= 0 and math.isfinite(e.battery_after)
            assert cap is None or e.battery_after <= cap
            assert 0 <= e.confidence_after <= 1
            previous = e.result_node
        m, final = result.metrics, result.final_state
        assert len(result.steps) <= config.max_steps
        assert m.fallback_calls == sum(s.decision.fallback_call for s in result.steps)
        assert m.execution_cost == pytest.approx(sum(s.execution.battery_cost for s in result.steps))
        assert m.mission_success == (final.target_inspected and final.battery >= 25
                                     and final.node in ("Base", "Safe_WP"))
        assert m.safety_violation == (final.battery < 25) and m.battery_depletion == (final.battery <= 0)
        if policy in MEMORY_POLICIES or policy in ("always_reasoning",):
            charged = [s for s in result.steps if s.decision.fallback_call]
            assert all(s.decision.source == "fallback" for s in charged)


@pytest.mark.parametrize("policy", sorted(POLICIES))
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_same_seed_same_records(family_sets, runtimes, family, policy):
    _, traps = family_sets[family]
    runtime = runtimes["default"]
    first = [trial_json(r) for _, r in _trials(runtime, traps, policy, seeds=(3,))]
    again = [trial_json(r) for _, r in _trials(runtime, traps, policy, seeds=(3,))]
    assert first == again


def test_default_memoguard_never_loops_on_remembered_waits(family_sets):
    """With a bank full of waits (always-reasoning rollouts) the paper profile can loop; default cannot."""
    clean = [s for c, _ in family_sets.values() for s in c]
    spec = RunSpec(profile="default")
    bank = build_bank(clean, ["always_reasoning"], 6, 0, spec, progress=False)
    assert any(m.action is Action.WAIT_FOR_RECOVERY for m in bank), "the premise: remembered waits to loop on"
    runtime = build_runtime(spec, bank)
    for _, traps in family_sets.values():
        for _, result in _trials(runtime, traps, "memo_guard", seeds=range(3)):
            reused_waits = [s for s in result.steps if s.decision.source == "memory"
                            and s.decision.command.action is Action.WAIT_FOR_RECOVERY]
            assert all(s.execution.battery_before < 100 for s in reused_waits)
            assert result.termination != "max_steps_reached"
