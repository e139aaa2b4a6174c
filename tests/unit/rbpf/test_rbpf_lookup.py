"""The tensor scoring's shortcuts compute what the plain decoding computes: the per-axis parts of
the cell index, the per-word score table of ``match_target: centres``, int32 index arithmetic and
the bitmaps that find the tiles and cells a scan writes, and the map update's word edits."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from slam_ann.grid.cells import (
    axis_cells,
    cell_axes,
    field_table,
    flat_index,
    pack,
    put,
    unpack,
    with_counts,
)
from slam_ann.grid.occupancy import distinct, unique_entries
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.kernels import Kernels
from slam_ann.rbpf.likelihood import (
    centre_values,
    index_dtype,
    pose_scores,
    target_d2,
)
from slam_ann.rbpf.scan import prepare_scan
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.world import World, box

ANGLES = np.radians(np.arange(360.0))


@pytest.mark.parametrize("dtype", [torch.int32, torch.int64])
def test_axis_parts_add_up_to_the_flat_index(dtype):
    g = torch.Generator().manual_seed(0)
    width, height = 203, 77  # partial tiles on both axes
    tiles_x = (width + 31) // 32
    ix = torch.randint(0, width, (5000,), generator=g)
    iy = torch.randint(0, height, (5000,), generator=g)
    xcells, ycells = axis_cells(width, tiles_x, height, dtype=dtype)
    assert xcells.dtype == dtype and ycells.dtype == dtype
    got = (xcells[ix] + ycells[iy]).to(torch.int64)
    assert torch.equal(got, flat_index(ix, iy, tiles_x))
    # The joined table and its corner offsets give the same parts, the +1 corners included.
    axes = cell_axes(width, tiles_x, height, dtype=dtype)
    ix1, iy1 = ix.clamp(max=width - 2), iy.clamp(max=height - 2)
    for o in (0, 1):
        cx = axes.cells[ix1.to(dtype) + axes.corners[o, 0]]
        cy = axes.cells[iy1.to(dtype) + axes.corners[o, 1]]
        assert torch.equal(cx, xcells[ix1 + o]) and torch.equal(cy, ycells[iy1 + o])
    assert axes.upper.tolist() == [width - 2, height - 2]


def test_the_score_table_holds_the_decoded_value_of_every_word():
    # Random words, including ones without a target and offsets of both signs.
    table = field_table(1, 0.05, 0.05, 0.075)
    g = torch.Generator().manual_seed(3)
    w = torch.randint(-(2**31), 2**31 - 1, (20000,), dtype=torch.int64, generator=g)
    w = w.to(torch.int32)
    d2 = target_d2(None, None, None, None, w, False)
    has = (w & (1 << 16)) != 0
    for scale, is_score, none in (
        (table.score_scale, True, 0.0),
        (table.loglik_scale, False, table.null_loglik),
    ):
        lut = centre_values(scale, is_score, none)
        want = torch.where(has, torch.exp(scale * d2) if is_score else scale * d2, none)
        assert torch.equal(lut[(w & 0x1FFFF).to(torch.int64)], want)


def test_index_dtype_widens_only_past_two_to_the_31_words():
    small = torch.zeros(1024, dtype=torch.int32)
    big = torch.zeros(1, dtype=torch.int32).expand(2**31)  # no memory behind it
    assert index_dtype(small, small) is torch.int32
    assert index_dtype(big, small) is torch.int64
    assert index_dtype(small, big) is torch.int64


def test_unique_entries_equals_torch_unique():
    g = torch.Generator().manual_seed(1)
    e = torch.randint(0, 5000, (20000,), generator=g)
    assert torch.equal(unique_entries(e, 5000), torch.unique(e))
    assert unique_entries(e[:0], 5000).numel() == 0


def random_words(n: int, seed: int) -> torch.Tensor:
    """``n`` valid map words: every field over its whole range, visits past 127 included."""
    g = torch.Generator().manual_seed(seed)
    v = torch.randint(0, 256, (n,), generator=g, dtype=torch.int32)
    h = torch.randint(0, 16, (n,), generator=g, dtype=torch.int32)
    has = torch.rand(n, generator=g) < 0.5
    tx = torch.randint(-128, 128, (n,), generator=g, dtype=torch.int32)
    ty = torch.randint(-128, 128, (n,), generator=g, dtype=torch.int32)
    return pack(v, h, has, tx, ty), (v, h, has, tx, ty)


def test_pack_and_unpack_round_trip_every_field():
    words, fields = random_words(20000, 4)
    for got, want in zip(unpack(words), fields, strict=True):
        assert torch.equal(got, want)
    # The layout itself: visits in the top byte (bit 31 set from 128 up), hits below them.
    one = pack(*(torch.tensor([x]) for x in (200, 9, True, -3, 5)))
    want = (200 << 24) | (9 << 20) | (1 << 16) | ((-3 & 0xFF) << 8) | 5
    assert one.item() == want - (1 << 32)


def test_with_counts_replaces_the_counts_and_keeps_the_target():
    words, (_, _, has, tx, ty) = random_words(20000, 5)
    g = torch.Generator().manual_seed(6)
    v2 = torch.randint(0, 256, words.shape, generator=g, dtype=torch.int32)
    h2 = torch.randint(0, 16, words.shape, generator=g, dtype=torch.int32)
    # unpack decodes each field on its own, independently of the packing code.
    for got, want in zip(unpack(with_counts(words, v2, h2)), (v2, h2, has, tx, ty), strict=True):
        assert torch.equal(got, want)


def test_put_writes_as_index_assignment_with_equal_repeats():
    g = torch.Generator().manual_seed(7)
    idx = torch.randint(0, 3000, (50000,), generator=g)  # many repeats
    values = (idx * 7 - 11).to(torch.int32)  # a repeated index carries the same value
    want = torch.zeros(3000, dtype=torch.int32)
    want[idx] = values
    got = torch.zeros(3000, dtype=torch.int32)
    put(got, idx, values)
    assert torch.equal(got, want) and got.count_nonzero() > 0


def test_distinct_equals_torch_unique_with_its_inverse():
    g = torch.Generator().manual_seed(8)
    size = 3 * 120  # three maps of 120 tiles
    # Cells in a handful of tiles, every cell named several times.
    tiles = torch.unique(torch.randint(0, size, (40,), generator=g))
    pick = torch.randint(0, tiles.numel(), (30000,), generator=g)
    logical = (tiles[pick] << 10) | torch.randint(0, 1024, (30000,), generator=g)
    entries = unique_entries(logical >> 10, size)
    want, inv = torch.unique(logical, return_inverse=True)
    cells = distinct(logical, entries, size)
    assert torch.equal(cells, want) and cells.numel() < logical.numel()
    again, got_inv = distinct(logical, entries, size, inverse=True)
    assert torch.equal(again, want) and torch.equal(got_inv, inv)


def test_lookup_scores_equal_decoded_scores_on_a_mapped_room():
    # One scan of a room mapped at the origin; poses around it scored through the lookup table
    # (int32 and int64 index arithmetic) and through the word decoding: the same bits.
    world = World("room", (box(-3, -2, 3, -1.8), box(-3, 1.8, 3, 2), box(2.8, -2, 3, 2)))
    cfg = GMappingConfig(particles=1, max_range=3.5, max_urange=3.5)
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    kern = Kernels(cfg, table, torch.device("cpu"), False)
    maps = TileMaps(1, GridSpec(-4.0, -4.0, 0.05, 160, 160), torch.device("cpu"))
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(ANGLES), torch.as_tensor(world.segments), 3.5).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), ANGLES, LaserInfo(0.0, 3.5), cfg)
    kern.integrate(maps, torch.zeros(1, 3, dtype=torch.float64), scan.free_points,
                   scan.hit_points, 8)  # fmt: skip
    g = torch.Generator().manual_seed(2)
    poses = (torch.rand(64, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor(
        [0.4, 0.4, 0.2], dtype=torch.float64
    )
    ids = torch.zeros(64, dtype=torch.int64)
    grid = maps.grid
    geo = (
        torch.tensor([grid.origin_x, grid.origin_y], dtype=torch.float64),
        grid.resolution,
        grid.width,
        grid.height,
        maps.tiles_x,
        maps.tiles_per_map,
    )
    words = maps.tiles.view(-1)
    for scale, is_score, none in (
        (table.score_scale, True, 0.0),
        (table.loglik_scale, False, table.null_loglik),
    ):
        rows = maps.read_offsets()
        plain = pose_scores(words, rows, ids, poses, scan.match_points, *geo, scale, is_score,
                            none)  # fmt: skip
        assert plain.abs().sum() > 0  # the room is in the map
        lut = centre_values(scale, is_score, none)
        for dtype in (torch.int32, torch.int64):
            axes = cell_axes(grid.width, maps.tiles_x, grid.height, dtype=dtype)
            fast = pose_scores(
                words, maps.read_offsets(dtype), ids, poses, scan.match_points, *geo, scale,
                is_score, none, False, None, None, axes, lut,
            )  # fmt: skip
            assert torch.equal(fast, plain), (is_score, dtype)
