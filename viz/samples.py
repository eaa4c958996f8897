"""What a physical world hands the Rerun recorder: per-step state samples and the static scene.

Plain numpy, no rerun import, so a world (or `memoguard.records.PhysicsTrace`) can build and carry
these without paying for the viewer SDK. The recorder draws whatever is present; the graph world
provides neither.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Point = tuple[float, float]
Segment = tuple[Point, Point]


@dataclass(frozen=True, eq=False)
class PhysicsSamples:
    """The robot's state during one step, sampled by the drive loop (the recorder thins to ≤ 50 Hz).

    N samples; times are seconds since the step started (0 ≤ t ≤ the step's `sim_time_s`, not
    decreasing); poses are (x, y, yaw) in metres and radians in the map frame; `est_cov_xy` is the
    EKF's position covariance block in m²; `power_w` is the battery's electrical power draw in watts
    (negative while the pad charges it).
    """

    times_s: np.ndarray
    """(N,) float"""
    true_pose: np.ndarray
    """(N, 3) float: ground-truth x, y, yaw"""
    est_pose: np.ndarray
    """(N, 3) float: EKF x, y, yaw"""
    est_cov_xy: np.ndarray
    """(N, 2, 2) float: EKF covariance of (x, y)"""
    power_w: np.ndarray
    """(N,) float"""

    def __post_init__(self) -> None:
        shapes = {"times_s": (), "true_pose": (3,), "est_pose": (3,), "est_cov_xy": (2, 2), "power_w": ()}
        n = None
        for name, tail in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            n = value.shape[0] if n is None and value.ndim else n
            if value.shape != (n, *tail):
                raise ValueError(f"PhysicsSamples.{name}: shape {value.shape}, expected {(n, *tail)}")
            object.__setattr__(self, name, value)
        if n and np.any(np.diff(self.times_s) < 0):
            raise ValueError("PhysicsSamples.times_s must not decrease")

    def __len__(self) -> int:
        return len(self.times_s)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PhysicsSamples):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f))
                   for f in ("times_s", "true_pose", "est_pose", "est_cov_xy", "power_w"))

    __hash__ = None  # mutable-array payload: equal by value, so not hashable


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
