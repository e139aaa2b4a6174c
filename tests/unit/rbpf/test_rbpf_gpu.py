"""The tensor programs on CUDA against the same programs on the CPU (``pytest -m gpu``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from slam_ann.grid.cells import field_table
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.graphs import GraphedMatch
from slam_ann.rbpf.kernels import Kernels
from slam_ann.rbpf.rng import CounterRNG
from slam_ann.rbpf.scan import prepare_scan

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device"),
]
CUDA = torch.device("cuda")
CPU = torch.device("cpu")
CFG = GMappingConfig(max_range=10.0, max_urange=10.0)


def test_random_streams_are_the_same_on_both_devices():
    a, b = CounterRNG([1, 2, 3], CPU), CounterRNG([1, 2, 3], CUDA)
    assert torch.equal(a.uniform(500), b.uniform(500).cpu())
    torch.testing.assert_close(a.normal(500), b.normal(500).cpu(), rtol=1e-12, atol=1e-12)


def test_map_update_and_scores_agree_with_the_cpu():
    table = field_table(1, CFG.delta, CFG.sigma, CFG.lsigma)
    grid = GridSpec(0.0, 0.0, 0.05, 160, 130)
    kc, kg = Kernels(CFG, table, CPU, False), Kernels(CFG, table, CUDA, False)
    mc, mg = TileMaps(4, grid, CPU), TileMaps(4, grid, CUDA)
    g = np.random.default_rng(0)
    laser = LaserInfo(range_min=0.0, range_max=10.0)
    for step in range(10):
        poses = torch.tensor([[3.0 + 0.05 * step, 2.5, 0.2]], dtype=torch.float64).repeat(4, 1)
        poses = poses + torch.tensor(g.normal(0, 0.03, (4, 3)))
        scan = prepare_scan(1.0 + g.random(120) * 1.5, np.linspace(-3, 3, 120), laser, CFG)
        kc.integrate(mc, poses, scan.free_points, scan.hit_points, 8)
        kg.integrate(mg, poses.to(CUDA), scan.free_points.to(CUDA), scan.hit_points.to(CUDA), 8)
        if step == 4:
            idx = torch.tensor([[0, 0, 2, 3]])
            mc.gather(idx)
            mg.gather(idx.to(CUDA))
    for p in range(4):
        assert torch.equal(mc.map_tiles(p), mg.map_tiles(p).cpu())
    ids = torch.arange(4)
    pts = scan.match_points
    torch.testing.assert_close(
        kc.score(mc, ids, poses, pts),
        kg.score(mg, ids.to(CUDA), poses.to(CUDA), pts.to(CUDA)).cpu(),
        rtol=1e-5,
        atol=1e-4,
    )


def test_a_batched_run_on_cuda_tracks_the_cpu_tensor_programs(tb3_run):
    log = tb3_run.log.select(slice(0, 200))
    cfg = GMappingConfig(
        max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1, particles=8
    )
    cpu = RBPF(cfg, log.laser, log.angles, trials=3, seed=4, backend="torch").run(log)
    gpu = RBPF(cfg, log.laser, log.angles, trials=3, seed=4, device="cuda").run(log)
    assert gpu.processed == cpu.processed
    for k in range(3):
        # The same draws and programs; only float rounding in device math may differ, so paths
        # agree to well under a cell.
        err = np.abs(gpu.trajectories[k].poses[:, :2] - cpu.trajectories[k].poses[:, :2])
        assert err.max() < 0.01
        a, b = gpu.maps[k].occupancy, cpu.maps[k].occupancy
        if a.shape == b.shape:
            same = np.isnan(a) == np.isnan(b)
            assert same.mean() > 0.99


def test_cuda_graphs_replay_the_eager_scan_match_bit_for_bit(tb3_run):
    # The same kernels on the same inputs: a replay gives what the eager masked climb gives, one
    # capture per shape set however many scans replay it.
    log = tb3_run.log.select(slice(0, 200))
    cfg = GMappingConfig(
        max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1, particles=8,
        motion_prior=1.0, heading_search=0.2,
    )  # fmt: skip
    rbpf = RBPF(cfg, log.laser, log.angles, trials=2, seed=4, device="cuda", backend="torch")
    graphed = GraphedMatch(Kernels(cfg, rbpf.table, CUDA, False), capture=True)
    plain = rbpf.kernels.scan_match
    calls = []

    def spy(maps, poses, points, sigma=None):
        want = plain(maps, poses, points, sigma)
        got = graphed(maps, poses, points, sigma)
        calls.append(tuple(points.shape))
        assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
        return want

    rbpf.kernels.scan_match = spy
    rbpf.run(log)
    assert len(calls) >= 10
    # every shape set met was captured, and most scans replayed a graph made earlier
    assert 1 <= graphed.captures == graphed.built < len(calls) / 2


def test_a_run_with_cuda_graphs_equals_the_eager_run(tb3_run):
    log = tb3_run.log.select(slice(0, 200))
    base = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)
    eager = RBPF(GMappingConfig(**base, particles=8), log.laser, log.angles, trials=2, seed=1,
                 device="cuda").run(log)  # fmt: skip
    graphs = RBPF(GMappingConfig(**base, particles=8, cuda_graphs=True), log.laser, log.angles,
                  trials=2, seed=1, device="cuda").run(log)  # fmt: skip
    for a, b in zip(eager.trajectories, graphs.trajectories, strict=True):
        assert np.array_equal(a.poses, b.poses)


def test_cuda_graphs_capture_motion_and_map_update_and_keep_the_maps(tb3_run):
    # The captured motion step and map-update parts leave maps and poses as the eager run does,
    # and replay graphs captured earlier rather than capturing every scan.
    log = tb3_run.log.select(slice(0, 200))
    base = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)
    runs = []
    for graphs in (False, True):
        cfg = GMappingConfig(**base, particles=8, cuda_graphs=graphs)
        rbpf = RBPF(cfg, log.laser, log.angles, trials=2, seed=2, device="cuda", backend="torch")
        for t in range(log.num_scans):
            rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
        m = rbpf.state.maps
        runs.append((rbpf, m.tiles[: m.next_fresh].cpu(), m.table.cpu(), rbpf.state.poses.cpu()))
    (_, *want), (graphed, *got) = runs
    for a, b in zip(want, got, strict=True):
        assert torch.equal(a, b)
    update, motion = graphed.kernels.update, graphed.kernels.motion
    processed = len(graphed.records)
    assert 1 <= update.captures < processed and motion.captures == 1
