"""The three execution contracts a retrieved memory must satisfy before it is reused (spec §12.7).

* topology — is the remembered hop still possible here, and does the route ahead look like the
  one the memory was valid on (path-risk similarity)?
* outcome reliability — did missions that took this action usually succeed?
* resource trajectory — after paying for it, is the battery still safely above the floor?

`paper` prices the resource contract like the reference (the memory action type's one-way plan);
the `default` profile prices what will really happen — the remembered hop, the rest of the way and
the way home — and gives a remembered wait its purpose: it is valid only while the mission is not
yet affordable and the charger can still add charge. It also holds the fallback's route: a
remembered hop back across a corridor the fallback drove the other way, this mission phase, fails
topology.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

from memoguard.actions import Action
from memoguard.config import SAFE_WAYPOINT, Profile, SimConfig
from memoguard.graph import TopoGraph
from memoguard.memory import EpisodicMemory, Retrieved
from memoguard.navigation import Navigator
from memoguard.pathrisk import PathRiskProfile, path_risk_profile, profile_similarity
from memoguard.state import Mission, RobotState
from memoguard.vocabulary import Obstacle

TOPOLOGY, OUTCOME, RESOURCE = "topology", "outcome_reliability", "resource_trajectory"
UNDOES_FALLBACK_ROUTE = "undoes_fallback_route"
"""The topology reason of a remembered hop back across a corridor the fallback drove the other way."""
RECHARGE_NEEDED = "recharge_needed"
"""The recharge-purpose contract's pass reason: the remembered wait/retreat still recharges towards the mission."""


@dataclass(frozen=True)
class CheckResult:
    name: str
    score: float
    threshold: float
    passed: bool
    reason: str
    details: dict[str, float | str | None] = field(default_factory=dict)
    margin: float | None = None
    """How far on the passing side of the threshold (negative: how far short); None means
    score − threshold. The recharge-purpose contract passes *below* its threshold and says so here."""

    @property
    def signed_margin(self) -> float:
        return self.score - self.threshold if self.margin is None else self.margin


@dataclass(frozen=True)
class ContractVerdict:
    checks: tuple[CheckResult, ...]

    @property
    def accepted(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.checks if not c.passed)

    def check(self, name: str) -> CheckResult:
        return next(c for c in self.checks if c.name == name)


_NO_HOP = frozenset({Action.INSPECT_TARGET, Action.WAIT_FOR_RECOVERY, Action.ABORT_MISSION})
"""Memory actions whose replay does not take the remembered hop (they stay, or plan their way home)."""


