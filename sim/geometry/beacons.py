"""Localization beacons for a site: placed on the occupancy grid's walls until every lane sees enough.

The coverage rule is the generated layouts' (`LayoutConfig`): every node and every lane sample point
(every `SiteConfig.coverage_step_m`) has at least `min_beacons` beacons within `coverage_range_m`.
On a real map a beacon must also be in sight: the straight line from the point to the wall face the
beacon is mounted behind crosses only free cells.

Candidates are the grid's wall faces (an edge between a free and an obstacle cell), thinned to one per
`coverage_step_m / 2` lattice square and facing direction; a beacon sits 0.05 m behind its face (inside the
obstacle), or in the obstacle cell's centre where the obstacle is thinner than that. Placement is
greedy and deterministic: sample points are taken most constrained first (fewest candidates in sight
and range; ties in order: each lane from its start, then the nodes in the mapping's order), so a
corner or a cross aisle is served before the easy stretches take its few candidates by the spacing
rule; while one sees too few beacons, the visible candidate that serves the most
still-uncovered sample points is added (ties: the nearer one), preferring candidates at least
`beacon_offset_m` off every lane centre line (so near_zero visibility sees none from a lane; in a
narrower aisle only its own walls may be in sight, and then they are used). Beacons keep
`beacon_spacing_m / 2` apart.

A point that no wall can serve (mid-hall, farther than the range from any wall) gets a free-standing
beacon post: the free cell nearest to it, in sight, within range, at least `beacon_offset_m` off every
lane centre line and node. Where lanes mesh too densely for a post (a derived graph across a hall of
pillars), the point takes the wall candidate in sight farthest from every beacon placed, closer than the
spacing but at least `beacon_spacing_m / 4` from each (closer, two fixes would be one). A point that
cannot get even that is refused in one line naming it.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import OccupancyGrid, Point

BEHIND_FACE_M = 0.05
"""How far behind its wall face a beacon is mounted (as in the generated layouts' walls)."""


def place_beacons(grid: OccupancyGrid, positions: Mapping[str, Point], lanes: Sequence[tuple[Point, Point]],
                  cfg: SiteConfig = SiteConfig()) -> tuple[Point, ...]:
    """Beacons covering every node and lane of the site (rules in the module docstring)."""
    from scipy.spatial import cKDTree  # only the site's physical world needs the placement

    samples = _samples(positions, lanes, cfg)
    if not len(samples):
        return ()
    sample_tree = cKDTree(samples)
    seg = np.array([[a[0], a[1], b[0], b[1]] for a, b in lanes], float).reshape(-1, 4)
    nodes = np.array(list(positions.values()), float).reshape(-1, 2)
    beacon, face = _candidates(grid, cfg)
    near = sample_tree.query(beacon, distance_upper_bound=cfg.coverage_range_m)[0] <= cfg.coverage_range_m
    beacon, face = beacon[near], face[near]
    far = _lane_distance(beacon, seg, nodes) >= cfg.beacon_offset_m
    by_sample = cKDTree(beacon).query_ball_point(samples, cfg.coverage_range_m) if len(beacon) else \
        [[] for _ in samples]
    s_idx = np.repeat(np.arange(len(samples)), [len(c) for c in by_sample])
    c_idx = np.fromiter((c for cs in by_sample for c in cs), np.int64, len(s_idx))
    seen = _in_sight(grid, samples[s_idx], face[c_idx])
    s_idx, c_idx = s_idx[seen], c_idx[seen]
    sample_cands = _groups(s_idx, c_idx, len(samples))
    cand_samples = _groups(c_idx, s_idx, len(beacon))

    need = np.full(len(samples), cfg.min_beacons)
    score = np.bincount(c_idx, minlength=len(beacon))  # still-uncovered sample points each candidate serves
    usable = np.ones(len(beacon), bool)
    chosen: list[Point] = []
    spacing = cfg.beacon_spacing_m / 2
    tree = cKDTree(beacon) if len(beacon) else None

    def serve(served: np.ndarray) -> None:
        need[served] -= 1
        for s in served[need[served] == 0].tolist():
            np.subtract.at(score, sample_cands[s], 1)

    def add(point: np.ndarray, served: np.ndarray) -> None:
        chosen.append((float(point[0]), float(point[1])))
        serve(served)
        if tree is not None:
            usable[tree.query_ball_point(point, spacing)] = False

    options = np.array([len(c) for c in sample_cands])
    for s in np.lexsort((np.arange(len(samples)), options)).tolist():
        while need[s] > 0:
            cands = sample_cands[s][usable[sample_cands[s]]]
            if len(cands) and far[cands].any():
                cands = cands[far[cands]]
            if len(cands):
                dist = np.hypot(*(beacon[cands] - samples[s]).T)
                best = cands[np.lexsort((dist, -score[cands]))[0]]
            else:
                post = _post(grid, samples[s], chosen, seg, nodes, cfg)
                if post is not None:
                    around = np.array(sample_tree.query_ball_point(post, cfg.coverage_range_m), np.int64)
                    around = around[need[around] > 0]
                    around = around[_in_sight(grid, samples[around], np.broadcast_to(post, (len(around), 2)), True)]
                    add(post, np.union1d(around, [s]))
                    continue
                best = _spread(beacon, sample_cands[s], chosen, cfg)
                if best is None:
                    x, y = samples[s]
                    raise MemoGuardError(
                        f"beacons: the point ({x:.2f}, {y:.2f}) sees {cfg.min_beacons - need[s]} of the "
                        f"{cfg.min_beacons} beacons it needs within {cfg.coverage_range_m} m, and neither a beacon "
                        f"post nor a wall {cfg.beacon_spacing_m / 4} m from the others can add one")
            served = cand_samples[best]
            add(beacon[best], served[need[served] > 0])
    return tuple(chosen)


def _samples(positions: Mapping[str, Point], lanes: Sequence[tuple[Point, Point]], cfg: SiteConfig) -> np.ndarray:
    """(S, 2): every lane's points from start to end, at most `coverage_step_m` apart, then every node (lane
    by lane first, so each choice serves neighbours that are still to come)."""
    pts = []
    for a, b in lanes:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, math.ceil(np.linalg.norm(b - a) / cfg.coverage_step_m) + 1)
        pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    pts.append(np.array(list(positions.values()), float).reshape(-1, 2))
    return np.concatenate(pts)


