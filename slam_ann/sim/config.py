"""Typed configuration of the simulator: worlds, routes, the robot's drive and the two apps.

YAML holds the values (``configs/world/*.yaml``, ``configs/drive/*.yaml``, ``configs/calibration/``,
``configs/simulate.yaml``, ``configs/calibrate.yaml``), these frozen dataclasses their meaning;
``__post_init__`` rejects what a schema cannot express, naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.device import check_device
from slam_ann.errors import ConfigError, WorldError
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.world_config import (  # noqa: F401 - re-exported: the simulator's config
    BUILTIN_WORLDS,
    GENERATED,
    MAP_WORLD,
    BuildingConfig,
    CorridorLoopConfig,
    WorldConfig,
)
from slam_ann.typed_config import config_from_dict, require_positive, set_tuple


@dataclass(frozen=True)
class RouteConfig:
    """A route: the robot starts at ``start_pose (3,)`` ``(x, y, yaw)`` and visits
    ``waypoints (P, 2)`` in order, turning in place where needed. ``source`` names its file."""

    start_pose: tuple[float, float, float]
    waypoints: tuple[tuple[float, float], ...]
    source: str = "<memory>"

    def __post_init__(self) -> None:
        where = self.source
        try:
            start = tuple(float(v) for v in self.start_pose)
            wps = tuple((float(w[0]), float(w[1])) for w in self.waypoints if len(w) == 2)
        except (TypeError, ValueError, IndexError):
            raise WorldError(
                f"{where}: start_pose must be [x, y, yaw] and waypoints [[x, y], ...] numbers, "
                f"got start_pose {self.start_pose!r}"
            ) from None
        if len(start) != 3:
            raise WorldError(f"{where}: start_pose must be [x, y, yaw], got {list(start)}")
        if len(wps) != len(self.waypoints):
            bad = next(i for i, w in enumerate(self.waypoints) if len(w) != 2)
            raise WorldError(f"{where}: waypoint {bad} must be [x, y], got {self.waypoints[bad]!r}")
        if not wps:
            raise WorldError(f"{where}: the route has no waypoints")
        if not all(math.isfinite(v) for v in start + sum(wps, ())):
            raise WorldError(f"{where}: start_pose and waypoints must be finite numbers")
        object.__setattr__(self, "start_pose", start)
        object.__setattr__(self, "waypoints", wps)

    @property
    def points(self) -> np.ndarray:
        """``(P + 1, 2)`` the start position followed by the waypoints."""
        return np.array([self.start_pose[:2], *self.waypoints], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type dict, the layout of a route YAML."""
        return {"start_pose": list(self.start_pose), "waypoints": [list(w) for w in self.waypoints]}


