"""Choosing an acceptance threshold with a stated false-accept guarantee (Learn-then-Test).

Calibration data: one (score, bad) pair per decision at which a candidate passed the contracts, where
`bad` says whether reusing it broke the contract (a counterfactual rollout decides). For a threshold
λ the false-accept rate is FAR(λ) = P(bad | score ≥ λ). Learn-then-Test (Angelopoulos et al. 2021)
tests H_λ: FAR(λ) > α for thresholds from strictest to loosest (fixed-sequence testing, so no
multiplicity correction is needed) with the exact binomial p-value P(Bin(n_λ, α) ≤ k_λ), n_λ the
accepted and k_λ the bad calibration points, and stops at the first λ it cannot reject at level δ.
The last rejected λ has FAR ≤ α with probability ≥ 1 − δ over the calibration draw. The sequence is
a grid of score quantiles (thresholds accepting 5 %, 10 %, … of the points), never fewer than a
rejection needs (`min_points`, e.g. 22 at α = δ = 0.1): it is fixed by the scores alone, before any
label is looked at. If the first tested λ already fails, no threshold achieves α and the guard is
+inf (always reason).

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
    """(1 − δ) upper confidence bound on FAR at the threshold (Clopper–Pearson)."""

    def to_json(self) -> dict:
        return {"threshold": self.threshold if math.isfinite(self.threshold) else "inf", "alpha": self.alpha,
                "delta": self.delta, "calibration_points": self.n, "accepted": self.accepted, "bad": self.bad,
                "p_value": self.p_value, "far_upper_bound": self.bound,
                "empirical_far": self.bad / self.accepted if self.accepted else None}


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
    counts = sorted({max(min_points(alpha, delta), math.ceil(q * step * n)) for q in range(1, round(1 / step) + 1)})
    for want in (c for c in counts if c <= n):
        lam = pairs[want - 1][0]
        accepted = [b for s, b in pairs if s >= lam]  # ties enter together: accept iff score ≥ λ
        k = sum(accepted)
        p = binom_cdf(k, len(accepted), alpha)
        if p > delta:
            break
        best = Calibration(lam, alpha, delta, n, len(accepted), k, p, math.nan)
    return replace(best, bound=upper_bound(best.bad, best.accepted, delta) if best.accepted else 1.0)
