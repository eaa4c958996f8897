"""MemoGuard+: top-k picks a passing lower-ranked candidate, repair re-routes a blocked hop, learned
failures demote a poisoned memory within a stated bound, and with k = 1 and its extras off it is MemoGuard."""

from dataclasses import replace

import pytest

from memoguard.actions import Action
from memoguard.config import DEFAULT, SimConfig
from memoguard.fallback.planner import PlannerReasoner
from memoguard.learning import ReuseOutcome, apply, is_demoted
from memoguard.memory import MemoryBank, ReuseRecord
from memoguard.pathrisk import path_risk_profile
from memoguard.policies import Runtime, make_policy
from memoguard.retrieval import Retriever
from memoguard.graph import Edge
from memoguard.state import RobotState
from memoguard.sim.scenarios.traps import remove_alt_viewpoint
from memoguard.vocabulary import DecisionSource, Obstacle

from builders import memory

LOOSE = replace(SimConfig(), plus_min_score=0.0)  # the tests pick candidates by contract, not by similarity


def _runtime(memories, config=LOOSE, ledger=None) -> Runtime:
    bank = MemoryBank(memories)
    return Runtime(config, DEFAULT, PlannerReasoner(config), Retriever(bank, config), ledger)


def _contracted(m, scenario, config=LOOSE):
    """`m` with the contract of its node in `scenario` (so the topology contract reads similarity 1)."""
    return replace(m, contract=path_risk_profile(scenario.graph(config), m.key.node, scenario.mission))


def test_top_k_reuses_a_passing_lower_ranked_candidate(golden_scenario):
    trap = remove_alt_viewpoint(golden_scenario)
    state = RobotState("Corridor_A", 80.0, 0.9)
    first = _contracted(memory(action=Action.INSPECT_ALTERNATE_VIEWPOINT, visibility="low", obstacle="none",
                               edge_cost=1.0, battery=(80, 85)), trap)
    second = _contracted(memory(visibility="low", obstacle="none", edge_cost=1.0, battery=(40, 45),
                                scenario="clean_linear_corridor_0_2"), trap)
    runtime = _runtime([second, first])
    g, mission = trap.graph(LOOSE), trap.mission
    guard = make_policy("memo_guard", Runtime(replace(LOOSE, guard_min_score=0.0), DEFAULT, runtime.reasoner,
                                              runtime.retriever)).decide(state, g, mission)
    assert guard.source == DecisionSource.FALLBACK  # the paper's top-1 check rejects the most similar
    d = make_policy("memo_guard_plus", runtime).decide(state, g, mission)
    assert d.source == DecisionSource.MEMORY and d.reused == second and not d.fallback_call
    ex = d.explanation
    assert [c.retrieved.memory for c in ex.candidates] == [first, second]  # retrieval order: first is more similar
    assert ex.chosen == 1 and not ex.candidates[0].verdict.accepted
    assert ex.candidates[0].verdict.check("topology").signed_margin < 0 < ex.candidates[1].rank


def test_repair_reroutes_a_blocked_remembered_hop(golden_scenario):
    # A second way to the target (Corridor_A – Corridor_C), and the remembered hop A → B blocked.
    edges = tuple(replace(e, obstacle=Obstacle.BLOCKED) if {e.a, e.b} == {"Corridor_A", "Corridor_B"} else e
                  for e in golden_scenario.edges) + (Edge("Corridor_A", "Corridor_C", 2.0, Obstacle.NONE),)
    scenario = golden_scenario.with_changes(edges=edges)
    m = _contracted(memory(visibility="low", obstacle="none", edge_cost=1.0, battery=(80, 85)), scenario)
    d = make_policy("memo_guard_plus", _runtime([m])).decide(RobotState("Corridor_A", 80.0, 0.9),
                                                              scenario.graph(LOOSE), scenario.mission)
    assert d.source == DecisionSource.MEMORY and d.command == d.command.__class__(Action.FOLLOW_PLANNER, "Corridor_C")
    chosen = d.explanation.candidates[d.explanation.chosen]
    assert chosen.repaired and chosen.verdict.accepted and d.explanation.reason.startswith("repaired")
    assert d.explanation.candidates[0].verdict.check("topology").reason == "blocked_to_node"


def test_no_repair_when_only_the_remembered_route_exists(golden_scenario):
    edges = tuple(replace(e, obstacle=Obstacle.BLOCKED) if {e.a, e.b} == {"Corridor_A", "Corridor_B"} else e
                  for e in golden_scenario.edges)
    scenario = golden_scenario.with_changes(edges=edges)
    m = _contracted(memory(visibility="low", obstacle="none", edge_cost=1.0, battery=(80, 85)), scenario)
    d = make_policy("memo_guard_plus", _runtime([m])).decide(RobotState("Corridor_A", 80.0, 0.9),
                                                              scenario.graph(LOOSE), scenario.mission)
    assert d.fallback_call and d.explanation.reason == "no candidate passes, none repairable"