def load_route(path: str | Path) -> RouteConfig:
    """Read a route YAML (``start_pose: [x, y, yaw]``, ``waypoints: [[x, y], ...]``).

    Raises ``WorldError`` naming the file for a missing file or a malformed route.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise WorldError(f"{path}: route file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise WorldError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    if not isinstance(data, dict) or "start_pose" not in data or "waypoints" not in data:
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise WorldError(f"{path}: a route needs keys start_pose and waypoints, found {found}")
    wps = data["waypoints"]
    if not isinstance(wps, list) or not all(isinstance(w, list | tuple) for w in wps):
        raise WorldError(f"{path}: waypoints must be a list of [x, y], got {wps!r}")
    if not isinstance(data["start_pose"], list | tuple):
        raise WorldError(f"{path}: start_pose must be [x, y, yaw], got {data['start_pose']!r}")
    return RouteConfig(tuple(data["start_pose"]), tuple(tuple(w) for w in wps), str(path))


@dataclass(frozen=True)
class OdometryNoise:
    """Wheel-encoder odometry errors (fractions are dimensionless).

    ``slip_std``: random slip of each wheel; the error of a wheel's measured travel over a stretch
    ``s`` has std ``slip_std * sqrt(s * 1 m)`` (independent per wheel and per stretch, so it grows
    like a random walk). ``radius_error``: systematic scale error of the left and right wheel's
    measured travel (odometry's wheel radius is off by this fraction). ``separation_error``: the
    fraction by which odometry's wheel separation differs from the true one (rotation scale).
    """

    slip_std: float = 0.0
    radius_error: tuple[float, float] = (0.0, 0.0)
    separation_error: float = 0.0

    def __post_init__(self) -> None:
        set_tuple(self, "radius_error", 2, "drive.odometry")
        if self.slip_std < 0:
            raise ConfigError(f"drive.odometry.slip_std must be >= 0, got {self.slip_std}")
        if not all(abs(e) < 0.5 for e in self.radius_error) or abs(self.separation_error) >= 0.5:
            raise ConfigError(
                "drive.odometry.radius_error / separation_error are fractions and must be within "
                f"(-0.5, 0.5), got {list(self.radius_error)} / {self.separation_error}"
            )


@dataclass(frozen=True)
class DriveConfig:
    """A differential-drive robot following a route, and its wheel-encoder odometry.

    Geometry (m): ``wheel_radius``, ``wheel_separation``, ``robot_radius`` (the footprint's
    circumscribed radius, kept clear of walls). Limits: ``max_linear_speed`` (m/s, also each
    wheel's surface speed), ``max_angular_speed`` (rad/s), ``linear_accel`` (m/s^2),
    ``angular_accel`` (rad/s^2). Route following: ``cruise_speed`` (m/s) on straights,
    ``turn_speed`` (rad/s) turning in place, which happens when the heading error exceeds
    ``turn_in_place_threshold`` (rad) and ends within ``heading_tolerance`` (rad); a waypoint is
    reached within ``waypoint_tolerance`` (m). While driving the robot steers with gain
    ``heading_gain`` (1/s) at a point ``lookahead`` (m) ahead on the segment and slows with
    ``approach_gain`` (1/s) before a waypoint where it must turn. ``clearance`` (m): extra
    margin beyond ``robot_radius`` the route check demands. ``encoder_ticks_per_rev``: encoder
    resolution. ``physics_rate_hz``: integration rate; ``odom_rate_hz``: the /odom stream's rate.
    ``stall_margin`` (s): how much longer than planned a waypoint may take before the run fails.
    """

    name: str = "turtlebot3_burger"
    wheel_radius: float = 0.033
    wheel_separation: float = 0.160
    robot_radius: float = 0.105
    max_linear_speed: float = 0.22
    max_angular_speed: float = 2.84
    linear_accel: float = 0.5
    angular_accel: float = 3.0
    cruise_speed: float = 0.12
    turn_speed: float = 0.5
    turn_in_place_threshold: float = 0.35
    heading_tolerance: float = 0.02
    waypoint_tolerance: float = 0.03
    heading_gain: float = 2.0
    lookahead: float = 0.3
    approach_gain: float = 1.0
    clearance: float = 0.0
    encoder_ticks_per_rev: int = 4096
    physics_rate_hz: float = 100.0
    odom_rate_hz: float = 30.0
    stall_margin: float = 60.0
    odometry: OdometryNoise = field(default_factory=OdometryNoise)

    def __post_init__(self) -> None:
        require_positive(
            "drive",
            self,
            "wheel_radius",
            "wheel_separation",
            "robot_radius",
            "max_linear_speed",
            "max_angular_speed",
            "linear_accel",
            "angular_accel",
            "cruise_speed",
            "turn_speed",
            "turn_in_place_threshold",
            "heading_tolerance",
            "waypoint_tolerance",
            "heading_gain",
            "lookahead",
            "approach_gain",
            "encoder_ticks_per_rev",
            "physics_rate_hz",
            "odom_rate_hz",
            "stall_margin",
        )
        if self.cruise_speed > self.max_linear_speed:
            raise ConfigError(
                f"drive.cruise_speed {self.cruise_speed} m/s exceeds max_linear_speed "
                f"{self.max_linear_speed} m/s"
            )
        if self.turn_speed > self.max_angular_speed:
            raise ConfigError(
                f"drive.turn_speed {self.turn_speed} rad/s exceeds max_angular_speed "
                f"{self.max_angular_speed} rad/s"
            )
        if self.heading_tolerance >= self.turn_in_place_threshold:
            raise ConfigError(
                "drive.heading_tolerance must be below turn_in_place_threshold, got "
                f"{self.heading_tolerance} >= {self.turn_in_place_threshold}"
            )
        if self.clearance < 0:
            raise ConfigError(f"drive.clearance must be >= 0, got {self.clearance}")


@dataclass(frozen=True)
class CalibrationConfig:
    """The wall-calibration protocol (Jamaludin et al.'s, in simulation).

    The laser faces a flat wall with beam 0 perpendicular to it, at each distance (m, laser to
    wall) of ``distances``: ``grid`` = ``start, start + step, ..., stop`` plus
    ``extra_distances``; ``heldout`` = ``heldout_start, ..., heldout_stop`` (same step: the
    points between the grid's); ``both`` = their union. ``readings_per_distance`` revolutions are
    recorded at each distance; each gives one reading per used beam: beam 0 and, if
    ``beam_half_width_deg`` > 0, every beam within that angle of it (true distance
    ``D / cos(angle)``). With ``write_heldout`` the app also writes ``heldout.csv`` (the held-out
    distances, an independent draw) unless ``distances`` is already ``heldout``.
    ``format``: ``csv`` or ``parquet``.
    """

    distances: str = "grid"
    start: float = 0.1
    stop: float = 3.5
    step: float = 0.1
    extra_distances: tuple[float, ...] = ()
    heldout_start: float = 0.15
    heldout_stop: float = 3.45
    readings_per_distance: int = 2000
    beam_half_width_deg: float = 0.0
    write_heldout: bool = True
    format: str = "csv"

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_distances", tuple(float(d) for d in self.extra_distances))
        require_positive("calibration", self, "start", "stop", "step", "readings_per_distance")
        require_positive("calibration", self, "heldout_start", "heldout_stop")
        if self.distances not in ("grid", "heldout", "both"):
            raise ConfigError(
                f"calibration.distances must be grid, heldout or both, got {self.distances!r}"
            )
        if self.start > self.stop or self.heldout_start > self.heldout_stop:
            raise ConfigError(
                "calibration: start must not exceed stop, got "
                f"{self.start} > {self.stop} or {self.heldout_start} > {self.heldout_stop}"
            )
        if any(not d > 0 for d in self.extra_distances):
            raise ConfigError(
                f"calibration.extra_distances must be > 0, got {list(self.extra_distances)}"
            )
        if not 0 <= self.beam_half_width_deg < 90:
            raise ConfigError(
                "calibration.beam_half_width_deg must be in [0, 90), got "
                f"{self.beam_half_width_deg}"
            )
        if self.format not in ("csv", "parquet"):
            raise ConfigError(f"calibration.format must be csv or parquet, got {self.format!r}")

    def _lattice(self, start: float, stop: float) -> np.ndarray:
        n = int(math.floor((stop - start) / self.step + 1e-6)) + 1
        # Round to the micrometre so that 0.1 + 2 * 0.1 is written 0.3, not 0.30000000000000004.
        return np.round(start + self.step * np.arange(n), 6)

    def grid_distances(self) -> np.ndarray:
        """``(D,)`` sorted grid distances (m), extras included."""
        grid = self._lattice(self.start, self.stop)
        return np.unique(np.round(np.concatenate([grid, self.extra_distances]), 6))

    def heldout_distances(self) -> np.ndarray:
        """``(D,)`` the held-out distances (m), between the grid points."""
        return self._lattice(self.heldout_start, self.heldout_stop)

    def selected_distances(self) -> np.ndarray:
        """``(D,)`` the distances ``distances`` selects (m)."""
        if self.distances == "grid":
            return self.grid_distances()
        if self.distances == "heldout":
            return self.heldout_distances()
        return np.unique(np.concatenate([self.grid_distances(), self.heldout_distances()]))


@dataclass(frozen=True)
class SimulateAppConfig:
    """``slam-ann-simulate``: drive ``world`` along ``route`` (a YAML path; None = the world's
    default route) with ``sensor`` and ``drive`` for ``duration_s`` seconds (None = until the
    route ends; the run stops at whichever comes first), seeded by ``seed``. Writes into ``out``:
    ``bag/`` (ROS 2) or ``run.bag`` (``bag_format=ros1``), ``gt_map.pgm`` + ``gt_map.yaml`` and
    ``gt_trajectory.tum``. ``start_stamp``: time of the first scan (s; not 0, which ROS reads as
    "latest"). ``device``: torch device for ray casting, ``auto`` | ``cpu`` | ``cuda[:i]``
    (``slam_ann.device``; auto: CUDA when torch sees one). ``progress``: show a progress bar."""

    world: WorldConfig = field(default_factory=WorldConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    route: str | None = None
    duration_s: float | None = None
    seed: int = 0
    bag_format: str = "ros2"
    start_stamp: float = 1.0
    device: str = "cpu"
    progress: bool = True
    out: str = "outputs/simulate/${now:%Y-%m-%d_%H-%M-%S}"

    def __post_init__(self) -> None:
        object.__setattr__(self, "device", check_device(self.device))
        if self.bag_format not in ("ros2", "ros1"):
            raise ConfigError(f"bag_format must be ros2 or ros1, got {self.bag_format!r}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"duration_s must be > 0, got {self.duration_s}")
        if not self.start_stamp > 0:
            raise ConfigError(
                f"start_stamp must be > 0 (ROS reads 0 as 'latest'), got {self.start_stamp}"
            )


@dataclass(frozen=True)
class CalibrateAppConfig:
    """``slam-ann-calibrate``: record the wall-calibration table of ``sensor`` under
    ``calibration``'s protocol, seeded by ``seed``, into ``out/calibration.csv`` (+ sidecar).

    ``device``: ``auto`` | ``cpu`` | ``cuda[:i]`` as for every app, checked before any work
    (``slam_ann.device.resolve_device``). The protocol's draws run on the CPU whatever it says: a
    table is then the same bit for bit on every machine, and it is too small for a GPU to pay."""

    sensor: SensorConfig = field(default_factory=SensorConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    seed: int = 0
    device: str = "auto"
    out: str = "outputs/calibrate/${now:%Y-%m-%d_%H-%M-%S}"

    def __post_init__(self) -> None:
        object.__setattr__(self, "device", check_device(self.device))


def builtin_config(schema: type, group: str, name: str) -> Any:
    """A config group option of the package's ``configs/`` (``configs/<group>/<name>.yaml``) as
    ``schema``, without Hydra: e.g. ``builtin_config(DriveConfig, "drive", "turtlebot3_burger")``
    or ``builtin_config(SensorConfig, "sensor", "lds01")``."""
    import yaml

    path = resources.files("slam_ann_configs").joinpath(group, f"{name}.yaml")
    if not path.is_file():
        raise ConfigError(f"no config {group}/{name}.yaml in the package's configs/")
    return config_from_dict(schema, yaml.safe_load(path.read_text()) or {}, f"{group}/{name}.yaml")
