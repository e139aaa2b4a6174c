"""``processed_frames`` selects exactly the scans ``RBPF.run`` processes.

On a short simulated Turtlebot3 run under several gate settings, and on synthetic logs whose
accumulated motion (or elapsed time) lands exactly on a threshold, where ``>=`` and ``>`` differ:
if the filter's comparison changes, these fail until ``gate.MOTION_GATE`` / ``TEMPORAL_GATE``
follow it.
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest
from conftest import simulated

from slam_ann.geometry import relative
from slam_ann.io.log import LaserInfo, ScanLog
from slam_ann.rbpf import gate
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.gate import processed_frames
from slam_ann.rbpf.presets import slam_config

BEAMS = 36


def filter_frames(log: ScanLog, cfg: GMappingConfig) -> list[int]:
    """Frames the filter itself processed (its per-scan records)."""
    result = RBPF(cfg, log.laser, log.angles, trials=1, seed=0).run(log)
    return [r.frame for r in result.records]


def slam_cfg(**kw) -> GMappingConfig:
    """configs/slam/lds01.yaml, 2 particles (the gate does not depend on them), overridden."""
    return slam_config("lds01", particles=2, **kw)


def synthetic_log(odom: np.ndarray, stamps: np.ndarray) -> ScanLog:
    """A log of ``BEAMS`` beams, every reading 2 m (a round room), at the given odometry."""
    T = len(stamps)
    angles = np.linspace(-math.pi, math.pi, BEAMS, endpoint=False)
    return ScanLog(
        stamps=np.asarray(stamps, dtype=np.float64),
        ranges=np.full((T, BEAMS), 2.0, dtype=np.float32),
        angles=angles,
        odom=np.asarray(odom, dtype=np.float64),
        laser=LaserInfo(range_min=0.1, range_max=3.5),
    )


@pytest.mark.parametrize(
    "gates",
    [
        {},  # configs/slam/lds01.yaml as shipped
        {"linear_update": 0.1, "angular_update": 0.2},
        {"linear_update": 0.3, "angular_update": 10.0, "temporal_update": 1.0},
    ],
)
def test_gate_selects_the_filters_frames_on_a_simulated_run(gates):
    log = simulated("gazebo", 30.0, 0, True).log
    cfg = slam_cfg(**gates)
    want = filter_frames(log, cfg)
    got = processed_frames(log.odom, log.stamps, cfg)
    assert got.tolist() == want
    assert 1 < len(want) < log.num_scans  # the gate did skip and keep scans


def test_motion_on_the_threshold_is_processed_as_the_filter_does():
    # 0.25 m steps straight along x (yaw 0): relative() and hypot are exact, so the accumulated
    # translation is exactly 0.5 m = linear_update every second reading. OpenSLAM's gate is
    # "more than" (gridslamprocessor.cpp: m_linearDistance > m_linearThresholdDistance), so
    # 0.5 m waits and 0.75 m goes: every third reading.
    T = 9
    odom = np.zeros((T, 3))
    odom[:, 0] = 0.25 * np.arange(T)
    log = synthetic_log(odom, 0.2 * np.arange(T))
    cfg = slam_cfg(linear_update=0.5, angular_update=10.0, temporal_update=-1.0)
    assert processed_frames(log.odom, log.stamps, cfg).tolist() == [0, 3, 6]
    assert filter_frames(log, cfg) == [0, 3, 6]


def test_rotation_on_the_threshold_is_processed_as_the_filter_does():
    # Turning on the spot by 0.125 rad per reading; angular_update is set to exactly what two
    # readings accumulate (wrap_angle may round it), so ">" fires every third reading.
    T = 9
    odom = np.zeros((T, 3))
    odom[:, 2] = 0.125 * np.arange(T)
    two = abs(float(relative(odom[0], odom[1])[2])) + abs(float(relative(odom[1], odom[2])[2]))
    log = synthetic_log(odom, 0.2 * np.arange(T))
    cfg = slam_cfg(linear_update=10.0, angular_update=two, temporal_update=-1.0)
    want = filter_frames(log, cfg)
    assert processed_frames(log.odom, log.stamps, cfg).tolist() == want
    assert want[:3] == [0, 3, 6]


def test_time_on_the_threshold_waits_as_the_filter_does():
    # Standing still, a scan every 0.5 s, temporal_update 1.0 s: exactly 1.0 s is not "more
    # than", so the filter processes every third scan (1.5 s apart).
    T = 10
    log = synthetic_log(np.zeros((T, 3)), 0.5 * np.arange(T))
    cfg = slam_cfg(linear_update=10.0, angular_update=10.0, temporal_update=1.0)
    assert processed_frames(log.odom, log.stamps, cfg).tolist() == [0, 3, 6, 9]
    assert filter_frames(log, cfg) == [0, 3, 6, 9]


def test_the_comparison_comes_from_one_place(monkeypatch):
    # The boundary logs above can tell ">=" from ">": switching the module constant changes the
    # selection of both the gate function and the filter (which compares with the same constant).
    T = 9
    odom = np.zeros((T, 3))
    odom[:, 0] = 0.25 * np.arange(T)
    cfg = slam_cfg(linear_update=0.5, angular_update=10.0, temporal_update=-1.0)
    monkeypatch.setattr(gate, "MOTION_GATE", operator.ge)
    assert processed_frames(odom, 0.2 * np.arange(T), cfg).tolist() == [0, 2, 4, 6, 8]
    assert filter_frames(synthetic_log(odom, 0.2 * np.arange(T)), cfg) == [0, 2, 4, 6, 8]


def test_with_zero_thresholds_only_moving_scans_are_processed():
    # linear_update = angular_update = 0 (every scan): a stationary stretch adds nothing, and
    # "0 > 0" is false, so only the first scan and the scans after motion are processed.
    odom = np.zeros((8, 3))
    odom[4:, 0] = 0.1 * np.arange(1, 5)
    log = synthetic_log(odom, 0.2 * np.arange(8))
    cfg = slam_cfg(linear_update=0.0, angular_update=0.0, temporal_update=-1.0)
    assert processed_frames(log.odom, log.stamps, cfg).tolist() == [0, 4, 5, 6, 7]
    assert filter_frames(log, cfg) == [0, 4, 5, 6, 7]
