import numpy as np
import pytest
import torch

from slam_ann.grid.cells import (
    SUBCELL,
    TILE_CELLS,
    dense,
    field_table,
    flat_index,
    from_dense,
    is_occupied,
    occupancy,
    tiles_for,
    unpack,
)
from slam_ann.grid.occupancy import MapGeometry, index_to_cell, rebuild_targets
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.scan import prepare_scan

CFG = GMappingConfig(max_range=10.0, max_urange=10.0)
TABLE = field_table(1, CFG.delta, CFG.sigma, CFG.lsigma)
GRID = GridSpec(0.0, 0.0, 0.05, 120, 90)
BORDER = 8


def kernels():
    out = [Kernels(CFG, TABLE, torch.device("cpu"), False)]
    lib = native.load()
    if lib is not None:
        out.append(NativeKernels(CFG, TABLE, lib))
    return out


def empty_maps(P: int) -> TileMaps:
    return TileMaps(P, GRID, torch.device("cpu"))


def words_of(maps: TileMaps, p: int = 0) -> torch.Tensor:
    """Map ``p`` as a dense ``(H, W)`` grid of words."""
    return dense(maps.map_tiles(p), GRID.width, GRID.height)


def one_beam(r: float, angle: float = 0.0):
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    return prepare_scan(np.array([r]), np.array([angle]), laser, CFG)


def test_flat_index_round_trips_and_dense_layout():
    g = MapGeometry(70, 45)
    ix, iy = torch.meshgrid(torch.arange(70), torch.arange(45), indexing="xy")
    idx = flat_index(ix.reshape(-1), iy.reshape(-1), g.tiles_x) + 2 * g.map_words
    m, jx, jy = index_to_cell(idx, g)
    assert torch.all(m == 2) and torch.equal(jx, ix.reshape(-1)) and torch.equal(jy, iy.reshape(-1))
    grid = torch.arange(45 * 70, dtype=torch.int32).reshape(45, 70)
    tiled = from_dense(grid)
    assert torch.equal(dense(tiled, 70, 45), grid)
    # cell (ix, iy) of the dense grid lives at flat_index(ix, iy)
    assert int(tiled[flat_index(torch.tensor(33), torch.tensor(40), g.tiles_x)]) == 40 * 70 + 33


@pytest.mark.parametrize("k", range(2))
def test_one_beam_marks_the_analytic_cells(k):
    kern = kernels()[min(k, len(kernels()) - 1)]
    maps = empty_maps(1)
    # Laser at the centre of cell (20, 30), beam along +x, 1.0 m: 20 cells, ending in cell 40.
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    scan = one_beam(1.0)
    kern.integrate(maps, pose, scan.free_points, scan.hit_points, BORDER)
    v, h, has, tx, ty = unpack(words_of(maps))
    visited = torch.nonzero(v).tolist()
    assert visited == [[30, x] for x in range(20, 41)]
    assert torch.all(v[30, 20:41] == 1)
    assert torch.nonzero(h).tolist() == [[30, 40]]
    # The hit lies at the centre of cell 40: its target is its own mean hit, offset 0.
    assert bool(has[30, 40]) and int(tx[30, 40]) == 0 and int(ty[30, 40]) == 0
    # Its window neighbours point at it (target = neighbour offset in 1/32 cell).
    assert bool(has[30, 39]) and int(tx[30, 39]) == SUBCELL and int(ty[30, 39]) == 0
    assert bool(has[31, 41]) and int(tx[31, 41]) == -SUBCELL and int(ty[31, 41]) == -SUBCELL
    assert not bool(has[30, 42])
    occ = occupancy(maps.map_tiles(0), GRID.width, GRID.height)
    assert float(occ[30, 40]) == 1.0 and float(occ[30, 25]) == 0.0 and torch.isnan(occ[0, 0])


