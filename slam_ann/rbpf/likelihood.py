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
    TARGET_FIELDS,
    TILE_CELLS,
    CellAxes,
    acc_offset,
    cell_axes,
    clamp_planes,
    flat_index,
    planes,
    take,
    target_cell,
    target_units,
)
from slam_ann.grid.frame import cell_planes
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


def centre_values(scale: float, is_score: bool, none: float, device=None) -> torch.Tensor:
    """``(2^17,)`` float32: the per-endpoint value of a cell under ``match_target: centres`` for
    every ``word & TARGET_FIELDS``: ``exp(scale * d2)`` (``is_score``) or ``scale * d2``, ``none``
    without a target; the same operations as the decoding in ``endpoint_values``."""
    w = torch.arange(TARGET_FIELDS + 1, dtype=torch.int32, device=device)
    d2 = target_d2(None, None, None, None, w, False)
    value = torch.exp(scale * d2) if is_score else scale * d2
    return torch.where((w & TARGET_BIT) != 0, value, torch.full_like(value, none))


def index_dtype(tiles: torch.Tensor, table: torch.Tensor) -> torch.dtype:
    """int32 when every word index of the pool ``tiles`` and every logical word index of the
    maps of ``table (P, TT)`` (``P * TT * 1024``) fits, else int64 (``tiles`` holds the zero row,
    so ``read_offsets`` fits too)."""
    small = max(tiles.numel(), table.numel() * TILE_CELLS) < 2**31
    return torch.int32 if small else torch.int64


def corner_reads(
    tiles: torch.Tensor,
    offsets: torch.Tensor,
    base: torch.Tensor,
    uv: torch.Tensor,
    axes: CellAxes,
):
    """The four cells of the bilinear read around endpoints ``uv (2, R, B)`` (float32, cell
    units, x plane then y plane), in the order (x0, y0), (x0+1, y0), (x0, y0+1), (x0+1, y0+1).

    ``tiles (C*1024,)`` the pool's words, ``offsets`` its ``TileMaps.read_offsets`` in the index
    arithmetic's dtype, ``base (R, 1)`` int64 first table entry of each row's map (any leading
    shape of ``uv``'s planes with ``base`` broadcasting against it, e.g. ``(A, 6, B)`` and
    ``(A, 1, 1)``), ``axes`` from ``cell_axes`` (the same dtype as ``offsets``).
    Returns ``(low, frac, words)``: ``low (2, R, B)`` the low corner (float32, clamped into the
    grid), ``frac (2, R, B)`` the bilinear weights, and ``words (4, R, B)`` int32 (0, the empty
    cell, in a never-written tile). Planes and corners lead: every operation runs over
    contiguous memory, and each one serves both axes or all four corners.
    """
    dims = uv.dim() - 1
    g = uv - 0.5
    low = clamp_planes(g.floor(), axes, 0, 0)
    frac = g.sub_(low).clamp_(0.0, 1.0)  # in place: g is not read again
    # (2 offsets, 2 axes, R, B): every corner's column part and row part in one gather.
    parts = take(axes.cells, low.to(axes.cells.dtype)[None] + planes(axes.corners, dims))
    # The row part carries the map's first logical word, so each corner's index names its table
    # entry in its top bits and its pool word is one offset away: two passes fewer per corner
    # than adding the entry's base and splitting the index into tile and cell.
    row_part = parts[:, 1] + (base.to(parts.dtype) << CELL_BITS)
    cell = (row_part[:, None] + parts[None, :, 0]).flatten(0, 1)  # (4, R, B): [y][x]
    return low, frac, take(tiles, take(offsets, cell >> CELL_BITS).add_(cell))


def accumulated_d2(u, v, cx, cy, w, acc, offsets, base, tiles_x) -> torch.Tensor:
    """Squared distance (cells^2) from endpoints ``(u, v)`` to the accumulated mean hit point
    (``match_target: gmapping_mean``) of the occupied cell the words ``w`` of cells ``(cx, cy)``
    name (``acc (C*1024*3,)`` int32 pool accumulators; ``offsets``/``base`` as ``corner_reads``; a
    never-written tile reads the zero row: no hits). Operation order as kernels.c:
    ``u - (((cx + ox) + 0.5) + mean)``."""
    tx, ty = target_units(w)
    ox, oy = target_cell(tx), target_cell(ty)
    fx, fy = cx + ox.to(torch.float32), cy + oy.to(torch.float32)
    cell = flat_index(fx.to(torch.int64), fy.to(torch.int64), tiles_x) + (base << CELL_BITS)
    at = (cell + take(offsets, cell >> CELL_BITS).to(torch.int64)) * ACC_FIELDS
    sx, sy, n = take(acc, at), take(acc, at + 1), take(acc, at + 2)
    dx = u - ((fx + 0.5) + acc_offset(sx, n))
    dy = v - ((fy + 0.5) + acc_offset(sy, n))
    return dx * dx + dy * dy


