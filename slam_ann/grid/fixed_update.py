"""The ``count: scan`` map update over fixed-size tensors: every size is known on the host before
the scan, so a CUDA graph can capture each part (``slam_ann.rbpf.graphs``).

``slam_ann.grid.occupancy`` compacts as it goes (``nonzero`` over bitmaps, boolean-mask
indexing): the sizes of its tensors are the data's, which a graph cannot replay. Here nothing is
compacted to a data-dependent size:

- samples stay one per ray sample and endpoint (a cell named by several samples is updated by
  each of them with the same value: every value is a function of the words read before any write
  and of the cell's totals, so duplicates write equal words, as ``cells.put`` requires);
- the tiles to make private are a bitmap over the tile table, compacted into a fixed number of
  slots (``cap``) by a running count; a scan that needs more sets an overflow flag, and the host
  (which reads the flags once per part) finishes that part eagerly;
- the cells whose match-field window changed are compacted the same way into ``cap`` slots; the
  empty slots repeat a cell of the scan, whose targets are recomputed to what they already are
  (the field always holds the targets its occupancy implies), so they change nothing.

The pool's row counters (free-stack depth, first never-used row: the pool header's first two
slots) travel as a device tensor ``counters (2,)`` int64 between the parts, and the caller
copies them back to the pool's header. Rows are handed out and released in the order
``TileMaps.make_private`` uses (ascending table entries, the free stack's top first), so pool,
tables and words equal the eager update's bit for bit
(``tests/unit/grid/test_grid_fixed_update.py``).
"""

from __future__ import annotations

import torch

from slam_ann.grid.cells import (
    MAX_HITS,
    TILE_CELLS,
    CellAxes,
    counts,
    flat_index,
    is_occupied,
    pack,
    put,
    quantize,
    take,
    unpack,
)
from slam_ann.grid.occupancy import (
    MapGeometry,
    cell_coords,
    index_to_cell,
    moved_mean,
    nearest_targets,
    visit_pass,
    word_indices,
)
from slam_ann.grid.pool import CELL_BITS, FREE_COUNT, NEXT_FRESH, TileMaps


def compact(mask: torch.Tensor, values: torch.Tensor, cap: int, fill: torch.Tensor):
    """The ``values (M,)`` where ``mask (M,)`` holds, in order, in ``cap`` slots: ``(slots (cap,),
    n (), overflow ())``; slots past ``n`` hold ``fill`` (a 0-d or ``(1,)`` tensor). ``n > cap``
    sets ``overflow`` and keeps the first ``cap``."""
    rank = torch.cumsum(mask, 0) - 1
    n = rank[-1] + 1 if rank.numel() else torch.zeros((), dtype=rank.dtype, device=mask.device)
    # Slot ``cap`` takes every unmasked (and every overflowing) value: written, then cut off.
    to = torch.where(mask & (rank < cap), rank, cap)
    slots = fill.reshape(1).expand(cap + 1).clone()
    slots.scatter_(0, to, values)
    return slots[:cap], n, n > cap


def make_private(
    maps: TileMaps, mark: torch.Tensor, counters: torch.Tensor, cap: int
) -> torch.Tensor:
    """``TileMaps.make_private`` of the table entries where ``mark (P * TT,)`` holds, with at
    most ``cap`` rows handed out; ``counters`` (free-stack depth, first never-used row) are read
    and updated in place. Returns how many entries needed a row (0-d int64): past ``cap`` the
    ones after the first ``cap`` are left as they were."""
    tf = maps.table.view(-1)
    C = maps.tiles.shape[0] - 1  # the zero row (never handed out) and the capacity
    t = tf.to(torch.int64)
    held = t >= 0
    refs = take(maps.refcount, t.clamp(min=0))
    need = mark & (~held | (refs > 1))
    entry = torch.arange(tf.numel(), device=tf.device)
    sel, n, _ = compact(need, entry, cap, entry[:1])
    i = torch.arange(cap, device=tf.device)
    live = i < n.clamp(max=cap)
    # The free stack's top ``take`` rows first (in stack order), then never-used rows.
    fc, nf = counters[FREE_COUNT], counters[NEXT_FRESH]
    got = torch.minimum(n.clamp(max=cap), fc)
    popped = take(maps.free, (fc - got + i).clamp(0, max(C - 1, 0))).to(torch.int64)
    new = torch.where(i < got, popped, nf + i - got)
    old = take(t, sel)
    had = live & (old >= 0)
    # Dead slots copy the zero row onto itself; no live destination is any slot's source (a
    # handed-out row is unheld), so reading all sources first is the eager order.
    src = torch.where(had, old, C)
    dst = torch.where(live, new, C)
    maps.tiles.index_copy_(0, dst, maps.tiles.index_select(0, src))
    if maps.acc is not None:
        maps.acc.index_copy_(0, dst, maps.acc.index_select(0, src))
    # Table entries and counts change by adding: a dead slot adds 0 to entry / row 0.
    tf.index_add_(0, torch.where(live, sel, 0), torch.where(live, new - old, 0).to(tf.dtype))
    one = live.to(torch.int32)
    maps.refcount.index_add_(0, torch.where(live, new, 0), one)
    dropped = torch.where(had, old, 0)
    maps.refcount.index_add_(0, dropped, -had.to(torch.int32))
    # Rows whose last holder copied away in this call go on the free stack, ascending.
    gone = torch.zeros(C + 1, dtype=torch.bool, device=tf.device)
    gone.index_fill_(0, torch.where(had & (take(maps.refcount, dropped) == 0), old, C), True)
    gone = gone[:C]
    base = fc - got
    rank = torch.cumsum(gone, 0) - 1
    rows = torch.arange(C, device=tf.device)
    pos = torch.where(gone, base + rank, 0).clamp(0, max(C - 1, 0))
    add = torch.where(gone, rows - take(maps.free, pos).to(torch.int64), 0)
    maps.free.index_add_(0, pos, add.to(maps.free.dtype))
    released = rank[-1] + 1 if C else torch.zeros_like(fc)
    counters[FREE_COUNT] = base + released
    counters[NEXT_FRESH] = nf + n.clamp(max=cap) - got
    return n


