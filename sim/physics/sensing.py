"""Visibility becomes sensing: which beacons the robot detects, how noisily, and whether it sees a target.

Wheel odometry gets the slip the EKF is tuned for (`wheel_odometry`). Smoke at a node (its
visibility) fills the space around the node and the corridors leaving it (`VisibilityField`). The
local visibility picks a `SensingProfile`, which sets the beacon detection odds, range limit and
noise (`sense_landmarks`) and the inspection camera's odds (`target_detection_probability`). All
draws come from the caller's numpy Generator, so a seed fixes the whole sensing history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

from memoguard.config import VISIBILITIES
from memoguard.sim.physics.sensing_config import LocalizationConfig, localization_or_default

Pose = tuple[float, float, float]
ROUNDING_M = 1e-9
"""Far above the rounding error of map distances (~1e-14 m): a cached answer (visibility, nearby wall
faces, terrain) is kept only while every threshold it depends on is farther than this."""


def wrap_angle(a):
    """Angle (float or array) in [-π, π): bearings and headings are compared modulo a turn."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class WallBeams:
    """A scan's rangefinder beams that met a mapped wall: each beam's range to a known line (a corridor's
    side wall), one entry per beam in each field. All beams leave one sensor origin."""

    sensor_offset: tuple[float, float]
    """The beams' origin in the robot frame (m)."""
    beam_angle: tuple[float, ...]
    """Radians, relative to the robot's heading."""
    line_point: tuple[tuple[float, float], ...]
    line_normal: tuple[tuple[float, float], ...]
    """A point of the wall's face and its unit normal, world frame."""
    range: tuple[float, ...]
    """Metres, as read."""

    def __len__(self) -> int:
        return len(self.range)

    @classmethod
    def of(cls, sensor_offset: tuple[float, float],
           beams: Sequence[tuple[float, tuple[float, float], tuple[float, float], float]]) -> "WallBeams":
        """From (beam angle, line point, line normal, range) per beam."""
        angle, point, normal, ranges = zip(*beams) if beams else ((), (), (), ())
        return cls(sensor_offset, tuple(angle), tuple(point), tuple(normal), tuple(ranges))


NO_WALLS = WallBeams((0.0, 0.0), (), (), (), ())
"""A scan without wall beams."""


@dataclass(frozen=True, slots=True)
class Observation:
    """One beacon detection, with the noise the sensor reports for it (it knows its smoke level)."""

    landmark: tuple[float, float]
    range: float
    bearing: float
    """Radians, relative to the robot's heading."""
    range_sigma: float
    bearing_sigma: float


class VisibilityField:
    """The visibility at a point of the map, from node visibilities and corridor geometry.

    A node's smoke covers a disc of `smoke_node_radius` and the first `smoke_corridor_reach` of every
    corridor leaving it; where regions overlap the worst visibility wins. A point is attributed to
    its nearest corridor, so a robot that strayed off the centre line still gets that corridor's air.
    """

    def __init__(self, positions: Mapping[str, tuple[float, float]], visibility: Mapping[str, str],
                 edges: Iterable[tuple[str, str]], config: LocalizationConfig | None = None):
        config = localization_or_default(config)
        ids = list(positions)
        self._xy = np.array([positions[n] for n in ids], float).reshape(-1, 2)
        self._rank = np.array([VISIBILITIES.index(visibility[n]) for n in ids])
        index = {n: i for i, n in enumerate(ids)}
        pairs = np.array([(index[a], index[b]) for a, b in edges], int).reshape(-1, 2)
        self._a, self._b = pairs[:, 0], pairs[:, 1]
        self._start = self._xy[self._a]
        self._dir = self._xy[self._b] - self._start
        self._len2 = np.maximum(np.einsum("ij,ij->i", self._dir, self._dir), 1e-12)
        self._radius2 = config.smoke_node_radius ** 2
        self._reach = config.smoke_corridor_reach
        self._cached: tuple[float, float, float, str] | None = None

    def at(self, x: float, y: float) -> str:
        """The visibility at (x, y). The robot asks every control tick and moves ~1 cm per tick, so the
        answer is kept with the distance within which it cannot change (see `_evaluate`)."""
        cached = self._cached
        if cached is not None and abs(x - cached[0]) + abs(y - cached[1]) < cached[2]:
            return cached[3]
        visibility, safe = self._evaluate(x, y)
        self._cached = (x, y, safe, visibility)
        return visibility

    def _evaluate(self, x: float, y: float) -> tuple[str, float]:
        """(visibility, safe distance). Every test the answer depends on (inside a smoke disc, nearest
        corridor, within reach of its ends, nearest node) is on a quantity that moves by at most the
        distance the point moves — scaled by the corridor's length for its fraction t —, so the answer
        holds within half the smallest margin to a threshold (less a bound on rounding)."""
        p = np.array((x, y))
        d2 = np.einsum("ij,ij->i", self._xy - p, self._xy - p)
        worst = int(self._rank[d2 <= self._radius2].max(initial=-1))
        margins = [float(np.min(np.abs(np.sqrt(d2) - math.sqrt(self._radius2))))]
        if len(self._a):
            t_raw = np.einsum("ij,ij->i", p - self._start, self._dir) / self._len2
            t = np.clip(t_raw, 0.0, 1.0)
            off = self._start + t[:, None] * self._dir - p
            dist2 = np.einsum("ij,ij->i", off, off)
            k = int(np.argmin(dist2))
            if t[k] <= self._reach:
                worst = max(worst, int(self._rank[self._a[k]]))
            if t[k] >= 1.0 - self._reach:
                worst = max(worst, int(self._rank[self._b[k]]))
            margins += _half_gap(dist2)
            length = math.sqrt(float(self._len2[k]))
            margins += [abs(float(t_raw[k]) - self._reach) * length, abs(float(t_raw[k]) - 1.0 + self._reach) * length]
        if worst < 0:
            worst = int(self._rank[np.argmin(d2)])
            margins += _half_gap(d2)
        return VISIBILITIES[worst], 0.5 * min(margins) - ROUNDING_M


