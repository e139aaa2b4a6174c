"""K trials split into consecutive batches give one batch's results (slam_ann.rbpf.batches)."""

from types import SimpleNamespace

import numpy as np
import pytest

from slam_ann.errors import ConfigError
from slam_ann.grid.packed import PackedMaps
from slam_ann.rbpf.batches import CPU_TRIAL_BATCH, run_trials, trial_batches
from slam_ann.rbpf.config import GMappingConfig
from slam_ann.rbpf.filter import RBPF

LDS = dict(max_range=3.5, max_urange=3.5, linear_update=0.3, angular_update=0.1)


def options(trial_batch, trials=3, seed=10):
    return SimpleNamespace(
        slam=GMappingConfig(**{**LDS, "particles": 4}),
        trials=trials,
        trial_batch=trial_batch,
        seed=seed,
        device="cpu",
        backend="auto",
    )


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
