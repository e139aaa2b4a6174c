"""Reference trajectories and relations files, the ground truth of real logs.

``read_reference_table``: ``t x y theta [raw_index]`` lines (MIT CSAIL's reference, ``#``
comments, optional ``.gz``); ``read_relations``: Kümmerle et al.'s ``.relations`` files
(``t1 t2 x y z roll pitch yaw``, the 2D part kept). Every malformed line is a one-line
``LogFormatError`` naming the file and line.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam_ann.errors import LogFormatError
from slam_ann.geometry import wrap_angle
from slam_ann.trajectory import Trajectory


@dataclass(frozen=True)
class Relations:
    """Kümmerle-style relations: ``t1 (R,)``, ``t2 (R,)`` stamps (s) and ``poses (R, 3)`` the
    reference displacement ``x(t1) ⊖ x(t2)`` ``(x, y, yaw)``."""

    t1: np.ndarray
    t2: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return int(len(self.t1))


def _open_text(path: Path):
    return gzip.open(path, "rt") if path.suffix == ".gz" else open(path)


def _read_table(path, min_cols: int, what: str) -> tuple[np.ndarray, list[int]]:
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: {what} file not found")
    rows, lines = [], []
    with _open_text(path) as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = s.split()
            if len(parts) < min_cols:
                raise LogFormatError(
                    f"{path}:{lineno}: {what} line needs {min_cols} fields, found "
                    f"{len(parts)}: {s[:80]!r}"
                )
            try:
                rows.append([float(v) for v in parts[:min_cols]])
            except ValueError:
                raise LogFormatError(
                    f"{path}:{lineno}: {what} line has a non-numeric field: {s[:80]!r}"
                ) from None
            lines.append(lineno)
    if not rows:
        raise LogFormatError(
            f"{path}: no {what} lines found (expected {min_cols} numbers per line)"
        )
    return np.asarray(rows, dtype=np.float64), lines


def _check_increasing(path, stamps: np.ndarray, lines: list[int], what: str) -> None:
    bad = np.nonzero(np.diff(stamps) <= 0)[0]
    if len(bad):
        k = int(bad[0]) + 1
        raise LogFormatError(
            f"{path}:{lines[k]}: {what} timestamps must increase, found {stamps[k]!r} after "
            f"{stamps[k - 1]!r}"
        )


def read_reference_table(path) -> tuple[Trajectory, np.ndarray]:
    """Read a ``t x y theta raw_index`` reference file (``#`` comments, optional ``.gz``):
    ``(Trajectory (T,), raw_index (T,) int64)``; theta is wrapped to [-pi, pi). A 4-column file
    gives raw_index -1."""
    path = Path(path)
    try:
        data, lines = _read_table(path, 5, "reference (t x y theta raw_index)")
        idx = data[:, 4].astype(np.int64)
    except LogFormatError:
        data, lines = _read_table(path, 4, "reference (t x y theta)")
        idx = np.full(len(data), -1, dtype=np.int64)
    _check_increasing(path, data[:, 0], lines, "reference")
    poses = data[:, 1:4].copy()
    poses[:, 2] = wrap_angle(poses[:, 2])  # files may hold unwrapped headings
    return Trajectory(data[:, 0], poses), idx


def read_reference_trajectory(path) -> Trajectory:
    """Read a ``t x y theta [raw_index]`` reference trajectory (e.g. mit-csail-reference.txt)."""
    return read_reference_table(path)[0]


def read_relations(path) -> Relations:
    """Read a Kümmerle ``.relations`` file: ``t1 t2 x y z roll pitch yaw`` lines (2D part kept)."""
    data, _ = _read_table(path, 8, "relations (t1 t2 x y z roll pitch yaw)")
    return Relations(data[:, 0], data[:, 1], np.stack([data[:, 2], data[:, 3], data[:, 7]], axis=1))
