"""Grid geometry and the occupancy-map value type shared by the simulator, SLAM, I/O and eval.

Memory layout: ``(H, W)`` with row 0 the *bottom* row (smallest y) and column 0 the smallest x,
so cell ``(iy, ix)`` covers ``[ox + ix*res, ox + (ix+1)*res) x [oy + iy*res, oy + (iy+1)*res)``.
map_server images store the top row first; the PGM reader/writer flips at the boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ConfigError, ShapeError

# map_server's trinary interpretation (map_server/map_saver defaults).
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


@dataclass(frozen=True)
class GridSpec:
    """A regular grid: ``origin`` (m) is the lower-left corner of cell (0, 0)."""

    origin_x: float
    origin_y: float
    resolution: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not self.resolution > 0:
            raise ConfigError(f"grid resolution must be > 0, got {self.resolution}")
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"grid must be at least 1x1 cells, got {self.width}x{self.height}")

    @classmethod
    def from_bounds(
        cls,
        xmin: float,
        ymin: float,
        xmax: float,
        ymax: float,
        resolution: float,
        margin: float = 0.0,
    ) -> GridSpec:
        """The smallest grid on the ``resolution`` lattice covering the box grown by ``margin``."""
        ox = math.floor((xmin - margin) / resolution) * resolution
        oy = math.floor((ymin - margin) / resolution) * resolution
        w = max(1, math.ceil((xmax + margin - ox) / resolution))
        h = max(1, math.ceil((ymax + margin - oy) / resolution))
        return cls(round(ox, 9), round(oy, 9), resolution, int(w), int(h))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return (self.height, self.width)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` in metres (matplotlib ``extent`` order)."""
        return (
            self.origin_x,
            self.origin_x + self.width * self.resolution,
            self.origin_y,
            self.origin_y + self.height * self.resolution,
        )

    def world_to_cell(self, x, y):
        """Cell indices ``(ix, iy)`` (floor; may fall outside the grid) of world points (m)."""
        ix = np.floor((np.asarray(x) - self.origin_x) / self.resolution).astype(np.int64)
        iy = np.floor((np.asarray(y) - self.origin_y) / self.resolution).astype(np.int64)
        return ix, iy

    def cell_to_world(self, ix, iy):
        """World coordinates (m) of cell centres."""
        x = self.origin_x + (np.asarray(ix) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(iy) + 0.5) * self.resolution
        return x, y

    def in_bounds(self, ix, iy) -> np.ndarray:
        """Bool mask of indices inside the grid."""
        ix, iy = np.asarray(ix), np.asarray(iy)
        return (ix >= 0) & (ix < self.width) & (iy >= 0) & (iy < self.height)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(H, W)`` arrays of cell-centre x and y."""
        ix, iy = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return self.cell_to_world(ix, iy)

    def to_dict(self) -> dict:
        """Plain-type dict."""
        return {
            "origin": [self.origin_x, self.origin_y],
            "resolution": self.resolution,
            "width": self.width,
            "height": self.height,
        }


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """An occupancy grid: ``occupancy (H, W)`` float32 probability in [0, 1], NaN where unknown.

    Ground-truth maps are trinary (0 free, 1 occupied, NaN unknown); SLAM maps carry
    probabilities. ``trinary()`` applies map_server's thresholds.
    """

    occupancy: np.ndarray
    grid: GridSpec

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupancy, dtype=np.float32)
        if occ.shape != self.grid.shape:
            raise ShapeError(
                f"occupancy has shape {occ.shape}, but its grid is {self.grid.shape} (H, W)"
            )
        object.__setattr__(self, "occupancy", occ)

    @property
    def known(self) -> np.ndarray:
        """``(H, W)`` bool, cells with a value."""
        return ~np.isnan(self.occupancy)

    def trinary(
        self, occupied_thresh: float = OCCUPIED_THRESH, free_thresh: float = FREE_THRESH
    ) -> np.ndarray:
        """``(H, W)`` float32: 1 occupied (p > occupied_thresh), 0 free (p < free_thresh), NaN
        otherwise."""
        p = self.occupancy
        out = np.full(p.shape, np.nan, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            out[p > occupied_thresh] = 1.0
            out[p < free_thresh] = 0.0
        return out
