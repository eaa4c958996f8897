"""The shared interval estimates: Wilson and percentile intervals against hand-computed and scipy values,
the n = 0 and undefined-replicate conventions, and a seeded bootstrap that repeats itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from memoguard.stats import (BOOTSTRAP, CONFIDENCE, WILSON_Z, percentile_interval, pooled_means, resample_counts,
                             wilson)


def test_the_defaults_are_two_thousand_replicates_at_95_percent():
    assert (BOOTSTRAP, CONFIDENCE, WILSON_Z) == (2000, 0.95, 1.96)


def test_wilson_matches_the_textbook_values():
    # 5 of 10: (0.5 + 1.96²/20 ∓ 1.96·√(0.025 + 1.96²/400)) / (1 + 1.96²/10)
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2365896, abs=1e-7) and hi == pytest.approx(0.7634104, abs=1e-7)
    assert wilson(0, 10) == (0.0, pytest.approx(0.2775402, abs=1e-7))
    assert wilson(10, 10)[1] == 1.0 and wilson(10, 10)[0] == pytest.approx(1 - 0.2775402, abs=1e-7)


@pytest.mark.parametrize("k, n", [(0, 1), (3, 7), (5, 10), (19, 20), (120, 400)])
def test_wilson_matches_scipy(k, n):
    stats = pytest.importorskip("scipy.stats")
    expected = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson(k, n, float(stats.norm.ppf(0.975)))
    assert lo == pytest.approx(expected.low, abs=1e-12) and hi == pytest.approx(expected.high, abs=1e-12)


def test_wilson_of_no_trial_is_no_interval():
    assert wilson(0, 0) is None
    assert wilson(0, 0, 2.58) is None


def test_percentile_interval_is_numpys_linear_quantile():
    assert percentile_interval(np.arange(101.0), 0.9) == (pytest.approx(5.0), pytest.approx(95.0))
    assert percentile_interval(np.arange(11.0)) == (pytest.approx(0.25), pytest.approx(9.75))  # 2.5 % and 97.5 %
    assert percentile_interval([3.0]) == (3.0, 3.0)


def test_an_undefined_replicate_makes_the_interval_undefined_unless_left_out():
    reps = np.array([1.0, 2.0, math.nan, 3.0, math.inf])
    assert all(math.isnan(x) for x in percentile_interval(reps))
    assert percentile_interval(reps, 0.5, finite_only=True) == (1.5, 2.5)
    assert all(math.isnan(x) for x in percentile_interval([math.nan, -math.inf], finite_only=True))
    assert all(math.isnan(x) for x in percentile_interval(np.array([])))


def test_resample_counts_draw_k_items_per_replicate_and_repeat_with_the_seed():
    counts = resample_counts(5, 300, seed=7)
    assert counts.shape == (300, 5) and (counts.sum(axis=1) == 5).all() and counts.dtype == float
    assert np.array_equal(counts, resample_counts(5, 300, seed=7))
    assert not np.array_equal(counts, resample_counts(5, 300, seed=8))
    assert resample_counts(3).shape == (BOOTSTRAP, 3)
    assert abs(counts.mean() - 1.0) < 0.05  # each item drawn once per replicate on average


def test_pooled_means_weigh_each_item_by_its_count():
    counts = np.array([[1.0, 1.0], [2.0, 0.0], [0.0, 2.0]])
    sums, sizes = np.array([3.0, 5.0]), np.array([1.0, 2.0])
    assert pooled_means(counts, sums, sizes).tolist() == pytest.approx([8 / 3, 3.0, 2.5])
    assert pooled_means(counts, sums, sizes, 100.0).tolist() == pytest.approx([800 / 3, 300.0, 250.0])
    none_drawn = pooled_means(np.array([[0.0, 1.0]]), np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert math.isnan(none_drawn[0])  # 0 / 0: a replicate that drew no observation