def endpoint_values(
    tiles: torch.Tensor,
    offsets: torch.Tensor,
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
    axes: CellAxes | None = None,
    values: torch.Tensor | None = None,
) -> torch.Tensor:
    """Sum over beams of the per-endpoint value, each times ``weights (R, B)`` when given (0 or 1:
    ``seen_endpoints``).

    ``tiles (C*1024,)`` int32 pool words (or float32 their score values, a
    ``slam_ann.rbpf.plane.ScorePlane``, read as they are) and ``offsets (P*TT,)`` their
    ``TileMaps.read_offsets``
    (``slam_ann.grid.pool``), ``base (R, 1)`` int64 first table entry of each row's map,
    ``uv (2, R, B)`` float32 endpoints in cell units (``slam_ann.grid.frame.cell_planes``). At
    each of the four cell centres around an endpoint the value is ``exp(scale * d2)``
    (``is_score``) or ``scale * d2`` with ``d2`` from ``target_d2`` (``none`` without a
    target), or with ``acc (C*1024*3,)`` int32 (the pool's accumulators, ``match_target:
    gmapping_mean``) from ``accumulated_d2``; the four are interpolated bilinearly. ``axes``:
    ``cell_axes`` of the grid (built when None); ``values``: ``centre_values`` for these
    ``scale``/``is_score``/``none``, read instead of decoding the words (``match_target:
    centres`` only). Returns ``(R,)``
    float32.
    """
    if axes is None:
        axes = cell_axes(width, tiles_x, height, device=uv.device)
    low, frac, w = corner_reads(tiles, offsets, base, uv, axes)
    if w.is_floating_point():
        # ``tiles`` is a score plane (``slam_ann.rbpf.plane``): the reads are the values.
        val = w
    elif values is not None and acc is None and not mean_hits:
        # Under ``centres`` a word's value depends only on its target bit and bytes: one table
        # lookup replaces the decoding.
        val = take(values, w & TARGET_FIELDS)
    else:
        (x0, y0), (u, v) = low.unbind(0), uv.unbind(0)
        cx = torch.stack([x0, x0 + 1.0, x0, x0 + 1.0])
        cy = torch.stack([y0, y0, y0 + 1.0, y0 + 1.0])
        if acc is not None:
            d2 = accumulated_d2(u, v, cx, cy, w, acc, offsets, base, tiles_x)
        else:
            d2 = target_d2(u, v, cx, cy, w, mean_hits)
        value = torch.exp(scale * d2) if is_score else scale * d2
        val = torch.where((w & TARGET_BIT) != 0, value, torch.full_like(value, none))
    # Bilinear, in kernels.c's order: along x on both rows at once (v00 + fx (v10 - v00) and
    # v01 + fx (v11 - v01)), then along y.
    # In place where an operand is this function's own temporary: each pass then writes one
    # result and allocates nothing (the same operations, so the same bits).
    pairs = val.unflatten(0, (2, 2))  # [y][x]
    left = pairs[:, 0]
    row = (pairs[:, 1] - left).mul_(frac[0]).add_(left)
    bottom = row[0]
    out = (row[1] - bottom).mul_(frac[1]).add_(bottom)
    if weights is not None:
        out.mul_(weights)
    return out.sum(-1)


def seen_endpoints(
    tiles: torch.Tensor,
    offsets: torch.Tensor,
    map_ids: torch.Tensor,
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    tiles_x: int,
    tiles_per_map: int,
    axes: CellAxes | None = None,
) -> torch.Tensor:
    """``(R, B)`` float32, 1 where the endpoint of ``points (B, 2)`` seen from ``poses (R, 3)``
    lands where the map of ``map_ids (R,)`` holds something in all four cells of its bilinear
    read (a visit, or a target of the match field), else 0 (``unseen_endpoints``; why: kernels.c's
    ``endpoint_seen``). ``tiles``, ``offsets`` and ``axes`` as ``endpoint_values``."""
    uv = cell_planes(poses, points, origin, resolution)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    if axes is None:
        axes = cell_axes(width, tiles_x, height, device=uv.device)
    w = corner_reads(tiles, offsets, base, uv, axes)[-1]
    return (w != 0).all(0).to(torch.float32)


def pose_scores(
    tiles: torch.Tensor,
    offsets: torch.Tensor,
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
    axes: CellAxes | None = None,
    values: torch.Tensor | None = None,
) -> torch.Tensor:
    """Score (``is_score``) or log-likelihood of each pose against its particle's map.

    ``tiles``/``offsets``: the pool's words and ``TileMaps.read_offsets``, ``acc``: its
    accumulators or None (see ``endpoint_values``),
    ``map_ids: (R,)``, ``poses: (R, 3)`` float64, ``points: (B, 2)`` float32 robot-frame endpoints,
    ``origin (2,)`` float64, ``weights (R, B)`` per-beam weights or None, ``axes``/``values`` as
    ``endpoint_values`` -> ``(R,)`` float32.
    """
    uv = cell_planes(poses, points, origin, resolution)
    base = (map_ids.to(torch.int64) * tiles_per_map)[:, None]
    return endpoint_values(
        tiles, offsets, base, uv, width, height, tiles_x, scale, is_score, none, mean_hits, acc,
        weights, axes, values,
    )  # fmt: skip
