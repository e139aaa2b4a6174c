"""Where each beam of a spinning lidar is cast from: the laser's pose at that beam's own time.

A spinning head takes beam ``b`` of scan ``t`` at ``scan_time[t] + b * time_increment``, so a
robot that turns or drives during a revolution sees a skewed scan. The simulator casts its beams
from these poses and the observed ground truth (``slam_ann.eval.groundtruth``) marks the cells
they cross, so both see the same rays.
"""

from __future__ import annotations

import numpy as np

from slam_ann.geometry import compose, interpolate_poses


def beam_poses(
    stamps: np.ndarray,
    poses: np.ndarray,
    scan_times: np.ndarray,
    beam_times: np.ndarray,
    mount,
) -> np.ndarray:
    """``(F, B, 3)`` laser pose of beam ``b`` of scan ``f``: the base pose ``poses (T, 3)``
    (given at ``stamps (T,)``) interpolated at ``scan_times[f] + beam_times[b]`` (``(F,)``,
    ``(B,)``, s), composed with the laser ``mount (3,)`` ``(x, y, yaw)`` on the base."""
    times = np.asarray(scan_times, dtype=np.float64)[:, None] + np.asarray(beam_times)[None, :]
    base = interpolate_poses(stamps, poses, times.reshape(-1)).reshape(*times.shape, 3)
    return compose(base, np.asarray(mount, dtype=np.float64)[None, None, :])
