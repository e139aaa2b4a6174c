"""Coverage: how much of the ground truth the SLAM map knows at all.

MapScore counts every truth cell the estimate leaves unknown as an error of ``(0.5 - n)^2``, so a
map that saw less scores lower even where it is right. Coverage separates the two: the fraction of
the truth's known cells (free or occupied under map_server's thresholds) whose estimate cell is
known too (free or occupied under the same thresholds: what map_saver writes as white or black),
overall and per truth class. Cells are taken on the truth's grid through the same alignment and
nearest-neighbour resampling as MapScore (``slam_ann.eval.map_score.resample_to_grid``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.eval.config import MapScoreConfig
from slam_ann.eval.map_score import IDENTITY, resample_to_grid, truth_values
from slam_ann.grid.spec import OccupancyMap


def _frac(k: int, n: int) -> float:
    return k / n if n else math.nan


@dataclass(frozen=True)
class Coverage:
    """Fractions of the truth's known / free / occupied cells that the estimate knows, with the
    counts behind them (``known_*``: cells the estimate knows, ``n_*``: truth cells)."""

    known_overall: int
    known_free: int
    known_occupied: int
    n_overall: int
    n_free: int
    n_occupied: int

    @property
    def overall(self) -> float:
        """Known fraction of the truth's known cells (NaN when it has none)."""
        return _frac(self.known_overall, self.n_overall)

    @property
    def free(self) -> float:
        """Known fraction of the truth's free cells."""
        return _frac(self.known_free, self.n_free)

    @property
    def occupied(self) -> float:
        """Known fraction of the truth's occupied cells."""
        return _frac(self.known_occupied, self.n_occupied)

    def to_json(self) -> dict:
        """Plain-type dict: the fractions (NaN as ``None``) and the counts."""

        def v(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        return {
            "overall": v(self.overall),
            "free": v(self.free),
            "occupied": v(self.occupied),
            **{
                f"{p}_{k}": int(getattr(self, f"{p}_{k}"))
                for p in ("known", "n")
                for k in ("overall", "free", "occupied")
            },
        }

    @classmethod
    def from_json(cls, d: dict) -> Coverage:
        """Inverse of ``to_json`` (the fractions are recomputed from the counts)."""
        return cls(
            **{
                f"{p}_{k}": int(d[f"{p}_{k}"])
                for p in ("known", "n")
                for k in ("overall", "free", "occupied")
            }
        )


def known_cells(occupancy: np.ndarray, config: MapScoreConfig) -> np.ndarray:
    """``(H, W)`` bool: cells map_server reads as free (p < free_thresh) or occupied
    (p > occupied_thresh) in an occupancy array ``(H, W)`` (NaN unknown)."""
    p = np.asarray(occupancy, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        return (p < config.free_thresh) | (p > config.occupied_thresh)


def coverage(
    estimate: OccupancyMap,
    truth: OccupancyMap,
    config: MapScoreConfig | None = None,
    estimate_to_truth=IDENTITY,
) -> Coverage:
    """Coverage of ``truth (H, W)`` by ``estimate (H', W')`` (module doc), the estimate resampled
    into the truth's grid through ``estimate_to_truth`` ``(x, y, yaw)``."""
    config = config or MapScoreConfig()
    n = truth_values(truth, config)
    m = known_cells(resample_to_grid(estimate, truth.grid, estimate_to_truth), config)
    free, occ = n == 0.0, n == 1.0
    return Coverage(
        known_overall=int((m & (free | occ)).sum()),
        known_free=int((m & free).sum()),
        known_occupied=int((m & occ).sum()),
        n_overall=int((free | occ).sum()),
        n_free=int(free.sum()),
        n_occupied=int(occ.sum()),
    )
