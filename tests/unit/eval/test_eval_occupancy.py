"""Occupied-cell precision / recall / F1 with a one-cell tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.eval.config import OccupancyConfig
from slam_ann.eval.occupancy_metrics import (
    OccupancyMetrics,
    dilate,
    occupancy_metrics,
    occupied_masks_prf,
)
from slam_ann.grid.spec import GridSpec, OccupancyMap


def _masks():
    truth = np.zeros((12, 12), bool)
    truth[5, 1:11] = True  # a wall of 10 cells
    est = np.zeros((12, 12), bool)
    est[6, 1:9] = True  # 8 cells one row off: within the tolerance
    est[8, 9:11] = True  # 2 cells three rows off: not
    est[0, 0] = est[0, 11] = est[11, 0] = True  # 3 spurious cells
    return est, truth


def test_prf_by_hand_with_one_cell_tolerance():
    est, truth = _masks()
    m = occupied_masks_prf(est, truth, 1)
    # precision: 8 of 13 estimated cells have a truth wall within 1 cell.
    # recall: truth cols 1..8 touch est row 6; col 9 touches est (6, 8) diagonally; col 10 nothing
    #   -> 9 of 10. F1 = 2 (8/13)(9/10) / (8/13 + 9/10) = 144/197.
    assert (m.n_estimated, m.n_truth) == (13, 10)
    assert m.precision == pytest.approx(8 / 13)
    assert m.recall == pytest.approx(9 / 10)
    assert m.f1 == pytest.approx(144 / 197)


def test_prf_zero_tolerance_and_perfect():
    est, truth = _masks()
    m0 = occupied_masks_prf(est, truth, 0)
    assert m0.precision == 0.0 and m0.recall == 0.0 and m0.f1 == 0.0
    p = occupied_masks_prf(truth, truth, 1)
    assert p.precision == p.recall == p.f1 == 1.0


def test_prf_on_maps_uses_occupied_threshold_and_round_trips():
    est, truth = _masks()
    grid = GridSpec(0.0, 0.0, 0.05, 12, 12)
    p_est = np.where(est, 0.9, 0.1).astype(np.float32)
    p_est[0, 5] = 0.6  # below occupied_thresh 0.65: not occupied
    m = occupancy_metrics(
        OccupancyMap(p_est, grid), OccupancyMap(truth.astype(np.float32), grid), OccupancyConfig(1)
    )
    assert m.precision == pytest.approx(8 / 13) and m.recall == pytest.approx(0.9)
    assert OccupancyMetrics.from_json(m.to_json()) == m
    empty = occupied_masks_prf(np.zeros((3, 3), bool), truth[:3, :3], 1)
    assert math.isnan(empty.precision) and math.isnan(empty.f1)


def test_dilate_square():
    a = np.zeros((5, 5), bool)
    a[2, 2] = True
    assert dilate(a, 1).sum() == 9 and dilate(a, 2).sum() == 25 and dilate(a, 0).sum() == 1
