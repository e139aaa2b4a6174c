"""What reading and writing bags share: names and types, the topic/frame set, the ``rosbags``
typestores, stamp and quaternion conversions, and one opened, checked reader.

``slam_ann.io.rosbag`` describes what a bag holds and re-exports everything here;
``rosbag_read`` loads a bag as a ``ScanLog``, ``rosbag_write`` records one,
``bag_rewrite`` copies a bag with corrected scans.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from slam_ann.errors import DataError, LogFormatError, MissingDependencyError, SlamAnnError
from slam_ann.geometry import wrap_angle

FORMATS = ("ros2", "ros1")
STORAGES = ("sqlite3", "mcap")
NONFINITE = ("error", "invalid")
SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
POSE_COV_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_TYPES = (ODOM_TYPE, POSE_STAMPED_TYPE, POSE_COV_TYPE)
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
# rosbag2 metadata version 8 (Jazzy) still stores QoS profiles as a YAML string, which Humble's
# rosbag2 also reads; version 9 changed that serialisation and older distros reject it.
ROS2_BAG_VERSION = 8
CUSTOM_DATA_PREFIX = "slam_ann."
NS = 1_000_000_000
# ROS 1 tf2_msgs/TFMessage md5 (the same as tf/tfMessage); rosbags' Noetic store lacks the type.
TF_MSG_MD5 = "94810edda583a504dfda3829e70d7eec"
TF_MSG_DEF = "geometry_msgs/TransformStamped[] transforms"


@dataclass(frozen=True)
class BagTopics:
    """Topic and frame names of a bag. The defaults load a real Turtlebot3 bag (``/scan`` in
    ``base_scan``, ``/odom`` from ``odom`` to ``base_footprint``) and what ``write_bag`` records.

    ``odom`` may be ``/tf``: the odometry is then the ``odom_frame`` -> ``base_frame`` transform
    on ``/tf``. ``ground_truth`` ``None`` skips ground truth. ``tf``: write ``/tf`` and
    ``/tf_static`` (and, when reading, take the laser mount from ``/tf_static``).
    """

    scan: str = "/scan"
    odom: str = "/odom"
    ground_truth: str | None = "/ground_truth"
    tf: bool = True
    base_frame: str = "base_footprint"
    odom_frame: str = "odom"
    world_frame: str = "map"


class BagMessage(NamedTuple):
    """One deserialised message: ``timestamp_ns`` is the bag's receive time."""

    topic: str
    msgtype: str
    timestamp_ns: int
    msg: Any


#: What to install for bags; the range is the one tested (see ``rosbags_compat``).
ROSBAGS_REQUIREMENT = "rosbags>=0.11.9,<0.12"


def require_rosbags() -> None:
    """Raise ``MissingDependencyError`` with the install hint when ``rosbags`` is missing."""
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            f'reading and writing bags needs rosbags: pip install "{ROSBAGS_REQUIREMENT}"'
        ) from None


def bag_format(path: str | os.PathLike) -> str:
    """``"ros1"`` for a ``.bag`` file, ``"ros2"`` for anything else (folder, .db3, .mcap)."""
    return "ros1" if Path(path).suffix == ".bag" else "ros2"


def typestore_for(fmt: str = "ros2", distro: str | None = None):
    """The ``rosbags`` typestore used to write (and, for bags without definitions, read) ``fmt``.

    ``fmt`` is ``"ros2"`` (default store Humble, the Turtlebot3 distro; ``distro`` may name
    another, e.g. ``"jazzy"``) or ``"ros1"`` (Noetic, with ``tf2_msgs/msg/TFMessage`` added,
    which rosbags' Noetic store lacks). The message definitions we write are the same in every
    distro, so the choice only affects the embedded definition text and hashes.
    """
    require_rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if fmt == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        if TF_TYPE not in store.types:
            store.register(get_types_from_msg(TF_MSG_DEF, TF_TYPE))
        return store
    if fmt != "ros2":
        raise DataError(f"bag format must be one of {list(FORMATS)}, got {fmt!r}")
    name = f"ROS2_{(distro or 'humble').upper()}"
    try:
        return get_typestore(getattr(Stores, name))
    except AttributeError:
        known = [s.name[5:].lower() for s in Stores if s.name.startswith("ROS2_")]
        raise DataError(f"unknown ROS 2 distro {distro!r}; rosbags knows {known}") from None


def stamp_to_ns(t: float) -> int:
    """Seconds (float64) to integer nanoseconds, exact for epoch-scale stamps (see
    ``slam_ann.io.rosbag``)."""
    sec = math.floor(t)
    return int(sec) * NS + int(round((t - sec) * NS))


def ns_to_stamp(ns: int | np.ndarray) -> float | np.ndarray:
    """Integer nanoseconds to float64 seconds (``sec + nsec * 1e-9``, the nearest float)."""
    ns = np.asarray(ns, dtype=np.int64)
    out = (ns // NS).astype(np.float64) + (ns % NS).astype(np.float64) * 1e-9
    return float(out) if out.ndim == 0 else out


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Planar rotation ``yaw`` (rad) as a unit quaternion ``(x, y, z, w)``."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, in [-pi, pi)) of a quaternion, ignoring roll and pitch (ZYX convention)."""
    return float(wrap_angle(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))))


