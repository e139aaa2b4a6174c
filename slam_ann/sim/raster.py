"""Ground truth on a grid: a world's obstacles rasterised, flood-filled free space, map resampling.

The rules are those of the shipped ``turtlebot3_*.pgm`` maps: a cell is occupied when any
positive-area part of it lies inside an obstacle (supercover), free when a 4-connected flood fill
over non-occupied cells reaches it from a spawn point, unknown otherwise. ``occupancy_segments``
goes the other way: a map's occupied cells as boundary segments, so one ray caster serves both.
"""

from __future__ import annotations

import math

import numpy as np

from slam_ann.grid.spec import GridSpec, OccupancyMap

# Geometric tolerance (m): an edge within this of a cell's side only touches that cell.
EDGE_EPS = 1e-7
# Lattice tolerance (cells): a bound within this of a lattice line snaps onto it.
LATTICE_EPS = 1e-6


def supercover(polygons, circles: np.ndarray, grid: GridSpec) -> np.ndarray:
    """``(H, W)`` bool: cells a positive-area part of which lies inside a polygon or circle.

    A cell qualifies when a polygon edge crosses its open interior or its centre is inside a
    polygon (between them these cover every positive-area overlap), or when a circle comes
    closer than its radius to the cell.
    """
    H, W = grid.shape
    occ = np.zeros((H, W), dtype=bool)
    for poly in polygons:
        _mark_edges(occ, np.concatenate([poly, np.roll(poly, -1, axis=0)], axis=1), grid)
        _mark_inside(occ, poly, grid)
    res = grid.resolution
    for cx, cy, r in np.asarray(circles).reshape(-1, 3):
        ix0, iy0 = grid.world_to_cell(cx - r, cy - r)
        ix1, iy1 = grid.world_to_cell(cx + r, cy + r)
        ix0, ix1 = max(int(ix0), 0), min(int(ix1), W - 1)
        iy0, iy1 = max(int(iy0), 0), min(int(iy1), H - 1)
        if ix0 > ix1 or iy0 > iy1:
            continue
        xs0 = grid.origin_x + np.arange(ix0, ix1 + 1) * res
        ys0 = grid.origin_y + np.arange(iy0, iy1 + 1) * res
        # Distance from the centre to each closed cell rectangle.
        gx = np.maximum(np.maximum(xs0 - cx, cx - (xs0 + res)), 0.0)
        gy = np.maximum(np.maximum(ys0 - cy, cy - (ys0 + res)), 0.0)
        near = gx[None, :] ** 2 + gy[:, None] ** 2 < (r - EDGE_EPS) ** 2
        occ[iy0 : iy1 + 1, ix0 : ix1 + 1] |= near
    return occ


def _mark_edges(occ: np.ndarray, edges: np.ndarray, grid: GridSpec) -> None:
    """Mark cells whose open interior an edge ``(x1, y1, x2, y2)`` crosses."""
    H, W = occ.shape
    res, ox, oy = grid.resolution, grid.origin_x, grid.origin_y
    diff = np.zeros((H + 1, W), dtype=np.int32)
    for x1, y1, x2, y2 in edges:
        dx = x2 - x1
        lo_x, hi_x = min(x1, x2), max(x1, x2)
        c0 = max(int(math.floor((lo_x - ox) / res)) - 1, 0)
        c1 = min(int(math.floor((hi_x - ox) / res)) + 1, W - 1)
        if c0 > c1:
            continue
        cols = np.arange(c0, c1 + 1)
        cx0 = ox + cols * res + EDGE_EPS
        cx1 = ox + (cols + 1) * res - EDGE_EPS
        if abs(dx) <= EDGE_EPS:
            keep = (cx0 < x1) & (x1 < cx1)
            ylo = np.full(len(cols), min(y1, y2))
            yhi = np.full(len(cols), max(y1, y2))
        else:
            ta, tb = (cx0 - x1) / dx, (cx1 - x1) / dx
            t0 = np.maximum(np.minimum(ta, tb), 0.0)
            t1 = np.minimum(np.maximum(ta, tb), 1.0)
            keep = t0 < t1
            ya, yb = y1 + t0 * (y2 - y1), y1 + t1 * (y2 - y1)
            ylo, yhi = np.minimum(ya, yb), np.maximum(ya, yb)
        if not keep.any():
            continue
        cols, ylo, yhi = cols[keep], ylo[keep], yhi[keep]
        # Rows whose open interval (cy0, cy1) meets [ylo, yhi], both shrunk by EDGE_EPS.
        r0 = np.floor((ylo + EDGE_EPS - oy) / res).astype(np.int64)
        r1 = np.ceil((yhi - EDGE_EPS - oy) / res).astype(np.int64) - 1
        r0, r1 = np.maximum(r0, 0), np.minimum(r1, H - 1)
        ok = r0 <= r1
        np.add.at(diff, (r0[ok], cols[ok]), 1)
        np.add.at(diff, (r1[ok] + 1, cols[ok]), -1)
    occ |= np.cumsum(diff, axis=0)[:H] > 0


