"""slam-ann-import-calibration as a user runs it: a wall recording it makes itself (ROS 2 and
ROS 1), the console script in a subprocess, the CSV compared with the library function's."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slam_ann.io.calibration import read_calibration_table, write_calibration_table
from slam_ann.io.calibration_import import import_calibration_recording
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.io.rosbag import BagTopics, write_bag

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
BIN = Path(sys.executable).parent
T0 = 1_700_000_000.0
RATE_HZ = 5.0
HOLD_S = 3.0  # 15 scans at each wall, then 2 s of driving
DISTANCES = (0.5, 1.5, 3.0)
BEAMS = (358, 359, 0, 1, 2)


def _recording(folder: Path, fmt: str) -> Path:
    """An LDS-01 at a wall: noisy readings around D / cos(angle), a few dropouts (0.0)."""
    rng = np.random.default_rng(7)
    angles = np.deg2rad(np.arange(360.0))
    stamps, ranges = [], []
    for k, d in enumerate(DISTANCES):
        for i in range(int(HOLD_S * RATE_HZ)):
            stamps.append(T0 + k * (HOLD_S + 2.0) + i / RATE_HZ)
            with np.errstate(divide="ignore"):
                r = d / np.cos(angles) + rng.normal(0.0, 0.01, 360)
            r[(r < 0.12) | (r > 3.5) | (rng.random(360) < 0.05)] = 0.0
            ranges.append(r)
    laser = LaserInfo(0.12, 3.5, 1 / 1800, 0.2, (-0.032, 0.0, 0.0), "base_scan", "lds01")
    log = ScanLog(
        np.array(stamps),
        np.array(ranges, np.float32),
        angles,
        np.zeros((len(stamps), 3)),
        laser,
        source="wall",
    )
    topics = BagTopics(scan="/scan", ground_truth=None)
    return write_bag(folder / ("wall.bag" if fmt == "ros1" else "wall"), log, fmt, topics)


def _spans(folder: Path) -> Path:
    rows = [
        (T0 + k * (HOLD_S + 2.0) - 0.1, T0 + k * (HOLD_S + 2.0) + HOLD_S - 0.1, d)
        for k, d in enumerate(DISTANCES)
    ]
    path = folder / "spans.csv"
    path.write_text("start,end,true_distance\n" + "".join(f"{a!r},{b!r},{d}\n" for a, b, d in rows))
    return path


def _run(*args, cwd):
    return subprocess.run(
        [str(BIN / "slam-ann-import-calibration"), *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_console_script_writes_the_library_table(tmp_path, fmt):
    bag, spans = _recording(tmp_path, fmt), _spans(tmp_path)
    beams = "[" + ",".join(map(str, BEAMS)) + "]"
    r = _run(
        f"bag={bag}", f"spans={spans}", f"out={tmp_path / 'data'}", f"beams={beams}", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / "data" / "calibration.csv"
    assert r.stdout.strip().startswith(f"wrote {out} + calibration.json (225 rows: 3 spans")
    # what the library gives, written the same way: the CSVs are identical byte for byte
    table = import_calibration_recording(bag, spans, beams=BEAMS)
    expect = write_calibration_table(table, tmp_path / "lib" / "calibration.csv")
    assert out.read_bytes() == expect.read_bytes()
    sidecar = json.loads((tmp_path / "data" / "calibration.json").read_text())
    assert sidecar["beams"] == list(BEAMS) and sidecar["rows"] == 225
    assert [s["scans"] for s in sidecar["spans"]] == [15, 15, 15]
    back = read_calibration_table(out)
    assert back.profile == "lds01"
    # true_distance is along the beam: D / cos(angle) for the wall's perpendicular distance D
    wall = np.round(back.true_distance * np.cos(back.beam_angle), 5)
    assert sorted(set(wall)) == list(DISTANCES)
    # nothing but the table, its sidecar and the inputs: no run folder, no .hydra, no temp file
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == [
        "calibration.csv",
        "calibration.json",
    ]
    assert not (tmp_path / ".hydra").exists()


def test_refusals_are_one_line_and_write_nothing(tmp_path):
    bag, spans = _recording(tmp_path, "ros2"), _spans(tmp_path)
    out = tmp_path / "data"
    cases = [
        ([f"bag={bag}", f"spans={spans}"], "out required"),
        ([f"bag={bag}", f"spans={spans}", f"out={out}", "scan_topic=/lidar"], "scan topic /lidar"),
        ([f"bag={bag}", f"spans={spans}", f"out={out}", "beams=[90]"], "beam 90 points 90.0 deg"),
        ([f"bag={bag}", f"spans={spans}", f"out={out}", "format=xlsx"], "format must be one of"),
    ]
    for args, words in cases:
        r = _run(*args, cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and len(lines) == 1 and lines[0].startswith("error:"), r.stderr
        assert words in lines[0], lines[0]
        assert not out.exists()
    assert _run(f"bag={bag}", f"spans={spans}", f"out={out}", cwd=tmp_path).returncode == 0
    r = _run(f"bag={bag}", f"spans={spans}", f"out={out}", cwd=tmp_path)
    assert r.returncode == 1 and "exists; pass overwrite=true" in r.stderr
    r = _run(f"bag={bag}", f"spans={spans}", f"out={out}", "overwrite=true", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
