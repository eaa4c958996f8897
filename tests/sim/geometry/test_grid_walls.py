"""wall_boxes: the grid's wall skin as few boxes (obstacles only grow)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.grid_walls import robot_space, wall_boxes
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import Cell, OccupancyGrid
from site_files import DEPOT

CFG = SiteConfig()


def grid_of(free: np.ndarray, res: float = 0.05, origin=(0.0, 0.0, 0.0)) -> OccupancyGrid:
    return OccupancyGrid(np.where(free, Cell.FREE, Cell.OCCUPIED).astype(np.uint8), res, origin)


def room(rows: int = 60, cols: int = 80) -> np.ndarray:
    """A free room inside a 5-cell wall, a pillar and a jagged wall stretch."""
    free = np.zeros((rows, cols), bool)
    free[5:-5, 5:-5] = True
    free[25:30, 30:36] = False  # a pillar
    free[10:40:2, 5] = True  # notches in the west wall
    free[12:40:3, 6] = False  # and bumps
    return free


def pad_of(grid: OccupancyGrid, cfg: SiteConfig = CFG) -> int:
    return math.ceil(cfg.wall_band_m / grid.resolution) + 2


def raster(grid: OccupancyGrid, boxes, pad: int) -> np.ndarray:
    """(rows + 2 pad, cols + 2 pad) bool: cells covered by a box (the margin is outside the grid)."""
    out = np.zeros((grid.rows + 2 * pad, grid.cols + 2 * pad), bool)
    res = grid.resolution
    for box in boxes:
        assert box.yaw == grid.origin[2]
        u, v = grid.to_grid(*box.center)
        c0, c1 = round((u - box.half_size[0]) / res), round((u + box.half_size[0]) / res)
        r0, r1 = round((v - box.half_size[1]) / res), round((v + box.half_size[1]) / res)
        assert math.isclose(c0 * res, u - box.half_size[0], abs_tol=1e-9)  # boxes sit on cell edges
        assert c1 > c0 and r1 > r0
        out[r0 + pad:r1 + pad, c0 + pad:c1 + pad] = True
    return out


def check_boxes(grid: OccupancyGrid, boxes, cfg: SiteConfig = CFG, growth_m: float = 0.0) -> None:
    """Every surface cell covered; covered free cells only within `growth_m` of an obstacle; nothing deeper
    than the band behind free space."""
    from scipy import ndimage

    pad = pad_of(grid, cfg)
    covered = raster(grid, boxes, pad)
    free = np.pad(robot_space(grid, cfg), pad, constant_values=False)
    surface = ~free & ndimage.binary_dilation(free)
    assert not (surface & ~covered).any(), "a wall cell next to free space has no box"
    to_obstacle = ndimage.distance_transform_edt(free) * grid.resolution - grid.resolution / 2
    assert (to_obstacle[covered & free] <= growth_m + 1e-9).all(), "an obstacle grew too far"
    to_free = ndimage.distance_transform_edt(~free) * grid.resolution - grid.resolution / 2
    assert (to_free[covered & ~free] <= cfg.wall_band_m + 1e-9).all(), "a box reaches behind the band"


def test_boxes_cover_the_skin_and_never_free_space():
    grid = grid_of(room())
    boxes = wall_boxes(grid)
    check_boxes(grid, boxes)
    assert len(boxes) < 60
    assert wall_boxes(grid) == boxes  # deterministic


def test_a_free_cell_on_the_border_gets_a_box_beyond_it():
    free = np.zeros((20, 20), bool)
    free[5:15, 0:15] = True  # the room runs out of the grid on the west
    grid = grid_of(free)
    boxes = wall_boxes(grid)
    check_boxes(grid, boxes)
    assert min(b.center[0] - b.half_size[0] for b in boxes) < 0


def test_a_rotated_and_shifted_grid_keeps_its_boxes_on_the_cells():
    grid = grid_of(room(), 0.03, (4.0, -2.0, 0.7))
    boxes = wall_boxes(grid)
    check_boxes(grid, boxes)
    assert all(b.yaw == 0.7 for b in boxes)


def noisy(seed: int, rows: int = 200, cols: int = 300, share: float = 0.5) -> np.ndarray:
    """A room whose wall sides are jagged: `share` of the free cells along them turned occupied."""
    rng = np.random.default_rng(seed)
    free = np.zeros((rows, cols), bool)
    free[4:-4, 4:-4] = True
    for r0 in range(30, rows - 30, 40):
        free[r0:r0 + 8, 40:cols - 40] = False  # shelving rows
    wall = ~free
    edge = free & (np.roll(wall, 1, 0) | np.roll(wall, -1, 0) | np.roll(wall, 1, 1) | np.roll(wall, -1, 1))
    free[edge & (rng.random(free.shape) < share)] = False
    return free


def test_too_many_boxes_coarsen_by_growing_obstacles_within_the_lane_margin():
    grid = grid_of(noisy(0), 0.03)
    exact = wall_boxes(grid)
    check_boxes(grid, exact)
    cfg = dataclasses.replace(CFG, max_wall_boxes=len(exact) // 4)
    coarse = wall_boxes(grid, cfg)
    assert len(coarse) <= cfg.max_wall_boxes
    check_boxes(grid, coarse, cfg, growth_m=cfg.lane_margin_m)
    assert raster(grid, coarse, pad_of(grid)).sum() >= raster(grid, exact, pad_of(grid)).sum() * 0.5


def test_a_map_that_cannot_fit_the_bound_is_refused_in_one_line():
    free = np.ones((200, 200), bool)
    free[5:195:12, 5:195:12] = False  # 256 isolated specks 0.6 m apart: a box each, however much they grow
    cfg = dataclasses.replace(CFG, max_wall_boxes=100)
    with pytest.raises(MemoGuardError) as err:
        wall_boxes(grid_of(free), cfg)
    assert "\n" not in str(err.value) and "100" in str(err.value)


def test_walled_off_pockets_the_robot_cannot_fit_in_are_walled_in():
    free = np.zeros((60, 60), bool)
    free[5:25, 5:55] = True  # the room
    free[40:43, 40:43] = True  # a 15 cm pocket inside a wall block
    grid = grid_of(free)
    space = robot_space(grid)
    assert space[10, 10] and not space[41, 41]
    assert not any(abs(b.center[0] - 2.07) < 0.2 and abs(b.center[1] - 2.07) < 0.2 for b in wall_boxes(grid))


def depot_lanes() -> tuple[OccupancyGrid, list[tuple[tuple[float, float], tuple[float, float]]]]:
    from memoguard.sim.scenarios.map_server import read_map

    if not (DEPOT / "depot.yaml").is_file():
        pytest.skip(f"{DEPOT} not available")
    grid = read_map(DEPOT / "depot.yaml").grid
    data = json.loads((DEPOT / "depot_graph.geojson").read_text())
    pos = {f["properties"]["id"]: tuple(f["geometry"]["coordinates"][:2]) for f in data["features"]
           if f["geometry"]["type"] == "Point"}
    lanes = {frozenset((f["properties"]["startid"], f["properties"]["endid"])) for f in data["features"]
             if f["geometry"]["type"] == "LineString"}
    return grid, [tuple(pos[n] for n in sorted(lane)) for lane in sorted(lanes, key=sorted)]


def test_the_depot():
    grid, lanes = depot_lanes()
    boxes = wall_boxes(grid)
    assert 0 < len(boxes) <= CFG.max_wall_boxes
    check_boxes(grid, boxes)  # within the bound without growing: every box cell was an obstacle
    covered = raster(grid, boxes, pad_of(grid))[pad_of(grid):-pad_of(grid), pad_of(grid):-pad_of(grid)]
    rows, cols = np.nonzero(grid.free)
    centres = np.stack(((cols + 0.5) * grid.resolution, (rows + 0.5) * grid.resolution), axis=1)
    for a, b in lanes:
        a, b = np.asarray(a), np.asarray(b)
        t = np.clip(((centres - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        near = np.linalg.norm(centres - (a + t[:, None] * (b - a)), axis=1) <= CFG.robot_half_width_m
        assert not covered[rows[near], cols[near]].any()
