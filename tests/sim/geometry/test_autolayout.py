"""Automatic layouts: checked geometrically (not through the module's own clearance code) on random planar
topologies, the paper families, non-planar graphs and given positions."""

from __future__ import annotations

import math
import random

import networkx as nx
import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.autolayout import LayoutConfig, beacon_counts, generate_layout
from memoguard.sim.geometry.layout import Layout
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.physics.settings import PhysicsConfig
from memoguard.sim.physics.sensing_config import LocalizationConfig
from memoguard.vocabulary import Visibility

CFG = LayoutConfig()
KINDS = ("tree", "cycle", "ladder", "grid", "comb", "wheel")


def topology(seed: int) -> nx.Graph:
    """A connected planar graph of 5–40 nodes, max degree ≤ 6, of one of the six kinds (by seed)."""
    rng = random.Random(seed)
    kind = KINDS[seed % len(KINDS)]
    if kind == "tree":
        g = nx.Graph()
        for i in range(1, rng.randint(5, 40)):
            g.add_edge(i, rng.choice([j for j in range(i) if g.degree(j) < 6] if i > 1 else [0]))
    elif kind == "cycle":
        g = nx.cycle_graph(rng.randint(5, 40))
    elif kind == "ladder":
        g = nx.ladder_graph(rng.randint(3, 20))
    elif kind == "grid":
        g = nx.grid_2d_graph(rng.randint(2, 6), rng.randint(3, 6))
    elif kind == "comb":
        spine = rng.randint(3, 20)
        g = nx.path_graph(spine)
        g.add_edges_from((i, spine + i) for i in range(spine) if rng.random() < 0.8)
    else:
        g = nx.wheel_graph(rng.randint(5, 7))
    g = nx.relabel_nodes(g, {n: f"N{k}" for k, n in enumerate(sorted(g.nodes, key=str))})
    if seed % 4 == 0 and g.number_of_nodes() < 40:  # an extra leaf keeps kinds from being too regular
        g.add_edge(rng.choice(sorted(n for n, d in g.degree if d < 6)), f"N{g.number_of_nodes()}")
    assert nx.is_connected(g) and nx.check_planarity(g)[0] and 5 <= g.number_of_nodes() <= 40
    return g


def _rect(c, t: float) -> np.ndarray:
    """Corridor proper with its walls as a rectangle's four corners (between the two rooms)."""
    p0, p1 = np.array(c.start), np.array(c.end)
    e = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array((-e[1], e[0])) * (c.width_m / 2 + t)
    return np.array((p0 + n, p1 + n, p1 - n, p0 - n))


def _separated(p: np.ndarray, q: np.ndarray) -> bool:
    """Separating-axis theorem for two convex polygons."""
    for poly in (p, q):
        for i in range(len(poly)):
            edge = poly[(i + 1) % len(poly)] - poly[i]
            axis = np.array((-edge[1], edge[0]))
            a, b = p @ axis, q @ axis
            if a.max() <= b.min() or b.max() <= a.min():
                return True
    return False


