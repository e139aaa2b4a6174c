"""The map cell and the map layout: GMapping's counts and a mean-hit match field, in tiles.

A particle's map is ``int32`` words in 32x32-cell tiles, addressed per map by ``flat_index``
(tile-major: ``(tile row * TW + tile column) * 1024 + row in tile * 32 + column in tile``); the
tiles themselves live copy-on-write in one pool shared by every particle of every trial
(``slam_ann.grid.pool``). Each word holds, from the top bit down::

    bits 31..24  visits  (0..255)  beams that crossed or ended in the cell this far
    bits 23..20  hits    (0..15)   beams that ended in the cell
    bit  16      target            the word holds a target point (below)
    bits 15..8   tx      (int8)    target point - cell centre, x, in 1/32 cell
    bits  7..0   ty      (int8)    ... y

The layout constants below are the only place these numbers live: the C kernels are compiled
with them (``slam_ann.rbpf.native.layout_defines``) and report back what they were built with,
which a test compares.

Occupancy is GMapping's ``hits / visits`` (unknown while ``visits == 0``); counts saturate by
halving both, which keeps the ratio. The target is what GMapping's scan matcher searches for at
every beam endpoint (``ScanMatcher::score``): an *occupied* cell (``hits/visits >
fullness_threshold``) holds its own mean hit point; any other cell holds the mean hit point of the
occupied cell in its ``(2k+1)^2`` window nearest to its centre, or no target. A beam endpoint
``p`` then scores ``exp(-|p - target|^2 / sigma)`` with one lookup, and the mean hit points give
the sub-cell precision GMapping gets from them.

GMapping's own mean (``match_target: gmapping_mean``, its ``PointAccumulator``) adds to every pool
row an accumulator plane ``acc (1024, 3)`` int32 per tile: ``(sum x, sum y, n)`` of the hits in
1/2^ACC_SHIFT cell from the cell's centre. The word's target still picks the cell; scoring reads
the point from the accumulator of the occupied cell it names. How close that is to GMapping's
float mean: docs/slam.md.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import NamedTuple

import torch

# 32 x 32 cells of 4 bytes: a tile is one 4 KiB memory page, the unit the CPU pool leaves
# unallocated until written (lazily zeroed memory) and the unit copy on write copies; GMapping
# shares patches of the same size.
TILE_SHIFT = 5
TILE = 1 << TILE_SHIFT  # cells per tile side
TILE_CELLS = TILE * TILE
# Counts on top, so reading the occupancy needs only the word's top bytes (occupancy() below);
# the target in the low 16 bits, one signed byte per axis.
VISITS_SHIFT = 24
HITS_SHIFT = 20
TARGET_SHIFT = 16
TARGET_BIT = 1 << TARGET_SHIFT
TX_SHIFT = 8  # tx byte; ty is the low byte
BYTE = 0xFF
TARGET_FIELDS = TARGET_BIT | 0xFFFF  # the target bit and both target bytes
SIGN_BIT = 0x80  # of a target byte: (b ^ 0x80) - 0x80 sign-extends it
# 8 bits of visits and 4 of hits: when either would overflow both halve, which keeps their ratio
# (the occupancy) and leaves room in the word for a target.
MAX_VISITS = 255
MAX_HITS = 15
# Targets in 1/32 cell: 8 signed bits reach +-4 cells, enough for a window of k <= 3 plus the
# half cell to the target point.
SUBCELL_SHIFT = 5
SUBCELL = 1 << SUBCELL_SHIFT  # target units per cell
# A point inside a cell quantises to [-SUBCELL/2, SUBCELL/2 - 1] units from its centre (the top
# half unit folds down), so ``target_cell`` maps every target of a cell to that cell: +SUBCELL/2
# would read as the next cell over (1/64 of a cell per axis, a +x/+y bias).
Q_MIN, Q_MAX = -(SUBCELL // 2), SUBCELL // 2 - 1
# All-zero is the empty cell, so a never-written tile reads as empty from a shared zero page.
EMPTY_WORD = 0
# Accumulator plane (match_target: gmapping_mean): (sum x, sum y, n) int32 per cell.
ACC_FIELDS = 3
ACC_SHIFT = 16  # hit positions in 1/2^16 cell from the cell's centre: [-2^15, 2^15 - 1]
ACC_HALF = 1 << (ACC_SHIFT - 1)
# Hits a cell keeps before sums and count halve together: |sum| <= n * 2^15 < 2^31 stays int32.
ACC_MAX = (1 << 16) - 1


def signed_byte(b: torch.Tensor) -> torch.Tensor:
    """Sign-extend the low byte of ``b`` (int tensor) to a value in [-128, 127]."""
    return ((b & BYTE) ^ SIGN_BIT) - SIGN_BIT


def target_units(words: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(tx, ty)``: a word's target offset in 1/SUBCELL cell (int tensors of the words' shape)."""
    return signed_byte(words >> TX_SHIFT), signed_byte(words)


