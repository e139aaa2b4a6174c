"""What the filter must do, checked from outside its own bookkeeping: scan matching recovers a
known offset, ``lskip`` thins the matched beams, ``minimum_score`` falls back to odometry, and a
resampling moves poses, weight sums and maps together, resets the weights, and leaves an ancestry
the best particle's path follows. GMapping's behaviour: ../shared/GMAPPING.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import simulated

from slam_ann.geometry import wrap_angle
from slam_ann.grid.cells import field_table
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.rbpf import filter as filter_module
from slam_ann.rbpf import native
from slam_ann.rbpf.config import CountMode, GMappingConfig, MatchTarget
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import Kernels, NativeKernels
from slam_ann.rbpf.scan import prepare_scan

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)


def small_cfg(**kw) -> GMappingConfig:
    return GMappingConfig(**{**LDS, "particles": 4, **kw})


def kernel_pairs(cfg: GMappingConfig):
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    out = [Kernels(cfg, table, torch.device("cpu"), False)]
    lib = native.load()
    if lib is not None:
        out.append(NativeKernels(cfg, table, lib))
    return out


@pytest.mark.parametrize("count", list(CountMode))
@pytest.mark.parametrize("target", list(MatchTarget))
def test_scan_matching_recovers_a_known_offset(count, target):
    # A noise-free scan of turtlebot3_world builds the map at the true pose; matching the same
    # scan from a pose 3 cm / -2 cm / 1 deg off must come back. Tolerance from the cell: the
    # map quantises walls to cells (delta = 5 cm), so translation within half a cell, and the
    # angle within the angle half a cell subtends at the scan's median range.
    run = simulated("gazebo", 30.0, 0, False)
    log = run.log
    cfg = small_cfg(count=count, match_target=target, max_range=3.5, max_urange=3.5)
    frame = 40
    truth = run.gt_trajectory.poses[frame]
    scan = prepare_scan(log.ranges[frame], log.angles, log.laser, cfg)
    grid = GridSpec(truth[0] - 5.0, truth[1] - 5.0, cfg.delta, 200, 200)
    true_pose = torch.as_tensor(np.asarray(truth, dtype=np.float64)[None, :])
    offset = torch.tensor([[0.03, -0.02, math.radians(1.0)]], dtype=torch.float64)
    med = float(np.median(np.hypot(*scan.match_points.numpy().T)))
    found = []
    for kern in kernel_pairs(cfg):
        acc = target is MatchTarget.gmapping_mean
        maps = TileMaps(1, grid, torch.device("cpu"), accumulators=acc)
        for _ in range(3):
            maps.reserve(maps.tiles_per_map)
            kern.integrate(maps, true_pose, scan.free_points, scan.hit_points, 8, scan.free_beams)
        matched, score, _ = kern.scan_match(maps, true_pose + offset, scan.match_points)
        found.append(matched)
        err = (matched - true_pose)[0].numpy()
        assert math.hypot(err[0], err[1]) < 0.5 * cfg.delta, (type(kern).__name__, err)
        assert abs(wrap_angle(err[2])) < math.atan2(0.5 * cfg.delta, med), (type(kern), err)
        start = kern.score(maps, torch.zeros(1, dtype=torch.int64), true_pose + offset,
                           scan.match_points)  # fmt: skip
        assert float(score[0]) > float(start[0])
    # the C climb and the tensor program take the same moves
    assert all(torch.allclose(m, found[0], atol=1e-9) for m in found)


def test_lskip_matches_every_lskip_plus_one_th_beam_and_maps_them_all():
    log = simulated("gazebo", 30.0, 0, False).log
    r = log.ranges[10]
    full = prepare_scan(r, log.angles, log.laser, small_cfg(lskip=0))
    thin = prepare_scan(r, log.angles, log.laser, small_cfg(lskip=2))
    valid = np.isfinite(r) & (r > 0) & (r >= log.laser.range_min) & (r <= 3.5)
    want = np.flatnonzero(valid & (np.arange(len(r)) % 3 == 0))
    assert thin.match_points.shape[0] == len(want) < full.match_points.shape[0]
    # The kept beams are exactly the full scan's beams 0, 3, 6, ...
    full_idx = np.flatnonzero(valid)
    keep = np.isin(full_idx, want)
    assert torch.equal(thin.match_points, full.match_points[torch.from_numpy(keep)])
    # lskip thins matching only: every beam still enters the map.
    assert torch.equal(thin.free_points, full.free_points)
    assert torch.equal(thin.hit_points, full.hit_points)


def test_minimum_score_falls_back_to_odometry():
    # No motion noise, so a particle that never accepts a match sits exactly on the odometry;
    # with the default minimum_score the matches are taken and the path moves off it.
    log = simulated("lds01", 60.0, 0, True).log.select(slice(0, 250))
    quiet = dict(srr=0.0, srt=0.0, str=0.0, stt=0.0)
    never = RBPF(small_cfg(minimum_score=1e9, **quiet), log.laser, log.angles).run(log)
    assert all(float(r.accepted[0]) == 0.0 for r in never.records[1:])
    traj = never.trajectories[0]
    frames = [r.frame for r in never.records]
    np.testing.assert_allclose(traj.poses, log.odom[frames], atol=1e-9)
    taken = RBPF(small_cfg(**quiet), log.laser, log.angles).run(log)
    assert np.mean([float(r.accepted[0]) for r in taken.records[1:]]) > 0.5
    assert np.abs(taken.trajectories[0].poses[-1, :2] - log.odom[frames[-1], :2]).max() > 1e-4


class Capture:
    """Wraps the filter's resampling to record the state just before and after it."""

    def __init__(self, monkeypatch):
        self.events = []
        self.weights = []
        real_resample = RBPF._resample
        real_norm = filter_module.normalized_log_weights

        def resample(rbpf, log_wn, which, offsets):
            st = rbpf.state
            before = dict(
                poses=st.poses.clone(),
                weight_sums=st.weight_sums.clone(),
                log_weights=st.log_weights.clone(),
                tables=st.maps.table.clone(),
            )
            idx = real_resample(rbpf, log_wn, which, offsets)
            after = dict(tables=st.maps.table.clone(), refcount=st.maps.refcount.clone())
            self.events.append((before, which.clone(), idx.clone(), after))
            return idx

        def norm(log_w, gain):
            self.weights.append((log_w.clone(), gain))
            return real_norm(log_w, gain)

        monkeypatch.setattr(RBPF, "_resample", resample)
        monkeypatch.setattr(filter_module, "normalized_log_weights", norm)


