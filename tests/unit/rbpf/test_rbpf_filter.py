import dataclasses
import math

import numpy as np
import pytest
import torch
from conftest import simulated

from slam_ann.errors import ConfigError, LogFormatError, ShapeError, SlamAnnError
from slam_ann.eval.groundtruth import map_from_poses
from slam_ann.io.log import ScanLog
from slam_ann.rbpf.config import GMappingConfig, OnOutside, UnseenEndpoints
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.scan import prepare_scan

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)


def small_cfg(**kw) -> GMappingConfig:
    return GMappingConfig(**{**LDS, "particles": 4, **kw})


def test_likelihood_ranks_the_true_pose_above_shifted_ones(tb3_run):
    log = tb3_run.log
    # Map the first 300 scans at their true poses, then score scan 320 around its true pose.
    cfg = small_cfg()
    mapping = dataclasses.replace(
        cfg,
        particles=1,
        srr=0,
        srt=0,
        str=0,
        stt=0,
        linear_update=0,
        angular_update=0,
        minimum_score=math.inf,
    )
    f = RBPF(mapping, log.laser, log.angles)
    sub = dataclasses.replace(log.select(slice(0, 300)), odom=log.gt_poses[:300])
    f.run(sub)
    t = 320
    scan = prepare_scan(log.ranges[t], log.angles, log.laser, cfg)
    true = torch.tensor(log.gt_poses[t])
    shifts = [(0.1, 0, 0), (-0.1, 0, 0), (0, 0.1, 0), (0, -0.1, 0), (0, 0, 0.05), (0, 0, -0.05)]
    poses = torch.stack([true] + [true + torch.tensor(s, dtype=torch.float64) for s in shifts])
    ll = f.kernels.score(
        f.state.maps,
        torch.zeros(len(poses), dtype=torch.int64),
        poses,
        scan.match_points,
        loglik=True,
    )
    assert torch.all(ll[0] > ll[1:])


def test_batched_trials_equal_separate_runs(tb3_run):
    log = tb3_run.log.select(slice(0, 250))
    cfg = small_cfg()
    batch = RBPF(cfg, log.laser, log.angles, trials=3, seed=10).run(log)
    for k in range(3):
        single = RBPF(cfg, log.laser, log.angles, trials=1, seed=10 + k).run(log)
        np.testing.assert_allclose(
            batch.trajectories[k].poses, single.trajectories[0].poses, atol=1e-9
        )
        np.testing.assert_array_equal(
            np.isnan(batch.maps[k].occupancy), np.isnan(single.maps[0].occupancy)
        )
        np.testing.assert_allclose(
            np.nan_to_num(batch.maps[k].occupancy), np.nan_to_num(single.maps[0].occupancy)
        )


@pytest.mark.parametrize("backend", ["native", "torch"])
def test_same_seed_same_map_bit_for_bit(tb3_run, backend):
    from slam_ann.rbpf import native

    if backend == "native" and native.load() is None:
        pytest.skip("no C compiler for the native kernels")
    log = tb3_run.log.select(slice(0, 200))
    a = RBPF(small_cfg(), log.laser, log.angles, seed=3, backend=backend)
    b = RBPF(small_cfg(), log.laser, log.angles, seed=3, backend=backend)
    a.run(log), b.run(log)
    maps_a, maps_b = a.state.maps, b.state.maps
    for p in range(maps_a.maps):
        assert torch.equal(maps_a.map_tiles(p), maps_b.map_tiles(p))
    assert torch.equal(a.state.poses, b.state.poses)
    c = RBPF(small_cfg(), log.laser, log.angles, seed=4, backend=backend)
    c.run(log)
    assert not torch.equal(a.state.poses, c.state.poses)


def test_scans_are_processed_only_after_enough_motion(tb3_run):
    log = tb3_run.log.select(slice(0, 300))
    res = RBPF(small_cfg(linear_update=0.5, angular_update=10.0), log.laser, log.angles).run(log)
    frames = [r.frame for r in res.records]
    assert frames[0] == 0
    odo = log.odom
    for a, b in zip(frames, frames[1:], strict=False):
        steps = np.hypot(*np.diff(odo[a : b + 1, :2], axis=0).T)
        assert steps.sum() >= 0.5 - 1e-9 and steps[:-1].sum() < 0.5


def test_a_map_too_small_grows_or_fails_clearly(tb3_run):
    log = tb3_run.log.select(slice(0, 150))
    x, y = log.odom[0, :2]
    tiny = dict(xmin=x - 0.5, ymin=y - 0.5, xmax=x + 0.5, ymax=y + 0.5)
    grown = RBPF(small_cfg(**tiny), log.laser, log.angles).run(log)
    xmin, xmax, ymin, ymax = grown.grid.extent
    assert xmin < x - 3.0 and xmax > x + 3.0 and ymin < y - 3.0 and ymax > y + 3.0
    with pytest.raises(SlamAnnError, match="on_outside=error"):
        RBPF(small_cfg(**tiny, on_outside=OnOutside.error), log.laser, log.angles).run(log)


