"""The physical map beyond the graph, as a world hands it to a recorder (plain numpy, no rerun).

The per-step state samples live with the step records (`memoguard.records.PhysicsSamples`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Point = tuple[float, float]
Segment = tuple[Point, Point]


@dataclass(frozen=True)
class OrientedBox:
    """A debris piece or barrier footprint (as `sim.scene.Box` places it)."""

    center: Point
    half_size: Point
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """(4, 2) corners, counter-clockwise."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        hx, hy = self.half_size
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)


@dataclass(frozen=True)
class StaticScene:
    """The physical map beyond the graph: logged once per trial under world/map."""

    walls: tuple[Segment, ...] = ()
    debris: tuple[OrientedBox, ...] = ()
    barriers: tuple[OrientedBox, ...] = ()
    landmarks: tuple[Point, ...] = ()
    """Beacon positions the EKF ranges to."""
