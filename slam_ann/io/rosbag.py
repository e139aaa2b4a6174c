"""ROS 1 and ROS 2 bags: write a ``ScanLog`` that real ROS tools can replay, and read one back.

Both directions go through ``rosbags`` (pure Python; no ROS installation needed). What a bag holds:

* ``sensor_msgs/msg/LaserScan`` on ``topics.scan``: ``header.stamp`` is the time of the first
  beam, ``ranges`` float32 with 0.0 for an invalid reading (the LDS-01 driver's convention),
  ``angle_min + b * angle_increment`` the direction of beam ``b`` in ``header.frame_id``;
* ``nav_msgs/msg/Odometry`` on ``topics.odom`` (``odom_frame`` -> ``base_frame``);
* the ground-truth pose on ``topics.ground_truth`` as ``nav_msgs/msg/Odometry`` in
  ``world_frame`` (``geometry_msgs/msg/PoseStamped`` is read too);
* ``/tf`` (``odom_frame`` -> ``base_frame`` at odometry rate) and ``/tf_static``
  (``base_frame`` -> laser frame), so gmapping or slam_toolbox can replay the bag as recorded.

Precision of a round trip (``write_bag`` then ``read_bag``): ranges and intensities are float32 in
the message and come back bit for bit; odometry and ground-truth positions are float64 and come
back exactly (up to interpolation at the very last stamp, ~1 ulp); yaw goes through a unit
quaternion and comes back to ~1e-15 rad (we test 1e-12), wrapped to [-pi, pi). Stamps are stored
in integer nanoseconds: epoch-scale stamps (~1e9 s, whose float64 spacing is ~240 ns) come back
bit for bit, small stamps to within 0.5 ns. ``angle_min``, ``angle_increment``, ``range_min``,
``range_max``, ``time_increment`` and ``scan_time`` are float32 fields of LaserScan: beam angles
come back to ~1e-7 rad (float32 rounding accumulated over the scan), the scalars as the shortest
decimal of their float32 value (0.12 stays 0.12).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from slam_ann.errors import (
    DataError,
    LogFormatError,
    MissingDependencyError,
    ShapeError,
    SlamAnnError,
)
from slam_ann.geometry import compose, interpolate_poses, relative, wrap_angle
from slam_ann.io.atomic import atomic_path
from slam_ann.io.lag import LagOptions, resolve_time_offset
from slam_ann.io.log import LaserInfo, ScanLog

log = logging.getLogger(__name__)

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
# Beam angles that differ from an even spacing by more than this cannot be a LaserScan.
ANGLE_SPACING_TOL = 1e-9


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


@dataclass(frozen=True, eq=False)
class OdomStream:
    """Odometry at its own rate: ``stamps (M,)`` float64 s (increasing), ``poses (M, 3)``
    ``(x, y, yaw)`` in the odom frame, ``twists (M, 3)`` ``[vx, vy, wz]`` in the base frame (m/s,
    rad/s)."""

    stamps: np.ndarray
    poses: np.ndarray
    twists: np.ndarray

    def __post_init__(self) -> None:
        s = np.asarray(self.stamps, dtype=np.float64)
        p = np.asarray(self.poses, dtype=np.float64)
        v = np.asarray(self.twists, dtype=np.float64)
        if s.ndim != 1 or p.shape != (len(s), 3) or v.shape != (len(s), 3):
            raise ShapeError(
                f"odometry stream needs stamps (M,), poses (M, 3), twists (M, 3); got "
                f"{s.shape}, {p.shape}, {v.shape}"
            )
        if len(s) == 0:
            raise DataError("odometry stream is empty")
        if len(s) > 1 and not np.all(np.diff(s) > 0):
            i = int(np.argmax(np.diff(s) <= 0)) + 1
            raise DataError(
                f"odometry stream stamps must increase; sample {i} at {s[i]:.9f} s follows "
                f"{s[i - 1]:.9f} s"
            )
        for name, a in (("stamps", s), ("poses", p), ("twists", v)):
            if not np.all(np.isfinite(a)):
                raise DataError(f"odometry stream {name} hold non-finite values")
        object.__setattr__(self, "stamps", s)
        object.__setattr__(self, "poses", p)
        object.__setattr__(self, "twists", v)

    @classmethod
    def from_poses(cls, stamps: np.ndarray, poses: np.ndarray) -> OdomStream:
        """A stream whose twists are finite differences of ``poses (M, 3)`` in the base frame.

        Twist ``i`` is the body-frame velocity from pose ``i`` to ``i+1`` (the last repeats the one
        before; a single pose has zero twist).
        """
        stamps = np.asarray(stamps, dtype=np.float64)
        poses = np.asarray(poses, dtype=np.float64)
        twists = np.zeros((len(stamps), 3))
        if len(stamps) > 1:
            dt = np.diff(stamps)
            step = relative(poses[:-1], poses[1:])
            twists[:-1] = step / np.where(dt > 0, dt, np.inf)[:, None]
            twists[-1] = twists[-2]
        return cls(stamps, poses, twists)


class BagMessage(NamedTuple):
    """One deserialised message: ``timestamp_ns`` is the bag's receive time."""

    topic: str
    msgtype: str
    timestamp_ns: int
    msg: Any


