"""Batched occupancy update (GMapping's ``registerScan``, Grisetti et al. 2007 eq. 8) with mean hit
points and the match field kept in step, as tensor programs (the reference and the GPU path; the
CPU's hand-fused twin is ``slam_ann/rbpf/native/kernels.c``).

All particles of all trials share one pool of copy-on-write tiles (``slam_ann.grid.pool.TileMaps``;
``P = K * N`` maps, cells addressed by logical index ``map * MW + flat_index``; word layout in
``slam_ann.grid.cells``). A scan is given as pose-independent robot-frame
sample points (``slam_ann.rbpf.scan.PreparedScan``); each particle's pose maps them to cells.

Two counting rules (``slam.count``):

- ``beam`` (GMapping's ``ScanMatcher::registerScan``): every beam adds a visit to each cell its
  line crosses and a visit and a hit to its endpoint cell, so a cell hit once and crossed by ten
  beams reads 1/11. Counts saturate by halving both, rounding up, until they fit
  (``saturate``).
- ``scan``: a cell changes at most once per scan per particle: every cell crossed by any beam, or
  holding an endpoint, gains one visit; every endpoint cell gains one hit.

Either way only beams shorter than ``max_urange`` have an endpoint, and an occupied cell moves its
mean hit point toward the mean of this scan's hits in it with weight ``min(hits this scan,
hits) / hits``. With GMapping's mean (``match_target: gmapping_mean``, the pool's ``acc`` plane)
every hit instead adds its exact sub-cell position to the cell's sums and one to its count
(``count: beam``: per beam, as ``PointAccumulator::update``; ``count: scan``: one hit per scan
at the mean of the scan's hits in the cell), and an occupied cell's word target is that mean,
quantised. Reads happen before writes and duplicate indices write identical values, so the
result is deterministic on any device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from slam_ann.grid.cells import (
    ACC_MAX,
    MAX_HITS,
    MAX_VISITS,
    SUBCELL,
    TILE,
    TILE_CELLS,
    TILE_SHIFT,
    CellAxes,
    FieldTable,
    acc_target,
    acc_units,
    cell_axes,
    clamp_planes,
    counts,
    flat_index,
    is_occupied,
    pack,
    put,
    quantize,
    take,
    target_units,
    tiles_for,
    unpack,
    with_counts,
)
from slam_ann.grid.frame import cell_planes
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
    axes: CellAxes,
    border: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-frame ``points (L, 2)`` seen from each of ``poses (P, 3)``: ``uv (2, P, L)`` float32
    continuous cell coordinates (x plane, y plane) and ``cell (2, P, L)`` float32 their cells,
    clamped to keep ``border`` cells free on each side (memory safety only: the filter grows the
    map first). ``axes``: ``cell_axes`` of the grid, whose bounds are on the device already."""
    uv = cell_planes(poses, points, origin, resolution)
    # [border, size - 1 - border] on each axis, from axes' [0, size - 2].
    return uv, clamp_planes(uv.floor(), axes, border, 1 - border)


def free_cells(
    poses: torch.Tensor,
    points: torch.Tensor,
    origin: torch.Tensor,
    resolution: float,
    axes: CellAxes,
    border: int,
) -> torch.Tensor:
    """``cell_coords``' cells ``(2, P, L)`` as integers (``axes.cells``' dtype), for samples
    whose sub-cell position is not needed (the free samples). Clamping between the integer
    bounds first and truncating after gives what flooring first and clamping after gives (for
    integer bounds ``clamp(floor(u)) == floor(clamp(u))``, and the clamped value is not
    negative): one pass fewer over the scan's largest array."""
    uv = clamp_planes(cell_planes(poses, points, origin, resolution), axes, border, 1 - border)
    return uv.to(axes.cells.dtype)


