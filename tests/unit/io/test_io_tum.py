"""TUM trajectories: exact round trip and errors with line numbers."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import LogFormatError
from slam_ann.geometry import wrap_angle
from slam_ann.io.tum import read_tum, write_tum
from slam_ann.trajectory import Trajectory


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    T = 200
    stamps = 1_134_864_629.895182 + np.cumsum(rng.uniform(0.1, 0.3, T))
    poses = np.c_[rng.normal(0, 10, (T, 2)), rng.uniform(-np.pi, np.pi, T)]
    path = write_tum(tmp_path / "t.txt", Trajectory(stamps, poses))
    lines = path.read_text().splitlines()
    assert lines[0] == "# timestamp tx ty tz qx qy qz qw" and len(lines) == T + 1
    first = lines[1].split()
    assert len(first) == 8 and len(first[0].split(".")[1]) == 9 and first[3] == "0.0"
    back = read_tum(path)
    assert np.array_equal(back.stamps, stamps)  # 9 decimals << float64 spacing at 1e9 s
    np.testing.assert_array_equal(back.poses[:, :2], poses[:, :2])
    assert np.max(np.abs(wrap_angle(back.poses[:, 2] - poses[:, 2]))) < 1e-12
    assert [p.name for p in tmp_path.iterdir()] == ["t.txt"]


def test_reads_evo_style_general_quaternion(tmp_path):
    # yaw 90 deg written with a slightly non-unit quaternion and a z value
    f = tmp_path / "evo.txt"
    f.write_text("\n# comment\n1.0 2.0 3.0 0.5 0 0 0.70710 0.70711\n")
    t = read_tum(f)
    assert t.poses[0, 2] == pytest.approx(np.pi / 2, abs=1e-4) and t.poses[0, 0] == 2.0


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", "line 2: expected 8 fields .* found 7"),
        ("1 0 0 0 0 0 0 1\n2 0 x 0 0 0 0 1\n", "line 2: fields must be numbers"),
        ("# h\n1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "line 3: timestamp 1.0 does not increase"),
        ("1 0 0 0 0 0 0 2\n", "line 1: quaternion .* has norm 2"),
        ("1 nan 0 0 0 0 0 1\n", "line 1: non-finite"),
        ("# nothing\n", "holds no pose"),
    ],
)
def test_errors_name_the_line(tmp_path, text, pattern):
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(LogFormatError, match=pattern) as err:
        read_tum(f)
    assert str(f) in str(err.value)


def test_bytes_that_are_not_utf8_name_the_line(tmp_path):
    # a flipped byte escaped as UnicodeDecodeError, naming no file
    f = tmp_path / "flip.tum"
    f.write_bytes(b"# h\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 \xff\n")
    with pytest.raises(LogFormatError, match=r"line 3: not UTF-8 text: byte 0xff at offset 34"):
        read_tum(f)
