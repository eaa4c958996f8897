"""place_beacons: every node and lane point sees enough beacons on the grid's walls (or on posts), in sight."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.beacons import place_beacons
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import Cell, OccupancyGrid
from site_files import DEPOT

CFG = SiteConfig()


def grid_of(free: np.ndarray, res: float = 0.05, origin=(0.0, 0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(np.where(free, Cell.FREE, Cell.OCCUPIED).astype(np.uint8), res, origin)


def samples(positions, lanes, cfg: SiteConfig = CFG) -> np.ndarray:
    pts = [np.array(list(positions.values()), float).reshape(-1, 2)]
    for a, b in lanes:
        n = max(2, math.ceil(math.dist(a, b) / cfg.coverage_step_m) + 1)
        pts.append(np.asarray(a) + np.linspace(0, 1, n)[:, None] * (np.asarray(b) - np.asarray(a)))
    return np.concatenate(pts)


def clear_line(grid: OccupancyGrid, p, q, short: float) -> bool:
    """Dense check (every eighth of a cell) that the line p -> q, stopping `short` before q, is free."""
    length = math.dist(p, q)
    n = max(2, math.ceil(length / (grid.resolution / 8)))
    t = np.linspace(0.0, 1.0, n + 1)
    t = t[(1 - t) * length >= short]
    u, v = grid.to_grid(p[0], p[1])
    qu, qv = grid.to_grid(q[0], q[1])
    cols = np.floor((u + t * (qu - u)) / grid.resolution).astype(int)
    rows = np.floor((v + t * (qv - v)) / grid.resolution).astype(int)
    inside = (rows >= 0) & (rows < grid.rows) & (cols >= 0) & (cols < grid.cols)
    return bool(inside.all() and grid.free[rows, cols].all())


def sees(grid: OccupancyGrid, p, beacon) -> bool:
    """p sees the beacon: a free-standing post in a free cell, or the wall face it is mounted behind."""
    if grid.is_free(*beacon):
        return clear_line(grid, p, beacon, 0.0)
    c, s = math.cos(grid.origin[2]), math.sin(grid.origin[2])
    for du, dv in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        for depth in (0.05, grid.resolution / 2):
            face = (beacon[0] - depth * (c * du - s * dv), beacon[1] - depth * (s * du + c * dv))
            if grid.is_free(*(np.asarray(face) - 0.01 * (np.asarray(face) - p) / math.dist(face, p))) and \
                    clear_line(grid, p, face, grid.resolution / 4):
                return True
    return False


def check_coverage(grid, positions, lanes, beacons, cfg: SiteConfig = CFG) -> None:
    b = np.array(beacons)
    assert len(b) >= cfg.min_beacons
    gaps = np.linalg.norm(b[:, None] - b[None], axis=2) + np.eye(len(b)) * 1e9
    assert gaps.min() >= cfg.beacon_spacing_m / 2 - 1e-9
    for p in samples(positions, lanes, cfg):
        near = [q for q in beacons if math.dist(p, q) <= cfg.coverage_range_m]
        seen = sum(sees(grid, p, q) for q in near)
        assert seen >= cfg.min_beacons, f"{p} sees {seen} beacons"


def corridor() -> tuple[OccupancyGrid, dict, list]:
    """Two parallel 2 m corridors, 20 m long, split by a thin wall, joined at the east end."""
    free = np.zeros((120, 460), bool)
    free[10:50, 10:450] = True
    free[60:100, 10:450] = True
    free[50:60, 410:450] = True  # the joint
    grid = grid_of(free)
    positions = {"A": (1.0, 1.5), "B": (21.0, 1.5), "C": (21.0, 4.0), "D": (1.0, 4.0)}
    lanes = [(positions["A"], positions["B"]), (positions["B"], positions["C"]), (positions["C"], positions["D"])]
    return grid, positions, lanes


def test_every_lane_point_sees_enough_wall_beacons_in_sight():
    grid, positions, lanes = corridor()
    beacons = place_beacons(grid, positions, lanes)
    check_coverage(grid, positions, lanes, beacons)
    assert all(not grid.is_free(*b) for b in beacons)  # on walls: no post needed
    assert place_beacons(grid, positions, lanes) == beacons


def test_a_rotated_grid():
    free = np.zeros((60, 300), bool)
    free[10:50, 10:290] = True
    grid = grid_of(free, 0.05, (3.0, 1.0, 0.6))
    a, b = grid.to_world(1.0, 1.5), grid.to_world(14.0, 1.5)
    positions = {"A": a, "B": b}
    beacons = place_beacons(grid, positions, [(a, b)])
    check_coverage(grid, positions, [(a, b)], beacons)


def test_walls_far_from_the_lane_are_preferred():
    # a 4 m wide hall: its walls are 2 m from the centre line, beyond near_zero's reach
    free = np.zeros((100, 300), bool)
    free[10:90, 10:290] = True
    grid = grid_of(free)
    positions = {"A": (1.5, 2.5), "B": (13.5, 2.5)}
    lanes = [(positions["A"], positions["B"])]
    beacons = place_beacons(grid, positions, lanes)
    check_coverage(grid, positions, lanes, beacons)
    for x, y in beacons:
        t = min(max((x - 1.5) / 12.0, 0.0), 1.0)
        assert math.dist((x, y), (1.5 + 12 * t, 2.5)) >= CFG.beacon_offset_m


def test_a_narrow_aisle_uses_its_own_walls():
    free = np.zeros((40, 300), bool)
    free[10:30, 10:290] = True  # 1 m wide, closed
    grid = grid_of(free)
    positions = {"A": (1.0, 1.0), "B": (14.0, 1.0)}
    lanes = [(positions["A"], positions["B"])]
    check_coverage(grid, positions, lanes, place_beacons(grid, positions, lanes))


def test_mid_hall_points_get_free_standing_posts_off_every_lane():
    free = np.zeros((400, 400), bool)
    free[5:395, 5:395] = True  # a 19.5 m hall: its centre is 9.75 m from any wall
    grid = grid_of(free)
    positions = {"A": (6.0, 10.0), "B": (14.0, 10.0), "C": (10.0, 14.0)}
    lanes = [(positions["A"], positions["B"]), (positions["B"], positions["C"])]
    beacons = place_beacons(grid, positions, lanes)
    check_coverage(grid, positions, lanes, beacons)
    posts = [b for b in beacons if grid.is_free(*b)]
    assert posts
    for p in posts:
        for a, b in lanes:
            a, b = np.asarray(a), np.asarray(b)
            t = np.clip((np.asarray(p) - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            assert np.linalg.norm(np.asarray(p) - a - t * (b - a)) >= CFG.beacon_offset_m - 1e-9
        assert min(math.dist(p, q) for q in positions.values()) >= CFG.beacon_offset_m - 1e-9


def test_a_point_with_no_place_for_enough_beacons_is_refused_in_one_line():
    free = np.zeros((40, 40), bool)
    free[17:23, 17:23] = True  # a closed 0.3 m cell: its walls hold beacons at most 0.4 m apart, no post fits
    grid = grid_of(free)
    with pytest.raises(MemoGuardError) as err:
        place_beacons(grid, {"A": (1.0, 1.0)}, [])
    assert "\n" not in str(err.value) and "(1.00, 1.00)" in str(err.value)


def test_walls_closer_than_the_spacing_serve_where_no_post_fits():
    """A closed 0.8 m cell (as a point amid a derived graph's mesh of lanes between a hall's pillars):
    every wall is within the spacing of the first beacon and no post fits, so the second beacon goes on
    the wall farthest from the first — at least a quarter of the spacing away."""
    free = np.zeros((40, 40), bool)
    free[12:28, 12:28] = True
    grid = grid_of(free)
    beacons = place_beacons(grid, {"A": (1.0, 1.0)}, [])
    assert len(beacons) == CFG.min_beacons and not any(grid.is_free(*b) for b in beacons)
    assert all(sees(grid, (1.0, 1.0), b) for b in beacons)
    assert CFG.beacon_spacing_m / 4 <= math.dist(*beacons) < CFG.beacon_spacing_m / 2


def warehouse() -> tuple[OccupancyGrid, dict, list]:
    """A 30 x 50 m warehouse at 5 cm: three blocks of shelving rows, aisles with a node every ~4 m (101 lanes)."""
    res = 0.05
    free = np.zeros((600, 1000), bool)
    free[4:-4, 4:-4] = True
    aisles = [2.0 + 4.0 * k for k in range(7)]
    for y in aisles[:-1]:
        for x0, x1 in ((5.0, 15.0), (19.0, 30.0), (34.0, 45.0)):
            free[round((y + 1.4) / res):round((y + 2.6) / res), round(x0 / res):round(x1 / res)] = False
    xs = [2.5, 6.5, 10.5, 14.5, 17.0, 21.0, 25.0, 28.5, 32.0, 36.5, 41.0, 47.0]
    positions = {f"N{i}_{j}": (x, y) for i, y in enumerate(aisles) for j, x in enumerate(xs)}
    lanes = [(positions[f"N{i}_{j}"], positions[f"N{i}_{j + 1}"]) for i in range(7) for j in range(len(xs) - 1)]
    lanes += [(positions[f"N{i}_{j}"], positions[f"N{i + 1}_{j}"]) for i in range(6) for j in (0, 4, 8, 11)]
    return grid_of(free, res), positions, lanes


def test_a_hundred_lanes_take_about_a_second():
    grid, positions, lanes = warehouse()
    assert len(lanes) == 101
    grid.clearance  # computed once with the grid, as every user of it does
    place_beacons(grid, positions, lanes[:3])  # imports
    start = time.perf_counter()
    beacons = place_beacons(grid, positions, lanes)
    elapsed = time.perf_counter() - start
    assert elapsed < 2.0, elapsed  # ~0.3 s measured; generous under load
    b = np.array(beacons)
    for p in samples(positions, lanes)[::7]:
        assert np.count_nonzero(np.linalg.norm(b - p, axis=1) <= CFG.coverage_range_m) >= CFG.min_beacons


def test_the_depot():
    from memoguard.sim.scenarios.map_server import read_map

    if not (DEPOT / "depot.yaml").is_file():
        pytest.skip(f"{DEPOT} not available")
    grid = read_map(DEPOT / "depot.yaml").grid
    data = json.loads((DEPOT / "depot_graph.geojson").read_text())
    positions = {str(f["properties"]["id"]): tuple(f["geometry"]["coordinates"][:2]) for f in data["features"]
                 if f["geometry"]["type"] == "Point"}
    pairs = {frozenset((str(f["properties"]["startid"]), str(f["properties"]["endid"]))) for f in data["features"]
             if f["geometry"]["type"] == "LineString"}
    lanes = [tuple(positions[n] for n in sorted(p)) for p in sorted(pairs, key=sorted)]
    beacons = place_beacons(grid, positions, lanes)
    check_coverage(grid, positions, lanes, beacons)
