import numpy as np
import pytest
import torch

from slam_ann.grid.cells import (
    ACC_MAX,
    ACC_SHIFT,
    Q_MAX,
    Q_MIN,
    SUBCELL,
    TILE_CELLS,
    acc_offset,
    acc_target,
    acc_units,
    dense,
    field_table,
    flat_index,
    from_dense,
    is_occupied,
    occupancy,
    pack,
    quantize,
    target_cell,
    tiles_for,
    unpack,
)
from slam_ann.grid.occupancy import (
    MapGeometry,
    index_to_cell,
    rebuild_targets,
    recompute_targets,
)
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.config import CountMode, GMappingConfig, MatchTarget
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.scan import prepare_scan

CFG = GMappingConfig(max_range=10.0, max_urange=10.0)
TABLE = field_table(1, CFG.delta, CFG.sigma, CFG.lsigma)
GRID = GridSpec(0.0, 0.0, 0.05, 120, 90)
BORDER = 8


def kernels(cfg: GMappingConfig = CFG):
    out = [Kernels(cfg, TABLE, torch.device("cpu"), False)]
    lib = native.load()
    if lib is not None:
        out.append(NativeKernels(cfg, TABLE, lib))
    return out


def integrate(kern, maps, poses, scan):
    kern.integrate(maps, poses, scan.free_points, scan.hit_points, BORDER, scan.free_beams)


def empty_maps(P: int, cfg: GMappingConfig = CFG) -> TileMaps:
    acc = cfg.match_target is MatchTarget.gmapping_mean
    return TileMaps(P, GRID, torch.device("cpu"), accumulators=acc)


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
@pytest.mark.parametrize("count", list(CountMode))
@pytest.mark.parametrize("target", list(MatchTarget))
def test_native_and_tensor_kernels_agree_bit_for_bit(count, target):
    P = 3
    cfg = GMappingConfig(max_range=10.0, max_urange=10.0, count=count, match_target=target)
    kt, kn = kernels(cfg)
    wt, wn = empty_maps(P, cfg), empty_maps(P, cfg)
    for poses, scan in random_scans(P, 25, 11):
        integrate(kt, wt, poses, scan)
        integrate(kn, wn, poses, scan)
    for p in range(P):
        assert torch.equal(wt.map_tiles(p), wn.map_tiles(p))
        assert torch.equal(wt.written(p), wn.written(p))
        if target is MatchTarget.gmapping_mean:
            acc = wt.map_acc(p)
            assert torch.equal(acc, wn.map_acc(p))
            # every occupied cell has hits accumulated; its word target is their mean
            v, h, has, tx, ty = unpack(wt.map_tiles(p))
            occ = is_occupied(v, h, cfg.fullness_threshold)
            assert int(occ.sum()) > 50 and bool((acc[occ, 2] >= h[occ]).all())
            assert torch.equal(tx[occ], acc_target(acc[occ, 0], acc[occ, 2]))
            assert torch.equal(ty[occ], acc_target(acc[occ, 1], acc[occ, 2]))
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


BEAM = GMappingConfig(max_range=10.0, max_urange=10.0, count=CountMode.beam)


def test_per_beam_counting_follows_gmapping():
    # A cell hit by one beam and crossed by ten others reads 1 hit / 11 visits (GMapping's
    # registerScan: update(false) per crossing, update(true) at the end), and once per scan
    # under count: scan.
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    r = np.array([1.0] + [1.5] * 10)  # all along +x from the centre of cell (20, 30)
    scan = prepare_scan(r, np.zeros(11), laser, BEAM)
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    for kern in kernels(BEAM):
        maps = empty_maps(1)
        integrate(kern, maps, pose, scan)
        v, h, *_ = unpack(words_of(maps))
        assert (int(h[30, 40]), int(v[30, 40])) == (1, 11)
        assert (int(h[30, 50]), int(v[30, 50])) == (10, 10)
        assert int(v[30, 30]) == 11 and int(h[30, 30]) == 0  # crossed by all eleven
        assert int(v[30, 45]) == 10
    for kern in kernels(CFG):
        maps = empty_maps(1)
        integrate(kern, maps, pose, scan)
        v, h, *_ = unpack(words_of(maps))
        assert (int(h[30, 40]), int(v[30, 40])) == (1, 1)


def test_per_beam_counts_saturate_by_halving_both():
    # Twenty beams end in one cell: 20 hits / 20 visits exceed MAX_HITS (15), so both halve
    # (rounding up) to 10 / 10: the ratio is kept.
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    scan = prepare_scan(np.full(20, 1.0), np.zeros(20), laser, BEAM)
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    for kern in kernels(BEAM):
        maps = empty_maps(1)
        integrate(kern, maps, pose, scan)
        v, h, *_ = unpack(words_of(maps))
        assert (int(h[30, 40]), int(v[30, 40])) == (10, 10)
        assert int(v[30, 30]) == 20 and int(h[30, 30]) == 0


