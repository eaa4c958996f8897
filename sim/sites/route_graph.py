"""A Nav2 Route Server graph (GeoJSON) as the waypoints and corridors of a site.

The Route Server's file is a FeatureCollection: each Point feature is a node (`properties.id`, optional
`metadata`), each LineString or MultiLineString feature an edge (`properties.id`, `startid`, `endid`,
optional `cost`, `overridable`, `metadata`). Its edges are directed; a MemoGuard corridor is not, so
both directions become one corridor. Real graphs carry quirks (one-way edges, an edge from a node to
itself, two waypoints dropped on the same spot, costs of their own): each is handled the one way
written here and said in one warning line, never silently. What cannot be a site (not a
FeatureCollection, a duplicate node id, an edge to no node, a disconnected graph, too many nodes) is
refused in one line naming the file and the feature.
"""

from __future__ import annotations

import math
import os
import re
from collections import defaultdict
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

import networkx as nx

from memoguard.errors import MemoGuardError, bounded, quoted
from memoguard.jsonfile import read_json
from memoguard.sim.geometry.site_config import SiteConfig

Point = tuple[float, float]

EDGE_TYPES = ("LineString", "MultiLineString")
NAME_PATTERN = re.compile(r"\S(?:[^\x00-\x1f\x7f]*\S)?")
"""A node's name: printable, no leading or trailing space (it becomes a node id in every scenario file)."""


@dataclass(frozen=True)
class RouteNode:
    id: int
    name: str
    """`metadata.name` or `name` from the file, else `N<id>`."""
    position: Point
    """Metres in the map frame."""
    metadata: Mapping[str, Any]


@dataclass(frozen=True)
class RouteEdge:
    """A directed edge as the file gives it (its ends rewired when a waypoint was merged). Its id need not
    be unique: real graphs repeat ids (said in a warning), so messages name an edge by id and ends."""

    id: int
    start: int
    end: int
    cost: float | None
    metadata: Mapping[str, Any]


@dataclass(frozen=True)
class RouteGraph:
    source: str
    nodes: Mapping[int, RouteNode]
    """By id, ascending."""
    edges: tuple[RouteEdge, ...]
    corridors: tuple[tuple[int, int], ...]
    """Undirected node pairs (lower id first), ascending: what MemoGuard drives."""
    warnings: tuple[str, ...]
    """One line per quirk met and how it was handled."""
    derivation: str | None = None
    """How the graph was derived from the map, when it was (`sim.sites.derive`): the file's
    `memoguard_derived.settings`, a foreign member Nav2 ignores."""


def read_route_graph(path: str | os.PathLike, cfg: SiteConfig = SiteConfig()) -> RouteGraph:
    """The graph in a Route Server GeoJSON file; bad input fails with one line naming the file and feature."""
    return route_graph_from_doc(lambda: read_json(path, "route graph"), str(path), cfg)


def route_graph_from_doc(load: Callable[[], Any], source: str, cfg: SiteConfig = SiteConfig()) -> RouteGraph:
    """The graph in the Route Server document `load()` gives (a file read, or a graph derived in memory), named
    `source` in every message."""
    try:
        return _graph(load(), source, cfg)
    except MemoGuardError as err:
        message = str(err)
        raise MemoGuardError(message if message.startswith(source) else f"{source}: {message}") from None


def _graph(doc: Any, source: str, cfg: SiteConfig) -> RouteGraph:
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        got = doc.get("type") if isinstance(doc, dict) else doc
        raise MemoGuardError(f"type: expected a GeoJSON FeatureCollection, got {quoted(got)}")
    features = doc.get("features")
    if not isinstance(features, list):
        raise MemoGuardError(f"features: expected a list of features, got {quoted(features)}")
    warnings: list[str] = []
    points, lines, ignored = [], [], []
    for i, feature in enumerate(features):
        where = f"features[{i}]"
        if not isinstance(feature, dict):
            raise MemoGuardError(f"{where}: expected a feature (an object), got {quoted(feature)}")
        geometry = feature.get("geometry")
        kind = geometry.get("type") if isinstance(geometry, dict) else None
        if kind == "Point":
            points.append((where, feature))
        elif kind in EDGE_TYPES:
            lines.append((where, feature))
        else:
            ignored.append(f"{i} ({kind or 'no geometry'})")
    if ignored:
        warnings.append(f"features {bounded(ignored)}: neither a node (Point) nor an edge (LineString); ignored")
    if not points:
        raise MemoGuardError("features: no nodes (Point features)")
    if len(points) > cfg.max_nodes:
        raise MemoGuardError(f"features: {len(points)} nodes, more than the {cfg.max_nodes} a site may have")
    nodes = _nodes(points)
    edges = _edges(lines, nodes, warnings)
    nodes, edges = _merge_close(nodes, edges, cfg.min_waypoint_spacing_m, warnings)
    corridors = _corridors(edges, warnings)
    _check_connected(nodes, corridors)
    costed = [e.id for e in edges if e.cost is not None]
    if costed:
        warnings.append(f"edges {bounded(costed)}: their cost is not used (a corridor's battery cost comes from "
                        f"the energy model and the drawn terrain)")
    derivation = _derivation(doc.get("memoguard_derived"), warnings)
    return RouteGraph(source, MappingProxyType(dict(sorted(nodes.items()))), tuple(edges), corridors,
                      tuple(warnings), derivation)


