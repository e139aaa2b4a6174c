"""CARMEN logs: the committed CSAIL and Intel slices, GMapping's beam layout, and bad lines."""

from __future__ import annotations

import gzip
import math
import time
from pathlib import Path

import numpy as np
import pytest

from slam_ann.errors import ConfigError, LogFormatError
from slam_ann.geometry import interpolate_poses, wrap_angle
from slam_ann.io.carmen import carmen_beam_angles, parse_carmen, read_carmen

# ../shared relative to the repository root (tests/unit/io/ -> parents[3]), as on every checkout.
REPO = Path(__file__).resolve().parents[3]
CSAIL_FULL = REPO.parent / "shared" / "datasets" / "mit-csail.clf.gz"


@pytest.fixture
def csail(data_dir) -> Path:
    return data_dir / "mit-csail-300.clf.gz"


@pytest.fixture
def intel(data_dir) -> Path:
    return data_dir / "intel-corrected-40.log.gz"


def flaser_line(n: int, r: float = 1.0, pose=(1.0, 2.0, 0.5), t: float = 10.0) -> str:
    x, y, th = pose
    ranges = " ".join([f"{r:.2f}"] * n)
    return f"FLASER {n} {ranges} {x} {y} {th} {x} {y} {th} {t:.6f} host {t:.6f}\n"


def test_csail_slice_counts_and_fields(csail):
    log = read_carmen(csail)
    assert log.num_scans == 300 and log.num_beams == 361
    assert log.odom.shape == (300, 3) and log.gt_poses is None
    assert log.stamps[0] == 1134864629.895182 and log.stamps[-1] == 1134864693.695181
    # the robot odometry fields of the first and last lines, as written
    np.testing.assert_array_equal(log.odom[0], [576.536523, 0.106594, -2.255213])
    np.testing.assert_array_equal(log.odom[-1], [577.044146, -2.183914, -1.884254])
    # 12129 readings of the slice exceed 80 m (81.91 = no return): stored as 0.0
    assert log.meta["readings_above_max_range"] == 12129
    assert int((log.ranges == 0).sum()) == 12129 and log.ranges.max() <= 80.0
    assert log.ranges[0, 0] == np.float32(1.40)
    assert log.laser.range_max == 80.0 and log.laser.profile == "sick_lms"
    assert log.laser.time_increment == 0.0 and log.laser.mount == (0.0, 0.0, 0.0)
    assert log.meta["laser_type"] == "FLASER" and log.meta["skipped"] == {}


def test_csail_angles_half_degree_over_180(csail):
    angles = read_carmen(csail).angles
    np.testing.assert_allclose(np.rad2deg(angles), -90.0 + 0.5 * np.arange(361), atol=1e-12)


def test_gmapping_beam_layouts():
    a180 = np.rad2deg(carmen_beam_angles(180))
    np.testing.assert_allclose(a180, np.r_[np.arange(-90, 0), np.arange(1, 91)], atol=1e-12)
    assert 0.0 not in a180
    np.testing.assert_allclose(np.rad2deg(carmen_beam_angles(181)), np.arange(-90, 91), atol=1e-12)
    a360 = np.rad2deg(carmen_beam_angles(360))
    assert a360[0] == pytest.approx(-90) and a360[179] == pytest.approx(-0.5)
    assert a360[180] == pytest.approx(0.5)


def test_time_offset_interpolates_raw_odometry(csail):
    base = read_carmen(csail)
    offset = 0.1
    log = read_carmen(csail, time_offset=offset)
    assert log.num_scans == 300  # flaser: every scan kept, the last one clamped
    assert log.meta["scans_odom_clamped"] == 1
    rel = base.stamps - base.stamps[0]
    expect = interpolate_poses(rel, base.odom, rel + offset)
    np.testing.assert_allclose(log.odom[:, :2], expect[:, :2], atol=1e-6)
    assert np.max(np.abs(wrap_angle(log.odom[:, 2] - expect[:, 2]))) < 1e-6
    np.testing.assert_array_equal(log.odom[-1, :2], base.odom[-1, :2])
    # positive offset = odometry lags: scan t takes the pose the odometry reports 0.1 s later
    moved = np.linalg.norm(np.diff(base.odom[:, :2], axis=0), axis=1)
    t = int(np.argmax(moved > 0.05))
    assert np.linalg.norm(log.odom[t, :2] - base.odom[t + 1, :2]) < np.linalg.norm(
        base.odom[t, :2] - base.odom[t + 1, :2]
    )