def test_a_hit_at_the_top_edge_of_a_cell_targets_that_cell():
    # The last 1/64 of a cell used to quantise to +16/32 and read as the next cell (the
    # match-field off-by-one): every sub-cell position must name its own cell.
    frac = torch.linspace(0.0, 1.0 - 1e-6, 4097)
    q = quantize(frac)
    assert int(q.min()) == Q_MIN and int(q.max()) == Q_MAX
    assert torch.all(target_cell(q) == 0)
    assert torch.all(target_cell(q + SUBCELL) == 1) and torch.all(target_cell(q - SUBCELL) == -1)
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    ids = torch.zeros(1, dtype=torch.int64)
    for kern in kernels():
        scores = []
        # 0.49 cell past / before the centre of cell 40 (the laser sits at the centre of 20).
        for r, want in ((1.0245, Q_MAX), (0.9755, Q_MIN)):
            maps = empty_maps(1)
            integrate(kern, maps, pose, one_beam(r))
            _, h, _, tx, _ = unpack(words_of(maps))
            assert int(h[30, 40]) == 1 and int(tx[30, 40]) == want
            scores.append(float(kern.score(maps, ids, pose, one_beam(r).match_points)))
        # An endpoint at its own hit scores the same on either side of the centre (with the
        # off-by-one the +x side read its own cell as the neighbour: 0.91 against 0.976).
        assert scores[0] == pytest.approx(scores[1], rel=1e-6)


@pytest.mark.parametrize("target", list(MatchTarget))
def test_the_match_field_picks_by_the_distance_it_scores_with(target):
    # Cell (30, 30) is free; its orthogonal neighbour (31, 30) has a mean hit point near its far
    # edge (+15/32 in x), its diagonal neighbour (31, 31) one near its near corner (-16, -16).
    # By mean-hit distance the diagonal one is nearer ((16^2 + 16^2) < 47^2); by cell-centre
    # distance the orthogonal one (1 < 2). Centres mode must choose what it scores by.
    cfg = GMappingConfig(max_range=10.0, max_urange=10.0, match_target=target)
    d = torch.zeros(GRID.height, GRID.width, dtype=torch.int32)
    # (gmapping_mean picks as mean_hits: the word's quantised mean names the cell)

    def put(ix, iy, tx, ty):
        d[iy, ix] = pack(*(torch.tensor(x) for x in (4, 4, True, tx, ty)))

    put(31, 30, 15, 0)
    put(31, 31, -16, -16)
    by_centres = target is MatchTarget.centres
    has, tx, ty = rebuild_targets(d, TABLE, cfg.fullness_threshold, by_centres)
    assert bool(has[30, 30])
    got = (int(tx[30, 30]), int(ty[30, 30]))
    if target is MatchTarget.centres:
        assert got == (SUBCELL + 15, 0)
    else:
        assert got == (SUBCELL - 16, SUBCELL - 16)
    # The incremental field (the tensor program; native == tensor is checked above) agrees.
    maps = empty_maps(1)
    maps.make_private(torch.arange(maps.tiles_per_map))
    words = from_dense(d)
    maps.tiles.view(-1)[maps.physical(torch.arange(words.numel()))] = words
    geom = MapGeometry(GRID.width, GRID.height)
    changed = flat_index(torch.tensor([31, 31]), torch.tensor([30, 31]), geom.tiles_x)
    recompute_targets(maps, geom, changed, TABLE, cfg.fullness_threshold, by_centres)
    _, _, h2, x2, y2 = unpack(words_of(maps))
    assert bool(h2[30, 30]) and (int(x2[30, 30]), int(y2[30, 30])) == got


