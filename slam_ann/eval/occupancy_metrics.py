"""Occupied-cell precision, recall and F1 of an estimated map against the ground truth.

Both maps are read with map_server's thresholds (occupied: p > occupied_thresh); the estimate is
resampled into the truth's grid first (as for MapScore, estimate cells outside the truth's grid
are not counted). An estimated occupied cell is a true positive when a truth occupied cell lies
within ``tolerance_cells`` (Chebyshev distance: the ``(2t+1) x (2t+1)`` square around it), and a
truth occupied cell is recalled when an estimated occupied cell lies within the same tolerance.
Estimated occupied cells where the truth is unknown count (as false positives unless a truth wall
is within the tolerance): a wall drawn outside the building is an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.eval.config import MapScoreConfig, OccupancyConfig
from slam_ann.eval.map_score import IDENTITY, resample_to_grid
from slam_ann.grid.spec import OccupancyMap


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation of ``mask (H, W)`` by a ``(2r+1) x (2r+1)`` square (Chebyshev radius r)."""
    out = np.asarray(mask, dtype=bool).copy()
    if radius <= 0:
        return out
    # Separable: a square is a row dilation followed by a column dilation.
    for axis in (0, 1):
        src = out.copy()
        for d in range(1, radius + 1):
            if axis == 0:
                out[d:, :] |= src[:-d, :]
                out[:-d, :] |= src[d:, :]
            else:
                out[:, d:] |= src[:, :-d]
                out[:, :-d] |= src[:, d:]
    return out


@dataclass(frozen=True)
class OccupancyMetrics:
    """Occupied-cell ``precision``, ``recall``, ``f1`` (NaN when undefined) with the counts."""

    precision: float
    recall: float
    f1: float
    n_estimated: int
    n_truth: int
    true_positive_estimated: int
    true_positive_truth: int
    tolerance_cells: int

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        d = dict(self.__dict__)
        for k in ("precision", "recall", "f1"):
            d[k] = None if math.isnan(d[k]) else float(d[k])
        return d

    @classmethod
    def from_json(cls, d: dict) -> OccupancyMetrics:
        """Inverse of ``to_json``."""
        d = dict(d)
        for k in ("precision", "recall", "f1"):
            d[k] = math.nan if d[k] is None else float(d[k])
        return cls(**d)


def occupied_masks_prf(
    estimated: np.ndarray, truth: np.ndarray, tolerance_cells: int = 1
) -> OccupancyMetrics:
    """P/R/F1 of two occupied masks on one grid, ``estimated (H, W)`` and ``truth (H, W)`` bool."""
    est = np.asarray(estimated, dtype=bool)
    tru = np.asarray(truth, dtype=bool)
    tp_est = int((est & dilate(tru, tolerance_cells)).sum())
    tp_tru = int((tru & dilate(est, tolerance_cells)).sum())
    n_est, n_tru = int(est.sum()), int(tru.sum())
    p = tp_est / n_est if n_est else math.nan
    r = tp_tru / n_tru if n_tru else math.nan
    f1 = (
        2 * p * r / (p + r)
        if n_est and n_tru and (p + r) > 0
        else (0.0 if n_est and n_tru else math.nan)
    )
    return OccupancyMetrics(p, r, f1, n_est, n_tru, tp_est, tp_tru, int(tolerance_cells))


def occupancy_metrics(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    config: OccupancyConfig | None = None,
    map_config: MapScoreConfig | None = None,
    estimate_to_truth=IDENTITY,
) -> OccupancyMetrics:
    """Occupied-cell precision/recall/F1 with a tolerance (module doc), on the truth's grid.

    ``map_config`` gives the occupied threshold used for both maps (map_server's by default).
    """
    config = config or OccupancyConfig()
    map_config = map_config or MapScoreConfig()
    p_est = resample_to_grid(estimate, truth.grid, estimate_to_truth)
    with np.errstate(invalid="ignore"):
        est = p_est > map_config.occupied_thresh
        tru = truth.occupancy > map_config.occupied_thresh
    return occupied_masks_prf(est, tru, config.tolerance_cells)
