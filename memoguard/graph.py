"""The induced topological graph the supervisor reasons on, and its expected-cost planner.

The supervisor never sees physics: a world hands it a `TopoGraph` (nodes with visibility and
inspection flags, undirected edges with a battery cost and an obstacle state). The planner is the
reference's: Dijkstra on (expected cost, hops) where an arc's expected cost is its attempt cost
divided by its success probability (a geometric number of retries).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import TYPE_CHECKING, Iterable, Mapping

from memoguard.config import OBSTACLES, RECOVERY_NODES, VISIBILITIES, SimConfig
from memoguard.errors import MemoGuardError, quoted
from memoguard.vocabulary import ConfidenceLevel

if TYPE_CHECKING:  # networkx (≈ 90 ms of imports) loads only for `nx` and `is_connected`, not per graph
    import networkx as nx


@dataclass(frozen=True)
class Node:
    id: str
    visibility: str
    """A `Visibility` value."""
    has_alt_viewpoint: bool = False
    has_target: bool = False
    position: tuple[float, float] | None = None
    """Metres in the map frame, when the world knows it (physical world); only for display."""

    @property
    def inspectable(self) -> bool:
        return self.has_target or self.has_alt_viewpoint


@dataclass(frozen=True)
class Edge:
    a: str
    b: str
    battery_cost: float
    obstacle: str
    """An `Obstacle` value."""

    @property
    def key(self) -> frozenset[str]:
        return frozenset((self.a, self.b))

    def other(self, node: str) -> str:
        return self.b if node == self.a else self.a


@dataclass(frozen=True)
class Plan:
    path: tuple[str, ...]
    expected_cost: float
    steps: float
    """Hop count, +1 when an inspection is appended; inf when unreachable."""
    inspection_cost: float = 0.0

    @property
    def reachable(self) -> bool:
        return bool(self.path)

    def next_hop(self, current: str) -> str | None:
        """The node after `current` on the path; `current` itself at the end; None if off the path."""
        if current not in self.path:
            return None
        i = self.path.index(current)
        return current if i == len(self.path) - 1 else self.path[i + 1]


UNREACHABLE = Plan(path=(), expected_cost=math.inf, steps=math.inf)


class TopoGraph:
    """Immutable topological map with cached plans (plans depend on confidence only via its level)."""

    def __init__(self, nodes: Iterable[Node], edges: Iterable[Edge], config: SimConfig):
        self.config = config
        self.nodes: dict[str, Node] = {}
        for node in nodes:
            if node.id in self.nodes:
                raise MemoGuardError(f"map_configuration.nodes: duplicate node id {quoted(node.id)}")
            if node.visibility not in VISIBILITIES:
                raise MemoGuardError(
                    f"map_configuration.nodes[{quoted(node.id)}].visibility: {quoted(node.visibility)} is not one of "
                    f"{', '.join(VISIBILITIES)}")
            self.nodes[node.id] = node
        self.edges: tuple[Edge, ...] = tuple(edges)
        self._edge_by_pair: dict[frozenset[str], Edge] = {}
        for i, edge in enumerate(self.edges):
            for end in (edge.a, edge.b):
                if end not in self.nodes:
                    raise MemoGuardError(f"map_configuration.edges[{i}].nodes: unknown node {quoted(end)}")
            if edge.obstacle not in OBSTACLES:
                raise MemoGuardError(
                    f"map_configuration.edges[{i}].obstacle: {quoted(edge.obstacle)} is not one of {', '.join(OBSTACLES)}")
            if not (math.isfinite(edge.battery_cost) and edge.battery_cost >= 0):
                raise MemoGuardError(f"map_configuration.edges[{i}].battery_cost: {quoted(edge.battery_cost)} must be >= 0")
            self._edge_by_pair[edge.key] = edge  # a later duplicate overwrites an earlier one
        adjacent: dict[str, set[str]] = {n: set() for n in self.nodes}
        for u, v in (sorted(k) for k in self._edge_by_pair):
            adjacent[u].add(v)
            adjacent[v].add(u)
        self._sorted_neighbors = {n: tuple(sorted(adjacent[n])) for n in self.nodes}
        self._plans: dict[tuple, Plan] = {}
        self._arcs: dict[str, dict[str, list[tuple[str, float]]]] = {}
        self.recovery_nodes: tuple[str, ...] = tuple(r for r in RECOVERY_NODES if r in self.nodes)

    # --- structure -------------------------------------------------------------------------
    @cached_property
    def nx(self) -> "nx.Graph":
        """The graph as a networkx `Graph` (nodes in node order), built on first use."""
        import networkx as nx
        g = nx.Graph()
        g.add_nodes_from(self.nodes)
        g.add_edges_from((tuple(sorted(k)) for k in self._edge_by_pair))
        return g

    def edge(self, u: str, v: str) -> Edge | None:
        return self._edge_by_pair.get(frozenset((u, v)))

    def neighbors(self, node: str) -> tuple[str, ...]:
        """Neighbours in alphabetical order (the reference BFS order)."""
        return self._sorted_neighbors.get(node, ())

    def is_connected(self) -> bool:
        import networkx as nx
        return nx.is_connected(self.nx) if self.nodes else False

    def with_edge_costs(self, costs: Mapping[frozenset[str], float]) -> "TopoGraph":
        """A copy whose edge battery costs are replaced (e.g. by physically calibrated predictions)."""
        edges = [replace(e, battery_cost=costs.get(e.key, e.battery_cost)) for e in self.edges]
        return TopoGraph(self.nodes.values(), edges, self.config)

    # --- expected-cost planner -------------------------------------------------------------
    def arc_cost(self, u: str, edge: Edge, level: ConfidenceLevel) -> float:
        """Expected battery cost of crossing `edge` from `u` (inf when it cannot succeed)."""
        c = self.config
        vis = self.nodes[u].visibility
        p = c.visibility_success[vis] * c.obstacle_success[edge.obstacle] * c.localization_success[level]
        if p <= 0:
            return math.inf
        return c.edge_cost(edge.battery_cost, vis, edge.obstacle) / p

    def inspection_expected_cost(self, node: str, inspect_cost: float, level: ConfidenceLevel) -> float:
        c = self.config
        vis = self.nodes[node].visibility
        p = c.visibility_success[vis] * c.localization_success[level]
        return math.inf if p <= 0 else c.inspection_cost(inspect_cost, vis) / p

    def _arcs_for(self, level: str) -> dict[str, list[tuple[str, float]]]:
        arcs = self._arcs.get(level)
        if arcs is None:
            arcs = {n: [] for n in self.nodes}
            for edge in self._edge_by_pair.values():
                for u in (edge.a, edge.b):
                    w = self.arc_cost(u, edge, level)
                    if math.isfinite(w):
                        arcs[u].append((edge.other(u), w))
            self._arcs[level] = arcs
        return arcs

    def plan(self, start: str, goal: str, confidence: float, inspect_cost: float | None = None) -> Plan:
        """Cheapest expected-cost route; with `inspect_cost`, an inspection at a flagged goal is appended."""
        for role, node in (("start", start), ("goal", goal)):
            if node not in self.nodes:
                raise MemoGuardError(f"planner {role}: unknown node {node!r}")
        level = self.config.confidence_level(confidence)
        key = (start, goal, level, inspect_cost)
        cached = self._plans.get(key)
        if cached is None:
            cached = self._plans[key] = self._search(start, goal, level, inspect_cost)
        return cached

    def _search(self, start: str, goal: str, level: str, inspect_cost: float | None) -> Plan:
        route = self._dijkstra(start, goal, level)
        if not route.reachable or inspect_cost is None or not self.nodes[goal].inspectable:
            return route
        extra = self.inspection_expected_cost(goal, inspect_cost, level)
        if not math.isfinite(extra):
            return UNREACHABLE
        return Plan(route.path, route.expected_cost + extra, route.steps + 1, inspection_cost=extra)

    def _dijkstra(self, start: str, goal: str, level: str) -> Plan:
        # Entries (cost, hops, node, path): ties resolve by node id, then path, as in the reference.
        if start == goal:
            return Plan((start,), 0.0, 0)
        arcs = self._arcs_for(level)
        best = {start: (0.0, 0)}
        heap = [(0.0, 0, start, [start])]
        while heap:
            cost, hops, node, path = heapq.heappop(heap)
            if (cost, hops) > best.get(node, (math.inf, math.inf)):
                continue
            if node == goal:
                return Plan(tuple(path), cost, hops)
            for nxt, w in arcs[node]:
                key = (cost + w, hops + 1)
                if key < best.get(nxt, (math.inf, math.inf)):
                    best[nxt] = key
                    heapq.heappush(heap, (key[0], key[1], nxt, path + [nxt]))
        return UNREACHABLE
