"""The interval estimates every report shares: the scenario bootstrap of pooled means, its percentile
interval, and the Wilson score interval of a count, with their defaults, so that claims, check plots,
paired comparisons, audits and calibration tables all mean the same by "a 95 % interval"."""

from __future__ import annotations

import math

import numpy as np

from memoguard.config import BOOTSTRAP, CONFIDENCE, WILSON_Z

__all__ = ["BOOTSTRAP", "CONFIDENCE", "WILSON_Z", "percentile_interval", "pooled_means", "resample_counts", "wilson"]


def resample_counts(k: int, replicates: int = BOOTSTRAP, seed: int = 0) -> np.ndarray:
    """counts[b, j]: how often replicate b drew item j (k draws with replacement, seeded). One draw per
    replicate, applied to every series it resamples, keeps paired data paired."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(k, np.full(k, 1.0 / k), size=replicates).astype(float)


def pooled_means(counts: np.ndarray, sums: np.ndarray, sizes: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Per row of `counts`, `scale` × the mean of the drawn items' observations pooled (Σ sums / Σ sizes,
    each item weighted by its count): NaN for a row that drew no observation, ±inf for a nonzero sum over none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return scale * (counts @ sums) / (counts @ sizes)


def percentile_interval(replicates: np.ndarray, confidence: float = CONFIDENCE, *,
                        finite_only: bool = False) -> tuple[float, float]:
    """The central `confidence` interval of bootstrap replicates (numpy's linear quantiles).

    A NaN replicate (the statistic undefined in that resample) makes the interval NaN, so a verdict
    cannot rest on the resamples that happened to be defined; `finite_only` leaves out NaN and ±inf
    replicates instead, for an interval that only describes spread. No replicate left: (NaN, NaN)."""
    reps = np.asarray(replicates, dtype=float)
    if finite_only:
        reps = reps[np.isfinite(reps)]
    if not reps.size:
        return math.nan, math.nan
    alpha = 1.0 - confidence
    lo, hi = np.quantile(reps, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def wilson(k: int, n: int, z: float = WILSON_Z) -> tuple[float, float] | None:
    """The Wilson score interval of k successes in n trials: sane at k = 0 and k = n, unlike the normal
    one. None for n = 0: no trial, no estimate (an interval of [0, 1] would read as a measurement)."""
    if n == 0:
        return None
    p = k / n
    centre, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    return max(0.0, (centre - half) / scale), min(1.0, (centre + half) / scale)
