"""One straight leg of a drive and its weaving planner: corridor coordinates, the occupancy of the
debris mapped on the leg, and the lateral line that stays clear of it."""

from __future__ import annotations

import math

from memoguard.sim.geometry.layout import Corridor
from memoguard.sim.physics.scene import Scene
from memoguard.sim.physics.settings import PhysicsConfig

_START_CELLS = 2
"""The planner starts from the robot's lateral cell +- this many (it may be between cells)."""
_START_WINDOW = (1 << (2 * _START_CELLS + 1)) - 1


class Leg:
    """One straight drive between two node centres, in corridor coordinates (s along, d to the left),
    with the weaving planner's occupancy: for every 10 cm slice along the leg, a bitmask of the
    5 cm lateral cells where the robot centre would bring its footprint too close to sensed debris."""

    def __init__(self, origin: tuple[float, float], target: tuple[float, float], half_width: float,
                 span: tuple[float, float], cfg: PhysicsConfig, reverse: bool = False):
        self.origin, self.reverse = origin, reverse
        self.length = math.dist(origin, target)
        self.e = ((target[0] - origin[0]) / self.length, (target[1] - origin[1]) / self.length)
        self.heading = math.atan2(self.e[1], self.e[0]) + (math.pi if reverse else 0.0)
        """Yaw of the robot driving the leg (its rear leads when backing up)."""
        self.half_width = half_width
        self.span = span
        """Where the corridor proper begins and ends along the leg (the rooms' walls)."""
        self.ds, self.dd = cfg.plan_slice_m, cfg.obstacle_cell_m
        self.c = round((half_width - cfg.wall_inflation_m) / self.dd)
        self.full = (1 << (2 * self.c + 1)) - 1
        self.occ = [0] * (int(self.length / self.ds) + 2)
        front = cfg.chassis_offset_x_m + cfg.chassis_half_m[0]
        back = cfg.chassis_half_m[0] - cfg.chassis_offset_x_m
        if reverse:  # backing up: the rear leads
            front, back = back, front
        self.ext = (front + cfg.obstacle_margin_m, back + cfg.obstacle_margin_m,
                    cfg.chassis_half_m[1] + cfg.obstacle_margin_m)
        self.first, self.last = len(self.occ), -1
        self.horizon = round(cfg.plan_horizon_m / self.ds)
        self.lookahead = round(cfg.lookahead_m / self.ds)
        self.slow = round(cfg.slow_distance_m / self.ds)
        self.escape = math.ceil(self.ext[1] / self.ds)
        self.run_up = 2 * self.c * self.ds
        """Length the planner needs to shift across the whole usable width, one cell per slice."""

    @classmethod
    def along(cls, scene: Scene, corridor: Corridor, frm: str, reverse: bool = False) -> Leg:
        """The leg from `frm`'s node centre to the corridor's other end."""
        a, b = corridor.ends_from(frm)
        return cls(a, b, corridor.width_m / 2, scene.layout.corridor_span(corridor, frm), scene.cfg, reverse)

    def clear(self) -> None:
        """Forget every mapped point."""
        self.occ = [0] * len(self.occ)
        self.first, self.last = len(self.occ), -1

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.origin[0], y - self.origin[1]
        return dx * self.e[0] + dy * self.e[1], dy * self.e[0] - dx * self.e[1]

    def add_point(self, ls: float, ld: float) -> None:
        """Mark the centre positions from which the footprint (+ margin) would touch debris at (ls, ld)."""
        front, back, side = self.ext
        i_lo = max(0, math.ceil((ls - front) / self.ds))
        i_hi = min(len(self.occ) - 1, math.floor((ls + back) / self.ds))
        j_lo = max(0, math.ceil((ld - side) / self.dd + self.c))
        j_hi = min(2 * self.c, math.floor((ld + side) / self.dd + self.c))
        if i_lo > i_hi or j_lo > j_hi:
            return
        mask = ((1 << (j_hi - j_lo + 1)) - 1) << j_lo
        for i in range(i_lo, i_hi + 1):
            self.occ[i] |= mask
        self.first, self.last = min(self.first, i_lo), max(self.last, i_hi)

    def spans_width(self, s_from: float, s_to: float) -> bool:
        """Whether some slice between the two distances is occupied across the whole corridor (a barrier)."""
        lo = max(0, round(s_from / self.ds))
        hi = min(len(self.occ) - 1, round(s_to / self.ds))
        return any(self.occ[i] == self.full for i in range(lo, hi + 1))

    def plan(self, s: float, d: float) -> tuple[float, float | None, bool]:
        """(lateral target at the look-ahead, distance to the first impassable slice or None, debris near).

        Forward pass: lateral cells reachable from the robot moving at most one cell per slice, up
        to the horizon or the first slice with none; backward pass: of those, the cells at the
        look-ahead slice from which the last reachable slice is still reachable. The target is the
        one nearest the centre line, so the robot closes in on a blockage along a feasible path.
        """
        occ = self.occ
        i0 = min(len(occ) - 1, max(0, round(s / self.ds)))
        i_end = min(len(occ) - 1, i0 + self.horizon)
        if self.last < i0 or self.first > i_end:
            return 0.0, None, False
        near = self.first <= i0 + self.slow
        j0 = min(2 * self.c, max(0, round(d / self.dd + self.c)))
        reach, dead_end = self._reachable(i0, i_end, j0)
        return self._target(reach, j0), None if dead_end is None else dead_end * self.ds - s, near

    def _reachable(self, i0: int, i_end: int, j0: int) -> tuple[list[int], int | None]:
        """Forward pass: the reachable cells of every slice from `i0`, and the first slice with none (or None)."""
        occ, full = self.occ, self.full
        cur = full & ~occ[i0] & (_START_WINDOW << j0 >> _START_CELLS)
        escape = 0
        if not cur:  # too close to something (squeezing past, or turned round beside it): drive out
            cur, escape = 1 << j0, self.escape
        reach = [cur]
        for i in range(i0 + 1, i_end + 1):
            free = ~occ[i] | (reach[0] if i - i0 <= escape else 0)
            cur = (cur | cur << 1 | cur >> 1) & full & free
            if not cur:
                return reach, i
            reach.append(cur)
        return reach, None

    def _target(self, reach: list[int], j0: int) -> float:
        """Backward pass: the lateral offset, nearest the centre line, at the look-ahead slice from which
        the last reachable slice is still reachable."""
        k_la = min(self.lookahead, len(reach) - 1)
        ok = reach[-1]
        for k in range(len(reach) - 2, k_la - 1, -1):
            ok = reach[k] & (ok | ok << 1 | ok >> 1)
        c = self.c
        first, second = (1, -1) if j0 > c else (-1, 1)  # equal offsets: prefer the robot's side
        for off in range(c + 1):
            for j in (c + first * off, c + second * off):
                if ok >> j & 1:
                    return (j - c) * self.dd
        raise AssertionError("the look-ahead slice always has a reachable cell")
