"""Choosing an acceptance threshold with a stated false-accept guarantee (Learn-then-Test).

Calibration data: one (score, bad) pair per decision at which a candidate passed the contracts, where
`bad` says whether accepting it was a false accept (counterfactual rollouts decide, `sim.eval.guard_calibration`:
the reuse broke the contracts' promise where deferring would not have). For a threshold
λ the false-accept rate is FAR(λ) = P(bad | score ≥ λ). Learn-then-Test (Angelopoulos et al. 2021)
tests H_λ: FAR(λ) > α for thresholds from strictest to loosest (fixed-sequence testing, so no
multiplicity correction is needed) with the exact binomial p-value P(Bin(n_λ, α) ≤ k_λ), n_λ the
accepted and k_λ the bad calibration points, and stops at the first λ it cannot reject at level δ.
The last rejected λ has FAR ≤ α with probability ≥ 1 − δ over the calibration draw. The sequence is
a grid of score quantiles (thresholds accepting 5 %, 10 %, … of the points), never fewer than a
rejection needs (`min_points`, e.g. 22 at α = δ = 0.1): it is fixed by the scores alone, before any
label is looked at. If the first tested λ already fails, no threshold achieves α and the guard is
+inf (always reason).

The binomial tests treat the points as independent. They are not when points cluster (the reuses of
one source scenario share its map, its traps and its battery profile): there are fewer independent
units than points, and a point-level bound certifies thresholds whose rate on new clusters is
above α. `cluster_learn_then_test` takes the cluster as the sampling unit instead: at a threshold,
cluster j holds k_j bad among n_j accepted points, and the pooled rate p̂ = Σk / Σn — what a held-out
sweep measures — has the between-cluster variance of a ratio estimator. The exact binomial test then
runs on an effective sample size n / deff (`effective_size`: the larger of Korn & Graubard's 1998
variance-based design effect, the survey-statistics Clopper–Pearson for clustered samples, and Kish's
1 + (m̄ − 1) ρ with the intraclass correlation ρ of all calibration points): n when the clusters vary
no more than independent points would, down to about the number of clusters when whole clusters go
bad together.
The guarantee is then over the draw of clusters, and approximate (v̂ is estimated); an option makes the
bound cover the rate a held-out half of the clusters will measure rather than the rate itself.

The binomial tail and Clopper–Pearson bounds are a few lines of exact arithmetic in log space, so
there is no dependency (MAPIE / crepes would bring scikit-learn for this one function).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence


def binom_cdf(k: int, n: int, p: float) -> float:
    """P(Bin(n, p) ≤ k), summed in log space (exact for the n of a calibration set)."""
    if k < 0:
        return 0.0
    if k >= n or p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    lp, lq = math.log(p), math.log1p(-p)
    terms = [math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * lp + (n - i) * lq
             for i in range(k + 1)]
    top = max(terms)
    return min(1.0, math.exp(top) * sum(math.exp(t - top) for t in terms))


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact two-sided interval for a binomial rate k / n (bisection on the binomial tail)."""
    if n == 0:
        return 0.0, 1.0
    a = (1.0 - confidence) / 2.0

    def solve(f, lo: float = 0.0, hi: float = 1.0) -> float:  # f decreasing in p
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
        return (lo + hi) / 2

    lower = 0.0 if k == 0 else solve(lambda p: a - (1.0 - binom_cdf(k - 1, n, p)))
    upper = 1.0 if k == n else solve(lambda p: binom_cdf(k, n, p) - a)
    return lower, upper


def min_points(alpha: float, delta: float) -> int:
    """The fewest accepted points at which H: FAR > α can be rejected at all (all of them good)."""
    return math.ceil(math.log(delta) / math.log1p(-alpha))


def upper_bound(k: int, n: int, delta: float) -> float:
    """One-sided (1 − δ) upper confidence bound on a rate observed as k of n."""
    return clopper_pearson(k, n, 1.0 - 2.0 * delta)[1]


