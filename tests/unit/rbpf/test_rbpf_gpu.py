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
