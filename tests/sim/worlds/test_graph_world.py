import pytest

from memoguard.actions import Action, Command
from memoguard.config import DEFAULT, PAPER, SimConfig
from memoguard.fallback import PlannerReasoner
from memoguard.policies import Decision, Runtime, make_policy
from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.worlds.runner import fallback_charge, run_episode


def _episode(scenario, policy, seed=1, profile=PAPER):
    config = SimConfig()
    runtime = Runtime(config, profile, PlannerReasoner(config))
    return run_episode(GraphWorld(config, profile), make_policy(policy, runtime), scenario, seed, profile=profile.name)


def test_always_reasoning_golden_episode(golden_scenario):
    r = _episode(golden_scenario, "always_reasoning")
    path = [(s.execution.from_node, s.execution.result_node) for s in r.steps]
    assert path[:4] == [("Base", "Hallway"), ("Hallway", "Corridor_A"), ("Corridor_A", "Corridor_A"),
                        ("Corridor_A", "Safe_WP")]
    waits = [s.execution for s in r.steps if s.decision.command.action is Action.WAIT_FOR_RECOVERY]
    assert [round(w.battery_before, 2) for w in waits] == [50.4, 54.4, 58.4]
    assert round(waits[-1].battery_after, 2) == 62.4
    assert len(r.steps) == 15 and round(r.metrics.execution_cost, 2) == 43.88
    assert r.metrics.fallback_calls == 12 and r.metrics.mission_success and r.termination == "mission_completed"


def test_oracle_golden_episode(golden_scenario):
    r = _episode(golden_scenario, "oracle")
    assert len(r.steps) == 12 and round(r.metrics.execution_cost, 2) == 28.66
    assert r.metrics.fallback_calls == 0 and r.metrics.mission_success
    assert round(r.final_state.battery, 2) == 30.34 and r.final_state.node == "Safe_WP"
    assert [s.execution.success for s in r.steps][6:8] == [False, False]  # two failed C→B attempts


def _world_at(scenario, profile, node, battery):
    world = GraphWorld(SimConfig(), profile)
    world.reset(scenario, 0)
    from dataclasses import replace
    world.state = replace(world.state, node=node, battery=battery)
    return world


def _do(world, action, to_node, charged=False):
    decision = Decision(Command(action, to_node, charged), "test", "test")
    return world.step(decision.command, fallback_charge(decision, world.config)).execution


def test_paper_battery_is_uncapped_default_caps_at_100(golden_scenario):
    for profile, expected in ((PAPER, 103.0), (DEFAULT, 100.0)):
        w = _world_at(golden_scenario, profile, "Safe_WP", 98.0)
        assert _do(w, Action.WAIT_FOR_RECOVERY, "Safe_WP").battery_after == expected


def test_blocked_edge_always_fails_but_costs(golden_scenario):
    from memoguard.sim.scenarios.traps import block_edges
    import random
    trap = block_edges(golden_scenario, random.Random(0))
    edge = next(e for e in trap.edges if e.obstacle == "blocked")
    w = _world_at(trap, PAPER, "Corridor_B", 60.0)
    ex = _do(w, Action.FOLLOW_PLANNER, edge.other("Corridor_B"))
    assert not ex.success and ex.result_node == "Corridor_B" and ex.action_cost == edge.battery_cost * 1.1


def test_invalid_transition_reason_is_kept_only_by_default(golden_scenario):
    paper = _do(_world_at(golden_scenario, PAPER, "Base", 60.0), Action.FOLLOW_PLANNER, "Corridor_C")
    fixed = _do(_world_at(golden_scenario, DEFAULT, "Base", 60.0), Action.FOLLOW_PLANNER, "Corridor_C")
    assert paper.failure_reason is None and paper.attempted_to_node == "Corridor_C"
    assert fixed.failure_reason == "invalid_transition"
    assert paper.battery_after == 60.0  # Base drains nothing


def test_depletion_ends_at_zero_without_a_draw(golden_scenario):
    w = _world_at(golden_scenario, PAPER, "Hallway", 1.5)
    state = w.rng.getstate()
    ex = _do(w, Action.FOLLOW_PLANNER, "Corridor_A")
    assert ex.battery_after == 0 and ex.failure_reason == "insufficient_battery" and w.rng.getstate() == state


def test_fallback_calls_cost_one_unit(golden_scenario):
    w = _world_at(golden_scenario, PAPER, "Base", 60.0)
    ex = _do(w, Action.WAIT_FOR_RECOVERY, "Base", charged=True)
    assert ex.reasoning_cost == 1.0 and ex.battery_after == 59.0


