"""A route graph derived from the occupancy grid alone, for a site that has none.

Free space is eroded by the clearance the importer requires of every waypoint and lane, and only its largest
connected part is kept (the others are named in a warning: the robot cannot reach them). Its skeleton
(`sim.sites.skeleton`) gives junctions and dead ends; an open region (`DeriveConfig.room_clearance_m` of
clearance over `min_room_area_m2`) becomes one room node near its centre, the skeleton's nodes inside it
folded in. Short dead-end branches are pruned, nodes closer than the importer's waypoint spacing merged, and
each branch cut at waypoints until every lane is straight, free at the robot's width (the grid's segment
clearance, as the importer checks it) and no longer than `max_corridor_m`. Where a place the robot fits is
still farther than `coverage_m` from every node, a waypoint is added there and joined by a straight free lane.

The result is a Nav2 Route Server document, read back by the same reader as a user's `--graph` file, so a
derived graph passes the importer's own checks. Everything is ordered by pixel and by position, never by a
set's or dict's order: the same map and settings give the same bytes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np

from memoguard.errors import MemoGuardError, bounded
from memoguard.sim.geometry.derive_config import DERIVE_FLAGS, DeriveConfig
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import OccupancyGrid
from memoguard.sim.sites.skeleton import pad_index, skeleton_graph, thin, unpad_index

PRIORITY = ("room", "junction", "dead_end", "waypoint")
"""Which node a merge keeps, first to last; also the order the counts are said in."""
EDGE_ID_BASE = 10000
"""Edge ids start here, as in Nav2's sample graphs (apart from the node ids)."""
LOOP_CUTS = 2
"""A loop's lanes: cut once at its far point, then each half once more (a triangle, not one lane twice)."""
CRS = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3857"}}
"""What Nav2's sample graphs declare (their coordinates are map-frame metres all the same)."""


@dataclass
class _Node:
    kind: str
    pixel: int
    """Flat index into the grid padded by one cell (`sim.sites.skeleton`)."""


class _NoCut(Exception):
    """A branch that cannot be cut into straight free lanes with its waypoints spaced apart."""


def derive_route_graph(grid: OccupancyGrid, name: str, site: SiteConfig = SiteConfig(),
                       cfg: DeriveConfig = DeriveConfig(), decimals: int = 3) -> dict[str, Any]:
    """The Route Server document (a GeoJSON FeatureCollection) of the graph derived from `grid`; positions are
    rounded to `decimals` (as the importer writes them) before any check."""
    return _Derivation(grid, site, cfg, decimals).document(name)


def graph_text(doc: dict[str, Any]) -> str:
    """The document as its file: one feature a line, so a person can read and edit it."""
    features = ",\n".join("  " + json.dumps(f, ensure_ascii=False) for f in doc["features"])
    head = {k: v for k, v in doc.items() if k != "features"}
    return json.dumps(head, ensure_ascii=False, indent=1)[:-2] + ',\n "features": [\n' + features + "\n ]\n}\n"


def clearance_of(site: SiteConfig, cfg: DeriveConfig) -> float:
    """The erosion: `cfg.clearance_m`, or what the importer requires; less than that is refused (as is a setting
    that is not a positive number)."""
    for flag, field, *_ in DERIVE_FLAGS:
        value = getattr(cfg, field)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise MemoGuardError(f"{flag}: expected a positive number, got {value:g}")
    need = site.lane_clearance_m if cfg.clearance_m is None else cfg.clearance_m
    if not need >= site.lane_clearance_m:
        raise MemoGuardError(f"--clearance: {need:g} m is less than the {site.lane_clearance_m:g} m the importer "
                             f"requires of every waypoint and lane (robot_half_width_m + lane_margin_m)")
    return need