def _half_gap(squared: np.ndarray) -> list[float]:
    """[half the gap between the nearest and second-nearest of squared distances], or [] with fewer than two:
    how far the point may move before which one is nearest can change."""
    if len(squared) < 2:
        return []
    first, second = np.sqrt(np.partition(squared, 1)[:2])
    return [0.5 * float(second - first)]


class RandomDraws:
    """Uniform and standard-normal draws served from blocks of a numpy Generator: one call into numpy per
    `BLOCK` draws instead of one or more a tick. A seed still fixes the whole sensing history."""

    BLOCK = 512

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._uniform: list[float] = []
        self._normal: list[float] = []
        self._u = self._n = 0

    def uniform(self) -> float:
        """One draw from U[0, 1)."""
        if self._u == len(self._uniform):
            self._uniform, self._u = self.rng.random(self.BLOCK).tolist(), 0
        self._u += 1
        return self._uniform[self._u - 1]

    def normal(self) -> float:
        """One standard-normal draw."""
        if self._n == len(self._normal):
            self._normal, self._n = self.rng.standard_normal(self.BLOCK).tolist(), 0
        self._n += 1
        return self._normal[self._n - 1]


def draws_of(rng: np.random.Generator | RandomDraws) -> RandomDraws:
    """`rng` itself when it is the trial's `RandomDraws`, else a block stream over the bare Generator."""
    return rng if isinstance(rng, RandomDraws) else RandomDraws(rng)


def wheel_odometry(d_left_rad: float, d_right_rad: float, rng: np.random.Generator | RandomDraws,
                   config: LocalizationConfig | None = None) -> tuple[float, float]:
    """Encoder angle deltas that differ from the true wheel motion by the configured slip.

    The EKF's process noise assumes the odometry's distance and heading errors are random walks
    (variance per metre and per radian). A world whose physics slips less than that feeds the true
    wheel angles through here, so the filter meets the error it was tuned for. Pass the trial's
    `RandomDraws` on a hot path (a bare Generator is wrapped for this call).
    """
    config = localization_or_default(config)
    draws = draws_of(rng)
    r, b = config.wheel_radius, config.track_width
    d = 0.5 * r * (d_left_rad + d_right_rad)
    dth = r * (d_right_rad - d_left_rad) / b
    var_d = config.slip_dist_per_m * abs(d) + config.slip_dist_per_rad * abs(dth)
    var_t = config.slip_heading_per_m * abs(d) + config.slip_heading_per_rad * abs(dth)
    d += math.sqrt(var_d) * draws.normal()
    dth += math.sqrt(var_t) * draws.normal()
    return (d - 0.5 * b * dth) / r, (d + 0.5 * b * dth) / r


