"""Local maps over stretches of travel: windows, the counting rule, and the case they exist for,
a path that came back displaced (a missed loop closure) and doubled a wall in the final map."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.selfcal.pairs import (
    KEPT,
    REASONS,
    PairConfig,
    cut_tails,
    merge,
    select_pairs,
    submap_pairs,
)
from slam_ann.selfcal.submap import SubmapConfig, local_map, path_length, windows

RES = 0.05
WALL_X = 2.02  # inside cell column 40
X0 = 1.0  # the robot's true x on both passes
SHIFT = 0.1  # m: how far right the SLAM path puts the second pass
STEP = 0.1  # m between scans
FAN = np.deg2rad(np.arange(-40, 41, 2).astype(float))
GRID = GridSpec(0.0, 0.0, RES, 60, 100)  # 3 x 5 m
OPTS = {"max_range": 3.5, "max_urange": 3.5, "occ_thresh": 0.25, "deskew": False}


def _two_passes(noise: float = 0.0, seed: int = 0):
    """A wall at x = 2.02 passed up and then down again (40 scans each, STEP apart), every
    reading true; the SLAM path puts the way down SHIFT m to the right of where it was."""
    up = np.arange(40) * STEP + 0.5
    y = np.concatenate([up, up[::-1]])
    T = y.size
    true = np.stack([np.full(T, X0), y, np.zeros(T)], axis=1)
    path = true.copy()
    path[40:, 0] += SHIFT
    ranges = np.broadcast_to((WALL_X - X0) / np.cos(FAN), (T, FAN.size)).copy()
    rng = np.random.default_rng(seed)
    ranges += noise * rng.standard_normal(ranges.shape)
    log = ScanLog(
        np.arange(T, dtype=float), ranges, FAN, true, LaserInfo(range_min=0.12, range_max=3.5)
    )
    return log, path


def _all_beams_map(log, path):
    """One map of every scan at ``path``: what the SLAM run's final map holds."""
    ang = path[:, 2:3] + log.angles[None, :]
    origins = np.broadcast_to(path[:, None, :2], ang.shape + (2,)).reshape(-1, 2)
    return local_map(GRID, origins, log.ranges.reshape(-1), ang.reshape(-1), 3.5)


def test_windows_cut_the_path_by_travel_and_merge_short_stubs():
    poses = np.stack([np.arange(0, 30.05, 0.1), np.zeros(301), np.zeros(301)], axis=1)
    assert path_length(poses)[-1] == pytest.approx(30.0)
    w = windows(poses, 10.0, 10)
    # 0-10, 10-20, 20-30 m; the lone pose at exactly 30 m joins the last stretch.
    assert [x.size for x in w] == [100, 100, 101]
    assert np.array_equal(np.concatenate(w), np.arange(301))
    assert [x.size for x in windows(poses, 0.0, 10)] == [301]
    assert [x.size for x in windows(poses, 50.0, 10)] == [301]
    assert [x.size for x in windows(poses, 10.0, 150)] == [301]


def test_later_iterations_widen_the_stretch():
    c = SubmapConfig(travel=8.0, growth=2.0)
    assert [c.travel_for(i) for i in (1, 2, 3)] == [8.0, 16.0, 32.0]
    assert SubmapConfig().travel_for(3) == 0.0  # off: the whole map every iteration


@pytest.mark.parametrize(
    "kwargs, field",
    [({"travel": -1.0}, "travel"), ({"growth": 0.5}, "growth"), ({"min_scans": 0}, "min_scans")],
)
def test_the_config_refuses_nonsense(kwargs, field):
    with pytest.raises(ConfigError, match=f"submaps.{field}"):
        SubmapConfig(**kwargs)


def test_the_local_map_counts_hits_over_visits_on_the_maps_lattice():
    log, path = _two_passes()
    occ = _all_beams_map(log, path)
    g = occ.grid
    # Aligned with GRID: the origin is a whole number of cells from GRID's.
    assert (g.origin_x / RES) == pytest.approx(round(g.origin_x / RES))
    ix, iy = g.world_to_cell(np.array([WALL_X, WALL_X + SHIFT, 1.5]), np.array([2.0, 2.0, 2.0]))
    # Both copies are occupied at slam_gmapping's 0.25; the way up's is crossed by the way down's
    # beams on their way to the copy, so it holds hits over about twice as many visits.
    assert occ.occupancy[iy[0], ix[0]] > 0.25  # the wall of the way up
    assert occ.occupancy[iy[1], ix[1]] > 0.5  # its copy from the displaced way down
    assert occ.occupancy[iy[2], ix[2]] == 0.0  # free in front of both
    # The crop ends one cell past the farthest endpoint: nothing behind the walls is held.
    assert g.extent[1] == pytest.approx(WALL_X + SHIFT + RES, abs=RES)
    ux, uy = g.world_to_cell(1.2, 0.1)
    assert np.isnan(occ.occupancy[uy, ux])  # below the fan's reach near the first scan


def test_a_doubled_wall_teaches_the_final_map_a_bias_and_local_maps_none():
    log, path = _two_passes()
    frames = np.arange(log.num_scans)
    cfg = PairConfig()
    whole = select_pairs(log, log, _all_beams_map(log, path), frames, path, cfg, **OPTS)
    down = whole.frame >= 40
    # The way down's rays meet the way up's copy of the wall first: SHIFT too short.
    assert down.sum() > 200
    assert np.median((whole.reading - whole.expected)[down]) == pytest.approx(SHIFT, abs=0.01)
    local = submap_pairs(log, log, GRID, frames, path, cfg, 4.0, 10, **OPTS)
    assert (local.frame >= 40).sum() > 200 and (local.frame < 40).sum() > 200
    np.testing.assert_allclose(local.reading, local.expected, atol=1e-6)


def test_the_pooled_tail_cut_is_the_single_maps_cut():
    log, path = _two_passes(noise=0.01, seed=3)
    path[40:, 0] = X0  # no displacement: one consistent map
    frames = np.arange(log.num_scans)
    occ = _all_beams_map(log, path)
    cfg = PairConfig()
    direct = select_pairs(log, log, occ, frames, path, cfg, **OPTS)
    later = cut_tails(
        merge([select_pairs(log, log, occ, frames, path, cfg, **OPTS, tails=False)]), cfg
    )
    assert direct.counts == later.counts and direct.counts["tail"] > 0
    np.testing.assert_array_equal(direct.reason, later.reason)
    np.testing.assert_array_equal(direct.expected, later.expected)
    assert (later.reason == KEPT).sum() == len(later) == later.counts["kept"]
    assert set(np.unique(later.reason)) <= set(range(-1, len(REASONS)))
