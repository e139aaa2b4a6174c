"""Import of a real calibration recording: bag of /scan + CSV of spans -> CalibrationTable."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slam_ann.errors import ConfigError, DataError, LogFormatError
from slam_ann.io.calibration import read_calibration_table, write_calibration_table
from slam_ann.io.calibration_import import import_calibration_recording, read_spans
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import BagTopics, write_bag

T0 = 1_700_000_000.0
RATE_HZ = 5.0
DISTANCES = (0.5, 1.0, 2.0)
HOLD_S = 4.0  # each stand is 4 s = 20 scans, then 2 s of driving


@pytest.fixture
def recording(tmp_path):
    """A bag of a robot at a wall: 20 scans at each distance, beam b reads 100*stand + b (mm)."""
    stamps, ranges = [], []
    t = T0
    for k, _ in enumerate(DISTANCES):
        for i in range(int(HOLD_S * RATE_HZ)):
            stamps.append(t + i / RATE_HZ)
            r = (100 * (k + 1) + np.arange(360)) / 1000.0
            r[5] = 0.0  # an invalid reading stays 0.0
            ranges.append(r)
        t += HOLD_S + 2.0
    T = len(stamps)
    laser = LaserInfo(0.12, 3.5, 1 / 1800, 0.2, (-0.032, 0, 0), "base_scan", "lds01")
    log = ScanLog(
        np.array(stamps),
        np.array(ranges, np.float32),
        np.deg2rad(np.arange(360.0)),
        np.zeros((T, 3)),
        laser,
        source="wall",
    )
    return write_bag(tmp_path / "wall", log)


def spans_csv(tmp_path, rows, header="start,end,true_distance", name="spans.csv"):
    f = tmp_path / name
    f.write_text(header + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows))
    return f


def stands(relative: bool = False):
    base = 0.0 if relative else T0
    return [
        (base + 6.0 * k - 0.1, base + 6.0 * k + HOLD_S - 0.1, d) for k, d in enumerate(DISTANCES)
    ]


def test_import_beam_zero(tmp_path, recording):
    table = import_calibration_recording(recording, spans_csv(tmp_path, stands()))
    assert len(table) == 60 and table.profile == "lds01" and table.unit == 0
    np.testing.assert_array_equal(table.true_distance, np.repeat(DISTANCES, 20))
    np.testing.assert_allclose(table.reading, np.repeat([0.1, 0.2, 0.3], 20), atol=1e-7)
    assert not table.beam_angle.any()
    assert [s["scans"] for s in table.meta["spans"]] == [20, 20, 20]
    # the table writes and reads like a simulated one
    back = read_calibration_table(write_calibration_table(table, tmp_path / "cal.csv"))
    np.testing.assert_allclose(back.true_distance, table.true_distance)


def test_relative_spans_and_off_axis_beams(tmp_path, recording):
    csv = spans_csv(tmp_path, stands(relative=True), header="start_rel,end_rel,true_distance")
    table = import_calibration_recording(recording, csv, beams=(0, 5, 10, 350), unit=3)
    assert len(table) == 240 and table.unit == 3
    rows = table.reading.reshape(3, 20, 4)
    np.testing.assert_allclose(rows[1, 0], [0.2, 0.0, 0.21, 0.55], atol=1e-7)
    angle = table.beam_angle.reshape(3, 20, 4)[0, 0]
    np.testing.assert_allclose(np.rad2deg(angle), [0, 5, 10, -10], atol=1e-5)
    d = table.true_distance.reshape(3, 20, 4)
    np.testing.assert_allclose(d[2, 0], 2.0 / np.cos(angle), rtol=1e-12)
    assert d[2, 0, 2] == pytest.approx(2.0 / math.cos(math.radians(10)), rel=1e-6)


def test_errors(tmp_path, recording):
    rows = stands()
    empty = spans_csv(tmp_path, [*rows, (T0 + 100, T0 + 101, 3.0)], name="empty.csv")
    with pytest.raises(DataError, match=r"line 5: span .* holds no scan of /scan"):
        import_calibration_recording(recording, empty)
    overlap = spans_csv(tmp_path, [rows[0], (rows[0][0] + 1, rows[0][1] + 1, 0.6)], name="o.csv")
    with pytest.raises(DataError, match="spans on lines 2 .* and 3 .* overlap"):
        import_calibration_recording(recording, overlap)
    bad = spans_csv(tmp_path, [rows[0], (T0, "soon", 1.0)], name="b.csv")
    with pytest.raises(LogFormatError, match="line 3: end is not a number: 'soon'"):
        import_calibration_recording(recording, bad)
    nocol = spans_csv(tmp_path, [rows[0]], header="begin,end,true_distance", name="c.csv")
    with pytest.raises(LogFormatError, match="needs columns"):
        import_calibration_recording(recording, nocol)
    backwards = spans_csv(tmp_path, [(T0 + 2, T0 + 1, 1.0)], name="r.csv")
    with pytest.raises(LogFormatError, match="line 2: span end .* must be after its start"):
        import_calibration_recording(recording, backwards)
    good = spans_csv(tmp_path, rows, name="g.csv")
    with pytest.raises(ConfigError, match="deg off the wall normal"):
        import_calibration_recording(recording, good, beams=(90,))
    with pytest.raises(ConfigError, match="outside the scan's 360 beams"):
        import_calibration_recording(recording, good, beams=(360,))
    with pytest.raises(LogFormatError, match="scan topic /lidar .* is missing"):
        import_calibration_recording(recording, good, topics=BagTopics(scan="/lidar"))
    # odometry is not needed
    table = import_calibration_recording(recording, good, topics=BagTopics(odom="/nothing"))
    assert len(table) == 60


@pytest.mark.parametrize(
    ("row", "match"),
    [
        ("5.0,9.0,4.0,1.5", r"line 3: expected 3 fields \(start,end,true_distance\), found 4"),
        ("5.0,9.0,4.0,", r"line 3: expected 3 fields .*, found 4"),
        ("5.0,9.0", r"line 3: expected 3 fields .*, found 2"),
        ("5.0,x,4.0", r"line 3: end is not a number: 'x'"),
        ("5.0,9.0,nan", r"line 3: true_distance is not finite: 'nan'"),
        ("-inf,9.0,4.0", r"line 3: start is not finite: '-inf'"),
    ],
)
def test_every_span_row_has_the_header_fields_and_finite_numbers(tmp_path, row, match):
    f = tmp_path / "spans.csv"
    f.write_text(f"start,end,true_distance\n1.0,2.0,0.5\n{row}\n6.0,7.0,2.0\n")
    with pytest.raises(LogFormatError, match=match) as err:
        read_spans(f)
    assert str(err.value).startswith(f"{f}: ") and "\n" not in str(err.value)


def test_span_line_numbers_count_comments_and_blank_lines(tmp_path):
    f = tmp_path / "spans.csv"
    f.write_text("# stands\nstart_rel,end_rel,true_distance\n\n1.0,2.0,0.5\n# next\n3,4,1,9\n")
    with pytest.raises(LogFormatError, match=r"spans.csv: line 6: expected 3 fields"):
        read_spans(f)
    f.write_bytes(b"start,end,true_distance\n1.0,2.0,0.5\n\xff,3,4\n")
    with pytest.raises(LogFormatError, match=r"spans.csv: not a spans CSV \(UnicodeDecodeError"):
        read_spans(f)
