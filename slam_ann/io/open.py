"""One entry point for every input log: ``open_log(path, options) -> ScanLog``."""

from __future__ import annotations

import os
from pathlib import Path

from slam_ann.errors import LogFormatError
from slam_ann.io.carmen import GZIP_MAGIC, read_carmen
from slam_ann.io.config import InputConfig
from slam_ann.io.log import ScanLog
from slam_ann.io.rosbag import read_bag

ROS2_SUFFIXES = (".db3", ".mcap")
ROS1_SUFFIXES = (".bag",)
CARMEN_SUFFIXES = (".clf", ".log", ".gz", ".carmen")


def log_kind(path: str | os.PathLike) -> str:
    """``"ros2"``, ``"ros1"`` or ``"carmen"`` for ``path``, by what it is.

    A folder with ``metadata.yaml`` is a ROS 2 bag (a folder without one but with exactly one
    ``.db3`` / ``.mcap`` file opens that file); ``.db3`` / ``.mcap`` is ROS 2, ``.bag`` ROS 1;
    ``.clf``, ``.log``, ``.carmen`` and anything gzipped are CARMEN. Raises ``LogFormatError``
    for a missing path or an unknown kind.
    """
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: input log not found")
    if path.is_dir():
        if (path / "metadata.yaml").is_file() or _single_storage_file(path) is not None:
            return "ros2"
        raise LogFormatError(
            f"{path}: folder is not a ROS 2 bag (no metadata.yaml and not exactly one "
            f".db3/.mcap file)"
        )
    suffix = path.suffix.lower()
    if suffix in ROS2_SUFFIXES:
        return "ros2"
    if suffix in ROS1_SUFFIXES:
        return "ros1"
    if suffix in CARMEN_SUFFIXES:
        return "carmen"
    with open(path, "rb") as f:
        if f.read(2) == GZIP_MAGIC:
            return "carmen"
    raise LogFormatError(
        f"{path}: unknown log kind (suffix {path.suffix!r}); expected a ROS 2 bag folder or "
        f"{'/'.join(ROS2_SUFFIXES)}, a ROS 1 .bag, or a CARMEN {'/'.join(CARMEN_SUFFIXES)}"
    )


def _single_storage_file(folder: Path) -> Path | None:
    files = [p for p in folder.iterdir() if p.suffix in ROS2_SUFFIXES]
    return files[0] if len(files) == 1 else None


def open_log(path: str | os.PathLike, options: InputConfig | None = None) -> ScanLog:
    """Read any supported log as a ``ScanLog`` (``stamps (T,)``, ``ranges (T, B)``, ...).

    ``options.format`` ``auto`` picks the reader by ``log_kind(path)``; otherwise it names the
    reader. Bags use ``options.topics``, ``nonfinite``, ``time_offset`` and ``laser_profile``;
    CARMEN logs ``options.carmen`` and ``time_offset``; both ``options.lag`` when
    ``time_offset`` is ``"auto"`` (the default: ``meta["time_offset"]`` holds the estimate).
    """
    options = options or InputConfig()
    path = Path(path)
    kind = log_kind(path) if options.format == "auto" else options.format
    if not path.exists():
        raise LogFormatError(f"{path}: input log not found")
    # Both readers take the odometry lag alike: a number, or "auto" estimated as options.lag says.
    lag = {"time_offset": options.time_offset, "lag": options.lag}
    if kind == "carmen":
        c = options.carmen
        rest = {"laser_profile": c.laser_profile, "out_of_order": c.out_of_order}
        return read_carmen(path, c.max_range, c.odometry, **rest, **lag)
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        path = _single_storage_file(path) or path
    return read_bag(path, options.topics, options.nonfinite, profile=options.laser_profile, **lag)
