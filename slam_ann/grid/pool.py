"""Copy-on-write map tiles shared by every particle of every trial (GMapping's shared patches).

A particle owns only the 32x32-cell tiles it changed since its lineage split from the others, as
GMapping's particles share patches. ``TileMaps`` holds a batch of K trials x N particles
(``P = K * N`` maps):

- ``tiles (C + 1, 1024)`` int32: the pool, one 32x32 tile of cell words per row (word layout:
  ``slam_ann.grid.cells``); the match-field target bits live in the same words, so they are
  shared too. Row ``C`` is never handed out and stays zero: reads of a never-written tile go
  there (``read_offsets``), so a read is two gathers with no mask;
- ``table (P, TT)`` int32: per map and tile position (``TT = TH * TW``, row-major), the pool row
  holding it, ``NEVER_WRITTEN`` (-1) for a tile the map never wrote (it reads as empty cells);
- ``refcount (C,)`` int32: how many table entries point at each pool tile;
- ``acc (C + 1, 1024 * 3)`` int32 (row ``C`` zero, as for the tiles), only with
  ``accumulators`` (``match_target: gmapping_mean``): per pool row the cells' hit accumulators
  ``(sum x, sum y, n)`` (``slam_ann.grid.cells``), which travel with their row: copied on write,
  grown and trimmed with it (no other mode allocates it);
- ``free (C,)`` int32: a stack of released pool rows, and ``header`` (CPU int64): its depth, the
  first never-used row, the capacity and an error flag (shared with the C kernels).

A cell read is table -> tile -> word. A map writes a tile only when it owns it alone
(``refcount == 1``); otherwise it first copies it to a fresh row (copy on write). Resampling
gathers table rows and recounts references: no cell is copied. Growing the grid grows the tables,
not the tiles. Pool rows come from the free stack first, then from never-used rows; on CPU the
pool is lazily zeroed memory (``zero_words``), so never-used rows cost address space, not RAM.

Logical cell indices stay what they were for per-map tiled words: ``map * MW + flat_index(ix,
iy)`` with ``MW = TT * 1024``, so ``logical >> 10`` is the table entry and ``logical & 1023`` the
word inside the tile.
"""

from __future__ import annotations

import mmap

import numpy as np
import torch

from slam_ann.errors import SlamAnnError
from slam_ann.grid.cells import ACC_FIELDS, TILE_CELLS, TILE_SHIFT, take, tiles_for
from slam_ann.grid.spec import GridSpec

NEVER_WRITTEN = -1
TILE_BYTES = TILE_CELLS * 4
ACC_ROW = TILE_CELLS * ACC_FIELDS  # int32 per pool row of the accumulator plane
# header slots (int64, CPU), read and written by slam_ann/rbpf/native/kernels.c too
FREE_COUNT, NEXT_FRESH, CAPACITY, ERROR = range(4)
CELL_BITS = 2 * TILE_SHIFT  # logical index -> (table entry, word in tile)
# On CUDA the pool is real memory: start small and double (a CPU pool is address space only).
CUDA_INITIAL_TILES = 4096
# Released rows stay resident until reused. When more than this share of the rows ever used (and
# at least TRIM_MIN_ROWS) sit on the free stack, their pages go back to the OS (madvise): a
# resampling that drops many particles frees their private tiles at once (docs/benchmarks.md,
# "Memory").
TRIM_FREE_SHARE = 0.2
TRIM_MIN_ROWS = 1024


