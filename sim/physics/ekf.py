"""Localization: an EKF on the planar pose (x, y, θ) from wheel odometry, beacon range–bearing and
rangefinder ranges to mapped walls.

`LocalizationEKF` subclasses filterpy's `ExtendedKalmanFilter` and keeps its attributes (x, P, F, Q,
R, H, y, S, SI, K, z, x_prior/P_prior, x_post/P_post) current, but replaces predict/update by closed
forms for this 3-state problem, compiled in `ekf_kernels`: filterpy's generic matrix path costs ≈ 60 µs a
call (see benchmarks/bench_ekf.py), more than a whole 50 Hz control tick may spend. The state is Python
floats and the matrices are built only when read (`_FromFloats`), so a tick allocates none.

Confidence (the number the supervisor reads) is derived from the filter, see `confidence`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from memoguard.config import confidence_level
from memoguard.vocabulary import ConfidenceLevel
from memoguard.sim.physics import ekf_kernels as kernels
from memoguard.sim.physics.sensing import NO_WALLS, Observation, Pose, WallBeams, wrap_angle
from memoguard.sim.physics.sensing_config import LocalizationConfig, localization_or_default

Sym3 = tuple[float, float, float, float, float, float]
"""A symmetric 3x3 matrix by its upper triangle: (p00, p01, p02, p11, p12, p22)."""


class ConfidenceMap:
    """Position uncertainty → confidence, and back.

    g(σ) = 1 / (1 + (σ/σ½)ⁿ) with σ = √λmax(P_xy): a logistic in log σ, monotone, 1 at a perfect
    fix and 0 when lost. Its two parameters are fixed by the paper's level boundaries: g equals the
    high boundary (0.85) at `sigma_at_high` and the medium boundary (0.6) at `sigma_at_medium`, so
    the levels mean physical uncertainties (10 cm: can drive a corridor; 25 cm: will touch walls).
    """

    def __init__(self, config: LocalizationConfig):
        high = next(lo for level, lo, _ in config.confidence_ranges if level == ConfidenceLevel.HIGH)
        medium = next(lo for level, lo, _ in config.confidence_ranges if level == ConfidenceLevel.MEDIUM)
        odds_high, odds_medium = (1.0 - high) / high, (1.0 - medium) / medium
        self.exponent = math.log(odds_high / odds_medium) / math.log(config.sigma_at_high / config.sigma_at_medium)
        self.sigma_half = config.sigma_at_high / odds_high ** (1.0 / self.exponent)

    def confidence(self, sigma: float) -> float:
        return 1.0 / (1.0 + (sigma / self.sigma_half) ** self.exponent)

    def sigma(self, confidence: float) -> float:
        """Inverse of `confidence`, for a start covariance matching a scenario's initial confidence."""
        c = min(max(confidence, 1e-9), 1.0)
        return self.sigma_half * ((1.0 - c) / c) ** (1.0 / self.exponent)


class _FromFloats:
    """A filterpy attribute built, only when read, from the floats the filter keeps in `source` (an attribute
    holding a tuple the filter replaces on every write). An assigned array is kept until the next write."""

    def __init__(self, source: str, build: Callable[[Any], np.ndarray]):
        self.source, self.build = source, build

    def __set_name__(self, owner: type, name: str) -> None:
        self.key = f"_built_{name}"

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        source = obj.__dict__.get(self.source)
        built = obj.__dict__.get(self.key)
        if built is None or built[0] is not source:
            built = obj.__dict__[self.key] = (source, self.build(source))
        return built[1]

    def __set__(self, obj, value) -> None:
        obj.__dict__[self.key] = (obj.__dict__.get(self.source), value)


def _matrix(p: Sym3) -> np.ndarray:
    p00, p01, p02, p11, p12, p22 = p
    return np.array(((p00, p01, p02), (p01, p11, p12), (p02, p12, p22)))


