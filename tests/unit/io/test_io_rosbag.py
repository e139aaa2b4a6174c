"""Bag round trips (ROS 2 and ROS 1), a Turtlebot3-style bag, and every bad-input error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slam_ann.errors import DataError, LogFormatError
from slam_ann.geometry import interpolate_poses, wrap_angle
from slam_ann.io import rosbag_write
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import (
    TF_MSG_MD5,
    TF_TYPE,
    BagTopics,
    OdomStream,
    bag_topics,
    iter_messages,
    ns_to_stamp,
    quaternion_to_yaw,
    read_bag,
    stamp_to_ns,
    typestore_for,
    write_bag,
    yaw_to_quaternion,
)

# yaw goes through a unit quaternion and atan2: a few ulp of pi
YAW_TOL = 1e-12
LDS_RATE_HZ = 5.0
LDS_BEAMS = 360
LDS_MOUNT = (-0.032, 0.0, 0.0)


def synthetic_log(
    T: int = 40,
    B: int = LDS_BEAMS,
    t0: float = 1_700_000_000.123456,
    seed: int = 0,
    intensities: bool = True,
) -> ScanLog:
    """A spinning-laser log with random ranges (10 % exactly 0.0), odometry and ground truth."""
    rng = np.random.default_rng(seed)
    stamps = t0 + np.arange(T) / LDS_RATE_HZ + rng.uniform(0, 1e-3, T)
    ranges = rng.uniform(0.12, 3.5, (T, B)).astype(np.float32)
    ranges[rng.random((T, B)) < 0.1] = 0.0
    odom = np.cumsum(rng.normal(0.0, 0.1, (T, 3)), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2] * 10)  # visit the whole circle, incl. near +-pi
    gt = odom + rng.normal(0.0, 0.02, (T, 3))
    gt[:, 2] = wrap_angle(gt[:, 2])
    laser = LaserInfo(
        range_min=0.12,
        range_max=3.5,
        time_increment=1.0 / (LDS_RATE_HZ * B),
        scan_time=1.0 / LDS_RATE_HZ,
        mount=LDS_MOUNT,
        frame_id="base_scan",
        profile="lds01",
    )
    inten = rng.uniform(0, 4000, (T, B)).astype(np.float32) if intensities else None
    return ScanLog(
        stamps,
        ranges,
        np.deg2rad(np.arange(B, dtype=np.float64)),
        odom,
        laser,
        gt_poses=gt,
        intensities=inten,
        source="synthetic",
        meta={"seed": seed},
    )


def bag_path(tmp_path: Path, fmt: str, name: str = "run") -> Path:
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def assert_yaw_close(a: np.ndarray, b: np.ndarray, tol: float = YAW_TOL) -> None:
    assert np.max(np.abs(wrap_angle(a - b))) < tol


@pytest.mark.parametrize(("fmt", "storage"), [("ros2", "sqlite3"), ("ros2", "mcap"), ("ros1", "")])
def test_round_trip_identical(tmp_path, fmt, storage):
    log = synthetic_log()
    path = write_bag(bag_path(tmp_path, fmt), log, fmt, storage=storage or "sqlite3")
    back = read_bag(path)
    assert back.num_scans == log.num_scans and back.num_beams == log.num_beams
    # ranges and intensities bit for bit (float32 in the message)
    assert np.array_equal(back.ranges.view(np.uint32), log.ranges.view(np.uint32))
    assert np.array_equal(back.intensities.view(np.uint32), log.intensities.view(np.uint32))
    # epoch-scale stamps survive integer nanoseconds exactly
    assert np.array_equal(back.stamps, log.stamps)
    # positions are float64 in Odometry: exact; yaw through a quaternion
    np.testing.assert_array_equal(back.odom[:, :2], log.odom[:, :2])
    np.testing.assert_array_equal(back.gt_poses[:, :2], log.gt_poses[:, :2])
    assert_yaw_close(back.odom[:, 2], log.odom[:, 2])
    assert_yaw_close(back.gt_poses[:, 2], log.gt_poses[:, 2])
    # LaserScan float32 angle fields: 360 steps of a float32 increment
    assert np.max(np.abs(back.angles - log.angles)) < 1e-6
    assert back.laser.range_min == 0.12 and back.laser.range_max == 3.5
    assert back.laser.scan_time == 0.2
    assert back.laser.time_increment == pytest.approx(log.laser.time_increment, rel=1e-7)
    assert back.laser.frame_id == "base_scan"
    np.testing.assert_allclose(back.laser.mount, LDS_MOUNT, atol=1e-15)
    assert back.laser.profile == ("lds01" if fmt == "ros2" else "unknown")
    assert back.meta["scans_dropped_outside_odom"] == 0
    assert back.meta["mount_source"].startswith("/tf_static")


def test_round_trip_small_stamps_to_half_ns(tmp_path):
    log = synthetic_log(t0=0.0)
    back = read_bag(write_bag(tmp_path / "b", log))
    assert np.max(np.abs(back.stamps - log.stamps)) <= 0.5e-9


def test_round_trip_without_gt_and_intensities(tmp_path):
    log = synthetic_log(intensities=False)
    log = ScanLog(log.stamps, log.ranges, log.angles, log.odom, log.laser, source="x")
    back = read_bag(write_bag(tmp_path / "b", log), BagTopics(ground_truth="/ground_truth"))
    assert back.gt_poses is None and back.intensities is None
    assert back.meta["ground_truth_topic"] is None


def test_bag_contents_for_ros_tools(tmp_path):
    log = synthetic_log(T=5)
    path = write_bag(tmp_path / "b", log)
    assert sorted(p.name for p in path.iterdir()) == ["b_0.db3", "metadata.yaml"]
    assert not [p for p in tmp_path.iterdir() if p.name != "b"]  # no temporary left
    assert bag_topics(path) == {
        "/scan": "sensor_msgs/msg/LaserScan",
        "/odom": "nav_msgs/msg/Odometry",
        "/tf": TF_TYPE,
        "/tf_static": TF_TYPE,
        "/ground_truth": "nav_msgs/msg/Odometry",
    }
    msgs = list(iter_messages(path))
    stamps = [m.timestamp_ns for m in msgs]
    assert stamps == sorted(stamps)
    for m in msgs:
        hdr = m.msg.transforms[0].header if m.msgtype == TF_TYPE else m.msg.header
        assert m.timestamp_ns == hdr.stamp.sec * 10**9 + hdr.stamp.nanosec  # receive = header
    by = {(m.topic, i): m.msg for i, m in enumerate(msgs)}
    odom = next(v for (t, _), v in by.items() if t == "/odom")
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_footprint")
    gt = next(v for (t, _), v in by.items() if t == "/ground_truth")
    assert gt.header.frame_id == "map"
    static = next(v for (t, _), v in by.items() if t == "/tf_static").transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == ("base_footprint", "base_scan")
    scan = next(v for (t, _), v in by.items() if t == "/scan")
    assert scan.angle_min == 0.0
    assert scan.angle_increment == pytest.approx(math.pi / 180, rel=1e-7)
    assert typestore_for("ros1").generate_msgdef(TF_TYPE)[1] == TF_MSG_MD5


def test_odom_stream_interpolated_at_scan_stamps(tmp_path):
    log = synthetic_log(T=20)
    # a unicycle arc at v = 0.3 m/s, w = 0.1 rad/s, sampled at 50 Hz across the scans
    v, w, dt = 0.3, 0.1, 0.02
    ts = np.arange(log.stamps[0] - 0.5, log.stamps[-1] + 0.5, dt)
    tau = ts - ts[0]
    poses = np.stack([v / w * np.sin(w * tau), v / w * (1 - np.cos(w * tau)), w * tau], axis=1)
    stream = OdomStream.from_poses(ts, poses)
    back = read_bag(write_bag(tmp_path / "b", log, odom_stream=stream))
    expect = interpolate_poses(ts, poses, log.stamps)
    np.testing.assert_allclose(back.odom, expect, atol=1e-9)
    # finite-difference twist of an arc: the chord over dt, in the body frame
    chord = [v / w * math.sin(w * dt) / dt, v / w * (1 - math.cos(w * dt)) / dt, w]
    np.testing.assert_allclose(stream.twists, np.tile(chord, (len(ts), 1)), rtol=1e-6, atol=1e-9)


def test_time_offset_reads_odometry_later_and_drops_outside(tmp_path):
    log = synthetic_log(T=20)
    path = write_bag(tmp_path / "b", log)
    offset = 0.05
    back = read_bag(path, time_offset=offset)
    # the last scan's shifted stamp lies past the last odometry message: dropped
    assert back.num_scans == log.num_scans - 1
    assert back.meta["scans_dropped_outside_odom"] == 1
    rel = log.stamps - log.stamps[0]  # relative seconds keep the query precise
    expect = interpolate_poses(rel, log.odom, rel[:-1] + offset)
    # the reader shifts integer-ns stamps: each is within 0.5 ns of its float, so the poses agree
    # to (fastest rate) x 1 ns
    step = np.diff(log.odom, axis=0)
    step[:, 2] = wrap_angle(step[:, 2])
    rate = np.max(np.abs(step) / np.diff(log.stamps)[:, None], axis=0)
    tol = rate * 1e-9 + 1e-12
    assert np.all(np.abs(back.odom[:, :2] - expect[:, :2]) <= tol[:2])
    assert_yaw_close(back.odom[:, 2], expect[:, 2], tol[2])


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    log = synthetic_log(T=10)
    real = rosbag_write._serialize
    calls = {"n": 0}

    def failing(*args):
        calls["n"] += 1
        if calls["n"] == 15:
            raise RuntimeError("disk full")
        return real(*args)

    monkeypatch.setattr(rosbag_write, "_serialize", failing)
    for fmt in ("ros2", "ros1"):
        calls["n"] = 0
        with pytest.raises(RuntimeError):
            write_bag(bag_path(tmp_path, fmt), log, fmt)
    assert list(tmp_path.iterdir()) == []


def test_uneven_angles_refused(tmp_path):
    log = synthetic_log(T=3, B=10)
    angles = log.angles.copy()
    angles[5] += 1e-3
    bad = ScanLog(log.stamps, log.ranges, angles, log.odom, log.laser, source="uneven")
    with pytest.raises(DataError, match="beam 5"):
        write_bag(tmp_path / "b", bad)
    assert list(tmp_path.iterdir()) == []


# ---- bags written by hand, as a real robot or a broken driver would -----------------------


def write_raw_bag(
    path: Path,
    fmt: str,
    ranges: list[np.ndarray],
    *,
    odom: bool = True,
    odom_topic="/odom",
    frame_prefix: str = "",
    tb3_tf: bool = False,
    intensities: bool = False,
) -> Path:
    """A bag as a Turtlebot3 records it: LaserScan at 5 Hz in base_scan, Odometry at 25 Hz."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2

    store = typestore_for(fmt)
    T = store.types
    ser = store.serialize_ros1 if fmt == "ros1" else store.serialize_cdr
    t0 = 1_650_000_000 * 10**9

    def header(ns, frame):
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if fmt == "ros1":
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(x, y, z):
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quat(yaw):
        x, y, z, w = yaw_to_quaternion(yaw)
        return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def tf(ns, parent, child, x, y, z, yaw):
        return T[TF_TYPE](
            transforms=[
                T["geometry_msgs/msg/TransformStamped"](
                    header=header(ns, parent),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=vec(x, y, z), rotation=quat(yaw)
                    ),
                )
            ]
        )

    items = []
    for i, r in enumerate(ranges):
        ns = t0 + i * 200_000_000
        n = len(r)
        msg = T["sensor_msgs/msg/LaserScan"](
            header=header(ns, frame_prefix + "base_scan"),
            angle_min=0.0,
            angle_max=2 * math.pi,
            angle_increment=2 * math.pi / n,
            time_increment=0.2 / n,
            scan_time=0.2,
            range_min=0.12,
            range_max=3.5,
            ranges=np.asarray(r, np.float32),
            intensities=np.full(n if intensities else 0, 100.0, np.float32),
        )
        items.append((ns, "/scan", "sensor_msgs/msg/LaserScan", msg))
    if odom:
        for k in range(5 * len(ranges)):
            ns = t0 - 100_000_000 + k * 40_000_000
            x = 0.1 * k * 0.04
            if odom_topic == "/tf":
                items.append(
                    (
                        ns,
                        "/tf",
                        TF_TYPE,
                        tf(ns, frame_prefix + "odom", frame_prefix + "base_footprint", x, 0, 0, 0),
                    )
                )
                continue
            cov = np.zeros(36)
            msg = T["nav_msgs/msg/Odometry"](
                header=header(ns, frame_prefix + "odom"),
                child_frame_id=frame_prefix + "base_footprint",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                        orientation=quat(0.0),
                    ),
                    covariance=cov,
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=vec(0.1, 0, 0), angular=vec(0, 0, 0)),
                    covariance=cov,
                ),
            )
            items.append((ns, odom_topic, "nav_msgs/msg/Odometry", msg))
    if tb3_tf:
        # turtlebot3_burger.urdf: base_footprint -> base_link (z 0.010),
        # base_link -> base_scan (-0.032, 0, 0.172)
        mount = (
            ("base_footprint", "base_link", 0.0, 0.0, 0.010),
            ("base_link", "base_scan", -0.032, 0.0, 0.172),
        )
        for parent, child, x, y, z in mount:
            ns = t0 - 10**9
            msg = tf(ns, frame_prefix + parent, frame_prefix + child, x, y, z, 0.0)
            items.append((ns, "/tf_static", TF_TYPE, msg))
    items.sort(key=lambda it: it[0])
    if fmt == "ros1":
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=8)
    with writer:
        conns = {}
        for ns, topic, typ, msg in items:
            if (topic, typ) not in conns:
                conns[(topic, typ)] = writer.add_connection(topic, typ, typestore=store)
            writer.write(conns[(topic, typ)], ns, ser(msg, typ))
    return path


