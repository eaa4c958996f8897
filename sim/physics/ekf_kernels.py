"""The localization EKF's arithmetic, compiled: odometry prediction, beacon and wall-beam updates and the
wall match, on a planar pose (x, y, θ) with its covariance as an upper triangle (p00, p01, p02, p11, p12, p22).

`ekf.LocalizationEKF` keeps the state and filterpy's attributes and calls these once a tick; they are
its closed forms, written once. They run as machine code (numba, nopython mode): a 50 Hz tick of them
on Python floats cost more than the tick's physics. There is no fast-math: every operation rounds as
Python's float arithmetic does, and `hypot` is CPython's own algorithm, so each kernel returns exactly
what its Python source (`kernel.py_func`) returns on the same input (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_SPLIT = 134217729.0
"""2**27 + 1: Veltkamp's splitting constant for an exact double product."""
_DBL_MIN = 2.2250738585072014e-308
"""The smallest normal double."""


@njit(cache=True, inline="always")
def _exact_product(x: float, y: float) -> tuple[float, float]:
    """x·y as an unevaluated sum hi + lo (Dekker's mul12)."""
    cx = _SPLIT * x
    hx = cx - (cx - x)
    tx = x - hx
    cy = _SPLIT * y
    hy = cy - (cy - y)
    ty = y - hy
    p = hx * hy
    q = hx * ty + tx * hy
    z = p + q
    return z, p - z + q + tx * ty


@njit(cache=True)
def hypot(a: float, b: float) -> float:
    """√(a² + b²) as CPython's `math.hypot` computes it (its vector_norm for two coordinates), bit for bit:
    libm's hypot rounds differently in about 1 call in 200."""
    a, b = abs(a), abs(b)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if math.isnan(a) or math.isnan(b):
        return math.nan
    top = max(a, b)
    if top == 0.0:
        return top
    rescale = 1.0
    _, exponent = math.frexp(top)
    if exponent < -1023:  # subnormal: scaled up first, as CPython does
        a, b, rescale = a / _DBL_MIN, b / _DBL_MIN, _DBL_MIN
        _, exponent = math.frexp(max(a, b))
    scale = math.ldexp(1.0, -exponent)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (a, b):
        v *= scale
        hi, lo = _exact_product(v, v)
        total = csum + hi
        frac2 += (csum - total) + hi
        csum = total
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _exact_product(-h, h)
    total = csum + hi
    frac2 += (csum - total) + hi
    csum = total
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return rescale * (h / scale)


@njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def worst_sigma(p00: float, p01: float, p11: float) -> float:
    """√ of the largest eigenvalue of [[p00, p01], [p01, p11]]."""
    return math.sqrt(0.5 * (p00 + p11) + hypot(0.5 * (p00 - p11), p01))


@njit(cache=True)
def consistency(since_fix: float, nis_avg: float, prm: tuple) -> float:
    """Support × agreement (`LocalizationEKF.consistency`); `prm` as `LocalizationEKF._prm` lays it out."""
    support_floor, corroboration, nis_ok, nis_bad, agreement_floor = prm[8], prm[9], prm[10], prm[11], prm[12]
    support = support_floor + (1.0 - support_floor) * math.exp(-since_fix / corroboration)
    excess = (nis_avg - nis_ok) / (nis_bad - nis_ok)
    return support * (1.0 - (1.0 - agreement_floor) * min(max(excess, 0.0), 1.0))


@njit(cache=True)
def target_confidence(p00: float, p01: float, p11: float, since_fix: float, nis_avg: float, prm: tuple) -> float:
    """T = g(σ) · consistency, g the `ConfidenceMap` logistic (exponent prm[6], σ½ prm[7])."""
    g = 1.0 / (1.0 + (worst_sigma(p00, p01, p11) / prm[7]) ** prm[6])
    return g * consistency(since_fix, nis_avg, prm)


