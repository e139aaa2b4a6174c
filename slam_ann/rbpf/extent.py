"""Map extent: fixed by config, or (offline) from a pass over odometry and the beams it casts."""

from __future__ import annotations

import numpy as np

from slam_ann.geometry import compose
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import ScanLog
from slam_ann.rbpf.config import GMappingConfig

# Cells kept free of data on every side, so match-field windows (and the windows of their cells,
# 2 * kernel_size <= 6 away) never leave the grid.
BORDER_CELLS = 8


def extent_from_log(log: ScanLog, cfg: GMappingConfig, stride: int = 1) -> GridSpec:
    """The grid covering every beam endpoint cast from the odometry poses, plus ``map_margin``.

    ``stride`` subsamples scans for speed. Odometry drifts, so the margin (and growing the map
    when the filter's poses leave it) covers the difference to the corrected trajectory.
    """
    if cfg.fixed_extent is not None:
        return GridSpec.from_bounds(*cfg.fixed_extent, resolution=cfg.delta)
    sel = slice(None, None, max(1, stride))
    ranges = log.ranges[sel].astype(np.float64)
    odom = log.odom[sel]
    valid = (ranges > 0) & (ranges >= log.laser.range_min) & (ranges <= cfg.max_range)
    r = np.minimum(np.where(valid, ranges, 0.0), cfg.max_urange)
    lpose = compose(odom, np.asarray(log.laser.mount, dtype=np.float64)[None, :])
    th = lpose[:, 2:3] + log.angles[None, :]
    xs = np.concatenate([lpose[:, 0], (lpose[:, 0:1] + r * np.cos(th))[valid]])
    ys = np.concatenate([lpose[:, 1], (lpose[:, 1:2] + r * np.sin(th))[valid]])
    margin = cfg.map_margin + BORDER_CELLS * cfg.delta
    return GridSpec.from_bounds(xs.min(), ys.min(), xs.max(), ys.max(), cfg.delta, margin)


def extent_around(pose: np.ndarray, reach: float, cfg: GMappingConfig) -> GridSpec:
    """A starting grid for online use: a square of half-size ``reach + map_margin`` at ``pose``."""
    if cfg.fixed_extent is not None:
        return GridSpec.from_bounds(*cfg.fixed_extent, resolution=cfg.delta)
    half = reach + cfg.map_margin + BORDER_CELLS * cfg.delta
    x, y = float(pose[0]), float(pose[1])
    return GridSpec.from_bounds(x - half, y - half, x + half, y + half, cfg.delta)
