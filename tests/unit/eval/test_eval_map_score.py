"""MapScore (paper eq. 9) against hand computations on 3x3 and 10x10 maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.errors import ConfigError, ShapeError
from slam_ann.eval.config import MapScoreConfig
from slam_ann.eval.map_score import (
    MapScore,
    difference_image,
    map_score,
    resample_to_grid,
    score_arrays,
)
from slam_ann.grid.spec import GridSpec, OccupancyMap

NAN = np.nan


def _map(rows_top_first, res=1.0, ox=0.0, oy=0.0) -> OccupancyMap:
    # Tests write maps as they look (top row first); memory has row 0 at the bottom.
    a = np.asarray(rows_top_first, dtype=np.float32)[::-1].copy()
    return OccupancyMap(a, GridSpec(ox, oy, res, a.shape[1], a.shape[0]))


TRUTH_3 = _map([[1, 1, 1], [0, 0, NAN], [0, 0, 0]])
EST_3 = _map([[0.9, 0.5, 0.1], [0.0, NAN, 0.7], [0.1, 0.3, 0.0]])


def test_mapscore_3x3_trinary_by_hand():
    s = map_score(EST_3, TRUTH_3)
    # trinary m (free < 0.196, occupied > 0.65, else unknown 0.5):
    #   top    [1, 0.5, 0]      vs n [1, 1, 1]   -> (0)^2 + (0.5)^2 + (1)^2 = 1.25
    #   middle [0, 0.5, (1)]    vs n [0, 0, NaN] -> 0 + 0.25 (the last cell is not evaluated)
    #   bottom [0, 0.5, 0]      vs n [0, 0, 0]   -> 0 + 0.25 + 0
    # occupied: 1 - 1.25/3 = 0.583333...; free: 1 - 0.5/5 = 0.9; overall: 1 - 1.75/8 = 0.78125
    assert (s.n_overall, s.n_free, s.n_occupied) == (8, 5, 3)
    assert s.occupied == pytest.approx(1 - 1.25 / 3, abs=1e-12)
    assert s.free == pytest.approx(0.9, abs=1e-12)
    assert s.overall == pytest.approx(0.78125, abs=1e-12)


def test_mapscore_3x3_probability_mode_by_hand():
    s = map_score(EST_3, TRUTH_3, MapScoreConfig(mode="probability"))
    # m = p, unknown 0.5:
    #   occupied: (0.9-1)^2 + (0.5-1)^2 + (0.1-1)^2 = 0.01 + 0.25 + 0.81 = 1.07 -> 1 - 1.07/3
    #   free: 0 + 0.25 (NaN -> 0.5) + 0.01 + 0.09 + 0 = 0.35                 -> 1 - 0.35/5 = 0.93
    #   overall: 1 - 1.42/8 = 0.8225
    assert s.occupied == pytest.approx(1 - 1.07 / 3, abs=1e-6)
    assert s.free == pytest.approx(0.93, abs=1e-6)
    assert s.overall == pytest.approx(0.8225, abs=1e-6)


def test_unknown_value_convention():
    # All-unknown estimate: every evaluated cell has error 0.5^2 -> 0.75 whatever the truth says.
    est = OccupancyMap(np.full((3, 3), np.nan, np.float32), TRUTH_3.grid)
    s = map_score(est, TRUTH_3)
    assert s.overall == s.free == s.occupied == pytest.approx(0.75)
    # unknown_value 0 (unknown read as free): free cells perfect, occupied cells all wrong.
    s0 = map_score(est, TRUTH_3, MapScoreConfig(unknown_value=0.0))
    assert (s0.free, s0.occupied, s0.overall) == (1.0, 0.0, pytest.approx(5 / 8))


def _truth_10() -> np.ndarray:
    a = np.zeros((10, 10), np.float32)
    a[0, :] = a[-1, :] = a[:, 0] = a[:, -1] = 1.0  # 36 occupied border cells, 64 free inside
    return a


def test_mapscore_10x10_by_hand():
    n = _truth_10()
    p = n.copy()
    p[0, 2:6] = 0.0  # 4 border cells seen free: error 1 each
    p[-1, 3:6] = 0.5  # 3 border cells in the unknown band: 0.25 each
    p[3, 2:8] = np.nan  # 6 free cells unknown: 0.25 each
    p[6, 4:6] = 1.0  # 2 free cells seen occupied: 1 each
    grid = GridSpec(0.0, 0.0, 0.05, 10, 10)
    s = map_score(OccupancyMap(p, grid), OccupancyMap(n, grid))
    # occupied: 1 - (4*1 + 3*0.25)/36 = 1 - 4.75/36; free: 1 - (6*0.25 + 2*1)/64 = 1 - 3.5/64
    # overall: 1 - 8.25/100 = 0.9175
    assert (s.n_overall, s.n_free, s.n_occupied) == (100, 64, 36)
    assert s.occupied == pytest.approx(1 - 4.75 / 36, abs=1e-12)
    assert s.free == pytest.approx(1 - 3.5 / 64, abs=1e-12)
    assert s.overall == pytest.approx(0.9175, abs=1e-12)


def test_truth_cells_outside_the_estimate_grid_are_unknown():
    n = _truth_10()
    truth = OccupancyMap(n, GridSpec(0.0, 0.0, 1.0, 10, 10))
    # A perfect estimate that covers only rows 0..7 (y < 8 m).
    est = OccupancyMap(n[:8].copy(), GridSpec(0.0, 0.0, 1.0, 10, 8))
    s = map_score(est, truth)
    # Rows 8 and 9 are unknown (0.5): row 9 = 10 occupied, row 8 = 2 occupied + 8 free.
    # occupied 1 - 12*0.25/36; free 1 - 8*0.25/64; overall 1 - 20*0.25/100 = 0.95
    assert s.occupied == pytest.approx(1 - 3 / 36, abs=1e-12)
    assert s.free == pytest.approx(1 - 2 / 64, abs=1e-12)
    assert s.overall == pytest.approx(0.95, abs=1e-12)


def test_resampling_through_a_pose_transform():
    n = _truth_10()
    n[4, 7] = 1.0  # break the symmetry
    n[2, 2] = np.nan
    truth = OccupancyMap(n, GridSpec(0.0, 0.0, 1.0, 10, 10))
    # Estimate frame: truth point = compose((10, 0, +90deg), estimate point), i.e.
    # truth (x, y) = (10 - y_e, x_e): estimate cell (iy_e, ix_e) = truth cell (ix_e, 9 - iy_e).
    e = np.empty_like(n)
    for iy in range(10):
        for ix in range(10):
            e[iy, ix] = n[ix, 9 - iy]
    est = OccupancyMap(e, GridSpec(0.0, 0.0, 1.0, 10, 10))
    pose = (10.0, 0.0, math.pi / 2)
    np.testing.assert_array_equal(resample_to_grid(est, truth.grid, pose), n)
    s = map_score(est, truth, estimate_to_truth=pose)
    assert s.overall == s.free == s.occupied == 1.0
    assert map_score(est, truth).overall < 1.0  # without the transform the marks do not fit
    d = difference_image(est, truth, estimate_to_truth=pose)
    assert np.isnan(d[2, 2]) and np.nansum(np.abs(d)) == 0.0


def test_empty_subset_is_nan_and_json_null():
    n = np.zeros((2, 2), np.float32)
    s = score_arrays(np.zeros((2, 2)), n)
    assert s.free == 1.0 and math.isnan(s.occupied) and s.n_occupied == 0
    d = s.to_json()
    assert d["occupied"] is None
    back = MapScore.from_json(d)
    assert math.isnan(back.occupied) and back.free == 1.0
    assert "formula" in back.conventions and back.conventions["unknown_value"] == 0.5


def test_bad_inputs_raise():
    with pytest.raises(ConfigError):
        MapScoreConfig(mode="fuzzy")
    with pytest.raises(ConfigError):
        MapScoreConfig(free_thresh=0.7, occupied_thresh=0.6)
    with pytest.raises(ShapeError):
        score_arrays(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(ShapeError):
        map_score(EST_3, TRUTH_3, estimate_to_truth=(0.0, 0.0))