def lds_ranges(T: int = 10, B: int = LDS_BEAMS, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.12, 3.5, B).astype(np.float32) for _ in range(T)]


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_turtlebot3_bag_loads_with_defaults(tmp_path, fmt):
    ranges = lds_ranges()
    prefix = "/" if fmt == "ros1" else ""  # ROS 1 tf frames may carry a leading slash
    path = write_raw_bag(
        bag_path(tmp_path, fmt), fmt, ranges, tb3_tf=True, intensities=True, frame_prefix=prefix
    )
    log = read_bag(path)
    assert log.num_scans == 10 and log.num_beams == LDS_BEAMS
    assert log.gt_poses is None
    assert log.intensities is not None and np.all(log.intensities == 100.0)
    assert log.laser.frame_id == "base_scan"
    np.testing.assert_allclose(log.laser.mount, LDS_MOUNT, atol=1e-12)
    assert log.meta["mount_source"] == "/tf_static base_footprint -> base_scan"
    # driver convention angle_max = 2 pi with 360 beams: angles from angle_min + b * increment
    np.testing.assert_allclose(log.angles, np.deg2rad(np.arange(LDS_BEAMS)), atol=1e-6)
    # odometry at 25 Hz, 0.1 m/s along x, interpolated at the 5 Hz scans
    np.testing.assert_allclose(log.odom[:, 0], 0.1 * (0.1 + 0.2 * np.arange(10)), atol=1e-9)
    np.testing.assert_array_equal(log.ranges, np.stack(ranges))


