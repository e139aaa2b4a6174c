"""Laser-odometry lag estimation (``time_offset: auto``, slam_ann.sync.lag)."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.geometry import interpolate_poses
from slam_ann.io.carmen import read_carmen
from slam_ann.io.config import InputConfig
from slam_ann.sync.lag import LagOptions, estimate_time_offset
from slam_ann.sync.offset import parse_time_offset

REPO = Path(__file__).resolve().parents[3]
CSAIL_FULL = REPO.parent / "shared" / "datasets" / "mit-csail.clf.gz"

# Tolerance for recovering an injected lag from synthetic logs. Measured over seeds 0-9 at lags
# -0.12, 0 and +0.07 s: mean error below 0.0002 s, std 0.0008 s (CARMEN-like: odometry only at the
# 5 Hz scans) and 0.0003 s (bag-like: 30 Hz odometry), largest 0.0018 s. Half the candidate step
# (0.005 s) is over 6 std of that: a miss beyond it means the parabolic refinement picked the
# wrong candidate, not noise.
SYNTHETIC_TOL_S = 0.5 * LagOptions().step_s


def _box(cx, cy, w, h):
    x0, x1, y0, y1 = cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


# a 10 x 8 m room with three boxes: segments (x0, y0, x1, y1), m
SEGMENTS = np.array(
    _box(0, 0, 10, 8) + _box(2.5, 1.5, 1.0, 0.6) + _box(-3, -2, 0.8, 1.4) + _box(-1.5, 2.6, 2, 0.4)
)


def true_pose(t):
    """(..., 3) pose at times t: the yaw rate 0.8 sin(2 pi t / 6) + 0.4 sin(2 pi t / 2.3 + 1)
    rad/s (integrated in closed form: it changes all the time, which is what shows a lag) while
    the robot sways through the room."""
    t = np.asarray(t, float)
    yaw = 0.8 * 6 / (2 * math.pi) * (1 - np.cos(2 * math.pi * t / 6))
    yaw += 0.4 * 2.3 / (2 * math.pi) * (math.cos(1.0) - np.cos(2 * math.pi * t / 2.3 + 1.0))
    x = 0.6 * np.sin(2 * math.pi * t / 20.0) - 0.5
    y = 0.4 * np.sin(2 * math.pi * t / 13.0)
    return np.stack([x, y, yaw], -1)


def raycast(poses, angles):
    """Ranges (T, B) from poses (T, 3) or per-beam poses (T, B, 3) against SEGMENTS."""
    if poses.ndim == 2:
        poses = np.broadcast_to(poses[:, None, :], (len(poses), len(angles), 3))
    ox, oy = poses[..., 0, None], poses[..., 1, None]
    th = poses[..., 2, None] + angles[None, :, None]
    dx, dy = np.cos(th), np.sin(th)
    x0, y0, x1, y1 = (SEGMENTS[None, None, :, i] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - ox) * ey - (y0 - oy) * ex) / den
        u = ((x0 - ox) * dy - (y0 - oy) * dx) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    return np.where(hit, t, np.inf).min(axis=2)


def synthetic(lag, seed, beams=181, fov=math.pi, odom_rate=None, time_increment=0.0, T=600):
    """A 5 Hz log whose odometry lags by ``lag`` (the pose of scan t is the odometry at
    stamps[t] + lag): stamps (T,), ranges (T, B), angles (B,), odom stamps (M,), odom (M, 3)."""
    rng = np.random.default_rng(seed)
    stamps = 1.0 + np.arange(T) / 5.0 + rng.uniform(-0.01, 0.01, T)
    angles = np.linspace(-fov / 2, fov / 2, beams, endpoint=fov < 2 * math.pi)
    beam_t = stamps[:, None] + np.arange(beams)[None, :] * time_increment
    ranges = raycast(true_pose(beam_t), angles) + rng.normal(0.0, 0.01, (T, beams))
    o_st = stamps if odom_rate is None else np.arange(0.0, stamps[-1] + 2.0, 1.0 / odom_rate)
    return stamps, ranges, angles, o_st, true_pose(o_st - lag)


@pytest.mark.parametrize("lag", [-0.12, 0.0, 0.07])
@pytest.mark.parametrize(
    "kind",
    [
        "carmen",  # 180 deg, odometry only at the scans (as a FLASER line)
        "bag",  # 360 deg, 30 Hz odometry
    ],
)
def test_injected_lag_is_recovered(kind, lag):
    kw = {} if kind == "carmen" else {"beams": 360, "fov": 2 * math.pi, "odom_rate": 30.0}
    stamps, ranges, angles, o_st, odom = synthetic(lag, seed=3, **kw)
    est = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2])
    assert not est.at_bound
    assert abs(est.best_s - lag) <= SYNTHETIC_TOL_S, est
    # a lag is applied, no lag is not (the significance rule, see test_significance_rule)
    assert est.applied == (lag != 0.0) and (est.fallback is None) == est.applied
    assert est.value_s == (est.best_s if est.applied else 0.0)
    assert est.cost_best < est.cost_zero or lag == 0.0
    assert est.informative_pairs > 500 and len(est.window_s_values) == 2


@pytest.mark.parametrize("kind", ["carmen", "bag"])
def test_significance_rule(kind, caplog):
    # |estimate| > z * standard error applies it; the standard error is the block bootstrap's and
    # LagOptions.systematic_s in quadrature, so on these noise-free synthetic logs about 0.0125 s
    kw = {} if kind == "carmen" else {"beams": 360, "fov": 2 * math.pi, "odom_rate": 30.0}
    opts = LagOptions()
    for seed in (0, 1):
        stamps, ranges, angles, o_st, odom = synthetic(0.0, seed=seed, **kw)
        with caplog.at_level(logging.INFO, logger="slam_ann.sync"):
            flat = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2])
        assert not flat.applied and flat.value_s == 0.0
        assert abs(flat.best_s) <= SYNTHETIC_TOL_S and flat.blocks >= opts.min_blocks
        assert opts.systematic_s <= flat.standard_error_s < 2 * opts.systematic_s
        assert flat.bootstrap_error_s <= flat.standard_error_s
        assert "standard errors" in flat.fallback and "using 0.0 s" in caplog.text
        meta = flat.to_meta()
        assert meta["applied"] is False and meta["value_s"] == 0.0 and meta["best_s"] is not None
        json.dumps(meta, allow_nan=False)
        stamps, ranges, angles, o_st, odom = synthetic(-0.12, seed=seed, **kw)
        lagged = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2])
        assert lagged.applied and lagged.fallback is None and lagged.value_s == lagged.best_s
        assert abs(lagged.value_s + 0.12) <= SYNTHETIC_TOL_S
        assert abs(lagged.best_s) > opts.z * lagged.standard_error_s
    # the same log gives the same record (seeded bootstrap), and the knobs act as documented
    again = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2])
    assert again.standard_error_s == lagged.standard_error_s
    strict = LagOptions(z=lagged.best_s / -lagged.standard_error_s + 0.1)
    no = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2], None, strict)
    assert not no.applied and no.value_s == 0.0 and no.best_s == lagged.best_s
    few = LagOptions(min_blocks=lagged.blocks + 1)
    no = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2], None, few)
    assert not no.applied and "min_blocks" in no.fallback


def test_spinning_head_is_timed_at_its_mid_sweep():
    # beam b taken b * dt after the stamp (an LDS-01 sweeps 360 deg in 0.2 s): the scans' rotation
    # refers to the mean time of their segments; without the beam times the estimate is off by
    # ~0.1 s, with them by +0.0014..+0.0025 s over seeds 0-4 (inside SYNTHETIC_TOL_S)
    dt = 0.2 / 360
    stamps, ranges, angles, o_st, odom = synthetic(
        0.0, seed=5, beams=360, fov=2 * math.pi, odom_rate=30.0, time_increment=dt
    )
    beam_times = np.arange(360) * dt
    est = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2], beam_times)
    assert abs(est.value_s) <= SYNTHETIC_TOL_S, est
    naive = estimate_time_offset(stamps, ranges, ranges > 0, angles, o_st, odom[:, 2])
    assert naive.value_s == pytest.approx(0.5 * beam_times[-1], abs=0.02)


def test_no_rotation_falls_back_to_zero_with_a_warning(caplog):
    T = 200
    stamps = np.arange(T) * 0.2
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    poses = np.stack([np.linspace(-3, 3, T), np.zeros(T), np.zeros(T)], -1)  # straight, no turn
    ranges = raycast(poses, angles)
    with caplog.at_level(logging.WARNING, logger="slam_ann.sync"):
        est = estimate_time_offset(stamps, ranges, ranges > 0, angles, stamps + 0.1, poses[:, 2])
    assert est.value_s == 0.0 and est.best_s is None and not est.applied
    assert "rotation rate changes" in est.fallback and "using 0.0 s" in caplog.text
    json.dumps(est.to_meta(), allow_nan=False)  # no NaN in what lands in slam.json


def _write_carmen(path: Path, stamps, ranges, odom) -> None:
    lines = ["# synthetic log: odometry lags by a known offset"]
    for s, r, p in zip(stamps, ranges, odom, strict=True):
        rr = " ".join(f"{v:.3f}" for v in np.where(np.isfinite(r), r, 81.91))
        pose = f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"
        lines.append(f"FLASER {len(r)} {rr} {pose} {pose} {s:.6f} synth {s:.6f}")
    path.write_text("\n".join(lines) + "\n")


def test_carmen_reader_estimates_applies_and_records_the_lag(tmp_path, caplog):
    lag = -0.12  # as the CSAIL log: the pose of scan t is the odometry 0.12 s earlier
    stamps, ranges, _, _, odom = synthetic(lag, seed=1)
    path = tmp_path / "synthetic.clf"
    _write_carmen(path, stamps, ranges, odom)
    with caplog.at_level(logging.INFO, logger="slam_ann.sync"):
        log = read_carmen(path, time_offset="auto")
    meta = log.meta["time_offset"]
    assert meta["mode"] == "auto" and abs(meta["value_s"] - lag) <= SYNTHETIC_TOL_S
    assert meta["applied"] and meta["value_s"] == meta["best_s"]
    assert "time_offset=auto" in caplog.text and str(path) in caplog.text
    # the odometry is the raw stream re-interpolated at the estimate (the FLASER poses as written)
    raw = read_carmen(path, time_offset=0.0)
    rel = raw.stamps - raw.stamps[0]
    np.testing.assert_allclose(log.odom, interpolate_poses(rel, raw.odom, rel + meta["value_s"]))
    assert raw.meta["time_offset"] == {"mode": "fixed", "value_s": 0.0}
    fixed = read_carmen(path, time_offset=-0.1)
    assert fixed.meta["time_offset"] == {"mode": "fixed", "value_s": -0.1}


def test_csail_slice_lag(data_dir):
    # the first 64 s of the CSAIL log; the full log's seven 60-s windows estimate -0.111..-0.141 s
    log = read_carmen(data_dir / "mit-csail-300.clf.gz", time_offset="auto")
    meta = log.meta["time_offset"]
    assert meta["fallback"] is None and meta["applied"]  # -0.141 s, standard error 0.015 s
    assert -0.16 <= meta["value_s"] <= -0.10, meta


def test_full_csail_log_lag_is_a_tenth_of_a_second():
    if not CSAIL_FULL.is_file():
        pytest.skip(f"{CSAIL_FULL.name} not found at {CSAIL_FULL}")
    log = read_carmen(CSAIL_FULL, time_offset="auto")
    meta = log.meta["time_offset"]
    # issue 11: 0.1 s +- 0.03 s, odometry earlier than the scan (negative in our sign)
    assert -0.13 <= meta["value_s"] <= -0.07, meta
    # significant: -0.127 s against a standard error of 0.013 s (bootstrap 0.004 s)
    assert meta["applied"] and abs(meta["best_s"]) > 3 * meta["standard_error_s"]
    assert meta["window_mad_s"] < 0.02 and meta["seconds"] < 5.0


def test_time_offset_config_values():
    assert InputConfig().time_offset == "auto"
    assert InputConfig(time_offset=-0.1).time_offset == -0.1
    assert InputConfig(time_offset="0.05").time_offset == 0.05
    assert parse_time_offset("AUTO") == "auto"
    for bad in ("autp", "nan", True, None, math.inf):
        with pytest.raises(ConfigError, match=r"input_opts\.time_offset .*got"):
            InputConfig(time_offset=bad)
    with pytest.raises(ConfigError, match=r"input_opts\.lag\.step_s"):
        LagOptions(step_s=0.0)
    for bad in ({"z": 0.0}, {"systematic_s": -0.01}, {"min_blocks": 2}, {"block_s": 0.0}):
        with pytest.raises(ConfigError, match=rf"input_opts\.lag\.{next(iter(bad))}"):
            LagOptions(**bad)


@pytest.mark.parametrize(("override", "expect"), [("0.0", 0.0), ("-0.1", -0.1), ("auto", "auto")])
def test_time_offset_command_line_override(override, expect):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from slam_ann.cli.common import to_object
    from slam_ann.cli.slam import SlamAppConfig  # noqa: F401 (registers the schema)

    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module="slam_ann_configs", version_base=None):
            for opts in ("default", "carmen"):
                cfg = compose(
                    config_name="slam_app",
                    overrides=[
                        "input=x.bag",
                        f"input_opts={opts}",
                        f"input_opts.time_offset={override}",
                    ],
                )
                assert to_object(cfg).input_opts.time_offset == expect
            cfg = compose(config_name="slam_app", overrides=["input=x.bag"])
            assert to_object(cfg).input_opts.time_offset == "auto"
    finally:
        GlobalHydra.instance().clear()


def test_slam_summary_carries_the_input_meta():
    from slam_ann.grid.spec import GridSpec
    from slam_ann.rbpf.result import SlamResult

    meta = {"format": "carmen", "time_offset": {"mode": "auto", "value_s": np.float64(-0.128)}}
    result = SlamResult(
        grid=GridSpec(0.0, 0.0, 0.05, 4, 4),
        trajectories=[],
        maps=[],
        best_particles=np.zeros(0, np.int64),
        records=[],
        timings={},
        readings=0,
        processed=0,
        wall_time=0.0,
        occ_thresh=0.25,
        input_meta=meta,
    )
    summary = json.loads(json.dumps(result.summary()))
    assert summary["input"]["time_offset"] == {"mode": "auto", "value_s": -0.128}
