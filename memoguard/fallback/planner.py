"""The reference's deterministic fallback heuristic (spec §11), standing in for the local LLM.

It compares inspecting the target with inspecting the alternate viewpoint (each priced as the
expected cost there plus the way back to the nearest recovery node), then checks the battery
against 1.5x that cost + its own future calls + the safe floor: enough → go; not enough → recharge
at Safe_WP (or go anyway once it has already waited, to avoid ping-pong).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from memoguard.actions import Action
from memoguard.config import SAFE_WAYPOINT, SimConfig
from memoguard.fallback.base import FallbackRequest, FallbackResult
from memoguard.graph import Plan


@dataclass(frozen=True)
class InspectionOption:
    node: str
    action: Action
    inspection_plan: Plan
    total_expected_cost: float
    total_steps: float
    total_reasoning_cost: float

    @property
    def score(self) -> float:
        return self.total_expected_cost + self.total_reasoning_cost


def best_inspection_option(request: FallbackRequest, config: SimConfig) -> InspectionOption | None:
    """Cheapest round trip (inspect, then reach a recovery node); the target wins exact ties."""
    state, mission, nav = request.state, request.mission, request.navigator
    candidates = [(mission.target, Action.FOLLOW_PLANNER)]
    if mission.alt_viewpoint is not None:
        candidates.append((mission.alt_viewpoint, Action.INSPECT_ALTERNATE_VIEWPOINT))
    best: InspectionOption | None = None
    for node, action in candidates:
        inspection = nav.plan_with_inspection(state, node)
        if not inspection.reachable:
            continue
        _, back = nav.nearest_recovery(node, state.confidence)
        if not back.reachable:
            continue
        steps = inspection.steps + back.steps
        option = InspectionOption(
            node=node, action=action, inspection_plan=inspection,
            total_expected_cost=inspection.expected_cost + back.expected_cost, total_steps=steps,
            total_reasoning_cost=steps * config.reasoning_cost if request.include_reasoning_cost else 0.0)
        if best is None or option.score < best.score:
            best = option
    return best


def required_battery(option: InspectionOption, config: SimConfig) -> float:
    if not math.isfinite(option.total_expected_cost):
        return config.required_battery_cap
    return min(config.reasoning_margin_factor * option.total_expected_cost + option.total_reasoning_cost
               + config.safe_floor, config.required_battery_cap)


class PlannerReasoner:
    """Default fallback; costs one paper LLM call (latency and energy) so worlds can charge it."""

    name = "planner"

    def __init__(self, config: SimConfig):
        self.config = config

    def decide(self, request: FallbackRequest) -> FallbackResult:
        state, nav, c = request.state, request.navigator, self.config

        def result(command, decision: str, **details) -> FallbackResult:
            return FallbackResult(command, self.name, decision, c.llm_call_latency_s, c.llm_call_energy_j,
                                  details=details)

        if state.target_inspected:
            return result(nav.abort(state), "abort")
        option = best_inspection_option(request, c)
        if option is None:
            return result(nav.abort(state), "abort")
        need = required_battery(option, c)
        details = {"candidate": option.node, "total_expected_cost": option.total_expected_cost,
                   "required_battery": need}
        if state.battery < need:
            if state.node == SAFE_WAYPOINT:
                return result(nav.wait(state), "wait_for_recovery", **details)
            if not state.has_waited:
                return result(nav.return_to_safe_waypoint(state), "return_to_safe_waypoint", **details)
        return result(nav.from_plan(option.action, option.inspection_plan, state),
                      "execute_inspection_plan", **details)