@dataclass(frozen=True)
class Calibration:
    threshold: float
    """Accept iff score ≥ threshold; +inf when no threshold achieves α."""
    alpha: float
    delta: float
    n: int
    """Calibration points (candidate acceptances labelled by counterfactual rollouts)."""
    accepted: int
    bad: int
    """Accepted and bad calibration points at the threshold."""
    p_value: float
    bound: float
    """(1 − δ) upper confidence bound on FAR at the threshold (Clopper–Pearson; on the effective sample
    for `cluster_learn_then_test`)."""
    clusters: int | None = None
    """Exchangeable units (clusters) of the calibration set; None: every point is its own unit."""
    icc: float = 0.0
    """Intraclass correlation of the labels within clusters (all calibration points)."""

    def to_json(self) -> dict:
        return {"threshold": self.threshold if math.isfinite(self.threshold) else "inf", "alpha": self.alpha,
                "delta": self.delta, "calibration_points": self.n, "calibration_clusters": self.clusters, "icc": self.icc,
                "accepted": self.accepted, "bad": self.bad, "p_value": self.p_value, "far_upper_bound": self.bound,
                "empirical_far": self.bad / self.accepted if self.accepted else None}


def _grid(n: int, alpha: float, delta: float, step: float) -> list[int]:
    """How many points the tested thresholds accept, strictest first (fixed by the scores alone)."""
    counts = sorted({max(min_points(alpha, delta), math.ceil(q * step * n)) for q in range(1, round(1 / step) + 1)})
    return [c for c in counts if c <= n]


def threshold_grid(scores: Sequence[float], alpha: float, delta: float, step: float = 0.05,
                   start: float = 0.0) -> list[float]:
    """The thresholds Learn-then-Test tests, strictest first: the scores accepting 5 %, 10 %, … (`step`)
    of the points, from the first that accepts at least a share `start` of them."""
    ordered = sorted(scores, reverse=True)
    counts = [c for c in _grid(len(ordered), alpha, delta, step) if c >= start * len(ordered) - 1e-9]
    return sorted({ordered[c - 1] for c in counts}, reverse=True)


def learn_then_test(scores: Sequence[float], bad: Sequence[bool], alpha: float, delta: float,
                    step: float = 0.05) -> Calibration:
    """The loosest threshold whose false-accept rate LTT certifies ≤ α at level δ (see module doc).

    The tested thresholds are the scores that accept 5 %, 10 %, … (`step`) of the calibration points,
    strictest first, from the first that accepts at least `min_points`: a grid fixed by the scores
    alone. Testing every distinct score instead makes the first tests tiny, and one early bad point
    ends a fixed sequence before it reaches thresholds the data could certify."""
    if len(scores) != len(bad):
        raise ValueError("scores and labels differ in length")
    if not (0 < alpha < 1 and 0 < delta < 1):
        raise ValueError("alpha and delta must lie in (0, 1)")
    pairs = sorted(zip(scores, bad), key=lambda p: -p[0])
    n = len(pairs)
    best = Calibration(math.inf, alpha, delta, n, 0, 0, 1.0, 1.0)
    for want in _grid(n, alpha, delta, step):
        lam = pairs[want - 1][0]
        accepted = [b for s, b in pairs if s >= lam]  # ties enter together: accept iff score ≥ λ
        k = sum(accepted)
        p = binom_cdf(k, len(accepted), alpha)
        if p > delta:
            break
        best = Calibration(lam, alpha, delta, n, len(accepted), k, p, math.nan)
    return replace(best, bound=upper_bound(best.bad, best.accepted, delta) if best.accepted else 1.0)


def cluster_counts(scores: Sequence[float], bad: Sequence[bool], clusters: Sequence[str],
                   threshold: float) -> list[tuple[int, int]]:
    """(accepted, bad) per cluster at `threshold` (accept iff score ≥ it), clusters in the order of their ids."""
    counts = {c: [0, 0] for c in sorted(set(clusters))}
    for s, b, c in zip(scores, bad, clusters):
        if s >= threshold:
            counts[c][0] += 1
            counts[c][1] += bool(b)
    return [(a, k) for a, k in counts.values()]


def intraclass_correlation(counts: Sequence[tuple[int, int]]) -> float:
    """ANOVA estimate of the intraclass correlation ρ of binary labels in clusters of unequal size
    ((MSB − MSW) / (MSB + (n₀ − 1) MSW)), clipped at 0; 0 when it cannot be estimated."""
    counts = [(a, k) for a, k in counts if a]
    n, m = sum(a for a, _ in counts), len(counts)
    if m < 2 or n <= m:
        return 0.0
    p = sum(k for _, k in counts) / n
    msb = sum(a * (k / a - p) ** 2 for a, k in counts) / (m - 1)
    msw = sum(k - k * k / a for a, k in counts) / (n - m)
    n0 = (n - sum(a * a for a, _ in counts) / n) / (m - 1)
    denom = msb + (n0 - 1) * msw
    return max(0.0, (msb - msw) / denom) if denom > 0 else 0.0


