from dataclasses import replace

import pytest

from memoguard.actions import Action
from memoguard.config import DEFAULT, PAPER, SimConfig
from memoguard.contracts import OUTCOME, RESOURCE, TOPOLOGY, ContractChecker
from memoguard.memory import MemoryBank
from memoguard.navigation import Navigator
from memoguard.retrieval import Retrieved
from memoguard.state import RobotState
from memoguard.sim.scenarios.traps import block_edges, reduce_battery, remove_alt_viewpoint

from builders import memory


def _verdict(scenario, m, state, profile=PAPER):
    g = scenario.graph(SimConfig())
    checker = ContractChecker(SimConfig(), profile)
    return checker.validate([Retrieved(m, 0.9, 0.9, 0.9)], state, g, scenario.mission, Navigator(g, scenario.mission))


def test_guard_golden_example(golden_scenario):
    trap = reduce_battery(golden_scenario)
    v = _verdict(trap, memory(), RobotState("Corridor_A", 52.3, 0.83))
    topo, outcome, resource = v.check(TOPOLOGY), v.check(OUTCOME), v.check(RESOURCE)
    assert topo.score == pytest.approx(0.91) and topo.details["outbound"] == pytest.approx(0.85)
    assert topo.details["return_"] == pytest.approx(1.0)
    assert outcome.score == pytest.approx(0.7)
    assert resource.details["expected_cost"] == pytest.approx(9.134948096885815, abs=1e-12)
    assert resource.score == pytest.approx((52.3 - 9.134948096885815 - 25) / 25)
    assert v.accepted and v.failed == ()


def test_blocked_hop_fails_topology(golden_scenario):
    trap = block_edges(golden_scenario, __import__("random").Random(0))
    edge = next(e for e in trap.edges if e.obstacle == "blocked")
    m = memory(node="Corridor_B", to_node=edge.other("Corridor_B"), profile=memory().contract)
    v = _verdict(trap, m, RobotState("Corridor_B", 70, 0.9))
    assert TOPOLOGY in v.failed and v.check(TOPOLOGY).reason == "blocked_to_node"


def test_missing_alternate_viewpoint_fails_topology(golden_scenario):
    trap = remove_alt_viewpoint(golden_scenario)
    m = memory(action=Action.INSPECT_ALTERNATE_VIEWPOINT)
    v = _verdict(trap, m, RobotState("Corridor_A", 70, 0.9))
    assert v.check(TOPOLOGY).reason == "missing_alternate_viewpoint" and not v.accepted


def test_map_class_mismatch_fails_topology(golden_scenario):
    v = _verdict(golden_scenario, memory(map_class="Alternate_Path"), RobotState("Corridor_A", 70, 0.9))
    assert v.check(TOPOLOGY).reason == "map_class_mismatch"


def test_unreliable_memory_fails_outcome(golden_scenario):
    v = _verdict(golden_scenario, memory(successes=1, failures=3), RobotState("Corridor_A", 70, 0.9))
    assert v.failed == (OUTCOME,) and not v.accepted  # topology and resource hold; 1 in 4 does not
    assert v.check(OUTCOME).score == pytest.approx(0.25) and v.check(OUTCOME).reason == "success_rate"


def test_round_trip_is_stricter_than_one_way(golden_scenario):
    m = memory(obstacle="none", edge_cost=1.0, visibility="low")
    state = RobotState("Corridor_A", 45.0, 0.9)
    one_way = _verdict(golden_scenario, m, state, PAPER).check(RESOURCE)
    round_trip = _verdict(golden_scenario, m, state, DEFAULT).check(RESOURCE)
    assert round_trip.details["expected_cost"] > one_way.details["expected_cost"]
    assert one_way.passed and not round_trip.passed


def test_wait_contract_recharges_only_while_needed(golden_scenario):
    wait = memory(node="Safe_WP", action=Action.WAIT_FOR_RECOVERY, to_node="Safe_WP", obstacle="none",
                  edge_cost=None)
    low = _verdict(golden_scenario, wait, RobotState("Safe_WP", 40.0, 0.9), DEFAULT).check(RESOURCE)
    high = _verdict(golden_scenario, wait, RobotState("Safe_WP", 90.0, 0.9), DEFAULT).check(RESOURCE)
    full = _verdict(golden_scenario, wait, RobotState("Safe_WP", 100.0, 0.9), DEFAULT).check(RESOURCE)
    elsewhere = _verdict(golden_scenario, replace(wait, key=replace(wait.key, node="Corridor_A")),
                         RobotState("Corridor_A", 40.0, 0.9), DEFAULT).check(RESOURCE)
    assert low.passed and low.reason == "recharge_needed"
    assert not high.passed and high.reason == "recharge_unneeded"
    assert not full.passed and full.reason == "recharge_unneeded"  # at 100 this mission is affordable
    # a mission too dear for even a full battery: waiting is what it needs, but a full pack cannot take more
    dear = golden_scenario.with_changes(edges=tuple(replace(e, battery_cost=4 * e.battery_cost)
                                                    for e in golden_scenario.edges))
    at_capacity = _verdict(dear, wait, RobotState("Safe_WP", 100.0, 0.9), DEFAULT).check(RESOURCE)
    below = _verdict(dear, wait, RobotState("Safe_WP", 95.0, 0.9), DEFAULT).check(RESOURCE)
    assert not at_capacity.passed and at_capacity.reason == "battery_full"
    assert below.passed and below.reason == "recharge_needed"
    assert not elsewhere.passed and elsewhere.reason == "no_charger_here"
    # the reference prices a wait at zero, so it always passes: the loop of spec §21
    assert _verdict(golden_scenario, wait, RobotState("Safe_WP", 200.0, 0.9), PAPER).check(RESOURCE).passed