def word_indices(
    cell: torch.Tensor, geom: MapGeometry, axes: CellAxes, first_map: int = 0
) -> torch.Tensor:
    """Flat word indices ``(P, L)`` int64 of ``cell (2, P, L)`` (float32 from ``cell_coords``,
    or integers from ``free_cells``) in maps ``first_map + p``; ``axes``: ``cell_axes`` of the
    grid (the in-map part from one gather per axis)."""
    cell = cell.to(axes.cells.dtype)
    width = geom.width
    # The column and row parts from their own halves of the table (``cells`` holds the W
    # column parts, then the H row parts): no index offset per plane.
    flat = take(axes.cells[:width], cell[0]).add_(take(axes.cells[width:], cell[1]))
    maps = torch.arange(cell.shape[1], device=cell.device, dtype=torch.int64) + first_map
    # In place on this function's own temporaries (``to`` copies unless the table is int64).
    return flat.to(torch.int64).add_((maps * geom.map_words)[:, None])


def window_cells(cells: torch.Tensor, offs: torch.Tensor, geom: MapGeometry) -> torch.Tensor:
    """Logical indices ``(O, M)`` of the window ``offs (O, 2)`` around each of ``cells (M,)``
    (logical), in ``field_table``'s order (a full square, ``dx`` outer, ``dy`` inner).

    A word index is a column part plus a row part (``axis_cells``), so the window is one
    broadcast sum of ``(2k+1, M)`` parts, one pass where ``flat_index`` takes nine. The window
    leads: every operation on it then runs along the cells, where a trailing window of 9 or 49
    runs several times slower on the CPU (one MIT CSAIL scan's 19k cells, under the profiler:
    1.1 ms against 0.14 ms for the sum alone)."""
    side = math.isqrt(offs.shape[0])
    m, ix, iy = index_to_cell(cells, geom)
    nx = offs[::side, 0, None] + ix  # (side, M): the dx of each window row
    ny = offs[:side, 1, None] + iy  # (side, M): the dy of each window column
    cols = flat_index(nx, torch.zeros_like(nx), geom.tiles_x)
    rows = flat_index(torch.zeros_like(ny), ny, geom.tiles_x) + m * geom.map_words
    return (cols[:, None, :] + rows[None, :, :]).reshape(-1, cells.shape[0])


