"""Automatic metric layout of any planar corridor topology: rooms, straight corridors at any angle, beacons.

Beside the three hand-drawn layouts of `sim/geometry/layout.py`, this module draws one from a topology
alone, as pure geometry. The steps:

1. candidate straight-line drawings, in a fixed order, each kept only if crossing-free: Kamada–Kawai
   started from a circle, from the grid drawing of a planar embedding (de Fraysseix–Pach–Pollack,
   `combinatorial_embedding_to_pos`), from the spectral drawing and from Tutte's barycentric drawing
   (outer face on a polygon shaped like the face: a ladder or grid starts as its rectangle),
   then the grid drawing itself (always planar, but with flat triangles and tiny angles);
2. each candidate is tried as drawn, then after a force-directed relaxation (springs on edges,
   node–node and node–corridor repulsion, angular spreading at junctions) that moves one node at a
   time and rejects any move that would make two corridors touch, so it stays crossing-free;
3. circular junction rooms are sized by degree and by the corridor angles the drawing achieved;
4. one uniform scale makes every clearance hold (rooms apart, corridors clear of other rooms and of
   each other, corridors long enough) with the median corridor near `target_edge_m`;
   the first candidate whose rooms fit and whose longest corridor stays within `max_edge_m` is kept;
5. wall beacons are placed along every corridor and in every room until coverage holds.

Junction rooms grow up to `room_max_radius_m` to fit their corridor mouths. The tightest small case is
the 4-spoke wheel (a hub inside a 4-cycle): each rim room's inner angle is split by a spoke, so it holds
two mouth angles of 2·asin(0.85/r) + 0.3/r (1.5 m corridors, 0.3 m pillar), and four rim rooms share
the 4-gon's 360°: at r = 2.5 m that is ≈ 373° (infeasible), at the 2.9 m limit ≈ 320°. A topology
whose mouths fit no room up to the limit is refused, not squeezed: the rooms, widths and pillars are
physical requirements. (Six corridors at one room need 6 · 40° ≈ 240° at 2.9 m, so degree 6 fits.)

Rooms are **circles** (a polygon of wall panels, once scenes are built from this): corridors arrive
at any heading, and a circle presents the same wall to each, so "corridor mouths do not collide"
is one angular inequality per pair of neighbouring corridors, independent of heading; the robot's
turn-in-place footprint is a circle too. (A square room would make the mouth test depend on which
side and how near a corner each corridor lands.)

`sim.geometry.placement` gives a scenario this layout when its family has no drawn one; `sim.physics.scene` builds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Iterable, Iterator, Mapping, Sequence

import networkx as nx
import numpy as np

from memoguard.errors import MemoGuardError, bounded
from memoguard.config import SAFE_WAYPOINT
from memoguard.sim.geometry.layout import Corridor, Layout, Point, RoomShape

EdgeKey = frozenset[str]


@dataclass(frozen=True)
class LayoutConfig:
    """Every constant of the automatic layout, with its reason."""

    default_width_m: float = 1.5
    """Corridor width when none is given: the middle of the drawn maps' 1.3–1.8 m."""
    min_width_m: float = 1.2
    """Debris leaves up to 1.0 m free (`PhysicsConfig.debris_gap_m`): a narrower corridor cannot hold
    a partial blockage the 0.44 m robot can weave through."""
    max_width_m: float = 3.0
    """Wider than this is a hall, not a corridor; it also bounds the junction rooms."""
    wall_thickness_m: float = 0.1
    """`PhysicsConfig.wall_thickness_m` (a test checks they agree): every wall face is this far out."""
    clearance_m: float = 0.3
    """Free space between any two wall faces that do not belong together (rooms, corridors): no shared
    walls, no contact between separate structures, room for a wall panel's rounding."""
    pillar_m: float = 0.3
    """Wall left between two neighbouring corridor mouths on a room's circumference."""
    room_min_radius_m: float = 1.0
    """The drawn maps' 2 m rooms: the 0.72 m-diagonal robot turns in place with margin."""
    room_max_radius_m: float = 2.9
    """A room's wall beacons (0.05 m behind its wall) must stay within `coverage_range_m` of its centre.
    The largest rooms are halls where many corridors meet at tight angles: a 4-spoke wheel needs ≈ 2.6 m."""
    mouth_fill: float = 0.8
    """Fraction of a room's circumference its corridor mouths and pillars may take: the drawing's
    angles are not evenly spread, so a room sized for an even spread would be too small."""
    min_corridor_m: float = 2.0
    """Corridor proper (wall to wall) at least this long: debris keeps 0.4 m from each end and a
    piece is up to 0.6 m long."""
    target_edge_m: float = 6.0
    """Median centre-to-centre corridor length; the drawn maps use 5 m, the target is 4–10 m."""
    max_edge_m: float = 20.0
    """Longest corridor accepted: beyond this the drawing is too uneven to be a sensible building."""
    coverage_range_m: float = 3.0
    """`LocalizationConfig.sensing['low'].landmark_max_range` (a test checks): two beacons within it
    everywhere means even in low visibility a fix is possible anywhere (high sees 8 m: many more)."""
    min_beacons: int = 2
    """Beacons within `coverage_range_m` of every point of every corridor centre line and room: two
    range–bearing fixes pin position and heading; the EKF's receiver uses the nearest three."""
    beacon_spacing_m: float = 2.5
    """Along a corridor, alternating walls: below √(3² − 0.95²) ≈ 2.85 m, so two are always in range."""
    beacon_offset_min_m: float = 0.95
    """A beacon sits at least this far off a corridor's centre line (on or just behind the wall, as
    in the drawn maps), so near_zero visibility (0.8 m range) sees none from the centre line."""
    coverage_step_m: float = 0.25
    """Spacing of the sample points at which coverage is checked."""
    max_nodes: int = 100
    """Largest topology drawn without given positions: a 100-node drawing takes seconds, a 2,000-node one
    would take hours (a site that large comes with a floor plan: give positions)."""
    relax_iterations: int = 200
    """Force-directed passes; the drawing stops improving visibly well before."""
    relax_step: float = 0.12
    """Largest move of a node in the first pass, in target edge lengths; cools linearly to 5 %."""
    spring: float = 1.0
    repulsion: float = 0.08
    """Node–node repulsion against the unit spring: keeps non-neighbours about an edge length apart."""
    edge_repulsion: float = 0.5
    """Node–corridor repulsion: a node near a foreign corridor forces the whole drawing to be scaled up."""
    angular: float = 1.0
    """Spreads neighbouring corridors at a junction towards 360°/degree."""
    angle_margin: float = 1.15
    """The relaxation never lets a junction angle fall below this multiple of what its mouths need in
    the largest room (and lifts it there when it starts below), so rooms need not all be the largest."""
    touch_tolerance: float = 0.02
    """In target edge lengths: the relaxation rejects a move that brings two corridors this close."""


