"""An occupancy grid's obstacles as a physics scene needs them: merged wall boxes, which the rangefinders and the wall match cast against.

A SLAM map has a million cells; a MuJoCo scene's step and ray costs grow with its geom count
(benchmarks/bench_site_scene.py). Three facts make the boxes few and still exact where it matters:

* Only the skin counts. The robot and a rangefinder beam travel through free space, so the first
  obstacle cell either reaches is a *surface* cell (an obstacle cell sharing an edge with a free cell;
  beyond the grid's border is unknown, an obstacle). Every surface cell is covered by a box; a box
  may reach back into the obstacle cells within `SiteConfig.wall_band_m` of free space (the band),
  which gives it thickness and room to merge, and never further.
* Boxes may overlap (static geoms of the world body never collide with each other), so each box can
  be grown to a maximal rectangle of the band.
* Free space the robot cannot reach does not count: a walled-off free pocket too narrow to hold the
  robot anywhere (scan noise inside a shelf) is treated as obstacle (`robot_space`).

The merge is greedy and deterministic: surface cells are taken in row-major order (rows bottom-up);
the first one not yet covered seeds two rectangles, one grown right then up, one grown up then right,
each then grown left and down as far as the band allows; the one covering more uncovered surface
cells (then the larger) becomes a box.

The count is bounded by `SiteConfig.max_wall_boxes`. A map that needs more (a noisy scan: every jag
of a wall and every speck is a box of its own) is coarsened by letting boxes also cover free cells
within g cells of an obstacle, g = 1, 2, ...: one-cell notches fill, jagged walls become straight
boxes. Obstacles only ever grow, by at most g cells, and g stops where g x resolution would exceed
`SiteConfig.lane_margin_m` (the margin every lane was checked with, so a lane that was free stays
passable). A map that needs more boxes even then is refused in one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from memoguard.errors import MemoGuardError
from memoguard.sim.geometry.site_config import SiteConfig
from memoguard.sim.scenarios.occupancy import OccupancyGrid, Point


@dataclass(frozen=True)
class WallBox:
    """A wall box's footprint in the map frame (its height is the scene's wall height)."""

    center: Point
    half_size: Point
    """Half extents along the grid's columns and rows."""
    yaw: float = 0.0
    """The grid origin's yaw: boxes are aligned with the grid."""


def wall_boxes(grid: OccupancyGrid, cfg: SiteConfig = SiteConfig()) -> tuple[WallBox, ...]:
    """The grid's walls as at most `cfg.max_wall_boxes` boxes covering every surface cell (see the module)."""
    from scipy import ndimage  # only a site's physical world needs the merge

    roomy = robot_space(grid, cfg)
    if not roomy.any():
        return ()
    res = grid.resolution
    pad = math.ceil(cfg.wall_band_m / res) + 1  # beyond the border is unknown: the band may reach there
    free = np.pad(roomy, pad, constant_values=False)
    to_free = ndimage.distance_transform_edt(~free)  # obstacle cell centre to the nearest free cell centre, cells
    band = ~free & ((to_free - 0.5) * res <= cfg.wall_band_m + 1e-9)
    surface = to_free == 1.0
    growth, allowed = 0, band
    while True:
        rects = _cover(surface, allowed)
        if len(rects) <= cfg.max_wall_boxes:
            break
        growth += 1
        if growth * res > cfg.lane_margin_m + 1e-9:
            raise MemoGuardError(
                f"occupancy grid: its walls need {len(rects)} boxes, more than {cfg.max_wall_boxes}, even with "
                f"obstacles grown by {(growth - 1) * res:.2f} m (lane margin {cfg.lane_margin_m} m); "
                "clean isolated specks from the map or use a coarser resolution")
        if growth == 1:
            to_obstacle = ndimage.distance_transform_edt(free)  # free cell centre to the nearest obstacle's
        allowed = band | (free & (to_obstacle <= growth))
    yaw = grid.origin[2]
    out = []
    for r, c, h, w in rects:
        centre = grid.to_world((c - pad + w / 2) * res, (r - pad + h / 2) * res)
        out.append(WallBox((float(centre[0]), float(centre[1])), (w * res / 2, h * res / 2), yaw))
    return tuple(out)