def _derivation(value: Any, warnings: list[str]) -> str | None:
    """`memoguard_derived`: the settings line, and the derivation's warnings (added to the graph's own)."""
    if value is None:
        return None
    if (not isinstance(value, dict) or not isinstance(value.get("settings"), str)
            or not isinstance(value.get("warnings"), list) or not all(isinstance(w, str) for w in value["warnings"])):
        raise MemoGuardError(f"memoguard_derived: expected {{settings: text, warnings: [text]}}, got {quoted(value)}")
    warnings[:0] = value["warnings"]
    return value["settings"]


# --- features ------------------------------------------------------------------------------------
def _whole(value: Any, where: str) -> int:
    """A non-negative whole number (the Route Server's ids are unsigned); 3.0 is 3."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value != int(value) or value < 0:
        raise MemoGuardError(f"{where}: expected a whole number >= 0, got {quoted(value)}")
    return int(value)


def _properties(feature: dict, where: str) -> dict:
    props = feature.get("properties")
    if not isinstance(props, dict):
        raise MemoGuardError(f"{where}.properties: expected an object, got {quoted(props)}")
    metadata = props.get("metadata", {})
    if not isinstance(metadata, dict):
        raise MemoGuardError(f"{where}.properties.metadata: expected an object, got {quoted(metadata)}")
    return props


def _point(value: Any, where: str) -> Point:
    if (not isinstance(value, list) or len(value) < 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                       for v in value[:2])):
        raise MemoGuardError(f"{where}: expected [x, y] in metres, got {quoted(value)}")
    return float(value[0]), float(value[1])


def _name(props: dict, node_id: int, where: str) -> str:
    metadata = props.get("metadata", {})
    key, name = ("metadata.name", metadata["name"]) if "name" in metadata else ("name", props.get("name"))
    if name is None:
        return f"N{node_id}"
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise MemoGuardError(f"{where}.properties.{key}: expected a printable name, got {quoted(name)}")
    return name


def _nodes(points: list[tuple[str, dict]]) -> dict[int, RouteNode]:
    nodes: dict[int, RouteNode] = {}
    where_of: dict[int, str] = {}
    named: dict[str, int] = {}
    for where, feature in points:
        props = _properties(feature, where)
        node_id = _whole(props.get("id"), f"{where}.properties.id")
        if node_id in nodes:
            raise MemoGuardError(f"{where}.properties.id: duplicate node id {node_id} (also {where_of[node_id]})")
        name = _name(props, node_id, where)
        if name in named:
            raise MemoGuardError(f"{where}: node {node_id} is named {name!r} like node {named[name]}")
        position = _point(feature["geometry"].get("coordinates"), f"{where}.geometry.coordinates")
        nodes[node_id] = RouteNode(node_id, name, position, MappingProxyType(dict(props.get("metadata", {}))))
        where_of[node_id], named[name] = where, node_id
    return nodes


def _edges(lines: list[tuple[str, dict]], nodes: Mapping[int, RouteNode], warnings: list[str]) -> list[RouteEdge]:
    edges: list[RouteEdge] = []
    uses: dict[int, int] = defaultdict(int)
    loops, bent = [], []
    for where, feature in lines:
        props = _properties(feature, where)
        edge_id = _whole(props.get("id"), f"{where}.properties.id")
        uses[edge_id] += 1
        ends = []
        for key in ("startid", "endid"):
            node = _whole(props.get(key), f"{where}.properties.{key}")
            if node not in nodes:
                raise MemoGuardError(f"{where}.properties.{key}: edge {edge_id} names node {node}, which is not "
                                     f"in the graph")
            ends.append(node)
        cost = props.get("cost")
        if cost is not None and (isinstance(cost, bool) or not isinstance(cost, (int, float))
                                 or not math.isfinite(cost) or cost < 0):
            raise MemoGuardError(f"{where}.properties.cost: expected a number >= 0, got {quoted(cost)}")
        if ends[0] == ends[1]:
            loops.append(f"{edge_id} ({ends[0]}→{ends[0]})")
            continue
        if _bends(feature["geometry"]):
            bent.append(f"{edge_id} ({ends[0]}→{ends[1]})")
        edges.append(RouteEdge(edge_id, ends[0], ends[1], None if cost is None else float(cost),
                               MappingProxyType(dict(props.get("metadata", {})))))
    shared = [f"{i} (×{n})" for i, n in sorted(uses.items()) if n > 1]
    if shared:
        warnings.append(f"edge ids {bounded(shared)}: used by more than one edge; each edge is kept (named by its "
                        f"ends where it matters)")
    if loops:
        warnings.append(f"edges {bounded(loops)}: from a node to itself; dropped")
    if bent:
        warnings.append(f"edges {bounded(bent)}: drawn with bends; each lane is the straight segment between its "
                        f"nodes")
    return edges


def _bends(geometry: dict) -> bool:
    """Whether an edge's drawn line is more than one straight stroke."""
    coords = geometry.get("coordinates")
    if geometry["type"] == "MultiLineString":
        return not isinstance(coords, list) or len(coords) != 1 or _bends({"type": "LineString",
                                                                          "coordinates": coords[0]})
    return isinstance(coords, list) and len(coords) > 2


