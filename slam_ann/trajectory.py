"""A timed sequence of SE(2) poses: what SLAM outputs and what evaluation compares."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_ann.errors import ShapeError
from slam_ann.geometry import interpolate_poses


@dataclass(frozen=True, eq=False)
class Trajectory:
    """``stamps (T,)`` float64 seconds (increasing), ``poses (T, 3)`` float64 ``(x, y, yaw)``."""

    stamps: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        s = np.asarray(self.stamps, dtype=np.float64)
        p = np.asarray(self.poses, dtype=np.float64)
        if s.ndim != 1 or p.shape != (s.shape[0], 3):
            raise ShapeError(
                f"trajectory needs stamps (T,) and poses (T, 3), got {s.shape}, {p.shape}"
            )
        object.__setattr__(self, "stamps", s)
        object.__setattr__(self, "poses", p)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def at(self, query: np.ndarray) -> np.ndarray:
        """Poses ``(Q, 3)`` interpolated at ``query (Q,)`` seconds (clamped at the ends)."""
        return interpolate_poses(self.stamps, self.poses, query)

    def path_length(self) -> np.ndarray:
        """``(T,)`` cumulative travelled distance (m) from the first pose."""
        steps = np.linalg.norm(np.diff(self.poses[:, :2], axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])