def test_odometry_from_tf(tmp_path):
    path = write_raw_bag(tmp_path / "b", "ros2", lds_ranges(), odom_topic="/tf")
    log = read_bag(path, BagTopics(odom="/tf"))
    np.testing.assert_allclose(log.odom[:, 0], 0.1 * (0.1 + 0.2 * np.arange(10)), atol=1e-9)
    assert log.meta["mount_source"].startswith("none")


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_missing_scan_topic(tmp_path, fmt):
    path = write_raw_bag(bag_path(tmp_path, fmt), fmt, lds_ranges())
    with pytest.raises(LogFormatError) as err:
        read_bag(path, BagTopics(scan="/base_scan"))
    msg = str(err.value)
    assert str(path) in msg and "/base_scan" in msg and "/scan (sensor_msgs/msg/LaserScan)" in msg


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_missing_odom_topic(tmp_path, fmt):
    path = write_raw_bag(bag_path(tmp_path, fmt), fmt, lds_ranges(), odom=False)
    with pytest.raises(
        LogFormatError,
        match=r"odometry topic /odom is missing; topics in the bag: "
        r"/scan \(sensor_msgs/msg/LaserScan\)",
    ) as err:
        read_bag(path)
    assert str(path) in str(err.value)
    # a calibration recording needs no odometry
    log = read_bag(path, require_odom=False)
    assert log.num_scans == 10 and not log.odom.any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_nonfinite_range_error_and_invalid_policy(tmp_path, bad):
    ranges = lds_ranges()
    ranges[3][17] = bad
    path = write_raw_bag(tmp_path / "b", "ros2", ranges)
    with pytest.raises(LogFormatError) as err:
        read_bag(path)
    msg = str(err.value)
    assert str(path) in msg and "/scan" in msg and "scan 3 beam 17" in msg
    assert repr(float(np.float32(bad))) in msg and "nonfinite=invalid" in msg
    log = read_bag(path, nonfinite="invalid")
    assert log.ranges[3, 17] == 0.0 and log.meta["nonfinite_replaced"] == 1
    np.testing.assert_array_equal(np.delete(log.ranges[3], 17), np.delete(ranges[3], 17))