def _mark_inside(occ: np.ndarray, poly: np.ndarray, grid: GridSpec) -> None:
    """Mark cells whose centre lies strictly inside ``poly`` (scanline, even-odd)."""
    H, W = occ.shape
    res, ox, oy = grid.resolution, grid.origin_x, grid.origin_y
    r0 = max(int(math.floor((poly[:, 1].min() - oy) / res)), 0)
    r1 = min(int(math.ceil((poly[:, 1].max() - oy) / res)), H - 1)
    if r0 > r1:
        return
    rows = np.arange(r0, r1 + 1)
    yc = oy + (rows + 0.5) * res
    a, b = poly, np.roll(poly, -1, axis=0)
    # Half-open rule: an edge counts for centre rows in [min y, max y), so vertices count once.
    crosses = (a[None, :, 1] > yc[:, None]) != (b[None, :, 1] > yc[:, None])  # (rows, E)
    ri, ei = np.nonzero(crosses)
    if not len(ri):
        return
    ya, yb = a[ei, 1], b[ei, 1]
    x = a[ei, 0] + (yc[ri] - ya) * (b[ei, 0] - a[ei, 0]) / (yb - ya)
    col = np.clip(np.ceil((x - ox) / res - 0.5), 0, W).astype(np.int64)  # first centre >= x
    toggles = np.zeros((len(rows), W + 1), dtype=np.int32)
    np.add.at(toggles, (ri, col), 1)
    inside = (np.cumsum(toggles, axis=1)[:, :W] % 2) == 1
    occ[r0 : r1 + 1] |= inside


