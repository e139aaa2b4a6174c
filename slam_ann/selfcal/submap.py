"""Local maps over short stretches of travel, so pairs come from parts of the map that agree.

A SLAM run that misses a loop closure leaves two copies of the walls it passed twice, a few
decimetres apart; every pair cast into that final map against the wrong copy teaches the
corrector the filter's error, not the sensor's. Drift over a few metres of travel is small even
then, so a map built from only the scans of one short stretch (at the SLAM path's poses) is
consistent with itself, and its expected ranges are as good as the path is locally.

``windows`` cuts the processed scans into consecutive stretches of ``travel`` metres of the SLAM
path; ``local_map`` integrates one stretch's scans with GMapping's counting rule (a cell's
occupancy is its hits over its visits: a beam visits every cell it crosses, origin included,
and its end cell once more, as a hit, when the reading is shorter than ``max_urange``), on a
grid cropped to the stretch and aligned with the SLAM map's lattice. ``SubmapConfig`` says how
wide the stretches are and how fast later iterations widen them, as the corrector improves the
map (``travel_for``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ConfigError, ShapeError
from slam_ann.grid.spec import GridSpec, OccupancyMap


@dataclass(frozen=True)
class SubmapConfig:
    """Where pairs are cast (lengths in m).

    ``travel``: the length of SLAM path per local map in the first iteration; 0 casts into the
    SLAM run's whole final map. ``growth``: each later iteration's stretches are this many
    times longer (1: fixed); a stretch as long as the whole path is the final map.
    ``min_scans``: a stretch with fewer processed scans joins the one before it (a wall needs
    ``pairs.min_scans`` scans to count, and a stub at the path's end has too few).
    """

    travel: float = 0.0
    growth: float = 2.0
    min_scans: int = 10

    def __post_init__(self) -> None:
        if not (math.isfinite(self.travel) and self.travel >= 0):
            raise ConfigError(
                f"submaps.travel must be >= 0 m (0: the whole map), got {self.travel}"
            )
        if not (math.isfinite(self.growth) and self.growth >= 1):
            raise ConfigError(f"submaps.growth must be >= 1, got {self.growth}")
        if self.min_scans < 1:
            raise ConfigError(f"submaps.min_scans must be >= 1, got {self.min_scans}")

    def travel_for(self, iteration: int) -> float:
        """The stretch length (m) of 1-based ``iteration``; 0 means the whole map."""
        if self.travel == 0:
            return 0.0
        return self.travel * self.growth ** (iteration - 1)


def path_length(poses: np.ndarray) -> np.ndarray:
    """``(F,)`` cumulative travelled distance (m) along ``poses (F, 3)``, 0 at the first."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ShapeError(f"need poses (F, 3), got {poses.shape}")
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    return np.concatenate([[0.0], np.cumsum(step)])


def windows(poses: np.ndarray, travel: float, min_scans: int) -> list[np.ndarray]:
    """Index arrays into ``poses (F, 3)``, consecutive stretches of ``travel`` m of path each
    (``travel <= 0`` or a path no longer than ``travel``: one window of every index). A stretch
    with fewer than ``min_scans`` indices joins the previous one."""
    F = np.asarray(poses).shape[0]
    s = path_length(poses)
    if travel <= 0 or s[-1] <= travel:
        return [np.arange(F)]
    which = np.floor(s / travel).astype(np.int64)
    out: list[np.ndarray] = []
    for k in np.unique(which):
        idx = np.flatnonzero(which == k)
        if out and idx.size < min_scans:
            out[-1] = np.concatenate([out[-1], idx])
        else:
            out.append(idx)
    # A short first stretch has no stretch before it to join: it joins the next one.
    if len(out) > 1 and out[0].size < min_scans:
        out[1] = np.concatenate([out[0], out[1]])
        out.pop(0)
    return out


def crop(grid: GridSpec, points: np.ndarray, margin: float) -> GridSpec:
    """The smallest grid on ``grid``'s lattice (same origin offset and resolution) that covers
    ``points (M, 2)`` grown by ``margin`` m."""
    res = grid.resolution
    lo = np.min(points, axis=0) - margin
    hi = np.max(points, axis=0) + margin
    ix0, iy0 = grid.world_to_cell(lo[0], lo[1])
    ix1, iy1 = grid.world_to_cell(hi[0], hi[1])
    return GridSpec(
        grid.origin_x + int(ix0) * res,
        grid.origin_y + int(iy0) * res,
        res,
        int(ix1 - ix0) + 1,
        int(iy1 - iy0) + 1,
    )


def local_map(
    grid: GridSpec,
    origins: np.ndarray,
    ranges: np.ndarray,
    directions: np.ndarray,
    max_urange: float,
) -> OccupancyMap:
    """The occupancy of the beams ``origins (M, 2)`` (laser position at each beam's time),
    ``ranges (M,)`` (m, valid readings only) and ``directions (M,)`` (world rad), counted on
    a crop of ``grid`` that holds them: hits over visits, NaN where no beam came.

    Free samples follow the map update (``slam_ann.rbpf.scan.prepare_scan``): ``ceil(length /
    resolution)`` points per beam from its origin, the end excluded, the length clipped at
    ``max_urange``; the end cell is a hit (and a visit) only for readings below it."""
    origins = np.asarray(origins, dtype=np.float64)
    ranges = np.asarray(ranges, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    M = ranges.shape[0]
    if origins.shape != (M, 2) or directions.shape != (M,):
        raise ShapeError(
            f"need origins (M, 2), ranges (M,), directions (M,); got {origins.shape}, "
            f"{ranges.shape}, {directions.shape}"
        )
    reach = np.minimum(ranges, max_urange)
    u = np.stack([np.cos(directions), np.sin(directions)], axis=1)
    ends = origins + reach[:, None] * u
    local = crop(grid, np.concatenate([origins, ends]) if M else grid_centre(grid), grid.resolution)
    n = np.ceil(reach / grid.resolution).astype(np.int64)
    beam = np.repeat(np.arange(M), n)
    j = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    t = j / np.maximum(n[beam], 1)
    free = origins[beam] + t[:, None] * (ends[beam] - origins[beam])
    hit = ends[ranges < max_urange]
    H, W = local.shape
    visits = np.zeros(H * W, dtype=np.int64)
    hits = np.zeros(H * W, dtype=np.int64)
    for pts, targets in ((free, (visits,)), (hit, (visits, hits))):
        ix, iy = local.world_to_cell(pts[:, 0], pts[:, 1])
        ok = local.in_bounds(ix, iy)
        flat = iy[ok] * W + ix[ok]
        for target in targets:
            target += np.bincount(flat, minlength=H * W)
    with np.errstate(invalid="ignore", divide="ignore"):
        occ = np.where(visits > 0, hits / visits, np.nan)
    return OccupancyMap(occ.reshape(H, W).astype(np.float32), local)


def grid_centre(grid: GridSpec) -> np.ndarray:
    """``(1, 2)`` the centre of ``grid`` (m): a crop's anchor when there are no beams."""
    x0, x1, y0, y1 = grid.extent
    return np.array([[(x0 + x1) / 2, (y0 + y1) / 2]])