@contextlib.contextmanager
def open_reader(path: str | os.PathLike) -> Iterator[Any]:
    """An open ``rosbags.highlevel.AnyReader`` on a ROS 1 ``.bag`` or a ROS 2 bag (folder with
    ``metadata.yaml``, or a bare ``.db3`` / ``.mcap``). Any failure inside the block other than
    a ``SlamAnnError`` (a truncated or corrupt file surfaces while iterating, too) is re-raised as
    ``LogFormatError`` naming the path, the original chained."""
    require_rosbags()
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: bag not found")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise LogFormatError(
            f"{path}: a ROS 2 bag folder needs metadata.yaml; found "
            f"{sorted(p.name for p in path.iterdir())}"
        )
    _check_storage_files(path)
    try:
        with AnyReader([path], default_typestore=typestore_for(bag_format(path))) as reader:
            _check_connections(path, reader.connections)
            yield reader
    except SlamAnnError:
        raise
    except Exception as err:
        # A corrupt bag surfaces as anything from rosbags' own errors to sqlite/apsw errors,
        # KeyError, AssertionError or MemoryError from a garbled length: one boundary, one error.
        detail = " ".join(str(err).split())  # one line
        raise LogFormatError(
            f"{path}: cannot read bag ({type(err).__name__}: {detail}); the file may be truncated "
            "or corrupt"
        ) from err


#: A ROS topic or message type name holds no blank or control character (ROS name rules).
MALFORMED_NAME = re.compile(r"[\s\x00-\x1f\x7f]")


def _check_connections(path: Path, connections: Any) -> None:
    # Names come from the bag's own index (metadata.yaml, the ROS 1 connection records): one
    # that breaks the name rules is damage, and would break every message that quotes it.
    for c in connections:
        if not c.topic or MALFORMED_NAME.search(c.topic) or MALFORMED_NAME.search(c.msgtype):
            raise LogFormatError(
                f"{path}: the bag's index names topic {c.topic!r} with message type "
                f"{c.msgtype!r}; a name with blanks or control characters is not ROS's (the "
                "index is corrupt)"
            )


SQLITE_MAGIC = b"SQLite format 3\x00"
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _check_storage_files(path: Path) -> None:
    # A ROS 2 storage file cut short can still open (sqlite ignores a partial last page, an mcap
    # without its footer is read up to the cut), so check what a complete file must look like.
    files = sorted(path.iterdir()) if path.is_dir() else [path]
    for f in files:
        if f.suffix == ".db3":
            size = f.stat().st_size
            with open(f, "rb") as fh:
                head = fh.read(18)
            if len(head) < 18 or head[:16] != SQLITE_MAGIC:
                raise LogFormatError(f"{f}: not an sqlite3 database (truncated or corrupt bag)")
            page = int.from_bytes(head[16:18], "big")
            page = 65536 if page == 1 else page
            if size % page:
                raise LogFormatError(
                    f"{f}: size {size} bytes is not a whole number of {page}-byte sqlite pages; "
                    "the bag is truncated"
                )
        elif f.suffix == ".mcap":
            size = f.stat().st_size
            with open(f, "rb") as fh:
                head = fh.read(len(MCAP_MAGIC))
                fh.seek(max(0, size - len(MCAP_MAGIC)))
                tail = fh.read()
            if head != MCAP_MAGIC or tail != MCAP_MAGIC:
                raise LogFormatError(
                    f"{f}: mcap file lacks its {'header' if head != MCAP_MAGIC else 'footer'} "
                    "magic; the bag is truncated or still being recorded"
                )


def iter_messages(
    path: str | os.PathLike, topics: Collection[str] | None = None
) -> Iterator[BagMessage]:
    """Deserialised messages of ``topics`` (all when ``None``) in receive-time order.

    Streams: nothing is held in memory beyond one message. Topics that are not in the bag are
    ignored here; check ``bag_topics(path)`` first when a topic is required.
    """
    with open_reader(path) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, ts, raw in reader.messages(connections=conns):
            yield BagMessage(
                conn.topic, conn.msgtype, int(ts), reader.deserialize(raw, conn.msgtype)
            )


def bag_topics(path: str | os.PathLike) -> dict[str, str]:
    """``{topic: msgtype}`` of a bag."""
    with open_reader(path) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def topic_listing(available: Mapping[str, str]) -> str:
    """``"/odom (nav_msgs/msg/Odometry), /scan (...)"``: a bag's ``{topic: msgtype}`` for errors."""
    return ", ".join(f"{k} ({v})" for k, v in sorted(available.items())) or "none"


def check_scan_topic(path: str | os.PathLike, available: Mapping[str, str], scan: str) -> None:
    """Raise ``LogFormatError`` unless ``scan`` is a ``LaserScan`` topic of the bag at ``path``.

    ``available`` is the bag's ``{topic: msgtype}``; the message names the bag, the topic, what
    is wrong with it (missing, or its type) and every topic the bag holds."""
    if available.get(scan) == SCAN_TYPE:
        return
    what = "missing" if scan not in available else f"of type {available[scan]}"
    raise LogFormatError(
        f"{path}: scan topic {scan} ({SCAN_TYPE}) is {what}; topics in the bag: "
        f"{topic_listing(available)}"
    )


def rename_storage_files(folder: Path, name: str) -> None:
    """Name the storage file of a freshly written ROS 2 bag ``folder`` ``<name>_0.<ext>``.

    rosbags names it after the (temporary) folder; ``ros2 bag record`` names it after the bag, so
    do that and point ``metadata.yaml`` at it (a ``.db3.zstd`` keeps both suffixes)."""
    meta = folder / "metadata.yaml"
    text = meta.read_text()
    for f in sorted(folder.iterdir()):
        if f.name == "metadata.yaml" or not f.name.startswith(folder.name):
            continue
        new = f"{name}_0{f.name[len(folder.name) :]}"
        f.rename(folder / new)
        text = text.replace(f.name, new)
    meta.write_text(text)
