"""A Turtlebot3-style differential-drive robot following a route, and its wheel odometry.

The robot follows the route's straight segments at ``cruise_speed``, steering at a point
``lookahead`` ahead on the segment (pure pursuit), turning in place wherever the heading error
exceeds ``turn_in_place_threshold`` (at the start and at sharp waypoints), with acceleration and
wheel-speed limits; the true pose is integrated exactly along each step's arc. The wheel
encoders then see each wheel's travel with a systematic scale error and random slip, quantised
to encoder ticks, and odometry integrates them the standard way (midpoint heading,
Siegwart & Nourbakhsh, "Introduction to Autonomous Mobile Robots", eq. 5.7; Turtlebot3's
``odometry.cpp``), from the robot's true start pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slam_ann.errors import WorldError
from slam_ann.geometry import wrap_angle
from slam_ann.sim.config import DriveConfig, RouteConfig
from slam_ann.sim.world import World

# Progress callbacks fire every this many physics steps.
PROGRESS_EVERY = 1000


@dataclass(frozen=True, eq=False)
class DriveResult:
    """The true motion of a run at the physics rate.

    ``times (N + 1,)`` s from the start; ``poses (N + 1, 3)`` true base poses (world frame);
    ``wheel_travel (N, 2)`` true ground travel of the left and right wheel in each step (m);
    ``reached (P,)`` the time each waypoint was reached (NaN if not); ``completed`` whether the
    route's end was reached (else the run hit its duration).
    """

    times: np.ndarray
    poses: np.ndarray
    wheel_travel: np.ndarray
    reached: np.ndarray
    completed: bool

    @property
    def duration(self) -> float:
        """Seconds simulated."""
        return float(self.times[-1])


def check_route(world: World, route: RouteConfig, cfg: DriveConfig) -> None:
    """Raise ``WorldError`` unless the robot can drive ``route`` in ``world``: every straight
    stretch (start -> waypoint 0 -> waypoint 1 ...) must stay ``robot_radius + clearance`` away
    from every obstacle, inside the world's ground-truth grid. The message names the waypoint."""
    pts = route.points
    grid = world.grid_spec()
    xmin, xmax, ymin, ymax = grid.extent
    outside = (pts[:, 0] < xmin) | (pts[:, 0] > xmax) | (pts[:, 1] < ymin) | (pts[:, 1] > ymax)
    need = cfg.robot_radius + cfg.clearance

    def name(k: int) -> str:
        x, y = pts[k]
        return ("the start pose" if k == 0 else f"waypoint {k - 1}") + f" ({x:.3f}, {y:.3f})"

    if outside.any():
        k = int(np.argmax(outside))
        raise WorldError(
            f"{route.source}: {name(k)} lies outside world {world.name!r} "
            f"(x {xmin:.2f}..{xmax:.2f}, y {ymin:.2f}..{ymax:.2f})"
        )
    if world.is_occupied(pts[:1])[0]:
        raise WorldError(f"{route.source}: {name(0)} is inside an obstacle of {world.name!r}")
    d0, i0 = world.path_clearance(pts[:1], pts[:1])
    if d0[0] < need:
        raise WorldError(
            f"{route.source}: {name(0)} is {d0[0]:.3f} m from {world.describe_obstacle(int(i0[0]))}"
            f", closer than the robot's radius {cfg.robot_radius} m + clearance {cfg.clearance} m"
        )
    d, idx = world.path_clearance(pts[:-1], pts[1:])
    bad = np.nonzero(d < need)[0]
    if len(bad):
        k = int(bad[0])
        raise WorldError(
            f"{route.source}: cannot reach {name(k + 1)} from {name(k)}: the straight path passes "
            f"{d[k]:.3f} m from {world.describe_obstacle(int(idx[k]))}, closer than the robot's "
            f"radius {cfg.robot_radius} m + clearance {cfg.clearance} m"
        )


