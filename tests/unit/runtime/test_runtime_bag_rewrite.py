"""slam_ann.io.bag_rewrite: a bag copy whose only change is the corrected scan ranges."""

import json
import tracemalloc

import numpy as np
import pytest
import torch

from slam_ann.cli.correct_bag import CorrectBagAppConfig
from slam_ann.errors import ConfigError, DataError, LogFormatError
from slam_ann.geometry import wrap_angle
from slam_ann.io.bag_rewrite import correct_bag
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import (
    CUSTOM_DATA_PREFIX,
    SCAN_TYPE,
    _custom_data,
    open_reader,
    read_bag,
    typestore_for,
    write_bag,
)
from slam_ann.runtime import OnnxRangeCorrector
from slam_ann.sensor.corrector import CorrectorInfo
from slam_ann.sensor.corrector import RangeCorrector as TorchCorrector
from slam_ann_export.onnx_export import export_corrector

B = 360
BAND = (0.12, 3.5)


def make_log(T=30, seed=0):
    """An LDS-01-like log: ranges over and beyond the band, 10 % exactly 0.0, intensities."""
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.0, 4.0, (T, B)).astype(np.float32)
    ranges[rng.random((T, B)) < 0.1] = 0.0
    odom = np.cumsum(rng.normal(0.0, 0.05, (T, 3)), axis=0)
    odom[:, 2] = wrap_angle(odom[:, 2])
    laser = LaserInfo(
        range_min=BAND[0],
        range_max=BAND[1],
        time_increment=1 / 1800,
        scan_time=0.2,
        mount=(-0.032, 0.0, 0.0),
        profile="lds01",
    )
    return ScanLog(
        stamps=1.7e9 + np.arange(T) * 0.2,
        ranges=ranges,
        angles=np.deg2rad(np.arange(B, dtype=np.float64)),
        odom=odom,
        laser=laser,
        gt_poses=odom + 0.01,
        intensities=rng.uniform(0, 4000, (T, B)).astype(np.float32),
        source="synthetic",
        meta={"seed": seed},
    )


@pytest.fixture(scope="module")
def corrector(tmp_path_factory):
    g = torch.Generator().manual_seed(0)
    info = CorrectorInfo(
        hidden=8,
        profile="lds01",
        range_min=BAND[0],
        range_max=BAND[1],
        train_mse=1e-4,
        test_mse=1e-4,
    )
    m = TorchCorrector(8, info=info)
    with torch.no_grad():
        # near the identity (neuron 0 in tanh's linear range), a few mm off: a plausible correction
        for p in m.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 1e-3)
        m.hidden.weight[0, 0], m.output.weight[0, 0] = 0.1, 10.0
        m.set_normalisation(torch.tensor([[0.2], [3.4]]), torch.tensor([0.2, 3.4]))
    path = export_corrector(m, tmp_path_factory.mktemp("m") / "m.onnx", parity_readings=1000).path
    return OnnxRangeCorrector.from_onnx(path)


def raw_messages(path):
    """[(topic, timestamp, raw bytes)] in bag order, and {topic: connection}."""
    with open_reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        msgs = [(c.topic, ts, bytes(raw)) for c, ts, raw in reader.messages()]
        custom = _custom_data(reader)
        scans = [reader.deserialize(raw, SCAN_TYPE) for t, _, raw in msgs if t == "/scan"]
    return msgs, conns, custom, scans


def bag_name(tmp_path, fmt, name):
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


