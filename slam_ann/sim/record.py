"""Simulate a run (drive, spinning-lidar scans, odometry) and record it as the apps' artefacts.

``simulate_run`` is the library entry point SLAM and the pipeline call without the CLI: it
drives the route, casts every beam of every scan from the laser's true pose *at that beam's
time* (a spinning head: beam ``b`` of scan ``t`` is taken at ``stamps[t] + b * time_increment``,
so a turning robot sees a skewed scan), draws readings through the sensor's ``RangeErrorModel``
and integrates wheel odometry from the true start pose, so a SLAM map lies in the world frame.
``write_run`` records it: a ROS 2 (or ROS 1) bag, the ground-truth map and trajectory.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from slam_ann.errors import WorldError
from slam_ann.geometry import interpolate_poses
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import OdomStream
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.beams import beam_poses
from slam_ann.sim.config import DriveConfig, RouteConfig, WorldConfig, load_route
from slam_ann.sim.drive import DriveResult, check_route, drive_route, wheel_odometry
from slam_ann.sim.raycast import cast_scans
from slam_ann.sim.world import World, load_world
from slam_ann.trajectory import Trajectory

# Scans ray-cast per batch: bounds the (scans x beams x 2) origin tensors and paces progress.
SCANS_PER_BATCH = 256
# The seed's independent streams: odometry noise, range noise.
_STREAM_ODOMETRY, _STREAM_RANGES = 0, 1

Progress = Callable[[str, float, float], None]  # (stage, done, total)


@dataclass(frozen=True, eq=False)
class SimRun:
    """A simulated run.

    ``log``: scans ``(T, B)`` with odometry and ground truth at each scan stamp (the time of its
    first beam); ``odom_stream``: odometry at ``drive.odom_rate_hz`` (``(M,)`` samples);
    ``gt_trajectory``: the true base pose at each scan stamp ``(T,)``; ``truth`` and
    ``odometry``: true and odometry base poses at the physics rate; ``drive``: the true motion;
    ``world``, ``route``: what was driven; ``completed``: whether the route's end was reached.
    """

    log: ScanLog
    odom_stream: OdomStream
    gt_trajectory: Trajectory
    truth: Trajectory
    odometry: Trajectory
    drive: DriveResult
    world: World
    route: RouteConfig
    completed: bool


def seed_streams(seed: int, n: int = 2) -> list[int]:
    """``n`` independent 63-bit seeds derived from ``seed`` (numpy ``SeedSequence``)."""
    ss = np.random.SeedSequence(int(seed))
    return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in ss.spawn(n)]


def beam_rays(
    truth: Trajectory, scan_times: np.ndarray, sensor: SensorConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Every beam's ray, cast from the laser pose at its own time (``slam_ann.sim.beams``).

    ``truth``: base poses over time; ``scan_times (T,)`` each scan's first-beam time. Returns
    ``origins (T, B, 2)`` and world-frame beam ``angles (T, B)``: the laser pose (base pose at
    ``scan_times[t] + b * time_increment``, composed with the mount) plus the beam's angle.
    """
    beam_times = np.arange(sensor.beams) * sensor.time_increment
    laser = beam_poses(truth.stamps, truth.poses, scan_times, beam_times, sensor.mount)
    return laser[..., :2], laser[..., 2] + sensor.angles[None, :]


