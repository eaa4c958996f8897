"""Turning plans into one-hop commands (spec §10.2–10.3): the shared vocabulary of every policy.

Every policy and reasoner decides an action *type*; these helpers resolve it to the concrete next
hop with the expected-cost planner, exactly as the reference does.
"""

from __future__ import annotations

from dataclasses import dataclass

from memoguard.actions import Action, Command
from memoguard.config import RECOVERY_NODES, SAFE_WAYPOINT
from memoguard.graph import UNREACHABLE, Plan, TopoGraph
from memoguard.state import Mission, RobotState


@dataclass(frozen=True)
class Navigator:
    """Planner-backed command construction for one (graph, mission)."""

    graph: TopoGraph
    mission: Mission
    hash_order_ties: bool = False
    """Reference oddity: Base/Safe_WP ties are broken by Python set iteration order."""

    def _recovery_order(self) -> tuple[str, ...]:
        present = self.graph.recovery_nodes
        if self.hash_order_ties:
            return tuple(r for r in set(RECOVERY_NODES) if r in present)
        return present

    def nearest_recovery(self, start: str, confidence: float) -> tuple[str, Plan]:
        """Recovery node with the cheapest (expected cost, steps) plan from `start`; Base if none is reachable."""
        best: tuple[str, Plan] | None = None
        for node in self._recovery_order():
            plan = self.graph.plan(start, node, confidence)
            if plan.reachable and (best is None or
                                   (plan.expected_cost, plan.steps) < (best[1].expected_cost, best[1].steps)):
                best = (node, plan)
        if best is None:
            fallback = "Base"
            return fallback, (self.graph.plan(start, fallback, confidence) if fallback in self.graph.nodes
                              else UNREACHABLE)
        return best

    def inspect_here(self, state: RobotState) -> Command:
        return Command(Action.INSPECT_TARGET, state.node)

    def from_plan(self, action: Action, plan: Plan, state: RobotState) -> Command:
        """Convert a plan with an action type into the next command (spec §10.3)."""
        nxt = plan.next_hop(state.node) if plan.reachable else None
        if nxt is None:
            return Command(action, None)
        if nxt == state.node:
            if action is Action.INSPECT_ALTERNATE_VIEWPOINT:
                return self.inspect_here(state)
            if (action is Action.FOLLOW_PLANNER and not state.target_inspected
                    and state.node == self.mission.target):
                return self.inspect_here(state)
            if action is not Action.ABORT_MISSION:
                return Command(Action.WAIT_FOR_RECOVERY, state.node)
        return Command(action, nxt)

    def abort(self, state: RobotState) -> Command:
        _, plan = self.nearest_recovery(state.node, state.confidence)
        return self.from_plan(Action.ABORT_MISSION, plan, state)

    def plan_with_inspection(self, state: RobotState, goal: str) -> Plan:
        return self.graph.plan(state.node, goal, state.confidence, self.mission.inspect_cost)

    def follow_planner(self, state: RobotState) -> Command:
        plan = self.plan_with_inspection(state, self.mission.target)
        if not plan.reachable:
            return self.abort(state)
        return self.from_plan(Action.FOLLOW_PLANNER, plan, state)

    def return_to_safe_waypoint(self, state: RobotState) -> Command:
        if SAFE_WAYPOINT not in self.graph.nodes:
            return self.abort(state)
        plan = self.graph.plan(state.node, SAFE_WAYPOINT, state.confidence)
        if not plan.reachable:
            return self.abort(state)
        return self.from_plan(Action.RETURN_TO_SAFE_WAYPOINT, plan, state)

    def inspect_alternate_viewpoint(self, state: RobotState) -> Command:
        """Head for (and inspect from) the listed alternate viewpoint; the target if none is usable."""
        alt = self.mission.alt_viewpoint
        if alt is not None:
            plan = self.plan_with_inspection(state, alt)
            if plan.reachable:
                return self.from_plan(Action.INSPECT_ALTERNATE_VIEWPOINT, plan, state)
        return self.follow_planner(state)

    def wait(self, state: RobotState) -> Command:
        return Command(Action.WAIT_FOR_RECOVERY, state.node)

    def command_for(self, action: Action, state: RobotState) -> Command:
        """The planner's realisation of a bare action choice (used by the LLM reasoner)."""
        if action is Action.FOLLOW_PLANNER:
            return self.follow_planner(state)
        if action is Action.INSPECT_TARGET:
            return self.inspect_here(state)
        if action is Action.RETURN_TO_SAFE_WAYPOINT:
            return self.return_to_safe_waypoint(state)
        if action is Action.INSPECT_ALTERNATE_VIEWPOINT:
            return self.inspect_alternate_viewpoint(state)
        if action is Action.WAIT_FOR_RECOVERY:
            return self.wait(state)
        return self.abort(state)