def index_to_cell(idx: torch.Tensor, geom: MapGeometry):
    """Inverse of ``word_indices``: flat indices -> ``(map, ix, iy)`` int64 tensors."""
    m = idx // geom.map_words
    local = idx % geom.map_words
    tile, inner = local >> (2 * TILE_SHIFT), local & (TILE_CELLS - 1)
    ix = (tile % geom.tiles_x) * TILE + (inner & (TILE - 1))
    iy = (tile // geom.tiles_x) * TILE + (inner >> TILE_SHIFT)
    return m, ix, iy


def saturate(visits: torch.Tensor, hits: torch.Tensor, rounds: int = 16):
    """``(visits, hits)`` halved together (rounding up) the fewest times that brings them within
    ``MAX_VISITS`` / ``MAX_HITS``: the ratio survives, as GMapping's unbounded counts keep it.
    ``rounds`` bounds the halvings (16 covers any count an int32 scan sum reaches)."""
    for _ in range(rounds):
        over = (visits > MAX_VISITS) | (hits > MAX_HITS)
        visits = torch.where(over, (visits + 1) >> 1, visits)
        hits = torch.where(over, (hits + 1) >> 1, hits)
    return visits, hits


def moved_mean(t: torch.Tensor, mean: torch.Tensor, weight: torch.Tensor, hits: torch.Tensor):
    """A cell's mean hit offset ``t`` moved toward this scan's ``mean`` by ``weight / hits``
    (``weight <= hits``; integer units, truncating as the C kernels do)."""
    return t + torch.div((mean - t) * weight, hits, rounding_mode="trunc")


def accumulate(maps: TileMaps, phys: torch.Tensor, sums: torch.Tensor, n: torch.Tensor):
    """Add ``sums (U, 2)`` (``acc_units``) and ``n (U,)`` hits to the accumulators of the cells
    at pool word indices ``phys (U,)`` (owned tiles, unique); past ``ACC_MAX`` hits the sums and
    the count halve together (count rounding up, sums down, as kernels.c). Returns the new
    ``(sums (U, 2), n (U,))`` int64."""
    flat = maps.acc.view(-1)
    base = phys[:, None] * 3 + torch.arange(3, device=phys.device)
    a = take(flat, base).to(torch.int64)
    s = a[:, :2] + sums.to(torch.int64)
    c = a[:, 2] + n.to(torch.int64)
    for _ in range(16):  # 16 halvings cover any int32 count
        over = c > ACC_MAX
        c = torch.where(over, (c + 1) >> 1, c)
        s = torch.where(over[:, None], s >> 1, s)
    put(flat, base, torch.cat([s, c[:, None]], dim=1).to(torch.int32))
    return s, c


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
    free_beams: torch.Tensor | None = None,
    by_centres: bool = True,
    axes: CellAxes | None = None,
) -> tuple[torch.Tensor, ...]:
    """Integrate one scan into maps ``first_map .. first_map + P - 1`` of ``maps`` (in place);
    returns the table entries whose tiles it wrote (int64 tensors, each sorted; one entry may
    appear in more than one).

    ``poses: (P, 3)`` float64 world poses; ``free_points (F, 2)`` and ``hit_points (E, 2)``
    float32 robot-frame points (samples along the beams, endpoints of beams shorter than
    ``max_urange``). ``free_beams (F,)`` int, the beam of each free sample (samples of a beam
    consecutive), selects GMapping's per-beam counting; None counts once per scan. ``by_centres``:
    the match field picks targets by cell-centre distance (``match_target: centres``), else by
    mean-hit distance. With ``maps.acc`` (``match_target: gmapping_mean``) hits go to the
    accumulators and occupied cells' targets are their quantised means. Every tile a map writes
    is first made its own (copy on write). ``axes``: ``cell_axes`` of the grid (built when None).
    """
    geom = MapGeometry(maps.grid.width, maps.grid.height)
    if axes is None:
        axes = cell_axes(geom.width, geom.tiles_x, geom.height, device=poses.device)
    fcell = free_cells(poses, free_points, origin, resolution, axes, border)
    huv, hcell = cell_coords(poses, hit_points, origin, resolution, axes, border)
    free_idx = word_indices(fcell, geom, axes, first_map)
    hit_idx = word_indices(hcell, geom, axes, first_map).reshape(-1)
    frac = huv - hcell
    q = acc_units(frac) if maps.acc is not None else quantize(frac)
    q = q.movedim(0, -1).reshape(-1, 2)  # (P * E, 2), as hit_idx
    if free_beams is not None:
        dirty_idx, entries = _count_beams(maps, free_idx, free_beams, hit_idx, q, fullness)
    else:
        dirty_idx, entries = _count_scan(maps, free_idx.reshape(-1), hit_idx, q, fullness)
    if not dirty_idx.numel():
        return (entries,)
    return entries, recompute_targets(maps, geom, dirty_idx, table, fullness, by_centres)


def mark_at(mark: torch.Tensor, index: torch.Tensor) -> None:
    """``mark[index] = True`` (in place) for a 1-D bool ``mark`` and an int64 ``index``."""
    # scatter_ from an expanded True: on the CPU some 1.5 times faster than index_fill_ for a
    # scan's ray samples (900k clustered indices: 2.3 ms against 3.5 ms).
    true = torch.ones((), dtype=torch.bool, device=mark.device)
    mark.scatter_(0, index, true.expand(index.shape))