def _candidates(grid: OccupancyGrid, cfg: SiteConfig) -> tuple[np.ndarray, np.ndarray]:
    """(beacon points, face points): one wall face per `coverage_step_m / 2` lattice square and facing."""
    free = np.pad(grid.free, 1, constant_values=False)
    inner = free[1:-1, 1:-1]
    res = grid.resolution
    beacons, faces, keys = [], [], []
    for k, (dr, dc) in enumerate(((0, 1), (1, 0), (0, -1), (-1, 0))):
        rows, cols = np.nonzero(inner & ~free[1 + dr:free.shape[0] - 1 + dr, 1 + dc:free.shape[1] - 1 + dc])
        u = (cols + 0.5 + dc / 2) * res
        v = (rows + 0.5 + dr / 2) * res
        deep_u, deep_v = u + dc * BEHIND_FACE_M, v + dr * BEHIND_FACE_M
        deep_col, deep_row = np.floor(deep_u / res).astype(int), np.floor(deep_v / res).astype(int)
        inside = (deep_row >= 0) & (deep_row < grid.rows) & (deep_col >= 0) & (deep_col < grid.cols)
        solid = ~inside.copy()
        solid[inside] = ~grid.free[deep_row[inside], deep_col[inside]]
        behind = np.where(solid, BEHIND_FACE_M, res / 2)  # thinner obstacle: its own cell's centre
        faces.append(_world(grid, u, v))
        beacons.append(_world(grid, u + dc * behind, v + dr * behind))
        step = cfg.coverage_step_m / 2
        keys.append(np.stack((np.floor(u / step), np.floor(v / step), np.full(len(u), k)), axis=1))
    face, beacon, key = np.concatenate(faces), np.concatenate(beacons), np.concatenate(keys)
    if not len(key):
        return beacon, face
    first = np.sort(np.unique(key, axis=0, return_index=True)[1])
    return beacon[first], face[first]


