"""``backend=compile`` on the CPU compiles its kernels in the first scans and never again, and
computes what the eager kernels compute (``-m slow``: compiling takes seconds to minutes).
Recompilation is checked with the public ``torch.compiler.set_stance("fail_on_recompile")``:
after the first 20 processed scans any recompilation raises, which the filter reports as a
``backend=compile`` error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from slam_ann.grid.cells import field_table
from slam_ann.grid.pool import TileMaps
from slam_ann.grid.spec import GridSpec
from slam_ann.io.carmen import read_carmen
from slam_ann.io.log import LaserInfo
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.extent import extent_from_log
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import Kernels, compiler_available
from slam_ann.rbpf.presets import slam_config
from slam_ann.rbpf.scan import prepare_scan
from slam_ann.sim.raycast import cast_rays
from slam_ann.sim.world import World, box

DATA = Path(__file__).resolve().parents[1] / "data" / "mit-csail-300.clf.gz"
WARM_SCANS = 20


@pytest.mark.slow
def test_no_recompilation_after_the_first_20_processed_scans():
    if not compiler_available(torch.device("cpu")):
        pytest.skip("no C++ compiler for torch.compile")
    log = read_carmen(DATA, max_range=80.0, time_offset=0.0)
    cfg = slam_config("gmapping_carmen")
    rbpf = RBPF(cfg, log.laser, log.angles, trials=1, seed=0, backend="compile")
    rbpf.grid = extent_from_log(log, cfg)  # as run() sets it: the whole log's extent
    processed, resampled_after_warm = 0, 0
    try:
        for t in range(log.num_scans):
            if processed == WARM_SCANS:
                torch.compiler.set_stance("fail_on_recompile")
            rec = rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
            if rec is not None:
                processed += 1
                resampled_after_warm += bool(rec.resampled.any()) and processed > WARM_SCANS
    finally:
        torch.compiler.set_stance("default")
    # the run went on well past the warm-up, through resamplings (which re-lay the tables)
    assert processed >= 2 * WARM_SCANS
    assert resampled_after_warm >= 1


@pytest.mark.slow
def test_compiled_kernels_score_and_climb_as_the_eager_ones():
    if not compiler_available(torch.device("cpu")):
        pytest.skip("no C++ compiler for torch.compile")
    # One scan of a room mapped at the origin; poses around it scored and hill-climbed by both.
    angles = np.radians(np.arange(360.0))
    world = World("room", (box(-3, -2, 3, -1.8), box(-3, 1.8, 3, 2), box(2.8, -2, 3, 2)))
    cfg = GMappingConfig(particles=1, max_range=3.5, max_urange=3.5)
    table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    origins = torch.zeros(360, 2, dtype=torch.float64)
    r = cast_rays(origins, torch.as_tensor(angles), torch.as_tensor(world.segments), 3.5).numpy()
    scan = prepare_scan(np.where(np.isfinite(r), r, 0.0), angles, LaserInfo(0.0, 3.5), cfg)
    eager = Kernels(cfg, table, torch.device("cpu"), False)
    fused = Kernels(cfg, table, torch.device("cpu"), True)
    g = torch.Generator().manual_seed(2)
    poses = (torch.rand(24, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor(
        [0.3, 0.3, 0.2], dtype=torch.float64
    )
    maps = TileMaps(24, GridSpec(-4.0, -4.0, 0.05, 160, 160), torch.device("cpu"))
    eager.integrate(maps, torch.zeros(24, 3, dtype=torch.float64), scan.free_points,
                    scan.hit_points, 8)  # fmt: skip
    ids = torch.arange(24)
    want = eager.score(maps, ids, poses, scan.match_points)
    got = fused.score(maps, ids, poses, scan.match_points)
    assert want.min() > 0  # every pose sees the room
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)
    # The climb takes discrete steps: float rounding could only flip a near tie.
    (pe, se, _), (pf, sf, _) = (
        k.scan_match(maps, poses, scan.match_points) for k in (eager, fused)
    )
    assert (se > want).all()  # the climb improved every pose
    assert (pf - pe).abs().max() < 1e-9 and (sf - se).abs().max() < 1e-3
