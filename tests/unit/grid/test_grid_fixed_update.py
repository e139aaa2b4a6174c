"""The fixed-size ``count: scan`` map update (``slam_ann.grid.fixed_update`` through
``slam_ann.rbpf.graphs.GraphedUpdate``), run on the CPU without a capture: after every scan of a
filter run its pool (tiles, tables, reference counts, free stack, counters) equals the eager
update's bit for bit, also when every cap is too small and scans finish eagerly; its two parts
hold nothing a CUDA graph cannot capture. The captured graphs are checked on a device
(``tests/unit/rbpf/test_rbpf_gpu.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from slam_ann.grid import fixed_update
from slam_ann.io.carmen import read_carmen
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.graphs import GraphedUpdate, padded
from slam_ann.rbpf.kernels import fixed_update_applies
from slam_ann.rbpf.presets import slam_config

DATA = Path(__file__).resolve().parents[2] / "data" / "mit-csail-300.clf.gz"
UNCAPTURABLE = {"_local_scalar_dense", "nonzero", "_unique2", "masked_select", "lift_fresh"}


def pool_state(rbpf):
    m = rbpf.state.maps
    return (
        m.tiles[: m.next_fresh].clone(),
        m.table.clone(),
        m.refcount.clone(),
        m.free[: m.free_count].clone(),
        m.header.clone(),
        rbpf.state.poses.clone(),
    )


def run_pair(overrides: dict, per_map=None, readings: int = 300):
    """The CSAIL slice through two filters, eager and fixed-size map update, compared after
    every processed scan; returns the fixed one's ``GraphedUpdate`` and the scans compared."""
    log = read_carmen(DATA, max_range=80.0, time_offset=0.0)
    # Resampling at almost every scan: rows are shared, copied on write and released, so the
    # free stack is exercised.
    cfg = slam_config("gmapping_carmen", particles=8, resample_threshold=0.99, **overrides)
    eager = RBPF(cfg, log.laser, log.angles, trials=2, seed=3, backend="torch")
    fixed = RBPF(cfg, log.laser, log.angles, trials=2, seed=3, backend="torch")
    kwargs = {} if per_map is None else {"per_map": per_map}
    update = fixed.kernels.update = GraphedUpdate(fixed.kernels, capture=False, **kwargs)
    compared, freed = 0, 0
    for t in range(min(readings, log.num_scans)):
        a = eager.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
        b = fixed.step(log.ranges[t], log.odom[t], float(log.stamps[t]), frame=t)
        assert (a is None) == (b is None)
        if a is not None:
            for name, x, y in zip(
                ("tiles", "table", "refcount", "free", "header", "poses"),
                pool_state(eager),
                pool_state(fixed),
                strict=True,
            ):
                assert torch.equal(x, y), f"{name} differs after reading {t}"
            compared += 1
            freed = max(freed, eager.state.maps.free_count)
    return update, compared, freed


@pytest.mark.parametrize("target", ["centres", "mean_hits"])
def test_fixed_update_equals_the_eager_one_bit_for_bit(target):
    update, compared, freed = run_pair({"match_target": target})
    assert compared >= 50
    assert update.eager_finishes == 0  # the default caps hold this log
    assert freed > 0  # rows were released and reused, so the free stack was compared too


def test_scans_over_a_cap_finish_eagerly_with_the_same_result():
    update, compared, _ = run_pair({}, per_map=(1, 1, 1), readings=120)
    assert compared >= 15
    assert update.eager_finishes >= 1
    assert update.caps["rows"] > 8 and update.caps["dirty"] > 8  # raised to what scans needed


def test_compact_keeps_order_counts_and_flags_overflow():
    mask = torch.tensor([False, True, True, False, True])
    values = torch.tensor([10, 11, 12, 13, 14])
    slots, n, over = fixed_update.compact(mask, values, 4, torch.tensor(-1))
    assert slots.tolist() == [11, 12, 14, -1] and int(n) == 3 and not bool(over)
    slots, n, over = fixed_update.compact(mask, values, 2, torch.tensor(-1))
    assert slots.tolist() == [11, 12] and int(n) == 3 and bool(over)


def test_padded_sizes_are_few_and_close():
    sizes = {padded(n) for n in range(1, 100_000)}
    assert all(padded(n) >= n for n in range(1, 5000))
    assert max(padded(n) / n for n in range(1, 100_000)) <= 1.5
    assert len(sizes) <= 40  # 2 per power of two


def test_fixed_parts_hold_nothing_a_capture_cannot(monkeypatch):
    seen = set()

    class Record(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            seen.add(func.overloadpacket.__name__)
            return func(*args, **(kwargs or {}))

    for name in ("private_part", "count_part"):
        part = getattr(fixed_update, name)

        def recorded(*args, _part=part, **kwargs):
            with Record():
                return _part(*args, **kwargs)

        monkeypatch.setattr(fixed_update, name, recorded)
    run_pair({}, readings=40)
    assert seen and "sort" in seen
    assert not seen & UNCAPTURABLE, seen & UNCAPTURABLE


def test_which_configs_capture_the_map_update():
    assert fixed_update_applies(slam_config("gmapping"))
    assert fixed_update_applies(slam_config("gmapping", match_target="mean_hits"))
    assert not fixed_update_applies(slam_config("gmapping", count="beam"))
    assert not fixed_update_applies(slam_config("gmapping", match_target="gmapping_mean"))
