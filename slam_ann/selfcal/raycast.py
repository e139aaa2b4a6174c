"""The first occupied cell along each ray through an occupancy grid, by exact cell traversal.

Amanatides & Woo (1987), "A fast voxel traversal algorithm for ray tracing": a ray ``o + t u``
(``|u| = 1``) visits the cells it crosses in order, stepping to whichever of the next x or y cell
boundary it reaches first (``t_max``), each step ``t_delta = res / |u_x|`` (or ``u_y``) apart.
Every ray advances one cell per loop iteration, all rays at once, so the loop runs at most about
``2 max_range / res`` times, whatever the number of rays. Unlike sampling a ray at one point per
cell length (the map update's rule), no corner cell is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ShapeError
from slam_ann.grid.spec import GridSpec

#: Ray outcomes (``GridRays.status``).
HIT = 0  # reached an occupied cell
UNKNOWN = 1  # entered a never-observed cell before any occupied one
OUTSIDE = 2  # left the grid before any occupied cell
NO_HIT = 3  # crossed only free cells up to max_range
STATUS_NAMES = {HIT: "hit", UNKNOWN: "unknown", OUTSIDE: "outside", NO_HIT: "no_hit"}


@dataclass(frozen=True, eq=False)
class GridRays:
    """What ``cast_grid`` found for ``R`` rays.

    ``status (R,)`` int8 (``HIT``, ``UNKNOWN``, ``OUTSIDE``, ``NO_HIT``); ``cell (R, 2)`` int64
    ``(ix, iy)`` of the cell the ray stopped in (the hit cell for ``HIT``; -1 where it left the
    grid); ``t_enter (R,)`` float64 m along the ray where it entered that cell (0 for the origin's
    cell); ``free_cells (R,)`` int64 known, unoccupied cells crossed before it (origin included).
    """

    status: np.ndarray
    cell: np.ndarray
    t_enter: np.ndarray
    free_cells: np.ndarray


def cast_grid(
    grid: GridSpec,
    occupied: np.ndarray,
    known: np.ndarray,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
) -> GridRays:
    """Traverse ``R`` rays from ``origins (R, 2)`` (m, world frame) along ``angles (R,)`` (rad)
    through the grid ``occupied (H, W)`` / ``known (H, W)`` (bool) until the first occupied cell,
    an unknown cell, the grid's edge or ``max_range`` (m). Returns a ``GridRays``."""
    occupied = np.asarray(occupied, dtype=bool)
    known = np.asarray(known, dtype=bool)
    o = np.asarray(origins, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    if occupied.shape != grid.shape or known.shape != grid.shape:
        raise ShapeError(
            f"occupied {occupied.shape} and known {known.shape} must match the grid {grid.shape}"
        )
    if o.ndim != 2 or o.shape[1] != 2 or a.shape != o.shape[:1]:
        raise ShapeError(f"need origins (R, 2) and angles (R,), got {o.shape} and {a.shape}")
    R = o.shape[0]
    res = grid.resolution
    ux, uy = np.cos(a), np.sin(a)
    # Continuous cell coordinates of the origins: cell (ix, iy) spans [ix, ix + 1) x [iy, iy + 1).
    gx = (o[:, 0] - grid.origin_x) / res
    gy = (o[:, 1] - grid.origin_y) / res
    ix = np.floor(gx).astype(np.int64)
    iy = np.floor(gy).astype(np.int64)
    sx = np.where(ux >= 0, 1, -1)
    sy = np.where(uy >= 0, 1, -1)
    with np.errstate(divide="ignore"):
        t_dx = np.where(ux != 0, res / np.abs(ux), np.inf)
        t_dy = np.where(uy != 0, res / np.abs(uy), np.inf)
    # Distance to the first x (y) boundary: the fraction of a cell to the boundary ahead.
    fx = np.where(sx > 0, ix + 1 - gx, gx - ix)
    fy = np.where(sy > 0, iy + 1 - gy, gy - iy)
    t_mx = np.where(np.isfinite(t_dx), fx * t_dx, np.inf)
    t_my = np.where(np.isfinite(t_dy), fy * t_dy, np.inf)

    status = np.full(R, NO_HIT, dtype=np.int8)
    t_enter = np.zeros(R)
    free = np.zeros(R, dtype=np.int64)
    active = np.arange(R)
    # Each iteration crosses one cell boundary; |dx| + |dy| cells <= 2 * range / res + 2 of them.
    for _ in range(int(np.ceil(2 * max_range / res)) + 3):
        if not active.size:
            break
        cx, cy = ix[active], iy[active]
        inside = grid.in_bounds(cx, cy)
        beyond = t_enter[active] > max_range
        state = np.full(active.size, -1, dtype=np.int8)
        state[beyond] = NO_HIT
        out = ~beyond & ~inside
        state[out] = OUTSIDE
        ok = ~beyond & inside
        occ = np.zeros(active.size, dtype=bool)
        kn = np.zeros(active.size, dtype=bool)
        occ[ok] = occupied[cy[ok], cx[ok]]
        kn[ok] = known[cy[ok], cx[ok]]
        state[ok & occ] = HIT
        state[ok & ~occ & ~kn] = UNKNOWN
        done = state >= 0
        status[active[done]] = state[done]
        free[active[~done]] += 1
        active = active[~done]
        # Step every remaining ray into its next cell.
        step_x = t_mx[active] < t_my[active]
        ax, ay = active[step_x], active[~step_x]
        t_enter[ax] = t_mx[ax]
        ix[ax] += sx[ax]
        t_mx[ax] += t_dx[ax]
        t_enter[ay] = t_my[ay]
        iy[ay] += sy[ay]
        t_my[ay] += t_dy[ay]
    status[active] = NO_HIT
    cell = np.stack([ix, iy], axis=1)
    cell[status == OUTSIDE] = -1
    return GridRays(status, cell, t_enter, free)