def drive_route(
    route: RouteConfig,
    cfg: DriveConfig,
    duration_s: float | None = None,
    on_progress: Callable[[float], None] | None = None,
) -> DriveResult:
    """Drive ``route`` until its end or ``duration_s`` seconds, whichever comes first.

    Deterministic (no noise: the true motion). Raises ``WorldError`` naming the waypoint when the
    robot fails to reach one within its planned time plus ``stall_margin``. ``on_progress`` gets
    the simulated seconds done, now and then.
    """
    dt = 1.0 / cfg.physics_rate_hz
    half_b = 0.5 * cfg.wheel_separation
    pts = [tuple(map(float, p)) for p in route.points]
    n_wp = len(pts) - 1
    max_steps = math.inf if duration_s is None else int(math.floor(duration_s / dt + 1e-9))
    x, y, th = map(float, route.start_pose)
    v = w = 0.0
    xs, ys, ths, sl, sr = [x], [y], [th], [], []
    reached = np.full(n_wp, np.nan)
    target = 1
    mode = "turn"
    steps = 0
    stop_at = _stop_flags(pts, cfg.turn_in_place_threshold)
    deadline = _deadline(pts, target, th, cfg)
    completed = False
    v_step, w_step = cfg.linear_accel * dt, cfg.angular_accel * dt
    while steps < max_steps:
        tx, ty = pts[target]
        ex, ey = tx - x, ty - y
        dist = math.hypot(ex, ey)
        if dist < cfg.waypoint_tolerance:
            reached[target - 1] = steps * dt
            target += 1
            if target > n_wp:
                completed = True
                break
            deadline = steps * dt + _deadline(pts, target, th, cfg)
            continue
        if steps * dt > deadline:
            raise WorldError(
                f"{route.source}: the robot could not reach waypoint {target - 1} ({tx:.3f}, "
                f"{ty:.3f}) within {deadline:.1f} s (it is {dist:.3f} m away at "
                f"({x:.3f}, {y:.3f}))"
            )
        sx, sy = pts[target - 1]
        seg = math.hypot(tx - sx, ty - sy)
        if seg > 1e-9:
            ux, uy = (tx - sx) / seg, (ty - sy) / seg
            along = min((x - sx) * ux + (y - sy) * uy + cfg.lookahead, seg)
            cx, cy = sx + along * ux, sy + along * uy
            if math.hypot(cx - x, cy - y) < 1e-6:
                cx, cy = tx, ty
        else:
            cx, cy = tx, ty
        err = wrap_angle(math.atan2(cy - y, cx - x) - th)
        if mode == "turn" and abs(err) < cfg.heading_tolerance:
            mode = "drive"
        elif mode == "drive" and abs(err) > cfg.turn_in_place_threshold:
            mode = "turn"
        if mode == "turn":
            v_cmd = 0.0
            w_cmd = max(-cfg.turn_speed, min(cfg.turn_speed, cfg.heading_gain * err))
        else:
            v_cmd = cfg.cruise_speed
            if stop_at[target]:
                v_cmd = min(v_cmd, cfg.approach_gain * dist)
            w_cmd = cfg.heading_gain * err
        # Acceleration limits, then the wheels' surface-speed limit (keeping the curvature).
        v += max(-v_step, min(v_step, v_cmd - v))
        w += max(-w_step, min(w_step, w_cmd - w))
        w = max(-cfg.max_angular_speed, min(cfg.max_angular_speed, w))
        wheel = max(abs(v - w * half_b), abs(v + w * half_b))
        if wheel > cfg.max_linear_speed:
            v, w = v * cfg.max_linear_speed / wheel, w * cfg.max_linear_speed / wheel
        # Exact integration along the step's arc.
        dth = w * dt
        if abs(dth) > 1e-12:
            r = v / w
            x += r * (math.sin(th + dth) - math.sin(th))
            y -= r * (math.cos(th + dth) - math.cos(th))
        else:
            x += v * dt * math.cos(th)
            y += v * dt * math.sin(th)
        th = wrap_angle(th + dth)
        xs.append(x)
        ys.append(y)
        ths.append(th)
        sl.append((v - w * half_b) * dt)
        sr.append((v + w * half_b) * dt)
        steps += 1
        if on_progress is not None and steps % PROGRESS_EVERY == 0:
            on_progress(steps * dt)
    times = np.arange(steps + 1, dtype=np.float64) * dt
    poses = np.stack([xs, ys, ths], axis=1)
    travel = np.stack([sl, sr], axis=1) if steps else np.zeros((0, 2))
    return DriveResult(times, poses, travel, reached, completed)


