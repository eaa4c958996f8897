"""The paper's stochastic topological executor (spec §8).

A move succeeds with probability vis(source) · obstacle · localisation and costs the edge's battery
cost scaled by source visibility and obstacle; each attempt draws exactly one number from the
episode's `random.Random(seed)`, so trajectories match the reference draw for draw.
"""

from __future__ import annotations

import random
from dataclasses import replace

from memoguard.actions import Action, Command
from memoguard.config import RECOVERY_NODES, SAFE_WAYPOINT, Profile, SimConfig
from memoguard.graph import TopoGraph
from memoguard.policies import Decision
from memoguard.records import Execution
from memoguard.state import Mission, RobotState
from memoguard.sim.scenario import Scenario


class GraphWorld:
    name = "graph"

    def __init__(self, config: SimConfig, profile: Profile):
        self.config, self.profile = config, profile
        self._graph: TopoGraph | None = None
        self._graphs: dict[str, TopoGraph] = {}

    # --- World interface -------------------------------------------------------------------
    def reset(self, scenario: Scenario, seed: int) -> RobotState:
        self.rng = random.Random(seed)
        if scenario.id not in self._graphs:  # graphs are immutable; reuse their plan caches across trials
            self._graphs = {scenario.id: scenario.graph(self.config)}
        self._graph = self._graphs[scenario.id]
        self.mission: Mission = scenario.mission
        self.state = scenario.initial_state()
        self.bonus_node: str | None = None
        self.bonus = 0.0
        return self.state

    def graph(self) -> TopoGraph:
        assert self._graph is not None, "reset() first"
        return self._graph

    def execute(self, decision: Decision) -> Execution:
        command = decision.command
        rc = self.config.reasoning_cost if command.charged else 0.0
        if command.action is Action.WAIT_FOR_RECOVERY:
            ex = self._wait(rc)
        elif command.to_node is None:
            ex = self._blocked(command, rc, reason="no_destination")
        elif command.action is Action.INSPECT_TARGET and command.to_node == self.state.node:
            ex = self._inspect(command, rc)
        elif command.to_node == self.state.node:
            ex = self._arrived(command, rc)
        else:
            ex = self._move(command, rc)
        if ex.result_node != ex.from_node:
            self.bonus_node, self.bonus = None, 0.0
        self.state = RobotState(node=ex.result_node, battery=ex.battery_after, confidence=ex.confidence_after,
                                target_inspected=ex.target_inspected)
        return ex

    # --- shared arithmetic -----------------------------------------------------------------
    def _settle(self, battery: float, node: str, action: Action) -> float:
        c = self.config
        if action is Action.WAIT_FOR_RECOVERY and node == SAFE_WAYPOINT:
            battery += c.recovery_amount
        elif node not in RECOVERY_NODES:
            battery -= c.step_reduction
        battery = max(0.0, battery)
        cap = self.profile.battery_capacity
        return battery if cap is None else min(cap, battery)

    def _drain(self, node: str) -> float:
        return 0.0 if node in RECOVERY_NODES else self.config.step_reduction

    def _confidence_after(self, node: str) -> float:
        change = self.config.confidence_change[self._graph.nodes[node].visibility]
        return min(1.0, max(0.0, self.state.confidence + change))

    def _visibility_factor(self, node: str) -> float:
        base = self.config.visibility_success[self._graph.nodes[node].visibility]
        bonus = self.bonus if self.bonus_node == node else 0.0
        return min(1.0, max(0.0, base + bonus))

    def _record(self, command: Command, *, to_node, result_node, success, action_cost, rc, battery_after,
                inspected=None, probability=None, reason=None, attempted=None) -> Execution:
        s = self.state
        predicted = action_cost + self._drain(result_node)  # the graph model is its own ground truth
        return Execution(
            from_node=s.node, to_node=to_node, result_node=result_node, success=success,
            battery_before=s.battery, action_cost=action_cost, reasoning_cost=rc, battery_after=battery_after,
            confidence_before=s.confidence, confidence_after=self._confidence_after(result_node),
            target_inspected=s.target_inspected if inspected is None else inspected,
            predicted_cost=predicted, realized_cost=predicted, success_probability=probability,
            failure_reason=reason, attempted_to_node=attempted)

    def _depleted(self, command: Command, to_node, action_cost, rc, attempted=None, probability=None) -> Execution:
        return self._record(command, to_node=to_node, result_node=self.state.node, success=False,
                            action_cost=action_cost, rc=rc, battery_after=0.0, probability=probability,
                            reason="insufficient_battery", attempted=attempted)

    # --- step types ------------------------------------------------------------------------
    def _move(self, command: Command, rc: float) -> Execution:
        here, there = self.state.node, command.to_node
        edge = self._graph.edge(here, there)
        if edge is None:
            reason = "invalid_transition" if self.profile.keep_invalid_transition else None
            return self._blocked(command, rc, reason=reason, attempted=there)
        c = self.config
        vis = self._graph.nodes[here].visibility
        cost = edge.battery_cost * c.visibility_cost[vis] * c.obstacle_cost[edge.obstacle]
        if self.state.battery - (cost + rc) <= 0:
            return self._depleted(command, there, cost, rc, probability=0.0)
        p = self._visibility_factor(here) * c.obstacle_success[edge.obstacle] * c.localization_factor(
            self.state.confidence)
        success = self.rng.random() < p
        end = there if success else here
        ex = self._record(command, to_node=there, result_node=end, success=success, action_cost=cost, rc=rc,
                          battery_after=self._settle(self.state.battery - cost - rc, end, command.action),
                          probability=p, reason=None if success else "movement_failed")
        return replace(ex, obstacle=edge.obstacle)

    def _inspect(self, command: Command, rc: float) -> Execution:
        here = self.state.node
        node = self._graph.nodes[here]
        if not node.inspectable:
            return self._blocked(command, rc, reason="nothing_to_inspect")
        c = self.config
        cost = self.mission.inspect_cost * c.visibility_cost[node.visibility]
        if self.state.battery - (cost + rc) <= 0:
            return self._depleted(command, here, cost, rc, probability=0.0)
        p = self._visibility_factor(here) * c.localization_factor(self.state.confidence)
        success = self.rng.random() < p
        return self._record(command, to_node=here, result_node=here, success=success, action_cost=cost, rc=rc,
                            battery_after=self._settle(self.state.battery - cost - rc, here, command.action),
                            inspected=self.state.target_inspected or success, probability=p,
                            reason=None if success else "inspection_failed")

    def _wait(self, rc: float) -> Execution:
        here = self.state.node
        command = Command(Action.WAIT_FOR_RECOVERY, here)
        if self.state.battery - rc <= 0:
            return self._depleted(command, here, 0.0, rc)
        if self.bonus_node != here:
            self.bonus_node, self.bonus = here, 0.0
        self.bonus = min(1.0, self.bonus + self.config.visibility_recovery_amount)
        return self._record(command, to_node=here, result_node=here, success=True, action_cost=0.0, rc=rc,
                            battery_after=self._settle(self.state.battery - rc, here, command.action))

    def _blocked(self, command: Command, rc: float, reason: str | None, attempted: str | None = None) -> Execution:
        if self.state.battery - rc <= 0:
            return self._depleted(command, None, 0.0, rc, attempted=attempted)
        if not self.profile.keep_invalid_transition:
            reason = None  # the reference records blocked steps without a reason
        return self._record(command, to_node=None, result_node=self.state.node, success=False, action_cost=0.0,
                            rc=rc, battery_after=self._settle(self.state.battery - rc, self.state.node,
                                                              command.action),
                            reason=reason, attempted=attempted)

    def _arrived(self, command: Command, rc: float) -> Execution:
        here = self.state.node
        if self.state.battery - rc <= 0:
            return self._depleted(command, here, 0.0, rc)
        return self._record(command, to_node=here, result_node=here, success=True, action_cost=0.0, rc=rc,
                            battery_after=self._settle(self.state.battery - rc, here, command.action))
