"""Localization fixes from the range fan: beams matched against the map's walls from the estimated
pose, fed to the pose estimator as ranges to known lines."""

from __future__ import annotations

import math
from typing import Any, Protocol, Sequence

from memoguard.sim.physics.scene import Scene
from memoguard.sim.physics.sensing import NO_WALLS, WallBeams


class PoseEstimator(Protocol):
    """What the controller steers by; `sim.physics.ekf.LocalizationEKF` fits. Angles in radians, metres."""

    def predict(self, d_left_rad: float, d_right_rad: float) -> None:
        """One control tick of wheel odometry: the encoders' angle change (an adapter may add slip)."""

    def update_scan(self, beacons: Sequence[Any], walls: WallBeams) -> Any:
        """One scan's landmark observations (as produced by the `LandmarkSensor` given to `drive_edge`) and
        its rangefinder beams that hit a mapped wall (ranges to known lines), in one update."""

    def pose(self) -> tuple[float, float, float]:
        """Current (x, y, yaw) estimate."""


class WallFixes:
    """Matches the scan's beams against the map's walls from the estimated pose: the fan cast from there
    against the walls alone (`perception.RangeFan.walls_from`) says which wall each beam should have hit;
    a beam with a reading becomes a range to that wall's line. In a corridor they pin the offset and
    heading; a room's walls also pin where along the corridor the robot has stopped. A beam that hits
    debris reads short and fails the estimator's gate."""

    def __init__(self, scene: Scene, estimator: PoseEstimator):
        self.fan, self.estimator = scene.range_fan, estimator
        self.cutoff = scene.cfg.rangefinder_cutoff_m

    def match(self, ranges: Sequence[float]) -> WallBeams:
        """This scan's beams (`ranges`, as `RangeFan.scan` reads them) that meet a mapped wall from the
        estimated pose; beams without a reading are dropped."""
        cutoff = self.cutoff
        if not any(0.0 <= r < cutoff for r in ranges):
            return NO_WALLS
        (px, py), vec, dist, normal = self.fan.walls_from(self.estimator.pose())
        angles, points, normals, read = [], [], [], []
        for k, r in enumerate(ranges):
            d = dist[k]
            if 0.0 <= r < cutoff and d >= 0.0:
                nx, ny = normal[3 * k], normal[3 * k + 1]
                norm = math.hypot(nx, ny)
                angles.append(self.fan.angles[k])
                points.append((px + d * vec[3 * k], py + d * vec[3 * k + 1]))
                normals.append((nx / norm, ny / norm))
                read.append(r)
        return WallBeams(self.fan.origin, tuple(angles), tuple(points), tuple(normals), tuple(read))