@pytest.mark.parametrize("count", list(CountMode))
def test_gmapping_mean_is_the_exact_average_of_the_hits(count):
    # Eight beams end in cell (40, 30), one per scan: one at 0.05 cell past its low edge, seven
    # at 0.30. GMapping's mean is their average, offset -0.23125 cell from the centre, and the
    # score peaks there. The quantised mean_hits cannot hold it: its first hit sets the mean
    # (-14/32), each later one moves it by (hit - mean) / n truncated (-6 - -10 = 4 units, n=3:
    # 1 unit; then 3/4 -> 0), so it stalls at -9/32 = -0.28 cell.
    fracs = [0.05] + [0.30] * 7
    want = sum(f - 0.5 for f in fracs) / len(fracs)
    ids = torch.zeros(1, dtype=torch.int64)
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    got = {}
    for target in (MatchTarget.gmapping_mean, MatchTarget.mean_hits):
        cfg = GMappingConfig(max_range=10.0, max_urange=10.0, count=count, match_target=target)
        for kern in kernels(cfg):
            maps = empty_maps(1, cfg)
            ranges = [(20 + f - 0.5) * 0.05 for f in fracs]  # from the centre of cell 20
            scans = [prepare_scan(np.array([r]), np.zeros(1), laser, cfg) for r in ranges]
            for s in scans:
                integrate(kern, maps, pose, s)
            v, h, has, tx, _ = unpack(words_of(maps))
            assert int(h[30, 40]) == len(fracs) and bool(has[30, 40])
            cell = flat_index(torch.tensor(40), torch.tensor(30), maps.tiles_x)
            # where the score peaks: an endpoint swept along the beam through the cell
            xs = torch.linspace(39.6, 40.9, 1301, dtype=torch.float64)
            sweep = torch.zeros(xs.shape[0], 3, dtype=torch.float64)
            sweep[:, 0] = (xs - 20.0) * 0.05
            sweep[:, 1] = 30.5 * 0.05
            far = scans[0].match_points * 0 + torch.tensor([[1.0, 0.0]])
            peak = float(xs[kern.score(maps, ids.repeat(xs.shape[0]), sweep, far).argmax()])
            if target is MatchTarget.gmapping_mean:
                acc = maps.read_acc(cell)
                assert int(acc[2]) == len(fracs)
                mean = float(acc_offset(acc[0], acc[2]))
                assert mean == pytest.approx(want, abs=2.0**-ACC_SHIFT)
                assert int(tx[30, 40]) == round(want * SUBCELL)
            else:
                mean = int(tx[30, 40]) / SUBCELL
            got[target] = (mean, peak - 40.5)
    assert got[MatchTarget.gmapping_mean][0] == pytest.approx(want, abs=1e-4)
    assert got[MatchTarget.gmapping_mean][1] == pytest.approx(want, abs=2e-3)
    assert got[MatchTarget.mean_hits][0] == -9 / SUBCELL  # the quantised mean stalls


def test_accumulator_arithmetic_matches_its_definition():
    # Positions round half up to 1/2^16 cell from the centre; the word target rounds the mean
    # half up to 1/32 within [Q_MIN, Q_MAX]; the float mean is sum / n scaled exactly.
    frac = torch.tensor([0.0, 0.5, 0.75, 1.0 - 2.0**-20, 0.5 + 2.0**-17], dtype=torch.float32)
    assert acc_units(frac).tolist() == [-(1 << 15), 0, 1 << 14, (1 << 15) - 1, 1]
    s = torch.tensor([0, 3 * 1024, 3 * 1023, -3 * 1025, 5 * 32767], dtype=torch.int32)
    n = torch.tensor([1, 3, 3, 3, 5], dtype=torch.int32)
    assert acc_target(s, n).tolist() == [0, 1, 0, -1, Q_MAX]
    assert float(acc_offset(torch.tensor(-3 * 8192), torch.tensor(3))) == -0.125
    # Past ACC_MAX hits, sums and count halve together (the mean survives): both backends.
    for kern in kernels(GMappingConfig(max_range=10.0, max_urange=10.0,
                                       match_target=MatchTarget.gmapping_mean)):  # fmt: skip
        cfg = kern.cfg
        maps = empty_maps(1, cfg)
        pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
        integrate(kern, maps, pose, one_beam(1.0125))
        cell = flat_index(torch.tensor(40), torch.tensor(30), maps.tiles_x)
        phys = maps.physical(cell)
        maps.acc.view(-1, 3)[phys] = torch.tensor([ACC_MAX * 8192, 0, ACC_MAX], dtype=torch.int32)
        integrate(kern, maps, pose, one_beam(1.0125))
        acc = maps.read_acc(cell)
        assert int(acc[2]) == (ACC_MAX + 2) // 2
        assert float(acc_offset(acc[0], acc[2])) == pytest.approx(0.125, abs=1e-4)


def test_gmapping_mean_counts_every_beam_or_one_hit_per_scan():
    # Three beams of one scan end in cell (40, 30) at 0.1, 0.2 and 0.6 cell past its low edge:
    # count: beam adds all three (n = 3, GMapping's per-beam update), count: scan one hit at the
    # scan's mean (n = 1); the mean is the same, (-0.4 - 0.3 + 0.1) / 3 = -0.2 cell.
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    ranges = np.array([(20 + f - 0.5) * 0.05 for f in (0.1, 0.2, 0.6)])
    pose = torch.tensor([[20.5 * 0.05, 30.5 * 0.05, 0.0]], dtype=torch.float64)
    for count, n in ((CountMode.beam, 3), (CountMode.scan, 1)):
        cfg = GMappingConfig(max_range=10.0, max_urange=10.0, count=count,
                             match_target=MatchTarget.gmapping_mean)  # fmt: skip
        scan = prepare_scan(ranges, np.zeros(3), laser, cfg)
        for kern in kernels(cfg):
            maps = empty_maps(1, cfg)
            integrate(kern, maps, pose, scan)
            acc = maps.read_acc(flat_index(torch.tensor(40), torch.tensor(30), maps.tiles_x))
            assert int(acc[2]) == n and int(acc[1]) == 0
            assert float(acc_offset(acc[0], acc[2])) == pytest.approx(-0.2, abs=2.0**-15)
