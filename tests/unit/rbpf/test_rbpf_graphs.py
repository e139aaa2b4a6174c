"""The scan match from static buffers (``slam_ann.rbpf.graphs``), run on the CPU without a
capture: the same results as the eager masked scan match, one buffer set per shape set, and a
``match_core`` a CUDA graph can capture (no value read back, no tensor made from host data).
The captured graphs themselves are checked on a device (``tests/unit/rbpf/test_rbpf_gpu.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from slam_ann.errors import ConfigError
from slam_ann.grid.cells import field_table
from slam_ann.io.carmen import read_carmen
from slam_ann.rbpf.extent import extent_from_log
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.graphs import GraphedMatch
from slam_ann.rbpf.kernels import Kernels, make_kernels
from slam_ann.rbpf.presets import slam_config

DATA = Path(__file__).resolve().parents[2] / "data" / "mit-csail-300.clf.gz"
CPU = torch.device("cpu")
# Operations a capture cannot hold: a value read back to the host (or a data-sized output,
# which needs one), and a tensor made from host data (a copy the graph would not repeat).
UNCAPTURABLE = {"_local_scalar_dense", "nonzero", "_unique2", "masked_select", "lift_fresh"}


def match_calls(overrides: dict, calls: int):
    """The filter's first ``calls`` scan matches on the CSAIL slice (8 particles), each as
    ``(kernels, maps, poses, points, sigma, eager result)`` with the masked climb's result
    computed when the call happened (the maps change afterwards)."""
    log = read_carmen(DATA, max_range=80.0, time_offset=0.0)
    cfg = slam_config("gmapping_carmen", particles=8, **overrides)
    rbpf = RBPF(cfg, log.laser, log.angles, trials=1, seed=0, backend="torch")
    rbpf.grid = extent_from_log(log, cfg)
    masked = Kernels(cfg, rbpf.table, CPU, False, compact=False)
    graphed = GraphedMatch(Kernels(cfg, rbpf.table, CPU, False, compact=False), capture=False)
    seen = []
    plain = rbpf.kernels.scan_match

    def spy(maps, poses, points, sigma=None):
        want = masked.scan_match(maps, poses, points, sigma)
        got = graphed(maps, poses, points, sigma)
        seen.append((want, got, graphed.built, tuple(points.shape)))
        return plain(maps, poses, points, sigma)

    rbpf.kernels.scan_match = spy
    for t in range(log.num_scans):
        rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
        if len(seen) >= calls:
            break
    return seen


@pytest.mark.parametrize("overrides", [{}, {"motion_prior": 1.0, "unseen_endpoints": "skip"}])
def test_static_buffers_give_the_eager_masked_result_bit_for_bit(overrides):
    seen = match_calls(overrides, calls=6)
    assert len(seen) == 6
    for want, got, _, _ in seen:
        assert torch.equal(got[0], want[0])
        assert torch.equal(got[1], want[1])
        assert int(got[2]) == int(want[2])


def test_one_buffer_set_per_shape_set():
    log = read_carmen(DATA, max_range=80.0, time_offset=0.0)
    cfg = slam_config("gmapping_carmen", particles=4)
    rbpf = RBPF(cfg, log.laser, log.angles, trials=1, seed=0, backend="torch")
    graphed = GraphedMatch(Kernels(cfg, rbpf.table, CPU, False, compact=False), capture=False)
    built = []
    plain = rbpf.kernels.scan_match

    def spy(maps, poses, points, sigma=None):
        if not built:  # the first match: the same maps with two beam counts, twice each
            for pts in (points, points, points[:-7], points, points[:-7]):
                graphed(maps, poses, pts, sigma)
                built.append(graphed.built)
        return plain(maps, poses, points, sigma)

    rbpf.kernels.scan_match = spy
    for t in range(log.num_scans):
        rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
        if built:
            break
    assert built == [1, 1, 2, 2, 2]


def test_match_core_holds_nothing_a_capture_cannot():
    log = read_carmen(DATA, max_range=80.0, time_offset=0.0)
    cfg = slam_config("gmapping_carmen", particles=4, motion_prior=1.0)
    rbpf = RBPF(cfg, log.laser, log.angles, trials=1, seed=0, backend="torch")
    k = Kernels(cfg, rbpf.table, CPU, False, compact=False)
    names: list[str] = []

    class Record(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name = func.overloadpacket.__name__
            # indexing with a boolean mask runs a nonzero inside the one operation
            masks = name.startswith("index") and any(
                isinstance(i, torch.Tensor) and i.dtype == torch.bool
                for i in (args[1] if len(args) > 1 and isinstance(args[1], list | tuple) else ())
            )
            names.append("nonzero" if masks else name)
            return func(*args, **(kwargs or {}))

    plain = rbpf.kernels.scan_match

    def spy(maps, poses, points, sigma=None):
        tiles, rows = k._pool(maps)
        sigma_t = torch.tensor([float(sigma[0]), float(sigma[1])], dtype=torch.float64)
        prior = (cfg.motion_prior, sigma_t[0], sigma_t[1])
        args = (k.match_shape(maps), tiles, rows, k._acc(maps), k.origin(maps.grid))
        with Record():
            k.match_core(*args, poses, points, prior)
        return plain(maps, poses, points, sigma)

    rbpf.kernels.scan_match = spy
    for t in range(150):
        rbpf.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
    assert len(names) > 1000  # the scan matches ran under the recorder
    assert not UNCAPTURABLE & set(names)


def test_cuda_graphs_off_cuda_is_one_config_error():
    cfg = slam_config("gmapping_carmen", cuda_graphs=True)
    rbpf_table = field_table(cfg.kernel_size, cfg.delta, cfg.sigma, cfg.lsigma)
    for backend in ("auto", "torch", "native"):
        with pytest.raises(ConfigError, match=r"slam.cuda_graphs=true .* the device is cpu"):
            make_kernels(backend, cfg, rbpf_table, CPU)
    with pytest.raises(ValueError, match="masked"):
        GraphedMatch(Kernels(slam_config("gmapping_carmen"), rbpf_table, CPU, False), False)