def effective_size(counts: Sequence[tuple[int, int]], icc: float = 0.0) -> float:
    """n / deff: the larger of two design effects, capped below at 1. Korn–Graubard's p̂ (1 − p̂) / v̂ of the
    pooled rate p̂ = Σk / Σn (v̂ its between-cluster ratio-estimator variance m/(m−1) Σ (k_j − p̂ n_j)² /
    (Σn)²), and Kish's 1 + (m̄ − 1) ρ with m̄ = Σn_j² / Σn the size-weighted cluster size and ρ an
    intraclass correlation estimated on more data (all calibration points): with no bad point among
    the accepted ones v̂ is 0 and says nothing, yet 60 points from two clusters are worth about two."""
    n, k, m = sum(a for a, _ in counts), sum(b for _, b in counts), len(counts)
    if n == 0:
        return 0.0
    deff = 1.0 + (sum(a * a for a, _ in counts) / n - 1.0) * icc
    if 0 < k < n and m > 1:
        p = k / n
        v = m / (m - 1) * sum((b - p * a) ** 2 for a, b in counts) / n ** 2
        deff = max(deff, v / (p * (1 - p) / n))
    return n / max(1.0, deff)


def cluster_test(counts: Sequence[tuple[int, int]], alpha: float, delta: float, held_out_ratio: float | None = None,
                 icc: float = 0.0) -> tuple[float, float, int, int]:
    """(p-value of H: rate > α, (1 − δ) upper bound, n', k') of clustered counts: the exact binomial
    test and Clopper–Pearson bound on the effective sample n' = ⌊n*⌋, k' = ⌈p̂ n'⌉ (rounded the
    conservative way). With `held_out_ratio` h the bound covers the rate a held-out set of h times as
    many clusters will *measure*, not the rate itself: that measurement is as noisy as the calibration,
    so the effective size shrinks to n* h / (1 + h) (the variance of a difference of two samples)."""
    n, k = sum(a for a, _ in counts), sum(b for _, b in counts)
    size = effective_size(counts, icc)
    if held_out_ratio is not None:
        size *= held_out_ratio / (1.0 + held_out_ratio)
    n_eff = math.floor(size)
    k_eff = math.ceil(k / n * n_eff - 1e-9) if n else 0
    return binom_cdf(k_eff, n_eff, alpha), (upper_bound(k_eff, n_eff, delta) if n_eff else 1.0), n_eff, k_eff


def cluster_learn_then_test(scores: Sequence[float], bad: Sequence[bool], clusters: Sequence[str], alpha: float,
                            delta: float, step: float = 0.05, start: float = 0.0,
                            held_out_ratio: float | None = None) -> Calibration:
    """Learn-then-Test with the cluster as the sampling unit (module doc): the thresholds of
    `threshold_grid` (from the one accepting a share `start`), strictest first, each tested by
    `cluster_test` on the per-cluster counts, stopping at the first not rejected. `bound` is the
    effective-sample Clopper–Pearson bound at the threshold."""
    if not len(scores) == len(bad) == len(clusters):
        raise ValueError("scores, labels and clusters differ in length")
    if not (0 < alpha < 1 and 0 < delta < 1):
        raise ValueError("alpha and delta must lie in (0, 1)")
    units = len(set(clusters))
    icc = intraclass_correlation(cluster_counts(scores, bad, clusters, -math.inf))
    best = Calibration(math.inf, alpha, delta, len(scores), 0, 0, 1.0, 1.0, units, icc)
    for lam in threshold_grid(scores, alpha, delta, step, start):
        counts = cluster_counts(scores, bad, clusters, lam)
        p, bound, _, _ = cluster_test(counts, alpha, delta, held_out_ratio, icc)
        if p > delta:
            break
        best = Calibration(lam, alpha, delta, len(scores), sum(a for a, _ in counts), sum(k for _, k in counts), p,
                           bound, units, icc)
    return best
