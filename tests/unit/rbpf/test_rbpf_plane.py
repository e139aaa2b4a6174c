"""The score plane (``slam_ann.rbpf.plane``): the eager CPU scan match reads score values from a
plane beside the pool's words (each word's quad of values, eager); it must equal the values of
the words after every map update of a run (resampling, copy on write, row reuse), follow the
updates without rebuilding, read an endpoint's four corners as the words give them (tile edges
included), and give the scan match the result it gets from the words."""

from __future__ import annotations

import torch

from slam_ann.grid.cells import TARGET_FIELDS, TILE
from slam_ann.grid.frame import cell_planes
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.likelihood import corner_reads, index_dtype, quad_reads
from slam_ann.rbpf.plane import ScorePlane, quads_of
from slam_ann.rbpf.scan import prepare_scan

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)


def small_cfg(**kw) -> GMappingConfig:
    return GMappingConfig(**{**LDS, "particles": 4, **kw})


def words_values(kernels: Kernels, maps) -> tuple[torch.Tensor, torch.Tensor]:
    """``(rows, lut[words & TARGET_FIELDS] of those rows)`` for every live pool row."""
    table = maps.table.view(-1)
    rows = torch.unique(table[table >= 0]).to(torch.int64)
    lut = kernels._values[True]
    return rows, lut[maps.tiles[rows] & TARGET_FIELDS]


def plane_rows(kernels: Kernels, maps, rows: torch.Tensor) -> torch.Tensor:
    """The plane's rows ``rows`` as ``words_values`` gives them: each word's quad of values."""
    assert kernels._plane.quads
    return kernels._plane.read(maps).view(*maps.tiles.shape, 4)[rows]


def test_the_plane_follows_every_map_update_of_a_run(tb3_run, monkeypatch):
    log = tb3_run.log.select(slice(0, 250))
    # Resampling at every scan, so rows are shared, copied on write, released and reused.
    rbpf = RBPF(small_cfg(resample_threshold=1.0), log.laser, log.angles, trials=2, seed=1,
                backend="torch")  # fmt: skip
    k = rbpf.kernels
    assert isinstance(k._plane, ScorePlane)
    rebuilds = []
    rebuild = ScorePlane._rebuild
    monkeypatch.setattr(
        ScorePlane, "_rebuild", lambda self, maps: (rebuilds.append(1), rebuild(self, maps))
    )
    checked = []
    match = k.scan_match

    def checked_match(maps, *args, **kwargs):
        rows, want = words_values(k, maps)
        assert torch.equal(plane_rows(k, maps, rows), quads_of(want))
        checked.append(rows.numel())
        return match(maps, *args, **kwargs)

    monkeypatch.setattr(k, "scan_match", checked_match)
    result = rbpf.run(log)
    assert result.processed > 20 and len(checked) > 20 and max(checked) > 50
    # Built once, at the first match; every later update was followed, not rebuilt.
    assert len(rebuilds) == 1


def test_matching_from_the_plane_equals_matching_from_the_words(tb3_run):
    log = tb3_run.log.select(slice(0, 200))
    rbpf = RBPF(small_cfg(), log.laser, log.angles, trials=2, seed=2, backend="torch")
    rbpf.run(log)
    k, maps = rbpf.kernels, rbpf.state.maps
    points = prepare_scan(log.ranges[150], log.angles, log.laser, k.cfg).match_points
    nudge = torch.tensor([0.03, -0.02, 0.01], dtype=torch.float64)
    poses = rbpf.state.poses.reshape(maps.maps, 3) + nudge
    tiles, offsets = k._pool(maps)
    args = (k.match_shape(maps), tiles, offsets, None, k.origin(maps.grid), poses, points,
            k.prior(None))  # fmt: skip
    from_words = k.match_core(*args)
    from_quads = k.match_core(*args, k._plane.read(maps))
    one_value = ScorePlane(k._values[True], quads=False)  # the plane compiled code reads
    from_plane = k.match_core(*args, one_value.read(maps))
    assert int(from_words[2]) > 1
    for a, b, c in zip(from_words, from_quads, from_plane, strict=True):
        assert torch.equal(a, b) and torch.equal(a, c)


def test_quad_reads_give_the_four_corners_at_tile_edges_too(tb3_run):
    log = tb3_run.log.select(slice(0, 200))
    rbpf = RBPF(small_cfg(resample_threshold=1.0), log.laser, log.angles, trials=2, seed=4,
                backend="torch")  # fmt: skip
    rbpf.run(log)
    k, maps = rbpf.kernels, rbpf.state.maps
    dtype = index_dtype(maps.tiles, maps.table)
    axes, offsets = k._axes_of(maps), maps.read_offsets(dtype)
    one_value = ScorePlane(k._values[True], quads=False).read(maps)
    quads = k._plane.read(maps)
    # A scan's endpoints from 16 poses near each map's particle: on the walls, where the values
    # are not zero, and about 6 % with their low corner in a tile's last column or row, where a
    # neighbour lies in the next tile.
    points = prepare_scan(log.ranges[190], log.angles, log.laser, k.cfg).match_points
    gen = torch.Generator().manual_seed(0)
    poses = rbpf.state.poses.reshape(maps.maps, 1, 3) + 0.1 * torch.randn(
        maps.maps, 16, 3, generator=gen, dtype=torch.float64
    )
    uv = cell_planes(poses.reshape(-1, 3), points, k.origin(maps.grid), maps.grid.resolution)
    R = uv.shape[1]
    base = (torch.arange(R) // 16 * maps.tiles_per_map)[:, None]
    low, frac, want = corner_reads(one_value, offsets, base, uv, axes)
    qlow, qfrac, got = quad_reads(quads, offsets, base, uv, axes, maps.tiles_x)
    assert torch.equal(low, qlow) and torch.equal(frac, qfrac)
    assert torch.equal(got, want.movedim(0, -1))
    edge = ((low.to(torch.int64) % TILE) == TILE - 1).any(0)
    differs = (want.movedim(0, -1) != 0).any(-1)
    assert int((edge & differs).sum()) > 100  # the edge reads were exercised on real values


def test_a_pool_written_by_other_kernels_is_rebuilt_before_it_is_read(tb3_run):
    log = tb3_run.log.select(slice(0, 120))
    rbpf = RBPF(small_cfg(), log.laser, log.angles, seed=3, backend="torch")
    rbpf.run(log)
    k, maps = rbpf.kernels, rbpf.state.maps
    k._plane.read(maps)
    # Another writer (the C kernels, or a second tensor kernels) integrates a scan.
    lib = native.load()
    other = NativeKernels(k.cfg, k.table, lib) if lib is not None else Kernels(
        k.cfg, k.table, torch.device("cpu"), False
    )  # fmt: skip
    scan = prepare_scan(log.ranges[100], log.angles, log.laser, k.cfg)
    poses = rbpf.state.poses.reshape(maps.maps, 3) + 0.05
    ptr = maps.tiles.data_ptr()
    maps.reserve(256)  # rows for the C kernels' copies, without moving the pool
    other.integrate(maps, poses, scan.free_points, scan.hit_points, 8)
    assert maps.tiles.data_ptr() == ptr  # the plane cannot tell the write from a moved pool
    rows, want = words_values(k, maps)
    assert torch.equal(plane_rows(k, maps, rows), quads_of(want))