def test_a_cell_counts_once_per_scan_however_many_beams_cross_it():
    for kern in kernels():
        maps = empty_maps(1)
        laser = LaserInfo(range_min=0.0, range_max=10.0)
        # Five identical beams: every cell they cross still gains exactly one visit, one hit.
        scan = prepare_scan(np.full(5, 0.8), np.zeros(5), laser, CFG)
        pose = torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64)
        kern.integrate(maps, pose, scan.free_points, scan.hit_points, BORDER)
        v, h, *_ = unpack(words_of(maps))
        assert int(v.max()) == 1 and int(h.sum()) == 1


def test_mean_hit_point_follows_sub_cell_hits():
    kern = kernels()[-1]
    maps = empty_maps(1)
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    # 1.0125 m: a quarter cell past the centre of cell 40 -> offset +8/32.
    scan = one_beam(1.0125)
    kern.integrate(maps, pose, scan.free_points, scan.hit_points, BORDER)
    _, _, has, tx, _ = unpack(words_of(maps))
    assert bool(has[30, 40]) and int(tx[30, 40]) == 8


def random_scans(P: int, n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    for _ in range(n):
        poses = torch.tensor([[3.0, 2.2, 0.0]], dtype=torch.float64).repeat(P, 1)
        poses = poses + torch.randn(P, 3, generator=g, dtype=torch.float64) * 0.05
        ang = np.linspace(-3.1, 3.1, 120)
        r = 1.2 + torch.rand(120, generator=g).numpy() * 0.8
        r[::7] = 12.0  # some beams beyond max_urange: free space only
        yield poses, prepare_scan(r, ang, laser, CFG)


@pytest.mark.skipif(native.load() is None, reason="no C compiler for the native kernels")
def test_native_and_tensor_kernels_agree_bit_for_bit():
    P = 3
    kt, kn = kernels()
    wt, wn = empty_maps(P), empty_maps(P)
    for poses, scan in random_scans(P, 25, 11):
        kt.integrate(wt, poses, scan.free_points, scan.hit_points, BORDER)
        kn.integrate(wn, poses, scan.free_points, scan.hit_points, BORDER)
    for p in range(P):
        assert torch.equal(wt.map_tiles(p), wn.map_tiles(p))
        assert torch.equal(wt.written(p), wn.written(p))
    ids = torch.arange(P)
    pts = scan.match_points
    assert torch.allclose(kt.score(wt, ids, poses, pts), kn.score(wn, ids, poses, pts), rtol=1e-5)
    assert torch.allclose(
        kt.score(wt, ids, poses, pts, loglik=True),
        kn.score(wn, ids, poses, pts, loglik=True),
        rtol=1e-5,
    )
    mt_, st_, rt = kt.scan_match(wt, poses, pts)
    mn_, sn_, rn = kn.scan_match(wn, poses, pts)
    assert torch.allclose(mt_, mn_, atol=1e-9) and int(rt) == int(rn)


def test_incremental_field_equals_a_rebuild_from_scratch():
    P = 2
    kern = kernels()[0]
    maps = empty_maps(P)
    for poses, scan in random_scans(P, 25, 5):
        kern.integrate(maps, poses, scan.free_points, scan.hit_points, BORDER)
    for p in range(P):
        d = words_of(maps, p)
        has, tx, ty = rebuild_targets(d, TABLE, CFG.fullness_threshold)
        v, h, h2, x2, y2 = unpack(d)
        assert int(is_occupied(v, h, CFG.fullness_threshold).sum()) > 50
        assert torch.equal(has, h2)
        assert torch.equal(torch.where(has, tx, 0), torch.where(h2, x2, 0))
        assert torch.equal(torch.where(has, ty, 0), torch.where(h2, y2, 0))
        # Every tile holding a non-empty cell is one the map owns in its table.
        tw, th = tiles_for(GRID.width, GRID.height)
        nonempty = (maps.map_tiles(p).view(-1, TILE_CELLS) != 0).any(1)
        assert torch.equal(nonempty & maps.written(p).reshape(-1), nonempty)
