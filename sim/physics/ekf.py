"""Localization: an EKF on the planar pose (x, y, θ) from wheel odometry, beacon range–bearing and
rangefinder ranges to mapped walls.

`LocalizationEKF` subclasses filterpy's `ExtendedKalmanFilter` and keeps its attributes (x, P, F, Q,
R, H, y, S, SI, K, z, x_prior/P_prior, x_post/P_post) current, but replaces predict/update by closed
forms for this 3-state problem, run on Python floats: filterpy's generic matrix path costs ≈ 60 µs a
call (see benchmarks/bench_ekf.py), more than a whole 50 Hz control tick may spend. The matrices are
built only when read (`_FromFloats`), so a tick allocates none.

Confidence (the number the supervisor reads) is derived from the filter, see `confidence`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from memoguard.config import confidence_level
from memoguard.vocabulary import ConfidenceLevel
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
        """Propagate by one tick of wheel odometry (encoder angle deltas, radians)."""
        cfg = self.config
        dl = cfg.wheel_radius * d_left_rad
        dr = cfg.wheel_radius * d_right_rad
        travel = 0.5 * (abs(dl) + abs(dr))
        x, y, th = self._x
        p00, p01, p02, p11, p12, p22 = self._p
        self._step_confidence(travel, self._target(p00, p01, p11))
        self._since_fix += travel
        d = 0.5 * (dl + dr)
        dth = (dr - dl) / cfg.track_width
        mid = th + 0.5 * dth
        c, s = math.cos(mid), math.sin(mid)
        u, v = -d * s, d * c  # ∂(x, y)/∂θ of the midpoint unicycle step
        var_d = cfg.slip_dist_per_m * abs(d) + cfg.slip_dist_per_rad * abs(dth)
        var_t = cfg.slip_heading_per_m * abs(d) + cfg.slip_heading_per_rad * abs(dth)
        # Q = V diag(var_d, var_t) Vᵀ with V = ∂f/∂(d, dθ) = [[c, u/2], [s, v/2], [0, 1]].
        q = (var_d * c * c + 0.25 * var_t * u * u, var_d * c * s + 0.25 * var_t * u * v, 0.5 * var_t * u,
             var_d * s * s + 0.25 * var_t * v * v, 0.5 * var_t * v, var_t)
        # F P Fᵀ with F = I + (u, v, 0) in column θ.
        n02, n12 = p02 + u * p22, p12 + v * p22
        self._x = (x + d * c, y + d * s, wrap_angle(th + dth))
        self._p = (p00 + u * (p02 + n02) + q[0], p01 + u * p12 + v * n02 + q[1], n02 + q[2],
                   p11 + v * (p12 + n12) + q[3], n12 + q[4], p22 + var_t)
        self._motion = (u, v, q)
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
        cfg = self.config
        x, y, th = self._x
        p00, p01, p02, p11, p12, p22 = self._p
        gate, weight = self._gate, cfg.nis_weight
        linear_range2 = cfg.min_range_to_sigma ** 2
        accepted = 0
        for ob in observations:
            lx, ly = ob.landmark
            if (lx - x) ** 2 + (ly - y) ** 2 < linear_range2 * _worst_sigma(p00, p01, p11) ** 2:
                continue  # too close for the uncertainty: H varies across the ellipse
            rr, rb = ob.range_sigma ** 2, ob.bearing_sigma ** 2
            xl, yl, tl = x, y, th  # linearization point
            for iteration in range(cfg.max_iterations):
                dx, dy = lx - xl, ly - yl
                q = dx * dx + dy * dy
                rho = math.sqrt(q)
                # H = [[a0, a1, 0], [b0, b1, -1]] at the linearization point
                a0, a1 = -dx / rho, -dy / rho
                b0, b1 = dy / q, -dx / q
                ex, ey, et = x - xl, y - yl, wrap_angle(th - tl)
                yr = ob.range - rho - (a0 * ex + a1 * ey)
                yb = wrap_angle(ob.bearing - math.atan2(dy, dx) + tl) - (b0 * ex + b1 * ey - et)
                # PHᵀ columns
                ka0 = p00 * a0 + p01 * a1
                ka1 = p01 * a0 + p11 * a1
                ka2 = p02 * a0 + p12 * a1
                kb0 = p00 * b0 + p01 * b1 - p02
                kb1 = p01 * b0 + p11 * b1 - p12
                kb2 = p02 * b0 + p12 * b1 - p22
                s00 = a0 * ka0 + a1 * ka1 + rr
                s01 = a0 * kb0 + a1 * kb1
                s11 = b0 * kb0 + b1 * kb1 - kb2 + rb
                det = s00 * s11 - s01 * s01
                i00, i01, i11 = s11 / det, -s01 / det, s00 / det
                if iteration == 0:
                    nis = yr * (i00 * yr + i01 * yb) + yb * (i01 * yr + i11 * yb)
                    self._nis_avg += weight * (0.5 * min(nis, gate) - self._nis_avg)
                    if nis > gate:
                        break
                # K = PHᵀ S⁻¹
                k00, k01 = ka0 * i00 + kb0 * i01, ka0 * i01 + kb0 * i11
                k10, k11 = ka1 * i00 + kb1 * i01, ka1 * i01 + kb1 * i11
                k20, k21 = ka2 * i00 + kb2 * i01, ka2 * i01 + kb2 * i11
                nx, ny = x + k00 * yr + k01 * yb, y + k10 * yr + k11 * yb
                step = math.hypot(nx - xl, ny - yl)
                xl, yl, tl = nx, ny, wrap_angle(th + k20 * yr + k21 * yb)
                if step <= cfg.relinearize_ratio * rho:
                    break
            if nis > gate:
                continue
            accepted += 1
            self._measured = _Measured((p00, p01, p02, p11, p12, p22), ((a0, a1, 0.0), (b0, b1, -1.0)), (rr, rb),
                                       (ob.range, ob.bearing), (yr, yb))
            x, y, th = xl, yl, tl
            # P ← P − K (PHᵀ)ᵀ with the last linearization, upper triangle
            p00 -= k00 * ka0 + k01 * kb0
            p01 -= k00 * ka1 + k01 * kb1
            p02 -= k00 * ka2 + k01 * kb2
            p11 -= k10 * ka1 + k11 * kb1
            p12 -= k10 * ka2 + k11 * kb2
            p22 -= k20 * ka2 + k21 * kb2
        if accepted:
            self._since_fix = 0.0
            self._x, self._p = (x, y, th), (p00, p01, p02, p11, p12, p22)
        return accepted

    def _update_walls(self, walls: WallBeams) -> int:
        """Sequential scalar updates on the beams: for sensor position p, beam direction u, wall point q and
        normal n, h = ((q − p)·n)/(u·n). A grazing beam (|u·n| < 0.2: its range is hypersensitive to
        heading) or one failing the χ²(1) gate is dropped. Each beam is gated at the estimate the beams
        before it left: stacked and gated at the prior, beams on debris or a barrier that read a few
        centimetres short got through together and dragged the estimate (a barrier's retreat ended lost
        7 times in 12 against 0)."""
        cfg = self.config
        noise, gate = cfg.wall_range_sigma_m ** 2, cfg.wall_gate_chi2
        x, y, th = self._x
        p00, p01, p02, p11, p12, p22 = self._p
        ox, oy = walls.sensor_offset
        used, last = 0, None
        for angle, (qx, qy), (nx, ny), r in zip(walls.beam_angle, walls.line_point, walls.line_normal, walls.range):
            c, s = math.cos(th), math.sin(th)
            px, py = x + c * ox - s * oy, y + s * ox + c * oy
            a = th + angle
            ux, uy = math.cos(a), math.sin(a)
            un = ux * nx + uy * ny
            if -0.2 < un < 0.2:
                continue
            expected = ((qx - px) * nx + (qy - py) * ny) / un
            h0, h1 = -nx / un, -ny / un
            h2 = -((-s * ox - c * oy) * nx + (c * ox - s * oy) * ny) / un - expected * (ux * ny - uy * nx) / un
            g0 = p00 * h0 + p01 * h1 + p02 * h2  # P hᵀ
            g1 = p01 * h0 + p11 * h1 + p12 * h2
            g2 = p02 * h0 + p12 * h1 + p22 * h2
            variance = h0 * g0 + h1 * g1 + h2 * g2 + noise
            innovation = r - expected
            if innovation * innovation > gate * variance:
                continue
            last = ((p00, p01, p02, p11, p12, p22), (h0, h1, h2), r, innovation)
            k0, k1, k2 = g0 / variance, g1 / variance, g2 / variance  # K = P hᵀ / S
            x, y, th = x + k0 * innovation, y + k1 * innovation, wrap_angle(th + k2 * innovation)
            p00, p01, p02 = p00 - k0 * g0, p01 - k0 * g1, p02 - k0 * g2  # P − K (P hᵀ)ᵀ, upper triangle
            p11, p12, p22 = p11 - k1 * g1, p12 - k1 * g2, p22 - k2 * g2
            used += 1
        if used:
            self._x, self._p = (x, y, th), (p00, p01, p02, p11, p12, p22)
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
        return _worst_sigma(p00, p01, p11)

    def consistency(self) -> float:
        """Support × agreement, in (0, 1]: how far the innovations vouch for the covariance."""
        cfg = self.config
        support = cfg.support_floor + (1.0 - cfg.support_floor) * math.exp(-self._since_fix / cfg.corroboration_length)
        excess = (self._nis_avg - cfg.nis_ok) / (cfg.nis_bad - cfg.nis_ok)
        agreement = 1.0 - (1.0 - cfg.agreement_floor) * min(max(excess, 0.0), 1.0)
        return support * agreement

    def target_confidence(self) -> float:
        """The filter's verdict T that the reported confidence follows."""
        p00, p01, _, p11, _, _ = self._p
        return self._target(p00, p01, p11)

    def _target(self, p00: float, p01: float, p11: float) -> float:
        return self.confidence_map.confidence(_worst_sigma(p00, p01, p11)) * self.consistency()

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

    def _step_confidence(self, travel: float, target: float) -> None:
        cfg = self.config
        gap = target - self._confidence
        if gap > 0.0:
            self._confidence += min(gap, cfg.confidence_max_gain_per_m * travel)
        else:
            self._confidence += gap * min(1.0, cfg.confidence_fall_per_m * travel)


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


def _worst_sigma(p00: float, p01: float, p11: float) -> float:
    """√ of the largest eigenvalue of [[p00, p01], [p01, p11]]."""
    return math.sqrt(0.5 * (p00 + p11) + math.hypot(0.5 * (p00 - p11), p01))
