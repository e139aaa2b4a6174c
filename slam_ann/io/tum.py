"""TUM trajectory files (``timestamp tx ty tz qx qy qz qw``, one pose per line), as evo reads them.

A planar pose ``(x, y, yaw)`` is written with ``z = 0`` and the quaternion of ``yaw`` about z;
reading takes the yaw of the quaternion (roll and pitch are ignored). Times are written with 9
decimals (1 ns), positions and quaternions with the shortest repr that round-trips float64, so
``read_tum(write_tum(p, traj))`` gives the stamps back exactly for epoch-scale times (to 0.5 ns
otherwise), positions exactly and yaw to ~1e-15 rad (wrapped to [-pi, pi)).
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np

from slam_ann.errors import LogFormatError
from slam_ann.geometry import wrap_angle
from slam_ann.io.atomic import atomic_path
from slam_ann.trajectory import Trajectory

HEADER = "# timestamp tx ty tz qx qy qz qw\n"
FIELDS = 8
# A quaternion this far from unit length is not a rotation (likely a garbled line).
QUAT_NORM_TOL = 1e-3


def write_tum(path: str | os.PathLike, trajectory: Trajectory) -> Path:
    """Write ``trajectory`` (``stamps (T,)``, ``poses (T, 3)``) as a TUM file, atomically."""
    path = Path(path)
    half = 0.5 * trajectory.poses[:, 2]
    qz, qw = np.sin(half), np.cos(half)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(HEADER)
            for t, (x, y, _), z, w in zip(trajectory.stamps, trajectory.poses, qz, qw, strict=True):
                f.write(
                    f"{t:.9f} {float(x)!r} {float(y)!r} 0.0 0.0 0.0 {float(z)!r} {float(w)!r}\n"
                )
    return path


def _utf8_text(path: Path) -> str:
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise LogFormatError(
            f"{path}: line {line}: not UTF-8 text: byte {data[err.start]:#04x} at offset "
            f"{err.start} ({err.reason})"
        ) from None


def read_tum(path: str | os.PathLike) -> Trajectory:
    """Read a TUM file as a ``Trajectory`` (``stamps (T,)``, ``poses (T, 3)``).

    Blank lines and ``#`` comments are skipped. Raises ``LogFormatError`` naming the file and line
    for a line without 8 numbers, a non-unit quaternion, a timestamp that does not increase, or
    bytes that are not UTF-8.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: TUM trajectory not found")
    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    last_line = 0
    # io.StringIO splits lines as open() does (\n, \r\n, \r): the line numbers are an editor's
    with io.StringIO(_utf8_text(path), newline=None) as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            parts = text.replace(",", " ").split()
            if len(parts) != FIELDS:
                raise LogFormatError(
                    f"{path}: line {lineno}: expected {FIELDS} fields (timestamp tx ty tz qx qy "
                    f"qz qw), found {len(parts)}"
                )
            try:
                t, x, y, _z, qx, qy, qz, qw = (float(v) for v in parts)
            except ValueError:
                raise LogFormatError(
                    f"{path}: line {lineno}: fields must be numbers, found {text!r}"
                ) from None
            vals = (t, x, y, qx, qy, qz, qw)
            if not all(math.isfinite(v) for v in vals):
                raise LogFormatError(f"{path}: line {lineno}: non-finite value in {text!r}")
            norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
            if abs(norm - 1.0) > QUAT_NORM_TOL:
                raise LogFormatError(
                    f"{path}: line {lineno}: quaternion ({qx}, {qy}, {qz}, {qw}) has norm "
                    f"{norm:.6g}, expected 1"
                )
            if stamps and t <= stamps[-1]:
                raise LogFormatError(
                    f"{path}: line {lineno}: timestamp {t!r} does not increase (line {last_line} "
                    f"has {stamps[-1]!r})"
                )
            qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
            yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            stamps.append(t)
            poses.append((x, y, float(wrap_angle(yaw))))
            last_line = lineno
    if not stamps:
        raise LogFormatError(f"{path}: TUM trajectory holds no pose")
    return Trajectory(np.asarray(stamps), np.asarray(poses))