def test_a_measured_call_cost_is_charged_instead_of_the_flat_unit(golden_scenario):
    from dataclasses import replace as _replace
    from memoguard.sim.worlds.settings import GraphWorldConfig
    measured = _replace(GraphWorldConfig(), reasoning_cost=0.14, charger_reasoning_cost=-0.35)
    results = {}
    for node, battery in (("Hallway", 60.0), ("Safe_WP", 60.0), ("Base", 60.0)):
        w = GraphWorld(SimConfig(), DEFAULT, measured)
        w.reset(golden_scenario, 0)
        from dataclasses import replace
        w.state = replace(w.state, node=node, battery=battery)
        charged = _do(w, Action.FOLLOW_PLANNER, node, charged=True)  # drives nothing: only the call is paid
        w.state = replace(w.state, node=node, battery=battery)
        free = _do(w, Action.FOLLOW_PLANNER, node)
        results[node] = (charged.reasoning_cost, free.battery_after - charged.battery_after, free.reasoning_cost)
    assert results["Hallway"] == (0.14, pytest.approx(0.14), 0.0)
    assert results["Base"] == (0.14, pytest.approx(0.14), 0.0)
    assert results["Safe_WP"] == (-0.35, pytest.approx(-0.35), 0.0)  # the pad charges through the call


def test_a_cheaper_call_leaves_an_always_reasoning_episode_more_battery(golden_scenario):
    from dataclasses import replace
    from memoguard.sim.worlds.settings import GraphWorldConfig
    config = SimConfig()
    runtime = Runtime(config, DEFAULT, PlannerReasoner(config))
    runs = {}
    for cost in (1.0, 0.14):
        world = GraphWorld(config, DEFAULT, replace(GraphWorldConfig(), reasoning_cost=cost))
        runs[cost] = run_episode(world, make_policy("always_reasoning", runtime), golden_scenario, 1, profile="default")
    paid = {c: sum(s.execution.reasoning_cost for s in r.steps) for c, r in runs.items()}
    assert paid[1.0] == runs[1.0].metrics.fallback_calls
    assert paid[0.14] == pytest.approx(0.14 * runs[0.14].metrics.fallback_calls)
    assert all(s.execution.reasoning_cost in (0.0, 0.14) for s in runs[0.14].steps)


def test_a_measured_idle_confidence_change_leaves_standing_steps_alone(golden_scenario):
    from dataclasses import replace
    from types import MappingProxyType
    from memoguard.config import VISIBILITIES
    from memoguard.sim.worlds.settings import GraphWorldConfig
    still = replace(GraphWorldConfig(), idle_confidence_change=MappingProxyType({v: 0.0 for v in VISIBILITIES}))
    for config, idle_expected in ((GraphWorldConfig(), 0.05), (still, 0.0)):  # Base is a high-visibility node
        w = GraphWorld(SimConfig(), DEFAULT, config)
        w.reset(golden_scenario, 0)
        w.state = replace(w.state, node="Base", battery=60.0, confidence=0.7)
        waited = _do(w, Action.WAIT_FOR_RECOVERY, "Base")
        assert waited.confidence_after == pytest.approx(0.7 + idle_expected)
        inspected = _do(w, Action.INSPECT_TARGET, "Base")  # not the target: refused, drives nothing
        assert inspected.confidence_after == pytest.approx(0.7 + 2 * idle_expected)
        moved = _do(w, Action.FOLLOW_PLANNER, "Hallway")  # a crossing attempt: the crossing's change
        assert moved.confidence_after == pytest.approx(inspected.confidence_after + 0.05)


def test_a_measured_crossing_localization_factor_replaces_the_papers(golden_scenario):
    from dataclasses import replace
    from types import MappingProxyType
    from memoguard.sim.worlds.settings import GraphWorldConfig
    measured = replace(GraphWorldConfig(), crossing_localization_success=MappingProxyType(
        {"high": 1.0, "medium": 1.0, "low": 0.7}))
    probability = {}
    for name, config in (("paper", GraphWorldConfig()), ("measured", measured)):
        w = GraphWorld(SimConfig(), DEFAULT, config)
        w.reset(golden_scenario, 0)
        w.state = replace(w.state, node="Base", battery=60.0, confidence=0.7)  # medium
        probability[name] = _do(w, Action.FOLLOW_PLANNER, "Hallway").success_probability
    assert probability == {"paper": 0.85, "measured": 1.0}  # Base is clear, high visibility
    with pytest.raises(ValueError, match="crossing_localization_success.medium"):
        replace(GraphWorldConfig(), crossing_localization_success={"high": 1.0, "medium": 1.5, "low": 0.7})