# --------------------------------------------------------------------------------------------
# Shared helpers (also used by the bag-to-bag corrector)


def _rosbags():
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            'reading and writing bags needs rosbags: pip install "rosbags>=0.10"'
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
    _rosbags()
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
    """Seconds (float64) to integer nanoseconds, exact for epoch-scale stamps (see module doc)."""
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


def _stamp_of(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * NS + int(st.nanosec)


def _decode_f32(v: float) -> float:
    # The shortest decimal that round-trips the float32 field: 0.12 written comes back as 0.12,
    # not 0.11999999731779099.
    return float(str(np.float32(v)))


@contextlib.contextmanager
def open_reader(path: str | os.PathLike) -> Iterator[Any]:
    """An open ``rosbags.highlevel.AnyReader`` on a ROS 1 ``.bag`` or a ROS 2 bag (folder with
    ``metadata.yaml``, or a bare ``.db3`` / ``.mcap``). Any failure inside the block other than
    a ``SlamAnnError`` (a truncated or corrupt file surfaces while iterating, too) is re-raised as
    ``LogFormatError`` naming the path, the original chained."""
    _rosbags()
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


# --------------------------------------------------------------------------------------------
# Writing


class _MsgFactory:
    """Builds ROS messages of one typestore (ROS 1 headers carry ``seq``, ROS 2 ones do not)."""

    def __init__(self, store: Any, fmt: str) -> None:
        self.t = store.types
        self.fmt = fmt
        self.seq: dict[str, int] = {}

    def header(self, stamp_ns: int, frame_id: str, key: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=stamp_ns // NS, nanosec=stamp_ns % NS)
        hdr = self.t["std_msgs/msg/Header"]
        if self.fmt == "ros1":
            seq = self.seq.get(key, 0)
            self.seq[key] = seq + 1
            return hdr(seq=seq, stamp=stamp, frame_id=frame_id)
        return hdr(stamp=stamp, frame_id=frame_id)

    def pose(self, p: np.ndarray) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(float(p[2]))
        return self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0),
            orientation=self.t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def vector(self, x: float, y: float, z: float) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def odometry(
        self, stamp_ns: int, frame: str, child: str, p: np.ndarray, v: np.ndarray, key: str
    ):
        cov = np.zeros(36, dtype=np.float64)
        return self.t[ODOM_TYPE](
            header=self.header(stamp_ns, frame, key),
            child_frame_id=child,
            pose=self.t["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p), covariance=cov),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.t["geometry_msgs/msg/Twist"](
                    linear=self.vector(v[0], v[1], 0.0), angular=self.vector(0.0, 0.0, v[2])
                ),
                covariance=cov.copy(),
            ),
        )

    def tf(self, stamp_ns: int, frame: str, child: str, p: np.ndarray, key: str) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(float(p[2]))
        tr = self.t["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, frame, key),
            child_frame_id=child,
            transform=self.t["geometry_msgs/msg/Transform"](
                translation=self.vector(p[0], p[1], 0.0),
                rotation=self.t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
        )
        return self.t[TF_TYPE](transforms=[tr])

    def scan(self, stamp_ns: int, laser: LaserInfo, amin, amax, ainc, ranges, intens) -> Any:
        return self.t[SCAN_TYPE](
            header=self.header(stamp_ns, laser.frame_id, "scan"),
            angle_min=float(amin),
            angle_max=float(amax),
            angle_increment=float(ainc),
            time_increment=float(laser.time_increment),
            scan_time=float(laser.scan_time),
            range_min=float(laser.range_min),
            range_max=float(laser.range_max),
            ranges=ranges,
            intensities=intens,
        )


def _scan_angles(log_: ScanLog) -> tuple[float, float, float]:
    a = log_.angles
    if len(a) == 1:
        return float(a[0]), float(a[0]), 0.0
    inc = (a[-1] - a[0]) / (len(a) - 1)
    err = np.abs(a - (a[0] + inc * np.arange(len(a))))
    if err.max() > ANGLE_SPACING_TOL:
        b = int(np.argmax(err))
        raise DataError(
            f"{log_.source}: beam angles are not evenly spaced (beam {b} is {err[b]:.3g} rad off "
            f"angle_min + b * {inc:.9g}); a LaserScan needs angle_min + b * angle_increment"
        )
    return float(a[0]), float(a[-1]), float(inc)


def _serialize(store: Any, fmt: str, msg: Any, msgtype: str) -> bytes:
    if fmt == "ros1":
        return bytes(store.serialize_ros1(msg, msgtype))
    return bytes(store.serialize_cdr(msg, msgtype))


def _latched_qos() -> list[Any]:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)  # 0 = unspecified: the rmw default (infinite)
    # /tf_static must be offered transient-local: tf listeners subscribe that way, and a volatile
    # publisher cannot serve a transient-local subscriber.
    return [
        Qos(
            QosHistory.KEEP_LAST,
            1,
            QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL,
            zero,
            zero,
            QosLiveliness.AUTOMATIC,
            zero,
            False,
        )
    ]