@pytest.mark.parametrize("fmt, storage", [("ros2", "sqlite3"), ("ros2", "mcap"), ("ros1", None)])
def test_round_trip_changes_only_the_scan_ranges(tmp_path, corrector, fmt, storage):
    log = make_log()
    src = write_bag(
        bag_name(tmp_path, fmt, "in"), log, fmt=fmt, **({"storage": storage} if storage else {})
    )
    dst = bag_name(tmp_path, fmt, "out")
    res = correct_bag(src, dst, corrector, provenance={"model": "m.onnx"})
    assert (res.format, res.storage, res.scans) == (fmt, storage, log.num_scans)

    a, conns_a, custom_a, scans_a = raw_messages(src)
    b, conns_b, custom_b, scans_b = raw_messages(dst)
    assert res.messages == len(a) == len(b)
    assert [(t, ts) for t, ts, _ in a] == [(t, ts) for t, ts, _ in b]  # order and timestamps
    expect = corrector.correct(log.ranges)
    t = 0
    for (topic, _, raw_a), (_, _, raw_b) in zip(a, b, strict=True):
        if topic != "/scan":
            assert raw_a == raw_b  # byte for byte
            continue
        # a scan differs only inside its ranges array, which holds exactly correct()'s output
        at = raw_a.find(log.ranges[t].tobytes())
        end = at + log.ranges[t].nbytes
        assert at > 0 and len(raw_a) == len(raw_b)
        assert raw_a[:at] == raw_b[:at] and raw_a[end:] == raw_b[end:]
        assert raw_b[at:end] == expect[t].tobytes()
        t += 1
    assert t == log.num_scans
    assert np.array_equal(np.stack([s.ranges for s in scans_b]), expect)
    assert np.array_equal(np.stack([s.intensities for s in scans_b]), log.intensities)
    changed = expect.view(np.uint32) != log.ranges.view(np.uint32)
    assert res.readings_changed == int(changed.sum()) > 0.5 * changed.size
    # connection metadata: types, definitions, hashes, QoS (ROS 2) or latching/callerid (ROS 1)
    assert conns_a.keys() == conns_b.keys()
    for topic, ca in conns_a.items():
        cb = conns_b[topic]
        assert (cb.msgtype, cb.digest, cb.msgdef.data, cb.ext) == (
            ca.msgtype,
            ca.digest,
            ca.msgdef.data,
            ca.ext,
        )
    if fmt == "ros2":
        assert {k: v for k, v in custom_b.items() if k in custom_a} == custom_a
        note = json.loads(custom_b[f"{CUSTOM_DATA_PREFIX}corrected"])
        assert note == {
            "scan_topic": "/scan",
            "raw_topic": None,
            "nonfinite": "keep",
            "model": "m.onnx",
        }
        ext = "mcap" if storage == "mcap" else "db3"
        assert sorted(p.name for p in dst.iterdir()) == ["metadata.yaml", f"out_0.{ext}"]
    back = read_bag(dst)  # still a bag the normal reader takes
    assert np.array_equal(back.ranges, expect) and np.allclose(back.odom, log.odom, atol=1e-9)


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_keep_raw_keeps_the_original_scans(tmp_path, corrector, fmt):
    log = make_log(T=10)
    src = write_bag(bag_name(tmp_path, fmt, "in"), log, fmt=fmt)
    dst = bag_name(tmp_path, fmt, "out")
    res = correct_bag(src, dst, corrector, keep_raw=True, raw_topic="/scan_raw")
    assert res.raw_kept == 10 and res.messages == len(raw_messages(src)[0])
    a, _, _, _ = raw_messages(src)
    b, conns, _, _ = raw_messages(dst)
    assert [raw for t, _, raw in b if t == "/scan_raw"] == [raw for t, _, raw in a if t == "/scan"]
    assert conns["/scan_raw"].ext == conns["/scan"].ext
    with pytest.raises(ConfigError, match="already in the bag"):
        correct_bag(dst, bag_name(tmp_path, fmt, "again"), corrector, keep_raw=True)


def _scan_bag(path, fmt, ranges):
    """A bag holding only LaserScans with the given ranges (NaN/inf allowed, unlike ScanLog)."""
    store = typestore_for(fmt)
    t = store.types
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer
    else:
        from rosbags.rosbag2 import Writer
    writer = Writer(path) if fmt == "ros1" else Writer(path, version=8)
    with writer:
        conn = writer.add_connection("/scan", SCAN_TYPE, typestore=store)
        for i, r in enumerate(ranges):
            stamp = t["builtin_interfaces/msg/Time"](sec=1000 + i, nanosec=0)
            kw = {"seq": i} if fmt == "ros1" else {}
            hdr = t["std_msgs/msg/Header"](stamp=stamp, frame_id="base_scan", **kw)
            msg = t[SCAN_TYPE](
                header=hdr,
                angle_min=0.0,
                angle_max=float(np.deg2rad(359)),
                angle_increment=float(np.deg2rad(1)),
                time_increment=0.0,
                scan_time=0.2,
                range_min=BAND[0],
                range_max=BAND[1],
                ranges=np.asarray(r, np.float32),
                intensities=np.zeros(0, np.float32),
            )
            raw = (
                store.serialize_ros1(msg, SCAN_TYPE)
                if fmt == "ros1"
                else store.serialize_cdr(msg, SCAN_TYPE)
            )
            writer.write(conn, (1000 + i) * 10**9, raw)
    return path


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_nonfinite_readings_are_kept_or_made_invalid(tmp_path, corrector, fmt):
    r = np.random.default_rng(2).uniform(0.2, 3.4, (3, B)).astype(np.float32)
    r[:, :4] = [np.nan, np.inf, -np.inf, 0.0]
    src = _scan_bag(bag_name(tmp_path, fmt, "nan"), fmt, r)
    kept = raw_messages(correct_bag(src, bag_name(tmp_path, fmt, "keep"), corrector).output)[3]
    inval = correct_bag(src, bag_name(tmp_path, fmt, "inval"), corrector, nonfinite="invalid")
    inval = raw_messages(inval.output)[3]
    expect = corrector.correct(r)  # NaN/inf -> 0.0
    for t in range(3):
        k, v = kept[t].ranges, inval[t].ranges
        assert np.isnan(k[0]) and k[1] == np.inf and k[2] == -np.inf and k[3] == 0.0
        assert np.array_equal(k[4:], expect[t, 4:]) and np.array_equal(v, expect[t])


