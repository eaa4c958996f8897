"""The debris map a traversal keeps: range-fan hits that are not mapped walls, on a world grid that
outlives each leg (the way back inherits what the way out saw), and the smallest clearance sensed."""

from __future__ import annotations

import math
from typing import Sequence

from memoguard.sim.physics.drive_plan import Leg
from memoguard.sim.physics.robot import RobotHandles
from memoguard.sim.physics.settings import PhysicsConfig


class DebrisMap:
    """Debris cells (`obstacle_cell_m` squares, by integer world index) mapped so far on one traversal."""

    def __init__(self, cfg: PhysicsConfig, handles: RobotHandles):
        self.cfg, self.h = cfg, handles
        self.cells: set[tuple[int, int]] = set()
        self.min_clearance = math.inf
        """Smallest sensed distance from the chassis footprint to a wall or obstacle."""
        self.front_x = cfg.chassis_offset_x_m + cfg.chassis_half_m[0]
        self.half_w = cfg.chassis_half_m[1]

    def add_scan(self, leg: Leg, pose: tuple[float, float, float], ranges: Sequence[float]) -> None:
        """Map one range-fan reading (`ranges`, one per beam) taken at `pose` onto the map and `leg`'s occupancy:
        hits inside the corridor proper, off its side walls, become debris; every hit updates the clearance."""
        cfg, h = self.cfg, self.h
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        ox, oy = h.range_origin
        cutoff, cell = cfg.rangefinder_cutoff_m, cfg.obstacle_cell_m
        inner = leg.half_width - cfg.wall_tolerance_m
        lo, hi = leg.span
        (x0, y0), (ex, ey) = leg.origin, leg.e
        front, half_w = self.front_x, self.half_w
        for r, (cx, cy) in zip(ranges, h.range_dirs):
            if r < 0.0 or r >= cutoff:
                continue
            bx, by = ox + r * cx, oy + r * cy
            if r - half_w < self.min_clearance:  # the footprint is within half_w of the sensor origin
                clearance = math.hypot(max(0.0, bx - front), max(0.0, abs(by) - half_w))
                if clearance < self.min_clearance:
                    self.min_clearance = clearance
            dx, dy = x + bx * c - by * s - x0, y + bx * s + by * c - y0
            ls, ld = dx * ex + dy * ey, dy * ex - dx * ey
            if lo < ls < hi and -inner < ld < inner:
                key = (round((dx + x0) / cell), round((dy + y0) / cell))
                if key not in self.cells:
                    self.cells.add(key)
                    leg.add_point(*leg.to_local(key[0] * cell, key[1] * cell))

    def remap(self, leg: Leg) -> None:
        """Mark every debris cell mapped so far on `leg`'s occupancy."""
        cell = self.cfg.obstacle_cell_m
        for cx, cy in self.cells:
            leg.add_point(*leg.to_local(cx * cell, cy * cell))

    def clear_ahead(self, leg: Leg, s_from: float) -> None:
        """Forget the cells beyond `s_from` along `leg` (Nav2's clear-costmap) and rebuild its occupancy."""
        cell = self.cfg.obstacle_cell_m
        ahead = {k for k in self.cells if leg.to_local(k[0] * cell, k[1] * cell)[0] > s_from}
        self.cells -= ahead
        leg.clear()
        self.remap(leg)