def true_ranges(
    world: World,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    device: str | torch.device = "cpu",
    on_batch: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Exact distances ``(T, B)`` (``inf`` = nothing within ``max_range``) for beams
    ``origins (T, B, 2)``, ``angles (T, B)`` in ``world``, cast in batches of scans."""
    segs = torch.as_tensor(world.segments, dtype=torch.float64, device=device)
    circ = torch.as_tensor(world.circles, dtype=torch.float64, device=device)
    T = origins.shape[0]
    out = np.empty(angles.shape, dtype=np.float64)
    for lo in range(0, T, SCANS_PER_BATCH):
        hi = min(T, lo + SCANS_PER_BATCH)
        o = torch.as_tensor(origins[lo:hi], dtype=torch.float64, device=device)
        a = torch.as_tensor(angles[lo:hi], dtype=torch.float64, device=device)
        out[lo:hi] = cast_scans(o, a, segs, max_range, circ, oriented=True).cpu().numpy()
        if on_batch is not None:
            on_batch(hi)
    return out


def simulate_run(
    world: World | WorldConfig | str,
    route: RouteConfig | str | Path | None,
    sensor: SensorConfig,
    drive: DriveConfig,
    duration_s: float | None = None,
    seed: int = 0,
    start_stamp: float = 1.0,
    device: str | torch.device = "cpu",
    progress: Progress | None = None,
) -> SimRun:
    """Simulate driving ``route`` (None: the world's default) in ``world`` with ``sensor``.

    The run stops at ``duration_s`` or at the route's end, whichever comes first. Scans start at
    ``start_stamp`` (s) every ``sensor.scan_time``; a scan is recorded when its whole revolution
    fits in the run (at least one scan). Deterministic given ``seed`` (bit for bit on one
    device). Raises ``WorldError`` for an unusable world or route before simulating anything.
    Returns a ``SimRun`` whose ``log`` has ``T`` scans of ``B = sensor.beams`` beams.
    """
    if not isinstance(world, World):
        world = load_world(world)
    if route is None:
        if world.default_route is None:
            raise WorldError(
                f"{world.source}: world {world.name!r} has no default route; pass route=<file.yaml>"
            )
        route = world.default_route
    elif not isinstance(route, RouteConfig):
        route = load_route(route)
    check_route(world, route, drive)

    def stage(name: str, total: float):
        return None if progress is None else (lambda done: progress(name, done, total))

    motion = drive_route(route, drive, duration_s, stage("drive", duration_s or math.nan))
    truth = Trajectory(motion.times, motion.poses)
    _check_free(world, truth, route)
    odo_seed, range_seed = seed_streams(seed)
    odo = wheel_odometry(
        motion.wheel_travel, route.start_pose, drive, np.random.default_rng(odo_seed)
    )

    st, ti, B = sensor.scan_time, sensor.time_increment, sensor.beams
    T = max(1, int(math.floor((motion.duration - (B - 1) * ti) / st + 1e-9)) + 1)
    scan_times = np.arange(T, dtype=np.float64) * st
    origins, angles = beam_rays(truth, scan_times, sensor)
    on_batch = None
    if progress is not None:

        def on_batch(done: int) -> None:
            progress("scan", done * st, T * st)

    ranges_true = true_ranges(world, origins, angles, sensor.range_max, device, on_batch)
    gen = torch.Generator().manual_seed(range_seed)
    model = RangeErrorModel(sensor)
    readings = model.sample(
        torch.from_numpy(ranges_true), gen, torch.from_numpy(sensor.angles)
    ).numpy()

    stamps = start_stamp + scan_times
    odom_at_scans = interpolate_poses(motion.times, odo.poses, scan_times)
    gt_at_scans = interpolate_poses(motion.times, motion.poses, scan_times)
    laser = LaserInfo(
        range_min=sensor.range_min,
        range_max=sensor.range_max,
        time_increment=ti,
        scan_time=st,
        mount=tuple(float(v) for v in sensor.mount),
        frame_id=sensor.frame_id,
        profile=sensor.name,
    )
    meta = {
        "simulator": "slam_ann.sim",
        "world": world.name,
        "world_source": world.source,
        "route": route.to_dict(),
        "route_source": route.source,
        "route_completed": motion.completed,
        "seed": int(seed),
        "duration_s": motion.duration,
        "sensor": asdict(sensor),
        "drive": asdict(drive),
    }
    log = ScanLog(
        stamps,
        readings,
        sensor.angles,
        odom_at_scans,
        laser,
        gt_at_scans,
        None,
        f"sim:{world.name}",
        meta,
    )
    odom_stream = _odom_stream(motion, odo, drive, start_stamp)
    return SimRun(
        log=log,
        odom_stream=odom_stream,
        gt_trajectory=Trajectory(stamps, gt_at_scans),
        truth=Trajectory(start_stamp + motion.times, motion.poses),
        odometry=Trajectory(start_stamp + motion.times, odo.poses),
        drive=motion,
        world=world,
        route=route,
        completed=motion.completed,
    )


def _check_free(world: World, truth: Trajectory, route: RouteConfig) -> None:
    """The route check keeps the robot clear of walls; this guards the controller: no true pose
    may fall in an occupied ground-truth cell."""
    occ = world.rasterise()
    g = occ.grid
    ix, iy = g.world_to_cell(truth.poses[:, 0], truth.poses[:, 1])
    inside = g.in_bounds(ix, iy)
    hit = np.zeros(len(truth), dtype=bool)
    hit[inside] = occ.occupancy[iy[inside], ix[inside]] == 1.0
    if hit.any():
        k = int(np.argmax(hit))
        x, y, _ = truth.poses[k]
        raise WorldError(
            f"{route.source}: the robot entered an occupied cell at ({x:.3f}, {y:.3f}) after "
            f"{truth.stamps[k]:.2f} s; give the route more clearance"
        )


def _odom_stream(motion: DriveResult, odo, drive: DriveConfig, start_stamp: float) -> OdomStream:
    """Odometry at ``drive.odom_rate_hz``: poses interpolated from the physics rate, twists the
    mean measured velocity over the preceding odometry period."""
    period = 1.0 / drive.odom_rate_hz
    M = int(math.floor(motion.duration / period + 1e-9)) + 1
    t = np.arange(M, dtype=np.float64) * period
    poses = interpolate_poses(motion.times, odo.poses, t)
    dist = np.concatenate([[0.0], np.cumsum(odo.travel)])
    turn = np.concatenate([[0.0], np.cumsum(odo.rotation)])
    t0 = np.maximum(t - period, 0.0)
    span = np.where(t > t0, t - t0, 1.0)
    vx = (np.interp(t, motion.times, dist) - np.interp(t0, motion.times, dist)) / span
    wz = (np.interp(t, motion.times, turn) - np.interp(t0, motion.times, turn)) / span
    twists = np.stack([vx, np.zeros_like(vx), wz], axis=1)
    twists[0] = 0.0
    return OdomStream(start_stamp + t, poses, twists)


def write_run(
    run: SimRun,
    out_dir: str | Path,
    bag_format: str = "ros2",
    resolution: float = 0.05,
    margin: float = 0.5,
) -> dict[str, Path]:
    """Record ``run`` in ``out_dir``: ``bag/`` (ROS 2) or ``run.bag`` (ROS 1), ``gt_map.pgm`` +
    ``gt_map.yaml`` (map_server, world frame) and ``gt_trajectory.tum`` (true base pose at each
    scan stamp). Each file is written atomically; if any write fails, the ones already written
    are removed, so nothing half-written is left. Returns the written paths by kind."""
    from slam_ann.io.map_server import write_map
    from slam_ann.io.rosbag import write_bag
    from slam_ann.io.tum import write_tum

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / ("run.bag" if bag_format == "ros1" else "bag")
    gt_yaml, tum = out / "gt_map.yaml", out / "gt_trajectory.tum"
    # Each write is atomic, so a path is listed only once its own write succeeded: a failing
    # write leaves what was there before (an earlier run's bag, say) for the cleanup to spare.
    written: list[Path] = []
    try:
        write_bag(bag, run.log, fmt=bag_format, odom_stream=run.odom_stream)
        written.append(bag)
        write_map(run.world.rasterise(resolution, margin), gt_yaml)
        written += [gt_yaml, out / "gt_map.pgm"]
        write_tum(tum, run.gt_trajectory)
        written.append(tum)
    except BaseException:
        for p in written:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            elif p.exists():
                p.unlink()
        raise
    return {"bag": bag, "gt_map": gt_yaml, "gt_map_image": out / "gt_map.pgm", "gt_trajectory": tum}
