"""Small constructors for memories and states used across the memoguard tests."""

from __future__ import annotations

from memoguard.actions import Action
from memoguard.memory import EpisodicMemory, Intent, Outcome, RetrievalKey
from memoguard.pathrisk import PathRiskProfile


def memory(node="Corridor_A", action=Action.FOLLOW_PLANNER, to_node="Corridor_B", visibility="high",
           obstacle="partial_blockage", edge_cost=3.0, level="high", battery=(60, 65), successes=7, failures=3,
           target="Corridor_C", scenario="clean_linear_corridor_0_1", map_class="Linear_Corridor",
           profile=PathRiskProfile((2, 0, 1, 0), (3, 0, 1, 0), 5.0, 9.0)) -> EpisodicMemory:
    return EpisodicMemory(
        intent=Intent(scenario, target, ("Alt_Viewpoint",), 2.0, "Linear_Corridor_0", map_class),
        key=RetrievalKey(node, visibility, obstacle, edge_cost, level, battery[0], battery[1]),
        action=action, to_node=to_node, reasoning=False, contract=profile, outcome=Outcome(successes, failures))
