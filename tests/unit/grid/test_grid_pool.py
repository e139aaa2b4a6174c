"""Copy-on-write tiles (slam_ann.grid.pool): isolation, sharing, reference counts, growth, and the
two backends agreeing on all of it."""

import numpy as np
import pytest
import torch

from slam_ann.grid.cells import TILE, TILE_CELLS, dense, field_table, unpack
from slam_ann.grid.pool import NEVER_WRITTEN, TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig, MatchTarget
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.scan import prepare_scan

CFG = GMappingConfig(max_range=10.0, max_urange=10.0)
TABLE = field_table(1, CFG.delta, CFG.sigma, CFG.lsigma)
GRID = GridSpec(0.0, 0.0, 0.05, 160, 130)
BORDER = 8
CPU = torch.device("cpu")


MEAN = GMappingConfig(max_range=10.0, max_urange=10.0, match_target=MatchTarget.gmapping_mean)


def backends(cfg: GMappingConfig = CFG):
    out = [Kernels(cfg, TABLE, CPU, False)]
    lib = native.load()
    if lib is not None:
        out.append(NativeKernels(cfg, TABLE, lib))
    return out


BACKENDS = backends()
IDS = [type(k).__name__ for k in BACKENDS]


def scan(seed: int, n: int = 90):
    g = np.random.default_rng(seed)
    ang = np.linspace(-3.1, 3.1, n)
    r = 1.0 + g.random(n) * 1.2
    r[::9] = 12.0  # beyond max_urange: free space only
    return prepare_scan(r, ang, LaserInfo(range_min=0.0, range_max=10.0), CFG)


def integrate(kern, maps, poses, s):
    maps.reserve(maps.maps * maps.tiles_per_map)  # as the filter does before a C call
    kern.integrate(maps, poses, s.free_points, s.hit_points, BORDER)


