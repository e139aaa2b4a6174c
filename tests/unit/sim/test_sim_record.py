"""simulate_run: spin skew, determinism, the log's contents, and the recorded artefacts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from slam_ann.errors import WorldError
from slam_ann.geometry import compose
from slam_ann.io.map_server import read_map
from slam_ann.io.rosbag import read_bag
from slam_ann.io.tum import read_tum
from slam_ann.sensor.spec import NoiseConfig, SensorConfig
from slam_ann.sim.config import DriveConfig, OdometryNoise, RouteConfig
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.record import simulate_run, write_run
from slam_ann.sim.world import World, box

EXACT = NoiseConfig(std0=0.0, std_slope=0.0, dropout_prob=0.0, outlier_prob=0.0)
SPIN = SensorConfig(name="lds01", spin=True, mount=(-0.032, 0.0, 0.0), noise=EXACT)
FIXED = dataclasses.replace(SPIN, name="gazebo", spin=False)
NOISY_DRIVE = DriveConfig(odometry=OdometryNoise(0.002, (0.001, -0.001), 0.01))
START = 1.0e9


def _room() -> World:
    walls = (
        box(-0.2, -0.2, 4.2, 0.0),
        box(-0.2, 3.0, 4.2, 3.2),
        box(-0.2, 0.0, 0.0, 3.0),
        box(4.0, 0.0, 4.2, 3.0),
        box(2.5, 1.8, 2.9, 2.2),
    )
    return World("room", walls, spawn_points=np.array([[1.0, 1.0]]))


TURN = RouteConfig((1.0, 1.0, 0.0), ((0.6, 1.0),), "turn")  # about-turn, in place
LOOP = RouteConfig((1.0, 1.0, 0.0), ((3.2, 1.0), (3.2, 2.5), (1.0, 2.5), (1.0, 1.0)), "loop")


def _beam_ranges_from_truth(run, sensor, t: int, at_scan_start: bool) -> np.ndarray:
    """Independent re-cast of scan t: beam b from the true pose at its own time (or at the
    scan's stamp), the laser mount composed on."""
    b = np.arange(sensor.beams)
    times = run.log.stamps[t] + (0 if at_scan_start else b * sensor.time_increment)
    base = run.truth.at(np.broadcast_to(times, b.shape).astype(np.float64))
    laser = compose(base, np.asarray(sensor.mount)[None])
    r = cast_rays(
        torch.from_numpy(laser[:, :2].copy()),
        torch.from_numpy(laser[:, 2] + sensor.angles),
        torch.from_numpy(run.world.segments),
        sensor.range_max,
    )
    return r.numpy()


def test_spinning_head_skews_the_scan_of_a_turning_robot():
    run = simulate_run(
        _room(), TURN, SPIN, DriveConfig(), duration_s=3.0, seed=0, start_stamp=START
    )
    log = run.log
    assert log.laser.time_increment == pytest.approx(0.2 / 360)
    t = 10  # mid-turn: the robot spins at 0.5 rad/s, 0.1 rad per revolution
    yaw_rate = np.diff(run.truth.at(log.stamps[t] + np.array([0.0, 0.2]))[:, 2])[0] / 0.2
    assert abs(yaw_rate) == pytest.approx(DriveConfig().turn_speed, rel=1e-6)
    own = _beam_ranges_from_truth(run, SPIN, t, at_scan_start=False)
    start = _beam_ranges_from_truth(run, SPIN, t, at_scan_start=True)
    valid = log.ranges[t] > 0
    assert valid.mean() > 0.9
    np.testing.assert_allclose(log.ranges[t][valid], own[valid], rtol=1e-6, atol=1e-6)
    # From the scan-start pose the late beams would differ by centimetres or more.
    late = valid & (np.arange(360) > 180)
    assert np.median(np.abs(start[late] - log.ranges[t][late])) > 0.01
    # A laser that fires at once (gazebo): every beam from the stamp's pose.
    run0 = simulate_run(
        _room(), TURN, FIXED, DriveConfig(), duration_s=3.0, seed=0, start_stamp=START
    )
    assert run0.log.laser.time_increment == 0.0
    once = _beam_ranges_from_truth(run0, FIXED, t, at_scan_start=True)
    v0 = run0.log.ranges[t] > 0
    np.testing.assert_allclose(run0.log.ranges[t][v0], once[v0], rtol=1e-6, atol=1e-6)


def test_log_contents_and_frames():
    lds = SensorConfig(name="lds01", noise=NoiseConfig(std0=0.01, dropout_prob=0.05))
    run = simulate_run(_room(), LOOP, lds, NOISY_DRIVE, seed=4, start_stamp=START)
    log = run.log
    assert run.completed and log.num_beams == 360
    np.testing.assert_allclose(np.diff(log.stamps), 0.2, atol=1e-6)
    assert log.stamps[0] == START
    np.testing.assert_array_equal(log.angles, lds.angles)
    # Odometry starts exactly at the true start pose (world frame), then drifts.
    np.testing.assert_array_equal(log.odom[0], LOOP.start_pose)
    np.testing.assert_array_equal(log.gt_poses[0], LOOP.start_pose)
    drift = np.linalg.norm(log.odom[-1, :2] - log.gt_poses[-1, :2])
    assert 1e-4 < drift < 0.5
    r = log.ranges
    assert np.all((r == 0) | ((r >= lds.range_min) & (r <= lds.range_max)))
    assert (r == 0).mean() == pytest.approx(0.05, abs=0.01)
    assert log.laser.profile == "lds01" and log.laser.mount == lds.mount
    assert log.meta["route_completed"] and log.meta["seed"] == 4
    # The odometry stream runs at 30 Hz from the same start, twists at cruise speed on straights.
    od = run.odom_stream
    np.testing.assert_allclose(np.diff(od.stamps), 1 / 30, atol=1e-6)
    np.testing.assert_array_equal(od.poses[0], LOOP.start_pose)
    assert np.median(od.twists[od.twists[:, 0] > 0.05, 0]) == pytest.approx(0.12, abs=0.005)
    np.testing.assert_array_equal(run.gt_trajectory.poses, log.gt_poses)


def test_same_seed_same_run_bit_for_bit():
    lds = SensorConfig(name="lds01")
    a = simulate_run(_room(), LOOP, lds, NOISY_DRIVE, duration_s=6.0, seed=11)
    b = simulate_run(_room(), LOOP, lds, NOISY_DRIVE, duration_s=6.0, seed=11)
    c = simulate_run(_room(), LOOP, lds, NOISY_DRIVE, duration_s=6.0, seed=12)
    np.testing.assert_array_equal(a.log.ranges, b.log.ranges)
    np.testing.assert_array_equal(a.log.odom, b.log.odom)
    assert not np.array_equal(a.log.ranges, c.log.ranges)
    assert not np.array_equal(a.log.odom, c.log.odom)
    np.testing.assert_array_equal(a.log.gt_poses, c.log.gt_poses)  # truth has no noise


def test_bad_route_fails_before_anything_runs():
    bad = RouteConfig((1.0, 1.0, 0.0), ((2.7, 2.0),), "bad.yaml")  # inside the pillar
    with pytest.raises(WorldError, match="bad.yaml: cannot reach waypoint 0"):
        simulate_run(_room(), bad, SPIN, DriveConfig())
    with pytest.raises(WorldError, match="has no default route"):
        simulate_run(_room(), None, SPIN, DriveConfig())


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_write_run_records_bag_map_and_trajectory(tmp_path, fmt):
    run = simulate_run(
        _room(),
        LOOP,
        SensorConfig(name="lds01"),
        NOISY_DRIVE,
        duration_s=4.0,
        seed=1,
        start_stamp=START,
    )
    paths = write_run(run, tmp_path, fmt)
    assert paths["bag"].name == ("run.bag" if fmt == "ros1" else "bag")
    log = read_bag(paths["bag"])
    np.testing.assert_array_equal(log.ranges, run.log.ranges)
    np.testing.assert_allclose(log.gt_poses, run.log.gt_poses, atol=1e-9)
    assert log.laser.time_increment == pytest.approx(run.log.laser.time_increment, rel=1e-6)
    gt = read_map(paths["gt_map"])
    ref = run.world.rasterise()
    assert gt.grid == ref.grid
    np.testing.assert_array_equal(
        np.nan_to_num(gt.occupancy, nan=-1), np.nan_to_num(ref.occupancy, nan=-1)
    )
    tum = read_tum(paths["gt_trajectory"])
    np.testing.assert_allclose(tum.stamps, run.log.stamps, atol=1e-6)
    np.testing.assert_allclose(tum.poses, run.log.gt_poses, atol=1e-9)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [paths["bag"].name, "gt_map.pgm", "gt_map.yaml", "gt_trajectory.tum"]
    )