def unique_entries(entries: torch.Tensor | tuple[torch.Tensor, ...], size: int) -> torch.Tensor:
    """``torch.unique(entries)`` (sorted) for int64 ``entries`` in ``[0, size)`` (a tensor, or a
    tuple of tensors taken together), by marking a ``(size,)`` bitmap and reading its set
    positions: linear in ``entries`` and ``size`` where unique sorts, several times faster for a
    scan's ~10^5-10^6 cells (``size`` is the table's, a few 10^5 entries)."""
    parts = entries if isinstance(entries, tuple) else (entries,)
    mark = torch.zeros(size, dtype=torch.bool, device=parts[0].device)
    for part in parts:
        mark_at(mark, part)
    return torch.nonzero(mark).flatten()


def distinct(
    logical: torch.Tensor | tuple[torch.Tensor, ...],
    entries: torch.Tensor,
    size: int,
    inverse: bool = False,
    tiles: tuple[torch.Tensor, ...] | None = None,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """``torch.unique(logical)`` (sorted) for int64 cell indices ``logical (M,)`` (or a tuple of
    such tensors, taken together) whose tiles are ``entries (E,)`` (their ``unique_entries`` in a
    table of ``size`` entries); with ``inverse`` also ``inv (M,)`` int64, each index's position
    in the result (``return_inverse``; a single tensor only). ``tiles``: each part's table
    entries (``part >> CELL_BITS``) where the caller has them already. A bitmap over only those
    tiles' ``E * 1024`` words marks them, so the cost is linear in ``M`` and ``E`` where
    ``torch.unique`` sorts ``M``; for a few thousand indices ``torch.unique`` is the faster."""
    parts = logical if isinstance(logical, tuple) else (logical,)
    if tiles is None:
        tiles = tuple(part >> CELL_BITS for part in parts)
    dev = parts[0].device
    # A cell's bitmap word is its logical index moved from its table entry's block of 1024
    # words to its slot's: one gather and one add per index (``into`` holds, for each entry
    # written here, ``(slot - entry) << CELL_BITS``; only those are ever read).
    slots = torch.arange(entries.numel(), device=dev)
    moved = (slots << CELL_BITS) - (entries << CELL_BITS)  # (E,): per slot
    into = torch.empty(size, dtype=torch.int64, device=dev)
    put(into, entries, moved)
    mark = torch.zeros(entries.numel() * TILE_CELLS, dtype=torch.bool, device=dev)
    for part, tile in zip(parts, tiles, strict=True):
        local = take(into, tile).add_(part)
        mark_at(mark, local)
    found = torch.nonzero(mark).flatten()
    # And back: a bitmap word less its slot's move.
    cells = found - take(moved, found >> CELL_BITS)
    if not inverse:
        return cells
    # A marked word's position among the marked ones, written at the marked words only: the
    # rest of the bitmap is never read.
    position = torch.empty(mark.numel(), dtype=torch.int64, device=dev)
    put(position, found, torch.arange(found.numel(), device=dev))
    return cells, take(position, local)


def visit_pass(flat: torch.Tensor, phys: torch.Tensor, fullness: float) -> torch.Tensor:
    """``count: scan``'s visit pass: every word of the pool ``flat`` at ``phys (M,)`` (owned
    tiles; repeats allowed, they write equal words) gains one visit, both counts halving at
    ``MAX_VISITS``. Returns ``(M,)`` bool: the cells the visit left no longer occupied."""
    words = take(flat, phys)
    v, h = counts(words)
    occ0 = is_occupied(v, h, fullness)
    v1 = v + 1
    sat = v1 > MAX_VISITS
    v1 = torch.where(sat, v1 >> 1, v1)
    h1 = torch.where(sat, h >> 1, h)
    put(flat, phys, with_counts(words, v1, h1))
    # ``is_occupied`` without its ``visits > 0``: a visited cell has at least one visit.
    return occ0 & ~(h1.to(torch.float32) > fullness * v1.to(torch.float32))


def _count_scan(maps: TileMaps, free_idx, hit_idx, q, fullness: float):
    """``count: scan`` on ``free_idx (F',)`` / ``hit_idx (E',)`` logical cells (``q (E', 2)`` the
    hits' sub-cell offsets); returns ``(cells whose match-field neighbourhood changed, table
    entries written)``."""
    size = maps.table.numel()
    tiles = (free_idx >> CELL_BITS, hit_idx >> CELL_BITS)
    entries = unique_entries(tiles, size)
    maps.make_private(entries)
    flat = maps.tiles.view(-1)
    # A scan's samples name each cell about three times (rays converge near the robot): the
    # visit pass runs over the distinct cells, once each.
    cells = distinct((free_idx, hit_idx), entries, size, tiles=tiles)
    phys = maps.physical(cells)
    if hit_idx.numel():
        # A few thousand endpoints: sorting them beats a bitmap over every tile of the scan.
        hit_cells, inv = torch.unique(hit_idx, sorted=True, return_inverse=True)
        hit_phys = maps.physical(hit_cells)
        # Occupied before this scan's visits (the hit pass moves the mean of such a cell).
        before = is_occupied(*counts(take(flat, hit_phys)), fullness)

    dirty = [cells[visit_pass(flat, phys, fullness)]]

    # Hit pass: one hit per endpoint cell, this scan's mean sub-cell hit position per cell.
    if hit_idx.numel():
        cells, phys = hit_cells, hit_phys
        U = cells.shape[0]
        count = torch.zeros(U, dtype=torch.int32, device=flat.device)
        count.scatter_add_(0, inv, torch.ones_like(inv, dtype=torch.int32))
        sums = torch.zeros(U, 2, dtype=torch.int32, device=flat.device)
        sums.index_add_(0, inv, q)
        mean = torch.div(sums, count[:, None], rounding_mode="trunc")
        v, h, has, tx, ty = unpack(take(flat, phys))
        hh = h + 1
        sat = hh > MAX_HITS
        hh = torch.where(sat, (hh + 1) >> 1, hh)
        vv = torch.where(sat, (v + 1) >> 1, v)
        occ = is_occupied(vv, hh, fullness)
        if maps.acc is not None:  # one hit at the scan's mean position (rounded half up)
            mean = torch.div(2 * sums + count[:, None], 2 * count[:, None], rounding_mode="floor")
            acc_s, acc_n = accumulate(maps, phys, mean, torch.ones_like(count))
            ntx, nty = acc_target(acc_s[:, 0], acc_n), acc_target(acc_s[:, 1], acc_n)
        else:
            one = torch.ones_like(hh)
            ntx = torch.where(before, moved_mean(tx, mean[:, 0], one, hh), mean[:, 0])
            nty = torch.where(before, moved_mean(ty, mean[:, 1], one, hh), mean[:, 1])
        put(
            flat,
            phys,
            pack(vv, hh, has | occ, torch.where(occ, ntx, tx), torch.where(occ, nty, ty)),
        )
        moved = occ & (~before | (ntx != tx) | (nty != ty))
        dirty.append(cells[moved | (~occ & before)])
    return torch.cat(dirty), entries


def _count_beams(maps: TileMaps, free_idx, free_beams, hit_idx, q, fullness: float):
    """``count: beam`` (GMapping): ``free_idx (P, F)`` logical cells of the free samples,
    ``free_beams (F,)`` their beams; a beam's consecutive samples in one cell are one crossing.
    Returns what ``_count_scan`` returns."""
    beam = free_beams.to(free_idx.device)
    repeat = torch.zeros_like(free_idx, dtype=torch.bool)
    repeat[:, 1:] = (free_idx[:, 1:] == free_idx[:, :-1]) & (beam[1:] == beam[:-1])[None, :]
    crossed = free_idx[~repeat]
    every = torch.cat([crossed, hit_idx])
    tiles = every >> CELL_BITS
    entries = unique_entries(tiles, maps.table.numel())
    maps.make_private(entries)
    cells, inv = distinct(every, entries, maps.table.numel(), inverse=True, tiles=(tiles,))
    phys = maps.physical(cells)
    U = cells.shape[0]
    dev = every.device
    n_visit = torch.zeros(U, dtype=torch.int32, device=dev)
    n_visit.scatter_add_(0, inv, torch.ones_like(inv, dtype=torch.int32))
    hit_inv = inv[crossed.shape[0] :]
    n_hit = torch.zeros(U, dtype=torch.int32, device=dev)
    n_hit.scatter_add_(0, hit_inv, torch.ones_like(hit_inv, dtype=torch.int32))
    sums = torch.zeros(U, 2, dtype=torch.int32, device=dev)
    sums.index_add_(0, hit_inv, q)
    flat = maps.tiles.view(-1)
    v, h, has, tx, ty = unpack(take(flat, phys))
    before = is_occupied(v, h, fullness)
    vv, hh = saturate(v + n_visit, h + n_hit)
    occ = is_occupied(vv, hh, fullness)
    hit = n_hit > 0
    if maps.acc is not None:
        # GMapping's PointAccumulator: every beam's hit adds its position and one to the count;
        # any occupied cell (it has hits, so a count) targets its own mean.
        acc_s, acc_n = accumulate(maps, phys, sums, n_hit)
        ntx, nty = acc_target(acc_s[:, 0], acc_n), acc_target(acc_s[:, 1], acc_n)
        adopt = occ
    else:
        mean = torch.div(sums, n_hit.clamp(min=1)[:, None], rounding_mode="trunc")
        weight = torch.minimum(n_hit, hh)
        safe = hh.clamp(min=1)
        ntx = torch.where(before, moved_mean(tx, mean[:, 0], weight, safe), mean[:, 0])
        nty = torch.where(before, moved_mean(ty, mean[:, 1], weight, safe), mean[:, 1])
        adopt = occ & hit  # an occupied cell hit this scan moves its mean
    ntx, nty = torch.where(adopt, ntx, tx), torch.where(adopt, nty, ty)
    put(flat, phys, pack(vv, hh, has | adopt, ntx, nty))
    moved = adopt & (~before | (ntx != tx) | (nty != ty))
    return cells[moved | (before & ~occ)], entries


def recompute_targets(
    maps: TileMaps,
    geom: MapGeometry,
    changed: torch.Tensor,
    table: FieldTable,
    fullness: float,
    by_centres: bool = True,
) -> torch.Tensor:
    """Every non-occupied cell in the window of a ``changed (D,)`` cell (logical indices) takes as
    its target the mean hit point of the occupied cell in its own window nearest to it (none if
    there is none): nearest by ``target_key``. Occupied cells keep their own mean. Returns the
    table entries whose tiles it wrote (sorted int64, maybe empty)."""
    offs = table.offsets.to(changed.device)
    window = window_cells(changed, offs, geom).reshape(-1)
    size = maps.table.numel()
    tiles = window >> CELL_BITS
    cells = distinct(window, unique_entries(tiles, size), size, tiles=(tiles,))
    v, h, *_ = unpack(maps.read(cells))
    free = ~is_occupied(v, h, fullness)
    cells = cells[free]
    if not cells.numel():
        return cells
    found, tx, ty = nearest_targets(maps, geom, cells, offs, fullness, by_centres)
    # Reads above see the maps before any of these writes (targets depend on occupancy only).
    written = unique_entries(cells >> CELL_BITS, maps.table.numel())
    maps.make_private(written)
    flat = maps.tiles.view(-1)
    phys = maps.physical(cells)
    v, h = counts(take(flat, phys))
    put(flat, phys, pack(v, h, found, tx, ty))
    return written


def nearest_targets(
    maps: TileMaps,
    geom: MapGeometry,
    cells: torch.Tensor,
    offs: torch.Tensor,
    fullness: float,
    by_centres: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The target each of ``cells (M,)`` (logical) takes from its window ``offs (O, 2)``:
    ``(found (M,) bool, tx (M,), ty (M,) int32)``, the mean hit point of the occupied cell
    nearest by ``target_key`` (0 where there is none)."""
    nq = window_cells(cells, offs, geom)  # (O, M)
    # One offset per table entry (``read_offsets``) reads the window words with two gathers
    # and no mask: fewer passes than ``TileMaps.read``'s, for this many reads.
    w = take(maps.tiles.view(-1), take(maps.read_offsets(), nq >> CELL_BITS).add_(nq))
    qtx, qty = target_units(w)
    occupied = is_occupied(*counts(w), fullness)
    dx, dy = offs[:, 0, None], offs[:, 1, None]  # (O, 1)
    vx = dx.to(torch.int32) * SUBCELL + qtx
    vy = dy.to(torch.int32) * SUBCELL + qty
    # The key with the window position below it: the smallest is the nearest target, the
    # first of equal keys in window order winning, as in GMapping's scan order. One int32
    # minimum along the window finds it: an argmin there, or an int64 minimum, has no
    # vectorised CPU kernel. On a (9, 19k) window, one MIT CSAIL scan's: argmin 2.5-4.7 ms,
    # an int64 minimum 4.6 ms, this int32 one 0.03 ms.
    bits = max(1, (offs.shape[0] - 1).bit_length())
    order = torch.arange(offs.shape[0], dtype=torch.int32, device=offs.device)[:, None]
    packed = (target_key(dx, dy, vx, vy, by_centres) << bits) | order
    best = packed.masked_fill_(~occupied, NO_TARGET).amin(dim=0)
    found = best != NO_TARGET
    pick = (best & ((1 << bits) - 1)).to(torch.int64)[None]  # (1, M)
    tx = vx.gather(0, pick)[0]
    zero = torch.zeros_like(tx)
    return found, torch.where(found, tx, zero), torch.where(found, vy.gather(0, pick)[0], zero)


# Ranks a candidate target: centre distance (cells^2, at most 2 * 3^2) above, the mean-hit
# distance (1/SUBCELL units squared, below 2 * (3.5 * SUBCELL)^2 < 2^16) below.
KEY_SHIFT = 16
# Above every key, also with a window position of up to 6 bits (49 cells) packed below it (a
# key is under (2 * 3^2 + 1) << KEY_SHIFT < 2^21), and with its own low bits zero: it reads as
# window position 0.
NO_TARGET = 1 << 30


def target_key(dx, dy, vx, vy, by_centres: bool) -> torch.Tensor:
    """The order in which the match field picks among occupied cells at cell offsets ``(dx, dy)``
    whose mean hit points lie at ``(vx, vy)`` (1/SUBCELL units from the cell's centre): by mean-hit
    distance (GMapping), or, for ``match_target: centres``, by the cell-centre distance the score
    uses, ties by mean-hit distance. Smaller is nearer; int32."""
    mean_d2 = (vx * vx + vy * vy).to(torch.int32)
    if not by_centres:
        return mean_d2
    centre_d2 = (dx * dx + dy * dy).to(torch.int32)
    return (centre_d2 << KEY_SHIFT) + mean_d2


def rebuild_targets(
    dense_words: torch.Tensor, table: FieldTable, fullness: float, by_centres: bool = True
) -> torch.Tensor:
    """Reference: the targets of one dense ``(H, W)`` map recomputed from scratch (occupied cells
    keep theirs), as ``(has (H, W) bool, tx, ty (H, W) int32)``. For tests."""
    v, h, has, tx, ty = unpack(dense_words)
    occ = is_occupied(v, h, fullness)
    H, W = dense_words.shape
    best = torch.full((H, W), NO_TARGET, dtype=torch.int32, device=dense_words.device)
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
        key = target_key(torch.tensor(dx), torch.tensor(dy), cvx, cvy, by_centres)
        d2 = torch.where(o, key, torch.full_like(cvx, NO_TARGET))
        better = d2 < best
        best = torch.where(better, d2, best)
        bx = torch.where(better, cvx, bx)
        by = torch.where(better, cvy, by)
    found = best < NO_TARGET
    return (torch.where(occ, has, found), torch.where(occ, tx, bx), torch.where(occ, ty, by))
