"""The guard's statistics: exact binomial tail, Clopper–Pearson, and Learn-then-Test's guarantee on
synthetic data where the true false-accept rate of every threshold is known."""

import math
import random

import pytest

from memoguard.conformal import (binom_cdf, clopper_pearson, cluster_learn_then_test, effective_size,
                                 intraclass_correlation, learn_then_test, min_points)


def test_binomial_tail_matches_the_direct_sum():
    for n, p in ((10, 0.3), (57, 0.05), (200, 0.5)):
        for k in (0, 3, n // 2, n):
            direct = sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k + 1))
            assert binom_cdf(k, n, p) == pytest.approx(direct, rel=1e-9, abs=1e-15)


def test_clopper_pearson_brackets_the_rate_and_solves_its_tails():
    lo, hi = clopper_pearson(3, 50)
    assert lo < 3 / 50 < hi
    assert 1 - binom_cdf(2, 50, lo) == pytest.approx(0.025, abs=1e-9)
    assert binom_cdf(3, 50, hi) == pytest.approx(0.025, abs=1e-9)
    assert clopper_pearson(0, 50)[0] == 0.0 and clopper_pearson(50, 50)[1] == 1.0


def test_min_points_is_the_smallest_clean_sample_that_rejects():
    n = min_points(0.05, 0.1)
    assert binom_cdf(0, n, 0.05) <= 0.1 < binom_cdf(0, n - 1, 0.05)


def _true_far(lam: float) -> float:
    """Scores U(0, 1), P(bad | s) = 0.3 (1 − s): FAR(λ) = E[bad | s ≥ λ] = 0.15 (1 − λ)."""
    return 0.15 * (1 - lam)


def test_learn_then_test_keeps_the_false_accept_rate_below_alpha_with_probability_one_minus_delta():
    alpha, delta, n, reps = 0.05, 0.1, 300, 200
    rng = random.Random(1)
    violations, thresholds = 0, []
    for _ in range(reps):
        scores = [rng.random() for _ in range(n)]
        bad = [rng.random() < 0.3 * (1 - s) for s in scores]
        cal = learn_then_test(scores, bad, alpha, delta)
        if math.isfinite(cal.threshold):
            thresholds.append(cal.threshold)
            violations += _true_far(cal.threshold) > alpha
            assert cal.bad <= cal.accepted and cal.bound >= cal.bad / cal.accepted
    # P(FAR > α) ≤ δ; allow three binomial standard deviations of Monte Carlo noise.
    assert violations / reps <= delta + 3 * math.sqrt(delta * (1 - delta) / reps)
    # ... and it is not vacuous (fixed-sequence testing stops at its first unlucky test, so often not at 2/3).
    assert len(thresholds) > 0.3 * reps


def test_when_every_threshold_is_safe_it_accepts_most():
    """P(bad | s) = 0.04 (1 − s): FAR(λ) ≤ 0.02 < α everywhere, so LTT should accept nearly everything."""
    rng = random.Random(3)
    scores = [rng.random() for _ in range(1000)]
    cal = learn_then_test(scores, [rng.random() < 0.04 * (1 - s) for s in scores], 0.05, 0.1)
    assert cal.accepted > 900 and cal.bound <= 0.05


def test_no_threshold_when_everything_is_too_risky():
    rng = random.Random(2)
    scores = [rng.random() for _ in range(300)]
    cal = learn_then_test(scores, [rng.random() < 0.3 for _ in scores], 0.05, 0.1)
    assert math.isinf(cal.threshold) and cal.accepted == 0


def test_ties_enter_together():
    cal = learn_then_test([0.9] * 60 + [0.5] * 60, [False] * 60 + [True] * 60, 0.05, 0.1)
    assert cal.threshold == 0.9 and cal.accepted == 60 and cal.bad == 0


def _clustered(rng, clusters, size, share_bad, rate_bad, low=0.0):
    """Clusters of `size` points; a cluster is bad (rate `rate_bad`) with probability `share_bad`, else
    `low`; scores share a cluster offset, independent of badness: FAR(λ) is the same at every λ."""
    scores, bad, ids = [], [], []
    for j in range(clusters):
        u, p = rng.random(), rate_bad if rng.random() < share_bad else low
        for _ in range(size):
            scores.append(0.7 * u + 0.3 * rng.random())
            bad.append(rng.random() < p)
            ids.append(f"c{j:03d}")
    return scores, bad, ids


def test_per_point_calibration_under_covers_clustered_data_and_the_cluster_level_one_covers():
    """FAR = 0.2 · 0.6 = 0.12 > α = 0.1 at every threshold, so any finite threshold is a violation.
    Per point, the top thresholds hold a few clean clusters' points and pass; over clusters they do not."""
    alpha, delta, reps = 0.1, 0.1, 100
    rng = random.Random(5)
    point = cluster = 0
    for _ in range(reps):
        scores, bad, ids = _clustered(rng, 20, 50, 0.2, 0.6)
        point += math.isfinite(learn_then_test(scores, bad, alpha, delta).threshold)
        cluster += math.isfinite(cluster_learn_then_test(scores, bad, ids, alpha, delta).threshold)
    assert point / reps > delta + 3 * math.sqrt(delta * (1 - delta) / reps)  # under-covers
    assert cluster / reps <= delta


def test_cluster_level_calibration_is_not_vacuous():
    """Many clusters, FAR 0.01 (one cluster in twenty at 0.2): a threshold accepting most points."""
    rng = random.Random(8)
    scores, bad, ids = _clustered(rng, 300, 10, 0.05, 0.2)
    cal = cluster_learn_then_test(scores, bad, ids, 0.05, 0.1, start=0.3)
    assert math.isfinite(cal.threshold) and cal.accepted > 0.8 * len(scores) and cal.bound <= 0.05
    assert cal.clusters == 300 and cal.bad / cal.accepted < cal.bound


def test_effective_size_counts_clusters_not_points_when_they_move_together():
    together = [(30, 30), (30, 0), (30, 0), (30, 0)]  # one cluster all bad, three clean
    assert intraclass_correlation(together) > 0.9 and effective_size(together, 1.0) <= 4.0
    spread = [(30, 3)] * 4  # the same rate everywhere: as good as independent points
    assert intraclass_correlation(spread) == 0.0 and effective_size(spread) == 120.0
    assert effective_size([(30, 0), (30, 0)], 0.5) == 60 / 15.5  # no bad point: the ICC still counts
