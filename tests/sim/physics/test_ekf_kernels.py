"""The EKF's compiled kernels return exactly what their Python source returns, and `hypot` is CPython's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from memoguard.sim.physics import ekf_kernels as kernels
from memoguard.sim.physics.ekf import LocalizationEKF

RNG_SEED = 11


def _covariance(rng) -> tuple[float, ...]:
    a = rng.normal(0.0, 0.1, (3, 3))
    p = a @ a.T + np.diag(rng.uniform(1e-5, 1e-2, 3))
    return (p[0, 0], p[0, 1], p[0, 2], p[1, 1], p[1, 2], p[2, 2])


def test_hypot_is_cpythons_to_the_last_bit():
    rng = np.random.default_rng(RNG_SEED)
    pairs = np.concatenate([rng.normal(0, 3, (40_000, 2)),
                            rng.normal(0, 1, (40_000, 2)) * 10.0 ** rng.uniform(-300, 300, (40_000, 1)),
                            rng.normal(0, 1, (2_000, 2)) * 5e-324 * 1e5])
    specials = [(0.0, 0.0), (-0.0, 3.0), (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0), (5e-324, 5e-324)]
    for a, b in pairs.tolist() + specials:
        expected, got = math.hypot(a, b), kernels.hypot(a, b)
        assert got == expected or (math.isnan(got) and math.isnan(expected)), (a, b)


def test_each_kernel_is_its_python_source_bit_for_bit():
    """No fast-math: compiled and interpreted, the same floats (over random poses, covariances, odometry,
    beacon detections and wall beams)."""
    rng = np.random.default_rng(RNG_SEED)
    prm = LocalizationEKF((0.0, 0.0, 0.0), 0.9)._prm
    for _ in range(300):
        x, y, th = rng.normal(0, 5), rng.normal(0, 5), rng.uniform(-math.pi, math.pi)
        p = _covariance(rng)
        conf, since, nis = rng.uniform(0, 1), rng.uniform(0, 20), rng.uniform(0, 5)
        args = (x, y, th, p, conf, since, nis, rng.normal(0, 0.3), rng.normal(0, 0.3), prm)
        assert kernels.predict(*args) == kernels.predict.py_func(*args)
        detections = np.column_stack((rng.normal(x, 3, 3), rng.normal(y, 3, 3), rng.uniform(0.5, 6, 3),
                                      rng.uniform(-math.pi, math.pi, 3), np.full(3, 0.05), np.full(3, 0.03)))
        args = (x, y, th, p, nis, detections, 9.21, 0.1, 4.0, 3, 0.1)
        assert kernels.update_beacons(*args) == kernels.update_beacons.py_func(*args)
        angles = rng.uniform(-math.pi / 2, math.pi / 2, 6)
        normals = rng.normal(0, 1, (6, 2))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        beams = np.column_stack((angles, rng.normal(x, 2, 6), rng.normal(y, 2, 6), normals, rng.uniform(0.2, 4, 6)))
        args = (x, y, th, p, beams, 0.24, 0.0, 0.02 ** 2, 6.63)
        assert kernels.update_walls(*args) == kernels.update_walls.py_func(*args)
        ranges = np.where(rng.uniform(size=9) < 0.2, -1.0, rng.uniform(0.1, 4.5, 9))
        dist = np.where(rng.uniform(size=9) < 0.2, -1.0, rng.uniform(0.1, 5.0, 9))
        directions, normal = rng.normal(0, 1, 27), rng.normal(0, 1, 27)
        args = (ranges, 4.0, rng.uniform(-2, 2, 9), x, y, directions, dist, normal)
        assert kernels.match_beams(*args).tolist() == kernels.match_beams.py_func(*args).tolist()


@pytest.mark.parametrize("sigma", [1e-3, 0.1, 0.25, 3.0])
def test_worst_sigma_is_the_largest_eigenvalue(sigma):
    p = np.array([[sigma ** 2, 0.3 * sigma ** 2], [0.3 * sigma ** 2, 0.5 * sigma ** 2]])
    assert kernels.worst_sigma(p[0, 0], p[0, 1], p[1, 1]) == pytest.approx(math.sqrt(np.linalg.eigvalsh(p).max()))
