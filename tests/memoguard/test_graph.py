import math

import pytest

from memoguard.config import SimConfig
from memoguard.errors import MemoGuardError
from memoguard.graph import Edge, Node, TopoGraph


def test_planner_golden_values(golden_scenario):
    g = golden_scenario.graph(SimConfig())
    target = g.plan("Base", "Corridor_C", 0.75, 2.0)
    assert target.path == ("Base", "Hallway", "Corridor_A", "Corridor_B", "Corridor_C")
    assert target.expected_cost == 16.19377162629758
    assert target.inspection_cost == 3.044982698961938
    assert target.steps == 5
    alt = g.plan("Base", "Alt_Viewpoint", 0.75, 2.0)
    assert alt.path[-1] == "Alt_Viewpoint" and alt.expected_cost == 23.044982698961938 and alt.steps == 5
    safe = g.plan("Base", "Safe_WP", 0.75, 2.0)
    assert safe.path == ("Base", "Hallway", "Corridor_A", "Safe_WP")
    assert safe.expected_cost == 11.626297577854672 and safe.steps == 3
    home = g.plan("Base", "Base", 0.75, 2.0)
    assert home.path == ("Base",) and home.expected_cost == 0 and home.steps == 0


@pytest.mark.parametrize("vis, obstacle, expected", [
    ("high", "none", 1.17647), ("low", "none", 1.52249), ("low", "partial_blockage", 2.28374),
    ("near_zero", "partial_blockage", 3.25792)])
def test_expected_cost_building_blocks(vis, obstacle, expected):
    g = TopoGraph([Node("u", vis), Node("v", "high")], [Edge("u", "v", 1.0, obstacle)], SimConfig())
    assert g.arc_cost("u", g.edge("u", "v"), "medium") == pytest.approx(expected, abs=1e-5)


def test_inspection_building_block():
    g = TopoGraph([Node("t", "low", has_target=True)], [], SimConfig())
    assert g.inspection_expected_cost("t", 2.0, "medium") == pytest.approx(3.04498, abs=1e-5)


def test_blocked_edges_are_not_planned_through():
    nodes = [Node(n, "high") for n in "abc"]
    g = TopoGraph(nodes, [Edge("a", "b", 1, "blocked"), Edge("b", "c", 1, "none"), Edge("a", "c", 5, "none")], SimConfig())
    assert g.plan("a", "b", 0.9).path == ("a", "c", "b")
    g2 = TopoGraph(nodes[:2], [Edge("a", "b", 1, "blocked")], SimConfig())
    plan = g2.plan("a", "b", 0.9)
    assert not plan.reachable and math.isinf(plan.expected_cost)


def test_confidence_changes_cost_not_route(golden_scenario):
    g = golden_scenario.graph(SimConfig())
    high, low = g.plan("Base", "Corridor_C", 0.95, 2.0), g.plan("Base", "Corridor_C", 0.3, 2.0)
    assert high.path == low.path and low.expected_cost > high.expected_cost


def test_confidence_levels_follow_reference_ranges():
    c = SimConfig()
    assert [c.confidence_level(x) for x in (1.0, 0.85, 0.84, 0.6, 0.59, 0.0)] == [
        "high", "high", "medium", "medium", "low", "low"]
    with pytest.raises(MemoGuardError, match="outside"):
        c.confidence_level(1.2)


@pytest.mark.parametrize("nodes, edges, field", [
    ([Node("a", "foggy")], [], "visibility"),
    ([Node("a", "high")], [Edge("a", "zz", 1, "none")], "unknown node 'zz'"),
    ([Node("a", "high"), Node("b", "high")], [Edge("a", "b", -1, "none")], "battery_cost"),
    ([Node("a", "high"), Node("b", "high")], [Edge("a", "b", 1, "rubble")], "obstacle"),
    ([Node("a", "high"), Node("a", "low")], [], "duplicate"),
])
def test_invalid_graphs_name_the_field(nodes, edges, field):
    with pytest.raises(MemoGuardError, match=field):
        TopoGraph(nodes, edges, SimConfig())
