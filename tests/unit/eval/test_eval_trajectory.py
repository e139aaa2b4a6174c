"""ATE / RPE / relations, timestamp matching, reference interpolation and the readers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from slam_ann.errors import DataError, LogFormatError
from slam_ann.eval.trajectory_metrics import (
    AteResult,
    RelativeError,
    align_se2,
    ate,
    interpolate_reference,
    match_by_timestamp,
    relations_error,
    rpe,
)
from slam_ann.geometry import compose, inverse
from slam_ann.io.reference import read_reference_table, read_reference_trajectory, read_relations
from slam_ann.trajectory import Trajectory

# ../shared relative to the repository root (tests/unit/eval/ -> parents[3]), as on every checkout.
REPO = Path(__file__).resolve().parents[3]
CSAIL_REFERENCE = REPO.parent / "shared" / "datasets" / "mit-csail-reference.txt"


def _loop(n: int = 400) -> Trajectory:
    # A rounded figure: x = 5 cos(u), y = 3 sin(2u), heading along the path; 0.2 s apart.
    u = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x, y = 5 * np.cos(u), 3 * np.sin(2 * u)
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return Trajectory(0.2 * np.arange(n), np.stack([x, y, yaw], axis=1))


def test_match_by_timestamp_nearest_within_max_dt():
    ie, ir = match_by_timestamp(
        np.array([0.04, 0.96, 1.5, 3.06, 5.0]), np.array([0, 1, 2, 3.0]), 0.05
    )
    assert ie.tolist() == [0, 1] and ir.tolist() == [0, 1]
    ie, ir = match_by_timestamp(np.array([1.52, 2.49]), np.array([1.0, 1.5, 2.0, 2.5]), 0.05)
    assert ir.tolist() == [1, 3]


def test_align_se2_recovers_transform():
    ref = _loop(50).poses
    t = np.array([2.0, -1.0, 0.7])
    est = compose(np.broadcast_to(inverse(t), ref.shape), ref)  # ref = t ⊕ est
    np.testing.assert_allclose(align_se2(est, ref), t, atol=1e-12)


def test_ate_exact_offset_and_noise():
    ref = _loop()
    offset = np.array([3.0, -2.0, 0.9])
    est_exact = compose(np.broadcast_to(inverse(offset), ref.poses.shape), ref.poses)
    r0 = ate(Trajectory(ref.stamps, est_exact), ref)
    assert r0.rmse < 1e-9 and r0.n_matched == 400
    np.testing.assert_allclose(r0.alignment, offset, atol=1e-9)

    sigma = 0.05
    rng = np.random.default_rng(7)
    noisy = est_exact.copy()
    noisy[:, :2] += rng.normal(0.0, sigma, size=(400, 2))
    est = Trajectory(ref.stamps + 0.01, noisy)  # within max_dt of the reference stamps
    r = ate(est, ref, max_dt=0.05)
    # E[err^2] = 2 sigma^2 (minus 3 of 800 degrees of freedom fitted); RMSE^2 is a mean of 400
    # chi^2_2 / 2 draws (relative std 1/sqrt(400) = 5 %), so RMSE has ~2.5 % std: allow 3 std.
    expected = math.sqrt(2) * sigma
    assert abs(r.rmse - expected) / expected < 0.075
    unaligned = ate(est, ref, align="none")
    assert unaligned.rmse > 1.0
    first = ate(est, ref, align="first")
    assert r.rmse <= first.rmse < 1.0  # least squares is the best rigid fit
    assert AteResult.from_json(r.to_json()) == r


def test_ate_no_match_raises():
    ref = _loop(10)
    est = Trajectory(ref.stamps + 0.07, ref.poses)
    with pytest.raises(DataError, match="max_dt"):
        ate(est, ref, max_dt=0.05)


def test_interpolate_reference_with_odometry_is_exact_for_exact_odometry():
    truth = _loop()
    ref = Trajectory(truth.stamps[::5], truth.poses[::5])  # every fifth pose only
    # Odometry in its own frame (drifted start), same increments as the truth.
    odo_frame = np.array([10.0, 4.0, -1.1])
    odo = Trajectory(
        truth.stamps, compose(np.broadcast_to(odo_frame, truth.poses.shape), truth.poses)
    )
    for mode in ("previous", "nearest"):
        valid, poses = interpolate_reference(ref, truth.stamps, odo, 0.05, mode)
        assert valid[:396].all()  # up to the last reference pose (index 395) + max_dt
        np.testing.assert_allclose(poses[valid][:, :2], truth.poses[valid][:, :2], atol=1e-9)
    # Without interpolation only the exact reference stamps match; with it, all of them.
    assert ate(truth, ref).n_matched == 80
    r = ate(truth, ref, interpolate_reference=True, odometry=odo)
    assert r.n_matched == 396 and r.rmse < 1e-9
    # Linear interpolation without odometry: matches Trajectory.at inside the reference span.
    valid, lin = interpolate_reference(ref, truth.stamps[:396])
    np.testing.assert_allclose(lin, ref.at(truth.stamps[:396]), atol=1e-12)


def test_rpe_frames_and_metres():
    n = 11
    ref = Trajectory(np.arange(n, dtype=float), np.c_[np.arange(n), np.zeros(n), np.zeros(n)])
    est = Trajectory(ref.stamps, np.c_[1.1 * np.arange(n), np.zeros(n), np.zeros(n)])
    r1 = rpe(est, ref, delta=1, unit="frames")
    assert r1.n == 10 and r1.trans_mean == pytest.approx(0.1) and r1.trans_std < 1e-12
    r2 = rpe(est, ref, delta=2.0, unit="m")
    assert r2.n == 9 and r2.trans_mean == pytest.approx(0.2) and r2.rot_max_deg == 0.0
    rot_ref = Trajectory(ref.stamps, np.c_[np.zeros(n), np.zeros(n), np.radians(10 * np.arange(n))])
    rot_est = Trajectory(ref.stamps, np.c_[np.zeros(n), np.zeros(n), np.radians(11 * np.arange(n))])
    rr = rpe(rot_est, rot_ref, delta=1, unit="frames")
    assert rr.rot_mean_deg == pytest.approx(1.0) and rr.trans_max < 1e-12
    assert RelativeError.from_json(rr.to_json()) == rr


def test_relations_error_by_hand(tmp_path):
    f = tmp_path / "toy.relations"
    f.write_text(
        "# t1 t2 x y z roll pitch yaw\n"
        "0 1 1 0 0 0 0 0\n"
        f"1 2 0 1 0 0 0 {math.pi / 2!r}\n"
        "2 5 0 0 0 0 0 0\n"  # t2 = 5 has no estimate pose: skipped
    )
    rel = read_relations(f)
    assert len(rel) == 3
    est = Trajectory(
        np.array([0.0, 1.0, 2.0]), np.array([[0, 0, 0], [1.1, 0, 0], [1.1, 1, math.pi / 2 + 0.01]])
    )
    r = relations_error(est, rel)
    # relation 1: est displacement (1.1, 0, 0) vs (1, 0, 0): 0.1 m, 0 deg
    # relation 2: est (0, 1, pi/2 + 0.01) vs (0, 1, pi/2): 0 m, 0.01 rad = 0.5730 deg
    assert (r.n, r.n_skipped) == (2, 1)
    assert r.trans_mean == pytest.approx(0.05) and r.trans_std == pytest.approx(0.05)
    assert r.rot_mean_deg == pytest.approx(math.degrees(0.01) / 2)
    assert r.trans_sq_mean == pytest.approx(0.005)


def test_readers_reject_bad_lines(tmp_path):
    f = tmp_path / "bad.relations"
    f.write_text("0 1 1 0 0 0 0 0\n1 2 0 1 0 0\n")
    with pytest.raises(LogFormatError, match=r"bad.relations:2"):
        read_relations(f)
    g = tmp_path / "ref.txt"
    g.write_text("# comment\n1.0 0 0 0 5\n0.5 1 0 0 6\n")
    with pytest.raises(LogFormatError, match=r"ref.txt:3: reference timestamps must increase"):
        read_reference_trajectory(g)


def test_reference_table(tmp_path):
    g = tmp_path / "ref.txt"
    g.write_text("# t x y theta raw_index\n10.0 0.1 0.2 0.3 61\n10.5 0.4 0.5 -3.0 64\n")
    traj, idx = read_reference_table(g)
    np.testing.assert_allclose(traj.poses, [[0.1, 0.2, 0.3], [0.4, 0.5, -3.0]])
    assert idx.tolist() == [61, 64] and traj.stamps.tolist() == [10.0, 10.5]


@pytest.mark.skipif(not CSAIL_REFERENCE.is_file(), reason=f"needs {CSAIL_REFERENCE} (not present)")
def test_csail_reference_reads():
    traj, idx = read_reference_table(CSAIL_REFERENCE)
    assert len(traj) == 406 and idx[0] == 61
    assert traj.stamps[0] == pytest.approx(1134864642.914187)