def zero_words(shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """A zeroed int32 tensor. On CPU it is an anonymous private mapping (``MAP_NORESERVE``): page
    aligned, so a 4 KiB tile is exactly one page, and pages nobody writes cost no RAM (an empty
    cell is the all-zero word, see ``slam_ann.grid.cells``)."""
    if device.type == "cpu":
        count = int(np.prod(shape))
        # MAP_NORESERVE: the address space of a pool sized for every particle owning every tile
        # is not committed swap; only pages written count against memory.
        flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | getattr(mmap, "MAP_NORESERVE", 0)
        buf = mmap.mmap(-1, max(1, count) * 4, flags=flags)
        words = torch.from_numpy(np.frombuffer(buf, dtype=np.int32, count=count).reshape(shape))
        words._slam_ann_mapping = buf  # for TileMaps.trim (the tensor keeps the buffer alive)
        return words
    return torch.zeros(shape, dtype=torch.int32, device=device)


def _mapping(words: torch.Tensor) -> mmap.mmap | None:
    """The anonymous mapping behind a CPU ``zero_words`` tensor (None on CUDA or without
    ``madvise``), for giving pages back."""
    base = getattr(words, "_slam_ann_mapping", None)
    return base if base is not None and hasattr(base, "madvise") else None


class TileMaps:
    """The maps of ``maps`` particles on one ``grid``, as copy-on-write tiles in one pool.

    ``capacity`` (pool rows) defaults to ``maps * TT`` on CPU (the address space per-particle
    maps would take; RAM follows the rows used) and to ``CUDA_INITIAL_TILES`` on CUDA.
    ``accumulators``: also keep the hit accumulator plane ``acc`` (``match_target:
    gmapping_mean``); otherwise ``acc`` is None and costs nothing.
    """

    def __init__(
        self,
        maps: int,
        grid: GridSpec,
        device: torch.device,
        capacity: int | None = None,
        accumulators: bool = False,
    ):
        self.device = torch.device(device)
        self.grid = grid
        tw, th = tiles_for(grid.width, grid.height)
        # Every map starts empty: no tile written, none allocated.
        self.table = torch.full((maps, tw * th), NEVER_WRITTEN, dtype=torch.int32, device=device)
        # On CPU the capacity can be the worst case (every map owning every tile): it is address
        # space only, so the pool never has to move during a run.
        if capacity is None:
            capacity = maps * tw * th if self.device.type == "cpu" else CUDA_INITIAL_TILES
        capacity = max(int(capacity), 64)
        self.tiles = zero_words((capacity + 1, TILE_CELLS), self.device)
        self._tiles_buffer = _mapping(self.tiles)
        self.acc = zero_words((capacity + 1, ACC_ROW), self.device) if accumulators else None
        self._acc_buffer = None if self.acc is None else _mapping(self.acc)
        self.refcount = zero_words((capacity,), self.device)
        self.free = zero_words((capacity,), self.device)
        # A CPU tensor even on CUDA: the counters are read by Python after every allocation and
        # by the C kernels through a pointer.
        self.header = torch.zeros(4, dtype=torch.int64)
        self.header[CAPACITY] = capacity
        self.peak_tiles = 0
        self.peak_live = 0
        # Scans written so far: every kernels' ``integrate`` counts one, so what is derived from
        # the words (the tensor kernels' score plane, ``slam_ann.rbpf.plane``) can tell whether
        # it has seen every write.
        self.version = 0

    # ------------------------------------------------------------------ geometry
    @property
    def maps(self) -> int:
        """P: maps (particles of all trials)."""
        return int(self.table.shape[0])

    @property
    def tiles_x(self) -> int:
        """TW: tiles per grid row."""
        return tiles_for(self.grid.width, self.grid.height)[0]

    @property
    def tiles_y(self) -> int:
        """TH: tile rows."""
        return tiles_for(self.grid.width, self.grid.height)[1]

    @property
    def tiles_per_map(self) -> int:
        """TT: tile positions per map."""
        return int(self.table.shape[1])

    @property
    def map_words(self) -> int:
        """MW: logical words per map (``TT * 1024``)."""
        return self.tiles_per_map * TILE_CELLS

    @property
    def capacity(self) -> int:
        """C: pool rows allocated (address space on CPU)."""
        return int(self.header[CAPACITY])

    @property
    def free_count(self) -> int:
        """Released rows waiting on the free stack."""
        return int(self.header[FREE_COUNT])

    @property
    def next_fresh(self) -> int:
        """Rows ever used (the first never-used row)."""
        return int(self.header[NEXT_FRESH])

    # ------------------------------------------------------------------ reads
    def read(self, logical: torch.Tensor) -> torch.Tensor:
        """Words at ``logical`` int64 indices (any shape); never-written tiles read as 0."""
        t = take(self.table.view(-1), logical >> CELL_BITS).to(torch.int64)
        # Read row 0 for a never-written tile (a valid address) and mask it: no branch, so the
        # read is one gather on any device.
        w = take(self.tiles.view(-1), (t.clamp(min=0) << CELL_BITS) | (logical & (TILE_CELLS - 1)))
        return torch.where(t >= 0, w, torch.zeros_like(w))

    def read_offsets(self, dtype: torch.dtype = torch.int64) -> torch.Tensor:
        """``(P * TT,)`` for every table entry, the first word index in ``tiles.view(-1)`` of
        its tile (the zero row ``capacity`` for a never-written tile) less the entry's own first
        logical word (``entry * 1024``). With it a cell's word is
        ``tiles.view(-1)[logical + offsets[logical >> CELL_BITS]]`` and reads zero where the map
        never wrote, without a mask; likewise its accumulators, times ``ACC_FIELDS``. Valid until
        the next write, resampling or growth; ``dtype`` must hold ``(capacity + 1) * 1024`` and
        ``P * TT * 1024``."""
        t = self.table.view(-1)
        # The zero row is the pool's last: taken from the shape, not read from the header, so
        # a CUDA graph can capture this.
        rows = torch.where(t >= 0, t, self.tiles.shape[0] - 1).to(dtype)
        entry = torch.arange(t.numel(), dtype=dtype, device=t.device)
        return (rows - entry) * TILE_CELLS

    def read_acc(self, logical: torch.Tensor) -> torch.Tensor:
        """Accumulators ``(..., 3)`` int32 ``(sum x, sum y, n)`` of ``logical`` cells (needs
        ``accumulators``); never-written tiles read as 0."""
        t = self.table.view(-1)[logical >> CELL_BITS].to(torch.int64)
        base = ((t.clamp(min=0) << CELL_BITS) | (logical & (TILE_CELLS - 1))) * ACC_FIELDS
        k = torch.arange(ACC_FIELDS, device=logical.device)
        a = self.acc.view(-1)[base[..., None] + k]
        return torch.where(t[..., None] >= 0, a, torch.zeros_like(a))

    def map_acc(self, p: int) -> torch.Tensor:
        """Map ``p``'s accumulators ``(TT * 1024, 3)`` in per-map tile order (empty tiles 0)."""
        tab = self.table[p].to(torch.int64)
        out = torch.zeros(tab.shape[0], ACC_ROW, dtype=torch.int32, device=self.device)
        sel = torch.nonzero(tab >= 0).flatten()
        out[sel] = self.acc[tab[sel]]
        return out.view(-1, ACC_FIELDS)

    def physical(self, logical: torch.Tensor) -> torch.Tensor:
        """Pool word indices of ``logical`` cells whose tiles this map owns (after
        ``make_private``)."""
        # Only the entries asked for are read (not read_offsets' whole table: at K x N = 1000 the
        # table is millions of entries and a map update asks for a few of them).
        t = take(self.table.view(-1), logical >> CELL_BITS).to(torch.int64)
        return (t << CELL_BITS) | (logical & (TILE_CELLS - 1))

    def map_tiles(self, p: int, box: tuple[int, int, int, int] | None = None) -> torch.Tensor:
        """Map ``p``'s tiled words ``(TT * 1024,)`` as per-map storage lays them out (empty tiles
        zero), or with ``box = (tx0, ty0, tx1, ty1)`` the words of that block of tiles,
        ``((ty1-ty0) * (tx1-tx0) * 1024,)`` (block rows of tiles, as ``cells.dense`` reads)."""
        tab = self.table[p].view(self.tiles_y, self.tiles_x)
        if box is not None:
            tx0, ty0, tx1, ty1 = box
            tab = tab[ty0:ty1, tx0:tx1]
        tab = tab.reshape(-1).to(torch.int64)
        out = torch.zeros(tab.shape[0], TILE_CELLS, dtype=torch.int32, device=self.device)
        sel = torch.nonzero(tab >= 0).flatten()
        out[sel] = self.tiles[tab[sel]]
        return out.view(-1)

    def written(self, p: int) -> torch.Tensor:
        """``(TH, TW)`` bool: tile positions map ``p`` has written."""
        return (self.table[p] >= 0).view(self.tiles_y, self.tiles_x)

    # ------------------------------------------------------------------ writes
    def reserve(self, rows: int) -> None:
        """Make sure ``rows`` more pool rows can be handed out without growing (the C kernels
        allocate inside a parallel loop and cannot move the pool)."""
        # Free rows come from the stack and from the never-used tail of the pool.
        available = self.free_count + self.capacity - self.next_fresh
        if available < rows:
            need = self.next_fresh + rows - self.free_count
            self._grow_pool(max(2 * self.capacity, need))

    def make_private(self, entries: torch.Tensor) -> None:
        """Copy on write: after this, every table entry in ``entries (M,)`` (unique int64 indices
        into ``table.view(-1)``) points at a pool row its map owns alone. A never-written tile
        gets a zeroed row; a shared one is copied and its count dropped (released at 0)."""
        tf = self.table.view(-1)
        t = tf[entries].to(torch.int64)
        held = t >= 0
        counts = torch.where(
            held, self.refcount[t.clamp(min=0)], torch.zeros_like(t, dtype=torch.int32)
        )
        # A tile the map owns alone (refcount 1) is written in place; only a never-written or a
        # shared one needs a row of its own.
        need = torch.nonzero(~held | (counts > 1)).flatten()
        if need.numel() == 0:
            return
        sel, old = entries[need], t[need]
        new = self._allocate(int(sel.numel()))
        had = old >= 0
        rows = self.tiles[old.clamp(min=0)]
        self.tiles[new] = torch.where(had[:, None], rows, torch.zeros_like(rows))
        if self.acc is not None:
            arows = self.acc[old.clamp(min=0)]
            self.acc[new] = torch.where(had[:, None], arows, torch.zeros_like(arows))
        tf[sel] = new.to(torch.int32)
        self.refcount[new] = 1
        # The shared rows this map stopped naming lose one reference; a row whose last holder
        # left (another map copied it away in the same call) goes back on the free stack.
        dropped = old[had]
        if dropped.numel():
            self.refcount.index_add_(0, dropped, torch.full_like(dropped, -1, dtype=torch.int32))
            gone = torch.unique(dropped[self.refcount[dropped] == 0])
            self._release(gone)
        self._note_peak()

    def _allocate(self, n: int) -> torch.Tensor:
        """``(n,)`` int64 pool rows: the free stack's top first, then never-used rows."""
        # Released rows first, so the pool's high-water mark grows only when none is left.
        fc, nf = self.free_count, self.next_fresh
        take = min(n, fc)
        rest = n - take
        if nf + rest > self.capacity:
            self._grow_pool(max(2 * self.capacity, nf + rest))
        popped = self.free[fc - take : fc].to(torch.int64)
        fresh = torch.arange(nf, nf + rest, dtype=torch.int64, device=self.device)
        self.header[FREE_COUNT] = fc - take
        self.header[NEXT_FRESH] = nf + rest
        return torch.cat([popped, fresh])

    def _release(self, rows: torch.Tensor) -> None:
        """Push released pool ``rows`` (unique) on the free stack."""
        m, fc = int(rows.numel()), self.free_count
        if m:
            self.free[fc : fc + m] = rows.to(torch.int32)
            self.header[FREE_COUNT] = fc + m

    def _grow_pool(self, capacity: int) -> None:
        """Move the pool to ``capacity`` rows (only the rows ever used are copied)."""
        nf, fc = self.next_fresh, self.free_count
        tiles = zero_words((capacity + 1, TILE_CELLS), self.device)
        refcount = zero_words((capacity,), self.device)
        free = zero_words((capacity,), self.device)
        acc = None if self.acc is None else zero_words((capacity + 1, ACC_ROW), self.device)
        # Chunked, so a CPU copy never holds a second full copy of a large intermediate.
        chunk = 1 << 14
        for a in range(0, nf, chunk):
            b = min(nf, a + chunk)
            tiles[a:b] = self.tiles[a:b]
            if acc is not None:
                acc[a:b] = self.acc[a:b]
        refcount[:nf] = self.refcount[:nf]
        free[:fc] = self.free[:fc]
        self.tiles, self.refcount, self.free = tiles, refcount, free
        self._tiles_buffer = _mapping(self.tiles)
        if acc is not None:
            self.acc, self._acc_buffer = acc, _mapping(acc)
        self.header[CAPACITY] = capacity

    def check(self) -> None:
        """Raise if a C kernel reported that the pool ran out (``reserve`` was too small)."""
        if int(self.header[ERROR]):
            raise SlamAnnError(
                f"internal error: the map tile pool ({self.capacity} tiles) ran out during a map "
                "update; please report this with the log and config"
            )

    # ------------------------------------------------------------------ resampling, growth
    def gather(self, idx: torch.Tensor) -> None:
        """Resample: map ``n`` of trial ``k`` becomes map ``idx[k, n]`` of the same trial
        (``idx (K, N)`` int64, ``K * N == P``). Only tables move; tiles stay where they are."""
        K, N = idx.shape
        TT = self.tiles_per_map
        # A copied particle's table row names the same pool rows as its parent's: the tiles are
        # shared until one of them writes (copy on write), as GMapping's patches are.
        tab = self.table.view(K, N, TT)
        # Into the table it replaces, so the table keeps its address (a captured map update
        # writes it in place: slam_ann.rbpf.graphs).
        self.table.copy_(torch.gather(tab, 1, idx[..., None].expand(K, N, TT)).reshape(K * N, TT))
        self.recount()

    def recount(self) -> None:
        """Rebuild reference counts from the tables and the free stack from rows nobody holds."""
        nf = self.next_fresh
        # Counted from scratch rather than adjusted: after a gather any row may have gained or
        # lost holders. bincount over rows ever used (entry + 1, so NEVER_WRITTEN lands in bin 0),
        # on the int32 table: one temporary of the table's own size, not two of twice that.
        counts = torch.bincount(self.table.view(-1) + 1, minlength=nf + 1)
        self.refcount[:nf] = counts[1 : nf + 1].to(torch.int32)
        unused = torch.nonzero(counts[1 : nf + 1] == 0).flatten()
        self.header[FREE_COUNT] = 0
        self._release(unused)
        self._note_peak()
        if self.free_count > max(TRIM_MIN_ROWS, TRIM_FREE_SHARE * nf):
            self.trim()

    def retain(self, keep: torch.Tensor) -> None:
        """Keep only the maps ``keep (R,)`` (int64 map indices): every other map becomes empty
        (its table entries NEVER_WRITTEN), the rows no kept map holds go to the free stack, and
        their pages back to the OS. For the end of a run, when only the best particle of each
        trial is read: its maps are then built next to K maps' tiles, not next to the K * N
        maps' pool (docs/benchmarks.md, "Memory")."""
        drop = torch.ones(self.maps, dtype=torch.bool, device=self.device)
        drop[keep.to(self.device)] = False
        self.table[drop] = NEVER_WRITTEN
        self.recount()
        self.trim()

    def trim(self) -> int:
        """Give the pages of the rows on the free stack back to the OS (CPU pool only; they read
        as zeros afterwards and every reuse overwrites a row whole). Returns the rows trimmed."""
        buf = self._tiles_buffer
        fc = self.free_count
        if buf is None or fc == 0:
            return 0
        rows = np.sort(self.free[:fc].numpy().astype(np.int64))
        # contiguous runs of rows: one madvise call each
        breaks = np.nonzero(np.diff(rows) != 1)[0] + 1
        page = mmap.PAGESIZE
        planes = [(buf, TILE_BYTES)]
        if self._acc_buffer is not None:
            planes.append((self._acc_buffer, ACC_ROW * 4))
        for run in np.split(rows, breaks):
            for plane, row_bytes in planes:
                # madvise takes whole pages: only the pages a run of free rows covers entirely
                start = -(-int(run[0]) * row_bytes // page) * page
                end = (int(run[-1]) + 1) * row_bytes // page * page
                if end > start:
                    plane.madvise(mmap.MADV_DONTNEED, start, end - start)
        return fc

    def regrid(self, grid: GridSpec, left: int, bottom: int) -> None:
        """Move to a larger ``grid`` that adds ``left`` / ``bottom`` tiles before the old ones
        (map growth): the tables grow, tiles are not touched."""
        tw, th = self.tiles_x, self.tiles_y
        ntw, nth = tiles_for(grid.width, grid.height)
        P = self.maps
        # The grid grows in whole tiles, so every old tile keeps its content and only moves in
        # the table; no cell is rewritten.
        table = torch.full((P, nth, ntw), NEVER_WRITTEN, dtype=torch.int32, device=self.device)
        table[:, bottom : bottom + th, left : left + tw] = self.table.view(P, th, tw)
        self.table = table.view(P, nth * ntw)
        self.grid = grid

    # ------------------------------------------------------------------ accounting
    def _note_peak(self) -> None:
        self.peak_tiles = max(self.peak_tiles, self.next_fresh)
        self.peak_live = max(self.peak_live, self.next_fresh - self.free_count)

    def stats(self) -> dict:
        """Memory accounting (plain types): pool rows used, live, shared, free; table entries
        written; peak bytes; and what per-particle maps would have held for comparison."""
        self._note_peak()
        nf = self.next_fresh
        rc = self.refcount[:nf]
        written = int((self.table >= 0).sum())
        table_bytes = self.table.numel() * 4
        row_bytes = TILE_BYTES + (0 if self.acc is None else ACC_ROW * 4)
        return {
            "maps": self.maps,
            "tiles_per_map": self.tiles_per_map,
            "pool_capacity_tiles": self.capacity,
            "pool_tiles_used": nf,
            "live_tiles": int((rc > 0).sum()),
            "shared_tiles": int((rc > 1).sum()),
            "free_tiles": self.free_count,
            "table_entries_written": written,
            "tile_bytes": row_bytes,
            "table_bytes": table_bytes,
            "peak_tiles": self.peak_tiles,
            "peak_live_tiles": self.peak_live,
            "peak_bytes": self.peak_tiles * row_bytes + table_bytes,
            # what the same maps take when every particle owns the tiles it has written
            "owned_equivalent_bytes": written * row_bytes,
        }


def tile_box_count(ix0: int, iy0: int, ix1: int, iy1: int, halo: int) -> int:
    """Tiles a cell box ``[ix0, ix1) x [iy0, iy1)`` grown by ``halo`` cells touches: the most one
    map can newly own after one scan (writes stay within the window of touched cells)."""
    # An upper bound, reserved before the C kernels run: they hand out rows inside a parallel
    # loop and cannot grow the pool there.
    tx = ((ix1 - 1 + halo) >> TILE_SHIFT) - ((ix0 - halo) >> TILE_SHIFT) + 1
    ty = ((iy1 - 1 + halo) >> TILE_SHIFT) - ((iy0 - halo) >> TILE_SHIFT) + 1
    return max(1, tx) * max(1, ty)
