"""Self-calibration's stopping rule and its choice of length reference, on small synthetic cases:
a pure range offset (the map cannot see it), a pure range scale (only the odometry can) and a
wave (the map sees it, and each iteration learns part of what is left)."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.selfcal.convergence import StopRule, curve_change, judge
from slam_ann.selfcal.scale import choose_scale, path_scale

R = np.arange(0.2, 3.3, 0.01)  # readings (m)
PIVOT = 1.5


def _iterate(observable: np.ndarray, rule: StopRule, cap: int = 10, rate: float = 0.5):
    """A toy self-calibration: each iteration learns ``rate`` of the observable correction still
    missing (a map built from biased ranges is itself partly biased, so the pairs show only part
    of it), and the SLAM run's match score falls with what the map still gets wrong. Returns the
    verdicts and the last correction."""
    learned = np.zeros_like(R)
    score_prev, verdicts = None, []
    for i in range(1, cap + 1):
        # The SLAM run of iteration i maps with the previous correction.
        score = 350.0 * (1.0 - 20.0 * float(np.mean((observable - learned) ** 2)))
        new = learned + rate * (observable - learned)
        v = judge(rule, i, cap, curve_change(learned, new), score, score_prev)
        verdicts.append(v)
        learned, score_prev = new, score
        if v.stop:
            break
    return verdicts, learned


def test_a_pure_offset_stops_as_soon_as_allowed():
    # The map cannot see a constant offset: nothing is learned, nothing moves, and the rule stops
    # at min_iterations rather than running to the cap.
    verdicts, learned = _iterate(np.zeros_like(R), StopRule())
    assert [v.reason for v in verdicts] == ["continue", "converged"]
    assert np.all(learned == 0)


def test_a_wave_runs_until_the_correction_settles_and_is_then_within_the_limit():
    wave = 0.02 * np.sin(2 * np.pi * (R - PIVOT) / 1.2)  # 2 cm wave, all of it observable
    rule = StopRule(curve_rms=0.001)
    verdicts, learned = _iterate(wave, rule)
    assert verdicts[-1].reason == "converged"
    # A 14.1 mm RMS wave, half of what is left learned each time: 7.1, 3.5, 1.8, 0.9 mm RMS
    # moved -> four iterations.
    assert len(verdicts) == 4
    moved = [v.curve_change_rms_m for v in verdicts]
    assert all(b < a for a, b in zip(moved, moved[1:], strict=False)) and moved[-1] < 0.001
    assert all(v.curve_change_rms_m >= 0.001 for v in verdicts[:-1])
    # What is left is at most what the last step moved (a geometric tail).
    assert np.sqrt(np.mean((wave - learned) ** 2)) <= moved[-1] + 1e-12
    # The score rose every iteration while the correction still moved.
    assert all(v.score_gain > 0 for v in verdicts[1:])


def test_a_score_still_rising_keeps_the_loop_going_even_when_the_curve_is_still():
    rule = StopRule(curve_rms=0.001, score_gain=0.002)
    v = judge(rule, 3, 6, change_rms=0.0002, score=352.0, previous_score=350.0)  # +0.57 %
    assert not v.stop and v.score_gain == pytest.approx(2.0 / 350.0)
    v = judge(rule, 3, 6, change_rms=0.0002, score=350.3, previous_score=350.0)  # +0.09 %
    assert v.stop and v.reason == "converged"
    # A falling score (the corrector made the map worse) is not a reason to go on either.
    assert judge(rule, 3, 6, 0.0002, 340.0, 350.0).stop


def test_the_cap_always_stops_and_cap_rule_never_stops_early():
    wave = 0.02 * np.sin(2 * np.pi * (R - PIVOT) / 1.2)
    verdicts, _ = _iterate(wave, StopRule(), cap=3)
    assert [v.reason for v in verdicts] == ["continue", "continue", "cap"]
    verdicts, _ = _iterate(np.zeros_like(R), StopRule(rule="cap"), cap=4)
    assert [v.reason for v in verdicts] == ["continue"] * 3 + ["cap"]


def test_a_first_iteration_never_counts_as_converged():
    # No earlier SLAM run to compare its map with, so even min_iterations=1 goes on.
    v = judge(StopRule(min_iterations=1), 1, 6, 0.0, 350.0, None)
    assert not v.stop and v.score_gain is None


def _paths(scale: float, seed: int = 0, jitter: float = 0.002):
    """Odometry along a rectangle of 0.3 m steps and a SLAM path ``scale`` x as long, with 2 mm
    of scan-matching jitter."""
    rng = np.random.default_rng(seed)
    side = np.full(40, 0.3)
    heading = np.repeat([0.0, np.pi / 2, np.pi, -np.pi / 2], 40)
    steps = np.tile(side, 4)
    x = np.cumsum(steps * np.cos(heading))
    y = np.cumsum(steps * np.sin(heading))
    odom = np.stack([x, y, heading], axis=1)
    slam = odom.copy()
    slam[:, :2] = scale * odom[:, :2] + rng.normal(0, jitter, size=(x.size, 2))
    return slam, odom


@pytest.mark.parametrize(
    ("case", "scale", "reference"),
    [
        # A range offset moves every wall by the same amount: the path keeps its length.
        ("offset", 1.0, "map"),
        # A 3 % range scale error shrinks the map and the path with it: 6 standard errors.
        ("scale", 0.97, "odometry"),
        # A wave bends walls but leaves the path's length within the odometry's own 0.5 %.
        ("wave", 1.002, "map"),
    ],
)
def test_the_length_reference_follows_the_evidence(case, scale, reference):
    slam, odom = _paths(scale)
    choice = choose_scale(path_scale(slam, odom), odometry_std=0.005, z_max=3.0)
    assert choice.reference == reference, (case, choice)
    assert f"{path_scale(slam, odom).ratio:.4f}" in choice.why


def test_the_odometrys_own_uncertainty_decides_where_the_line_is():
    slam, odom = _paths(0.97)
    est = path_scale(slam, odom)
    assert choose_scale(est, odometry_std=0.005, z_max=3.0).reference == "odometry"
    # Odometry known only to 2 %: a 3 % disagreement is 1.5 standard errors, not evidence.
    loose = choose_scale(est, odometry_std=0.02, z_max=3.0)
    assert loose.reference == "map" and loose.z == pytest.approx(0.03 / 0.02, rel=0.05)


@pytest.mark.parametrize(
    ("field", "value"),
    [("rule", "sometimes"), ("curve_rms", 0.0), ("score_gain", -0.1), ("min_iterations", 0)],
)
def test_a_bad_stop_rule_is_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=rf"stop\.{field} must be"):
        StopRule(**{field: value})