# --- vectorized segment geometry ---------------------------------------------------------------------

def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-18)
    t = np.clip(np.einsum("...i,...i->...", p - a, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _segment_distance(a1: np.ndarray, a2: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Distance between segments a1a2 and b1b2 (broadcast); 0 when they cross."""
    d1, d2 = _cross(b1, b2, a1), _cross(b1, b2, a2)
    d3, d4 = _cross(a1, a2, b1), _cross(a1, a2, b2)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    ends = np.minimum(np.minimum(_point_segment_distance(a1, b1, b2), _point_segment_distance(a2, b1, b2)),
                      np.minimum(_point_segment_distance(b1, a1, a2), _point_segment_distance(b2, a1, a2)))
    return np.where(crossing, 0.0, ends)


# --- the graph -----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Graph:
    """The topology in canonical order (sorted names), so a layout depends on the graph, not on list order."""

    nodes: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    widths: np.ndarray
    disjoint: np.ndarray
    """(E, E) bool: the two edges share no endpoint."""
    foreign: np.ndarray
    """(N, E) bool: the node is not an endpoint of the edge."""
    incident: tuple[tuple[int, ...], ...]
    """Per node, the indices of its edges."""

    @property
    def ends(self) -> tuple[np.ndarray, np.ndarray]:
        e = np.array(self.edges, dtype=int).reshape(-1, 2)
        return e[:, 0], e[:, 1]

    def label(self, k: int) -> str:
        a, b = self.edges[k]
        return f"{self.nodes[a]}-{self.nodes[b]}"


def _graph(nodes: Iterable[str], edges: Iterable[Sequence[str]], widths: Mapping[EdgeKey, float] | None,
           config: LayoutConfig) -> _Graph:
    names = list(nodes)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise MemoGuardError(f"layout: duplicate nodes {bounded(dupes)}")
    order = sorted(names)
    index = {n: i for i, n in enumerate(order)}
    pairs: set[tuple[int, int]] = set()
    for e in edges:
        u, v = e
        missing = [x for x in (u, v) if x not in index]
        if missing:
            raise MemoGuardError(f"layout: edge {u}-{v} names unknown node {bounded(missing)}")
        if u == v:
            raise MemoGuardError(f"layout: edge {u}-{v} is a loop")
        pairs.add((min(index[u], index[v]), max(index[u], index[v])))
    canon = tuple(sorted(pairs))
    given = dict(widths or {})
    unknown = ["-".join(sorted(k)) for k in given if tuple(sorted(index.get(x, -1) for x in k)) not in pairs]
    if unknown:
        raise MemoGuardError(f"layout: widths given for non-edges {bounded(sorted(unknown))}")
    w = np.array([float(given.get(frozenset((order[a], order[b])), config.default_width_m)) for a, b in canon])
    bad = [f"{order[a]}-{order[b]}" for (a, b), x in zip(canon, w)
           if not config.min_width_m <= x <= config.max_width_m]
    if bad:
        raise MemoGuardError(f"layout: corridor width outside [{config.min_width_m}, {config.max_width_m}] m "
                             f"for {bounded(bad)}")
    g = nx.Graph()
    g.add_nodes_from(range(len(order)))
    g.add_edges_from(canon)
    if len(order) < 2 or not nx.is_connected(g):
        lonely = [order[i] for i in sorted(min(nx.connected_components(g), key=len))] if order else []
        raise MemoGuardError(f"layout: topology must be connected with ≥ 2 nodes; cut off: {bounded(lonely)}")
    e = np.array(canon, dtype=int)
    disjoint = ((e[:, None, 0] != e[None, :, 0]) & (e[:, None, 0] != e[None, :, 1])
                & (e[:, None, 1] != e[None, :, 0]) & (e[:, None, 1] != e[None, :, 1]))
    foreign = (np.arange(len(order))[:, None] != e[None, :, 0]) & (np.arange(len(order))[:, None] != e[None, :, 1])
    incident = tuple(tuple(k for k, pair in enumerate(canon) if u in pair) for u in range(len(order)))
    return _Graph(tuple(order), canon, w, disjoint, foreign, incident)


def _junction(pos: np.ndarray, g: _Graph, u: int) -> tuple[list[int], list[float], list[float]]:
    """The corridors at `u` counter-clockwise: (edge indices, headings, angle from each to the next)."""
    heads = []
    for k in g.incident[u]:
        a, b = g.edges[k]
        d = pos[b if a == u else a] - pos[u]
        heads.append((math.atan2(d[1], d[0]), k))
    heads.sort()
    ks, hs = [k for _, k in heads], [h for h, _ in heads]
    gaps = [(hs[(i + 1) % len(hs)] - hs[i]) % (2 * math.pi) for i in range(len(hs))] if len(hs) > 1 else []
    return ks, hs, gaps


def _angle_slack(pos: np.ndarray, g: _Graph, u: int, config: LayoutConfig) -> float:
    """Worst (angle between neighbouring corridors − the angle their mouths need in the largest room)."""
    ks, _, gaps = _junction(pos, g, u)
    half = g.widths / 2 + config.wall_thickness_m
    return min((gap - config.angle_margin * _mouth_angle((half[ks[i]], half[ks[(i + 1) % len(ks)]]),
                                                           config.room_max_radius_m, config)
                for i, gap in enumerate(gaps)), default=math.inf)


# --- drawing and relaxation -------------------------------------------------------------------------------

def _cyclic_polygon(sides: Sequence[int]) -> np.ndarray | None:
    """Corners of the convex polygon with these side lengths inscribed in a circle (unique; the widest
    polygon with those sides), first corner at angle 0; None when the longest side is too long for one."""
    s = np.asarray(sides, dtype=float)
    longest = int(np.argmax(s))
    if 2 * s[longest] >= s.sum():
        return None

    def arcs(radius: float) -> np.ndarray:
        return 2 * np.arcsin(np.minimum(s / (2 * radius), 1.0))

    lo, hi = s[longest] / 2, s.sum()
    centre_inside = arcs(lo).sum() >= 2 * math.pi  # else the longest side's arc is the reflex one
    for _ in range(60):
        mid = (lo + hi) / 2
        a = arcs(mid)
        too_small = a.sum() > 2 * math.pi if centre_inside else a.sum() - a[longest] < a[longest]
        lo, hi = (mid, hi) if too_small else (lo, mid)
    a = arcs(hi)
    if not centre_inside:
        a[longest] = 2 * math.pi - a[longest]
    turn = np.concatenate(([0.0], np.cumsum(a)[:-1]))
    return hi * np.stack((np.cos(turn), np.sin(turn)), axis=1)


def _outer_face(core: nx.Graph, corners: Sequence[int]) -> list[int]:
    """A face of a planar embedding of `core` holding every corner node when one exists (an apex joined to
    them all keeps them on one face: a ladder's embedding is then not folded at a rung), else the longest."""
    apex = -1
    joined = nx.Graph(core)
    joined.add_edges_from((apex, v) for v in corners)
    planar, joined_embedding = nx.check_planarity(joined)
    if planar:
        embedding = nx.PlanarEmbedding()
        embedding.set_data({v: [w for w in around if w != apex]
                            for v, around in joined_embedding.get_data().items() if v != apex})
    else:
        embedding = nx.check_planarity(core)[1]
    seen: set[tuple[int, int]] = set()
    faces = [embedding.traverse_face(v, w, mark_half_edges=seen) for v, w in embedding.edges() if (v, w) not in seen]
    return max(faces, key=lambda f: (len(set(f) & set(corners)), len(f)))


def _tutte(graph: nx.Graph) -> dict[int, np.ndarray]:
    """Tutte's barycentric drawing of the 2-core: an outer face fixed on a convex polygon, every other core
    node at the mean of its neighbours; then the pendant trees, each node out along the widest gap at its
    parent. The polygon's corners are the face's degree-2 nodes (nothing inside needs their angle) and its
    sides are as long as the face paths between them, so a ladder or grid is drawn as its rectangle with
    even rungs; without three such corners (a wheel), or when the face passes a node twice, a circle."""
    n = len(graph)
    core = nx.Graph()
    core.add_nodes_from(sorted(nx.k_core(graph, 2)) or range(n))  # a tree: its whole boundary walk on the circle
    core.add_edges_from(sorted(e for e in graph.edges if e[0] in core and e[1] in core))
    face = _outer_face(core, [v for v in core if core.degree(v) == 2])
    at = [i for i, v in enumerate(face) if core.degree(v) == 2]
    sides = [(at[(j + 1) % len(at)] - at[j]) % len(face) for j in range(len(at))]
    polygon = _cyclic_polygon(sides) if len(at) >= 3 and len(set(face)) == len(face) else None
    pos = np.zeros((n, 2))
    if polygon is None:
        face = list(dict.fromkeys(face))
        turn = 2 * math.pi * np.arange(len(face)) / len(face)
        pos[face] = np.stack((np.cos(turn), np.sin(turn)), axis=1)
    else:
        for j, (corner, side) in enumerate(zip(at, sides)):
            step = (polygon[(j + 1) % len(at)] - polygon[j]) / side
            for t in range(side):
                pos[face[(corner + t) % len(face)]] = polygon[j] + t * step
    nodes = np.array(sorted(core))
    fixed = np.isin(nodes, face)
    if not fixed.all():
        laplacian = nx.laplacian_matrix(core, nodelist=nodes).toarray().astype(float)
        pos[nodes[~fixed]] = np.linalg.solve(laplacian[np.ix_(~fixed, ~fixed)],
                                             -laplacian[np.ix_(~fixed, fixed)] @ pos[nodes[fixed]])
    a, b = np.array(core.edges, dtype=int).reshape(-1, 2).T
    reach = float(np.median(np.linalg.norm(pos[a] - pos[b], axis=1))) if a.size else 1.0
    placed = set(core)
    while len(placed) < n:
        v, u = min((v, u) for v in range(n) if v not in placed for u in graph[v] if u in placed)
        heads = sorted(math.atan2(*(pos[w] - pos[u])[::-1]) for w in graph[u] if w in placed)
        gaps = [(heads[(i + 1) % len(heads)] - heads[i]) % (2 * math.pi) or 2 * math.pi for i in range(len(heads))]
        i = int(np.argmax(gaps))
        pos[v] = pos[u] + reach * np.array((math.cos(heads[i] + gaps[i] / 2), math.sin(heads[i] + gaps[i] / 2)))
        placed.add(v)
    return dict(enumerate(pos))


def _starts(g: _Graph) -> Iterator[np.ndarray]:
    """Crossing-free straight-line drawings to start from, median edge 1, in a fixed order and computed
    lazily: Kamada–Kawai from its default circle, from the grid drawing, from the spectral drawing and
    from Tutte's (even lengths and angles, but one start may twist a ladder or fold a tree where another
    does not: long ladders fold from all but Tutte's rectangle), then the always-planar grid drawing of
    the planar embedding (de Fraysseix–Pach–Pollack)."""
    graph = nx.Graph()
    graph.add_nodes_from(range(len(g.nodes)))
    graph.add_edges_from(g.edges)
    planar, certificate = nx.check_planarity(graph, counterexample=True)
    if not planar:
        culprits = [g.nodes[i] for i in sorted(certificate.nodes)]
        raise MemoGuardError(f"layout: topology is not planar (a K5/K3,3 subdivision on {bounded(culprits, 6)}); "
                             "give node positions to lay it out")
    a, b = g.ends
    e1, e2 = np.nonzero(np.triu(g.disjoint, 1))
    grid = nx.combinatorial_embedding_to_pos(certificate)
    for draw in (lambda: nx.kamada_kawai_layout(graph), lambda: nx.kamada_kawai_layout(graph, pos=grid),
                 lambda: nx.kamada_kawai_layout(graph, pos=nx.spectral_layout(graph)),
                 lambda: nx.kamada_kawai_layout(graph, pos=_tutte(graph)), lambda: grid):
        with np.errstate(divide="ignore", invalid="ignore"):  # a start with coincident nodes: NaN, rejected
            pos = draw()
        xy = np.array([pos[i] for i in range(len(g.nodes))], dtype=float)
        xy /= np.median(np.linalg.norm(xy[a] - xy[b], axis=1))
        if not e1.size or _segment_distance(xy[a[e1]], xy[b[e1]], xy[a[e2]], xy[b[e2]]).min() > 0:
            yield xy


def _forces(pos: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    a, b = g.ends
    force = np.zeros_like(pos)
    d = pos[b] - pos[a]
    length = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
    pull = (config.spring * (length - 1.0) / length)[:, None] * d
    np.add.at(force, a, pull)
    np.add.at(force, b, -pull)
    diff = pos[:, None, :] - pos[None, :, :]
    dist2 = np.maximum(np.einsum("ijk,ijk->ij", diff, diff), 1e-6)
    np.fill_diagonal(dist2, np.inf)
    force += config.repulsion * np.sum(diff / dist2[..., None] ** 1.5, axis=1)
    ab = pos[b] - pos[a]
    t = np.clip(np.einsum("nek,ek->ne", pos[:, None, :] - pos[a][None], ab) / np.maximum(length ** 2, 1e-9), 0, 1)
    away = pos[:, None, :] - (pos[a][None] + t[..., None] * ab[None])
    dist = np.maximum(np.linalg.norm(away, axis=2), 1e-6)
    push = np.where(g.foreign & (dist < 1.0), 1.0 / dist - 1.0, 0.0)
    force += config.edge_repulsion * np.sum((push / dist)[..., None] * away, axis=1)
    for u in range(len(g.nodes)):
        ks, _, gaps = _junction(pos, g, u)
        ideal = 2 * math.pi / max(len(ks), 1)
        for i, gap in enumerate(gaps):
            if gap < ideal:
                for k, sign in ((ks[i], -1.0), (ks[(i + 1) % len(ks)], 1.0)):
                    v = g.edges[k][0] if g.edges[k][1] == u else g.edges[k][1]
                    radial = pos[v] - pos[u]
                    tangent = np.array((-radial[1], radial[0])) / max(float(np.linalg.norm(radial)), 1e-9)
                    force[v] += config.angular * (ideal - gap) * sign * tangent
    return force


def _move_ok(pos: np.ndarray, node: int, g: _Graph, slack: dict[int, float], config: LayoutConfig) -> bool:
    """True when no corridor at `node` comes within the touch tolerance of a corridor it shares no end with,
    no foreign corridor comes that close to `node`, and no junction's angles get worse than they were
    (or than the largest room's mouths need); `slack` is updated for an accepted move."""
    a, b = g.ends
    tol = config.touch_tolerance
    incident = np.array(g.incident[node], dtype=int)
    ia, kb = np.nonzero(g.disjoint[incident])
    ka = incident[ia]
    if ka.size and np.any(_segment_distance(pos[a[ka]], pos[b[ka]], pos[a[kb]], pos[b[kb]]) < tol):
        return False
    near = np.nonzero(g.foreign[node])[0]
    if near.size and np.any(_point_segment_distance(pos[node], pos[a[near]], pos[b[near]]) < tol):
        return False
    touched = {node} | {x for k in g.incident[node] for x in g.edges[k]}
    new = {u: _angle_slack(pos, g, u, config) for u in touched}
    if any(new[u] < min(slack[u], 0.0) for u in touched):
        return False
    slack.update(new)
    return True


def _relax(pos: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    pos = pos.copy()
    slack = {u: _angle_slack(pos, g, u, config) for u in range(len(g.nodes))}
    for it in range(config.relax_iterations):
        cap = config.relax_step * (1.0 - 0.95 * it / config.relax_iterations)
        force = _forces(pos, g, config)
        for u in range(len(g.nodes)):
            step = force[u]
            norm = float(np.linalg.norm(step))
            if norm > cap:
                step = step * (cap / norm)
            old = pos[u].copy()
            for fraction in (1.0, 0.5, 0.25):
                pos[u] = old + fraction * step
                if _move_ok(pos, u, g, slack, config):
                    break
            else:
                pos[u] = old
    return pos


# --- rooms, scale, checks ------------------------------------------------------------------------------

def _mouth_angle(half_widths: tuple[float, float], radius: float, config: LayoutConfig) -> float:
    """Angle two neighbouring corridors need at a room of `radius` so their walls and a pillar fit."""
    ratio = [min(h / radius, 1.0) for h in half_widths]
    return math.asin(ratio[0]) + math.asin(ratio[1]) + config.pillar_m / radius


def _room_radii(pos: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    """Per node, the smallest radius at which its mouths and pillars take at most `mouth_fill` of the
    circumference and every pair of neighbouring mouths fits the angle the drawing gives them."""
    half = g.widths / 2 + config.wall_thickness_m
    radii = np.empty(len(g.nodes))
    for u in range(len(g.nodes)):
        ks, _, gaps = _junction(pos, g, u)
        lo = max(config.room_min_radius_m,
                 sum(2 * half[k] + config.pillar_m for k in ks) / (2 * math.pi * config.mouth_fill))
        pairs = [(gap, half[ks[i]], half[ks[(i + 1) % len(ks)]]) for i, gap in enumerate(gaps)]

        def fits(radius: float) -> bool:
            return all(gap >= _mouth_angle((h1, h2), radius, config) for gap, h1, h2 in pairs)

        hi = config.room_max_radius_m
        if lo > hi:
            raise MemoGuardError(f"layout: {len(ks)} corridors at {g.nodes[u]} need a room wider than "
                                 f"{config.room_max_radius_m} m")
        if not fits(hi):
            i = min(range(len(gaps)), key=gaps.__getitem__)
            raise MemoGuardError(
                f"layout: corridors {g.label(ks[i])} and {g.label(ks[(i + 1) % len(ks)])} meet at {g.nodes[u]} at "
                f"{math.degrees(gaps[i]):.1f}°, too narrow for their mouths even in a {hi} m room")
        if not fits(lo):
            for _ in range(40):
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if fits(mid) else (mid, hi)
            lo = hi
        radii[u] = lo
    return radii


def _requirements(pos: np.ndarray, radii: np.ndarray, g: _Graph, config: LayoutConfig) -> list[tuple[str, np.ndarray, np.ndarray, list[str]]]:
    """(kind, distance in the drawing, distance required in metres, labels) for every clearance."""
    a, b = g.ends
    t, gap = config.wall_thickness_m, config.clearance_m
    n = len(g.nodes)
    out = []
    length = np.linalg.norm(pos[b] - pos[a], axis=1)
    out.append(("corridor shorter than its rooms plus min_corridor_m", length,
                radii[a] + radii[b] + config.min_corridor_m, [g.label(k) for k in range(len(a))]))
    iu, ju = np.triu_indices(n, 1)
    adjacent = {(x, y) for x, y in g.edges}
    keep = np.array([(x, y) not in adjacent for x, y in zip(iu, ju)], dtype=bool)
    iu, ju = iu[keep], ju[keep]
    out.append(("rooms overlap", np.linalg.norm(pos[iu] - pos[ju], axis=1), radii[iu] + radii[ju] + 2 * t + gap,
                [f"{g.nodes[x]}/{g.nodes[y]}" for x, y in zip(iu, ju)]))
    nk, ek = np.nonzero(g.foreign)
    out.append(("corridor passes through a room", _point_segment_distance(pos[nk], pos[a[ek]], pos[b[ek]]),
                radii[nk] + g.widths[ek] / 2 + 2 * t + gap, [f"{g.label(e)} through {g.nodes[x]}" for x, e in zip(nk, ek)]))
    e1, e2 = np.nonzero(np.triu(g.disjoint, 1))
    out.append(("corridors cross or touch", _segment_distance(pos[a[e1]], pos[b[e1]], pos[a[e2]], pos[b[e2]]),
                (g.widths[e1] + g.widths[e2]) / 2 + 2 * t + gap, [f"{g.label(x)} × {g.label(y)}" for x, y in zip(e1, e2)]))
    return out


def _check(pos: np.ndarray, radii: np.ndarray, g: _Graph, config: LayoutConfig) -> None:
    for kind, have, need, labels in _requirements(pos, radii, g, config):
        bad = np.nonzero(have < need - 1e-9)[0]
        if bad.size:
            raise MemoGuardError(f"layout: {kind}: {bounded([labels[i] for i in bad], 4)}")
    a, b = g.ends
    length = np.linalg.norm(pos[b] - pos[a], axis=1)
    long = np.nonzero(length > config.max_edge_m)[0]
    if long.size:
        raise MemoGuardError(f"layout: corridors longer than {config.max_edge_m} m: {bounded([g.label(k) for k in long], 4)}")


def _scale(pos: np.ndarray, radii: np.ndarray, g: _Graph, config: LayoutConfig) -> float:
    """The smallest uniform scale at which every clearance holds, raised to put the median corridor at target."""
    a, b = g.ends
    lengths = np.linalg.norm(pos[b] - pos[a], axis=1)
    scale = config.target_edge_m / float(np.median(lengths))
    for _, have, need, _ in _requirements(pos, radii, g, config):
        if have.size:
            scale = max(scale, float(np.max(need / np.maximum(have, 1e-12))))
    return scale * (1 + 1e-9)


def _fit(drawn: np.ndarray, g: _Graph, config: LayoutConfig) -> tuple[np.ndarray, np.ndarray]:
    """The drawing sized and scaled to metres and checked: (positions, room radii), or MemoGuardError."""
    radii = _room_radii(drawn, g, config)
    pos = drawn * _scale(drawn, radii, g, config)
    pos -= pos.min(axis=0)
    _check(pos, radii, g, config)
    return pos, radii


def _first_fit(g: _Graph, config: LayoutConfig) -> tuple[np.ndarray, np.ndarray]:
    """The first start, as drawn and then relaxed, that fits; if none does, the first one's refusal.

    One drawing method fails on some graphs (a relaxation can fold a ladder into narrow junctions, or leave
    a tree so uneven that the scale its clearances need stretches some corridor past `max_edge_m`), and the
    checks are cheap next to a relaxation, so trying a fixed sequence is both robust and deterministic."""
    refusals = []
    for start in _starts(g):
        for relax in (False, True):
            try:
                return _fit(_relax(start, g, config) if relax else start, g, config)
            except MemoGuardError as refusal:
                refusals.append(refusal)
    raise refusals[0]


# --- beacons -------------------------------------------------------------------------------------------------

def _samples(pos: np.ndarray, radii: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    """Points that must see the beacons: every corridor centre line (centre to centre) and a ring in every room."""
    pts = []
    for a, b in g.edges:
        n = max(2, int(math.ceil(np.linalg.norm(pos[b] - pos[a]) / config.coverage_step_m)) + 1)
        pts.append(pos[a] + np.linspace(0, 1, n)[:, None] * (pos[b] - pos[a]))
    ring = np.linspace(0, 2 * math.pi, 8, endpoint=False)
    for u in range(len(g.nodes)):
        pts.append(pos[u] + 0.5 * radii[u] * np.stack((np.cos(ring), np.sin(ring)), axis=1))
    return np.concatenate(pts)


def _beacons(pos: np.ndarray, radii: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    """Wall beacons on alternating sides along each corridor and on the pillars of each room, then one more
    behind the wall wherever a sample point still sees too few."""
    t = config.wall_thickness_m
    out = []
    for k, (a, b) in enumerate(g.edges):
        d = pos[b] - pos[a]
        length = float(np.linalg.norm(d))
        e, normal = d / length, np.array((-d[1], d[0])) / length
        offset = max(g.widths[k] / 2 + t / 2, config.beacon_offset_min_m)
        s0, s1 = radii[a], length - radii[b]
        count = max(1, int(math.ceil((s1 - s0) / config.beacon_spacing_m)))
        for i in range(count):
            s = s0 + (s1 - s0) * (i + 0.5) / count
            out.append(pos[a] + s * e + (1 if i % 2 == 0 else -1) * offset * normal)
    for u in range(len(g.nodes)):
        _, hs, gaps = _junction(pos, g, u)
        widest = sorted(range(len(gaps)), key=lambda i: (-gaps[i], i))[:config.min_beacons]
        bisectors = ([hs[i] + gaps[i] / 2 for i in widest] if gaps else
                     [hs[0] + 2 * math.pi * (i + 1) / (config.min_beacons + 1) for i in range(config.min_beacons)])
        for h in bisectors:
            out.append(pos[u] + (radii[u] + t / 2) * np.array((math.cos(h), math.sin(h))))
    beacons = np.array(out)
    samples = _samples(pos, radii, g, config)
    for p in samples:
        d = np.linalg.norm(beacons - p, axis=1)
        if np.count_nonzero(d <= config.coverage_range_m) < config.min_beacons:
            beacons = np.vstack((beacons, _behind_wall(p, pos, g, config)))
    return beacons


def _behind_wall(p: np.ndarray, pos: np.ndarray, g: _Graph, config: LayoutConfig) -> np.ndarray:
    """A beacon beside sample point `p`, off the nearest corridor's centre line by the beacon offset."""
    a, b = g.ends
    k = int(np.argmin(_point_segment_distance(p, pos[a], pos[b])))
    d = pos[b[k]] - pos[a[k]]
    normal = np.array((-d[1], d[0])) / np.linalg.norm(d)
    return p + max(g.widths[k] / 2 + config.wall_thickness_m / 2, config.beacon_offset_min_m) * normal


def beacon_counts(layout: Layout, config: LayoutConfig) -> np.ndarray:
    """How many beacons are within `coverage_range_m` of each coverage sample point (the requirement's measure)."""
    g = _graph(layout.positions, [(c.a, c.b) for c in layout.corridors],
               {c.key: c.width_m for c in layout.corridors}, config)
    pos = np.array([layout.positions[n] for n in g.nodes])
    radii = np.array([layout.room_radius_m[n] for n in g.nodes])
    samples = _samples(pos, radii, g, config)
    beacons = np.array(layout.beacons)
    return np.count_nonzero(np.linalg.norm(samples[:, None] - beacons[None], axis=2) <= config.coverage_range_m, axis=1)


# --- entry point -------------------------------------------------------------------------------------------------

def _given_positions(positions: Mapping[str, Sequence[float]], g: _Graph) -> np.ndarray:
    missing = [n for n in g.nodes if n not in positions]
    extra = sorted(set(positions) - set(g.nodes))
    if extra:
        raise MemoGuardError(f"layout: positions given for unknown nodes {bounded(extra)}")
    if missing:
        raise MemoGuardError(f"layout: positions missing for {bounded(missing)} (give all nodes' or none)")
    out = []
    for n in g.nodes:
        p = positions[n]
        if (len(p) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                   for v in p)):
            raise MemoGuardError(f"layout: position of {n} must be [x, y] in metres, got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return np.array(out)


def generate_layout(nodes: Iterable[str], edges: Iterable[Sequence[str]], *,
                    widths: Mapping[EdgeKey, float] | None = None,
                    positions: Mapping[str, Sequence[float]] | None = None,
                    config: LayoutConfig, name: str = "generated") -> Layout:
    """A metric layout of the topology, deterministic for a given graph (node and edge order do not matter).

    `widths` maps frozenset({u, v}) to metres (absent corridors get `default_width_m`). `positions`
    (every node's [x, y] in metres) is kept exactly and only checked; without it the topology must be
    planar. Raises MemoGuardError with one line naming a few nodes or corridors when the topology or
    the given geometry cannot be laid out.
    """
    g = _graph(nodes, edges, widths, config)
    if positions is None and len(g.nodes) > config.max_nodes:
        raise MemoGuardError(f"layout: {len(g.nodes)} nodes are more than max_nodes ({config.max_nodes}) to draw; "
                             "give every node's position in the scenario's layout block")
    if positions is None:
        pos, radii = _first_fit(g, config)
    else:
        pos = _given_positions(positions, g)
        radii = _room_radii(pos, g, config)
        _check(pos, radii, g, config)
    beacons = _beacons(pos, radii, g, config)
    xy = {n: (float(pos[i, 0]), float(pos[i, 1])) for i, n in enumerate(g.nodes)}
    return Layout(
        family=name, room_shape=RoomShape.CIRCLE, positions=MappingProxyType(xy),
        room_radius_m=MappingProxyType({n: float(radii[i]) for i, n in enumerate(g.nodes)}),
        corridors=tuple(Corridor(g.nodes[a], g.nodes[b], xy[g.nodes[a]], xy[g.nodes[b]], float(g.widths[k]))
                        for k, (a, b) in enumerate(g.edges)),
        beacons=tuple((float(x), float(y)) for x, y in beacons),
        charger=SAFE_WAYPOINT if SAFE_WAYPOINT in xy else None)
