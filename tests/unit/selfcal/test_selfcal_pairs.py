"""Pairs from a hand-made scene: a straight wall at x = 2.02 m, a lone pillar cell behind the
robot, six scans 5 cm apart. Each rejection reason is provoked on purpose and checked by beam."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.selfcal.pairs import KEPT, REASONS, PairConfig, mad_tails, select_pairs

WALL_X = 2.02  # inside cell column 40 of a 5 cm grid
PILLAR_X = 0.52  # inside column 10
X0 = 1.0
Y0 = 2.41  # first scan's y: the +-65 degree beams of all six stay inside the 5 m grid
RES = 0.05
FAN = np.arange(-65, 66)  # deg: beams toward the wall
UP, BACK = 90, (179, 180)  # both back beams end in the pillar's cell
CODE = {name: i for i, name in enumerate(REASONS)}


def _scene(noise: float = 0.0, seed: int = 0):
    angles = np.deg2rad(np.concatenate([FAN, [UP], BACK]).astype(float))
    T = 6
    ys = Y0 + RES * np.arange(T)
    ranges = np.zeros((T, angles.size))
    fan = np.arange(FAN.size)
    ranges[:, fan] = (WALL_X - X0) / np.cos(angles[fan])[None, :]
    ranges[:, FAN.size] = 1.5  # up: ends in free space, its ray leaves the map
    ranges[0, FAN.size + 1 :] = (X0 - PILLAR_X) / np.abs(np.cos(angles[FAN.size + 1 :]))
    rng = np.random.default_rng(seed)
    ranges[ranges > 0] += noise * rng.standard_normal(int((ranges > 0).sum()))
    odom = np.stack([np.full(T, X0), ys, np.zeros(T)], axis=1)
    laser = LaserInfo(range_min=0.12, range_max=3.5)
    log = ScanLog(np.arange(T, dtype=float), ranges, angles, odom, laser)
    grid = GridSpec(0.0, 0.0, RES, 60, 100)  # 3 x 5 m
    occ = np.full(grid.shape, np.nan, dtype=np.float32)
    occ[:, :40] = 0.0  # free up to the wall, unknown behind it
    occ[:, 40] = 1.0
    occ[int(Y0 / RES), 10] = 1.0  # the pillar: only scan 0 looks back at it
    return log, OccupancyMap(occ, grid), odom


def _select(log, occ, poses, **cfg):
    return select_pairs(
        log,
        log,
        occ,
        np.arange(log.num_scans),
        poses,
        PairConfig(**cfg),
        max_range=3.5,
        max_urange=3.5,
        occ_thresh=0.25,
        deskew=False,
    )


def _col(deg: int) -> int:
    return int(np.flatnonzero(np.concatenate([FAN, [UP], BACK]) == deg)[0])


def test_noise_free_expected_ranges_are_the_wall_distance_exactly():
    log, occ, poses = _scene()
    ps = _select(log, occ, poses)
    assert len(ps) > 300
    true = (WALL_X - X0) / np.cos(ps.beam_angle)
    np.testing.assert_allclose(ps.expected, true, atol=1e-9)
    np.testing.assert_allclose(ps.reading, true, atol=1e-5)  # float32 log
    assert np.all(ps.incidence <= np.deg2rad(60.0) + 1e-12)
    # The wall normal comes from float32 endpoints: equal to about 1e-6 rad.
    np.testing.assert_allclose(ps.incidence, np.abs(ps.beam_angle), atol=1e-5)


def test_each_reason_is_given_to_the_beams_that_earn_it():
    log, occ, poses = _scene()
    ps = _select(log, occ, poses)
    r = ps.reason
    # The perpendicular beam of every scan is kept; the upward one leaves the map.
    assert np.all(r[:, _col(0)] == KEPT)
    assert np.all(r[:, _col(UP)] == CODE["map_edge"])
    # The pillar is seen by one scan (fewer than min_scans = 3); the others read nothing there.
    assert np.all(r[0, [_col(a) for a in BACK]] == CODE["rarely_seen"])
    assert np.all(r[1:, [_col(a) for a in BACK]] == CODE["invalid_reading"])
    # Beams beyond 60 degrees: grazing where the wall around their hit is well covered.
    steep = [_col(a) for a in range(61, 66)] + [_col(-a) for a in range(61, 66)]
    # (at the covered wall's far ends fewer than 3 scans put endpoints in a cell)
    assert set(np.unique(r[:, steep])) <= {
        CODE["grazing"],
        CODE["surface_edge"],
        CODE["rarely_seen"],
    }
    assert np.sum(r[:, steep] == CODE["grazing"]) >= 40
    # 60 degrees itself sits on the limit (the fitted normal is off by ~1e-6 rad): not asserted.
    assert np.all(r[:, [_col(a) for a in range(-59, 60)]] == KEPT)
    counts = ps.counts
    assert sum(counts.values()) == ps.beams == log.ranges.size
    assert counts["kept"] == len(ps) == int(np.sum(r == KEPT))


def test_a_lower_incidence_limit_rejects_more_and_only_by_grazing():
    log, occ, poses = _scene()
    wide = _select(log, occ, poses, max_incidence_deg=60.5)
    narrow = _select(log, occ, poses, max_incidence_deg=30.5)
    moved = (wide.reason == KEPT) & (narrow.reason != KEPT)
    assert moved.sum() == 6 * 60  # 31..60 degrees on both sides, six scans
    assert np.all(narrow.reason[moved] == CODE["grazing"])


def test_a_wall_end_is_a_surface_edge():
    log, occ, poses = _scene()
    # The wall cut to y 1.5..4.5 m: the beams reaching beyond it see its ends.
    p = occ.occupancy.copy()
    p[:, 40] = 0.0
    p[30:90, 40] = 1.0
    ps = _select(log, OccupancyMap(p, occ.grid), poses)
    # Beams ending near the wall's cut ends have fewer than 3 occupied, hit cells around them.
    assert ps.counts["surface_edge"] > 0
    edge = ps.reason == CODE["surface_edge"]
    ends = np.abs(
        poses[:, 1][:, None] + (WALL_X - X0) * np.tan(log.angles)[None, :] - 3.0
    )  # distance (m) of the hit from the wall's middle (rows 30..89)
    assert ends[edge].min() > ends[ps.reason == KEPT].max() - 0.2


def test_noisy_outliers_are_gross_or_tails_and_the_rest_is_kept():
    sigma = 0.005
    log, occ, poses = _scene(noise=sigma, seed=3)
    ranges = log.ranges.copy()
    ranges[2, _col(10)] += 0.06  # ~12 sigma: a tail, inside the gross gate
    ranges[3, _col(-20)] += 0.5  # another surface
    log = log.with_ranges(ranges)
    ps = _select(log, occ, poses)
    assert ps.reason[2, _col(10)] == CODE["tail"]
    assert ps.reason[3, _col(-20)] == CODE["gross_residual"]
    # Gaussian noise: a 3.5-MAD cut drops about 0.05 % of clean rows; allow a handful.
    assert ps.counts["tail"] <= 6
    # The expected range comes from a line through n >= 10 other endpoints: the line's offset
    # has a standard error of at most sigma / sqrt(n), and the range along a beam at incidence
    # theta <= 60 deg moves by offset / cos(theta), so 5 such errors bound it.
    err = ps.expected - (WALL_X - X0) / np.cos(ps.beam_angle)
    assert np.abs(err).max() < 5 * sigma / np.sqrt(10) / np.cos(np.deg2rad(60.0))
    assert np.std(err) < 0.5 * sigma  # and typically far less than one reading's noise


def test_mad_tails_cut_per_bin():
    rng = np.random.default_rng(0)
    d = np.repeat([1.05, 2.05], 500)
    res = rng.normal(0.0, np.where(d < 2, 0.01, 0.03))
    res[10], res[600] = 0.06, 0.06  # 6 sigma in the narrow bin, 2 sigma in the wide one
    out = mad_tails(d, res, 0.1, 3.5, 20)
    assert out[10] and not out[600]
    assert out.sum() <= 5


def test_the_config_refuses_nonsense():
    from slam_ann.errors import ConfigError

    with pytest.raises(ConfigError, match="max_incidence_deg"):
        PairConfig(max_incidence_deg=95.0)
    with pytest.raises(ConfigError, match="window"):
        PairConfig(window=0)