def _world(grid: OccupancyGrid, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(grid.origin[2]), math.sin(grid.origin[2])
    return np.stack((grid.origin[0] + c * u - s * v, grid.origin[1] + s * u + c * v), axis=1)


def _lane_distance(points: np.ndarray, seg: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to the nearest lane centre line or node."""
    best = np.full(len(points), np.inf)
    for x0, y0, x1, y1 in seg.tolist():
        dx, dy = x1 - x0, y1 - y0
        t = np.clip(((points[:, 0] - x0) * dx + (points[:, 1] - y0) * dy) / max(dx * dx + dy * dy, 1e-12), 0, 1)
        best = np.minimum(best, np.hypot(points[:, 0] - x0 - t * dx, points[:, 1] - y0 - t * dy))
    if len(nodes):
        best = np.minimum(best, np.hypot(*(points[:, None] - nodes[None]).transpose(2, 0, 1)).min(axis=1))
    return best


def _in_sight(grid: OccupancyGrid, start: np.ndarray, end: np.ndarray, with_end: bool = False) -> np.ndarray:
    """(N,) bool: the segments start -> end cross only free cells (the end point itself, on a wall face,
    excluded unless `with_end`: the test stops a quarter cell short of it).

    Sphere tracing on the grid's clearance: from a point, the ball of its cell's clearance less half a
    cell diagonal is free, so the march jumps that far, and never less than half a cell (as dense
    sampling every half cell would), so open halls cost a few steps and grazing lines no more."""
    n = len(start)
    out = np.zeros(n, bool)
    if not n:
        return out
    res = grid.resolution
    delta = end - start
    length = np.hypot(delta[:, 0], delta[:, 1])
    stop = length if with_end else np.maximum(length - res / 4, 0.0)
    unit = delta / np.maximum(length, 1e-12)[:, None]
    c, s = math.cos(grid.origin[2]), math.sin(grid.origin[2])
    ox, oy = start[:, 0] - grid.origin[0], start[:, 1] - grid.origin[1]
    free, clear = grid.free, grid.clearance
    active = np.arange(n)
    t = np.zeros(n)
    while len(active):
        tc = np.minimum(t[active], stop[active])
        x = ox[active] + tc * unit[active, 0]
        y = oy[active] + tc * unit[active, 1]
        col = np.floor((c * x + s * y) / res).astype(np.int64)
        row = np.floor((-s * x + c * y) / res).astype(np.int64)
        ok = (row >= 0) & (row < grid.rows) & (col >= 0) & (col < grid.cols)
        ok[ok] = free[row[ok], col[ok]]
        active, row, col = active[ok], row[ok], col[ok]
        done = t[active] >= stop[active]
        out[active[done]] = True
        active, row, col = active[~done], row[~done], col[~done]
        t[active] += np.maximum(clear[row, col] - res * 0.7072, res / 2)
    return out


def _groups(keys: np.ndarray, values: np.ndarray, count: int) -> list[np.ndarray]:
    """values grouped by key (0..count-1), each group ascending."""
    order = np.lexsort((values, keys))
    bounds = np.searchsorted(keys[order], np.arange(count + 1))
    vals = values[order]
    return [vals[bounds[i]:bounds[i + 1]] for i in range(count)]


def _spread(beacon: np.ndarray, cands: np.ndarray, chosen: list[Point], cfg: SiteConfig) -> int | None:
    """Of candidates `cands` (in sight, all within the spacing of a placed beacon), the one farthest from
    every placed beacon, if at least `beacon_spacing_m / 4` from each; else None."""
    if not len(cands) or not chosen:
        return None
    placed = np.array(chosen, float)
    gap = np.hypot(*(beacon[cands][:, None] - placed[None]).transpose(2, 0, 1)).min(axis=1)
    best = int(np.argmax(gap))  # the first of equals: candidates are in index order
    return int(cands[best]) if gap[best] >= cfg.beacon_spacing_m / 4 else None


def _post(grid: OccupancyGrid, p: np.ndarray, chosen: list[Point], seg: np.ndarray, nodes: np.ndarray,
          cfg: SiteConfig) -> np.ndarray | None:
    """A beacon post for point `p`: the nearest free cell centre in sight and in range, `beacon_offset_m` off
    every lane and node, `beacon_spacing_m / 2` from every beacon; None when there is none."""
    res, reach = grid.resolution, cfg.coverage_range_m
    u, v = grid.to_grid(float(p[0]), float(p[1]))
    r0, r1 = max(0, math.floor((v - reach) / res)), min(grid.rows, math.ceil((v + reach) / res) + 1)
    c0, c1 = max(0, math.floor((u - reach) / res)), min(grid.cols, math.ceil((u + reach) / res) + 1)
    rows, cols = np.nonzero(grid.free[r0:r1, c0:c1])
    pts = _world(grid, (cols + c0 + 0.5) * res, (rows + r0 + 0.5) * res)
    dist = np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1])
    order = np.flatnonzero(dist <= reach)
    order = order[np.argsort(dist[order], kind="stable")]
    lanes = seg[_lane_distance_to(seg, p) <= reach + cfg.beacon_offset_m] if len(seg) else seg
    beacons = np.array(chosen, float).reshape(-1, 2)
    for lo in range(0, len(order), 2048):
        batch = order[lo:lo + 2048]
        batch = batch[_lane_distance(pts[batch], lanes, nodes) >= cfg.beacon_offset_m]
        if len(beacons) and len(batch):
            gap = np.hypot(*(pts[batch][:, None] - beacons[None]).transpose(2, 0, 1)).min(axis=1)
            batch = batch[gap >= cfg.beacon_spacing_m / 2]
        sight = _in_sight(grid, np.broadcast_to(p, (len(batch), 2)), pts[batch], True)
        if sight.any():
            return pts[batch[int(np.argmax(sight))]]
    return None


def _lane_distance_to(seg: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(L,) distance from point `p` to each lane segment."""
    d = seg[:, 2:] - seg[:, :2]
    t = np.clip(((p - seg[:, :2]) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
    return np.hypot(*(seg[:, :2] + t[:, None] * d - p).T)
