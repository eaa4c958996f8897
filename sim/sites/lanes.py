"""The route graph checked against the occupancy grid, and each lane's width from the free space around it.

A waypoint must lie in free space with room to turn in place; a lane is the straight segment between
two waypoints and must stay clear of every obstacle cell by the robot's half width plus the planner's
margin. The lane is as wide as twice the smallest clearance along it (capped, rounded down to the
centimetre): what the building leaves free there. Only a lane wide enough may be given a partial
blockage, since debris must leave a passable gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import Cell, OccupancyGrid
from memoguard.sim.sites.route_graph import RouteGraph, RouteNode

CM = 100
WIDTH_ROUNDING_SLACK = 1e-6
"""2 x 0.30 m is 59.999... cm in floats: a lane at exactly the least clearance keeps its 0.60 m."""


@dataclass(frozen=True)
class Lane:
    a: int
    b: int
    """Route-graph node ids, `a` < `b`."""
    clearance_m: float
    """Smallest free clearance along the straight segment, waypoint to waypoint."""
    width_m: float
    partial_ok: bool
    """Wide and long enough (`SiteConfig.partial_min_width_m`, `partial_min_length_m`) to be given a partial
    blockage."""


def site_lanes(graph: RouteGraph, grid: OccupancyGrid, cfg: SiteConfig = SiteConfig()) -> tuple[Lane, ...]:
    """One lane per corridor of `graph`; a waypoint or lane the grid does not allow fails in one line
    (the first problem, with how many more there are)."""
    problems = [p for node in graph.nodes.values() if (p := _node_problem(node, grid, cfg))]
    lanes = []
    need = cfg.lane_clearance_m
    for a, b in graph.corridors:
        start, end = graph.nodes[a].position, graph.nodes[b].position
        clearance = grid.segment_clearance(start, end)
        if clearance < need:
            problems.append(_blocked(graph.nodes[a], graph.nodes[b], grid, need, cfg))
            continue
        width = min(math.floor(2 * clearance * CM + WIDTH_ROUNDING_SLACK) / CM, cfg.max_lane_width_m)
        debris_fits = width >= cfg.partial_min_width_m and math.dist(start, end) >= cfg.partial_min_length_m
        lanes.append(Lane(a, b, clearance, width, debris_fits))
    if problems:
        more = f" (and {len(problems) - 1} more waypoint or lane problems)" if len(problems) > 1 else ""
        raise MemoGuardError(f"{graph.source}: {problems[0]}{more}")
    return tuple(lanes)


def _label(node: RouteNode) -> str:
    return f"node {node.id}" + (f" ({node.name})" if node.name != f"N{node.id}" else "")


def _node_problem(node: RouteNode, grid: OccupancyGrid, cfg: SiteConfig) -> str | None:
    x, y = node.position
    at = f"{_label(node)} at ({x:.2f}, {y:.2f})"
    cell = grid.cell_of(x, y)
    if cell is None:
        xs, ys = zip(*grid.corners())
        return (f"{at} is outside the map (x {min(xs):.2f} to {max(xs):.2f}, y {min(ys):.2f} to {max(ys):.2f} "
                f"m)")
    if not grid.free[cell]:
        kind = "an occupied" if grid.cells[cell] == Cell.OCCUPIED else "an unknown"
        return f"{at} lies in {kind} cell of the map"
    clearance = float(grid.clearance[cell])
    need = cfg.lane_clearance_m
    if clearance < need:
        return (f"{at} has {clearance:.2f} m clearance, the robot needs {need:g} m to stand there "
                f"(robot_half_width_m + lane_margin_m)")
    return None


def tight_turns(graph: RouteGraph, grid: OccupancyGrid, cfg: SiteConfig) -> list[str]:
    """One warning naming the waypoints where the robot fits but scrapes a wall turning in place."""
    tight = [(node, float(grid.clearance[grid.cell_of(*node.position)])) for node in graph.nodes.values()]
    tight = [(node, c) for node, c in tight if c < cfg.robot_turn_radius_m]
    if not tight:
        return []
    names = ", ".join(f"{_label(node)} ({c:.2f} m)" for node, c in tight)
    return [f"{names}: less clearance than the {cfg.robot_turn_radius_m:g} m the robot sweeps turning in place; "
            f"it will scrape there (move the waypoint to clear it)"]


def _blocked(a: RouteNode, b: RouteNode, grid: OccupancyGrid, need: float, cfg: SiteConfig) -> str:
    """Where along the lane from `a` the clearance first falls short, and how short."""
    length = math.dist(a.position, b.position)
    t = np.linspace(0.0, 1.0, max(1, math.ceil(length / (grid.resolution / 2))) + 1)
    (x0, y0), (x1, y1) = a.position, b.position
    points = [(x0 + s * (x1 - x0), y0 + s * (y1 - y0)) for s in t]
    clear = [grid.clearance_at(x, y) for x, y in points]
    first = next(i for i, c in enumerate(clear) if c < need)
    x, y = points[first]
    return (f"edge {a.id}-{b.id}: the straight lane from {_label(a)} to {_label(b)} is blocked "
            f"{t[first] * length:.2f} m from node {a.id}, at ({x:.2f}, {y:.2f}): {min(clear):.2f} m clear at its narrowest, needs {need:g} m "
            f"(robot_half_width_m {cfg.robot_half_width_m:g} + lane_margin_m {cfg.lane_margin_m:g})")