def test_intel_slice_odom_lines_and_180_beams(intel):
    rec = parse_carmen(intel)
    assert len(rec.stamps) == 40 and rec.ranges.shape == (40, 180)
    assert len(rec.odom_stamps) == 873 and rec.skipped == {"NEFF": 39}
    assert rec.params["robot_frontlaser_offset"] == "0.0"
    np.testing.assert_array_equal(rec.robot_poses[0], [0.600266, -0.0320327, -0.354665])
    assert rec.stamps[-1] == 163.489
    flaser = read_carmen(intel)
    assert flaser.num_scans == 40 and flaser.num_beams == 180
    np.testing.assert_array_equal(flaser.odom, rec.robot_poses)
    assert flaser.meta["mount_source"].startswith("PARAM")
    odom = read_carmen(intel, odometry="odom")
    # gfs2log writes an ODOM line stamped 0 after each scan: those (and other resets) are dropped
    assert odom.meta["odom_lines_dropped_out_of_order"] > 0
    ok = np.r_[True, rec.odom_stamps[1:] > np.maximum.accumulate(rec.odom_stamps)[:-1]]
    expect = interpolate_poses(rec.odom_stamps[ok], rec.odom_poses[ok], odom.stamps)
    np.testing.assert_allclose(odom.odom, expect, atol=1e-12)


def test_plain_and_gzip_without_suffix_read_the_same(tmp_path, csail):
    plain = tmp_path / "csail.clf"
    plain.write_bytes(gzip.decompress(csail.read_bytes()))
    nosuffix = tmp_path / "csail.data"
    nosuffix.write_bytes(csail.read_bytes())
    a, b, c = read_carmen(csail), read_carmen(plain), read_carmen(nosuffix)
    for other in (b, c):
        np.testing.assert_array_equal(a.ranges, other.ranges)
        np.testing.assert_array_equal(a.odom, other.odom)
        np.testing.assert_array_equal(a.stamps, other.stamps)


