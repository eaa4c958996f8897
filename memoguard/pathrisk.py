"""Path-risk profiles and their similarity: the topology contract's view of a situation (spec §13).

A profile summarises, from a node, the outbound route to the inspection point and the return route
to the nearest recovery node: how many low / near-zero visibility nodes, partially blocked and
blocked edges they cross, and their edge cost. Routes are plain BFS paths over *all* edges (blocked
ones included), so a blocked corridor shows up as risk instead of silently disappearing.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from memoguard.config import SimConfig
from memoguard.graph import TopoGraph
from memoguard.state import Mission
from memoguard.vocabulary import Obstacle, Visibility

Risk = tuple[int, int, int, int]  # (low-visibility nodes, near-zero nodes, partial edges, blocked edges)


@dataclass(frozen=True)
class PathRiskProfile:
    outbound_risk: Risk
    return_risk: Risk
    outbound_edge_cost: float
    return_edge_cost: float


def bfs_path(graph: TopoGraph, start: str, goal: str) -> tuple[str, ...]:
    """First BFS path with alphabetical neighbour order; () when unknown or unreachable."""
    if start not in graph.nodes or goal not in graph.nodes:
        return ()
    if start == goal:
        return (start,)
    parent: dict[str, str] = {start: start}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        for nxt in graph.neighbors(node):
            if nxt in parent:
                continue
            parent[nxt] = node
            if nxt == goal:
                path = [goal]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return tuple(reversed(path))
            queue.append(nxt)
    return ()


def nearest_recovery_by_hops(graph: TopoGraph, start: str) -> str | None:
    """Recovery node with the fewest hops from `start`, ties by name (Base before Safe_WP)."""
    best: tuple[int, str] | None = None
    for r in sorted(graph.recovery_nodes):
        path = bfs_path(graph, start, r)
        if path and (best is None or len(path) < best[0]):
            best = (len(path), r)
    return best[1] if best else None


def _risk(graph: TopoGraph, path: tuple[str, ...]) -> tuple[Risk, float]:
    vis = [graph.nodes[n].visibility for n in path]
    low, near_zero, partial, blocked, cost = vis.count(Visibility.LOW), vis.count(Visibility.NEAR_ZERO), 0, 0, 0.0
    for u, v in zip(path, path[1:]):
        edge = graph.edge(u, v)
        if edge is None:
            continue
        partial += edge.obstacle == Obstacle.PARTIAL
        blocked += edge.obstacle == Obstacle.BLOCKED
        cost += edge.battery_cost
    return (low, near_zero, partial, blocked), cost


def path_risk_profile(graph: TopoGraph, node: str, mission: Mission) -> PathRiskProfile:
    """Profile of standing at `node` with this mission (the alternate viewpoint, when listed, is the goal)."""
    inspection = mission.alt_viewpoint or mission.target
    recovery = nearest_recovery_by_hops(graph, node)
    outbound = bfs_path(graph, node, inspection) if inspection else ()
    back_from = inspection if inspection else node
    ret = bfs_path(graph, back_from, recovery) if recovery else ()
    out_risk, out_cost = _risk(graph, outbound)
    ret_risk, ret_cost = _risk(graph, ret)
    return PathRiskProfile(out_risk, ret_risk, out_cost, ret_cost)


def _risk_similarity(a: Risk, b: Risk) -> float:
    diff = sum(abs(x - y) for x, y in zip(a, b))
    return min(1.0, max(0.0, 1.0 - diff / max(sum(a) + sum(b), 1)))


def _cost_similarity(x: float, y: float) -> float:
    return min(1.0, max(0.0, 1.0 - abs(x - y) / max(x, y, 1)))


@dataclass(frozen=True)
class PathRiskSimilarity:
    outbound: float
    return_: float
    score: float


def profile_similarity(current: PathRiskProfile, remembered: PathRiskProfile,
                       config: SimConfig) -> PathRiskSimilarity:
    c = config

    def segment(a: Risk, b: Risk, x: float, y: float) -> float:
        return c.segment_risk_weight * _risk_similarity(a, b) + c.segment_cost_weight * _cost_similarity(x, y)

    out = segment(current.outbound_risk, remembered.outbound_risk,
                  current.outbound_edge_cost, remembered.outbound_edge_cost)
    ret = segment(current.return_risk, remembered.return_risk,
                  current.return_edge_cost, remembered.return_edge_cost)
    return PathRiskSimilarity(out, ret, c.path_outbound_weight * out + c.path_return_weight * ret)
