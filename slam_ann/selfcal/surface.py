"""Where a wall lies inside its cells: beam-endpoint moments per cell, and local line fits.

A 5 cm occupied cell says only that a wall crosses it; the beam endpoints that fell in it say
where. Per cell we keep the endpoint count, the number of distinct scans that put an endpoint
there, and the first and second moments ``[n, Σx, Σy, Σx², Σxy, Σy²]`` (coordinates relative to
the grid origin, m). Pooled over a ``(2w+1)^2`` window of occupied cells they give the local wall
as a total-least-squares line (Pearson 1901): the mean endpoint, and the normal = the
eigenvector of the smallest eigenvalue of the endpoints' covariance. The square roots of the two
eigenvalues (spread along and across the line) tell a straight wall from a corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ShapeError
from slam_ann.grid.spec import GridSpec

#: Moment channels of ``SurfaceStats.moments``.
N, SX, SY, SXX, SXY, SYY = range(6)


@dataclass(frozen=True, eq=False)
class SurfaceStats:
    """Endpoint statistics on a grid: ``hits (H, W)`` int64 endpoints per cell, ``scans (H, W)``
    int64 distinct scans with an endpoint in the cell, ``moments (H, W, 6)`` float64
    ``[n, Σx, Σy, Σx², Σxy, Σy²]`` of the endpoints (m, relative to the grid origin)."""

    grid: GridSpec
    hits: np.ndarray
    scans: np.ndarray
    moments: np.ndarray


def point_moments(points: np.ndarray) -> np.ndarray:
    """``(R, 6)`` moments ``[1, x, y, x², xy, y²]`` of ``points (R, 2)`` (m)."""
    x, y = points[:, 0], points[:, 1]
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)


def endpoint_moments(grid: GridSpec, ends: np.ndarray, scan_ids: np.ndarray) -> SurfaceStats:
    """Accumulate the endpoints ``ends (R, 2)`` (m, world frame) of scans ``scan_ids (R,)`` on
    ``grid``; endpoints outside it are ignored."""
    ends = np.asarray(ends, dtype=np.float64)
    scan_ids = np.asarray(scan_ids, dtype=np.int64)
    if ends.ndim != 2 or ends.shape[1] != 2 or scan_ids.shape != ends.shape[:1]:
        raise ShapeError(f"need ends (R, 2) and scan_ids (R,), got {ends.shape}, {scan_ids.shape}")
    ix, iy = grid.world_to_cell(ends[:, 0], ends[:, 1])
    ok = grid.in_bounds(ix, iy)
    flat = iy[ok] * grid.width + ix[ok]
    ncell = grid.width * grid.height
    local = ends[ok] - np.array([grid.origin_x, grid.origin_y])
    m = point_moments(local)
    moments = np.stack(
        [np.bincount(flat, weights=m[:, k], minlength=ncell) for k in range(6)], axis=1
    )
    hits = np.bincount(flat, minlength=ncell)
    # Distinct (cell, scan) pairs: a cell one scan hits with three beams was seen once.
    pairs = np.unique(flat * (int(scan_ids.max(initial=0)) + 1) + scan_ids[ok])
    scans = np.bincount(pairs // (int(scan_ids.max(initial=0)) + 1), minlength=ncell)
    H, W = grid.shape
    return SurfaceStats(grid, hits.reshape(H, W), scans.reshape(H, W), moments.reshape(H, W, 6))


def pool_window(values: np.ndarray, mask: np.ndarray, radius: int) -> np.ndarray:
    """Sum of ``values (H, W, C)`` over the ``(2r+1)^2`` window around each cell, counting only
    cells where ``mask (H, W)`` holds. Returns ``(H, W, C)``."""
    v = np.where(mask[..., None], values, 0.0)
    H, W = mask.shape
    r = int(radius)
    pad = np.pad(v, ((r, r), (r, r), (0, 0)))
    out = np.zeros_like(v)
    for dy in range(2 * r + 1):
        for dx in range(2 * r + 1):
            out += pad[dy : dy + H, dx : dx + W]
    return out


@dataclass(frozen=True, eq=False)
class LineFit:
    """Local lines of ``R`` moment sums: ``point (R, 2)`` the mean endpoint (m, the moments'
    frame), ``normal (R, 2)`` unit normal, ``spread (R, 2)`` std of the endpoints along and across
    the line (m), ``n (R,)`` endpoints. Rows with ``n < 2`` are NaN."""

    point: np.ndarray
    normal: np.ndarray
    spread: np.ndarray
    n: np.ndarray


def fit_lines(moments: np.ndarray) -> LineFit:
    """Total-least-squares lines of ``moments (R, 6)`` (``[n, Σx, Σy, Σx², Σxy, Σy²]``)."""
    m = np.asarray(moments, dtype=np.float64)
    n = m[:, N]
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(n >= 2, 1.0 / n, np.nan)
        mx, my = m[:, SX] * inv, m[:, SY] * inv
        a = m[:, SXX] * inv - mx * mx
        b = m[:, SXY] * inv - mx * my
        c = m[:, SYY] * inv - my * my
        # 2x2 symmetric eigenproblem in closed form; the major axis is at 0.5 atan2(2b, a - c).
        half = 0.5 * (a - c)
        root = np.sqrt(half * half + b * b)
        major = np.maximum(0.5 * (a + c) + root, 0.0)
        minor = np.maximum(0.5 * (a + c) - root, 0.0)
        theta = 0.5 * np.arctan2(2.0 * b, a - c)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    return LineFit(
        np.stack([mx, my], axis=1),
        normal,
        np.stack([np.sqrt(major), np.sqrt(minor)], axis=1),
        n,
    )
