"""Which scans the RBPF processes: GMapping's update gate as a pure function of the odometry.

GMapping (``GridSlamProcessor::processScan``; ``slam_ann.rbpf.filter.RBPF.step``) processes the
first reading, then a reading once the robot's accumulated motion since the last processed one
exceeds ``linear_update`` (m, sum of the per-reading translations) or ``angular_update`` (rad, sum
of the absolute per-reading rotations), or more than ``temporal_update`` s passed (when >= 0).
Only odometry and stamps enter the gate, never the ranges or the particles, so the set of
processed scans is fixed by the log and the config: the same for every trial, seed and corrector.
That is what lets the evaluation build a ground truth from exactly those scans
(``gt_mode=observed_processed``).

The filter compares with ``MOTION_GATE`` / ``TEMPORAL_GATE`` from here;
``tests/unit/rbpf/test_rbpf_gate.py`` runs both on logs whose motion lands exactly on the
thresholds.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from slam_ann.errors import ShapeError
from slam_ann.geometry import relative
from slam_ann.rbpf.config import GMappingConfig

# The one place the gate's comparisons live: OpenSLAM's ``m_linearDistance >
# m_linearThresholdDistance || m_angularDistance > m_angularThresholdDistance``
# (gridslamprocessor.cpp), and ``stamp - last_processed > temporal_update`` (slam_gmapping's
# ``period_``). With ``linear_update = angular_update = 0`` a stationary scan is not processed.
MOTION_GATE = operator.gt
TEMPORAL_GATE = operator.gt


def processed_frames(odom: np.ndarray, stamps: np.ndarray, cfg: GMappingConfig) -> np.ndarray:
    """Indices ``(P,)`` (int64, increasing) of the frames the RBPF processes under ``cfg``.

    ``odom (T, 3)``: odometry pose of the base at each stamp; ``stamps (T,)`` s. Reads
    ``cfg.linear_update``, ``cfg.angular_update``, ``cfg.temporal_update`` (< 0: off) and compares
    with ``MOTION_GATE`` / ``TEMPORAL_GATE``. The motion is accumulated reading by reading exactly
    as ``RBPF.step`` does (``relative`` of consecutive poses, ``math.hypot`` of its translation,
    ``abs`` of its rotation, Python floats), so the two agree to the last bit at a threshold.
    """
    odom = np.asarray(odom, dtype=np.float64)
    stamps = np.asarray(stamps, dtype=np.float64)
    if odom.ndim != 2 or odom.shape[1] != 3 or stamps.shape != (odom.shape[0],):
        raise ShapeError(
            f"processed_frames needs odom (T, 3) and stamps (T,), got {odom.shape} and "
            f"{stamps.shape}"
        )
    out: list[int] = []
    linear = angular = 0.0
    last_processed = -math.inf
    for t in range(odom.shape[0]):
        stamp = float(stamps[t])
        if t > 0:
            delta = relative(odom[t - 1], odom[t])
            linear += float(math.hypot(delta[0], delta[1]))
            angular += abs(float(delta[2]))
        due = (
            not out
            or MOTION_GATE(linear, cfg.linear_update)
            or MOTION_GATE(angular, cfg.angular_update)
            or (
                cfg.temporal_update >= 0
                and TEMPORAL_GATE(stamp - last_processed, cfg.temporal_update)
            )
        )
        if due:
            out.append(t)
            linear = angular = 0.0
            last_processed = stamp
    return np.asarray(out, dtype=np.int64)
