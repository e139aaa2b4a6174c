"""Load a ROS 1 or ROS 2 bag as a ``ScanLog`` (what a bag holds: ``slam_ann.io.rosbag``)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.errors import DataError, LogFormatError
from slam_ann.geometry import compose, interpolate_poses
from slam_ann.io.bag_common import (
    CUSTOM_DATA_PREFIX,
    NONFINITE,
    NS,
    ODOM_TYPE,
    POSE_COV_TYPE,
    POSE_TYPES,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    BagTopics,
    bag_format,
    check_scan_topic,
    ns_to_stamp,
    open_reader,
    quaternion_to_yaw,
    topic_listing,
)
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbags_compat import reader_custom_data
from slam_ann.sync.lag import LagOptions
from slam_ann.sync.offset import resolve_time_offset

log = logging.getLogger("slam_ann.io.rosbag")


def _stamp_of(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * NS + int(st.nanosec)


def _decode_f32(v: float) -> float:
    # The shortest decimal that round-trips the float32 field: 0.12 written comes back as 0.12,
    # not 0.11999999731779099.
    return float(str(np.float32(v)))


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


#: The LaserScan fields that give every scan's beam directions, band and timing.
GEOMETRY_FIELDS = (
    "angle_min", "angle_increment", "range_min", "range_max", "time_increment", "scan_time"
)  # fmt: skip


def _check_geometry(path: Path, topic: str, msg: Any) -> None:
    # The first scan's fields stand for every scan's: NaN there would make every angle or the
    # whole valid band NaN, and nothing later would notice.
    values = {name: _decode_f32(getattr(msg, name)) for name in GEOMETRY_FIELDS}
    for name, v in values.items():
        if not (math.isfinite(v) or (name == "range_max" and v == math.inf)):
            raise LogFormatError(
                f"{path}: topic {topic}: scan 0 has {name} {v!r}; it must be finite"
            )
    lo, hi = values["range_min"], values["range_max"]
    if not 0 <= lo < hi:
        raise LogFormatError(
            f"{path}: topic {topic}: scan 0 has range_min {lo!r} and range_max {hi!r}; need "
            "0 <= range_min < range_max"
        )


@dataclass(eq=False)
class _BagRecords:
    """What ``read_bag`` collected from one bag, before any conversion (stamps in integer ns).

    ``scans``: ``(header stamp, LaserScan)`` in bag order; ``odom_ns``/``odom_poses``: the
    odometry samples ``(x, y, yaw)`` and ``odom_children`` their child frames; ``gt_topic`` (None
    when absent) with ``gt_ns``/``gt_poses``; ``static``: ``/tf_static`` as ``{child: (parent,
    (x, y, yaw))}``; ``custom``: the ROS 2 ``custom_data``; ``fmt``: ``"ros1"`` or ``"ros2"``.
    """

    path: Path
    topics: BagTopics
    fmt: str
    scans: list[tuple[int, Any]] = field(default_factory=list)
    odom_ns: list[int] = field(default_factory=list)
    odom_poses: list[tuple[float, float, float]] = field(default_factory=list)
    odom_children: set[str] = field(default_factory=set)
    gt_topic: str | None = None
    gt_ns: list[int] = field(default_factory=list)
    gt_poses: list[tuple[float, float, float]] = field(default_factory=list)
    static: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    custom: dict[str, str] = field(default_factory=dict)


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
    estimates it from the bag, ``slam_ann.sync.lag`` tuned by ``lag``, and ``meta["time_offset"]``
    records how it was set). Scans outside
    the odometry time span (and outside the ground-truth span, when ``topics.ground_truth`` is in
    the bag) are dropped, counted in ``meta`` and logged as a warning. The mount comes from the
    ``/tf_static`` chain from the odometry child frame (else ``topics.base_frame``) to the scan
    frame, zeros otherwise (``meta["mount_source"]`` says which).

    ``nonfinite``: ``"error"`` raises on a NaN, inf or negative range (or a NaN or inf
    intensity); ``"invalid"`` stores them as 0.0 (invalid), as the LDS-01 driver does.
    ``profile`` names the sensor profile (default: what ``write_bag`` recorded in the metadata,
    else ``"unknown"``). ``require_odom=False`` lets a bag without odometry load (``odom`` all
    zeros, every scan kept; for calibration recordings).

    Shapes: ``stamps (T,)``, ``ranges (T, B)``, ``angles (B,)``, ``odom (T, 3)``,
    ``gt_poses (T, 3)`` or None. Raises ``LogFormatError`` naming the file, topic and value.
    """
    topics = topics or BagTopics()
    if nonfinite not in NONFINITE:
        raise DataError(f"nonfinite must be one of {list(NONFINITE)}, got {nonfinite!r}")
    rec = _collect(Path(path), topics, require_odom)
    if not rec.odom_ns:
        # no odometry: one zero pose per scan, spanning all of them
        rec.odom_ns = [ns for ns, _ in rec.scans]
        rec.odom_poses = [(0.0, 0.0, 0.0)] * len(rec.odom_ns)
        rec.topics = dataclasses.replace(topics, odom="(none)")
        time_offset = 0.0
    return _build_log(rec, nonfinite=nonfinite, time_offset=time_offset, profile=profile, lag=lag)