class ContractChecker:
    """Validates memories against the current state, graph and mission."""

    def __init__(self, config: SimConfig, profile: Profile):
        self.config, self.profile = config, profile
        self._profiles: "weakref.WeakKeyDictionary[TopoGraph, dict]" = weakref.WeakKeyDictionary()

    def current_profile(self, graph: TopoGraph, node: str, mission: Mission) -> PathRiskProfile:
        per_graph = self._profiles.setdefault(graph, {})
        key = (node, mission)
        if key not in per_graph:
            per_graph[key] = path_risk_profile(graph, node, mission)
        return per_graph[key]

    def validate(self, candidates: list[Retrieved], state: RobotState, graph: TopoGraph,
                 mission: Mission, navigator: Navigator, held: frozenset[str] = frozenset()) -> ContractVerdict:
        """`held`: the nodes the fallback drove the robot here from, this mission phase."""
        memory = candidates[0].memory
        return ContractVerdict((
            self.undoes_route(memory, held) or self.topology(memory, state, graph, mission),
            self.outcome(candidates),
            self.resource(memory, state, graph, mission, navigator),
        ))

    def undoes_route(self, m: EpisodicMemory, held: frozenset[str]) -> CheckResult | None:
        """The failed topology verdict of a remembered move back to a node in `held`, else None. The
        fallback prices a mission with its own safety factor and may head for another goal than the
        memory did; reusing the memory there would undo a route the fallback chose with the map in
        view, and the two would hand the robot back and forth."""
        if m.to_node not in held or m.action in _NO_HOP:
            return None
        threshold = self.config.guard_topology_threshold
        return CheckResult(TOPOLOGY, 0.0, threshold, False, UNDOES_FALLBACK_ROUTE, {"to_node": m.to_node})

    # --- topology --------------------------------------------------------------------------
    def topology(self, m: EpisodicMemory, state: RobotState, graph: TopoGraph, mission: Mission) -> CheckResult:
        threshold = self.config.guard_topology_threshold

        def verdict(score: float, reason: str, **details) -> CheckResult:
            return CheckResult(TOPOLOGY, score, threshold, score >= threshold, reason, details)

        if mission.map_class and m.intent.map_class and mission.map_class != m.intent.map_class:
            return verdict(0.0, "map_class_mismatch")
        if (m.action is Action.INSPECT_ALTERNATE_VIEWPOINT and not mission.alt_viewpoints
                and not any(n.has_alt_viewpoint for n in graph.nodes.values())):
            return verdict(0.0, "missing_alternate_viewpoint")
        if (m.action not in (Action.INSPECT_TARGET, Action.WAIT_FOR_RECOVERY)
                and m.to_node is not None and m.to_node != state.node):
            edge = graph.edge(state.node, m.to_node)
            if edge is None or edge.obstacle == Obstacle.BLOCKED:
                return verdict(0.0, "blocked_to_node", to_node=m.to_node)
        sim = profile_similarity(self.current_profile(graph, state.node, mission), m.contract, self.config)
        return verdict(sim.score, "path_risk_similarity", outbound=sim.outbound, return_=sim.return_)

    # --- outcome ---------------------------------------------------------------------------
    def outcome(self, candidates: list[Retrieved]) -> CheckResult:
        threshold = self.config.guard_outcome_threshold
        rate = sum(r.memory.outcome.success_rate for r in candidates) / len(candidates)
        return CheckResult(OUTCOME, rate, threshold, rate >= threshold, "success_rate")

    # --- resource --------------------------------------------------------------------------
    def resource(self, m: EpisodicMemory, state: RobotState, graph: TopoGraph, mission: Mission,
                 nav: Navigator) -> CheckResult:
        if self._is_recharge(m, state):
            return self._recharge_contract(m, state, graph, nav)
        if self.profile.guard_round_trip:
            return self._priced(self.round_trip_cost(m, state, graph, mission, nav), state.battery)
        return self._priced(self.one_way_cost(m, state, mission, nav), state.battery)

    def _is_recharge(self, m: EpisodicMemory, state: RobotState) -> bool:
        """Whether `m` is judged by the recharge-purpose contract: a wait, or a retreat before inspecting."""
        p = self.profile
        return p.guard_round_trip and p.wait_contract and (
            m.action is Action.WAIT_FOR_RECOVERY
            or (m.action is Action.RETURN_TO_SAFE_WAYPOINT and not state.target_inspected))

    def _priced(self, cost: float, battery: float) -> CheckResult:
        """The resource verdict of committing to `cost` with `battery` left."""
        threshold = self.config.guard_resource_threshold
        margin = self.margin(battery, cost)
        return CheckResult(RESOURCE, margin, threshold, margin >= threshold, "battery_margin",
                           {"expected_cost": cost, "battery": battery})

    def margin(self, battery: float, cost: float) -> float:
        floor = self.config.safe_floor
        return -math.inf if not math.isfinite(cost) else (battery - cost - floor) / floor

    def one_way_cost(self, m: EpisodicMemory, state: RobotState, mission: Mission, nav: Navigator) -> float:
        """Reference pricing: the memory action type's one-way plan from here (no return leg)."""
        a, g, conf = m.action, nav.graph, state.confidence
        if a is Action.WAIT_FOR_RECOVERY:
            return 0.0
        if a is Action.ABORT_MISSION:
            return nav.nearest_recovery(state.node, conf)[1].expected_cost
        if a is Action.RETURN_TO_SAFE_WAYPOINT:
            return g.plan(state.node, SAFE_WAYPOINT, conf).expected_cost if SAFE_WAYPOINT in g.nodes else math.inf
        if a is Action.FOLLOW_PLANNER:
            return nav.plan_with_inspection(state, mission.target).expected_cost
        if a is Action.INSPECT_ALTERNATE_VIEWPOINT:
            alt = mission.alt_viewpoint
            return nav.plan_with_inspection(state, alt).expected_cost if alt else math.inf
        if a is Action.INSPECT_TARGET:
            return nav.plan_with_inspection(state, state.node).expected_cost
        return math.inf

    def round_trip_cost(self, m: EpisodicMemory, state: RobotState, graph: TopoGraph, mission: Mission,
                        nav: Navigator) -> float:
        """What reusing `m` commits to: its remembered hop, the rest of its goal, and the way home."""
        conf, here = state.confidence, state.node
        if m.action is Action.WAIT_FOR_RECOVERY:
            return 0.0
        if m.action is Action.ABORT_MISSION:
            return nav.nearest_recovery(here, conf)[1].expected_cost
        if m.action is Action.INSPECT_TARGET:
            goal = here if graph.nodes[here].inspectable else None
        elif m.action is Action.FOLLOW_PLANNER:
            goal = mission.target
        elif m.action is Action.INSPECT_ALTERNATE_VIEWPOINT:
            goal = mission.alt_viewpoint
        else:
            goal = SAFE_WAYPOINT if SAFE_WAYPOINT in graph.nodes else None
        if goal is None:
            return math.inf
        hop, start = 0.0, here
        if m.action is not Action.INSPECT_TARGET and m.to_node not in (None, here):
            edge = graph.edge(here, m.to_node)
            if edge is None:
                return math.inf
            hop, start = graph.arc_cost(here, edge, self.config.confidence_level(conf)), m.to_node
        inspect = m.action is not Action.RETURN_TO_SAFE_WAYPOINT
        onward = graph.plan(start, goal, conf, mission.inspect_cost if inspect else None)
        home = nav.nearest_recovery(goal, conf)[1] if inspect else onward
        return hop + onward.expected_cost + (home.expected_cost if inspect else 0.0)

    def mission_cost(self, state: RobotState, mission: Mission, nav: Navigator) -> float:
        """Expected cost to finish from here: inspect (target or alternate) and get home, or just get home."""
        conf = state.confidence
        if state.target_inspected:
            return nav.nearest_recovery(state.node, conf)[1].expected_cost
        best = math.inf
        for goal in filter(None, (mission.target, mission.alt_viewpoint)):
            there = nav.plan_with_inspection(state, goal)
            if there.reachable:
                best = min(best, there.expected_cost + nav.nearest_recovery(goal, conf)[1].expected_cost)
        return best

    def recharge(self, intent, state: RobotState, graph: TopoGraph, nav: Navigator) -> CheckResult:
        """The recharge-purpose contract for any (action, to_node) intent, e.g. a kept fallback decision."""
        return self._recharge_contract(intent, state, graph, nav)

    def _recharge_contract(self, m: EpisodicMemory, state: RobotState, graph: TopoGraph,
                           nav: Navigator) -> CheckResult:
        """A remembered wait, or a retreat to the charger before inspecting, serves one purpose:
        recharging because the mission is not yet affordable. It is valid only while that holds, the
        charger can still add charge, and (for a retreat) the charger is safely reachable."""
        threshold = self.config.guard_resource_threshold
        need = self.mission_cost(state, nav.mission, nav)
        margin = self.margin(state.battery, need)
        details: dict[str, float | str | None] = {"mission_cost": need, "battery": state.battery}

        def verdict(passed: bool, reason: str, cost: float = 0.0) -> CheckResult:
            return CheckResult(RESOURCE, margin, threshold, passed, reason, {"expected_cost": cost, **details},
                               threshold - margin)

        capacity = self.profile.battery_capacity
        if not math.isfinite(need):
            return verdict(False, "mission_unreachable")
        if margin >= threshold:
            return verdict(False, "recharge_unneeded")
        if capacity is not None and state.battery >= capacity:
            return verdict(False, "battery_full")
        if m.action is Action.WAIT_FOR_RECOVERY:
            return verdict(state.node == SAFE_WAYPOINT, RECHARGE_NEEDED if state.node == SAFE_WAYPOINT
                           else "no_charger_here")
        cost = self.round_trip_cost(m, state, graph, nav.mission, nav)
        reachable = self.margin(state.battery, cost) >= threshold
        return verdict(reachable, RECHARGE_NEEDED if reachable else "charger_out_of_safe_reach", cost)
