"""Record a ``ScanLog`` as a ROS 1 or ROS 2 bag that real ROS tools can replay.

What the bag holds, and how precisely ``read_bag`` gives it back: ``slam_ann.io.rosbag``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.errors import DataError, ShapeError
from slam_ann.geometry import relative
from slam_ann.io.atomic import atomic_path
from slam_ann.io.bag_common import (
    CUSTOM_DATA_PREFIX,
    FORMATS,
    NS,
    ODOM_TYPE,
    ROS2_BAG_VERSION,
    SCAN_TYPE,
    STORAGES,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    BagTopics,
    rename_storage_files,
    stamp_to_ns,
    typestore_for,
    yaw_to_quaternion,
)
from slam_ann.io.log import LaserInfo, ScanLog

# Beam angles that differ from an even spacing by more than this cannot be a LaserScan.
ANGLE_SPACING_TOL = 1e-9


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
            rename_storage_files(tmp, path.name)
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