def robot_space(grid: OccupancyGrid, cfg: SiteConfig = SiteConfig()) -> np.ndarray:
    """(rows, cols) bool: the free cells of every free region (8-connected) the robot fits in somewhere.

    A free pocket too narrow to hold the robot anywhere (`cfg.robot_half_width_m`) and walled off from
    all other free space is scan noise inside a shelf or wall: neither the robot nor a beam from where
    it can be ever reaches it, so it is walled in (obstacles grow) instead of costing boxes."""
    from scipy import ndimage

    labels, count = ndimage.label(grid.free, structure=np.ones((3, 3), bool))
    if count == 0:
        return np.zeros(grid.free.shape, bool)
    keep = np.bincount(labels[grid.clearance >= cfg.robot_half_width_m], minlength=count + 1) > 0
    keep[0] = False
    return keep[labels]


def _runs(mask: np.ndarray, axis: int, forward: bool) -> np.ndarray:
    """Per cell, how many consecutive True cells start at it going along `axis` (forward or back), itself
    included; 0 on False cells."""
    m = mask if axis == 1 else mask.T
    if not forward:
        m = m[:, ::-1]
    n = m.shape[1]
    idx = np.arange(n, dtype=np.int32)
    # index of the next False at or after each cell (n when none): running minimum from the right
    nxt = np.where(m, np.int32(n), idx)
    nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]
    out = np.where(m, nxt - idx, 0)
    if not forward:
        out = out[:, ::-1]
    return np.ascontiguousarray(out if axis == 1 else out.T)


def _extent(values: np.ndarray, need: int) -> int:
    """How many leading entries of `values` are at least `need`."""
    short = values < need
    return int(np.argmax(short)) if short.any() else len(values)


def _cover(surface: np.ndarray, allowed: np.ndarray) -> list[tuple[int, int, int, int]]:
    """(row, col, height, width) rectangles of `allowed` cells that together cover every `surface` cell."""
    right, left = _runs(allowed, 1, True), _runs(allowed, 1, False)
    up, down = _runs(allowed, 0, True), _runs(allowed, 0, False)
    todo = surface.copy()
    todo_flat = todo.reshape(-1)
    cols = surface.shape[1]
    rects = []
    for idx in np.flatnonzero(surface).tolist():
        if not todo_flat[idx]:
            continue
        r, c = divmod(idx, cols)
        w = int(right[r, c])
        wide = (r, c, _extent(right[r:r + int(up[r, c]), c], w), w)
        h = int(up[r, c])
        tall = (r, c, h, _extent(up[r, c:c + int(right[r, c])], h))
        best = None
        for rect in (wide, tall):
            r0, c0, h, w = _maximal(rect, right, left, up, down)
            score = (int(todo[r0:r0 + h, c0:c0 + w].sum()), h * w)
            if best is None or score > best[0]:
                best = (score, (r0, c0, h, w))
        r0, c0, h, w = best[1]
        todo[r0:r0 + h, c0:c0 + w] = False
        rects.append(best[1])
    return rects


def _maximal(rect: tuple[int, int, int, int], right: np.ndarray, left: np.ndarray, up: np.ndarray,
             down: np.ndarray) -> tuple[int, int, int, int]:
    """`rect` grown left, then down, as far as every added cell is allowed."""
    r, c, h, w = rect
    reach = int(left[r, c]) - 1  # allowed cells left of (r, c) in its row
    grow = _extent(up[r, c - reach:c][::-1], h)
    c -= grow
    w += grow
    reach = int(down[r, c]) - 1
    grow = _extent(right[r - reach:r, c][::-1], w)
    return r - grow, c, h + grow, w