@njit(cache=True)
def predict(x: float, y: float, th: float, p: tuple, confidence: float, since_fix: float, nis_avg: float,
            d_left_rad: float, d_right_rad: float, prm: tuple):
    """One tick of wheel odometry: ((x, y, θ), P, (u, v, Q), confidence, since_fix) after it, u and v the
    motion Jacobian's θ column and Q the process noise (upper triangle)."""
    wheel_radius, track, slip_d_m, slip_d_rad, slip_t_m, slip_t_rad = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    dl = wheel_radius * d_left_rad
    dr = wheel_radius * d_right_rad
    travel = 0.5 * (abs(dl) + abs(dr))
    p00, p01, p02, p11, p12, p22 = p
    gap = target_confidence(p00, p01, p11, since_fix, nis_avg, prm) - confidence
    if gap > 0.0:
        confidence += min(gap, prm[13] * travel)
    else:
        confidence += gap * min(1.0, prm[14] * travel)
    since_fix += travel
    d = 0.5 * (dl + dr)
    dth = (dr - dl) / track
    mid = th + 0.5 * dth
    c, s = math.cos(mid), math.sin(mid)
    u, v = -d * s, d * c  # ∂(x, y)/∂θ of the midpoint unicycle step
    var_d = slip_d_m * abs(d) + slip_d_rad * abs(dth)
    var_t = slip_t_m * abs(d) + slip_t_rad * abs(dth)
    # Q = V diag(var_d, var_t) Vᵀ with V = ∂f/∂(d, dθ) = [[c, u/2], [s, v/2], [0, 1]].
    q = (var_d * c * c + 0.25 * var_t * u * u, var_d * c * s + 0.25 * var_t * u * v, 0.5 * var_t * u,
         var_d * s * s + 0.25 * var_t * v * v, 0.5 * var_t * v, var_t)
    # F P Fᵀ with F = I + (u, v, 0) in column θ.
    n02, n12 = p02 + u * p22, p12 + v * p22
    pose = (x + d * c, y + d * s, wrap_angle(th + dth))
    cov = (p00 + u * (p02 + n02) + q[0], p01 + u * p12 + v * n02 + q[1], n02 + q[2],
           p11 + v * (p12 + n12) + q[3], n12 + q[4], p22 + var_t)
    return pose, cov, (u, v, q), confidence, since_fix