def _disc_hits_rect(centre: np.ndarray, radius: float, rect: np.ndarray) -> bool:
    local = rect - centre
    turns = [float(np.linalg.det(np.stack((local[(i + 1) % 4] - local[i], -local[i])))) for i in range(4)]
    inside = all(x <= 0 for x in turns) or all(x >= 0 for x in turns)
    if inside:
        return True
    for i in range(4):
        a, b = local[i], local[(i + 1) % 4]
        t = np.clip(-a @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        if np.linalg.norm(a + t * (b - a)) < radius:
            return True
    return False


def assert_valid(layout: Layout, g: nx.Graph) -> None:
    t = CFG.wall_thickness_m
    assert set(layout.positions) == set(g.nodes)
    assert {c.key for c in layout.corridors} == {frozenset(e) for e in g.edges}
    rooms = {n: (np.array(p), layout.room_radius_m[n] + t) for n, p in layout.positions.items()}
    names = sorted(rooms)
    for i, u in enumerate(names):
        for v in names[i + 1:]:
            assert np.linalg.norm(rooms[u][0] - rooms[v][0]) > rooms[u][1] + rooms[v][1], f"rooms {u}, {v} overlap"
    rects = {c.key: _rect(c, t) for c in layout.corridors}
    for c in layout.corridors:
        assert layout.terrain_length_m(c) >= CFG.min_corridor_m - 1e-9
        for n, (centre, radius) in rooms.items():
            if n not in c.key:
                assert not _disc_hits_rect(centre, radius, rects[c.key]), f"{c.a}-{c.b} passes through {n}"
    for i, c in enumerate(layout.corridors):
        for d in layout.corridors[i + 1:]:
            if not c.key & d.key:
                assert _separated(rects[c.key], rects[d.key]), f"{c.a}-{c.b} crosses {d.a}-{d.b}"
    for u in g.nodes:  # mouths at a junction: neighbouring corridors' walls apart on the room's circle
        r = layout.room_radius_m[u]
        heads = sorted((math.atan2(*(np.array(c.ends_from(u)[1]) - c.ends_from(u)[0])[::-1]), c.width_m)
                       for c in layout.corridors if u in c.key)
        for (h1, w1), (h2, w2) in zip(heads, heads[1:] + heads[:1]):
            if len(heads) > 1:
                gap = (h2 - h1) % (2 * math.pi)
                assert gap >= math.asin((w1 / 2 + t) / r) + math.asin((w2 / 2 + t) / r), f"mouths collide at {u}"
    assert beacon_counts(layout, CFG).min() >= CFG.min_beacons
    lengths = [c.length_m for c in layout.corridors]
    assert CFG.target_edge_m - 1e-6 <= float(np.median(lengths)) and max(lengths) <= CFG.max_edge_m


def _layout(g: nx.Graph) -> Layout:
    return generate_layout(sorted(g.nodes), sorted(g.edges), config=CFG)


FAST_SEEDS = (1, 3, 5, 9, 14, 15, 68, 100, 122, 160)
"""A seeded sample of graphs, each kind at least once (≈ 2 s): ladder 14 is one the first drawing alone
used to fold into too narrow junctions; ladders 68 (35 nodes, a leaf at a corner) and 122 (38 nodes)
folded from every start until Tutte's drawing put their outer face on a rectangle. The full 240-seed run
is `benchmarks/bench_autolayout.py`: it reports how many layouts the generator refuses and checks every
layout it does produce with `assert_valid`."""


@pytest.mark.parametrize("seed", FAST_SEEDS)
def test_random_planar_topologies_lay_out_validly_sample(seed):
    g = topology(seed)
    assert_valid(_layout(g), g)


@pytest.mark.parametrize("seed", (3, pytest.param(68, marks=pytest.mark.slow)))  # 68: 35 nodes, ~4 s
def test_same_graph_same_layout_whatever_the_order(seed):
    g = topology(seed)
    edges = list(g.edges)
    shuffled = generate_layout(list(reversed(list(g.nodes))), [(b, a) for a, b in reversed(edges)], config=CFG)
    assert shuffled == _layout(g)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_paper_families_lay_out(family):
    spec = FAMILIES[family]
    g = nx.Graph(list(spec.edges))
    layout = generate_layout(spec.nodes, spec.edges, config=CFG)
    assert_valid(layout, g)
    assert layout.charger == "Safe_WP"


@pytest.mark.parametrize("g", [nx.complete_graph(5), nx.complete_bipartite_graph(3, 3)], ids=["K5", "K3,3"])
def test_non_planar_without_positions_is_one_line(g):
    g = nx.relabel_nodes(g, str)
    with pytest.raises(MemoGuardError, match="not planar") as err:
        _layout(g)
    assert "\n" not in str(err.value)


def test_given_positions_and_widths_are_kept_and_checked():
    nodes = ["A", "B", "C", "D", "E"]
    edges = [("A", "B"), ("B", "C"), ("C", "D"), ("B", "E")]
    positions = {"A": (0, 0), "B": (6, 0), "C": (12, 0), "D": (12, 7), "E": (6, -6.5)}
    layout = generate_layout(nodes, edges, positions=positions, widths={frozenset(("B", "C")): 1.8}, config=CFG)
    assert layout.positions == {n: (float(x), float(y)) for n, (x, y) in positions.items()}
    assert layout.corridor("B", "C").width_m == 1.8 and layout.corridor("A", "B").width_m == CFG.default_width_m
    assert layout.charger is None
    assert_valid(layout, nx.Graph(edges))
    crossing = dict(positions, E=(12, -6), D=(6, 7))  # C-D and B-E cross
    with pytest.raises(MemoGuardError, match="cross|too narrow|shorter") as err:
        generate_layout(nodes, edges + [("C", "E"), ("B", "D")], positions=crossing, config=CFG)
    assert "\n" not in str(err.value)
    with pytest.raises(MemoGuardError, match="missing for E"):
        generate_layout(nodes, edges, positions={n: p for n, p in positions.items() if n != "E"}, config=CFG)


def test_given_positions_of_a_non_planar_graph_are_checked_not_redrawn():
    """K5 cannot be drawn without crossings, but its given positions are checked, not redrawn."""
    g = nx.relabel_nodes(nx.complete_graph(5), str)
    circle = {n: (20 * math.cos(2 * math.pi * i / 5), 20 * math.sin(2 * math.pi * i / 5)) for i, n in enumerate(g)}
    with pytest.raises(MemoGuardError, match="cross|too narrow"):
        generate_layout(list(g), list(g.edges), positions=circle, config=CFG)


def test_constants_agree_with_the_physics_and_localization_configs():
    assert CFG.wall_thickness_m == PhysicsConfig().wall_thickness_m
    sensing = LocalizationConfig().sensing
    assert CFG.coverage_range_m == sensing[Visibility.LOW].landmark_max_range
    assert CFG.beacon_offset_min_m > sensing[Visibility.NEAR_ZERO].landmark_max_range