def test_changing_beam_count(tmp_path):
    ranges = lds_ranges()
    ranges[6] = ranges[6][:359]
    path = write_raw_bag(tmp_path / "b", "ros2", ranges)
    with pytest.raises(LogFormatError, match="scan 6 has 359 beams, the first scan has 360") as err:
        read_bag(path)
    assert str(path) in str(err.value) and "/scan" in str(err.value)


@pytest.mark.parametrize("cut", [100, 0.5])
def test_truncated_ros2_db3(tmp_path, cut):
    path = write_bag(tmp_path / "b", synthetic_log(T=30))
    db = path / "b_0.db3"
    data = db.read_bytes()
    keep = len(data) - cut if cut >= 1 else int(len(data) * cut)
    db.write_bytes(data[:keep])
    for target in (path, db):
        with pytest.raises(LogFormatError, match="truncated") as err:
            read_bag(target)
        assert str(db) in str(err.value) or str(path) in str(err.value)


@pytest.mark.parametrize("cut", [200, 0.5])
def test_truncated_ros1_bag(tmp_path, cut):
    path = write_bag(tmp_path / "b.bag", synthetic_log(T=30), "ros1")
    data = path.read_bytes()
    keep = len(data) - cut if cut >= 1 else int(len(data) * cut)
    path.write_bytes(data[:keep])
    with pytest.raises(LogFormatError, match="truncated or corrupt") as err:
        read_bag(path)
    assert str(path) in str(err.value)