def tile_marks(maps: TileMaps, logical: torch.Tensor, where: torch.Tensor | None = None):
    """``(P * TT,)`` bool: the table entries of ``logical`` cells (only where ``where`` holds)."""
    T = maps.table.numel()
    ent = logical >> CELL_BITS
    if where is not None:
        ent = torch.where(where, ent, T)
    mark = torch.zeros(T + 1, dtype=torch.bool, device=logical.device)
    mark.index_fill_(0, ent.reshape(-1), True)
    return mark[:T]


def count_scan(
    maps: TileMaps,
    free_idx: torch.Tensor,
    hit_idx: torch.Tensor,
    hit_weight: torch.Tensor,
    q: torch.Tensor,
    fullness: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``occupancy._count_scan`` after its ``make_private``: ``free_idx (S_f,)`` and ``hit_idx
    (S_h,)`` logical cells (duplicates allowed), ``hit_weight (S_h,)`` int32 1 for a real
    endpoint and 0 for padding (a padding endpoint repeats a real one's cell), ``q (S_h, 2)``
    int32 sub-cell offsets. Returns ``(cells (S_f + S_h,), dirty (S_f + S_h,) bool)``: the
    samples' cells and which of them changed their match-field neighbourhood."""
    flat = maps.tiles.view(-1)
    cells = torch.cat([free_idx, hit_idx])
    phys = maps.physical(cells)
    hit_phys = phys[free_idx.shape[0] :]
    # Occupied before this scan's visits (the hit pass moves the mean of such a cell).
    before = is_occupied(*counts(take(flat, hit_phys)), fullness)

    dirty = visit_pass(flat, phys, fullness)  # every named cell gains one visit

    # Hit pass: one hit per endpoint cell at the scan's mean sub-cell position there. A cell's
    # endpoints are a run of the sorted pool indices; its totals are summed per run.
    key, order = torch.sort(hit_phys, stable=True)
    start = torch.ones_like(key, dtype=torch.bool)
    start[1:] = key[1:] != key[:-1]
    run = torch.cumsum(start, 0) - 1
    w = take(hit_weight, order)
    count = torch.zeros(key.shape[0], dtype=torch.int32, device=flat.device)
    count.index_add_(0, run, w)
    sums = torch.zeros(key.shape[0], 2, dtype=torch.int32, device=flat.device)
    sums.index_add_(0, run, q.index_select(0, order) * w[:, None])
    # Back to sample order: every sample reads its run's totals.
    mine = torch.empty_like(run)
    mine.scatter_(0, order, run)
    count = take(count, mine)
    sums = sums.index_select(0, mine)
    mean = torch.div(sums, count[:, None], rounding_mode="trunc")
    v, h, has, tx, ty = unpack(take(flat, hit_phys))
    hh = h + 1
    sat = hh > MAX_HITS
    hh = torch.where(sat, (hh + 1) >> 1, hh)
    vv = torch.where(sat, (v + 1) >> 1, v)
    occ = is_occupied(vv, hh, fullness)
    one = torch.ones_like(hh)
    ntx = torch.where(before, moved_mean(tx, mean[:, 0], one, hh), mean[:, 0])
    nty = torch.where(before, moved_mean(ty, mean[:, 1], one, hh), mean[:, 1])
    put(
        flat,
        hit_phys,
        pack(vv, hh, has | occ, torch.where(occ, ntx, tx), torch.where(occ, nty, ty)),
    )
    moved = occ & (~before | (ntx != tx) | (nty != ty))
    hit_dirty = moved | (~occ & before)
    return cells, torch.cat([dirty[: free_idx.shape[0]], dirty[free_idx.shape[0] :] | hit_dirty])


def target_windows(
    maps: TileMaps, geom: MapGeometry, changed: torch.Tensor, offsets: torch.Tensor, fullness: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The cells of the windows of ``changed (D,)`` cells, ``(D * O,)`` logical, and which of them
    are not occupied (``(D * O,)`` bool): the cells ``recompute_targets`` rewrites."""
    m, ix, iy = index_to_cell(changed, geom)
    cx = (ix[:, None] + offsets[None, :, 0]).reshape(-1)
    cy = (iy[:, None] + offsets[None, :, 1]).reshape(-1)
    mm = m[:, None].expand(-1, offsets.shape[0]).reshape(-1)
    window = mm * geom.map_words + flat_index(cx, cy, geom.tiles_x)
    v, h = counts(maps.read(window))
    return window, ~is_occupied(v, h, fullness)


def write_targets(
    maps: TileMaps,
    geom: MapGeometry,
    cells: torch.Tensor,
    free: torch.Tensor,
    offsets: torch.Tensor,
    fullness: float,
    by_centres: bool,
) -> None:
    """``recompute_targets``' writes for ``cells (M,)`` (duplicates allowed) after the tiles of
    the ``free (M,)`` ones were made private: a free cell takes the nearest occupied cell's mean
    in its window, an occupied one is written back unchanged."""
    found, tx, ty = nearest_targets(maps, geom, cells, offsets, fullness, by_centres)
    flat = maps.tiles.view(-1)
    # Only a free cell in a tile its map owns alone is rewritten; any other cell (an occupied
    # one, possibly in a tile other maps share, or one whose tile a capped ``make_private`` left
    # shared) is written back as it was, so no row other maps read changes.
    t = take(maps.table.view(-1), cells >> CELL_BITS).to(torch.int64)
    owned = (t >= 0) & (take(maps.refcount, t.clamp(min=0)) == 1)
    phys = (t.clamp(min=0) << CELL_BITS) | (cells & (TILE_CELLS - 1))
    words = take(flat, phys)
    v, h = counts(words)
    put(flat, phys, torch.where(free & owned, pack(v, h, found, tx, ty), words))


def sample_cells(
    geom: MapGeometry,
    axes: CellAxes,
    poses: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    free_points: torch.Tensor,
    hit_points: torch.Tensor,
    border: int,
):
    """The logical cells of ``free_points (F, 2)`` and ``hit_points (E, 2)`` seen from ``poses
    (P, 3)``: ``(free_idx (P * F,), hit_idx (P * E,), q (P * E, 2))``, ``q`` the endpoints'
    quantised sub-cell offsets (as ``occupancy.integrate_scan``)."""
    _, fcell = cell_coords(poses, free_points, origin, resolution, axes, border)
    huv, hcell = cell_coords(poses, hit_points, origin, resolution, axes, border)
    free_idx = word_indices(fcell, geom, axes).reshape(-1)
    hit_idx = word_indices(hcell, geom, axes).reshape(-1)
    q = quantize(huv - hcell).movedim(0, -1).reshape(-1, 2)
    return free_idx, hit_idx, q


def private_part(maps, geom, axes, poses, origin, resolution, free_points, hit_points, border,
                 counters, cap):  # fmt: skip
    """The first part of a scan's update: the tiles its samples name made private (at most
    ``cap`` new rows). Returns the entries that needed a row (0-d int64; more than ``cap``: the
    rest are still shared)."""
    free_idx, hit_idx, _ = sample_cells(
        geom, axes, poses, origin, resolution, free_points, hit_points, border
    )
    return make_private(maps, tile_marks(maps, torch.cat([free_idx, hit_idx])), counters, cap)


def count_part(maps, geom, axes, poses, origin, resolution, free_points, hit_points, free_weight,
               hit_weight, border, counters, offsets, fullness, by_centres, cap_dirty,
               cap_rows):  # fmt: skip
    """The second part (the samples' tiles already private): counts, then the match field around
    at most ``cap_dirty`` changed cells (at most ``cap_rows`` new rows for its tiles).
    ``free_weight (F,)`` / ``hit_weight (E,)`` int32 per sample, 0 for padding (a padding
    sample repeats a real one, whose cell it updates the same way; it is never listed as
    changed, so the caps count real samples only). Returns ``(needs (2,), cells (S,),
    dirty (S,))``: ``needs (2,)`` int64 the changed cells and the window tiles that needed a
    row; above a cap the match field needs ``occupancy.recompute_targets`` over the ``cells``
    where ``dirty`` holds (run before anything else writes)."""
    free_idx, hit_idx, q = sample_cells(
        geom, axes, poses, origin, resolution, free_points, hit_points, border
    )
    P = poses.shape[0]
    weight = hit_weight.expand(P, -1).reshape(-1)
    cells, dirty = count_scan(maps, free_idx, hit_idx, weight, q, fullness)
    real = torch.cat([free_weight.expand(P, -1).reshape(-1), weight]) > 0
    dirty = dirty & real
    changed, n_dirty, _ = compact(dirty, cells, cap_dirty, cells[:1])
    window, free = target_windows(maps, geom, changed, offsets, fullness)
    n_rows = make_private(maps, tile_marks(maps, window, free), counters, cap_rows)
    write_targets(maps, geom, window, free, offsets, fullness, by_centres)
    return torch.stack([n_dirty, n_rows]), cells, dirty
