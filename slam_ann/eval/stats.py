"""Small-sample statistics for SLAM accuracy: intervals and paired tests that need no normality.

SLAM outcomes are not Gaussian (most trials land near a good map, a few diverge), and an input
gets 10-20 seeds, so everything here is exact or resampling-based:

* ``bootstrap_mean_ci``: percentile bootstrap interval of a mean (Efron & Tibshirani 1993, ch. 13);
* ``wilson_interval``: a binomial proportion's score interval (Wilson 1927), sane at 0 of 10;
* ``sign_flip_p``: the exact paired permutation test of a mean difference (Fisher's randomisation
  test: under "no effect" each pair's sign is a fair coin), all 2^n sign patterns up to n = 20;
* ``mcnemar_p``: McNemar's exact test on paired binary outcomes (diverged or not): a two-sided
  binomial test on the discordant pairs;
* ``holm``: Holm's step-down correction, so "no input got significantly worse" over many inputs
  is not a near-certain false alarm.

Every random draw takes an explicit seed, so a report is the same on every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

# Above this many pairs the sign-flip test samples patterns instead of enumerating 2^n.
EXACT_SIGN_FLIP_MAX = 20


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided interval at ``level``."""

    estimate: float
    low: float
    high: float
    level: float

    def excludes(self, value: float = 0.0) -> bool:
        """Does the interval lie wholly on one side of ``value``?"""
        return self.low > value or self.high < value

    def to_json(self) -> dict:
        """Plain-type dict."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "level": self.level}


def bootstrap_mean_ci(
    values, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> Interval:
    """Percentile bootstrap interval of the mean of ``values (n,)``; NaN for an empty sample."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan, level)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    tail = 0.5 * (1.0 - level)
    lo, hi = np.quantile(means, [tail, 1.0 - tail])
    return Interval(float(x.mean()), float(lo), float(hi), level)


def wilson_interval(successes: int, n: int, level: float = 0.95) -> Interval:
    """Wilson score interval of the proportion ``successes / n``; NaN when ``n == 0``."""
    if n <= 0:
        return Interval(math.nan, math.nan, math.nan, level)
    z = NormalDist().inv_cdf(0.5 + 0.5 * level)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At 0 (or n) of n the bound is exactly 0 (1): no rounding residue.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(p, low, high, level)


def sign_flip_p(differences, samples: int = 200_000, seed: int = 0) -> float:
    """Two-sided p-value of the paired randomisation test that the mean of ``differences (n,)``
    is zero: the share of sign patterns whose mean is at least as far from zero as the observed
    one. Exact (all 2^n patterns) for n <= ``EXACT_SIGN_FLIP_MAX``, else ``samples`` random
    patterns. 1.0 for an empty or all-zero sample."""
    d = np.asarray(differences, dtype=np.float64)
    n = d.size
    if n == 0 or not np.any(d):
        return 1.0
    observed = abs(d.sum())
    # A tolerance so that patterns equal to the observed sum up to rounding count as "as far".
    tol = 1e-12 * max(1.0, float(np.abs(d).sum()))
    if n <= EXACT_SIGN_FLIP_MAX:
        patterns = ((np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1) * 2 - 1
        sums = np.abs(patterns @ d)
        return float(np.mean(sums >= observed - tol))
    rng = np.random.default_rng(seed)
    signs = rng.choice(np.array([-1.0, 1.0]), size=(samples, n))
    sums = np.abs(signs @ d)
    # +1: the observed pattern itself is one of the patterns (an unbiased Monte Carlo p-value).
    return float((np.sum(sums >= observed - tol) + 1) / (samples + 1))


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value from the discordant pair counts: ``only_a`` pairs where
    only A had the event, ``only_b`` where only B had it (a binomial test at 1/2)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def holm(p_values, alpha: float = 0.05) -> list[bool]:
    """Holm's step-down procedure: which of ``p_values`` are significant at family-wise
    ``alpha``."""
    p = np.asarray(p_values, dtype=np.float64)
    order = np.argsort(p, kind="stable")
    reject = np.zeros(p.size, dtype=bool)
    for rank, idx in enumerate(order):
        if p[idx] > alpha / (p.size - rank):
            break
        reject[idx] = True
    return reject.tolist()