def test_truncated_mcap(tmp_path):
    path = write_bag(tmp_path / "b", synthetic_log(T=10), storage="mcap")
    f = path / "b_0.mcap"
    f.write_bytes(f.read_bytes()[:-50])
    with pytest.raises(LogFormatError, match="footer"):
        read_bag(path)


def test_missing_bag_and_folder_without_metadata(tmp_path):
    with pytest.raises(LogFormatError, match="not found"):
        read_bag(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogFormatError, match="metadata.yaml"):
        read_bag(tmp_path / "empty")


def test_quaternion_yaw_round_trip():
    yaws = np.linspace(-math.pi, math.pi, 10001)
    back = np.array([quaternion_to_yaw(*yaw_to_quaternion(y)) for y in yaws])
    assert np.max(np.abs(wrap_angle(back - yaws))) < YAW_TOL


def test_stamp_ns_conversion_exact():
    rng = np.random.default_rng(3)
    stamps = 1.7e9 + rng.uniform(0, 1e5, 1000)
    back = np.array([ns_to_stamp(stamp_to_ns(t)) for t in stamps])
    assert np.array_equal(back, stamps)
    assert stamp_to_ns(1.5) == 1_500_000_000 and ns_to_stamp(1_500_000_000) == 1.5


def test_carmen_log_replays_through_a_bag(tmp_path, data_dir):
    from slam_ann.io.carmen import read_carmen

    log = read_carmen(data_dir / "mit-csail-300.clf.gz")
    back = read_bag(write_bag(tmp_path / "csail", log))
    assert np.array_equal(back.ranges, log.ranges) and np.array_equal(back.stamps, log.stamps)
    np.testing.assert_array_equal(back.odom[:, :2], log.odom[:, :2])
    assert_yaw_close(back.odom[:, 2], log.odom[:, 2])
    assert back.laser.frame_id == "laser" and back.laser.range_max == 80.0
    assert back.laser.profile == "sick_lms"