@njit(cache=True)
def update_beacons(x: float, y: float, th: float, p: tuple, nis_avg: float, detections: np.ndarray,
                   gate: float, nis_weight: float, linear_range2: float, max_iterations: int, relinearize_ratio: float):
    """Sequential gated range–bearing updates, iterated (IEKF) when a fix moves the estimate far; `detections`
    rows are (beacon x, beacon y, range, bearing, range σ, bearing σ). Returns ((x, y, θ), P, nis_avg,
    accepted, the last accepted update as (prior P, H rows a and b, R diagonal, z, y))."""
    p00, p01, p02, p11, p12, p22 = p
    accepted = 0
    last = (p, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    for k in range(detections.shape[0]):
        lx, ly, measured_range, measured_bearing = detections[k, 0], detections[k, 1], detections[k, 2], detections[k, 3]
        if (lx - x) ** 2 + (ly - y) ** 2 < linear_range2 * worst_sigma(p00, p01, p11) ** 2:
            continue  # too close for the uncertainty: H varies across the ellipse
        rr, rb = detections[k, 4] ** 2, detections[k, 5] ** 2
        xl, yl, tl = x, y, th  # linearization point
        nis = 0.0
        a0 = a1 = b0 = b1 = yr = yb = 0.0
        ka0 = ka1 = ka2 = kb0 = kb1 = kb2 = 0.0
        k00 = k01 = k10 = k11 = k20 = k21 = 0.0
        for iteration in range(max_iterations):
            dx, dy = lx - xl, ly - yl
            q = dx * dx + dy * dy
            rho = math.sqrt(q)
            # H = [[a0, a1, 0], [b0, b1, -1]] at the linearization point
            a0, a1 = -dx / rho, -dy / rho
            b0, b1 = dy / q, -dx / q
            ex, ey, et = x - xl, y - yl, wrap_angle(th - tl)
            yr = measured_range - rho - (a0 * ex + a1 * ey)
            yb = wrap_angle(measured_bearing - math.atan2(dy, dx) + tl) - (b0 * ex + b1 * ey - et)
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
                nis_avg += nis_weight * (0.5 * min(nis, gate) - nis_avg)
                if nis > gate:
                    break
            # K = PHᵀ S⁻¹
            k00, k01 = ka0 * i00 + kb0 * i01, ka0 * i01 + kb0 * i11
            k10, k11 = ka1 * i00 + kb1 * i01, ka1 * i01 + kb1 * i11
            k20, k21 = ka2 * i00 + kb2 * i01, ka2 * i01 + kb2 * i11
            nx, ny = x + k00 * yr + k01 * yb, y + k10 * yr + k11 * yb
            step = hypot(nx - xl, ny - yl)
            xl, yl, tl = nx, ny, wrap_angle(th + k20 * yr + k21 * yb)
            if step <= relinearize_ratio * rho:
                break
        if nis > gate:
            continue
        accepted += 1
        last = ((p00, p01, p02, p11, p12, p22), (a0, a1, 0.0), (b0, b1, -1.0), (rr, rb),
                (measured_range, measured_bearing), (yr, yb))
        x, y, th = xl, yl, tl
        # P ← P − K (PHᵀ)ᵀ with the last linearization, upper triangle
        p00 -= k00 * ka0 + k01 * kb0
        p01 -= k00 * ka1 + k01 * kb1
        p02 -= k00 * ka2 + k01 * kb2
        p11 -= k10 * ka1 + k11 * kb1
        p12 -= k10 * ka2 + k11 * kb2
        p22 -= k20 * ka2 + k21 * kb2
    return (x, y, th), (p00, p01, p02, p11, p12, p22), nis_avg, accepted, last


@njit(cache=True)
def update_walls(x: float, y: float, th: float, p: tuple, beams: np.ndarray, ox: float, oy: float,
                 noise: float, gate: float):
    """Sequential gated scalar updates, one per wall beam: for sensor position s, beam direction u, wall
    point w and normal n, h = ((w − s)·n)/(u·n). `beams` rows are (beam angle, wall point x, y, normal x, y,
    range read); the sensor is at (ox, oy) in the robot frame. Returns ((x, y, θ), P, used, the last used
    update as (prior P, H, range, innovation))."""
    p00, p01, p02, p11, p12, p22 = p
    used = 0
    last = (p, (0.0, 0.0, 0.0), 0.0, 0.0)
    for k in range(beams.shape[0]):
        angle, qx, qy, nx, ny, r = beams[k, 0], beams[k, 1], beams[k, 2], beams[k, 3], beams[k, 4], beams[k, 5]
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
    return (x, y, th), (p00, p01, p02, p11, p12, p22), used, last


@njit(cache=True)
def match_beams(ranges: np.ndarray, cutoff: float, angles: np.ndarray, px: float, py: float,
                directions: np.ndarray, dist: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The wall beams of a scan: each beam read within `cutoff` whose cast from the estimate met a mapped wall
    (`dist` ≥ 0, along unit `directions` from (px, py), face `normal`), as `update_walls` rows."""
    rows = np.empty((ranges.shape[0], 6))
    n = 0
    for k in range(ranges.shape[0]):
        r, d = ranges[k], dist[k]
        if 0.0 <= r < cutoff and d >= 0.0:
            nx, ny = normal[3 * k], normal[3 * k + 1]
            norm = hypot(nx, ny)
            rows[n, 0] = angles[k]
            rows[n, 1] = px + d * directions[3 * k]
            rows[n, 2] = py + d * directions[3 * k + 1]
            rows[n, 3] = nx / norm
            rows[n, 4] = ny / norm
            rows[n, 5] = r
            n += 1
    return rows[:n]