def write_bag(
    path: str | os.PathLike,
    log: ScanLog,
    fmt: str = "ros2",
    topics: BagTopics | None = None,
    odom_stream: OdomStream | None = None,
    storage: str = "sqlite3",
    distro: str | None = None,
) -> Path:
    """Record ``log`` as a bag real ROS tools can replay; returns ``path``.

    ``fmt="ros2"`` writes a bag folder at ``path`` (``storage`` ``"sqlite3"`` or ``"mcap"``,
    metadata version 8), ``fmt="ros1"`` a ``.bag`` file. Shapes: ``log.ranges (T, B)``,
    ``log.angles (B,)`` evenly spaced (raises ``DataError`` otherwise), ``log.odom (T, 3)``,
    ``log.gt_poses (T, 3)`` optional. Odometry messages come from ``odom_stream`` when given
    (``(M,)`` samples at their own rate), else one per scan from ``log.odom``. Every message's
    receive time equals its header stamp. The write is atomic: on any error nothing is left at
    ``path``. The laser info and ``log.meta`` go into the ROS 2 metadata ``custom_data``.
    """
    topics = topics or BagTopics()
    if fmt not in FORMATS:
        raise DataError(f"bag format must be one of {list(FORMATS)}, got {fmt!r}")
    if storage not in STORAGES:
        raise DataError(f"ROS 2 bag storage must be one of {list(STORAGES)}, got {storage!r}")
    path = Path(path)
    amin, amax, ainc = _scan_angles(log)
    store = typestore_for(fmt, distro)
    make = _MsgFactory(store, fmt)
    if odom_stream is None:
        odom_stream = OdomStream.from_poses(log.stamps, log.odom)

    laser = log.laser
    scan_ns = [stamp_to_ns(float(t)) for t in log.stamps]
    odom_ns = [stamp_to_ns(float(t)) for t in odom_stream.stamps]
    empty = np.zeros(0, dtype=np.float32)
    # (stamp_ns, topic, msgtype, message); sorted by stamp so players see time order
    items: list[tuple[int, int, str, str, Any]] = []

    def add(ns: int, topic: str, msgtype: str, msg: Any) -> None:
        items.append((ns, len(items), topic, msgtype, msg))

    for t in range(log.num_scans):
        intens = empty if log.intensities is None else np.asarray(log.intensities[t], np.float32)
        msg = make.scan(scan_ns[t], laser, amin, amax, ainc, log.ranges[t], intens)
        add(scan_ns[t], topics.scan, SCAN_TYPE, msg)
    for i, ns in enumerate(odom_ns):
        p, v = odom_stream.poses[i], odom_stream.twists[i]
        add(
            ns,
            topics.odom,
            ODOM_TYPE,
            make.odometry(ns, topics.odom_frame, topics.base_frame, p, v, "odom"),
        )
        if topics.tf:
            add(ns, TF_TOPIC, TF_TYPE, make.tf(ns, topics.odom_frame, topics.base_frame, p, "tf"))
    if topics.ground_truth and log.gt_poses is not None:
        zero = np.zeros(3)
        for t in range(log.num_scans):
            add(
                scan_ns[t],
                topics.ground_truth,
                ODOM_TYPE,
                make.odometry(
                    scan_ns[t], topics.world_frame, topics.base_frame, log.gt_poses[t], zero, "gt"
                ),
            )
    if topics.tf and laser.frame_id != topics.base_frame:  # tf2 rejects a self-transform
        first = min(scan_ns[0], odom_ns[0])
        mount = np.asarray(laser.mount, dtype=np.float64)
        add(
            first,
            TF_STATIC_TOPIC,
            TF_TYPE,
            make.tf(first, topics.base_frame, laser.frame_id, mount, "tf_static"),
        )
    items.sort(key=lambda it: (it[0], it[1]))

    custom = {
        f"{CUSTOM_DATA_PREFIX}laser": json.dumps(laser.to_dict()),
        f"{CUSTOM_DATA_PREFIX}source": str(log.source),
        f"{CUSTOM_DATA_PREFIX}meta": json.dumps(log.meta, default=str),
    }
    with atomic_path(path, suffix=".bag" if fmt == "ros1" else "") as tmp:
        if fmt == "ros1":
            _write_ros1(tmp, store, items)
        else:
            _write_ros2(tmp, store, items, storage, custom)
            _rename_storage_file(tmp, path.name)
    return path


