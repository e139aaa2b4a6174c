"""Batched occupancy update (GMapping's ``registerScan``, Grisetti et al. 2007 eq. 8) with mean hit
points and the match field kept in step, as tensor programs (the reference and the GPU path; the
CPU's hand-fused twin is ``slam_ann/rbpf/native/kernels.c``).

All particles of all trials share one pool of copy-on-write tiles (``slam_ann.grid.pool.TileMaps``;
``P = K * N`` maps, cells addressed by logical index ``map * MW + flat_index``; word layout in
``slam_ann.grid.cells``). A scan is given as pose-independent robot-frame
sample points (``slam_ann.rbpf.scan.PreparedScan``); each particle's pose maps them to cells.

Counting rule (STYLE: a cell changes at most once per scan per particle): every cell crossed by
any beam of the scan, or holding an endpoint, gains one visit; every endpoint cell of a beam shorter
than ``max_urange`` gains one hit, and an occupied cell moves its mean hit point toward the mean of
this scan's hits in it (weight 1 / hits). Reads happen before writes and duplicate indices write
identical values, so the result is deterministic on any device.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from slam_ann.grid.cells import (
    MAX_HITS,
    MAX_VISITS,
    SUBCELL,
    TILE,
    TILE_CELLS,
    TILE_SHIFT,
    FieldTable,
    flat_index,
    is_occupied,
    pack,
    quantize,
    tiles_for,
    unpack,
)
from slam_ann.grid.frame import grid_transform, to_cells
from slam_ann.grid.pool import CELL_BITS, TileMaps


@dataclass(frozen=True)
class MapGeometry:
    """Cell grid ``width x height`` stored as ``tiles_x x tiles_y`` tiles of 32x32 cells."""

    width: int
    height: int

    @property
    def tiles_x(self) -> int:
        """TW."""
        return tiles_for(self.width, self.height)[0]

    @property
    def tiles_y(self) -> int:
        """TH."""
        return tiles_for(self.width, self.height)[1]

    @property
    def tiles(self) -> int:
        """Tiles per map."""
        return self.tiles_x * self.tiles_y

    @property
    def map_words(self) -> int:
        """Words per map (MW)."""
        return self.tiles * TILE_CELLS


def cell_coords(
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    geom: MapGeometry,
    border: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-frame ``points (L, 2)`` seen from each of ``poses (P, 3)``: ``uv (P, L, 2)`` float32
    continuous cell coordinates and ``cell (P, L, 2)`` float32 their cells, clamped to keep
    ``border`` cells free on each side (memory safety only: the filter grows the map first)."""
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    cx = uv[..., 0].floor().clamp(border, geom.width - 1 - border)
    cy = uv[..., 1].floor().clamp(border, geom.height - 1 - border)
    return uv, torch.stack([cx, cy], dim=-1)


def word_indices(cell: torch.Tensor, geom: MapGeometry, first_map: int = 0) -> torch.Tensor:
    """Flat word indices ``(P, L)`` int64 of ``cell (P, L, 2)`` in maps ``first_map + p``."""
    ix, iy = cell[..., 0].to(torch.int64), cell[..., 1].to(torch.int64)
    maps = torch.arange(cell.shape[0], device=cell.device, dtype=torch.int64) + first_map
    return maps[:, None] * geom.map_words + flat_index(ix, iy, geom.tiles_x)