def _stop_flags(pts: list[tuple[float, float]], threshold: float) -> list[bool]:
    """Per waypoint index (into ``pts``): must the robot slow to a stop there (route end or a
    turn sharper than ``threshold``)?"""
    flags = [False] * len(pts)
    for k in range(1, len(pts)):
        if k == len(pts) - 1:
            flags[k] = True
            continue
        a = math.atan2(pts[k][1] - pts[k - 1][1], pts[k][0] - pts[k - 1][0])
        b = math.atan2(pts[k + 1][1] - pts[k][1], pts[k + 1][0] - pts[k][0])
        flags[k] = abs(wrap_angle(b - a)) > threshold
    return flags


def _deadline(pts, target: int, yaw: float, cfg: DriveConfig) -> float:
    """Planned seconds to reach ``pts[target]`` (drive plus turn) plus ``stall_margin``."""
    sx, sy = pts[target - 1]
    tx, ty = pts[target]
    seg = math.hypot(tx - sx, ty - sy)
    turn = abs(wrap_angle(math.atan2(ty - sy, tx - sx) - yaw)) if seg > 1e-9 else 0.0
    return seg / cfg.cruise_speed + turn / cfg.turn_speed + cfg.stall_margin


@dataclass(frozen=True, eq=False)
class WheelOdometry:
    """Odometry integrated from noisy encoders at the physics rate.

    ``poses (N + 1, 3)`` odom-frame poses (starting at the true start pose); ``travel (N,)`` and
    ``rotation (N,)`` the measured forward travel (m) and heading change (rad) in each step.
    """

    poses: np.ndarray
    travel: np.ndarray
    rotation: np.ndarray


def wheel_odometry(
    wheel_travel: np.ndarray,
    start_pose: np.ndarray | tuple[float, float, float],
    cfg: DriveConfig,
    rng: np.random.Generator,
) -> WheelOdometry:
    """Odometry from the true wheel travel ``(N, 2)`` (left, right; m per step).

    Measured travel = true travel x (1 + ``radius_error``) + slip noise with variance
    ``slip_std^2 * |travel|`` (a random walk in distance), quantised by accumulating encoder
    ticks; odometry uses the nominal wheel separation scaled by (1 + ``separation_error``) and the
    midpoint-heading update ``x += ds cos(theta + dtheta / 2)``.
    """
    noise = cfg.odometry
    s = np.asarray(wheel_travel, dtype=np.float64).reshape(-1, 2)
    scale = 1.0 + np.asarray(noise.radius_error, dtype=np.float64)
    eps = rng.standard_normal(s.shape)
    measured = s * scale[None] + noise.slip_std * np.sqrt(np.abs(s)) * eps
    tick = 2.0 * math.pi * cfg.wheel_radius / cfg.encoder_ticks_per_rev
    # Encoders count whole ticks of the accumulated rotation (floor, as a counter does).
    ticks = np.floor(np.cumsum(measured, axis=0) / tick + 1e-9)
    ticks = np.vstack([np.zeros((1, 2)), ticks])
    d = np.diff(ticks, axis=0) * tick
    ds = 0.5 * (d[:, 0] + d[:, 1])
    dth = (d[:, 1] - d[:, 0]) / (cfg.wheel_separation * (1.0 + noise.separation_error))
    x0, y0, th0 = (float(v) for v in start_pose)
    heading = th0 + np.concatenate([[0.0], np.cumsum(dth)])
    mid = heading[:-1] + 0.5 * dth
    xs = x0 + np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    ys = y0 + np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    poses = np.stack([xs, ys, wrap_angle(heading)], axis=1)
    return WheelOdometry(poses, ds, dth)
