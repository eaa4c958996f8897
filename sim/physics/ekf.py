"""Localization: an EKF on the planar pose (x, y, θ) from wheel odometry and beacon range–bearing.

`LocalizationEKF` subclasses filterpy's `ExtendedKalmanFilter` and keeps its attributes (x, P, F, Q,
R, H, y, S, SI, K, z, x_prior/P_prior, x_post/P_post) current, but replaces predict/update by closed
forms for this 3-state, 2-measurement problem: filterpy's generic matrix path costs several times
the ~50 µs a 50 Hz control tick can spend inside the physics loop (see benchmarks/bench_ekf.py).

Confidence (the number the supervisor reads) is derived from the filter, see `confidence`.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from memoguard.config import confidence_level
from memoguard.vocabulary import ConfidenceLevel
from memoguard.sim.physics.sensing import Observation, Pose, WallObservation, wrap_angle
from memoguard.sim.physics.sensing_config import LocalizationConfig, localization_or_default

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


class LocalizationEKF(ExtendedKalmanFilter):
    """Planar pose EKF: unicycle odometry with slip noise, gated beacon updates, a confidence estimate.

    Call `predict(d_left_rad, d_right_rad)` once per control tick with the wheel encoders' angle
    change, then `update(observations)` with that tick's detections (possibly none). The per-tick
    Python work is a few dozen float operations; filterpy's numpy attributes are rebuilt once per call.

    Confidence, in [0, 1], is what the supervisor reads. Two stages:

    1. The filter's verdict T = g(√λmax(P_xy)) · support · agreement.
       * g (`ConfidenceMap`) is monotone in the worst-direction position σ; the paper's level
         boundaries sit at σ = 10 cm (0.85) and 25 cm (0.6).
       * support = floor + (1 − floor)·exp(−s_fix / `corroboration_length`), s_fix being the wheel
         travel since the last accepted fix. Without innovations the covariance is a model's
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

    def __init__(self, pose: Pose, confidence: float, config: LocalizationConfig | None = None):
        config = localization_or_default(config)
        super().__init__(dim_x=3, dim_z=2)
        self.config = config
        self.confidence_map = ConfidenceMap(config)
        sigma = max(self.confidence_map.sigma(confidence), config.min_position_sigma)
        self.x = np.array([pose[0], pose[1], wrap_angle(pose[2])], float)
        self.P = np.diag([sigma ** 2, sigma ** 2, config.initial_heading_sigma ** 2])
        self.x_prior = self.x_post = self.x
        self.P_prior = self.P_post = self.P
        self._gate = config.gate
        self._confidence = min(max(confidence, 0.0), 1.0)
        self._nis_avg = 1.0
        self._since_fix = 0.0

    # --- motion ---------------------------------------------------------------------------------
    def predict(self, d_left_rad: float, d_right_rad: float) -> None:  # type: ignore[override]
        """Propagate by one tick of wheel odometry (encoder angle deltas, radians)."""
        cfg = self.config
        dl = cfg.wheel_radius * d_left_rad
        dr = cfg.wheel_radius * d_right_rad
        travel = 0.5 * (abs(dl) + abs(dr))
        (x, y, th) = self.x.tolist()
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = self.P.tolist()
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
        q00 = var_d * c * c + 0.25 * var_t * u * u
        q01 = var_d * c * s + 0.25 * var_t * u * v
        q11 = var_d * s * s + 0.25 * var_t * v * v
        q02, q12 = 0.5 * var_t * u, 0.5 * var_t * v
        # F P Fᵀ with F = I + (u, v, 0) in column θ.
        n02, n12 = p02 + u * p22, p12 + v * p22
        n00 = p00 + u * (p02 + n02) + q00
        n01 = p01 + u * p12 + v * n02 + q01
        n11 = p11 + v * (p12 + n12) + q11
        self.x = np.array((x + d * c, y + d * s, wrap_angle(th + dth)))
        self.P = np.array(((n00, n01, n02 + q02), (n01, n11, n12 + q12), (n02 + q02, n12 + q12, p22 + var_t)))
        self.F = np.array(((1.0, 0.0, u), (0.0, 1.0, v), (0.0, 0.0, 1.0)))
        self.Q = np.array(((q00, q01, q02), (q01, q11, q12), (q02, q12, var_t)))
        self.x_prior, self.P_prior = self.x, self.P

    # --- measurement ----------------------------------------------------------------------------
    def update(self, observations: Iterable[Observation]) -> int:  # type: ignore[override]
        """Sequential range–bearing updates; returns how many were used.

        A detection is skipped when the beacon is closer than `min_range_to_sigma` position σ
        (the linearization would be wrong) and rejected when its NIS, linearized at the prior,
        exceeds the χ²(2) gate. An accepted update that moves the estimate by more than
        `relinearize_ratio` of the range is iterated (IEKF): re-linearized at the new estimate,
        so a first fix against a broad prior does not lock the filter onto a wrong position.
        """
        cfg = self.config
        (x, y, th) = self.x.tolist()
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = self.P.tolist()
        gate, weight = self._gate, cfg.nis_weight
        linear_range2 = cfg.min_range_to_sigma ** 2
        accepted = 0
        last = None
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
            x, y, th = xl, yl, tl
            # P ← P − K (PHᵀ)ᵀ with the last linearization, upper triangle
            p00 -= k00 * ka0 + k01 * kb0
            p01 -= k00 * ka1 + k01 * kb1
            p02 -= k00 * ka2 + k01 * kb2
            p11 -= k10 * ka1 + k11 * kb1
            p12 -= k10 * ka2 + k11 * kb2
            p22 -= k20 * ka2 + k21 * kb2
            last = (ob, a0, a1, b0, b1, yr, yb, s00, s01, s11, i00, i01, i11,
                    (k00, k01), (k10, k11), (k20, k21), rr, rb)
        if last is not None:
            self._since_fix = 0.0
            self.x = np.array((x, y, th))
            self.P = np.array(((p00, p01, p02), (p01, p11, p12), (p02, p12, p22)))
            (ob, a0, a1, b0, b1, yr, yb, s00, s01, s11, i00, i01, i11, *k, rr, rb) = last
            self.z = np.array((ob.range, ob.bearing))
            self.H = np.array(((a0, a1, 0.0), (b0, b1, -1.0)))
            self.y = np.array((yr, yb))
            self.S = np.array(((s00, s01), (s01, s11)))
            self.SI = np.array(((i00, i01), (i01, i11)))
            self.K = np.array(k[:3])
            self.R = np.array(((rr, 0.0), (0.0, rb)))
            self._log_likelihood = self._likelihood = self._mahalanobis = None
        self.x_post, self.P_post = self.x, self.P
        return accepted

    def update_walls(self, observations: Iterable[WallObservation]) -> int:
        """Sequential scalar updates on rangefinder beams that hit a known wall; returns how many were used.

        A corridor's side walls are lines in the map: a beam's range to one pins the robot's distance
        from it and its heading, not where along the corridor it is. This is what keeps a robot centred in
        smoke, where no beacon is in range. h = ((q − p)·n)/(u·n) for sensor position p, beam direction u,
        wall point q and normal n; a beam whose innovation fails the χ²(1) gate (debris, an open doorway)
        is dropped. Beacon fixes alone count as corroboration for the confidence (`_since_fix`).
        """
        gate, noise = self.config.wall_gate_chi2, self.config.wall_range_sigma_m ** 2
        x, y, th = self.x.tolist()
        P = self.P
        accepted = 0
        for ob in observations:
            c, s = math.cos(th), math.sin(th)
            ox, oy = ob.sensor_offset
            px, py = x + c * ox - s * oy, y + s * ox + c * oy
            a = th + ob.beam_angle
            ux, uy = math.cos(a), math.sin(a)
            nx, ny = ob.line_normal
            un = ux * nx + uy * ny
            if abs(un) < 0.2:  # grazing beam: the range is hypersensitive to heading
                continue
            expected = ((ob.line_point[0] - px) * nx + (ob.line_point[1] - py) * ny) / un
            dp_dth = (-s * ox - c * oy, c * ox - s * oy)
            du_dth_n = -uy * nx + ux * ny
            H = np.array((-nx / un, -ny / un,
                          -(dp_dth[0] * nx + dp_dth[1] * ny) / un - expected * du_dth_n / un))
            # P Hᵀ and H P Hᵀ stay BLAS products (their sums use fused multiply-adds, which Python floats cannot)
            PH = P.dot(H)
            S = float(H.dot(PH)) + noise
            innovation = ob.range - expected
            if innovation * innovation / S > gate:
                continue
            g0, g1, g2 = PH.tolist()
            k0, k1, k2 = g0 / S, g1 / S, g2 / S  # K = P Hᵀ / S
            x, y, th = x + k0 * innovation, y + k1 * innovation, wrap_angle(th + k2 * innovation)
            (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = P.tolist()  # P − K (P Hᵀ)ᵀ
            P = np.array(((p00 - k0 * g0, p01 - k0 * g1, p02 - k0 * g2), (p10 - k1 * g0, p11 - k1 * g1, p12 - k1 * g2),
                          (p20 - k2 * g0, p21 - k2 * g1, p22 - k2 * g2)))
            accepted += 1
        if accepted:
            self.x = np.array((x, y, th))
            self.P = 0.5 * (P + P.T)
            self.x_post, self.P_post = self.x, self.P
        return accepted

    # --- what the controller and the supervisor read ----------------------------------------------
    def pose(self) -> Pose:
        x, y, th = self.x.tolist()
        return (x, y, th)

    def position_covariance(self) -> np.ndarray:
        return self.P[:2, :2].copy()

    def position_sigma(self) -> float:
        """√λmax(P_xy): the 1-σ position error along the worst direction, metres."""
        (a, b), (_, c) = self.P[:2, :2].tolist()
        return _worst_sigma(a, b, c)

    def consistency(self) -> float:
        """Support × agreement, in (0, 1]: how far the innovations vouch for the covariance."""
        cfg = self.config
        support = cfg.support_floor + (1.0 - cfg.support_floor) * math.exp(-self._since_fix / cfg.corroboration_length)
        excess = (self._nis_avg - cfg.nis_ok) / (cfg.nis_bad - cfg.nis_ok)
        agreement = 1.0 - (1.0 - cfg.agreement_floor) * min(max(excess, 0.0), 1.0)
        return support * agreement

    def target_confidence(self) -> float:
        """The filter's verdict T that the reported confidence follows."""
        (a, b), (_, c) = self.P[:2, :2].tolist()
        return self._target(a, b, c)

    def _target(self, p00: float, p01: float, p11: float) -> float:
        return self.confidence_map.confidence(_worst_sigma(p00, p01, p11)) * self.consistency()

    @property
    def confidence(self) -> float:
        return self._confidence

    def confidence_level(self) -> ConfidenceLevel:
        return confidence_level(self.config.confidence_ranges, self._confidence)

    def nees(self, true_pose: Pose) -> float:
        """Normalized estimation error squared eᵀP⁻¹e (heading error wrapped); χ²(3) if consistent."""
        e = np.array((true_pose[0] - self.x[0], true_pose[1] - self.x[1], wrap_angle(true_pose[2] - self.x[2])))
        return float(e @ np.linalg.solve(self.P, e))

    def _step_confidence(self, travel: float, target: float) -> None:
        cfg = self.config
        gap = target - self._confidence
        if gap > 0.0:
            self._confidence += min(gap, cfg.confidence_max_gain_per_m * travel)
        else:
            self._confidence += gap * min(1.0, cfg.confidence_fall_per_m * travel)


def _worst_sigma(p00: float, p01: float, p11: float) -> float:
    """√ of the largest eigenvalue of [[p00, p01], [p01, p11]]."""
    return math.sqrt(0.5 * (p00 + p11) + math.hypot(0.5 * (p00 - p11), p01))