def test_truncated_flaser_line_names_file_and_line(tmp_path, csail):
    lines = gzip.decompress(csail.read_bytes()).decode().splitlines(keepends=True)
    lines = lines[:11]  # 3 comments + 8 FLASER lines
    lines[-1] = lines[-1][: len(lines[-1]) // 2].rstrip() + "\n"
    cut = tmp_path / "cut.clf"
    cut.write_text("".join(lines))
    with pytest.raises(LogFormatError) as err:
        read_carmen(cut)
    msg = str(err.value)
    assert str(cut) in msg and "line 11" in msg
    assert "FLASER line with 361 readings is truncated" in msg
    assert "expected 372 fields" in msg and f"found {len(lines[-1].split())}" in msg


def test_truncated_gzip_stream(tmp_path, csail):
    cut = tmp_path / "cut.clf.gz"
    cut.write_bytes(csail.read_bytes()[:40_000])
    with pytest.raises(LogFormatError, match="truncated or corrupt") as err:
        read_carmen(cut)
    assert str(cut) in str(err.value)


def test_bad_lines(tmp_path):
    f = tmp_path / "bad.log"
    f.write_text(flaser_line(5) + flaser_line(5, t=11).replace("1.00 1.00 1.00", "1.00 x 1.00"))
    with pytest.raises(
        LogFormatError,
        match=r"line 2: FLASER field 3 \(range reading\) is not a "
        r"number: 'x'",
    ):
        read_carmen(f)
    f.write_text(flaser_line(5) + flaser_line(6, t=11))
    with pytest.raises(
        LogFormatError,
        match="line 2: FLASER has 6 readings, but the first FLASER "
        r"\(line 1\) has 5",
    ):
        read_carmen(f)
    f.write_text(flaser_line(5) + "FLASER five\n")
    with pytest.raises(LogFormatError, match="line 2: FLASER field 1 .* must be an integer"):
        read_carmen(f)
    f.write_text(flaser_line(5) + "ODOM 1 2 3 0 0 0 10.5 host\n")
    with pytest.raises(LogFormatError, match="line 2: ODOM line is truncated: expected 10 fields"):
        read_carmen(f)
    f.write_text(flaser_line(5, r=-1.0))
    with pytest.raises(LogFormatError, match="line 1: FLASER reading 0 is -1.0"):
        read_carmen(f)
    f.write_text("# only a comment\nODOM 1 2 3 0 0 0 10.5 host 10.5\n")
    with pytest.raises(LogFormatError, match=r"no FLASER or ROBOTLASER1 line .* \['ODOM'\]"):
        read_carmen(f)
    with pytest.raises(LogFormatError, match="not found"):
        read_carmen(tmp_path / "missing.clf")
    with pytest.raises(ConfigError):
        read_carmen(f, odometry="wheel")


def test_out_of_order_scans(tmp_path):
    f = tmp_path / "order.log"
    f.write_text(
        flaser_line(3, t=1.0)
        + flaser_line(3, t=2.0)
        + flaser_line(3, t=1.5)
        + flaser_line(3, t=3.0)
    )
    with pytest.raises(
        LogFormatError, match="line 3: FLASER timestamp 1.5 is not after an earlier scan's 2.0"
    ):
        read_carmen(f)
    log = read_carmen(f, out_of_order="drop")
    np.testing.assert_array_equal(log.stamps, [1.0, 2.0, 3.0])
    assert log.meta["scans_dropped_out_of_order"] == 1


def test_robotlaser1_and_truepos(tmp_path):
    n = 4
    ranges = " ".join(["2.0"] * n)
    rems = " ".join(["0.5"] * n)
    lines = ["PARAM robot_frontlaser_offset 0.3 host 0\n"]
    for k, t in enumerate((1.0, 2.0, 3.0)):
        rx, ry, rth = 0.1 * k, 0.0, 0.0
        lines.append(
            f"ROBOTLASER1 0 -0.7853981633974483 1.5707963267948966 0.5235987755982988 8.0 0.01 0 "
            f"{n} {ranges} {n} {rems} {rx + 0.3} {ry} {rth} {rx} {ry} {rth} 0.1 0 0.5 0.3 0 "
            f"{t} host {t}\n"
        )
        lines.append(f"TRUEPOS {rx + 5} {ry} {rth} {rx} {ry} {rth} {t} host {t}\n")
    lines.append("RAWLASER1 whatever\n")
    f = tmp_path / "rl.log"
    f.write_text("".join(lines))
    log = read_carmen(f, max_range=10.0)
    assert log.meta["laser_type"] == "ROBOTLASER1" and log.meta["skipped"] == {"RAWLASER1": 1}
    np.testing.assert_allclose(np.rad2deg(log.angles), [-45, -15, 15, 45], atol=1e-12)
    np.testing.assert_allclose(log.laser.mount, (0.3, 0.0, 0.0), atol=1e-12)
    np.testing.assert_array_equal(log.intensities, np.full((3, n), 0.5, np.float32))
    np.testing.assert_allclose(log.gt_poses[:, 0], [5.0, 5.1, 5.2])
    np.testing.assert_allclose(log.odom[:, 0], [0.0, 0.1, 0.2])


@pytest.mark.skipif(not CSAIL_FULL.is_file(), reason=f"needs {CSAIL_FULL} (not present)")
def test_full_csail_log_is_fast():
    t0 = time.perf_counter()
    log = read_carmen(CSAIL_FULL)
    elapsed = time.perf_counter() - t0
    assert log.num_scans == 1988 and log.num_beams == 361
    assert math.isclose(log.duration, 424.0, abs_tol=0.1)
    assert elapsed < 2.0  # ~0.2 s measured on one core


def _robotlaser_lines(laser_theta: str = "0.0", remission: str = "0.5", true_x: str = "5.0"):
    n = 4
    lines = []
    for k, t in enumerate((1.0, 2.0, 3.0)):
        rems = " ".join([remission if k == 1 else "0.5"] * n)
        lines.append(
            f"ROBOTLASER1 0 -0.78 1.57 0.52 8.0 0.01 0 {n} {' '.join(['2.0'] * n)} {n} {rems} "
            f"0.3 0.0 {laser_theta} 0.0 0.0 0.0 0.1 0 0.5 0.3 0 {t} host {t}\n"
        )
        lines.append(f"TRUEPOS {true_x if k == 2 else '5.0'} 0 0 0 0 0 {t} host {t}\n")
    return "".join(lines)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        # the mount came out NaN and the log was accepted
        ({"laser_theta": "inf"}, r"line 1: ROBOTLASER1 laser pose .* is not finite"),
        # remissions became intensities holding inf (1e308 overflows float32)
        ({"remission": "1e308"}, r"scan 1 beam 0 has intensity inf; intensities must be finite"),
        ({"remission": "nan"}, r"scan 1 beam 0 has intensity nan"),
        # a TRUEPOS pose became a NaN ground-truth pose
        ({"true_x": "nan"}, r"ground-truth pose of scan \d is not finite"),
    ],
)
def test_nonfinite_robotlaser_fields_are_refused(tmp_path, edit, match):
    f = tmp_path / "rl.log"
    f.write_text(_robotlaser_lines(**edit))
    with pytest.raises(LogFormatError, match=match) as err:
        read_carmen(f, max_range=10.0)
    assert str(f) in str(err.value)


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_nonfinite_frontlaser_param_is_refused(tmp_path, value):
    f = tmp_path / "p.log"
    f.write_text(f"PARAM robot_frontlaser_offset {value} host 0\n" + flaser_line(5))
    with pytest.raises(LogFormatError, match="PARAM robot_frontlaser_offset must be a finite "):
        read_carmen(f)


def test_trailing_infinite_stamp_is_refused(tmp_path):
    # inf exceeds every earlier stamp, so it "increased" and the log was accepted
    f = tmp_path / "s.log"
    f.write_text(flaser_line(5, t=1.0) + flaser_line(5, t=2.0).replace("2.000000 host", "inf host"))
    with pytest.raises(LogFormatError, match="stamp of scan 1 is not finite: inf") as err:
        read_carmen(f)
    assert str(f) in str(err.value)
