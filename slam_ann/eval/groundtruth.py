"""Ground-truth maps to score against.

* ``observed_ground_truth``: a simulator world restricted to what the run's laser could see. The
  world's raster (``World.rasterise``) marks whole solids occupied and every reachable cell free,
  but no SLAM map can know a wall's interior or a room the robot never looked into, so scoring
  against the raster measures coverage, not mapping error. Here noise-free beams are cast from the
  true pose at each beam's time (a spinning head included); every cell they cross or end in is
  known and takes the raster's value there. This is the paper's "map from a run with known poses",
  with a perfect sensor.
* ``map_from_poses``: a GMapping-rule map of any log integrated at given poses (e.g. the
  ground-truth poses of a long multi-loop run), for real data without a world.
"""

from __future__ import annotations

import numpy as np
import torch

from slam_ann.errors import DataError
from slam_ann.geometry import compose, interpolate_poses
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.log import ScanLog

# Scans cast and rasterised per batch (bounds the (scans x beams x samples) temporaries).
SCANS_PER_BATCH = 64


def beam_poses(log: ScanLog, poses: np.ndarray | None = None) -> np.ndarray:
    """``(T, B, 3)`` laser pose at every beam's time: the base pose interpolated at
    ``stamps[t] + b * time_increment`` (``poses (T, 3)`` at the stamps, default the log's ground
    truth), composed with the laser mount."""
    base = log.gt_poses if poses is None else np.asarray(poses, dtype=np.float64)
    if base is None:
        raise DataError(
            f"{log.source}: the log has no ground-truth poses (give poses=<trajectory.tum>, or "
            "a log recorded with /ground_truth)"
        )
    times = log.stamps[:, None] + log.beam_times()[None, :]
    at = interpolate_poses(log.stamps, base, times.reshape(-1)).reshape(*times.shape, 3)
    mount = np.asarray(log.laser.mount, dtype=np.float64)
    return compose(at, mount[None, None, :])


def _mark_rays(
    visited: np.ndarray,
    hit: np.ndarray,
    grid: GridSpec,
    origins: np.ndarray,
    ends: np.ndarray,
    is_hit: np.ndarray,
) -> None:
    # Sample every ray at one point per cell length (origin included, end excluded), as the map
    # update does, and mark the end cell of rays that hit something.
    length = np.hypot(*(ends - origins).T)
    n = np.ceil(length / grid.resolution).astype(np.int64)
    ray = np.repeat(np.arange(len(n)), n)
    j = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    t = j / np.maximum(n[ray], 1)
    pts = origins[ray] + t[:, None] * (ends[ray] - origins[ray])
    for p, target in ((pts, visited), (ends[is_hit], hit)):
        ix, iy = grid.world_to_cell(p[:, 0], p[:, 1])
        ok = grid.in_bounds(ix, iy)
        target[iy[ok], ix[ok]] = True


def observed_ground_truth(
    world, log: ScanLog, resolution: float = 0.05, margin: float = 0.5
) -> OccupancyMap:
    """The world's raster where the run's noise-free laser saw it, unknown (NaN) elsewhere.

    ``world``: a ``slam_ann.sim.world.World``; ``log`` must carry ground-truth poses.
    """
    from slam_ann.sim.raycast import cast_scans

    raster = world.rasterise(resolution, margin)
    grid = raster.grid
    visited = np.zeros(grid.shape, dtype=bool)
    hit = np.zeros(grid.shape, dtype=bool)
    lo, hi = log.laser.range_min, log.laser.range_max
    segments = torch.as_tensor(world.segments, dtype=torch.float64)
    circles = None
    if getattr(world, "circles", None) is not None and len(world.circles):
        circles = torch.as_tensor(world.circles, dtype=torch.float64)
    for t0 in range(0, log.num_scans, SCANS_PER_BATCH):
        sub = log.select(slice(t0, t0 + SCANS_PER_BATCH))
        lp = beam_poses(sub)  # (T, B, 3)
        ang = lp[..., 2] + sub.angles[None, :]
        dist = cast_scans(
            torch.as_tensor(lp[..., :2]), torch.as_tensor(ang), segments, hi, circles
        ).numpy()
        ok = np.isfinite(dist) & (dist >= lo)
        # A beam that hits nothing within range still clears space up to range_max.
        reach = np.where(np.isfinite(dist), dist, hi)
        keep = ok | ~np.isfinite(dist)
        o = lp[..., :2][keep]
        e = o + reach[keep][:, None] * np.stack([np.cos(ang[keep]), np.sin(ang[keep])], 1)
        _mark_rays(visited, hit, grid, o, e, ok[keep])
    known = (visited | hit) & ~np.isnan(raster.occupancy)
    occ = np.where(known, raster.occupancy, np.nan).astype(np.float32)
    return OccupancyMap(occ, grid)


def map_from_poses(
    log: ScanLog, poses: np.ndarray, cfg, grid: GridSpec | None = None, backend: str = "auto"
) -> OccupancyMap:
    """Integrate every scan of ``log`` at ``poses (T, 3)`` (base poses at the stamps) with the
    RBPF's map update (one particle, no matching) and return the slam_gmapping trinary map.
    ``cfg``: a ``GMappingConfig`` (cell size, ranges, occupancy threshold)."""
    from dataclasses import replace

    from slam_ann.rbpf.filter import RBPF
    from slam_ann.rbpf.result import gmapping_trinary

    fixed = replace(
        cfg,
        particles=1,
        srr=0.0,
        srt=0.0,
        str=0.0,
        stt=0.0,
        linear_update=0.0,
        angular_update=0.0,
        temporal_update=-1.0,
        minimum_score=float("inf"),
    )
    truth_log = replace(log, odom=np.asarray(poses, dtype=np.float64))
    rbpf = RBPF(fixed, log.laser, log.angles, grid=grid, backend=backend)
    result = rbpf.run(truth_log)
    return gmapping_trinary(result.maps[0], cfg.occ_thresh)
