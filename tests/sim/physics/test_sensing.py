"""Sensor models: odometry slip, beacon detection per visibility, the visibility field, inspection sensing.

Run as a script (`PYTHONPATH=. python tests/sim/physics/test_sensing.py`) to print the detection rates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from memoguard.config import VISIBILITIES
from memoguard.sim.physics.sensing import (VisibilityField, detect_target, sense_landmarks, target_detection_probability,
                         wheel_odometry, wrap_angle)
from memoguard.sim.physics.sensing_config import LocalizationConfig

CFG = LocalizationConfig()

LANDMARKS = np.array([(x, side * 0.8) for x, side in zip(np.arange(-6.0, 6.5, 1.0), [1, -1] * 7)])
POSE = (0.3, 0.1, 0.4)
MARKER = (1.2, 0.0)
"""An inspection marker 1.2 m from a robot at the origin facing +x (inside every visibility's range)."""


def test_wrap_angle_range():
    a = np.linspace(-10, 10, 1001)
    w = wrap_angle(a)
    assert ((w >= -math.pi) & (w < math.pi)).all()
    assert np.allclose(np.sin(w), np.sin(a)) and np.allclose(np.cos(w), np.cos(a))


def test_wheel_odometry_error_matches_the_slip_model():
    rng = np.random.default_rng(0)
    r, b = CFG.wheel_radius, CFG.track_width
    straight = 1.0 / r  # each wheel turns by 1 m of travel
    samples = np.array([wheel_odometry(straight, straight, rng, CFG) for _ in range(20000)])
    d = 0.5 * r * samples.sum(axis=1)
    dth = r * (samples[:, 1] - samples[:, 0]) / b
    assert d.mean() == pytest.approx(1.0, abs=3 * math.sqrt(CFG.slip_dist_per_m / len(d)))
    assert d.var() == pytest.approx(CFG.slip_dist_per_m, rel=0.05)
    assert dth.var() == pytest.approx(CFG.slip_heading_per_m, rel=0.05)
    assert wheel_odometry(0.0, 0.0, rng) == (0.0, 0.0)


def _detections(visibility: str, ticks: int = 4000, seed: int = 1):
    rng = np.random.default_rng(seed)
    return [sense_landmarks(POSE, LANDMARKS, visibility, rng, CFG) for _ in range(ticks)]


def test_landmark_sensing_respects_range_count_and_worsens_with_smoke():
    per_tick = {}
    for vis in VISIBILITIES:
        prof = CFG.sensing[vis]
        ticks = _detections(vis)
        per_tick[vis] = np.mean([len(t) for t in ticks])
        for obs in (o for t in ticks for o in t):
            assert math.dist(obs.landmark, POSE[:2]) <= prof.landmark_max_range
            assert (obs.range_sigma, obs.bearing_sigma) == (prof.range_sigma, prof.bearing_sigma)
            assert -math.pi <= obs.bearing < math.pi
        assert max(len(t) for t in ticks) <= CFG.max_landmarks_per_tick
    assert per_tick["high"] > per_tick["low"] > per_tick["near_zero"]


@pytest.mark.slow  # a statistical sample of landmark readings (~2 s)
def test_reported_noise_matches_the_actual_noise():
    for vis in ("high", "low"):
        errors = []
        for obs in (o for t in _detections(vis, 20000) for o in t):
            dx, dy = obs.landmark[0] - POSE[0], obs.landmark[1] - POSE[1]
            errors.append((obs.range - math.hypot(dx, dy), wrap_angle(obs.bearing - math.atan2(dy, dx) + POSE[2])))
        err = np.array(errors)
        inliers = np.abs(err[:, 0]) < 5 * CFG.sensing[vis].range_sigma
        assert (~inliers).mean() == pytest.approx(CFG.sensing[vis].outlier_prob, abs=0.02)
        assert err[inliers, 0].std() == pytest.approx(CFG.sensing[vis].range_sigma, rel=0.15)
        assert err[inliers, 1].std() == pytest.approx(CFG.sensing[vis].bearing_sigma, rel=0.15)


def test_sensing_is_deterministic_per_seed():
    assert _detections("low", 500, seed=5) == _detections("low", 500, seed=5)
    assert _detections("low", 500, seed=5) != _detections("low", 500, seed=6)


def test_visibility_field_spreads_smoke_from_a_node_into_its_corridors():
    field = VisibilityField({"A": (0.0, 0.0), "B": (4.0, 0.0), "C": (4.0, 6.0)},
                            {"A": "high", "B": "near_zero", "C": "low"}, [("A", "B"), ("B", "C")])
    assert field.at(0.2, 0.1) == "high"
    assert field.at(1.0, 0.3) == "high"             # A's half of A–B
    assert field.at(3.0, -0.2) == "near_zero"       # B's half of A–B
    assert field.at(4.1, 2.0) == "near_zero"        # B's half of B–C
    assert field.at(3.9, 5.0) == "low"              # C's half of B–C
    assert field.at(2.0, 0.0) == "near_zero"        # overlap: the worst wins


@pytest.mark.slow  # a dense grid evaluated both ways (~4 s); the field's answers are checked fast above
def test_visibility_field_answers_as_if_every_point_were_evaluated_afresh():
    """`at` keeps an answer within a safe distance; a walk that crosses every kind of threshold in 1 mm
    steps (smoke discs, corridor halves, nearest corridor, nearest node) and jumps about gets the
    answers of an uncached evaluation."""
    positions = {"A": (0.0, 0.0), "B": (4.0, 0.0), "C": (4.0, 6.0), "D": (-3.0, 5.0), "E": (9.0, 1.0)}
    visibility = {"A": "high", "B": "near_zero", "C": "low", "D": "high", "E": "low"}
    edges = [("A", "B"), ("B", "C"), ("A", "D"), ("B", "E")]
    field, fresh = VisibilityField(positions, visibility, edges), VisibilityField(positions, visibility, edges)
    rng = np.random.default_rng(0)
    x, y = -4.0, -2.0
    for _ in range(20000):
        if rng.random() < 0.01:
            x, y = rng.uniform(-5.0, 11.0), rng.uniform(-3.0, 8.0)
        else:
            x, y = x + rng.normal(0.0, 1e-3), y + rng.normal(0.0, 1e-3) + 1e-3
        assert field.at(x, y) == fresh._evaluate(x, y)[0]
    for t in np.linspace(0.45, 0.55, 2001):  # along A–B across its middle (the corridor's halves)
        assert field.at(4.0 * t, 0.0) == fresh._evaluate(4.0 * t, 0.0)[0]


def test_target_detection_needs_range_and_view():
    facing = (0.0, 0.0, 0.0)
    assert target_detection_probability(facing, facing, MARKER, "high") == CFG.sensing["high"].target_detect_prob
    far = (MARKER[0] + CFG.sensing["near_zero"].target_max_range + 0.1, 0.0)
    assert target_detection_probability(facing, facing, far, "near_zero") == 0.0
    # The estimate's heading is 60° off: the camera, pointed by the estimate, misses the marker.
    assert target_detection_probability(facing, (0.0, 0.0, math.radians(60)), MARKER, "high") == 0.0


def test_target_detection_falls_with_pose_gap():
    truth = (0.0, 0.0, 0.0)
    odds = [target_detection_probability(truth, (0.0, gap, 0.0), (3.0, 0.0), "high") for gap in (0.0, 0.2, 0.5, 1.0)]
    assert all(a > b for a, b in zip(odds, odds[1:]))


def inspection_rate(visibility: str, sigma: float, trials: int = 4000, seed: int = 2) -> float:
    """Monte Carlo: the robot stands at the node facing the marker; its estimate is off by N(0, σ²)."""
    rng = np.random.default_rng(seed)
    truth = (0.0, 0.0, 0.0)
    hits = 0
    for _ in range(trials):
        ex, ey, eth = rng.normal(0.0, (sigma, sigma, sigma / 2.0))
        hits += detect_target(truth, (ex, ey, eth), MARKER, visibility, rng, CFG)
    return hits / trials


def test_inspection_succeeds_more_often_in_high_than_in_near_zero_visibility():
    # Same pose error in both: visibility alone lowers the odds.
    assert inspection_rate("high", 0.05) > inspection_rate("low", 0.05) > inspection_rate("near_zero", 0.05)
    # With the pose error each visibility leaves behind (see test_ekf: ~1 cm, ~8 cm, ~0.5 m), more so.
    assert inspection_rate("high", 0.01) - inspection_rate("near_zero", 0.5) > \
        inspection_rate("high", 0.05) - inspection_rate("near_zero", 0.05)


if __name__ == "__main__":
    for vis, sigma in (("high", 0.01), ("low", 0.08), ("near_zero", 0.5)):
        print(f"{vis:9s}: inspection detection rate {inspection_rate(vis, 0.05):.3f} at 5 cm pose error, "
              f"{inspection_rate(vis, sigma):.3f} at this visibility's typical {sigma} m")
