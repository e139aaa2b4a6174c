"""``observed_processed`` ground truth on a world small enough to count its cells by hand.

World (0.1 m cells, lattice at multiples of 0.1 m): a wall block at y in [1.02, 1.18] m spanning
x in [-0.5, 1.5] m, and a small block far off every beam (it only extends the grid down to
y = -2.0 m). The laser has two beams: +y (hits the wall 0.97 m away) and -y (nothing within
3.5 m: no return). The robot drives along y = 0.05 m from x = 0.05 m in 0.1 m steps, 7 scans; with
``linear_update = 0.25`` m the filter processes scans 0, 3 and 6 (x = 0.05, 0.35, 0.65 m).

By hand, per processed scan: the +y beam crosses the 10 cells of its column from y = 0.0 to 1.0
(free) and ends in the cell [1.0, 1.1) (occupied); the -y beam returns nothing, so the RBPF's map
update (and this truth) marks nothing for it. So ``observed_processed`` knows 3 x 11 = 33 cells:
30 free, 3 occupied, in columns 0, 3 and 6. ``observed`` (every scan, no-return beams clearing to
``range_max``) also knows the 4 other columns and the cells below y = 0.
"""

from __future__ import annotations

import math

import numpy as np

from slam_ann.eval.groundtruth import observed_ground_truth, observed_processed_ground_truth
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.rbpf.presets import slam_config
from slam_ann.sim.world import World

RES = 0.1
MARGIN = 0.5


def small_world() -> World:
    wall = np.array([[-0.5, 1.02], [1.5, 1.02], [1.5, 1.18], [-0.5, 1.18]])
    side = np.array([[1.42, -1.48], [1.48, -1.48], [1.48, -1.42], [1.42, -1.42]])
    return World("two_blocks", (wall, side), spawn_points=np.array([[0.0, 0.0]]))


def small_log() -> ScanLog:
    T = 7
    poses = np.zeros((T, 3))
    poses[:, 0] = 0.05 + 0.1 * np.arange(T)
    poses[:, 1] = 0.05
    return ScanLog(
        stamps=0.2 * np.arange(T),
        ranges=np.zeros((T, 2), dtype=np.float32),  # the truth never reads the ranges
        angles=np.array([math.pi / 2, -math.pi / 2]),
        odom=poses.copy(),
        laser=LaserInfo(range_min=0.12, range_max=3.5),
        gt_poses=poses,
    )


def cells(truth, value=None) -> set[tuple[int, int]]:
    """``{(ix, iy)}`` of known cells (or of those equal to ``value``)."""
    occ = truth.occupancy
    mask = np.isfinite(occ) if value is None else occ == value
    iy, ix = np.nonzero(mask)
    return set(zip(ix.tolist(), iy.tolist(), strict=True))


def test_observed_processed_knows_exactly_the_hand_counted_cells():
    world, log = small_world(), small_log()
    cfg = slam_config("lds01", linear_update=0.25, angular_update=10.0, temporal_update=-1.0)
    truth, frames = observed_processed_ground_truth(world, log, cfg, RES, MARGIN)
    assert frames.tolist() == [0, 3, 6]
    g = truth.grid
    assert (g.origin_x, g.origin_y) == (-1.0, -2.0)  # the lattice the hand count assumes
    cols = [int(round((0.05 + 0.1 * t - g.origin_x) / RES - 0.5)) for t in frames]
    row0 = int(round((0.0 - g.origin_y) / RES))  # the cell [0.0, 0.1) in y
    free = {(c, row0 + k) for c in cols for k in range(10)}
    occupied = {(c, row0 + 10) for c in cols}
    assert cells(truth, 0.0) == free and len(free) == 30
    assert cells(truth, 1.0) == occupied and len(occupied) == 3
    assert cells(truth) == free | occupied


def test_observed_keeps_every_scan_and_no_return_beams():
    world, log = small_world(), small_log()
    cfg = slam_config("lds01", linear_update=0.25, angular_update=10.0, temporal_update=-1.0)
    processed, _ = observed_processed_ground_truth(world, log, cfg, RES, MARGIN)
    every = observed_ground_truth(world, log, RES, MARGIN)
    assert cells(processed) < cells(every)
    g = every.grid
    row0 = int(round((0.0 - g.origin_y) / RES))
    # Every column is seen, and below y = 0 each no-return beam clears its column to the grid's
    # edge (y = -2.0 m: 20 cells) -- 7 columns x (11 + 20) cells.
    assert len(cells(every)) == 7 * 31
    assert all(iy >= row0 for _, iy in cells(processed))
    # The same cells keep the raster's values.
    raster = world.rasterise(RES, MARGIN).occupancy
    known = np.isfinite(processed.occupancy)
    np.testing.assert_array_equal(processed.occupancy[known], raster[known])


def test_observed_processed_follows_the_slam_ranges():
    # max_urange below the wall's 0.97 m: the beam clears up to 0.6 m and marks no wall cell.
    world, log = small_world(), small_log()
    cfg = slam_config(
        "lds01", linear_update=0.25, angular_update=10.0, temporal_update=-1.0, max_urange=0.6
    )
    truth, _ = observed_processed_ground_truth(world, log, cfg, RES, MARGIN)
    assert len(cells(truth, 1.0)) == 0
    # 0.05 .. 0.65 m sampled at 0.1 m: the cells [0.0, 0.1) .. [0.5, 0.6), 6 per column.
    assert len(cells(truth, 0.0)) == 3 * 6
