"""The score plane (``slam_ann.rbpf.plane``): the eager CPU scan match reads score values from a
plane beside the pool's words; it must equal the values of the words after every map update of
a run (resampling, copy on write, row reuse), follow the updates without rebuilding, and give
the scan match the result it gets from the words."""

from __future__ import annotations

import torch

from slam_ann.grid.cells import TARGET_FIELDS
from slam_ann.rbpf import native
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.plane import ScorePlane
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
        plane = k._plane.read(maps).view(maps.tiles.shape)
        rows, want = words_values(k, maps)
        assert torch.equal(plane[rows], want)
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
    from_plane = k.match_core(*args, k._plane.read(maps))
    assert int(from_words[2]) > 1
    for a, b in zip(from_words, from_plane, strict=True):
        assert torch.equal(a, b)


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
    plane = k._plane.read(maps).view(maps.tiles.shape)
    rows, want = words_values(k, maps)
    assert torch.equal(plane[rows], want)