def _write_ros1(tmp: Path, store: Any, items: list) -> None:
    from rosbags.rosbag1 import Writer

    with Writer(tmp) as writer:
        conns: dict[str, Any] = {}
        for ns, _, topic, msgtype, msg in items:
            if topic not in conns:
                latching = 1 if topic == TF_STATIC_TOPIC else None
                conns[topic] = writer.add_connection(
                    topic, msgtype, typestore=store, latching=latching
                )
            writer.write(conns[topic], ns, _serialize(store, "ros1", msg, msgtype))


def _write_ros2(tmp: Path, store: Any, items: list, storage: str, custom: dict[str, str]) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(tmp, version=ROS2_BAG_VERSION, storage_plugin=plugin) as writer:
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        conns: dict[str, Any] = {}
        for ns, _, topic, msgtype, msg in items:
            if topic not in conns:
                qos = _latched_qos() if topic == TF_STATIC_TOPIC else ()
                conns[topic] = writer.add_connection(
                    topic, msgtype, typestore=store, offered_qos_profiles=qos
                )
            writer.write(conns[topic], ns, _serialize(store, "ros2", msg, msgtype))


def _rename_storage_file(folder: Path, name: str) -> None:
    # rosbags names the storage file after the (temporary) folder; give it the final bag name as
    # ros2 bag record would (<name>_0.db3) and point metadata.yaml at it.
    meta = folder / "metadata.yaml"
    text = meta.read_text()
    for f in folder.iterdir():
        if f.name == "metadata.yaml":
            continue
        new = f"{name}_0{f.suffix}"
        f.rename(folder / new)
        text = text.replace(f.name, new)
    meta.write_text(text)