def test_bad_input_is_refused(tb3_run):
    log = tb3_run.log
    with pytest.raises(ConfigError, match="particles"):
        GMappingConfig(particles=0)
    with pytest.raises(ConfigError, match="trials"):
        RBPF(small_cfg(), log.laser, log.angles, trials=0)
    with pytest.raises(ShapeError, match="beams"):
        RBPF(small_cfg(), log.laser, log.angles[:100]).run(log)
    with pytest.raises(LogFormatError, match="no scans"):
        ScanLog(np.zeros(0), np.zeros((0, 360)), log.angles, np.zeros((0, 3)), log.laser)
    with pytest.raises(LogFormatError, match="odometry"):
        ScanLog(log.stamps[:2], log.ranges[:2], log.angles, np.full((2, 3), np.nan), log.laser)
    with pytest.raises(ConfigError, match="device"):
        RBPF(small_cfg(), log.laser, log.angles, device="tpu")


def test_deskew_undoes_a_spinning_heads_rotation():
    # A robot turning at 1 rad/s with a 0.2 s revolution: beam b is taken b/360 * 0.2 s later.
    # De-skewed endpoints equal those of an instantaneous scan from the stamp pose.
    from slam_ann.io.log import LaserInfo

    cfg = GMappingConfig(max_range=10, max_urange=10, deskew=True)
    angles = np.deg2rad(np.arange(360.0))
    omega, dt = 1.0, 0.2 / 360
    laser = LaserInfo(0.1, 10.0, time_increment=dt, scan_time=0.2)
    # A circular room of radius 3 m around the robot's axis: every beam reads 3.0 m.
    ranges = np.full(360, 3.0)
    scan = prepare_scan(ranges, angles, laser, cfg, velocity=np.array([0.0, 0.0, omega]))
    seen = np.arctan2(scan.hit_points[:, 1].numpy(), scan.hit_points[:, 0].numpy())
    expect = angles + omega * dt * np.arange(360)
    err = np.angle(np.exp(1j * (seen - expect)))
    assert np.abs(err).max() < 1e-5
    still = prepare_scan(
        ranges,
        angles,
        laser,
        dataclasses.replace(cfg, deskew=False),
        velocity=np.array([0.0, 0.0, omega]),
    )
    seen0 = np.arctan2(still.hit_points[:, 1].numpy(), still.hit_points[:, 0].numpy())
    assert np.abs(np.angle(np.exp(1j * (seen0 - angles)))).max() < 1e-5


def test_map_from_true_poses_is_the_perfect_mapping_reference():
    run = simulated("gazebo", 60.0, 0, False)
    cfg = small_cfg(particles=1)
    m = map_from_poses(run.log, run.log.gt_poses, cfg)
    occ = m.occupancy
    # Every occupied cell of the noise-free map holds a wall: near a world segment.
    ys, xs = np.nonzero(occ == 1)
    cx, cy = m.grid.cell_to_world(xs, ys)
    seg = run.world.segments
    a, b = seg[:, :2], seg[:, 2:]
    p = np.stack([cx, cy], 1)[:, None, :]
    t = np.clip(((p - a) * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1), 0, 1)
    d = np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1).min(1)
    c = run.world.circles  # exact cylinders (cx, cy, r)
    if len(c):
        dc = np.abs(np.linalg.norm(p - c[None, :, :2], axis=-1) - c[None, :, 2]).min(1)
        d = np.minimum(d, dc)
    # A cell holding a noise-free endpoint has its centre within half a diagonal of the surface.
    assert len(d) > 100 and d.max() < 0.05 * math.sqrt(2) / 2 + 1e-6


@pytest.mark.parametrize(
    "options",
    [{}, {"unseen_endpoints": UnseenEndpoints.skip, "motion_prior": 1.0}],
    ids=["gmapping", "lds01_rules"],
)
def test_the_gpu_program_run_on_the_cpu_gives_the_cpu_programs_result(tb3_run, options):
    # CUDA runs the tensor programs with a masked, fixed-budget hill climb (no host sync); the
    # CPU tensor path drops converged particles instead. Same numbers either way, also with the
    # per-particle beam masks and motion prior that must follow each particle through the climb.
    log = tb3_run.log.select(slice(0, 60))
    cfg = small_cfg(max_rounds=12, **options)
    a = RBPF(cfg, log.laser, log.angles, trials=2, seed=5, backend="torch")
    b = RBPF(cfg, log.laser, log.angles, trials=2, seed=5, backend="torch")
    assert a.kernels.compact
    b.kernels.compact = False
    ra, rb = a.run(log), b.run(log)
    for k in range(2):
        np.testing.assert_array_equal(ra.trajectories[k].poses, rb.trajectories[k].poses)
        np.testing.assert_array_equal(
            np.nan_to_num(ra.maps[k].occupancy, nan=-1), np.nan_to_num(rb.maps[k].occupancy, nan=-1)
        )
    assert [r.rounds for r in ra.records] == [r.rounds for r in rb.records]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_odometry_is_refused_before_any_kernel(tb3_run, bad):
    log = tb3_run.log
    f = RBPF(small_cfg(), log.laser, log.angles)
    f.step(log.ranges[0], log.odom[0], float(log.stamps[0]))
    odom = log.odom[1].copy()
    odom[1] = bad
    with pytest.raises(LogFormatError, match=r"reading 1 .*odometry must be 3 finite numbers") as e:
        f.step(log.ranges[1], odom, float(log.stamps[1]))
    assert "\n" not in str(e.value)
    # The filter is untouched: the bad reading is not counted and the next good one goes on.
    assert f.readings == 1
    f.step(log.ranges[2], log.odom[2], float(log.stamps[2]))
    assert f.readings == 2 and np.isfinite(f.state.poses.numpy()).all()
