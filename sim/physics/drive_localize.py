"""Localization fixes from the range fan: beams matched against the map's walls from the estimated
pose, fed to the pose estimator as ranges to known lines."""

from __future__ import annotations

import math
from typing import Any, Protocol, Sequence

import numpy as np

from memoguard.sim.physics.scene import Scene
from memoguard.sim.physics.sensing import WallObservation


class PoseEstimator(Protocol):
    """What the controller steers by; `sim.physics.ekf.LocalizationEKF` fits. Angles in radians, metres."""

    def predict(self, d_left_rad: float, d_right_rad: float) -> None:
        """One control tick of wheel odometry: the encoders' angle change (an adapter may add slip)."""

    def update(self, observations: Sequence[Any]) -> Any:
        """This tick's landmark observations, as produced by the `LandmarkSensor` given to `drive_edge`."""

    def update_walls(self, observations: Sequence[WallObservation]) -> Any:
        """This tick's rangefinder beams that hit the corridor's side walls (ranges to known lines)."""

    def pose(self) -> tuple[float, float, float]:
        """Current (x, y, yaw) estimate."""


class WallFixes:
    """Matches every beam against every wall face near the sensor at once (one numpy expression per
    quantity, beams x faces) and feeds the estimator the beams that hit a wall. In a corridor they pin
    the offset and heading; a room's walls also pin where along the corridor the robot has stopped. A
    beam that hits debris reads short and fails the estimator's gate."""

    def __init__(self, scene: Scene, estimator: PoseEstimator):
        self.h, self.faces, self.estimator = scene.handles, scene.face_map, estimator
        self.cutoff = scene.cfg.rangefinder_cutoff_m
        dirs = self.h.range_dirs
        self._beam_dirs = np.array([[[cx] for cx, _ in dirs], [[cy] for _, cy in dirs]])
        self._beam_normals = np.array([[[-cy] for _, cy in dirs], [[cx] for cx, _ in dirs]])
        """(2, beams, 1): beam directions u and their left normals; u turned by θ is cos θ u + sin θ normal."""
        self._beam_angle = [math.atan2(cy, cx) for cx, cy in dirs]

    def fix(self, sd: Sequence[float]) -> None:
        """Update the estimator with this scan's wall hits (`sd`: the sensor data); beams without a reading
        are dropped."""
        h, cutoff = self.h, self.cutoff
        adr = h.range_adr
        beams = [k for k in range(h.n_ranges) if 0.0 <= sd[adr + k] < cutoff]
        if not beams:
            return
        x, y, th = self.estimator.pose()
        c, s = math.cos(th), math.sin(th)
        ox, oy = h.range_origin
        px, py = x + c * ox - s * oy, y + s * ox + c * oy
        near, table = self.faces.near(px, py, 2 * cutoff)
        if not near:
            return
        ab0, ab1 = table[:, 2], table[:, 3]
        ap0, ap1 = table[:, 0] - px, table[:, 1] - py
        ux, uy = c * self._beam_dirs + s * self._beam_normals  # beams turned by the heading, (beams, 1) each
        # every beam against every nearby face at once: (beams, faces)
        denom = ux * ab1 - uy * ab0
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = (ap0 * ab1 - ap1 * ab0) / denom
            t = (ap0 * uy - ap1 * ux) / denom
        hit = (np.abs(denom) > 1e-9) & (dist > 0) & (t >= 0) & (t <= 1)
        nearest = np.argmin(np.where(hit, dist, np.inf), axis=1).tolist()
        any_hit, lines, angles = hit.any(axis=1).tolist(), self.faces.lines, self._beam_angle
        walls = [WallObservation((ox, oy), angles[k], *lines[near[nearest[k]]], sd[adr + k])
                 for k in beams if any_hit[k]]
        if walls:
            self.estimator.update_walls(walls)