# --- quirks --------------------------------------------------------------------------------------
def _merge_close(nodes: dict[int, RouteNode], edges: list[RouteEdge], spacing_m: float,
                 warnings: list[str]) -> tuple[dict[int, RouteNode], list[RouteEdge]]:
    """Waypoints closer than `spacing_m` (transitively) become the one of lowest id; edges follow it."""
    ids = sorted(nodes)
    keep = {n: n for n in ids}

    def root(n: int) -> int:
        while keep[n] != n:
            n = keep[n]
        return n

    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            if math.dist(nodes[a].position, nodes[b].position) < spacing_m:
                ra, rb = root(a), root(b)
                keep[max(ra, rb)] = min(ra, rb)
    into = {n: root(n) for n in ids}
    groups: dict[int, list[int]] = defaultdict(list)
    for n in ids:
        if into[n] != n:
            groups[into[n]].append(n)
    if not groups:
        return nodes, edges
    rewired, dropped = [], defaultdict(list)
    for e in edges:
        start, end = into[e.start], into[e.end]
        if start == end:
            dropped[start].append(str(e.id))
        else:
            rewired.append(RouteEdge(e.id, start, end, e.cost, e.metadata))
    for kept, merged in groups.items():
        apart = max(math.dist(nodes[kept].position, nodes[m].position) for m in merged)
        lost = [str(m) for m in merged if nodes[m].metadata]
        warnings.append(
            f"nodes {bounded(merged)} merged into node {kept}: within {apart:.2f} m of it, closer than "
            f"min_waypoint_spacing_m {spacing_m:g} m; their edges now end at node {kept}"
            + (f", the edges {bounded(dropped[kept])} between them dropped" if dropped[kept] else "")
            + (f", the metadata of nodes {bounded(lost)} dropped" if lost else ""))
    return {n: node for n, node in nodes.items() if into[n] == n}, rewired


def _corridors(edges: list[RouteEdge], warnings: list[str]) -> tuple[tuple[int, int], ...]:
    """One undirected corridor per connected pair; one-way and repeated edges are said."""
    directions: dict[tuple[int, int], list[RouteEdge]] = defaultdict(list)
    for e in edges:
        directions[e.start, e.end].append(e)
    repeated = [f"{_ids(run)} ({a}→{b})" for (a, b), run in sorted(directions.items()) if len(run) > 1]
    if repeated:
        warnings.append(f"edges {bounded(repeated)}: repeat an edge in the same direction; one corridor each")
    one_way = [f"{run[0].id} ({a}→{b})" for (a, b), run in sorted(directions.items()) if (b, a) not in directions]
    if one_way:
        warnings.append(f"edges {bounded(one_way)}: one-way; kept as two-way corridors (MemoGuard's corridors are "
                        f"undirected)")
    return tuple(sorted({(min(a, b), max(a, b)) for a, b in directions}))


def _ids(run: list[RouteEdge]) -> str:
    """`10006/10009`, or `10006 ×2` for one id repeated."""
    ids = sorted({e.id for e in run})
    return f"{ids[0]} ×{len(run)}" if len(ids) == 1 else "/".join(map(str, ids))


def _check_connected(nodes: Mapping[int, RouteNode], corridors: tuple[tuple[int, int], ...]) -> None:
    if not corridors:
        raise MemoGuardError("features: no edges between two different nodes (LineString features)")
    graph = nx.Graph(corridors)
    graph.add_nodes_from(nodes)
    first = min(nodes)
    apart = sorted(set(nodes) - nx.node_connected_component(graph, first))
    if apart:
        raise MemoGuardError(f"edges: the graph is disconnected: nodes {bounded(apart)} cannot be reached from "
                             f"node {first}")
