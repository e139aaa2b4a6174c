"""How an input log is read: the ``input_opts`` config group of the SLAM and evaluation apps.

YAML holds the values (``configs/input_opts/*.yaml``); these frozen dataclasses hold their meaning
and are checked in ``__post_init__``. ``slam_ann.io.open.open_log(path, options)`` consumes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from slam_ann.errors import ConfigError
from slam_ann.io.carmen import ODOMETRY_SOURCES, OUT_OF_ORDER
from slam_ann.io.rosbag import NONFINITE, BagTopics
from slam_ann.sync.lag import LagOptions
from slam_ann.sync.offset import parse_time_offset

LOG_FORMATS = ("auto", "ros2", "ros1", "carmen")


@dataclass(frozen=True)
class CarmenOptions:
    """CARMEN-only settings. ``max_range`` (m): readings above it are invalid (GMapping drops
    readings above 80 m; 81.91 m is a SICK "no return"). ``odometry``: ``flaser`` (the pose fields
    of each laser line, as GMapping) or ``odom`` (ODOM lines). ``out_of_order``: ``error`` or
    ``drop`` a laser line whose timestamp goes back."""

    max_range: float = 80.0
    odometry: str = "flaser"
    laser_profile: str = "sick_lms"
    out_of_order: str = "error"

    def __post_init__(self) -> None:
        if not self.max_range > 0:
            raise ConfigError(f"input_opts.carmen.max_range must be > 0, got {self.max_range}")
        if self.odometry not in ODOMETRY_SOURCES:
            raise ConfigError(
                f"input_opts.carmen.odometry must be one of {list(ODOMETRY_SOURCES)}, got "
                f"{self.odometry!r}"
            )
        if self.out_of_order not in OUT_OF_ORDER:
            raise ConfigError(
                f"input_opts.carmen.out_of_order must be one of {list(OUT_OF_ORDER)}, got "
                f"{self.out_of_order!r}"
            )


@dataclass(frozen=True)
class InputConfig:
    """How ``open_log`` reads a log.

    ``format``: ``auto`` (by path: bag folder / ``.db3`` / ``.mcap`` -> ros2, ``.bag`` -> ros1,
    ``.clf`` / ``.log`` / ``.gz`` -> carmen) or one of ``ros2``, ``ros1``, ``carmen``.
    ``topics``: bag topic and frame names. ``nonfinite``: ``error`` or ``invalid`` (NaN/inf/
    negative bag ranges become 0.0). ``time_offset`` (s): how far the odometry lags the laser; the
    pose of scan ``t`` is the odometry at ``stamps[t] + time_offset`` (bags and CARMEN alike);
    ``"auto"`` (default) estimates it from the log (``slam_ann.sync.lag``, tuned by ``lag``), a
    number turns estimation off. A float-or-string union, which OmegaConf 2.3 types and checks:
    ``input_opts.time_offset=-0.1`` arrives as a float, ``=auto`` as a string.
    ``laser_profile``: the sensor profile name of a bag's laser (``None``: what the bag recorded,
    else ``unknown``).
    """

    format: str = "auto"
    topics: BagTopics = field(default_factory=BagTopics)
    nonfinite: str = "error"
    time_offset: float | str = "auto"
    laser_profile: str | None = None
    carmen: CarmenOptions = field(default_factory=CarmenOptions)
    lag: LagOptions = field(default_factory=LagOptions)

    def __post_init__(self) -> None:
        if self.format not in LOG_FORMATS:
            raise ConfigError(
                f"input_opts.format must be one of {list(LOG_FORMATS)}, got {self.format!r}"
            )
        if self.nonfinite not in NONFINITE:
            raise ConfigError(
                f"input_opts.nonfinite must be one of {list(NONFINITE)}, got {self.nonfinite!r}"
            )
        # "auto" or a finite float (a numeric string from Python code is parsed, not refused)
        object.__setattr__(self, "time_offset", parse_time_offset(self.time_offset))
        if not self.topics.scan or not self.topics.odom:
            raise ConfigError("input_opts.topics.scan and input_opts.topics.odom must be set")