def _collect(path: Path, topics: BagTopics, require_odom: bool) -> _BagRecords:
    """Check the bag's topics and gather its scans, odometry, ground truth and ``/tf_static``;
    raises unless some scans (and, with ``require_odom``, some odometry) were found."""
    odom_from_tf = topics.odom.strip("/") == "tf"
    odom_topic = TF_TOPIC if odom_from_tf else topics.odom
    rec = _BagRecords(path, topics, bag_format(path))
    odom_frame, base_frame = _frame(topics.odom_frame), _frame(topics.base_frame)
    with open_reader(path) as reader:
        available = {c.topic: c.msgtype for c in reader.connections}
        check_scan_topic(path, available, topics.scan)
        allowed = (TF_TYPE,) if odom_from_tf else POSE_TYPES
        if not require_odom and available.get(odom_topic) not in allowed:
            odom_topic = None
        elif available.get(odom_topic) not in allowed:
            what = "missing" if odom_topic not in available else f"of type {available[odom_topic]}"
            raise LogFormatError(
                f"{path}: odometry topic {odom_topic} is {what}; topics in the bag: "
                f"{topic_listing(available)} "
                "(set the odometry topic, or '/tf' to read the odom -> base transform)"
            )
        gt_topic = topics.ground_truth if topics.ground_truth in available else None
        if gt_topic is not None and available[gt_topic] not in POSE_TYPES:
            raise LogFormatError(
                f"{path}: ground-truth topic {gt_topic} has type {available[gt_topic]}; "
                f"expected one of {list(POSE_TYPES)}"
            )
        rec.gt_topic = gt_topic
        wanted = {topics.scan, odom_topic, gt_topic, TF_STATIC_TOPIC if topics.tf else None}
        conns = [c for c in reader.connections if c.topic in wanted]
        rec.custom = reader_custom_data(reader)
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages(connections=conns):
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == topics.scan:
                rec.scans.append((_stamp_of(msg), msg))
            elif conn.topic == TF_STATIC_TOPIC and conn.msgtype == TF_TYPE:
                for tr in msg.transforms:
                    q, tt = tr.transform.rotation, tr.transform.translation
                    pose = np.array([tt.x, tt.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
                    rec.static[_frame(tr.child_frame_id)] = (_frame(tr.header.frame_id), pose)
            elif conn.topic == odom_topic and odom_from_tf:
                for tr in msg.transforms:
                    if (_frame(tr.header.frame_id), _frame(tr.child_frame_id)) == (
                        odom_frame,
                        base_frame,
                    ):
                        q, tt = tr.transform.rotation, tr.transform.translation
                        rec.odom_ns.append(_stamp_of(tr))
                        rec.odom_poses.append((tt.x, tt.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)))
                        rec.odom_children.add(base_frame)
            elif conn.topic == odom_topic:
                rec.odom_ns.append(_stamp_of(msg))
                rec.odom_poses.append(_pose_of(msg, conn.msgtype))
                if conn.msgtype == ODOM_TYPE and msg.child_frame_id:
                    rec.odom_children.add(_frame(msg.child_frame_id))
            elif conn.topic == gt_topic:
                rec.gt_ns.append(_stamp_of(msg))
                rec.gt_poses.append(_pose_of(msg, conn.msgtype))
        declared: dict[str, int] = {}
        for c in conns:
            declared[c.topic] = declared.get(c.topic, 0) + int(c.msgcount or 0)
        for topic, n in declared.items():
            if counts.get(topic, 0) < n:
                raise LogFormatError(
                    f"{path}: topic {topic}: read {counts.get(topic, 0)} of the {n} messages the "
                    "bag's index declares; the bag is truncated"
                )
    if not rec.scans:
        raise LogFormatError(f"{path}: scan topic {topics.scan} holds no messages")
    if not rec.odom_ns and require_odom:
        raise LogFormatError(
            f"{path}: odometry topic {odom_topic} holds no "
            + (f"{odom_frame} -> {base_frame} transforms" if odom_from_tf else "messages")
        )
    return rec


def _build_log(
    rec: _BagRecords,
    *,
    nonfinite: str,
    time_offset: float | str,
    profile: str | None,
    lag: LagOptions | None,
) -> ScanLog:
    """``rec`` as a ``ScanLog``: check the scans, sort, drop, interpolate odometry and truth."""
    path, topics, scans, custom = rec.path, rec.topics, rec.scans, rec.custom
    odom_ns_l, odom_p_l, odom_child = rec.odom_ns, rec.odom_poses, rec.odom_children
    gt_topic, gt_ns_l, gt_p_l, static = rec.gt_topic, rec.gt_ns, rec.gt_poses, rec.static
    first = scans[0][1]
    _check_geometry(path, topics.scan, first)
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
    if intensities is not None and not np.isfinite(intensities).all():
        # a NaN intensity would make a corrector that reads intensities give a NaN range
        if nonfinite == "error":
            t, b = (int(v) for v in np.argwhere(~np.isfinite(intensities))[0])
            raise LogFormatError(
                f"{path}: topic {topics.scan}: scan {t} beam {b} has intensity "
                f"{float(intensities[t, b])!r}; intensities must be finite. Pass "
                "nonfinite=invalid to store NaN/inf intensities as 0.0"
            )
        intensities[~np.isfinite(intensities)] = 0.0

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
    if mount is not None and not np.all(np.isfinite(mount)):
        raise LogFormatError(
            f"{path}: topic {TF_STATIC_TOPIC}: the transform {mount_base} -> {frame_id} is not "
            f"finite: {mount.tolist()}"
        )
    if mount is None:
        mount = np.zeros(3)
        mount_source = (
            f"none: no {TF_STATIC_TOPIC} chain from {mount_base} to {frame_id}; mount set to zeros"
        )
    recorded = {}
    if f"{CUSTOM_DATA_PREFIX}laser" in custom:
        with contextlib.suppress(ValueError, TypeError):
            recorded = json.loads(custom[f"{CUSTOM_DATA_PREFIX}laser"])
    if not isinstance(recorded, dict):
        recorded = {}  # optional, like unparsable JSON: an entry that is no object names nothing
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
        "format": rec.fmt,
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