def target_cell(t: torch.Tensor) -> torch.Tensor:
    """Which cell (offset from the word's own, per axis) a target offset ``t`` in 1/SUBCELL units
    lies in: round to nearest, with a cell's range ``[Q_MIN, Q_MAX]`` exactly its own."""
    return (t + SUBCELL // 2) >> SUBCELL_SHIFT


def tiles_for(width: int, height: int) -> tuple[int, int]:
    """``(TW, TH)``: tiles covering a ``width x height`` cell grid."""
    return (width + TILE - 1) >> TILE_SHIFT, (height + TILE - 1) >> TILE_SHIFT


def flat_index(ix: torch.Tensor, iy: torch.Tensor, tiles_x: int) -> torch.Tensor:
    """Word index inside one map of the cell ``(ix, iy)`` (int64 tensors)."""
    # Tile-major: the words of one tile are contiguous, so a map's row of the tile table names
    # whole pages and copy on write moves 4 KiB blocks.
    tile = (iy >> TILE_SHIFT) * tiles_x + (ix >> TILE_SHIFT)
    return (tile << (2 * TILE_SHIFT)) | ((iy & (TILE - 1)) << TILE_SHIFT) | (ix & (TILE - 1))


def take(src: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``src[index]`` for a 1-D ``src`` and an integer ``index`` of any shape: ``index_select``
    on the flattened index, which on the CPU runs several times faster than advanced indexing
    for the random reads of map words (measured on 260k reads: 0.9 ms against 8 ms)."""
    if torch.compiler.is_compiling():
        # Inductor fuses an indexed load of the index's own shape into its consumers; from the
        # flattened index_select it would recover every dimension of the result by integer
        # division, per element (measured on the climb: 20 times slower than eager).
        return src[index]
    return src.index_select(0, index.reshape(-1)).view(index.shape)


def put(dst: torch.Tensor, index: torch.Tensor, values: torch.Tensor) -> None:
    """``dst[index] = values`` (in place) for a 1-D ``dst`` and an int64 ``index`` of ``values``'
    shape, by ``scatter_``: on the CPU some 8 times faster than advanced-index assignment for the
    map update's random writes (600k int32 words: 1.4 ms against 11 ms). Entries that repeat an
    index must carry equal values (the map update's do: they read the same word before any
    write), so the result does not depend on which write lands last, on any device."""
    dst.scatter_(0, index.reshape(-1), values.reshape(-1))


def axis_cells(width: int, tiles_x: int, height: int, device=None, dtype=torch.int64):
    """``(xcells (W,), ycells (H,))``: the column's and the row's parts of ``flat_index``, whose
    bit fields do not overlap, so ``flat_index(ix, iy) == xcells[ix] + ycells[iy]``: two gathers
    instead of ten integer operations per read. ``dtype`` is the index arithmetic of every read
    (``slam_ann.rbpf.likelihood.corner_reads``): int32 runs several times faster than int64 on
    the CPU (memory bound) and is exact while the pool holds fewer than 2^31 words
    (``slam_ann.rbpf.likelihood.index_dtype``)."""
    ix = torch.arange(width, dtype=torch.int64, device=device)
    iy = torch.arange(height, dtype=torch.int64, device=device)
    zero_x, zero_y = torch.zeros_like(ix[:1]), torch.zeros_like(iy[:1])
    xcells = flat_index(ix, zero_x.expand_as(ix), tiles_x)
    ycells = flat_index(zero_y.expand_as(iy), iy, tiles_x)
    return xcells.to(dtype), ycells.to(dtype)


class CellAxes(NamedTuple):
    """What every read of a grid needs besides the pool, built once per grid (``cell_axes``).

    ``cells (W + H,)``: ``axis_cells``'s two tables end to end, so the corners' column and row
    parts come from one gather; ``corners (2, 2)``: the index of corner offset ``o`` (0, 1) on
    axis ``a`` (x, y) in ``cells`` is ``cell + corners[o, a]``; ``upper (2,)`` float32: the
    highest low corner on each axis (``W - 2``, ``H - 2``), ``lower (2,)`` zeros. Tensors, so
    one operation clamps or offsets both axes at once; ``size`` ``(W, H)`` on the host, for
    ``clamp_planes``."""

    cells: torch.Tensor
    corners: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    size: tuple[int, int] = (0, 0)


def cell_axes(width: int, tiles_x: int, height: int, device=None, dtype=torch.int64) -> CellAxes:
    """``CellAxes`` of a ``width x height`` grid of ``tiles_x`` tiles per row; ``dtype`` as
    ``axis_cells``."""
    xcells, ycells = axis_cells(width, tiles_x, height, device, dtype)
    corners = torch.tensor([[0, width], [1, width + 1]], dtype=dtype, device=device)
    upper = torch.tensor([width - 2, height - 2], dtype=torch.float32, device=device)
    lower = torch.zeros_like(upper)
    return CellAxes(torch.cat([xcells, ycells]), corners, lower, upper, (width, height))


def clamp_planes(x: torch.Tensor, axes: CellAxes, low: int, high: int) -> torch.Tensor:
    """``x (2, ...)`` float32 (x plane, y plane) clamped, plane ``a``, to
    ``[low, size[a] - 2 + high]`` (``axes.lower + low`` and ``axes.upper + high``). Eager on the
    CPU it clamps each plane in place between host numbers (``x`` is then overwritten): half the
    time of one clamp between broadcast tensor bounds (130k floats: 73 us against 146 us);
    compiled, or on a device whose graphs capture the bounds as tensors, it is that clamp."""
    if x.device.type == "cpu" and not torch.compiler.is_compiling() and axes.size[0] > 0:
        for a in range(2):
            x[a].clamp_(float(low), float(axes.size[a] - 2 + high))
        return x
    dims = x.dim() - 1
    return torch.clamp(x, planes(axes.lower + low, dims), planes(axes.upper + high, dims))


def planes(t: torch.Tensor, dims: int) -> torch.Tensor:
    """``t (..., 2)`` or ``(2, 2)`` as a leading-plane tensor broadcasting over ``dims`` more
    trailing dimensions."""
    return t.view(*t.shape, *([1] * dims))


def unpack(words: torch.Tensor):
    """``(visits, hits, has_target, tx, ty)`` int32 tensors of the words' shape."""
    w = words.to(torch.int32)
    visits = (w >> VISITS_SHIFT) & BYTE
    hits = (w >> HITS_SHIFT) & MAX_HITS
    has = (w & TARGET_BIT) != 0
    tx, ty = target_units(w)
    return visits, hits, has, tx, ty


def counts(words: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(visits, hits)`` int32 of int32 ``words``: ``unpack``'s first two, without decoding the
    target."""
    return (words >> VISITS_SHIFT) & BYTE, (words >> HITS_SHIFT) & MAX_HITS


def with_counts(words: torch.Tensor, visits: torch.Tensor, hits: torch.Tensor) -> torch.Tensor:
    """int32 ``words`` with their counts replaced by ``visits``/``hits`` (in range) and the target
    kept: ``pack(visits, hits, *unpack(words)[2:])``, in four operations fewer than that."""
    # Only the visits go through int64: at 128 and above they shift into bit 31, which an int32
    # shift would overflow; the cast back wraps to the word's bit pattern.
    top = (visits.to(torch.int64) << VISITS_SHIFT).to(torch.int32)
    return top | (hits.to(torch.int32) << HITS_SHIFT) | (words & TARGET_FIELDS)


def pack(visits, hits, has, tx, ty) -> torch.Tensor:
    """Inverse of ``unpack`` (in-range integer inputs, ``has`` bool) -> int32 words."""
    target = (has.to(torch.int32) << TARGET_SHIFT) | ((tx.to(torch.int32) & BYTE) << TX_SHIFT)
    return with_counts(target | (ty.to(torch.int32) & BYTE), visits, hits)


def is_occupied(
    visits: torch.Tensor, hits: torch.Tensor, fullness_threshold: float
) -> torch.Tensor:
    """GMapping's test ``hits / visits > fullness_threshold`` (unknown cells are not occupied)."""
    # Compared as hits > threshold * visits, not as a ratio: no division, and no NaN for 0 / 0.
    return (visits > 0) & (hits.to(torch.float32) > fullness_threshold * visits.to(torch.float32))


def dense(
    words: torch.Tensor, width: int, height: int, tiles: tuple[int, int, int, int] | None = None
) -> torch.Tensor:
    """One map's tiled words ``(TH*TW*1024,)`` as a dense ``(H, W)`` grid (row 0 = bottom); with
    ``tiles = (tx0, ty0, tx1, ty1)`` only that block of tiles, ``((ty1-ty0)*32, (tx1-tx0)*32)``."""
    tw, th = tiles_for(width, height)
    # (tile row, tile column, row in tile, column in tile) -> (row, column): one permute, and the
    # reshape copies once; the grid's last partial tiles are cut off at the end.
    blocks = words.view(th, tw, TILE, TILE)
    if tiles is not None:
        tx0, ty0, tx1, ty1 = tiles
        blocks = blocks[ty0:ty1, tx0:tx1]
        return blocks.permute(0, 2, 1, 3).reshape((ty1 - ty0) * TILE, (tx1 - tx0) * TILE)
    grid = blocks.permute(0, 2, 1, 3).reshape(th * TILE, tw * TILE)
    return grid[:height, :width]


def from_dense(grid: torch.Tensor) -> torch.Tensor:
    """Inverse of ``dense``: ``(H, W)`` int32 words -> tiled ``(TH*TW*1024,)`` (zero padded)."""
    height, width = grid.shape
    tw, th = tiles_for(width, height)
    padded = torch.zeros(th * TILE, tw * TILE, dtype=grid.dtype, device=grid.device)
    padded[:height, :width] = grid
    return padded.view(th, TILE, tw, TILE).permute(0, 2, 1, 3).reshape(-1).contiguous()


def occupancy(
    words: torch.Tensor, width: int, height: int, tiles: tuple[int, int, int, int] | None = None
) -> torch.Tensor:
    """``(H, W)`` occupancy probability ``hits / visits`` (float32, NaN where never visited), or
    of the block ``tiles`` (see ``dense``).

    Reads the count bytes in place (little-endian: byte 3 of a word is visits, the top nibble of
    byte 2 is hits), so no full-size integer copy of the map is made.
    """
    if sys.byteorder == "little":
        b = words.view(torch.uint8).view(-1, 4)
        v_bytes = b[:, VISITS_SHIFT // 8].contiguous()  # visits fill the top byte
        h_bytes = (b[:, HITS_SHIFT // 8] >> (HITS_SHIFT % 8)).contiguous()
    else:
        v_bytes = ((words >> VISITS_SHIFT) & BYTE).to(torch.uint8)
        h_bytes = ((words >> HITS_SHIFT) & MAX_HITS).to(torch.uint8)
    visits = dense(v_bytes, width, height, tiles).to(torch.float32)
    hits = dense(h_bytes, width, height, tiles).to(torch.float32)
    return hits.div_(visits).masked_fill_(visits == 0, float("nan"))


@dataclass(frozen=True)
class FieldTable:
    """The match-field window for one ``kernel_size`` and the per-beam scoring constants.

    ``offsets (O, 2)`` int64 ``(dx, dy)`` of the window in GMapping's scan order;
    ``score_scale`` and ``loglik_scale`` turn a squared distance in cells^2 into GMapping's
    ``-|mu|^2 / sigma`` and ``-|mu|^2 / lsigma``; ``null_loglik`` is its ``-0.5 / lsigma`` for a
    beam with no target.
    """

    offsets: torch.Tensor
    score_scale: float
    loglik_scale: float
    null_loglik: float


def field_table(
    kernel_size: int, resolution: float, sigma: float, lsigma: float, null_likelihood: float = -0.5
) -> FieldTable:
    """Build the window and scoring constants (``kernel_size`` <= 3 fits the 8-bit target)."""
    k = int(kernel_size)
    if not 0 <= k <= 3:
        raise ValueError(f"kernel_size must be in 0..3 (the 8-bit target offsets), got {k}")
    # dx outer, dy inner: GMapping's order over the window (ScanMatcher::score's two loops).
    pairs = [(dx, dy) for dx in range(-k, k + 1) for dy in range(-k, k + 1)]
    # Distances are kept in cells; one squared cell size turns them into GMapping's m^2.
    cell2 = resolution * resolution
    return FieldTable(
        offsets=torch.tensor(pairs, dtype=torch.int64),
        score_scale=-cell2 / sigma,
        loglik_scale=-cell2 / lsigma,
        null_loglik=null_likelihood / lsigma,
    )


def window_radius(table: FieldTable) -> int:
    """``k``: the window's half-size in cells."""
    return int(table.offsets.abs().max()) if table.offsets.numel() else 0


def quantize(frac: torch.Tensor) -> torch.Tensor:
    """Sub-cell position ``frac`` in [0, 1) (cell units from the cell's low corner) -> the target
    offset from the centre in 1/SUBCELL cell, as int32 in ``[Q_MIN, Q_MAX]``; rounds half up (the
    top half unit, which would round to +SUBCELL/2 and read as the next cell, folds to Q_MAX)."""
    # floor(x + 0.5): round half up, the same rule in torch and in kernels.c (rint would round
    # half to even and differ at exact halves).
    q = torch.floor((frac - 0.5) * SUBCELL + 0.5).to(torch.int32)
    return q.clamp(Q_MIN, Q_MAX)


def acc_units(frac: torch.Tensor) -> torch.Tensor:
    """Sub-cell position ``frac`` (float32, cell units from the cell's low corner) -> its offset
    from the centre in 1/2^ACC_SHIFT cell, int32 in ``[-ACC_HALF, ACC_HALF - 1]`` (round half up;
    exact float32 steps: a power-of-two scale, a half added)."""
    x = ((frac - 0.5) * float(1 << ACC_SHIFT) + 0.5).clamp(-ACC_HALF, ACC_HALF - 1)
    return torch.floor(x).to(torch.int32)


def acc_target(sums: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """The target offset ``[Q_MIN, Q_MAX]`` (1/SUBCELL cell, int32) of the mean ``sums / n`` of
    accumulated ``acc_units`` (int tensors; ``n >= 1``): rounded half up, as ``quantize``."""
    # Integer rounding of sums / (n * step), all in int64: exact, so both backends pick the same
    # cell for the same accumulators.
    step = 1 << (ACC_SHIFT - SUBCELL_SHIFT)
    s, d = sums.to(torch.int64), n.to(torch.int64).clamp(min=1)
    q = torch.div(s + d * (step // 2), d * step, rounding_mode="floor")
    return q.clamp(Q_MIN, Q_MAX).to(torch.int32)


def acc_offset(sums: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """The mean ``sums / n`` as a float32 offset from the cell's centre in cells (``n`` 0 reads
    as 1): ``float(sum) / float(n)``, then the exact power-of-two scale, as kernels.c computes."""
    # The float32 division and power-of-two scale in the order kernels.c uses, so scores agree.
    mean = sums.to(torch.float32) / n.clamp(min=1).to(torch.float32)
    return mean * (1.0 / (1 << ACC_SHIFT))