class _Derivation:
    def __init__(self, grid: OccupancyGrid, site: SiteConfig, cfg: DeriveConfig, decimals: int):
        from scipy import ndimage

        self.grid, self.site, self.cfg, self.decimals = grid, site, cfg, decimals
        self.need = clearance_of(site, cfg)
        self.res = grid.resolution
        self.width = grid.cols + 2
        self.clear = grid.clearance
        self.warnings: list[str] = []
        labels, count = ndimage.label(self.clear >= self.need, structure=np.ones((3, 3), bool))
        if count == 0:
            raise MemoGuardError(f"no free space where the robot fits ({self.need:g} m clearance): no route graph "
                                 f"can be derived")
        areas = np.bincount(labels.ravel())[1:] * self.res ** 2
        keep = int(np.argmax(areas)) + 1
        self.kept = labels == keep
        self._say_left_out(labels, areas, keep)
        self.nodes: dict[int, _Node] = {}
        self.edges: list[tuple[int, int, np.ndarray]] = []
        self._skeleton()
        self._prune_spurs()
        self._place_dead_ends()
        self._merge_close()
        self.lanes: set[tuple[int, int]] = set()
        self._cut_branches()
        self._fill()
        self._keep_connected()

    # --- pixels and positions ------------------------------------------------------------------
    def cell(self, pixels) -> tuple[np.ndarray, np.ndarray]:
        return unpad_index(pixels, self.width)

    def xy(self, pixels) -> np.ndarray:
        """(n, 2) map-frame positions of the cells' centres, rounded as written."""
        rows, cols = self.cell(pixels)
        u, v = (cols + 0.5) * self.res, (rows + 0.5) * self.res
        c, s = math.cos(self.grid.origin[2]), math.sin(self.grid.origin[2])
        x, y = self.grid.origin[0] + c * u - s * v, self.grid.origin[1] + s * u + c * v
        return np.round(np.stack((x, y), axis=1), self.decimals)

    def position(self, node: int) -> tuple[float, float]:
        x, y = self.xy([self.nodes[node].pixel])[0]
        return float(x), float(y)

    def free(self, p, q) -> bool:
        """The straight lane p-q at the importer's clearance, as `sim.sites.lanes` checks it."""
        return self.grid.segment_clearance((float(p[0]), float(p[1])), (float(q[0]), float(q[1]))) >= self.need

    def arc(self, pixels: np.ndarray) -> np.ndarray:
        """Cumulative length (m) along a pixel chain."""
        rows, cols = self.cell(pixels)
        steps = np.hypot(np.diff(rows), np.diff(cols)) * self.res
        return np.r_[0.0, np.cumsum(steps)]

    # --- reachable free space ------------------------------------------------------------------
    def _say_left_out(self, labels: np.ndarray, areas: np.ndarray, keep: int) -> None:
        from scipy import ndimage

        others = [k for k in range(1, len(areas) + 1) if k != keep]
        if not others:
            return
        centres = ndimage.maximum_position(self.clear, labels, others)
        regions = sorted(((areas[k - 1], self.grid.cell_centre(*centre)) for k, centre in zip(others, centres)),
                         key=lambda r: (-r[0], r[1]))
        named = [f"({x:.1f}, {y:.1f}) {area:.1f} m²" for area, (x, y) in regions]
        self.warnings.append(f"{len(named)} free regions cannot be reached from the largest one at "
                             f"{self.need:g} m clearance and get no nodes: {bounded(named)}")

    # --- the skeleton's nodes and branches -----------------------------------------------------
    def _skeleton(self) -> None:
        skel = thin(self.kept)
        rooms = self._rooms(skel)
        graph = skeleton_graph(skel, self.clear, tuple(anchor for anchor, _ in rooms))
        kind = {"junction": "junction", "dead_end": "dead_end", "marked": "waypoint"}
        self.nodes = {n: _Node(kind[k], p) for n, (k, p) in enumerate(zip(graph.kinds, graph.nodes))}
        self.edges = [(b.a, b.b, np.array(b.pixels, dtype=np.int64)) for b in graph.branches]
        for node, (_, region) in zip(graph.marked, rooms):
            if node in self.nodes and self.nodes[node].kind != "room":
                self.nodes[node].kind = "room"
                self._contract(node, {node} | {n for n, v in self.nodes.items() if region[self.cell([v.pixel])][0]})

    def _rooms(self, skel: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """(the skeleton pixel nearest its centre, its region) of each room, in pixel order."""
        from scipy import ndimage

        core = self.kept & (self.clear >= self.cfg.room_clearance_m)
        core_labels, count = ndimage.label(core, structure=np.ones((3, 3), bool))
        if count == 0:
            return []
        dist, (near_r, near_c) = ndimage.distance_transform_edt(~core, return_indices=True)
        region_labels = np.where(self.kept & (dist * self.res <= self.cfg.room_clearance_m),
                                 core_labels[near_r, near_c], 0)
        rooms = []
        for k, box in enumerate(ndimage.find_objects(region_labels), start=1):
            if box is None:
                continue
            region = region_labels[box] == k
            if region.sum() * self.res ** 2 < self.cfg.min_room_area_m2:
                continue
            rows, cols = np.nonzero(core_labels[box] == k)
            centre = np.argmin(np.hypot(rows - rows.mean(), cols - cols.mean()))
            cr, cc = rows[centre], cols[centre]
            rr, rc = np.nonzero(region)
            if np.hypot(rr - cr, rc - cc).max() * self.res > self.cfg.max_room_radius_m:
                continue  # a hall: its skeleton and the coverage fill place its nodes
            sr, sc = np.nonzero(skel[box] & region)
            if sr.size == 0:
                continue
            best = np.lexsort((sc, sr, np.hypot(sr - cr, sc - cc)))[0]
            full = np.zeros(self.kept.shape, dtype=bool)
            full[box] = region
            rooms.append((int(pad_index(sr[best] + box[0].start, sc[best] + box[1].start, self.width)), full))
        return sorted(rooms, key=lambda r: r[0])

    def _degree(self) -> dict[int, int]:
        degree = {n: 0 for n in self.nodes}
        for a, b, _ in self.edges:
            degree[a] += 1
            degree[b] += 1
        return degree

    def _contract(self, keep: int, group: set[int]) -> None:
        """Fold the nodes of `group` reached from `keep` through branches inside it into `keep`: each branch
        leaving them now starts at `keep`, along the skeleton from it."""
        inside = nx.Graph()
        inside.add_node(keep)
        chain: dict[tuple[int, int], np.ndarray] = {}
        for a, b, pixels in self.edges:
            if a in group and b in group and a != b:
                length = float(self.arc(pixels)[-1])
                if not inside.has_edge(a, b) or inside[a][b]["w"] > length:
                    inside.add_edge(a, b, w=length)
                    chain[a, b], chain[b, a] = pixels, pixels[::-1]
        paths = nx.single_source_dijkstra_path(inside, keep, weight="w")
        members = set(paths)
        if members == {keep}:
            return
        edges = []
        for a, b, pixels in self.edges:
            if a in members and b in members:
                continue
            if a in members:
                pixels = np.concatenate([*(chain[p][:-1] for p in zip(paths[a], paths[a][1:])), pixels])
                a = keep
            if b in members:
                back = paths[b][::-1]
                pixels = np.concatenate([pixels, *(chain[p][1:] for p in zip(back, back[1:]))])
                b = keep
            edges.append((a, b, pixels))
        self.edges = edges
        for n in members - {keep}:
            del self.nodes[n]

    def _prune_spurs(self) -> None:
        """Drop dead-end branches shorter than `spur_m` off a junction; a junction left with two branches is
        a bend, not a node."""
        changed = True
        while changed:
            changed = False
            degree = self._degree()
            for i, (a, b, pixels) in enumerate(self.edges):
                for end, other in ((a, b), (b, a)):
                    if (self.nodes[end].kind == "dead_end" and degree[end] == 1 and degree[other] >= 3
                            and self.arc(pixels)[-1] < self.cfg.spur_m):
                        del self.edges[i]
                        del self.nodes[end]
                        changed = True
                        break
                if changed:
                    break
            if not changed:
                changed = self._dissolve_bends()

    def _dissolve_bends(self) -> bool:
        degree = self._degree()
        for n in sorted(self.nodes):
            if self.nodes[n].kind != "junction" or degree[n] != 2:
                continue
            ends = [i for i, (a, b, _) in enumerate(self.edges) if n in (a, b)]
            if len(ends) != 2:
                continue  # a loop from the node to itself keeps it
            (a1, b1, p1), (a2, b2, p2) = (self.edges[i] for i in ends)
            first = p1 if b1 == n else p1[::-1]
            second = p2 if a2 == n else p2[::-1]
            start, end = (a1 if b1 == n else b1), (b2 if a2 == n else a2)
            self.edges = [e for i, e in enumerate(self.edges) if i not in ends]
            self.edges.append((start, end, np.concatenate([first, second[1:]])))
            del self.nodes[n]
            return True
        return False

    def _place_dead_ends(self) -> None:
        """A dead end moves back along its branch to where the robot can turn in place, if that is within
        the branch's first half."""
        degree = self._degree()
        for i, (a, b, pixels) in enumerate(self.edges):
            for end, forward in ((a, True), (b, False)):
                if self.nodes[end].kind != "dead_end" or degree[end] != 1:
                    continue
                chain = pixels if forward else pixels[::-1]
                half = self.cell(chain[:len(chain) // 2 + 1])
                roomy = np.flatnonzero(self.clear[half] >= self.site.robot_turn_radius_m)
                if roomy.size and roomy[0] > 0:
                    chain = chain[roomy[0]:]
                    self.nodes[end].pixel = int(chain[0])
                    pixels = chain if forward else chain[::-1]
                    self.edges[i] = (a, b, pixels)

    def _merge_close(self) -> None:
        """Nodes joined by a branch and closer than the importer's waypoint spacing become the one that ranks
        first (room, junction, dead end, waypoint; then clearance, then pixel)."""
        spacing = self.site.min_waypoint_spacing_m
        while True:
            close = []
            for a, b, _ in self.edges:
                if a != b:
                    gap = math.dist(self.position(a), self.position(b))
                    if gap < spacing:
                        close.append((gap, min(a, b), max(a, b)))
            if not close:
                return
            _, a, b = min(close)
            keep = min((a, b), key=self._rank)
            self._contract(keep, {a, b})

    def _rank(self, n: int) -> tuple:
        node = self.nodes[n]
        return PRIORITY.index(node.kind), -float(self.clear[self.cell([node.pixel])][0]), node.pixel

    # --- straight lanes ------------------------------------------------------------------------
    def _cut_branches(self) -> None:
        """Each branch as straight free lanes no longer than `max_corridor_m`, cut at waypoints on it."""
        placed = {n: self.position(n) for n in self.nodes}
        order = sorted(range(len(self.edges)), key=lambda i: (placed[self.edges[i][0]], placed[self.edges[i][1]],
                                                              len(self.edges[i][2])))
        dropped = []
        for i in order:
            a, b, pixels = self.edges[i]
            points = self.xy(pixels)
            arc = self.arc(pixels)
            roomy = self.clear[self.cell(pixels)] >= self.site.robot_turn_radius_m
            taken = np.array(list(placed.values()))
            try:
                cuts = self._cuts(points, arc, roomy, 0, len(pixels) - 1, LOOP_CUTS if a == b else 0, taken)
            except _NoCut:
                if a != b:  # a loop too small to cut joins nothing the graph lacks
                    dropped.append(f"{self._where(a)}-{self._where(b)}")
                continue
            chain = [a]
            for k in cuts:
                n = max(self.nodes) + 1
                self.nodes[n] = _Node("waypoint", int(pixels[k]))
                placed[n] = self.position(n)
                chain.append(n)
            chain.append(b)
            self.lanes |= {(min(p), max(p)) for p in zip(chain, chain[1:]) if p[0] != p[1]}
        if dropped:
            self.warnings.append(f"skeleton branches {bounded(dropped)}: bend too close to their ends for straight "
                                 f"lanes with waypoints {self.site.min_waypoint_spacing_m:g} m apart; left out")

    def _cuts(self, points: np.ndarray, arc: np.ndarray, roomy: np.ndarray, i: int, j: int, forced: int,
              taken: np.ndarray) -> list[int]:
        """Indices strictly between i and j at which the chain is cut (none when i-j is already a good lane);
        `forced` levels of cuts are made whatever (a loop: two lanes from a node back to itself would be one).
        A cut moves up to the waypoint spacing along the chain to where the robot can turn in place (`roomy`),
        if a bend's two lanes stay free there."""
        chord = math.dist(points[i], points[j])
        long = arc[j] - arc[i] > self.cfg.max_corridor_m
        bad = long or not self.free(points[i], points[j])
        if not (forced or bad):
            return []
        inner = np.arange(i + 1, j)
        spacing = self.site.min_waypoint_spacing_m
        ok = inner[(np.hypot(*(points[inner] - points[i]).T) >= spacing)
                   & (np.hypot(*(points[inner] - points[j]).T) >= spacing)]
        if ok.size and taken.size:
            ok = ok[np.hypot(points[ok, None, 0] - taken[None, :, 0],
                             points[ok, None, 1] - taken[None, :, 1]).min(axis=1) >= spacing]
        if ok.size == 0:
            if bad or chord == 0:
                raise _NoCut
            return []
        if forced:
            want = int(ok[np.argmax(np.hypot(*(points[ok] - points[i]).T))])
        elif long:
            pieces = math.ceil((arc[j] - arc[i]) / self.cfg.max_corridor_m)
            target = arc[i] + (arc[j] - arc[i]) * (pieces // 2) / pieces
            want = int(ok[np.argmin(np.abs(arc[ok] - target))])
        else:  # the point farthest off the straight line: where the corridor bends
            (x0, y0), (x1, y1) = points[i], points[j]
            off = np.abs((x1 - x0) * (points[ok, 1] - y0) - (y1 - y0) * (points[ok, 0] - x0))
            want = int(ok[np.argmax(off)])
        if not roomy[want]:
            near = ok[roomy[ok] & (np.abs(arc[ok] - arc[want]) <= self.site.min_waypoint_spacing_m)]
            for k in near[np.argsort(np.abs(arc[near] - arc[want]), kind="stable")]:
                if long or forced or (self.free(points[i], points[k]) and self.free(points[k], points[j])):
                    want = int(k)
                    break
        taken = np.vstack([taken, points[want]])
        before = self._cuts(points, arc, roomy, i, want, max(forced - 1, 0), taken)
        taken = np.vstack([taken, points[before]]) if before else taken
        return before + [want] + self._cuts(points, arc, roomy, want, j, max(forced - 1, 0), taken)

    def _where(self, n: int) -> str:
        x, y = self.position(n)
        return f"({x:.1f}, {y:.1f})"

    # --- coverage ------------------------------------------------------------------------------
    def _fill(self) -> None:
        """Waypoints where a place the robot fits is farther than `coverage_m` from every node, each joined to
        the nearest node it has a straight free lane to (crossing no lane, no longer than `max_corridor_m`)."""
        from scipy import ndimage

        cfg, res = self.cfg, self.res
        fits, _ = ndimage.label(self.clear >= self.site.robot_half_width_m, structure=np.ones((3, 3), bool))
        target = np.isin(fits, np.unique(fits[self.kept]))
        seeds = np.ones(self.kept.shape, dtype=bool)
        rows, cols = self.cell([v.pixel for v in self.nodes.values()])
        seeds[rows, cols] = False
        dist = ndimage.distance_transform_edt(seeds) * res
        reach = cfg.coverage_m / 2 / res
        unreached = []
        added = 0
        while added < cfg.max_fill_nodes:
            far = np.where(target, dist, -1.0)
            spot = int(np.argmax(far))
            if far.flat[spot] <= cfg.coverage_m:
                break
            r, c = divmod(spot, self.kept.shape[1])
            box = self._window(r, c, reach)
            near = self.kept[box] & (np.hypot(*np.ogrid[box[0].start - r:box[0].stop - r,
                                                      box[1].start - c:box[1].stop - c]) <= reach)
            node = self._joined(box, near) if near.any() else None
            if node is None:
                unreached.append(self.grid.cell_centre(r, c))
                target[self._window(r, c, reach)] = False
                continue
            added += 1
            nr, nc = self.cell([self.nodes[node].pixel])
            box = self._window(int(nr[0]), int(nc[0]), 2 * cfg.coverage_m / res)
            yy, xx = np.ogrid[box[0].start - nr[0]:box[0].stop - nr[0], box[1].start - nc[0]:box[1].stop - nc[0]]
            dist[box] = np.minimum(dist[box], np.hypot(yy, xx) * res)
        if unreached:
            self.warnings.append(f"places farther than {cfg.coverage_m:g} m from every node (no straight free lane "
                                 f"joins a waypoint there): {bounded(f'({x:.1f}, {y:.1f})' for x, y in unreached)}")

    def _window(self, r: int, c: int, radius: float) -> tuple[slice, slice]:
        k = math.ceil(radius)
        rows, cols = self.kept.shape
        return slice(max(r - k, 0), min(r + k + 1, rows)), slice(max(c - k, 0), min(c + k + 1, cols))

    def _joined(self, box: tuple[slice, slice], near: np.ndarray) -> int | None:
        """A waypoint at the roomiest cell of `near` (inside `box`) joined to the graph, or None if it cannot be."""
        rows, cols = np.nonzero(near)
        rows, cols = rows + box[0].start, cols + box[1].start
        best = np.lexsort((cols, rows, -self.clear[rows, cols]))[0]
        pixel = int(pad_index(rows[best], cols[best], self.width))
        p = self.xy([pixel])[0]
        placed = {n: self.position(n) for n in self.nodes}
        if min(math.dist(p, q) for q in placed.values()) < self.site.min_waypoint_spacing_m:
            return None
        for other in sorted(placed, key=lambda n: (math.dist(p, placed[n]), placed[n])):
            q = placed[other]
            if math.dist(p, q) > self.cfg.max_corridor_m:
                return None
            if self.free(p, q) and not any(_crosses(p, q, placed[a], placed[b]) for a, b in self.lanes
                                           if other not in (a, b)):
                n = max(self.nodes) + 1
                self.nodes[n] = _Node("waypoint", pixel)
                self.lanes.add((min(n, other), max(n, other)))
                return n
        return None

    def _keep_connected(self) -> None:
        """Only the largest connected part of the graph (a branch left out can split it), the rest warned."""
        graph = nx.Graph(list(self.lanes))
        graph.add_nodes_from(self.nodes)
        parts = sorted(nx.connected_components(graph), key=lambda p: (-len(p), min(self.position(n) for n in p)))
        for part in parts[1:]:
            for n in part:
                del self.nodes[n]
        if len(parts) > 1:
            left = sorted(self._where(n) for part in parts[1:] for n in part)
            self.warnings.append(f"nodes {bounded(left)}: cut off from the rest of the graph by the branches left "
                                 f"out; dropped")
        self.lanes = {lane for lane in self.lanes if lane[0] in self.nodes}

    # --- the document --------------------------------------------------------------------------
    def document(self, name: str) -> dict[str, Any]:
        if len(self.nodes) > self.site.max_nodes:
            raise MemoGuardError(f"the derived route graph has {len(self.nodes)} nodes, more than the "
                                 f"{self.site.max_nodes} a site may have; raise --max-corridor or --spur")
        order = sorted(self.nodes, key=lambda n: (self.position(n)[1], self.position(n)[0]))
        ids = {n: i for i, n in enumerate(order)}
        features: list[dict[str, Any]] = []
        for n in order:
            x, y = self.position(n)
            features.append({"type": "Feature",
                             "properties": {"id": ids[n], "metadata": {"name": f"{self.nodes[n].kind}_{ids[n]}"}},
                             "geometry": {"type": "Point", "coordinates": [x, y]}})
        lanes = sorted((min(ids[a], ids[b]), max(ids[a], ids[b])) for a, b in self.lanes)
        edge_id = EDGE_ID_BASE
        for a, b in lanes:
            for start, end in ((a, b), (b, a)):
                coords = [list(self.position(order[start])), list(self.position(order[end]))]
                features.append({"type": "Feature", "properties": {"id": edge_id, "startid": start, "endid": end},
                                 "geometry": {"type": "MultiLineString", "coordinates": [coords]}})
                edge_id += 1
        counts = {kind: sum(v.kind == kind for v in self.nodes.values()) for kind in PRIORITY}
        said = ", ".join(_count(k, kind.replace("_", " ")) for kind, k in counts.items())
        cfg = self.cfg
        settings = (f"derived from the map alone ({said}, {_count(len(lanes), 'lane')}): free space at "
                    f"{self.need:g} m clearance, rooms where the clearance reaches {cfg.room_clearance_m:g} m over at least "
                    f"{cfg.min_room_area_m2:g} m² and at most {cfg.max_room_radius_m:g} m from their centre, "
                    f"dead-end spurs under {cfg.spur_m:g} m pruned, lanes at most {cfg.max_corridor_m:g} m, "
                    f"every place the robot fits within {cfg.coverage_m:g} m of a node")
        return {"type": "FeatureCollection", "name": name, "crs": CRS,
                "memoguard_derived": {"settings": settings, "warnings": self.warnings}, "features": features}


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _crosses(p, q, a, b) -> bool:
    """Whether segments p-q and a-b cross at a point inside both."""
    def side(o, s, t):
        return (s[0] - o[0]) * (t[1] - o[1]) - (s[1] - o[1]) * (t[0] - o[0])
    return side(p, q, a) * side(p, q, b) < 0 and side(a, b, p) * side(a, b, q) < 0
