"""MapScore (Jamaludin et al., eq. 9) of an estimated occupancy map against a ground truth.

``MapScore = 1 - (1/N) Σ_xy (m_xy - n_xy)²`` over the evaluated cells, reported over all of them
(``overall``), over the ground truth's free cells (``free``) and over its occupied cells
(``occupied``), as in Tables 1 and 2 of the paper. Conventions (also in ``MapScore.conventions``,
which the report prints):

* ``n`` is the ground truth read with map_server's thresholds: occupied 1 (p > occupied_thresh),
  free 0 (p < free_thresh), anything else unknown. A 0/1/NaN truth map is taken as it is.
* Evaluated cells: every cell *known in the ground truth* (N of them; free and occupied split it).
* The estimate is resampled into the truth's grid first: each truth cell centre is mapped into the
  estimate's frame through the inverse of ``estimate_to_truth`` ``(x, y, yaw)`` (truth point =
  ``compose(estimate_to_truth, estimate point)``) and takes the value of the estimate cell that
  contains it (nearest neighbour). Truth cells falling outside the estimate's grid are unknown.
* ``m``, mode ``"trinary"`` (default): the map_server reading of the estimate, free 0, occupied 1,
  unknown ``unknown_value`` (0.5), i.e. what a map saved by map_saver scores; mode
  ``"probability"``: the occupancy probability, unknown ``unknown_value``.
* A subset with no cells scores NaN (``null`` in JSON).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slam_ann.errors import ShapeError
from slam_ann.eval.config import MapScoreConfig
from slam_ann.geometry import inverse
from slam_ann.grid.spec import GridSpec, OccupancyMap

IDENTITY = (0.0, 0.0, 0.0)


def _nan_to_none(v: float) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _none_to_nan(v) -> float:
    return math.nan if v is None else float(v)


@dataclass(frozen=True)
class MapScore:
    """MapScore over all evaluated cells, the truth's free cells and its occupied cells.

    ``n_*`` count the cells of each subset; ``conventions`` says how ``m`` and ``n`` were read.
    """

    overall: float
    free: float
    occupied: float
    n_overall: int
    n_free: int
    n_occupied: int
    conventions: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """Plain-type dict (NaN as ``None``)."""
        return {
            "overall": _nan_to_none(self.overall),
            "free": _nan_to_none(self.free),
            "occupied": _nan_to_none(self.occupied),
            "n_overall": int(self.n_overall),
            "n_free": int(self.n_free),
            "n_occupied": int(self.n_occupied),
            "conventions": dict(self.conventions),
        }

    @classmethod
    def from_json(cls, d: dict) -> MapScore:
        """Inverse of ``to_json``."""
        return cls(
            overall=_none_to_nan(d["overall"]),
            free=_none_to_nan(d["free"]),
            occupied=_none_to_nan(d["occupied"]),
            n_overall=int(d["n_overall"]),
            n_free=int(d["n_free"]),
            n_occupied=int(d["n_occupied"]),
            conventions=dict(d.get("conventions", {})),
        )


def conventions(config: MapScoreConfig) -> dict:
    """The MapScore conventions as a plain dict (for the report's conventions section)."""
    m = (
        "trinary: map_server reading of the estimate (free 0 if p < free_thresh, occupied 1 if "
        "p > occupied_thresh, unknown otherwise)"
        if config.mode == "trinary"
        else "probability: the estimate's occupancy probability p"
    )
    return {
        "formula": "MapScore = 1 - (1/N) sum (m_xy - n_xy)^2 (Jamaludin et al., eq. 9)",
        "evaluated_cells": "cells known in the ground truth (N), split into its free / occupied",
        "truth": "n: ground truth with map_server thresholds (free 0, occupied 1, else unknown)",
        "estimate": m,
        "mode": config.mode,
        "unknown_value": config.unknown_value,
        "occupied_thresh": config.occupied_thresh,
        "free_thresh": config.free_thresh,
        "resampling": (
            "estimate resampled into the truth grid: nearest neighbour of truth cell centres "
            "through the estimate->truth pose; truth cells outside the estimate grid are unknown"
        ),
        "empty_subset": "NaN (null in JSON)",
    }


def resample_to_grid(
    estimate: OccupancyMap, grid: GridSpec, estimate_to_truth=IDENTITY
) -> np.ndarray:
    """The estimate's occupancy seen on ``grid`` (the truth's), ``(H, W)`` float32, NaN unknown.

    Each cell centre of ``grid`` is mapped into the estimate's frame by the inverse of
    ``estimate_to_truth`` ``(x, y, yaw)`` and takes the value of the estimate cell containing it
    (nearest neighbour); centres outside the estimate's grid are NaN.
    """
    pose = np.asarray(estimate_to_truth, dtype=np.float64)
    if pose.shape != (3,):
        raise ShapeError(f"estimate_to_truth must be (x, y, yaw), got shape {pose.shape}")
    cx, cy = grid.cell_centers()
    inv = inverse(pose)
    c, s = math.cos(inv[2]), math.sin(inv[2])
    ex = inv[0] + c * cx - s * cy
    ey = inv[1] + s * cx + c * cy
    ix, iy = estimate.grid.world_to_cell(ex, ey)
    inside = estimate.grid.in_bounds(ix, iy)
    out = np.full(grid.shape, np.nan, dtype=np.float32)
    out[inside] = estimate.occupancy[iy[inside], ix[inside]]
    return out


def truth_values(truth: OccupancyMap, config: MapScoreConfig) -> np.ndarray:
    """``n``: the truth with map_server thresholds, ``(H, W)`` float32 0 / 1 / NaN unknown."""
    return truth.trinary(config.occupied_thresh, config.free_thresh)


def estimate_values(occupancy: np.ndarray, config: MapScoreConfig) -> np.ndarray:
    """``m`` from an occupancy array ``(H, W)`` (NaN unknown) under the config's mode (no NaN)."""
    p = np.asarray(occupancy, dtype=np.float32)
    if config.mode == "trinary":
        m = np.full(p.shape, config.unknown_value, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            m[p > config.occupied_thresh] = 1.0
            m[p < config.free_thresh] = 0.0
        return m
    return np.where(np.isnan(p), np.float32(config.unknown_value), p).astype(np.float32)


def score_arrays(m: np.ndarray, n: np.ndarray, config: MapScoreConfig | None = None) -> MapScore:
    """MapScore of value arrays already on one grid: ``m (H, W)`` (no NaN), ``n (H, W)`` 0/1/NaN."""
    config = config or MapScoreConfig()
    m = np.asarray(m, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    if m.shape != n.shape:
        raise ShapeError(f"m has shape {m.shape} but n has {n.shape}; both must be (H, W)")
    sq = (m - n) ** 2
    free = n == 0.0
    occ = n == 1.0
    known = free | occ

    def one(mask: np.ndarray) -> float:
        k = int(mask.sum())
        return 1.0 - float(sq[mask].sum()) / k if k else math.nan

    return MapScore(
        overall=one(known),
        free=one(free),
        occupied=one(occ),
        n_overall=int(known.sum()),
        n_free=int(free.sum()),
        n_occupied=int(occ.sum()),
        conventions=conventions(config),
    )


def map_score(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    config: MapScoreConfig | None = None,
    estimate_to_truth=IDENTITY,
) -> MapScore:
    """MapScore of ``estimate`` against ``truth`` (Jamaludin et al., eq. 9); see the module doc.

    ``estimate`` and ``truth`` may have different grids ``(H', W')`` and ``(H, W)``; the estimate
    is resampled into the truth's grid through ``estimate_to_truth`` ``(x, y, yaw)``.
    """
    config = config or MapScoreConfig()
    n = truth_values(truth, config)
    m = estimate_values(resample_to_grid(estimate, truth.grid, estimate_to_truth), config)
    return score_arrays(m, n, config)


def difference_image(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    config: MapScoreConfig | None = None,
    estimate_to_truth=IDENTITY,
) -> np.ndarray:
    """``m - n`` on the truth's grid, ``(H, W)`` float32 in [-1, 1], NaN where truth is unknown."""
    config = config or MapScoreConfig()
    n = truth_values(truth, config)
    m = estimate_values(resample_to_grid(estimate, truth.grid, estimate_to_truth), config)
    return (m - n).astype(np.float32)