class BeaconReceiver:
    """The beacon detections of one control tick, seen from where the robot truly is.

    Each in-range beacon is detected with the visibility's odds; only the nearest `max_landmarks_per_tick`
    detections are reported, their range and bearing with Gaussian noise and, rarely, a reflection's
    extra range. Beacons are bucketed on a grid as coarse as the longest detection range, so a tick
    tests only those in the 3 x 3 cells around the robot.
    """

    def __init__(self, landmarks: np.ndarray, config: LocalizationConfig | None = None):
        self.config = config = localization_or_default(config)
        self.cell = max(max(p.landmark_max_range for p in config.sensing.values()), 1e-6)
        self._buckets: dict[tuple[int, int], list[tuple[float, float]]] = {}
        for lx, ly in np.asarray(landmarks, float).reshape(-1, 2).tolist():
            key = (math.floor(lx / self.cell), math.floor(ly / self.cell))
            self._buckets.setdefault(key, []).append((lx, ly))
        self._near: dict[tuple[int, int], list[tuple[float, float]]] = {}

    def _candidates(self, x: float, y: float) -> list[tuple[float, float]]:
        key = (math.floor(x / self.cell), math.floor(y / self.cell))
        near = self._near.get(key)
        if near is None:
            i, j = key
            near = self._near[key] = [b for di in (-1, 0, 1) for dj in (-1, 0, 1)
                                      for b in self._buckets.get((i + di, j + dj), ())]
        return near

    def sense(self, true_pose: Pose, visibility: str, draws: RandomDraws) -> list[Observation]:
        config = self.config
        prof = config.sensing[visibility]
        x, y, theta = true_pose
        p_detect, max_range = prof.landmark_detect_prob, prof.landmark_max_range
        seen = []
        for lx, ly in self._candidates(x, y):
            r = math.hypot(lx - x, ly - y)
            if r <= max_range and draws.uniform() < p_detect:
                seen.append((r, lx, ly))
        if not seen:
            return []
        if len(seen) > config.max_landmarks_per_tick:
            seen.sort(key=lambda hit: hit[0])
            del seen[config.max_landmarks_per_tick:]
        range_sigma, bearing_sigma = prof.range_sigma, prof.bearing_sigma
        lo, span = config.outlier_range_min, config.outlier_range_max - config.outlier_range_min
        observations = []
        for r, lx, ly in seen:
            rho = r + range_sigma * draws.normal()
            if draws.uniform() < prof.outlier_prob:
                rho += lo + span * draws.uniform()
            bearing = wrap_angle(math.atan2(ly - y, lx - x) - theta + bearing_sigma * draws.normal())
            observations.append(Observation((lx, ly), max(rho, 0.0), bearing, range_sigma, bearing_sigma))
        return observations


def sense_landmarks(true_pose: Pose, landmarks: np.ndarray, visibility: str, rng: np.random.Generator | RandomDraws,
                    config: LocalizationConfig | None = None) -> list[Observation]:
    """One tick of `BeaconReceiver` over the (n, 2) array `landmarks` (built for this call: a drive keeps one)."""
    return BeaconReceiver(landmarks, config).sense(true_pose, visibility, draws_of(rng))


def target_detection_probability(true_pose: Pose, estimated_pose: Pose, marker: Sequence[float],
                                 visibility: str, config: LocalizationConfig | None = None) -> float:
    """Chance that the inspection camera recognises the marker this attempt.

    The robot points its camera where its *estimate* says the marker is; whether the marker is in
    view and in range is decided from the *true* pose. In view, the visibility's odds are cut by
    1 / (1 + gap / pose_gap_scale), gap being the position error: a robot that thinks it stands
    elsewhere frames the marker at the wrong standoff and focus.
    """
    config = localization_or_default(config)
    prof = config.sensing[visibility]
    tx, ty, tth = true_pose
    ex, ey, eth = estimated_pose
    mx, my = float(marker[0]), float(marker[1])
    if math.hypot(mx - tx, my - ty) > prof.target_max_range:
        return 0.0
    pointing = tth + (math.atan2(my - ey, mx - ex) - eth)
    off_axis = wrap_angle(math.atan2(my - ty, mx - tx) - pointing)
    if abs(off_axis) > 0.5 * config.target_fov:
        return 0.0
    gap = math.hypot(ex - tx, ey - ty)
    return prof.target_detect_prob / (1.0 + gap / config.pose_gap_scale)


def detect_target(true_pose: Pose, estimated_pose: Pose, marker: Sequence[float], visibility: str,
                  rng: np.random.Generator, config: LocalizationConfig | None = None) -> bool:
    """One inspection attempt: one uniform draw against `target_detection_probability`."""
    config = localization_or_default(config)
    return bool(rng.random() < target_detection_probability(true_pose, estimated_pose, marker, visibility,
                                                           config))
