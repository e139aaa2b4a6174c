"""Beam-endpoint scoring against each particle's match field (GMapping's ``score`` and
``likelihoodAndScore``, Grisetti et al. 2007 eq. 6), all candidates of all particles at once.

For an endpoint ``p`` GMapping searches the ``(2k+1)^2`` window around ``p``'s cell for an
occupied cell and, with ``mu`` the offset from ``p`` to that cell's mean hit point, adds
``exp(-|mu|^2 / sigma)`` to the score and ``-|mu|^2 / lsigma`` to the log-likelihood
(``-0.5 / lsigma`` when the window holds none). Here the search is precomputed per cell (the
target point of ``slam_ann.grid.cells``: the occupied cell's mean hit point nearest to the cell's
centre); the per-beam values at the four cell centres around ``p`` are interpolated
bilinearly, so the score is continuous in the pose. By default (``match_target: centres``) a beam's
``|mu|`` is the distance between the cell centre and the occupied cell's centre, which keeps a
straight wall's score the same all along it; ``mean_hits`` uses the mean hit point held in the cell
word (1/32 cell, at most 15 hits, moved in integer steps), which adds a cell-sized ripple along
walls (docs/benchmarks.md, "GMapping parity").
``gmapping_mean`` measures to GMapping's own mean, the accumulated sum of the occupied cell's hits
over their count (the pool's ``acc`` plane, ``slam_ann.grid.cells``): the word's target names the
cell, its accumulator the point. Departures from GMapping, on purpose: the interpolated four-cell
read replaces its per-endpoint window search; the "free cell behind the hit" test is dropped.

The functions here are pure tensor programs without data-dependent control flow, so
``torch.compile`` can fuse them (see ``slam_ann.rbpf.kernels``).
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import (
    ACC_FIELDS,
    SUBCELL,
    TARGET_BIT,
    TILE_CELLS,
    acc_offset,
    flat_index,
    target_cell,
    target_units,
)
from slam_ann.grid.frame import grid_transform, to_cells
from slam_ann.grid.pool import CELL_BITS


def target_d2(u, v, cx, cy, w, mean_hits: bool) -> torch.Tensor:
    """Squared distance (cells^2) from endpoints ``(u, v)`` to what the words ``w`` of cells
    ``(cx, cy)`` name: the target point itself (``mean_hits``, GMapping's mean hit point) or the
    centre of the occupied cell it lies in (distance between cell centres: a straight wall then
    scores the same all along it)."""
    tx, ty = target_units(w)
    if mean_hits:
        dx = u - (cx + 0.5 + tx.to(torch.float32) / SUBCELL)
        dy = v - (cy + 0.5 + ty.to(torch.float32) / SUBCELL)
        return dx * dx + dy * dy
    ox, oy = target_cell(tx), target_cell(ty)
    return (ox * ox + oy * oy).to(torch.float32)


def accumulated_d2(u, v, cx, cy, w, acc, table, base, tiles_x) -> torch.Tensor:
    """Squared distance (cells^2) from endpoints ``(u, v)`` to the accumulated mean hit point
    (``match_target: gmapping_mean``) of the occupied cell the words ``w`` of cells ``(cx, cy)``
    name (``acc (C*1024*3,)`` int32 pool accumulators; ``table``/``base`` as
    ``endpoint_values``). Operation order as kernels.c: ``u - (((cx + ox) + 0.5) + mean)``."""
    tx, ty = target_units(w)
    ox, oy = target_cell(tx), target_cell(ty)
    fx, fy = cx + ox.to(torch.float32), cy + oy.to(torch.float32)
    cell = flat_index(fx.to(torch.int64), fy.to(torch.int64), tiles_x)
    t = table[base + (cell >> CELL_BITS)].to(torch.int64)
    at = ((t.clamp(min=0) << CELL_BITS) | (cell & (TILE_CELLS - 1))) * ACC_FIELDS
    held = t >= 0
    sx = torch.where(held, acc[at], 0)
    sy = torch.where(held, acc[at + 1], 0)
    n = torch.where(held, acc[at + 2], 0)
    dx = u - ((fx + 0.5) + acc_offset(sx, n))
    dy = v - ((fy + 0.5) + acc_offset(sy, n))
    return dx * dx + dy * dy


def endpoint_values(
    tiles: torch.Tensor,
    table: torch.Tensor,
    base: torch.Tensor,
    uv: torch.Tensor,
    width: int,
    height: int,
    tiles_x: int,
    scale: float,
    is_score: bool,
    none: float,
    mean_hits: bool,
    acc: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Sum over beams of the per-endpoint value, each times ``weights (R, B)`` when given (0 or 1:
    ``seen_endpoints``).

    ``tiles (C*1024,)`` int32 pool words and ``table (P*TT,)`` int32 tile tables
    (``slam_ann.grid.pool``), ``base (R, 1)`` int64 first table entry of each row's map,
    ``uv (R, B, 2)`` float32 endpoints in cell units. At each of the four cell centres around an
    endpoint the value is ``exp(scale * d2)`` (``is_score``) or ``scale * d2`` with ``d2`` from
    ``target_d2`` (``none`` without a target), or with ``acc (C*1024*3,)`` int32 (the pool's
    accumulators, ``match_target: gmapping_mean``) from ``accumulated_d2``; the four are
    interpolated bilinearly. Returns ``(R,)`` float32.
    """
    u, v = uv[..., 0], uv[..., 1]
    x0 = (u - 0.5).floor().clamp(0, width - 2)
    y0 = (v - 0.5).floor().clamp(0, height - 2)
    fx = ((u - 0.5) - x0).clamp(0.0, 1.0)
    fy = ((v - 0.5) - y0).clamp(0.0, 1.0)

    def corner(cx, cy):
        cell = flat_index(cx.to(torch.int64), cy.to(torch.int64), tiles_x)
        t = table[base + (cell >> CELL_BITS)].to(torch.int64)
        w = tiles[(t.clamp(min=0) << CELL_BITS) | (cell & (TILE_CELLS - 1))]
        w = torch.where(t >= 0, w, torch.zeros_like(w))  # a never-written tile: empty cells
        if acc is not None:
            d2 = accumulated_d2(u, v, cx, cy, w, acc, table, base, tiles_x)
        else:
            d2 = target_d2(u, v, cx, cy, w, mean_hits)
        value = torch.exp(scale * d2) if is_score else scale * d2
        return torch.where((w & TARGET_BIT) != 0, value, torch.full_like(value, none))

    v00, v10 = corner(x0, y0), corner(x0 + 1.0, y0)
    v01, v11 = corner(x0, y0 + 1.0), corner(x0 + 1.0, y0 + 1.0)
    bottom = v00 + fx * (v10 - v00)
    top = v01 + fx * (v11 - v01)
    values = bottom + fy * (top - bottom)
    if weights is not None:
        values = values * weights
    return values.sum(-1)


def seen_endpoints(
    tiles: torch.Tensor,
    table: torch.Tensor,
    map_ids: torch.Tensor,
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    tiles_x: int,
    tiles_per_map: int,
) -> torch.Tensor:
    """``(R, B)`` float32, 1 where the endpoint of ``points (B, 2)`` seen from ``poses (R, 3)``
    lands where the map of ``map_ids (R,)`` holds something in all four cells of its bilinear
    read (a visit, or a target of the match field), else 0 (``unseen_endpoints``; why: kernels.c's
    ``endpoint_seen``)."""
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    x0 = (uv[..., 0] - 0.5).floor().clamp(0, width - 2)
    y0 = (uv[..., 1] - 0.5).floor().clamp(0, height - 2)
    seen = torch.ones(uv.shape[:-1], dtype=torch.bool, device=uv.device)
    for dx, dy in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        cell = flat_index((x0 + dx).to(torch.int64), (y0 + dy).to(torch.int64), tiles_x)
        t = table[base + (cell >> CELL_BITS)].to(torch.int64)
        w = tiles[(t.clamp(min=0) << CELL_BITS) | (cell & (TILE_CELLS - 1))]
        seen &= (t >= 0) & (w != 0)
    return seen.to(torch.float32)


def pose_scores(
    tiles: torch.Tensor,
    table: torch.Tensor,
    map_ids: torch.Tensor,
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    tiles_x: int,
    tiles_per_map: int,
    scale: float,
    is_score: bool,
    none: float,
    mean_hits: bool = False,
    acc: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Score (``is_score``) or log-likelihood of each pose against its particle's map.

    ``tiles``/``table``: the pool and tile tables, ``acc``: its accumulators or None (see
    ``endpoint_values``),
    ``map_ids: (R,)``, ``poses: (R, 3)`` float64, ``points: (B, 2)`` float32 robot-frame endpoints,
    ``origin (2,)`` float64, ``weights (R, B)`` per-beam weights or None -> ``(R,)`` float32.
    """
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    return endpoint_values(
        tiles, table, base, uv, width, height, tiles_x, scale, is_score, none, mean_hits, acc,
        weights,
    )  # fmt: skip
