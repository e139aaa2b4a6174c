"""K trials split into consecutive batches give one batch's results (slam_ann.rbpf.batches)."""

from types import SimpleNamespace

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.grid.packed import PackedMaps
from slam_ann.rbpf import batches
from slam_ann.rbpf.batches import CPU_TRIAL_BATCH, batch_size, run_trials
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)


def options(trial_batch, trials=3, seed=10, batch_pool_mib=None):
    return SimpleNamespace(
        slam=GMappingConfig(**{**LDS, "particles": 4}),
        trials=trials,
        trial_batch=trial_batch,
        batch_pool_mib=batch_pool_mib,
        seed=seed,
        device="cpu",
        backend="auto",
    )


def trial_batches(trials, trial_batch, device):
    """``[(first, count), ...]`` as run_trials takes them with no pool budget."""
    out, first = [], 0
    while first < trials:
        count = batch_size(trials - first, trial_batch, device)
        out.append((first, count))
        first += count
    return out


def test_batches_cover_the_trials_in_order():
    assert trial_batches(10, 4, "cpu") == [(0, 4), (4, 4), (8, 2)]
    assert trial_batches(3, 10, "cpu") == [(0, 3)]
    assert trial_batches(5, 1, "cpu") == [(k, 1) for k in range(5)]
    # auto: a few trials per batch on CPU, every trial in one batch on CUDA
    assert trial_batches(10, None, "cpu")[0] == (0, CPU_TRIAL_BATCH)
    assert trial_batches(10, None, "cuda:0") == [(0, 10)]
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ConfigError, match="trial_batch"):
            trial_batches(4, bad, "cpu")


def test_auto_batches_stay_within_the_pool_budget():
    mib = 2**20
    # 100 MiB per trial in a 350 MiB budget: 3 per batch; 600 MiB per trial: still 1
    assert batch_size(10, None, "cpu", 350, 100 * mib) == 3
    assert batch_size(10, None, "cpu", 350, 600 * mib) == 1
    # small trials: the CPU optimum caps it; never more than the trials left
    assert batch_size(10, None, "cpu", 350, 1 * mib) == CPU_TRIAL_BATCH
    assert batch_size(2, None, "cpu", 350, 100 * mib) == 2
    # no budget, an explicit trial_batch, or CUDA: the budget does not apply
    assert batch_size(10, None, "cpu", None, 600 * mib) == CPU_TRIAL_BATCH
    assert batch_size(10, 5, "cpu", 350, 600 * mib) == 5
    assert batch_size(10, None, "cuda:0", 350, 600 * mib) == 10
    for bad in (0, -1.0, True):
        with pytest.raises(ConfigError, match="batch_pool_mib"):
            batch_size(10, None, "cpu", bad, mib)


def test_measured_pool_sizes_the_later_batches(tb3_run, monkeypatch):
    log = tb3_run.log.select(slice(0, 150))
    one, _ = run_trials(options(1, trials=1), log, "test")
    per_trial = one.memory["peak_bytes"]
    # the extent's estimate lets the first batch take CPU_TRIAL_BATCH trials; what that batch
    # measured (per_trial each) leaves room for one trial in 1.5 trials' budget
    monkeypatch.setattr(batches, "POOL_PER_FULL_MAP", 1e-9)
    res, _ = run_trials(
        options(None, trials=5, batch_pool_mib=1.5 * per_trial / 2**20), log, "test"
    )
    assert res.memory["trial_batches"] == [CPU_TRIAL_BATCH, 1]
    np.testing.assert_array_equal(res.trajectories[0].poses, one.trajectories[0].poses)
    # the estimate itself holds the first batch back when it is large
    monkeypatch.setattr(batches, "POOL_PER_FULL_MAP", 1e9)
    res, _ = run_trials(options(None, trials=2, batch_pool_mib=1.0), log, "test")
    assert res.memory["trial_batches"] == [1, 1]


def test_split_trials_equal_one_batch(tb3_run):
    log = tb3_run.log.select(slice(0, 250))
    cfg = options(None)
    whole = RBPF(cfg.slam, log.laser, log.angles, trials=3, seed=10).run(log)
    split, backend = run_trials(options(2), log, "test")
    assert backend == "native"
    assert split.trials == 3 and split.seeds == [10, 11, 12]
    assert split.memory["trial_batches"] == [2, 1]
    # finished batches' maps are held packed (slam_ann.grid.packed) and unpack exactly below
    assert isinstance(split.maps, PackedMaps) and len(split.maps) == 3
    assert split.maps.nbytes < sum(m.occupancy.nbytes for m in whole.maps) / 4
    np.testing.assert_array_equal(split.best_particles, whole.best_particles)
    for k in range(3):
        np.testing.assert_array_equal(split.trajectories[k].poses, whole.trajectories[k].poses)
        a, b = split.maps[k], whole.maps[k]
        assert a.grid == b.grid
        np.testing.assert_array_equal(np.isnan(a.occupancy), np.isnan(b.occupancy))
        np.testing.assert_array_equal(np.nan_to_num(a.occupancy), np.nan_to_num(b.occupancy))
    assert [r.frame for r in split.records] == [r.frame for r in whole.records]
    for r, s in zip(split.records, whole.records, strict=True):
        np.testing.assert_array_equal(r.neff, s.neff)
        np.testing.assert_array_equal(r.resampled, s.resampled)
        np.testing.assert_array_equal(r.best_weight, s.best_weight)
        assert r.rounds == s.rounds
    # the memory accounting is the larger batch's pool: two trials' maps, not three
    assert split.memory["maps"] == 2 * cfg.slam.particles
    assert whole.memory["maps"] == 3 * cfg.slam.particles