# --------------------------------------------------------------------------------------------
# Reading


def _pose_of(msg: Any, msgtype: str) -> tuple[float, float, float]:
    pose = msg.pose.pose if msgtype in (ODOM_TYPE, POSE_COV_TYPE) else msg.pose
    q = pose.orientation
    return (float(pose.position.x), float(pose.position.y), quaternion_to_yaw(q.x, q.y, q.z, q.w))


def _frame(name: str) -> str:
    return name.lstrip("/")  # ROS 1 frames may carry a leading slash


def _sorted_unique(ns: list[int], values: list) -> tuple[np.ndarray, np.ndarray, int]:
    if not ns:
        return np.zeros(0, np.int64), np.zeros((0, 3)), 0
    ns_a = np.asarray(ns, dtype=np.int64)
    order = np.argsort(ns_a, kind="stable")
    ns_a = ns_a[order]
    vals = np.asarray(values, dtype=np.float64)[order]
    keep = np.concatenate([[True], np.diff(ns_a) > 0])
    return ns_a[keep], vals[keep], int((~keep).sum())


def _mount_from_tf(static: dict[str, tuple[str, np.ndarray]], laser: str, base: str):
    pose = np.zeros(3)
    frame = laser
    for _ in range(len(static) + 1):
        if frame == base:
            return pose
        if frame not in static:
            return None
        parent, tr = static[frame]
        pose = compose(tr, pose)
        frame = parent
    return None


