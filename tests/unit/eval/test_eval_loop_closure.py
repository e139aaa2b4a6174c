"""Revisit detection and the loop-closure criterion on synthetic loops."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.eval.config import LoopClosureConfig
from slam_ann.eval.loop_closure import LoopClosureResult, find_revisits, loop_closure
from slam_ann.geometry import compose
from slam_ann.trajectory import Trajectory

STEP = 0.1  # m between poses


def _square(corners) -> np.ndarray:
    # Poses every STEP m along the closed polygon `corners`, the last corner excluded.
    pts = []
    for (x0, y0), (x1, y1) in zip(corners[:-1], corners[1:], strict=True):
        n = int(round(np.hypot(x1 - x0, y1 - y0) / STEP))
        f = np.arange(n) / n
        yaw = np.arctan2(y1 - y0, x1 - x0)
        pts.append(np.stack([x0 + f * (x1 - x0), y0 + f * (y1 - y0), np.full(n, yaw)], axis=1))
    return np.concatenate(pts)


def figure_eight() -> Trajectory:
    """Loop A (10 m square in +x+y) then loop B (in -x-y), both through the origin: poses 0, 400
    and 800 are all exactly (0, 0)."""
    a = _square([(0, 0), (10, 0), (10, 10), (0, 10), (0, 0)])
    b = _square([(0, 0), (-10, 0), (-10, -10), (0, -10), (0, 0)])
    poses = np.concatenate([a, b, [[0.0, 0.0, np.pi / 2]]])
    return Trajectory(0.1 * np.arange(len(poses)), poses)


def test_find_revisits_one_pair_per_event():
    gt = figure_eight()
    assert len(gt) == 801
    # Events: A's end near A's start, B's end near A's start, B's end near A's end / B's start.
    assert find_revisits(gt, 1.0, 20.0) == [(0, 400), (0, 800), (400, 800)]
    # With 50 m of travel required only the A-start / B-end revisit (80 m apart) is left.
    assert find_revisits(gt, 1.0, 50.0) == [(0, 800)]
    straight = Trajectory(
        np.arange(300.0), np.c_[0.1 * np.arange(300), np.zeros(300), np.zeros(300)]
    )
    assert find_revisits(straight, 1.0, 20.0) == []


def test_loop_closed_for_truth_and_global_transform():
    gt = figure_eight()
    r = loop_closure(gt, gt)
    assert r.applicable and r.closed and r.n_pairs == 3 and r.max_trans_err < 1e-12
    # A rigidly moved estimate (the SLAM frame differs) is still closed: relative poses only.
    moved = compose(np.broadcast_to(np.array([5.0, -3.0, 1.2]), gt.poses.shape), gt.poses)
    r2 = loop_closure(Trajectory(gt.stamps + 0.02, moved), gt)
    assert r2.closed and r2.max_trans_err < 1e-9


def test_loop_open_with_drift_and_thresholds():
    gt = figure_eight()
    drifted = gt.poses.copy()
    drifted[:, 1] += 0.01 * gt.path_length()  # 1 cm of y drift per metre travelled
    est = Trajectory(gt.stamps, drifted)
    r = loop_closure(est, gt)
    # Pairs (0, 400), (0, 800), (400, 800): 40, 80, 40 m of travel -> 0.4, 0.8, 0.4 m of error.
    assert not r.closed and r.n_closed_pairs == 0
    np.testing.assert_allclose(r.trans_errors, [0.4, 0.8, 0.4], atol=1e-9)
    assert r.max_trans_err == pytest.approx(0.8)
    loose = loop_closure(est, gt, LoopClosureConfig(max_trans_err=0.5))
    assert not loose.closed and loose.n_closed_pairs == 2
    assert loop_closure(est, gt, LoopClosureConfig(max_trans_err=0.9)).closed
    back = LoopClosureResult.from_json(r.to_json())
    assert back.n_pairs == 3 and back.max_trans_err == pytest.approx(0.8)


def test_loop_rotation_error_and_not_applicable():
    gt = figure_eight()
    turned = gt.poses.copy()
    turned[400:, 2] += np.radians(6.0)  # heading wrong by 6 deg after the first loop
    r = loop_closure(Trajectory(gt.stamps, turned), gt)
    assert not r.closed and r.max_rot_err_deg == pytest.approx(6.0)
    straight = Trajectory(
        np.arange(300.0), np.c_[0.1 * np.arange(300), np.zeros(300), np.zeros(300)]
    )
    na = loop_closure(straight, straight)
    assert not na.applicable and not na.closed and na.n_pairs == 0