def test_refusals_leave_nothing_behind(tmp_path, corrector):
    log = make_log(T=5)
    src = write_bag(tmp_path / "in", log)
    ros1 = write_bag(tmp_path / "in.bag", log, fmt="ros1")
    out = tmp_path / "out"
    correct_bag(src, out, corrector)
    stamp = (out / "metadata.yaml").stat().st_mtime_ns
    with pytest.raises(ConfigError, match="exists; pass overwrite=true"):
        correct_bag(src, out, corrector)
    assert (out / "metadata.yaml").stat().st_mtime_ns == stamp
    correct_bag(src, out, corrector, overwrite=True)  # replaced
    assert (out / "metadata.yaml").stat().st_mtime_ns != stamp
    with pytest.raises(ConfigError, match="must differ from input"):
        correct_bag(src, src, corrector, overwrite=True)
    with pytest.raises(ConfigError, match="ROS 1 bag: output must be a .bag"):
        correct_bag(ros1, tmp_path / "folder", corrector)
    with pytest.raises(ConfigError, match="ROS 2 bag: output must be a bag folder"):
        correct_bag(src, tmp_path / "x.bag", corrector)
    with pytest.raises(LogFormatError, match=r"scan topic /laser .* is missing; topics in the bag"):
        correct_bag(src, tmp_path / "o2", corrector, scan_topic="/laser")
    with pytest.raises(LogFormatError, match="scan topic /odom .* of type nav_msgs/msg/Odometry"):
        correct_bag(src, tmp_path / "o3", corrector, scan_topic="/odom")
    with pytest.raises(ConfigError, match="nonfinite"):
        correct_bag(src, tmp_path / "o4", corrector, nonfinite="drop")

    class Failing:
        calls = 0

        def correct(self, ranges, angles=None, intensities=None):
            Failing.calls += 1
            if Failing.calls > 3:
                raise RuntimeError("model crashed")
            return ranges

    for s, name in ((src, "half"), (ros1, "half.bag")):
        Failing.calls = 0
        with pytest.raises(
            DataError, match=r"the corrector failed on scan 3 \(RuntimeError: model"
        ):
            correct_bag(s, tmp_path / name, Failing())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "in.bag", "out"]
    for bad in (
        {"nonfinite": "x"},
        {"threads": 0},
        {"device": "tpu"},
        {"keep_raw": True, "raw_topic": "/scan"},
    ):
        with pytest.raises(ConfigError):
            CorrectBagAppConfig(input="a", output="b", corrector="m.onnx", **bad)


def test_progress_is_reported(tmp_path, corrector):
    src = write_bag(tmp_path / "in", make_log(T=60))
    seen = []
    res = correct_bag(
        src, tmp_path / "out", corrector, on_progress=lambda d, t: seen.append((d, t))
    )
    total = res.messages
    assert seen[-1] == (total, total) and seen[0] == (200, total)
    assert all(a[0] < b[0] for a, b in zip(seen[:-1], seen[1:], strict=True))


@pytest.mark.parametrize("fmt, short, long", [("ros2", 150, 600), ("ros1", 300, 1200)])
def test_memory_does_not_grow_with_the_bag(tmp_path, corrector, fmt, short, long):
    """Peak traced memory for a 4x longer bag. ROS 2: flat. ROS 1: only rosbags' per-message
    index grows (~160 B a message), well below the messages themselves (~1.1 KB on average
    here), which a copy that held them would add. Both bags exceed the 1 MB ROS 1 chunk."""
    warm = write_bag(bag_name(tmp_path, fmt, "warm"), make_log(T=5), fmt=fmt)
    correct_bag(warm, bag_name(tmp_path, fmt, "warm_out"), corrector)  # one-time allocations
    peaks, messages, sizes = {}, {}, {}
    for T in (short, long):
        src = write_bag(bag_name(tmp_path, fmt, f"in{T}"), make_log(T=T), fmt=fmt)
        tracemalloc.start()
        res = correct_bag(src, bag_name(tmp_path, fmt, f"out{T}"), corrector)
        peaks[T] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        messages[T] = res.messages
        sizes[T] = sum(len(raw) for _, _, raw in raw_messages(src)[0])
    growth = peaks[long] - peaks[short]
    extra = messages[long] - messages[short]
    mean_message = (sizes[long] - sizes[short]) / extra
    assert mean_message > 900  # bytes: what holding the messages would cost
    per_message = growth / extra
    assert per_message < (0.05 if fmt == "ros2" else 0.3) * mean_message, (peaks, per_message)