def index_to_cell(idx: torch.Tensor, geom: MapGeometry):
    """Inverse of ``word_indices``: flat indices -> ``(map, ix, iy)`` int64 tensors."""
    m = idx // geom.map_words
    local = idx % geom.map_words
    tile, inner = local >> (2 * TILE_SHIFT), local & (TILE_CELLS - 1)
    ix = (tile % geom.tiles_x) * TILE + (inner & (TILE - 1))
    iy = (tile // geom.tiles_x) * TILE + (inner >> TILE_SHIFT)
    return m, ix, iy


def integrate_scan(
    maps: TileMaps,
    poses: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    free_points: torch.Tensor,
    hit_points: torch.Tensor,
    table: FieldTable,
    fullness: float,
    border: int,
    first_map: int = 0,
) -> None:
    """Integrate one scan into maps ``first_map .. first_map + P - 1`` of ``maps`` (in place).

    ``poses: (P, 3)`` float64 world poses; ``free_points (F, 2)`` and ``hit_points (E, 2)``
    float32 robot-frame points (samples along the beams, endpoints of beams shorter than
    ``max_urange``). Every tile a map writes is first made its own (copy on write).
    """
    geom = MapGeometry(maps.grid.width, maps.grid.height)
    _, fcell = cell_coords(poses, free_points, origin, resolution, geom, border)
    huv, hcell = cell_coords(poses, hit_points, origin, resolution, geom, border)
    free_idx = word_indices(fcell, geom, first_map).reshape(-1)
    hit_idx = word_indices(hcell, geom, first_map).reshape(-1)
    all_idx = torch.cat([free_idx, hit_idx])
    maps.make_private(torch.unique(all_idx >> CELL_BITS))
    flat = maps.tiles.view(-1)
    all_phys = maps.physical(all_idx)

    # Visit pass.
    v, h, has, tx, ty = unpack(flat[all_phys])
    occ0 = is_occupied(v, h, fullness)
    v1 = v + 1
    sat = v1 > MAX_VISITS
    v1 = torch.where(sat, v1 >> 1, v1)
    h1 = torch.where(sat, h >> 1, h)
    flat[all_phys] = pack(v1, h1, has, tx, ty)

    # Hit pass: one hit per endpoint cell, this scan's mean sub-cell hit position per cell.
    dirty = [all_idx[occ0 & ~is_occupied(v1, h1, fullness)]]
    if hit_idx.numel():
        q = quantize(huv - hcell).reshape(-1, 2).clamp(-SUBCELL // 2, SUBCELL // 2)
        cells, inv = torch.unique(hit_idx, return_inverse=True)
        U = cells.shape[0]
        count = torch.zeros(U, dtype=torch.int32, device=flat.device)
        count.scatter_add_(0, inv, torch.ones_like(inv, dtype=torch.int32))
        sums = torch.zeros(U, 2, dtype=torch.int32, device=flat.device)
        sums.index_add_(0, inv, q)
        mean = torch.div(sums, count[:, None], rounding_mode="trunc")
        before = torch.zeros(U, dtype=torch.bool, device=flat.device)
        before.scatter_(0, inv, occ0[free_idx.shape[0] :])
        phys = maps.physical(cells)
        v, h, has, tx, ty = unpack(flat[phys])
        hh = h + 1
        sat = hh > MAX_HITS
        hh = torch.where(sat, (hh + 1) >> 1, hh)
        vv = torch.where(sat, (v + 1) >> 1, v)
        occ = is_occupied(vv, hh, fullness)
        ntx = torch.where(
            before, tx + torch.div(mean[:, 0] - tx, hh, rounding_mode="trunc"), mean[:, 0]
        )
        nty = torch.where(
            before, ty + torch.div(mean[:, 1] - ty, hh, rounding_mode="trunc"), mean[:, 1]
        )
        flat[phys] = pack(vv, hh, has | occ, torch.where(occ, ntx, tx), torch.where(occ, nty, ty))
        moved = occ & (~before | (ntx != tx) | (nty != ty))
        dirty.append(cells[moved | (~occ & before)])
    dirty_idx = torch.cat(dirty)
    if dirty_idx.numel():
        recompute_targets(maps, geom, dirty_idx, table, fullness)


def recompute_targets(
    maps: TileMaps,
    geom: MapGeometry,
    changed: torch.Tensor,
    table: FieldTable,
    fullness: float,
) -> None:
    """Every non-occupied cell in the window of a ``changed (D,)`` cell (logical indices) takes as
    its target the mean hit point, nearest to its centre, of an occupied cell in its own window
    (none if there is none). Occupied cells keep their own mean."""
    offs = table.offsets.to(changed.device)
    m, ix, iy = index_to_cell(changed, geom)
    cx = (ix[:, None] + offs[None, :, 0]).reshape(-1)
    cy = (iy[:, None] + offs[None, :, 1]).reshape(-1)
    mm = m[:, None].expand(-1, offs.shape[0]).reshape(-1)
    cells = torch.unique(mm * geom.map_words + flat_index(cx, cy, geom.tiles_x))
    v, h, *_ = unpack(maps.read(cells))
    free = ~is_occupied(v, h, fullness)
    cells = cells[free]
    if not cells.numel():
        return
    m, cx, cy = index_to_cell(cells, geom)
    nx = cx[:, None] + offs[None, :, 0]
    ny = cy[:, None] + offs[None, :, 1]
    nq = m[:, None] * geom.map_words + flat_index(nx, ny, geom.tiles_x)
    qv, qh, _, qtx, qty = unpack(maps.read(nq))
    occupied = is_occupied(qv, qh, fullness)
    vx = offs[None, :, 0].to(torch.int32) * SUBCELL + qtx
    vy = offs[None, :, 1].to(torch.int32) * SUBCELL + qty
    d2 = torch.where(occupied, vx * vx + vy * vy, torch.full_like(vx, 1 << 30))
    pick = d2.argmin(dim=1, keepdim=True)
    found = occupied.any(dim=1)
    # Reads above see the maps before any of these writes (targets depend on occupancy only).
    maps.make_private(torch.unique(cells >> CELL_BITS))
    flat = maps.tiles.view(-1)
    phys = maps.physical(cells)
    v, h, *_ = unpack(flat[phys])
    zero = torch.zeros_like(v)
    flat[phys] = pack(
        v,
        h,
        found,
        torch.where(found, vx.gather(1, pick)[:, 0], zero),
        torch.where(found, vy.gather(1, pick)[:, 0], zero),
    )


def rebuild_targets(dense_words: torch.Tensor, table: FieldTable, fullness: float) -> torch.Tensor:
    """Reference: the targets of one dense ``(H, W)`` map recomputed from scratch (occupied cells
    keep theirs), as ``(has (H, W) bool, tx, ty (H, W) int32)``. For tests."""
    v, h, has, tx, ty = unpack(dense_words)
    occ = is_occupied(v, h, fullness)
    H, W = dense_words.shape
    best = torch.full((H, W), 1 << 30, dtype=torch.int32, device=dense_words.device)
    bx = torch.zeros_like(best)
    by = torch.zeros_like(best)

    def shifted(t, dx, dy, fill):
        out = torch.full_like(t, fill)
        ys, yd = slice(max(dy, 0), H + min(dy, 0)), slice(max(-dy, 0), H + min(-dy, 0))
        xs, xd = slice(max(dx, 0), W + min(dx, 0)), slice(max(-dx, 0), W + min(-dx, 0))
        out[yd, xd] = t[ys, xs]
        return out

    for dx, dy in table.offsets.tolist():
        o = shifted(occ, dx, dy, False)
        cvx = dx * SUBCELL + shifted(tx, dx, dy, 0)
        cvy = dy * SUBCELL + shifted(ty, dx, dy, 0)
        d2 = torch.where(o, cvx * cvx + cvy * cvy, torch.full_like(cvx, 1 << 30))
        better = d2 < best
        best = torch.where(better, d2, best)
        bx = torch.where(better, cvx, bx)
        by = torch.where(better, cvy, by)
    found = best < (1 << 30)
    return (torch.where(occ, has, found), torch.where(occ, tx, bx), torch.where(occ, ty, by))
