import pytest

from memoguard.config import SimConfig
from memoguard.actions import Action
from memoguard.fallback import FallbackRequest, PlannerReasoner
from memoguard.navigation import Navigator


def _decide(scenario, include_cost, state=None):
    g = scenario.graph(SimConfig())
    request = FallbackRequest(state or scenario.initial_state(), g, scenario.mission, Navigator(g, scenario.mission),
                              include_reasoning_cost=include_cost)
    return PlannerReasoner(SimConfig()).decide(request)


def test_reasoning_golden_at_base(golden_scenario):
    charged = _decide(golden_scenario, True)
    assert charged.details["candidate"] == "Corridor_C"
    assert charged.details["total_expected_cost"] == pytest.approx(26.851211072664363, abs=1e-12)
    assert charged.details["required_battery"] == pytest.approx(73.27681660899654, abs=1e-12)
    assert charged.decision == "return_to_safe_waypoint"
    assert charged.command.action is Action.RETURN_TO_SAFE_WAYPOINT and charged.command.to_node == "Hallway"


def test_oracle_reasoning_golden_at_base(golden_scenario):
    free = _decide(golden_scenario, False)
    assert free.details["required_battery"] == pytest.approx(65.27681660899654, abs=1e-12)
    assert free.decision == "execute_inspection_plan"
    assert free.command.action is Action.FOLLOW_PLANNER and free.command.to_node == "Hallway"


def test_reports_the_paper_call_cost(golden_scenario):
    r = _decide(golden_scenario, True)
    assert (r.latency_s, r.energy_j) == (0.922, 9.288)