def _sym(m) -> Sym3:
    m = np.asarray(m, float)
    return (float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[1, 1]), float(m[1, 2]), float(m[2, 2]))


class LocalizationEKF(ExtendedKalmanFilter):
    """Planar pose EKF: unicycle odometry with slip noise, gated beacon and wall updates, a confidence estimate.

    Call `predict(d_left_rad, d_right_rad)` once per control tick with the wheel encoders' angle
    change, then `update_scan(beacons, walls)` with that scan's detections (possibly none): its beacon
    detections, then its wall beams, each gated at the estimate the ones before it left.

    Confidence, in [0, 1], is what the supervisor reads. Two stages:

    1. The filter's verdict T = g(√λmax(P_xy)) · support · agreement.
       * g (`ConfidenceMap`) is monotone in the worst-direction position σ; the paper's level
         boundaries sit at σ = 10 cm (0.85) and 25 cm (0.6).
       * support = floor + (1 − floor)·exp(−s_fix / `corroboration_length`), s_fix being the wheel
         travel since the last accepted beacon fix. Without innovations the covariance is a model's
         extrapolation that nothing checks, so it is not taken at face value: this is what makes
         smoke cost confidence at once, before the dead-reckoning covariance has grown.
       * agreement is 1 while the running average of NIS/2 (expected 1) is ≤ `nis_ok`, falling
         linearly to `agreement_floor` at `nis_bad`; gated-out detections count at the gate. A
         filter whose innovations exceed what its covariance predicts is overconfident.
    2. The reported confidence c follows T along the wheel travel Δs (turning included), at the
       graph world's pace, so contracts and memories calibrated on the graph world carry over:
       * up: by at most `confidence_max_gain_per_m`·Δs (0.011/m: +0.05 over a 4.5 m edge). Trust
         is earned by consistent evidence from new viewpoints, not granted by one fix after a
         stretch in smoke, which may be a false association; standing still earns none.
       * down: by `confidence_fall_per_m`·Δs of the gap (3 %/m). Light smoke leaves T a little
         below c and erodes it slowly (low ≈ −0.02 per 5 m edge, settling in medium at 0.75–0.8,
         where fixes about once a second hold σ near 8 cm); dense smoke drives T to ~0.05 and c
         falls ≈ −0.09 per edge for the first five edges (near_zero), then more slowly as it nears
         T, while σ and the true error grow by dead reckoning.
    """

    F = _FromFloats("_motion", lambda m: np.array(((1.0, 0.0, m[0]), (0.0, 1.0, m[1]), (0.0, 0.0, 1.0))))
    Q = _FromFloats("_motion", lambda m: _matrix(m[2]))
    x_prior = _FromFloats("_prior", lambda s: np.array(s[0]))
    P_prior = _FromFloats("_prior", lambda s: _matrix(s[1]))
    x_post = _FromFloats("_post", lambda s: np.array(s[0]))
    P_post = _FromFloats("_post", lambda s: _matrix(s[1]))
    z = _FromFloats("_measured", lambda m: np.array(m.z))
    H = _FromFloats("_measured", lambda m: np.array(m.h).reshape(-1, 3))
    R = _FromFloats("_measured", lambda m: np.diag(m.var))
    y = _FromFloats("_measured", lambda m: np.array(m.y))
    S = _FromFloats("_measured", lambda m: m.innovation_covariance())
    SI = _FromFloats("_measured", lambda m: np.linalg.inv(m.innovation_covariance()))
    K = _FromFloats("_measured", lambda m: _matrix(m.prior) @ np.array(m.h).reshape(-1, 3).T
                    @ np.linalg.inv(m.innovation_covariance()))

    def __init__(self, pose: Pose, confidence: float, config: LocalizationConfig | None = None):
        config = localization_or_default(config)
        self._x: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._p: Sym3 = (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
        super().__init__(dim_x=3, dim_z=2)
        self.config = config
        self.confidence_map = ConfidenceMap(config)
        sigma = max(self.confidence_map.sigma(confidence), config.min_position_sigma)
        self._x = (float(pose[0]), float(pose[1]), wrap_angle(float(pose[2])))
        self._p = (sigma ** 2, 0.0, 0.0, sigma ** 2, 0.0, config.initial_heading_sigma ** 2)
        self._prior = self._post = (self._x, self._p)
        self._gate = config.gate
        self._confidence = min(max(confidence, 0.0), 1.0)
        self._nis_avg = 1.0
        self._since_fix = 0.0
        cmap = self.confidence_map
        self._prm = tuple(float(v) for v in (
            config.wheel_radius, config.track_width, config.slip_dist_per_m, config.slip_dist_per_rad,
            config.slip_heading_per_m, config.slip_heading_per_rad, cmap.exponent, cmap.sigma_half,
            config.support_floor, config.corroboration_length, config.nis_ok, config.nis_bad,
            config.agreement_floor, config.confidence_max_gain_per_m, config.confidence_fall_per_m))
        """The constants `ekf_kernels` reads, in its order (one float tuple: one compiled signature)."""

    # --- the state, as filterpy's attributes -------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The state estimate (a fresh array: writing into it does not move the filter; assign instead)."""
        return np.array(self._x)

    @x.setter
    def x(self, value) -> None:
        v = np.asarray(value, float).ravel()
        self._x = (float(v[0]), float(v[1]), float(v[2]))

    @property
    def P(self) -> np.ndarray:
        return _matrix(self._p)

    @P.setter
    def P(self, value) -> None:
        self._p = _sym(value)

    # --- motion ---------------------------------------------------------------------------------
    def predict(self, d_left_rad: float, d_right_rad: float) -> None:  # type: ignore[override]
        """Propagate by one tick of wheel odometry (encoder angle deltas, radians); the reported confidence
        first moves towards the filter's verdict by this tick's travel."""
        x, y, th = self._x
        self._x, self._p, self._motion, self._confidence, self._since_fix = kernels.predict(
            x, y, th, self._p, self._confidence, self._since_fix, self._nis_avg, float(d_left_rad),
            float(d_right_rad), self._prm)
        self._prior = (self._x, self._p)

    # --- measurement ----------------------------------------------------------------------------
    def update(self, observations: Iterable[Observation]) -> int:  # type: ignore[override]
        """Beacon detections alone (`update_scan` without wall beams); returns how many were used."""
        return self.update_scan(observations, NO_WALLS)

    def update_walls(self, walls: WallBeams) -> int:
        """Wall beams alone (`update_scan` without beacons); returns how many were used."""
        return self.update_scan((), walls)

    def update_scan(self, beacons: Iterable[Observation], walls: WallBeams) -> int:
        """One scan's beacon detections and wall beams; returns how many were used.

        Beacons: sequential range–bearing updates. A detection is skipped when the beacon is closer
        than `min_range_to_sigma` position σ (the linearization would be wrong) and rejected when its
        NIS, linearized at the prior, exceeds the χ²(2) gate. An accepted update that moves the
        estimate by more than `relinearize_ratio` of the range is iterated (IEKF): re-linearized at the
        new estimate, so a first fix against a broad prior does not lock the filter onto a wrong
        position. Beacon fixes alone count as corroboration (`_since_fix`).

        Walls: then the scan's beams, each a range to a known line (`_update_walls`). A corridor's side
        walls pin the robot's distance from them and its heading, not where along the corridor it is:
        what keeps a robot centred in smoke, where no beacon is in range. A beam whose innovation fails
        the χ²(1) gate (debris, an open doorway) or that grazes its wall is dropped.
        """
        used = self._update_beacons(beacons)
        if len(walls):
            used += self._update_walls(walls)
        if used:
            self._post = (self._x, self._p)
            self._log_likelihood = self._likelihood = self._mahalanobis = None
        return used

    def _update_beacons(self, observations: Iterable[Observation]) -> int:
        rows = [(ob.landmark[0], ob.landmark[1], ob.range, ob.bearing, ob.range_sigma, ob.bearing_sigma)
                for ob in observations]
        if not rows:
            return 0
        cfg = self.config
        x, y, th = self._x
        pose, cov, self._nis_avg, accepted, last = kernels.update_beacons(
            x, y, th, self._p, self._nis_avg, np.array(rows, float), self._gate, cfg.nis_weight,
            cfg.min_range_to_sigma ** 2, cfg.max_iterations, cfg.relinearize_ratio)
        if accepted:
            self._since_fix = 0.0
            self._x, self._p = pose, cov
            prior, h_range, h_bearing, variance, z, innovation = last
            self._measured = _Measured(prior, (h_range, h_bearing), variance, z, innovation)
        return accepted

    def _update_walls(self, walls: WallBeams) -> int:
        """Sequential scalar updates on the beams (`ekf_kernels.update_walls`). A grazing beam (|u·n| < 0.2:
        its range is hypersensitive to heading) or one failing the χ²(1) gate is dropped. Each beam is gated
        at the estimate the beams before it left: stacked and gated at the prior, beams on debris or a
        barrier that read a few centimetres short got through together and dragged the estimate (a
        barrier's retreat ended lost 7 times in 12 against 0)."""
        cfg = self.config
        noise = cfg.wall_range_sigma_m ** 2
        x, y, th = self._x
        ox, oy = walls.sensor_offset
        pose, cov, used, last = kernels.update_walls(x, y, th, self._p, walls.beams, ox, oy, noise, cfg.wall_gate_chi2)
        if used:
            self._x, self._p = pose, cov
            prior, h, r, innovation = last
            self._measured = _Measured(prior, (h,), (noise,), (r,), (innovation,))
        return used

    # --- what the controller and the supervisor read ----------------------------------------------
    def pose(self) -> Pose:
        return self._x

    def position_covariance(self) -> np.ndarray:
        p00, p01, _, p11, _, _ = self._p
        return np.array(((p00, p01), (p01, p11)))

    def position_sigma(self) -> float:
        """√λmax(P_xy): the 1-σ position error along the worst direction, metres."""
        p00, p01, _, p11, _, _ = self._p
        return kernels.worst_sigma(p00, p01, p11)

    def consistency(self) -> float:
        """Support × agreement, in (0, 1]: how far the innovations vouch for the covariance."""
        return kernels.consistency(self._since_fix, self._nis_avg, self._prm)

    def target_confidence(self) -> float:
        """The filter's verdict T that the reported confidence follows."""
        p00, p01, _, p11, _, _ = self._p
        return kernels.target_confidence(p00, p01, p11, self._since_fix, self._nis_avg, self._prm)

    @property
    def confidence(self) -> float:
        return self._confidence

    def confidence_level(self) -> ConfidenceLevel:
        return confidence_level(self.config.confidence_ranges, self._confidence)

    def nees(self, true_pose: Pose) -> float:
        """Normalized estimation error squared eᵀP⁻¹e (heading error wrapped); χ²(3) if consistent."""
        x, y, th = self._x
        e = np.array((true_pose[0] - x, true_pose[1] - y, wrap_angle(true_pose[2] - th)))
        return float(e @ np.linalg.solve(self.P, e))


class _Measured:
    """The last update's linearized measurement (one beacon detection or one wall beam), from which filterpy's
    z, H, R, y, S, SI and K are built when read."""

    __slots__ = ("prior", "h", "var", "z", "y")

    def __init__(self, prior: Sym3, h, var, z, y):
        self.prior, self.h, self.var, self.z, self.y = prior, h, var, z, y

    def innovation_covariance(self) -> np.ndarray:
        """S = H P⁻ Hᵀ + R, P⁻ the covariance this update started from."""
        h = np.array(self.h).reshape(-1, 3)
        return h @ _matrix(self.prior) @ h.T + np.diag(self.var)
