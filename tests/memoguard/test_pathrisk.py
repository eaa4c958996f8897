from dataclasses import replace

import pytest

from memoguard.config import SimConfig
from memoguard.pathrisk import bfs_path, nearest_recovery_by_hops, path_risk_profile, profile_similarity
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_scenario

import random


@pytest.mark.parametrize("node, out, out_cost, ret, ret_cost", [
    ("Base", (3, 0, 1, 0), 12, (3, 0, 1, 0), 12), ("Corridor_A", (3, 0, 1, 0), 6, (3, 0, 1, 0), 9),
    ("Corridor_B", (2, 0, 1, 0), 5, (3, 0, 1, 0), 9), ("Safe_WP", (3, 0, 1, 0), 9, (3, 0, 1, 0), 9),
    ("Alt_Viewpoint", (1, 0, 0, 0), 0, (3, 0, 1, 0), 9)])
def test_clean_profiles_golden(golden_scenario, node, out, out_cost, ret, ret_cost):
    p = path_risk_profile(golden_scenario.graph(SimConfig()), node, golden_scenario.mission)
    assert (p.outbound_risk, p.outbound_edge_cost, p.return_risk, p.return_edge_cost) == (out, out_cost, ret, ret_cost)


def test_remove_alt_viewpoint_profile_and_similarity(golden_scenario):
    g = golden_scenario.graph(SimConfig())
    clean = path_risk_profile(g, "Corridor_A", golden_scenario.mission)
    trap = path_risk_profile(g, "Corridor_A", replace(golden_scenario.mission, alt_viewpoints=()))
    assert (trap.outbound_risk, trap.outbound_edge_cost, trap.return_risk, trap.return_edge_cost) == (
        (3, 0, 1, 0), 3, (3, 0, 1, 0), 6)
    sim = profile_similarity(trap, clean, SimConfig())
    assert sim.outbound == pytest.approx(0.85) and sim.return_ == pytest.approx(0.90) and sim.score == pytest.approx(0.87)


def _graph(map_class):
    return generate_scenario(FAMILIES[map_class], 0, random.Random(0)).graph(SimConfig())


@pytest.mark.parametrize("start, goal, path", [
    ("Base", "Corridor_G", "Base Hallway Corridor_A Corridor_C Corridor_F Corridor_G"),
    ("Base", "Corridor_H", "Base Hallway Corridor_A Corridor_B Corridor_D Corridor_H"),
    ("Base", "Alt_Viewpoint", "Base Hallway Corridor_A Corridor_C Corridor_F Alt_Viewpoint"),
    ("Corridor_H", "Base", "Corridor_H Corridor_D Corridor_B Corridor_A Hallway Base"),
    ("Corridor_D", "Safe_WP", "Corridor_D Corridor_C Safe_WP")])
def test_alternate_path_bfs_golden(start, goal, path):
    assert bfs_path(_graph("Alternate_Path"), start, goal) == tuple(path.split())


@pytest.mark.parametrize("family, node, recovery", [
    ("Alternate_Path", "Corridor_A", "Base"), ("Long_Return_Cost", "Corridor_A", "Base"),
    ("Long_Return_Cost", "Corridor_B", "Safe_WP"), ("Long_Return_Cost", "Corridor_E", "Safe_WP"),
    ("Linear_Corridor", "Corridor_A", "Safe_WP"), ("Linear_Corridor", "Hallway", "Base"),
    ("Linear_Corridor", "Base", "Base")])
def test_nearest_recovery_golden(family, node, recovery):
    assert nearest_recovery_by_hops(_graph(family), node) == recovery


@pytest.mark.parametrize("seed, ends, out, ret", [
    (0, ("Corridor_B", "Alt_Viewpoint"), (3, 0, 0, 1), (3, 0, 0, 1)),
    (1, ("Corridor_B", "Corridor_C"), (3, 0, 1, 0), (3, 0, 1, 0))])
def test_block_edges_show_up_as_risk(golden_scenario, seed, ends, out, ret):
    """The profile at Corridor_A follows the alternate viewpoint's route (A, B, Alt and back via B, A,
    Safe_WP). Blocking B–Alt turns its partial blockage into a barrier on both legs; blocking the target
    corridor B–C is off that route and leaves the profile as it was (the topology contract's
    blocked_to_node check is what catches a hop into it)."""
    from memoguard.sim.scenarios.traps import block_edges
    blocked = block_edges(golden_scenario, random.Random(seed))
    assert [(e.a, e.b) for e in blocked.edges if e.obstacle == "blocked"] == [ends]
    g = blocked.graph(SimConfig())
    profile = path_risk_profile(g, "Corridor_A", blocked.mission)
    assert (profile.outbound_risk, profile.return_risk) == (out, ret)
    assert (profile.outbound_edge_cost, profile.return_edge_cost) == (6, 9)  # costs are the clean map's
    assert bfs_path(g, "Corridor_B", "Corridor_C") == ("Corridor_B", "Corridor_C")  # BFS ignores obstacles
