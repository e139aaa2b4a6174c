"""``backend=compile`` on the CPU compiles its kernels in the first scans and never again
(``-m slow``: compiling takes a minute or more). Checked with the public
``torch.compiler.set_stance("fail_on_recompile")``: after the first 20 processed scans any
recompilation raises, which the filter reports as a ``backend=compile`` error."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from slam_ann.io.carmen import read_carmen
from slam_ann.rbpf.extent import extent_from_log
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.kernels import compiler_available
from slam_ann.rbpf.presets import slam_config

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