def flood_fill(passable: np.ndarray, grid: GridSpec, seeds: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: cells 4-connected to a seed point ``(Q, 2)`` through ``passable`` cells."""
    H, W = passable.shape
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    ix, iy = grid.world_to_cell(seeds[:, 0], seeds[:, 1])
    ok = grid.in_bounds(ix, iy)
    flat_pass = passable.reshape(-1)
    start = (iy[ok] * W + ix[ok]).astype(np.int64)
    start = np.unique(start[flat_pass[start]])
    seen = np.zeros(H * W, dtype=bool)
    seen[start] = True
    frontier = start
    while frontier.size:
        col = frontier % W
        nb = np.concatenate(
            [
                frontier[col > 0] - 1,
                frontier[col < W - 1] + 1,
                frontier[frontier >= W] - W,
                frontier[frontier < (H - 1) * W] + W,
            ]
        )
        nb = nb[flat_pass[nb] & ~seen[nb]]
        nb = np.unique(nb)
        seen[nb] = True
        frontier = nb
    return seen.reshape(H, W)


def resample_map(src: OccupancyMap, grid: GridSpec) -> OccupancyMap:
    """A map on another grid: occupied where any occupied source cell overlaps a cell (positive
    area), else free where a free one does, else unknown."""
    sg = src.grid
    same = (
        abs(sg.resolution - grid.resolution) < 1e-12
        and abs(sg.origin_x - grid.origin_x) < 1e-9
        and abs(sg.origin_y - grid.origin_y) < 1e-9
        and sg.shape == grid.shape
    )
    vals = src.occupancy
    if same:
        return OccupancyMap(vals.copy(), grid)
    occ = np.nan_to_num(vals, nan=-1.0)
    occupied = (occ > 0.5).astype(np.int64)
    free = ((occ >= 0) & (occ <= 0.5)).astype(np.int64)

    def ranges(o_src, o_dst, n_dst, n_src):
        lo = o_dst + np.arange(n_dst) * grid.resolution
        hi = lo + grid.resolution
        a = np.floor((lo - o_src) / sg.resolution + LATTICE_EPS).astype(np.int64)
        b = np.ceil((hi - o_src) / sg.resolution - LATTICE_EPS).astype(np.int64)
        return np.clip(a, 0, n_src), np.clip(b, 0, n_src)

    xa, xb = ranges(sg.origin_x, grid.origin_x, grid.width, sg.width)
    ya, yb = ranges(sg.origin_y, grid.origin_y, grid.height, sg.height)

    def any_in(mask):
        s = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
        s[1:, 1:] = mask.cumsum(0).cumsum(1)
        total = s[yb][:, xb] - s[ya][:, xb] - s[yb][:, xa] + s[ya][:, xa]
        return total > 0

    values = np.full(grid.shape, np.nan, dtype=np.float32)
    values[any_in(free)] = 0.0
    values[any_in(occupied)] = 1.0
    return OccupancyMap(values, grid)


def occupancy_segments(occ_map: OccupancyMap) -> np.ndarray:
    """``(S, 4)`` boundary segments between occupied and non-occupied cells (and the grid's
    border), merged into maximal straight runs and oriented with the occupied side on the left."""
    g = occ_map.grid
    occ = np.nan_to_num(occ_map.occupancy, nan=0.0) > 0.5
    H, W = occ.shape
    pad = np.zeros((H + 2, W + 2), dtype=bool)
    pad[1:-1, 1:-1] = occ
    res, ox, oy = g.resolution, g.origin_x, g.origin_y
    segs = []
    # Horizontal edges on line y = oy + j * res (j = 0..H), between rows j-1 (below) and j.
    above, below = pad[1:, 1:-1], pad[:-1, 1:-1]  # (H + 1, W)
    for j, i0, i1 in _runs(above & ~below):  # occupied above: run eastwards
        y = oy + j * res
        segs.append((ox + i0 * res, y, ox + i1 * res, y))
    for j, i0, i1 in _runs(below & ~above):  # occupied below: run westwards
        y = oy + j * res
        segs.append((ox + i1 * res, y, ox + i0 * res, y))
    # Vertical edges on line x = ox + i * res (i = 0..W), between columns i-1 (left) and i.
    right, left = pad[1:-1, 1:].T, pad[1:-1, :-1].T  # (W + 1, H)
    for i, j0, j1 in _runs(right & ~left):  # occupied to the east: run southwards
        x = ox + i * res
        segs.append((x, oy + j1 * res, x, oy + j0 * res))
    for i, j0, j1 in _runs(left & ~right):  # occupied to the west: run northwards
        x = ox + i * res
        segs.append((x, oy + j0 * res, x, oy + j1 * res))
    return np.asarray(segs, dtype=np.float64).reshape(-1, 4)


def _runs(mask: np.ndarray):
    """``(line, start, stop)`` of every run of True along each row of ``mask``."""
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    rs, cs = np.nonzero(d == 1)
    re, ce = np.nonzero(d == -1)
    return zip(rs.tolist(), cs.tolist(), ce.tolist(), strict=True)