def read_bag(
    path: str | os.PathLike,
    topics: BagTopics | None = None,
    nonfinite: str = "error",
    time_offset: float | str = 0.0,
    profile: str | None = None,
    require_odom: bool = True,
    lag: LagOptions | None = None,
) -> ScanLog:
    """Load a ROS 1 or ROS 2 bag as a ``ScanLog``.

    Scans come from ``topics.scan`` (stamps from ``header.stamp``, sorted; exact duplicates
    dropped). Odometry (``nav_msgs/Odometry``, ``PoseStamped`` or ``PoseWithCovarianceStamped``
    on ``topics.odom``, or ``/tf`` when ``topics.odom == "/tf"``) is interpolated at each scan
    stamp; ``time_offset`` (s) is how far the odometry lags the laser: the pose of scan ``t`` is
    the odometry at ``stamps[t] + time_offset`` (positive = odometry stamps are late; ``"auto"``
    estimates it from the bag, ``slam_ann.io.lag`` tuned by ``lag``, and ``meta["time_offset"]``
    records how it was set). Scans outside
    the odometry time span (and outside the ground-truth span, when ``topics.ground_truth`` is in
    the bag) are dropped, counted in ``meta`` and logged as a warning. The mount comes from the
    ``/tf_static`` chain from the odometry child frame (else ``topics.base_frame``) to the scan
    frame, zeros otherwise (``meta["mount_source"]`` says which).

    ``nonfinite``: ``"error"`` raises on a NaN, inf or negative range; ``"invalid"`` stores them as
    0.0 (invalid), as the LDS-01 driver does. ``profile`` names the sensor profile (default: what
    ``write_bag`` recorded in the metadata, else ``"unknown"``). ``require_odom=False`` lets a
    bag without odometry load (``odom`` all zeros, every scan kept; for calibration recordings).

    Shapes: ``stamps (T,)``, ``ranges (T, B)``, ``angles (B,)``, ``odom (T, 3)``,
    ``gt_poses (T, 3)`` or None. Raises ``LogFormatError`` naming the file, topic and value.
    """
    topics = topics or BagTopics()
    if nonfinite not in NONFINITE:
        raise DataError(f"nonfinite must be one of {list(NONFINITE)}, got {nonfinite!r}")
    path = Path(path)
    odom_from_tf = topics.odom.strip("/") == "tf"
    odom_topic = TF_TOPIC if odom_from_tf else topics.odom

    scans: list[tuple[int, Any]] = []
    odom_ns: list[int] = []
    odom_p: list[tuple[float, float, float]] = []
    odom_child: set[str] = set()
    gt_ns: list[int] = []
    gt_p: list[tuple[float, float, float]] = []
    static: dict[str, tuple[str, np.ndarray]] = {}
    with open_reader(path) as reader:
        available = {c.topic: c.msgtype for c in reader.connections}
        listing = ", ".join(f"{k} ({v})" for k, v in sorted(available.items())) or "none"
        if available.get(topics.scan) != SCAN_TYPE:
            what = (
                "missing" if topics.scan not in available else f"of type {available[topics.scan]}"
            )
            raise LogFormatError(
                f"{path}: scan topic {topics.scan} ({SCAN_TYPE}) is {what}; topics in the bag: "
                f"{listing}"
            )
        allowed = (TF_TYPE,) if odom_from_tf else POSE_TYPES
        if not require_odom and available.get(odom_topic) not in allowed:
            odom_topic = None
        elif available.get(odom_topic) not in allowed:
            what = "missing" if odom_topic not in available else f"of type {available[odom_topic]}"
            raise LogFormatError(
                f"{path}: odometry topic {odom_topic} is {what}; topics in the bag: {listing} "
                "(set the odometry topic, or '/tf' to read the odom -> base transform)"
            )
        gt_topic = topics.ground_truth if topics.ground_truth in available else None
        if gt_topic is not None and available[gt_topic] not in POSE_TYPES:
            raise LogFormatError(
                f"{path}: ground-truth topic {gt_topic} has type {available[gt_topic]}; "
                f"expected one of {list(POSE_TYPES)}"
            )
        wanted = {topics.scan, odom_topic, gt_topic, TF_STATIC_TOPIC if topics.tf else None}
        conns = [c for c in reader.connections if c.topic in wanted]
        custom = _custom_data(reader)
        odom_frame, base_frame = _frame(topics.odom_frame), _frame(topics.base_frame)
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages(connections=conns):
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == topics.scan:
                scans.append((_stamp_of(msg), msg))
            elif conn.topic == TF_STATIC_TOPIC and conn.msgtype == TF_TYPE:
                for tr in msg.transforms:
                    q, tt = tr.transform.rotation, tr.transform.translation
                    pose = np.array([tt.x, tt.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
                    static[_frame(tr.child_frame_id)] = (_frame(tr.header.frame_id), pose)
            elif conn.topic == odom_topic and odom_from_tf:
                for tr in msg.transforms:
                    if (_frame(tr.header.frame_id), _frame(tr.child_frame_id)) == (
                        odom_frame,
                        base_frame,
                    ):
                        q, tt = tr.transform.rotation, tr.transform.translation
                        odom_ns.append(_stamp_of(tr))
                        odom_p.append((tt.x, tt.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)))
                        odom_child.add(base_frame)
            elif conn.topic == odom_topic:
                odom_ns.append(_stamp_of(msg))
                odom_p.append(_pose_of(msg, conn.msgtype))
                if conn.msgtype == ODOM_TYPE and msg.child_frame_id:
                    odom_child.add(_frame(msg.child_frame_id))
            elif conn.topic == gt_topic:
                gt_ns.append(_stamp_of(msg))
                gt_p.append(_pose_of(msg, conn.msgtype))
        meta_fmt = bag_format(path)
        declared: dict[str, int] = {}
        for c in conns:
            declared[c.topic] = declared.get(c.topic, 0) + int(c.msgcount or 0)
        for topic, n in declared.items():
            if counts.get(topic, 0) < n:
                raise LogFormatError(
                    f"{path}: topic {topic}: read {counts.get(topic, 0)} of the {n} messages the "
                    "bag's index declares; the bag is truncated"
                )

    if not scans:
        raise LogFormatError(f"{path}: scan topic {topics.scan} holds no messages")
    if not odom_ns and not require_odom:
        # no odometry: one zero pose per scan, spanning all of them
        odom_ns = [ns for ns, _ in scans]
        odom_p = [(0.0, 0.0, 0.0)] * len(odom_ns)
        topics = dataclasses.replace(topics, odom="(none)")
        time_offset = 0.0
    elif not odom_ns:
        raise LogFormatError(
            f"{path}: odometry topic {odom_topic} holds no "
            + (f"{odom_frame} -> {base_frame} transforms" if odom_from_tf else "messages")
        )
    return _build_log(
        path,
        topics,
        scans,
        (odom_ns, odom_p, odom_child),
        (gt_topic, gt_ns, gt_p),
        static,
        nonfinite,
        time_offset,
        profile,
        custom,
        meta_fmt,
        lag,
    )


def _custom_data(reader: Any) -> dict[str, str]:
    # rosbags keeps ROS 2 metadata custom_data on the storage's metadata; ROS 1 has none.
    out: dict[str, str] = {}
    for r in getattr(reader, "readers", []):
        custom = getattr(getattr(getattr(r, "storage", None), "metadata", None), "custom", None)
        if custom:
            out.update(custom)
    return out


def _build_log(
    path, topics, scans, odom, gt, static, nonfinite, time_offset, profile, custom, fmt, lag=None
) -> ScanLog:
    odom_ns_l, odom_p_l, odom_child = odom
    gt_topic, gt_ns_l, gt_p_l = gt
    first = scans[0][1]
    B = len(first.ranges)
    for i, (_, msg) in enumerate(scans):
        if len(msg.ranges) != B:
            raise LogFormatError(
                f"{path}: topic {topics.scan}: scan {i} has {len(msg.ranges)} beams, the first "
                f"scan has {B}; the beam count must not change"
            )
    ranges = np.stack([np.asarray(m.ranges, dtype=np.float32) for _, m in scans])
    n_int = {len(m.intensities) for _, m in scans}
    intensities = None
    if n_int == {B} and B > 0:
        intensities = np.stack([np.asarray(m.intensities, dtype=np.float32) for _, m in scans])
    bad = ~np.isfinite(ranges) | (ranges < 0)
    n_bad = int(bad.sum())
    if n_bad and nonfinite == "error":
        t, b = (int(v) for v in np.argwhere(bad)[0])
        raise LogFormatError(
            f"{path}: topic {topics.scan}: scan {t} beam {b} has range {float(ranges[t, b])!r} "
            f"({n_bad} such readings in all); ranges must be finite and >= 0. Pass "
            "nonfinite=invalid to store NaN/inf/negative readings as 0.0 (invalid), as the "
            "LDS-01 driver does"
        )
    ranges[bad] = 0.0

    scan_ns = np.asarray([ns for ns, _ in scans], dtype=np.int64)
    order = np.argsort(scan_ns, kind="stable")
    scan_ns, ranges = scan_ns[order], ranges[order]
    if intensities is not None:
        intensities = intensities[order]
    keep = np.concatenate([[True], np.diff(scan_ns) > 0])
    n_dup = int((~keep).sum())

    o_ns, o_p, o_dup = _sorted_unique(odom_ns_l, odom_p_l)
    # seconds relative to the first odometry stamp keep full precision
    base = o_ns[0]
    band = (ranges > 0) & (ranges >= _decode_f32(first.range_min))
    band &= ranges <= _decode_f32(first.range_max)
    time_offset, offset_meta = resolve_time_offset(
        time_offset,
        (scan_ns[keep] - base) / NS,
        ranges[keep],
        band[keep],
        _decode_f32(first.angle_min) + _decode_f32(first.angle_increment) * np.arange(B),
        (o_ns - base) / NS,
        o_p[:, 2],
        beam_times=_decode_f32(first.time_increment) * np.arange(B),
        options=lag,
        source=f"{path} ({topics.scan}, {topics.odom})",
    )
    offset_ns = int(round(time_offset * NS))
    query_ns = scan_ns + offset_ns
    inside = (query_ns >= o_ns[0]) & (query_ns <= o_ns[-1])
    n_out_odom = int((keep & ~inside).sum())
    keep &= inside
    g_ns = g_p = None
    n_out_gt = 0
    if gt_topic is not None and gt_ns_l:
        g_ns, g_p, _ = _sorted_unique(gt_ns_l, gt_p_l)
        inside_gt = (scan_ns >= g_ns[0]) & (scan_ns <= g_ns[-1])
        n_out_gt = int((keep & ~inside_gt).sum())
        keep &= inside_gt
    if n_dup:
        log.warning("%s: dropped %d scan(s) with a duplicate stamp on %s", path, n_dup, topics.scan)
    if n_out_odom or n_out_gt:
        log.warning(
            "%s: dropped %d scan(s) outside the odometry time span and %d outside the "
            "ground-truth span",
            path,
            n_out_odom,
            n_out_gt,
        )
    if not keep.any():
        raise LogFormatError(
            f"{path}: no scan on {topics.scan} lies inside the odometry time span of "
            f"{topics.odom} ({ns_to_stamp(o_ns[0]):.3f} .. {ns_to_stamp(o_ns[-1]):.3f} s, "
            f"time_offset {time_offset} s); scans span {ns_to_stamp(scan_ns[0]):.3f} .. "
            f"{ns_to_stamp(scan_ns[-1]):.3f} s"
        )
    scan_ns, ranges, query_ns = scan_ns[keep], ranges[keep], query_ns[keep]
    if intensities is not None:
        intensities = intensities[keep]
    odom_poses = interpolate_poses((o_ns - base) / NS, o_p, (query_ns - base) / NS)
    gt_poses = None
    if g_ns is not None:
        gt_poses = interpolate_poses((g_ns - base) / NS, g_p, (scan_ns - base) / NS)

    frame_id = _frame(first.header.frame_id)
    mount_base = next(iter(odom_child)) if len(odom_child) == 1 else _frame(topics.base_frame)
    mount = _mount_from_tf(static, frame_id, mount_base) if static else None
    if mount is None and mount_base != _frame(topics.base_frame) and static:
        mount_base = _frame(topics.base_frame)
        mount = _mount_from_tf(static, frame_id, mount_base)
    mount_source = f"/tf_static {mount_base} -> {frame_id}"
    if mount is None:
        mount = np.zeros(3)
        mount_source = (
            f"none: no {TF_STATIC_TOPIC} chain from {mount_base} to {frame_id}; mount set to zeros"
        )
    recorded = {}
    if f"{CUSTOM_DATA_PREFIX}laser" in custom:
        with contextlib.suppress(ValueError, TypeError):
            recorded = json.loads(custom[f"{CUSTOM_DATA_PREFIX}laser"])
    laser = LaserInfo(
        range_min=_decode_f32(first.range_min),
        range_max=_decode_f32(first.range_max),
        time_increment=_decode_f32(first.time_increment),
        scan_time=_decode_f32(first.scan_time),
        mount=tuple(float(v) for v in mount),
        frame_id=frame_id,
        profile=profile or str(recorded.get("profile", "unknown")),
    )
    angles = _decode_f32(first.angle_min) + _decode_f32(first.angle_increment) * np.arange(B)
    meta = {
        "format": fmt,
        "scan_topic": topics.scan,
        "odom_topic": topics.odom,
        "ground_truth_topic": gt_topic,
        "scans_in_bag": len(scans),
        "scans_dropped_duplicate_stamp": n_dup,
        "scans_dropped_outside_odom": n_out_odom,
        "scans_dropped_outside_ground_truth": n_out_gt,
        "odom_messages": len(odom_ns_l),
        "odom_duplicate_stamps": o_dup,
        "nonfinite_policy": nonfinite,
        "nonfinite_replaced": n_bad,
        "time_offset": offset_meta,
        "mount_source": mount_source,
        "intensities": intensities is not None,
    }
    return ScanLog(
        stamps=ns_to_stamp(scan_ns),
        ranges=ranges,
        angles=angles,
        odom=odom_poses,
        laser=laser,
        gt_poses=gt_poses,
        intensities=intensities,
        source=str(path),
        meta=meta,
    )