def _edit_messages(bag: Path, topic: str, edit) -> None:
    """Rewrite every ``topic`` message of the sqlite3 bag folder ``bag`` as ``edit(msg)``."""
    import sqlite3

    store = typestore_for("ros2")
    (db,) = bag.glob("*.db3")
    con = sqlite3.connect(db)
    (topic_id, msgtype) = con.execute(
        "SELECT id, type FROM topics WHERE name = ?", (topic,)
    ).fetchone()
    rows = con.execute("SELECT id, data FROM messages WHERE topic_id = ?", (topic_id,)).fetchall()
    for row, data in rows:
        msg = edit(store.deserialize_cdr(data, msgtype))
        con.execute(
            "UPDATE messages SET data = ? WHERE id = ?", (store.serialize_cdr(msg, msgtype), row)
        )
    con.commit()
    con.close()


@pytest.mark.parametrize("name", ["angle_min", "angle_increment", "range_min", "time_increment"])
def test_nonfinite_scan_geometry_is_refused(tmp_path, name):
    # A NaN angle_min made every angle NaN (and the lag estimator raised a ValueError).
    import dataclasses

    path = write_bag(tmp_path / "geom", synthetic_log(T=8))
    _edit_messages(path, "/scan", lambda m: dataclasses.replace(m, **{name: math.nan}))
    with pytest.raises(LogFormatError, match=f"topic /scan: scan 0 has {name} nan") as err:
        read_bag(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_scan_band_must_be_ordered(tmp_path):
    import dataclasses

    path = write_bag(tmp_path / "band", synthetic_log(T=8))
    _edit_messages(path, "/scan", lambda m: dataclasses.replace(m, range_max=-1.0))
    with pytest.raises(LogFormatError, match="range_min 0.12 and range_max -1.0; need 0 <="):
        read_bag(path)


def test_nonfinite_tf_static_mount_is_refused(tmp_path):
    path = write_bag(tmp_path / "tf", synthetic_log(T=8))

    def edit(msg):
        msg.transforms[0].transform.rotation.w = math.nan
        return msg

    _edit_messages(path, "/tf_static", edit)
    with pytest.raises(LogFormatError, match="/tf_static: the transform .* is not finite") as err:
        read_bag(path)
    assert str(path) in str(err.value)


def test_recorded_laser_entry_that_is_no_object_is_ignored(tmp_path):
    # custom_data slam_ann.laser is optional: '-1' parsed as JSON was an int, and .get escaped.
    path = write_bag(tmp_path / "custom", synthetic_log(T=8))
    meta = path / "metadata.yaml"
    text = meta.read_text()
    start = text.index("slam_ann.laser:")
    end = text.index("slam_ann.meta:")
    meta.write_text(text[:start] + "slam_ann.laser: '-1'\n    " + text[end:])
    assert read_bag(path).laser.profile == "unknown"


def test_message_type_with_a_line_break_is_one_line_error(tmp_path):
    # A damaged metadata.yaml gave a type holding a newline, quoted in a 3-line message.
    path = write_bag(tmp_path / "idx", synthetic_log(T=8))
    meta = path / "metadata.yaml"
    meta.write_text(meta.read_text().replace("type: nav_msgs/msg/Odometry", 'type: "nav_msgs\\nx"'))
    with pytest.raises(LogFormatError, match="names topic '/odom' with message type") as err:
        read_bag(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_nonfinite_intensity_error_and_invalid_policy(tmp_path):
    # NaN intensities were accepted; a corrector reading them gives NaN ranges
    import dataclasses

    path = write_bag(tmp_path / "inten", synthetic_log(T=8))

    def edit(msg):
        inten = np.array(msg.intensities)
        inten[5] = np.nan
        return dataclasses.replace(msg, intensities=inten)

    _edit_messages(path, "/scan", edit)
    with pytest.raises(LogFormatError, match=r"/scan: scan 0 beam 5 has intensity nan; .*invalid"):
        read_bag(path)
    log = read_bag(path, nonfinite="invalid")
    assert log.intensities[:, 5].tolist() == [0.0] * 8 and np.isfinite(log.intensities).all()
