"""Batched occupancy update (GMapping's ``registerScan``, Grisetti et al. 2007 eq. 8) and the
match field kept in step with it.

All particles of all trials are one ``words (P, H, W)`` int16 tensor (``P = K * N``; see
``slam_ann.grid.cells`` for the word layout). A scan is given as pose-independent sample points in
the robot frame (``slam_ann.rbpf.scan.PreparedScan``); each particle's pose maps them to cells.

Counting rule (STYLE: a cell changes at most once per scan per particle): every cell crossed by
any beam of the scan, or holding an endpoint, gains one visit; every endpoint cell of a beam shorter
than ``max_urange`` also gains one hit. Reads happen before writes and duplicate indices write
identical values, so duplicates need no sort/unique and the result is deterministic on any device.

``map_cells``, ``visit_words`` and ``hit_words`` are pure (``slam_ann.rbpf.kernels`` may fuse them
with ``torch.compile``); ``integrate_scan`` composes them eagerly.
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import (
    MAX_HITS,
    MAX_VISITS,
    NEAR_MASK,
    NEAR_NONE,
    FieldTable,
    is_occupied,
    pack,
    unpack,
)
from slam_ann.grid.frame import grid_transform, to_cells


def map_cells(
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    width: int,
    height: int,
    border: int,
    first_map: int,
) -> torch.Tensor:
    """Flat cell indices ``(P, L)`` int64 of robot-frame ``points (L, 2)`` seen from each of
    ``poses (P, 3)``, into a ``(.., H, W)`` map stack whose ``poses[i]`` map is number
    ``first_map + i``. Clamped to keep ``border`` cells free on each side (memory safety only:
    the filter grows the map before data reach its edge).
    """
    rot, shift = grid_transform(poses, origin, resolution)
    uv = to_cells(points, rot, shift)
    ix = uv[..., 0].floor().clamp(border, width - 1 - border).to(torch.int64)
    iy = uv[..., 1].floor().clamp(border, height - 1 - border).to(torch.int64)
    maps = torch.arange(poses.shape[0], device=poses.device, dtype=torch.int64) + first_map
    return maps[:, None] * (width * height) + iy * width + ix


def visit_words(words: torch.Tensor, fullness: float):
    """One visit for each touched cell: ``words (F,)`` int16 -> ``(new (F,), occupied_before (F,),
    occupied_after (F,))``. A full visit count halves both counts, which keeps their ratio."""
    v, h, near = unpack(words)
    occ0 = is_occupied(v, h, fullness)
    v1 = v + 1
    sat = v1 > MAX_VISITS
    v1 = torch.where(sat, v1 >> 1, v1)
    h1 = torch.where(sat, h >> 1, h)
    return pack(v1, h1, near), occ0, is_occupied(v1, h1, fullness)


def hit_words(words: torch.Tensor, fullness: float):
    """One hit for each endpoint cell: ``words (E,)`` -> ``(new (E,), occupied_after (E,))``.
    A full hit count halves both counts."""
    v, h, near = unpack(words)
    h1 = h + 1
    sat = h1 > MAX_HITS
    h1 = torch.where(sat, (h1 + 1) >> 1, h1)
    v1 = torch.where(sat, (v + 1) >> 1, v)
    return pack(v1, h1, near), is_occupied(v1, h1, fullness)


def apply_field_updates(
    flat: torch.Tensor,
    free_idx: torch.Tensor,
    hit_idx: torch.Tensor,
    occ_before: torch.Tensor,
    occ_after_visit: torch.Tensor,
    occ_after_hit: torch.Tensor,
    table: FieldTable,
    fullness: float,
    width: int,
) -> None:
    """Bring the match field in line with the counts after a scan's visit and hit passes.

    ``occ_before (F + E,)`` and ``occ_after_visit (F + E,)`` are over ``cat(free_idx, hit_idx)``,
    ``occ_after_hit (E,)`` over ``hit_idx``. Newly occupied cells raise ``near`` in their window;
    cells that stopped being occupied make their window recompute it from scratch.
    """
    n_free = free_idx.shape[0]
    occ0_hit = occ_before[n_free:]
    newly_occupied = hit_idx[occ_after_hit & ~occ0_hit]
    # Candidates only: a crossed cell that is also an endpoint this scan may be listed though it
    # stays occupied; the exact recomputation makes that harmless.
    newly_free = torch.cat([
        free_idx[occ_before[:n_free] & ~occ_after_visit[:n_free]],
        hit_idx[occ0_hit & ~occ_after_hit],
    ])
    if newly_occupied.numel():
        _raise_near(flat, newly_occupied, table, width)
    if newly_free.numel():
        _recompute_near(flat, newly_free, table, fullness, width)


def integrate_scan(
    words: torch.Tensor,
    free_idx: torch.Tensor,
    hit_idx: torch.Tensor,
    table: FieldTable,
    fullness_threshold: float,
    width: int,
) -> None:
    """Update counts and match field in place for one scan.

    ``words: (P, H, W)`` int16 contiguous; ``free_idx: (F,)`` flat indices of cells crossed by
    beams (any order, duplicates allowed); ``hit_idx: (E,)`` flat indices of endpoint cells of
    beams shorter than ``max_urange``. ``width`` is W (to step between rows).
    """
    flat = words.view(-1)
    all_idx = torch.cat([free_idx, hit_idx])
    new, occ0, occ1 = visit_words(flat[all_idx], fullness_threshold)
    flat[all_idx] = new
    new_hit, occ_hit = hit_words(flat[hit_idx], fullness_threshold)
    flat[hit_idx] = new_hit
    apply_field_updates(flat, free_idx, hit_idx, occ0, occ1, occ_hit, table, fullness_threshold,
                        width)


def _flat_offsets(table: FieldTable, width: int, device) -> torch.Tensor:
    return (table.offsets[:, 1] * width + table.offsets[:, 0]).to(device)


def _raise_near(flat: torch.Tensor, occupied: torch.Tensor, table: FieldTable, width: int) -> None:
    # Each window cell c = q + o learns q is occupied: near(c) = max(near(c), near(o)). One pass
    # per offset, so within a pass distinct q give distinct c and duplicates of q agree.
    offs = _flat_offsets(table, width, flat.device)
    for o, near_o in zip(offs.tolist(), table.offset_near.tolist(), strict=True):
        cells = occupied + o
        w = flat[cells].to(torch.int32)
        raised = torch.where((w & NEAR_MASK) < near_o, (w & ~NEAR_MASK) | near_o, w)
        flat[cells] = raised.to(torch.int16)


def _recompute_near(
    flat: torch.Tensor, changed: torch.Tensor, table: FieldTable, fullness: float, width: int
) -> None:
    # A cell stopped being occupied: every cell of its window recomputes near from scratch.
    offs = _flat_offsets(table, width, flat.device)
    cells = (changed[:, None] + offs[None, :]).reshape(-1)
    best = torch.full_like(cells, NEAR_NONE, dtype=torch.int32)
    for o, near_o in zip(offs.tolist(), table.offset_near.tolist(), strict=True):
        v, h, _ = unpack(flat[cells + o])
        hit = is_occupied(v, h, fullness)
        best = torch.where(hit & (best < near_o), torch.full_like(best, near_o), best)
    w = flat[cells].to(torch.int32)
    flat[cells] = ((w & ~NEAR_MASK) | best).to(torch.int16)


def rebuild_field(words: torch.Tensor, table: FieldTable, fullness_threshold: float) -> torch.Tensor:
    """The match field computed from scratch: ``words (..., H, W)`` -> ``near (..., H, W)`` int32.

    Reference implementation for tests and for maps loaded from elsewhere; cells within the window
    of the border see only in-grid neighbours.
    """
    v, h, _ = unpack(words)
    occ = is_occupied(v, h, fullness_threshold)
    k = int(table.offsets.abs().max()) if table.offsets.numel() else 0
    padded = torch.nn.functional.pad(occ.to(torch.int8), (k, k, k, k))
    H, W = words.shape[-2], words.shape[-1]
    best = torch.full(words.shape, NEAR_NONE, dtype=torch.int32, device=words.device)
    for (dx, dy), near_o in zip(table.offsets.tolist(), table.offset_near.tolist(), strict=True):
        shifted = padded[..., k + dy : k + dy + H, k + dx : k + dx + W].bool()
        best = torch.where(shifted & (best < near_o), torch.full_like(best, near_o), best)
    return best
