"""Route following, route checks and wheel odometry against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.errors import WorldError
from slam_ann.geometry import wrap_angle
from slam_ann.sim.config import DriveConfig, OdometryNoise, RouteConfig, load_route
from slam_ann.sim.drive import check_route, drive_route, wheel_odometry
from slam_ann.sim.world import World, box

# A fine encoder so quantisation stays far below the tolerances of the noiseless checks.
FINE = {"encoder_ticks_per_rev": 10**9}


def _room() -> World:
    walls = (
        box(-0.2, -0.2, 6.2, 0.0),
        box(-0.2, 4.0, 6.2, 4.2),
        box(-0.2, 0.0, 0.0, 4.0),
        box(6.0, 0.0, 6.2, 4.0),
        box(2.8, 1.5, 3.2, 2.5),
    )  # a pillar in the middle
    return World("room", walls, spawn_points=np.array([[1.0, 1.0]]))


SQUARE = RouteConfig((1.0, 1.0, 0.0), ((5.0, 1.0), (5.0, 3.0), (1.0, 3.0), (1.0, 1.0)), "square")


def test_follows_the_route_turning_in_place():
    cfg = DriveConfig()
    run = drive_route(SQUARE, cfg)
    assert run.completed and np.all(np.isfinite(run.reached))
    end = run.poses[-1]
    assert np.hypot(end[0] - 1.0, end[1] - 1.0) < cfg.waypoint_tolerance
    # Never further than a few cm from the square's edges.
    x, y = run.poses[:, 0], run.poses[:, 1]
    off = np.minimum.reduce([np.abs(y - 1), np.abs(x - 5), np.abs(y - 3), np.abs(x - 1)])
    assert off.max() < 0.03
    dt = 1.0 / cfg.physics_rate_hz
    ds = run.wheel_travel.mean(axis=1) / dt  # forward speed
    dth = (run.wheel_travel[:, 1] - run.wheel_travel[:, 0]) / cfg.wheel_separation / dt
    assert ds.max() == pytest.approx(cfg.cruise_speed, abs=1e-9)
    assert np.abs(run.wheel_travel).max() / dt <= cfg.max_linear_speed + 1e-12
    # Corners are turned in place: while turning fast, the robot barely moves forward.
    in_place = np.abs(ds) < 0.01
    # (a few degrees are steered while moving: the robot stops up to 3 cm short of a corner)
    assert np.sum(np.abs(dth[in_place])) * dt > 0.9 * 3 * (math.pi / 2)
    assert np.abs(dth).max() == pytest.approx(cfg.turn_speed, abs=1e-9)
    # Duration: the route takes ~ 12 m / 0.12 m/s + 3 quarter turns.
    assert 100.0 < run.duration < 125.0


def test_stops_at_duration():
    run = drive_route(SQUARE, DriveConfig(), duration_s=7.5)
    assert not run.completed and run.duration == pytest.approx(7.5)
    assert len(run.times) == 751


def test_noiseless_odometry_equals_ground_truth():
    cfg = DriveConfig(**FINE)
    run = drive_route(SQUARE, cfg)
    odo = wheel_odometry(run.wheel_travel, SQUARE.start_pose, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(odo.poses[0], SQUARE.start_pose)
    err = odo.poses - run.poses
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.abs(err).max() < 1e-6


def test_systematic_errors_give_the_closed_form_drift():
    """Straight 4 m: heading drift (e_r - e_l) L / b; in-place turns scale by 1 / (1 + e_b)."""
    e = (0.002, -0.001)
    cfg = DriveConfig(odometry=OdometryNoise(0.0, e, 0.0), **FINE)
    line = RouteConfig((0.5, 1.0, 0.0), ((4.5, 1.0),), "line")
    run = drive_route(line, cfg)
    odo = wheel_odometry(run.wheel_travel, line.start_pose, cfg, np.random.default_rng(0))
    L = float(np.sum(run.wheel_travel.mean(axis=1)))
    assert odo.poses[-1, 2] - run.poses[-1, 2] == pytest.approx((e[1] - e[0]) * L / 0.16, rel=2e-3)
    assert np.sum(odo.travel) == pytest.approx(L * (1 + 0.5 * (e[0] + e[1])), rel=1e-6)
    sep = 0.03
    cfg = DriveConfig(odometry=OdometryNoise(0.0, (0.0, 0.0), sep), **FINE)
    turn = RouteConfig((1.0, 1.0, 0.0), ((1.0, 3.0),), "turn")  # quarter turn, then 2 m
    run = drive_route(turn, cfg)
    odo = wheel_odometry(run.wheel_travel, turn.start_pose, cfg, np.random.default_rng(0))
    true_turn = float(np.sum(run.wheel_travel[:, 1] - run.wheel_travel[:, 0])) / 0.16
    assert true_turn == pytest.approx(math.pi / 2, abs=0.03)
    assert np.sum(odo.rotation) == pytest.approx(true_turn / (1 + sep), rel=1e-6)


def test_slip_noise_is_a_random_walk_in_distance():
    """Heading error after L metres straight: std slip_std * sqrt(2 L) / b, within 3 SE."""
    slip = 0.004
    cfg = DriveConfig(odometry=OdometryNoise(slip, (0.0, 0.0), 0.0))
    line = RouteConfig((0.5, 1.0, 0.0), ((4.5, 1.0),), "line")
    run = drive_route(line, cfg)
    L = float(np.sum(run.wheel_travel.mean(axis=1)))
    n = 400
    yaw = np.empty(n)
    dist = np.empty(n)
    for k in range(n):
        odo = wheel_odometry(run.wheel_travel, line.start_pose, cfg, np.random.default_rng(k))
        yaw[k] = wrap_angle(odo.poses[-1, 2] - run.poses[-1, 2])
        dist[k] = np.sum(odo.travel) - L
    expected = slip * math.sqrt(2 * L) / cfg.wheel_separation
    se = expected / math.sqrt(2 * (n - 1))
    assert abs(yaw.std(ddof=1) - expected) < 3 * se
    # Forward travel: the mean of the two wheels' errors, std slip * sqrt(L / 2).
    exp_d = slip * math.sqrt(L / 2)
    assert abs(dist.std(ddof=1) - exp_d) < 3 * exp_d / math.sqrt(2 * (n - 1)) + 1e-5
    # Same seed, same odometry, bit for bit.
    a = wheel_odometry(run.wheel_travel, line.start_pose, cfg, np.random.default_rng(7)).poses
    b = wheel_odometry(run.wheel_travel, line.start_pose, cfg, np.random.default_rng(7)).poses
    np.testing.assert_array_equal(a, b)


def test_route_check_names_the_unreachable_waypoint():
    world, cfg = _room(), DriveConfig()
    check_route(world, SQUARE, cfg)
    through = RouteConfig((1.0, 2.0, 0.0), ((2.0, 2.0), (5.0, 2.0)), "r.yaml")
    with pytest.raises(
        WorldError,
        match=r"r.yaml: cannot reach waypoint 1 \(5.000, 2.000\) "
        r"from waypoint 0 \(2.000, 2.000\)",
    ):
        check_route(world, through, cfg)
    grazing = RouteConfig((1.0, 1.0, 0.0), ((1.0, 3.95),), "g.yaml")
    with pytest.raises(WorldError, match="waypoint 0 .* closer than the robot's radius"):
        check_route(world, grazing, cfg)
    inside = RouteConfig((3.0, 2.0, 0.0), ((1.0, 1.0),), "i.yaml")
    with pytest.raises(WorldError, match="start pose .* inside an obstacle"):
        check_route(world, inside, cfg)
    away = RouteConfig((1.0, 1.0, 0.0), ((40.0, 1.0),), "a.yaml")
    with pytest.raises(WorldError, match="waypoint 0 .* outside world"):
        check_route(world, away, cfg)


def test_stalled_robot_fails_naming_the_waypoint():
    cfg = DriveConfig(stall_margin=1.0, cruise_speed=0.05)
    far = RouteConfig((1.0, 1.0, 0.0), ((1.5, 1.0), (1.5, 1.0001)), "s.yaml")
    # The last stretch is 0.1 mm long: reached instantly, nothing stalls.
    assert drive_route(far, cfg).completed
    slow = DriveConfig(stall_margin=1.0, cruise_speed=0.05, approach_gain=1e-3)
    with pytest.raises(WorldError, match=r"s.yaml: the robot could not reach waypoint 0"):
        drive_route(far, slow)


def test_route_files(tmp_path):
    good = tmp_path / "r.yaml"
    good.write_text("start_pose: [1, 2, 0.5]\nwaypoints:\n  - [3, 4]\n  - [5, 6]\n")
    r = load_route(good)
    assert r.start_pose == (1.0, 2.0, 0.5) and r.waypoints == ((3.0, 4.0), (5.0, 6.0))
    with pytest.raises(WorldError, match="route file not found"):
        load_route(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("start_pose: [1, 2]\nwaypoints: [[3, 4]]\n")
    with pytest.raises(WorldError, match=r"bad.yaml: start_pose must be \[x, y, yaw\]"):
        load_route(bad)
    bad.write_text("start_pose: [1, 2, 0]\nwaypoints: [[3, 4], [5]]\n")
    with pytest.raises(WorldError, match="bad.yaml: waypoint 1 must be"):
        load_route(bad)
    bad.write_text("waypoints: [[3, 4]]\n")
    with pytest.raises(WorldError, match="needs keys start_pose and waypoints"):
        load_route(bad)