def test_resampling_follows_gmappings_neff_rule(monkeypatch):
    # Neff recomputed here from the raw accumulated log-weights the filter normalises, with
    # GMapping's formula (w_i ~ exp(gain * (l_i - max l)), Neff = 1 / sum w_i^2): resampling
    # must happen exactly when Neff < resample_threshold * N.
    cap = Capture(monkeypatch)
    log = simulated("gazebo", 120.0, 0, True).log.select(slice(0, 300))
    N, thr = 8, 0.95
    res = RBPF(small_cfg(particles=N, resample_threshold=thr), log.laser, log.angles, seed=1).run(
        log
    )
    assert len(cap.weights) == len(res.records)
    for (log_w, gain), rec in zip(cap.weights, res.records, strict=True):
        lw = log_w.numpy()[0]
        w = np.exp(gain * (lw - lw.max()))
        w /= w.sum()
        neff = 1.0 / np.sum(w**2)
        assert neff == pytest.approx(float(rec.neff[0]), rel=1e-9)
        if abs(neff - thr * N) > 1e-9:
            assert bool(rec.resampled[0]) == (neff < thr * N)
    flags = [bool(r.resampled[0]) for r in res.records]
    assert any(flags) and not all(flags)


def test_resampling_moves_poses_weights_and_maps_together_and_resets_weights(monkeypatch):
    cap = Capture(monkeypatch)
    log = simulated("gazebo", 120.0, 0, True).log.select(slice(0, 300))
    rbpf = RBPF(small_cfg(particles=6, resample_threshold=0.98), log.laser, log.angles, trials=2)
    checked = moved = 0
    for t in range(log.num_scans):
        n_before = len(cap.events)
        rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), t)
        if len(cap.events) == n_before:
            continue
        before, which, idx, _ = cap.events[-1]
        st = rbpf.state
        for k in range(2):
            parent = idx[k]
            if bool(which[k]):
                assert torch.equal(st.poses[k], before["poses"][k][parent])
                assert torch.equal(st.weight_sums[k], before["weight_sums"][k][parent])
                assert torch.all(st.log_weights[k] == 0)  # GMapping resets the weights
                moved += int(len(set(parent.tolist())) < 6)  # someone dropped, someone copied
            else:  # a trial that did not resample in the same batch keeps everything
                assert torch.equal(parent, torch.arange(6))
                assert torch.equal(st.log_weights[k], before["log_weights"][k])
        checked += 1
    assert checked >= 3 and moved >= 1


