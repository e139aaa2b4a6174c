"""Intervals and paired tests of the accuracy suite: exact values and their error rates."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from slam_ann.eval.stats import (
    bootstrap_mean_ci,
    holm,
    mcnemar_p,
    sign_flip_p,
    wilson_interval,
)


def test_sign_flip_p_is_exact_on_small_samples():
    # All ten differences positive: only the all-plus and all-minus patterns are as extreme.
    assert sign_flip_p(np.arange(1, 11)) == pytest.approx(2 / 1024)
    # Against a brute-force enumeration of every sign pattern.
    d = np.random.default_rng(1).normal(0.2, 1.0, size=8)
    brute = np.mean(
        [
            abs(sum(s * v for s, v in zip(signs, d, strict=True))) >= abs(d.sum()) - 1e-12
            for signs in itertools.product((1, -1), repeat=8)
        ]
    )
    assert sign_flip_p(d) == pytest.approx(brute)
    assert sign_flip_p([]) == 1.0 and sign_flip_p([0.0, 0.0]) == 1.0
    assert sign_flip_p([0.3, -0.3]) == 1.0


def test_sign_flip_holds_its_level_under_no_effect():
    # Symmetric differences (no effect): p <= 0.05 at most 5 % of the time (exact test), within
    # 3 binomial standard errors over 400 fixed-seed samples of 10 pairs.
    rng = np.random.default_rng(7)
    rejections = sum(sign_flip_p(rng.standard_t(3, size=10)) <= 0.05 for _ in range(400))
    assert rejections <= 400 * 0.05 + 3 * math.sqrt(400 * 0.05 * 0.95)


def test_sign_flip_finds_a_real_shift():
    rng = np.random.default_rng(8)
    power = np.mean([sign_flip_p(rng.normal(1.0, 1.0, size=10)) <= 0.05 for _ in range(200)])
    assert power > 0.7  # a one-sd shift with 10 pairs: the t-test's power is 0.80


def test_mcnemar_exact_values():
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_p(6, 0) == mcnemar_p(0, 6)
    assert mcnemar_p(3, 3) == 1.0
    assert mcnemar_p(1, 9) == pytest.approx(2 * (1 + 10) / 1024)


def test_wilson_interval_known_values():
    i = wilson_interval(0, 10)
    assert i.low == 0.0 and i.high == pytest.approx(0.2775, abs=1e-4)
    i = wilson_interval(3, 10)
    assert (i.low, i.high) == pytest.approx((0.1078, 0.6032), abs=1e-4)
    i = wilson_interval(10, 10)
    assert i.high == 1.0 and i.low == pytest.approx(0.7225, abs=1e-4)
    assert math.isnan(wilson_interval(0, 0).estimate)


def test_bootstrap_interval_is_reproducible_and_covers_the_mean():
    x = [0.11, 0.14, 0.13, 0.9, 0.12, 0.15, 0.1, 0.13, 0.16, 0.12]
    a, b = bootstrap_mean_ci(x, seed=3), bootstrap_mean_ci(x, seed=3)
    assert a == b and a.low < a.estimate < a.high
    assert a.estimate == pytest.approx(np.mean(x))
    # One divergence in ten: the interval is wide and skewed toward it.
    assert a.high - a.estimate > a.estimate - a.low
    # Coverage of the true mean over 300 normal samples of 20: the percentile bootstrap runs a
    # little under 95 % at this size; 3 binomial standard errors below 0.93 still fails a broken
    # interval.
    rng = np.random.default_rng(9)
    covered = sum(
        bootstrap_mean_ci(rng.normal(1.0, 1.0, 20), resamples=2000, seed=k).excludes(1.0) is False
        for k in range(300)
    )
    assert covered >= 300 * 0.93 - 3 * math.sqrt(300 * 0.07 * 0.93)


def test_holm_steps_down():
    assert holm([0.01, 0.04, 0.03]) == [True, False, False]
    assert holm([0.01, 0.02, 0.03], alpha=0.1) == [True, True, True]
    assert holm([0.5]) == [False] and holm([0.04]) == [True]