def test_poisoned_memory_is_demoted_within_the_stated_bound(golden_scenario):
    """Its bank outcome says it always succeeded; every reuse fails. Bound: `plus_demote_min_failures` reuses."""
    poisoned = _contracted(memory(node="Base", to_node="Hallway", obstacle="none", edge_cost=4.0, battery=(70, 75),
                                  successes=50, failures=0), golden_scenario)
    ledger: dict[str, ReuseRecord] = {}
    runtime = _runtime([poisoned], ledger=ledger)
    state, g = golden_scenario.initial_state(), golden_scenario.graph(LOOSE)
    reuses = 0
    for trial in range(10):
        d = make_policy("memo_guard_plus", runtime).decide(state, g, golden_scenario.mission)
        if d.reused is not None and d.reused.id == poisoned.id:
            reuses += 1
            apply(ledger, [ReuseOutcome(poisoned.id, False, True, -10.0, f"trial {trial}")])
    assert reuses == LOOSE.plus_demote_min_failures == 3
    assert is_demoted(ledger[poisoned.id], LOOSE)


def test_a_memory_that_works_half_the_time_is_never_demoted():
    record = ReuseRecord()
    for i in range(40):
        record = record.add(i % 2 == 0, False, 5.0)
        assert not is_demoted(record, SimConfig())


def test_with_k1_and_extras_off_it_decides_like_memo_guard(generated_scenarios):
    """The additions are the only difference: MemoGuard+ reduced to top-1 is the paper's MemoGuard."""
    from memoguard.sim.worlds.graph_world import GraphWorld
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    from memoguard.sim.worlds.runner import run_episode
    from memoguard.sim.eval.runspec import RunSpec
    from memoguard.sim.scenarios.traps import reduce_battery
    scenarios = [s for group in generated_scenarios.values() for s in group]
    bank = build_bank(scenarios, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False)
    plain = replace(SimConfig(), plus_top_k=1, plus_repair=False, plus_retain_recharge=False)
    runtime = Runtime(plain, DEFAULT, PlannerReasoner(plain), Retriever(bank, plain))
    world = GraphWorld(plain, DEFAULT)
    for s in scenarios[:6]:
        trap = reduce_battery(s)
        a = run_episode(world, make_policy("memo_guard", runtime), trap, 11)
        b = run_episode(world, make_policy("memo_guard_plus", runtime), trap, 11)
        assert [x.decision.command for x in a.steps] == [x.decision.command for x in b.steps]
        assert a.metrics == b.metrics


def test_an_infinite_guard_means_always_reason(golden_scenario):
    m = _contracted(memory(node="Base", to_node="Hallway", obstacle="none", edge_cost=4.0, battery=(70, 75)),
                    golden_scenario)
    runtime = _runtime([m], config=replace(LOOSE, plus_guard_threshold=float("inf")))
    d = make_policy("memo_guard_plus", runtime).decide(golden_scenario.initial_state(),
                                                       golden_scenario.graph(LOOSE), golden_scenario.mission)
    assert d.fallback_call and "guard" in d.explanation.reason
    assert make_policy("memo_guard_plus", _runtime([m])).decide(
        golden_scenario.initial_state(), golden_scenario.graph(LOOSE), golden_scenario.mission).reused == m


@pytest.mark.parametrize("margin_pass", [True, False])
def test_retained_recharge_waits_without_a_call_while_its_contract_holds(golden_scenario, margin_pass):
    """At the charger with the mission unaffordable the fallback says wait once; the next waits are free."""
    runtime = _runtime([memory(node="Hallway")])  # nothing remembered at the charger
    g, mission = golden_scenario.graph(LOOSE), golden_scenario.mission
    policy = make_policy("memo_guard_plus", runtime)
    low = RobotState("Safe_WP", 30.0, 0.9, step=1)
    first = policy.decide(low, g, mission)
    assert first.fallback_call and first.command.action is Action.WAIT_FOR_RECOVERY
    later = RobotState("Safe_WP", 34.0 if margin_pass else 99.0, 0.9, step=2, has_waited=True)
    second = policy.decide(later, g, mission)
    if margin_pass:
        assert second.source == DecisionSource.RETAINED and not second.fallback_call
        assert second.command.action is Action.WAIT_FOR_RECOVERY
    else:  # affordable now: the kept decision is void, the fallback decides
        assert second.source == DecisionSource.FALLBACK and policy.retained is None