def poses_at(P: int, x=3.0, y=2.5, jitter=0.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    base = torch.tensor([[x, y, 0.3]], dtype=torch.float64).repeat(P, 1)
    return base + torch.randn(P, 3, generator=g, dtype=torch.float64) * jitter


def grid_of(maps: TileMaps, p: int) -> torch.Tensor:
    return dense(maps.map_tiles(p), maps.grid.width, maps.grid.height)


def assert_invariants(maps: TileMaps) -> None:
    """Reference counts equal table references; the free stack holds exactly the unreferenced
    rows ever used, once each."""
    nf = maps.next_fresh
    tab = maps.table.reshape(-1)
    refs = torch.bincount(tab[tab >= 0].long(), minlength=nf)[:nf]
    assert torch.equal(maps.refcount[:nf].long(), refs)
    free = maps.free[: maps.free_count].long()
    assert free.unique().numel() == free.numel()
    assert torch.equal(torch.sort(free).values, torch.nonzero(refs == 0).flatten())


@pytest.mark.parametrize("kern", BACKENDS, ids=IDS)
def test_copy_on_write_isolates_particles(kern):
    maps = TileMaps(3, GRID, CPU)
    integrate(kern, maps, poses_at(3), scan(0))
    maps.gather(torch.zeros(1, 3, dtype=torch.int64))  # all three share map 0's tiles
    shared_rows = maps.next_fresh
    before = [grid_of(maps, p).clone() for p in range(3)]
    assert torch.equal(before[0], before[1]) and torch.equal(before[0], before[2])
    # Only particle 1 sees a new scan (poses of the others lie far outside: integrate one map).
    one = TileMaps(1, GRID, CPU)
    one.table, one.tiles, one.refcount, one.free, one.header = (
        maps.table[1:2],
        maps.tiles,
        maps.refcount,
        maps.free,
        maps.header,
    )
    integrate(kern, one, poses_at(1, x=3.4), scan(1))
    maps.table[1:2] = one.table
    after = [grid_of(maps, p) for p in range(3)]
    assert torch.equal(after[0], before[0]) and torch.equal(after[2], before[2])
    assert not torch.equal(after[1], before[1])
    # Particle 1 copied only the tiles it changed; the others still share every tile.
    changed = (maps.table[1] != maps.table[0]).sum().item()
    assert 0 < changed < (maps.table[0] >= 0).sum().item() + 10
    assert torch.equal(maps.table[0], maps.table[2])
    assert maps.next_fresh - shared_rows <= changed
    maps.recount()
    assert_invariants(maps)


@pytest.mark.parametrize("kern", BACKENDS, ids=IDS)
def test_resampling_shares_tiles_and_frees_the_dropped(kern):
    P = 4
    maps = TileMaps(P, GRID, CPU)
    integrate(kern, maps, poses_at(P, jitter=0.05), scan(2))
    used = maps.next_fresh
    owned = [set(maps.table[p][maps.table[p] >= 0].tolist()) for p in range(P)]
    assert all(len(o) > 0 for o in owned) and len(set.union(*owned)) == used
    # Keep particles 0 and 2 (twice each): 1 and 3 are dropped, their tiles go free.
    maps.gather(torch.tensor([[0, 0, 2, 2]]))
    assert maps.next_fresh == used  # resampling copies nothing
    assert torch.equal(maps.table[0], maps.table[1]) and torch.equal(maps.table[2], maps.table[3])
    held = owned[0] | owned[2]
    assert maps.free_count == used - len(held)
    rc = maps.refcount
    assert all(int(rc[t]) == 2 for t in owned[0] ^ owned[2])
    assert_invariants(maps)
    # The next scan takes rows from the free stack before fresh ones.
    free_before = set(maps.free[: maps.free_count].tolist())
    integrate(kern, maps, poses_at(P, x=3.2, jitter=0.05, seed=1), scan(3))
    new_rows = set(maps.table[maps.table >= 0].tolist()) - held
    assert free_before & new_rows
    if maps.next_fresh > used:  # fresh rows only once the free stack ran dry
        assert free_before <= new_rows | set(maps.free[: maps.free_count].tolist())
    maps.recount()
    assert_invariants(maps)


@pytest.mark.parametrize("kern", BACKENDS, ids=IDS)
def test_growth_preserves_content_and_touches_no_tile(kern):
    maps = TileMaps(2, GRID, CPU)
    integrate(kern, maps, poses_at(2, jitter=0.05), scan(4))
    old = [grid_of(maps, p).clone() for p in range(2)]
    rows, tiles = maps.next_fresh, maps.tiles[: maps.next_fresh].clone()
    left, bottom, right, top = 2, 1, 1, 3
    tw, th = maps.tiles_x, maps.tiles_y
    big = GridSpec(
        GRID.origin_x - left * TILE * GRID.resolution,
        GRID.origin_y - bottom * TILE * GRID.resolution,
        GRID.resolution,
        (tw + left + right) * TILE,
        (th + bottom + top) * TILE,
    )
    maps.regrid(big, left, bottom)
    assert maps.next_fresh == rows and torch.equal(maps.tiles[:rows], tiles)
    for p in range(2):
        g = grid_of(maps, p)
        y0, x0 = bottom * TILE, left * TILE
        assert torch.equal(g[y0 : y0 + GRID.height, x0 : x0 + GRID.width], old[p])
        rest = g.clone()
        rest[y0 : y0 + GRID.height, x0 : x0 + GRID.width] = 0
        assert int(rest.abs().sum()) == 0
    assert_invariants(maps)


@pytest.mark.skipif(len(BACKENDS) < 2, reason="no C compiler for the native kernels")
@pytest.mark.parametrize("cfg", [CFG, MEAN], ids=["centres", "gmapping_mean"])
def test_native_and_tensor_agree_through_sharing_resampling_and_growth(cfg):
    P = 5
    kt, kn = backends(cfg)
    acc = cfg is MEAN
    mt, mn = (TileMaps(P, GRID, CPU, accumulators=acc) for _ in range(2))
    g = torch.Generator().manual_seed(7)
    for step in range(12):
        poses = poses_at(P, x=3.0 + 0.05 * step, jitter=0.04, seed=step)
        s = scan(10 + step)
        integrate(kt, mt, poses, s)
        integrate(kn, mn, poses, s)
        if step % 3 == 2:
            idx = torch.randint(0, P, (1, P), generator=g)
            mt.gather(idx)
            mn.gather(idx)
        if step == 6:
            big = GridSpec(GRID.origin_x - TILE * GRID.resolution, GRID.origin_y, 0.05, 192, 160)
            mt.regrid(big, 1, 0)
            mn.regrid(big, 1, 0)
    for p in range(P):
        assert torch.equal(mt.map_tiles(p), mn.map_tiles(p))
        assert torch.equal(mt.written(p), mn.written(p))
        if acc:
            assert torch.equal(mt.map_acc(p), mn.map_acc(p))
            assert int(mt.map_acc(p)[:, 2].sum()) > 0
    for maps in (mt, mn):
        maps.recount()
        assert_invariants(maps)
        stats = maps.stats()
        assert stats["shared_tiles"] > 0 and stats["live_tiles"] <= stats["pool_tiles_used"]
    ids = torch.arange(P)
    pts = s.match_points
    assert torch.allclose(kt.score(mt, ids, poses, pts), kn.score(mn, ids, poses, pts), rtol=1e-5)
    m1, _, r1 = kt.scan_match(mt, poses, pts)
    m2, _, r2 = kn.scan_match(mn, poses, pts)
    assert torch.allclose(m1, m2, atol=1e-9) and int(r1) == int(r2)


def test_never_written_tiles_read_as_empty_and_stay_unallocated():
    maps = TileMaps(2, GRID, CPU)
    assert int((maps.table != NEVER_WRITTEN).sum()) == 0
    words = maps.read(torch.arange(0, 2 * maps.map_words, 997))
    assert int(words.abs().sum()) == 0 and maps.next_fresh == 0
    kern = BACKENDS[-1]
    integrate(kern, maps, poses_at(2), scan(5, n=12))
    # A short scan writes a handful of tiles, not the map.
    assert 0 < maps.next_fresh <= 2 * 9
    v, *_ = unpack(grid_of(maps, 0))
    assert int((v > 0).sum()) > 0


@pytest.mark.parametrize("dtype", [torch.int32, torch.int64])
def test_unmasked_reads_through_read_offsets_equal_masked_reads(dtype):
    # Written and never-written tiles of both maps, shared and private ones (after a
    # resampling): the zero row stands in for every tile a map never wrote.
    maps = TileMaps(3, GRID, CPU)
    integrate(BACKENDS[-1], maps, poses_at(3, jitter=0.1), scan(6))
    maps.gather(torch.tensor([[0, 0, 2]]))
    integrate(BACKENDS[-1], maps, poses_at(3, x=4.0, jitter=0.1, seed=1), scan(7))
    logical = torch.arange(0, 3 * maps.map_words, 13)
    offsets = maps.read_offsets(dtype)
    assert offsets.dtype == dtype and int((maps.table == NEVER_WRITTEN).sum()) > 0
    at = logical.to(dtype)
    flat = (at + offsets[logical >> 10]).to(torch.int64)
    got = maps.tiles.view(-1)[flat]
    want = maps.read(logical)
    assert int((want != 0).sum()) > 0 and torch.equal(got, want)


def test_a_masked_hill_climb_equals_the_compacting_one():
    maps = TileMaps(4, GRID, CPU)
    kern = BACKENDS[0]
    integrate(kern, maps, poses_at(4, jitter=0.0), scan(6, n=180))
    compact = Kernels(CFG, TABLE, CPU, False, compact=True)
    masked = Kernels(CFG, TABLE, CPU, False, compact=False)
    start = poses_at(4, x=3.04, y=2.47, jitter=0.01, seed=3)
    pts = scan(6, n=180).match_points
    a = compact.scan_match(maps, start, pts)
    b = masked.scan_match(maps, start, pts)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and int(a[2]) == int(b[2])
    assert int(a[2]) > 1


def test_pool_grows_when_reserved_rows_run_out():
    maps = TileMaps(2, GRID, CPU, capacity=64)
    kern = BACKENDS[0]
    integrate(kern, maps, poses_at(2, jitter=0.05), scan(7))
    before = [grid_of(maps, p).clone() for p in range(2)]
    cap = maps.capacity
    maps.reserve(cap * 3)
    assert maps.capacity >= maps.next_fresh + cap * 3 - maps.free_count
    for p in range(2):
        assert torch.equal(grid_of(maps, p), before[p])
    # One row past the capacity, never handed out: the zero row never-written tiles read.
    assert maps.tiles.shape == (maps.capacity + 1, TILE_CELLS)
    assert int(maps.tiles[maps.capacity].abs().sum()) == 0


@pytest.mark.parametrize("kern", BACKENDS, ids=IDS)
def test_trimming_free_rows_keeps_every_map_and_their_reuse(kern):
    P = 4
    maps = TileMaps(P, GRID, CPU)
    integrate(kern, maps, poses_at(P, jitter=0.05), scan(8))
    maps.gather(torch.tensor([[1, 1, 1, 1]]))  # three particles' tiles go free
    before = [grid_of(maps, p).clone() for p in range(P)]
    trimmed = maps.trim()
    assert trimmed == maps.free_count > 0
    # Trimmed rows read as zeros; live rows are untouched.
    assert int(maps.tiles[maps.free[: maps.free_count].long()].abs().sum()) == 0
    for p in range(P):
        assert torch.equal(grid_of(maps, p), before[p])
    # Reusing trimmed rows (copy on write and fresh tiles) still gives the reference maps.
    ref = TileMaps(P, GRID, CPU)
    integrate(BACKENDS[0], ref, poses_at(P, jitter=0.05), scan(8))
    ref.gather(torch.tensor([[1, 1, 1, 1]]))
    for step in range(3):
        poses = poses_at(P, x=3.3 + 0.1 * step, jitter=0.04, seed=step)
        integrate(kern, maps, poses, scan(20 + step))
        integrate(BACKENDS[0], ref, poses, scan(20 + step))
    for p in range(P):
        assert torch.equal(maps.map_tiles(p), ref.map_tiles(p))
    maps.recount()
    assert_invariants(maps)


@pytest.mark.parametrize("kern", BACKENDS, ids=IDS)
def test_retain_keeps_the_chosen_maps_and_frees_every_other_tile(kern):
    P = 4
    maps = TileMaps(P, GRID, CPU)
    integrate(kern, maps, poses_at(P, jitter=0.05), scan(11))
    maps.gather(torch.tensor([[0, 0, 2, 3]]))  # 0 and 1 share; 2 and 3 own theirs
    kept = [grid_of(maps, p).clone() for p in (1, 3)]
    held = set(maps.table[1][maps.table[1] >= 0].tolist()) | set(
        maps.table[3][maps.table[3] >= 0].tolist()
    )
    maps.retain(torch.tensor([1, 3]))
    assert torch.equal(grid_of(maps, 1), kept[0]) and torch.equal(grid_of(maps, 3), kept[1])
    for p in (0, 2):  # dropped maps read as empty and hold no tile
        assert bool((maps.table[p] == NEVER_WRITTEN).all())
        assert int(grid_of(maps, p).abs().sum()) == 0
    # Exactly the kept maps' rows stay referenced (map 0's shared rows now have one holder).
    live = set(torch.nonzero(maps.refcount[: maps.next_fresh] > 0).flatten().tolist())
    assert live == held
    assert maps.free_count == maps.next_fresh - len(held)
    assert_invariants(maps)


@pytest.mark.parametrize("kern", backends(MEAN), ids=IDS)
def test_accumulators_travel_with_their_tiles(kern):
    # gmapping_mean: copy on write copies a tile's accumulators with it, a particle's new scan
    # leaves the others' sums alone, growth and trimming keep them, and reuse of trimmed rows
    # gives the accumulators a fresh pool computes.
    P = 3
    maps = TileMaps(P, GRID, CPU, capacity=64, accumulators=True)
    integrate(kern, maps, poses_at(P, jitter=0.05), scan(30))
    maps.gather(torch.zeros(1, P, dtype=torch.int64))  # all share map 0's tiles
    shared = maps.map_acc(0).clone()
    assert int(shared[:, 2].sum()) > 0 and maps.acc.shape == (maps.capacity + 1, TILE_CELLS * 3)
    one = TileMaps(1, GRID, CPU, accumulators=True)
    one.table, one.tiles, one.acc, one.refcount, one.free, one.header = (
        maps.table[1:2], maps.tiles, maps.acc, maps.refcount, maps.free, maps.header,
    )  # fmt: skip
    integrate(kern, one, poses_at(1, x=3.3), scan(31))
    maps.table[1:2] = one.table
    assert torch.equal(maps.map_acc(0), shared) and torch.equal(maps.map_acc(2), shared)
    assert int(maps.map_acc(1)[:, 2].sum()) > int(shared[:, 2].sum())
    maps.recount()
    mine = maps.map_acc(1).clone()
    maps.reserve(maps.capacity * 2)  # the pool moves: accumulators move with the tiles
    assert torch.equal(maps.map_acc(1), mine) and maps.acc.shape[0] == maps.capacity + 1
    maps.gather(torch.tensor([[1, 1, 1]]))  # map 0's private rows go free
    assert maps.trim() > 0
    free = maps.free[: maps.free_count].long()
    assert int(maps.acc[free].abs().sum()) == 0
    assert torch.equal(maps.map_acc(0), mine)
    ref = TileMaps(P, GRID, CPU, accumulators=True)
    ref.table, ref.tiles, ref.acc = maps.table.clone(), maps.tiles.clone(), maps.acc.clone()
    ref.refcount, ref.free, ref.header = (
        maps.refcount.clone(),
        maps.free.clone(),
        maps.header.clone(),
    )
    for step in range(2):
        poses = poses_at(P, x=3.2 + 0.1 * step, jitter=0.04, seed=step)
        integrate(kern, maps, poses, scan(40 + step))
        integrate(backends(MEAN)[0], ref, poses, scan(40 + step))
    for p in range(P):
        assert torch.equal(maps.map_tiles(p), ref.map_tiles(p))
        assert torch.equal(maps.map_acc(p), ref.map_acc(p))
    maps.recount()
    assert_invariants(maps)
