"""The paper's stochastic topological executor (spec §8).

A move succeeds with probability vis(source) · obstacle · localisation and costs the edge's battery
cost scaled by source visibility and obstacle — the world's transition model, `GraphWorldConfig`
(the paper's `SimConfig` numbers unless a `--world-config` table or a measured graph-parameters file
sets others; the supervisor keeps believing `SimConfig`, the localisation factor is always its); each attempt draws exactly one number from the
episode's `random.Random(seed)`, so trajectories match the reference draw for draw. An attempt the
battery cannot pay for is not made (no draw); `memoguard.step` books it as a depletion. A fallback call
draws `GraphWorldConfig.call_cost` units (the paper's flat `SimConfig.reasoning_cost` by default).
"""

from __future__ import annotations

import random

from memoguard.actions import Command
from memoguard.config import SAFE_WAYPOINT, Profile, SimConfig
from memoguard.graph import TopoGraph
from memoguard.state import Mission, RobotState
from memoguard.step import Effect, FallbackCharge, StepKind, StepOutcome, affordable, classify, conclude
from memoguard.vocabulary import FailureReason
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.worlds.settings import GraphWorldConfig


class GraphWorld:
    name = "graph"

    def __init__(self, config: SimConfig, profile: Profile, world_config: GraphWorldConfig | None = None,
                 max_steps: int | None = None):
        self.config, self.profile = config, profile
        self.transitions = GraphWorldConfig.from_sim_config(config) if world_config is None else world_config
        """The world's dynamics; `config` stays what the supervisor believes (and the localisation factor)."""
        self.max_steps = config.max_steps if max_steps is None else max_steps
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

    def step(self, command: Command, charge: FallbackCharge | None) -> StepOutcome:
        rc = self.transitions.call_cost(self.state.node) if charge is not None else 0.0
        here = self.state.node
        kind = classify(command, here, self._graph)
        self._drives = kind is StepKind.MOVE
        if kind is StepKind.WAIT:
            effect = self._wait(rc)
        elif kind is StepKind.INSPECT:
            effect = self._inspect(rc)
        elif kind is StepKind.MOVE:
            effect = self._move(command.to_node, rc)
        else:
            effect = self._stay(rc, kind, command)
        if effect.result_node != here:
            self.bonus_node, self.bonus = None, 0.0
        outcome = conclude(self.state, command, kind, effect, self._graph, self.mission, self.config, self.profile,
                           self.max_steps)
        self.state = outcome.state
        return outcome

    # --- what happens ----------------------------------------------------------------------
    def _confidence_after(self, node: str) -> float:
        change = self.transitions.confidence_change_after(self._graph.nodes[node].visibility, self._drives)
        return min(1.0, max(0.0, self.state.confidence + change))

    def _visibility_factor(self, node: str, table) -> float:
        """`table`'s factor at `node`'s visibility, raised by a wait's bonus there."""
        base = table[self._graph.nodes[node].visibility]
        bonus = self.bonus if self.bonus_node == node else 0.0
        return min(1.0, max(0.0, base + bonus))

    def _effect(self, result_node: str, success: bool, **what) -> Effect:
        return Effect(result_node=result_node, success=success, confidence_after=self._confidence_after(result_node),
                      **what)

    def _move(self, there: str, rc: float) -> Effect:
        here = self.state.node
        edge = self._graph.edge(here, there)
        t, visibility = self.transitions, self._graph.nodes[here].visibility
        # the paper's formula and order of operations (SimConfig.edge_cost), so its floats are kept exactly
        cost = edge.battery_cost * t.visibility_cost[visibility] * t.obstacle_cost[edge.obstacle][visibility]
        if not affordable(self.state.battery, cost, rc):  # not attempted: no draw, no corridor met
            return self._effect(here, False, action_cost=cost, reasoning_cost=rc, to_node=there,
                                success_probability=0.0)
        p = min(1.0, self._visibility_factor(here, t.visibility_success) * t.obstacle_success[edge.obstacle][visibility]
                * t.crossing_localization(self.config, self.state.confidence))
        success = self.rng.random() < p
        return self._effect(there if success else here, success, action_cost=cost, reasoning_cost=rc, to_node=there,
                            success_probability=p, failure_reason=None if success else FailureReason.MOVEMENT_FAILED,
                            obstacle=edge.obstacle)

    def _inspect(self, rc: float) -> Effect:
        here = self.state.node
        t = self.transitions
        cost = self.mission.inspect_cost * t.inspection_cost[self._graph.nodes[here].visibility]
        if not affordable(self.state.battery, cost, rc):
            return self._effect(here, False, action_cost=cost, reasoning_cost=rc, to_node=here,
                                success_probability=0.0)
        p = self._visibility_factor(here, t.inspection_success) * self.config.localization_factor(self.state.confidence)
        success = self.rng.random() < p
        return self._effect(here, success, action_cost=cost, reasoning_cost=rc, to_node=here, inspected=success,
                            success_probability=p, failure_reason=None if success else FailureReason.INSPECTION_FAILED)

    def _wait(self, rc: float) -> Effect:
        here = self.state.node
        if affordable(self.state.battery, 0.0, rc):  # a wait the battery cannot pay for earns nothing
            if self.bonus_node != here:
                self.bonus_node, self.bonus = here, 0.0
            self.bonus = min(1.0, self.bonus + self.config.visibility_recovery_amount)
        recharge = self.config.recovery_amount if here == SAFE_WAYPOINT else 0.0
        return self._effect(here, True, recharge=recharge, reasoning_cost=rc, to_node=here)

    def _stay(self, rc: float, kind: StepKind, command: Command) -> Effect:
        """Nothing to execute: already there, or a command no world can carry out (its reason)."""
        refused = kind.refused
        return self._effect(self.state.node, refused is None, reasoning_cost=rc,
                            to_node=self.state.node if refused is None else None, failure_reason=refused,
                            attempted_to_node=command.to_node if kind is StepKind.INVALID_TRANSITION else None)