def test_resampling_gathers_the_tile_tables_and_recounts_references(monkeypatch):
    # Right after a resampling (before the scan's map update) every slot's tile table is its
    # parent's, no cell was copied, and each pool row's reference count is the number of table
    # entries naming it.
    cap = Capture(monkeypatch)
    log = simulated("gazebo", 120.0, 0, True).log.select(slice(0, 300))
    RBPF(small_cfg(particles=6, resample_threshold=0.98), log.laser, log.angles, trials=2).run(log)
    assert len(cap.events) >= 3
    for before, _which, idx, after in cap.events:
        old = before["tables"].view(2, 6, -1)
        new = after["tables"].view(2, 6, -1)
        for k in range(2):
            assert torch.equal(new[k], old[k][idx[k]])
        used = new.reshape(-1)
        used = used[used >= 0]
        counts = torch.bincount(used.long(), minlength=after["refcount"].shape[0])
        live = counts > 0
        assert torch.equal(after["refcount"][: counts.shape[0]][live].long(), counts[live])


def test_best_particle_and_its_ancestry():
    log = simulated("gazebo", 120.0, 0, True).log.select(slice(0, 300))
    rbpf = RBPF(small_cfg(particles=6, resample_threshold=0.98), log.laser, log.angles, trials=2)
    res = rbpf.run(log)
    ws = rbpf.state.weight_sums.numpy()
    assert list(res.best_particles) == list(ws.argmax(axis=1))  # GMapping: largest weightSum
    poses = np.stack([p.numpy() for p in rbpf.history.poses])  # (T, K, N, 3)
    parents = np.stack([p.numpy() for p in rbpf.history.parents])
    resampled = np.array([r.resampled for r in res.records])  # (T, K)
    assert resampled.any()
    for k in range(2):
        n = int(res.best_particles[k])
        traj = res.trajectories[k].poses
        assert np.array_equal(traj[-1], poses[-1, k, n])
        # Walk the parent links back by hand: each step's pose is the ancestor's at that scan.
        for t in range(len(poses) - 1, -1, -1):
            assert np.array_equal(traj[t], poses[t, k, n])
            n = int(parents[t, k, n])
        # Where no resampling happened the slot is its own parent.
        still = ~resampled[:, k]
        assert np.all(parents[still, k] == np.arange(6))


def test_run_keeps_only_the_best_maps_and_refuses_more_readings():
    """``run`` ends the log: it reads each trial's best map after dropping every other particle's
    tiles (the run's memory accounting is taken before), and a further reading is an error."""
    from slam_ann.errors import SlamAnnError

    log = simulated("gazebo", 60.0, 0, True).log.select(slice(0, 150))
    rbpf = RBPF(small_cfg(particles=5, resample_threshold=0.98), log.laser, log.angles, trials=2)
    result = rbpf.run(log)
    maps = rbpf.state.maps
    best = rbpf.best_particles()
    rows = {int(k * 5 + best[k]) for k in range(2)}
    for p in range(maps.maps):
        assert bool((maps.table[p] >= 0).any()) == (p in rows)
    assert result.memory["live_tiles"] > maps.stats()["live_tiles"]
    with pytest.raises(SlamAnnError, match="finished its run"):
        rbpf.step(log.ranges[0], log.odom[0], float(log.stamps[-1]) + 1.0)


@pytest.mark.parametrize("backend", ["native", "torch"])
def test_gmapping_mean_keeps_accumulators_through_a_run(backend):
    # The filter allocates the accumulator plane only for match_target: gmapping_mean, and after
    # scan matching, resampling and map updates every occupied cell's word target is the
    # quantised mean of its accumulated hits (which count at least its capped hits).
    from slam_ann.grid.cells import acc_target, is_occupied, unpack

    if backend == "native" and native.load() is None:
        pytest.skip("no C compiler for the native kernels")
    log = simulated("gazebo", 30.0, 0, True).log.select(slice(0, 150))
    cfg = small_cfg(match_target=MatchTarget.gmapping_mean, count=CountMode.beam)
    rbpf = RBPF(cfg, log.laser, log.angles, seed=2, backend=backend)
    for frame in range(len(log.stamps)):
        rbpf.step(log.ranges[frame], log.odom[frame], float(log.stamps[frame]))
    maps = rbpf.state.maps
    assert maps.acc is not None
    for p in range(maps.maps):
        v, h, _, tx, ty = unpack(maps.map_tiles(p))
        acc = maps.map_acc(p)
        occ = is_occupied(v, h, cfg.fullness_threshold)
        assert int(occ.sum()) > 100 and bool((acc[occ, 2] >= h[occ]).all())
        assert torch.equal(tx[occ], acc_target(acc[occ, 0], acc[occ, 2]))
        assert torch.equal(ty[occ], acc_target(acc[occ, 1], acc[occ, 2]))
    plain = RBPF(small_cfg(), log.laser, log.angles, seed=2, backend=backend)
    plain.step(log.ranges[0], log.odom[0], float(log.stamps[0]))
    assert plain.state.maps.acc is None
