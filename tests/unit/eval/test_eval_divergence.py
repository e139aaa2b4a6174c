"""The divergence rule and the keep rule of paired comparisons."""

from __future__ import annotations

import pytest

from slam_ann.errors import ConfigError
from slam_ann.eval.divergence import DivergenceRule
from slam_ann.eval.paired import Outcome, keep_rule, paired_input


def test_ate_threshold_is_a_floor_or_a_multiple_of_the_median():
    rule = DivergenceRule()
    assert rule.ate_threshold([0.1, 0.12, 0.15]) == 0.5
    assert rule.ate_threshold([0.3, 0.4, 0.5]) == pytest.approx(1.2)
    assert rule.diverged(0.6, [], 0.5) and not rule.diverged(0.4, None, 0.5)
    assert rule.diverged(float("nan"), [], 0.5)


def test_a_missed_loop_counts_by_its_share_of_revisits():
    rule = DivergenceRule()
    assert rule.missed_share([0.1, 0.9, 0.2, 0.3]) == 0.25
    assert not rule.diverged(0.1, [0.1, 0.9, 0.2, 0.3], 0.5)  # one room of four, at the share
    assert rule.diverged(0.1, [0.1, 0.9, 0.7, 0.3], 0.5)
    assert rule.diverged(0.2, [3.0], 0.5)  # a one-loop world whose loop failed
    assert not rule.diverged(0.2, [0.05] * 100 + [1.1] * 3, 0.5)  # Intel-like: three of 103


def test_rule_values_are_checked():
    with pytest.raises(ConfigError, match="loop_share"):
        DivergenceRule(loop_share=1.0)
    with pytest.raises(ConfigError, match="ate_factor"):
        DivergenceRule(ate_factor=0)


def _outcomes(ates, diverged=()):
    return [Outcome(k, a, k in diverged) for k, a in enumerate(ates)]


def test_paired_input_pairs_by_seed():
    a = _outcomes([0.1] * 10, diverged={0, 1, 2})
    b = list(reversed(_outcomes([0.2] * 10, diverged={9})))  # order must not matter
    r = paired_input(a, b)
    assert r["pairs"] == 10 and r["ate_diff_mean_m"]["estimate"] == pytest.approx(0.1)
    assert (r["diverged_a"], r["diverged_b"]) == (3, 1)
    assert (r["diverged_only_a"], r["diverged_only_b"]) == (3, 1)
    assert r["ate_diff_p"] == pytest.approx(2 / 1024)


def test_keep_rule_rejects_a_significantly_worse_input_and_more_divergences():
    same = paired_input(_outcomes([0.1] * 10), _outcomes([0.1] * 10))
    worse = paired_input(_outcomes([0.1] * 10), _outcomes([0.3] * 10))
    v = keep_rule({"x": dict(same), "y": dict(worse)})
    assert v["inputs_worse"] == ["y"] and not v["keep_b"]
    more = {
        f"i{k}": paired_input(_outcomes([0.1] * 10), _outcomes([0.1] * 10, diverged={k}))
        for k in range(6)
    }
    v = keep_rule(more)
    assert v["divergences_increase"] and not v["keep_b"]
    fewer = {
        f"i{k}": paired_input(_outcomes([0.1] * 10, diverged={k}), _outcomes([0.1] * 10))
        for k in range(6)
    }
    v = keep_rule(fewer)
    assert v["divergences_decrease"] and v["keep_b"] and v["b_better"]
    assert keep_rule({"x": dict(same)})["keep_b"] and not keep_rule({"x": dict(same)})["b_better"]
