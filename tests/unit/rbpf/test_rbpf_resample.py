import math

import torch

from slam_ann.rbpf.resample import (
    effective_sample_size,
    keep_survivors_in_place,
    normalized_log_weights,
    systematic_resample,
)


def test_systematic_resample_exact_indices_for_a_fixed_offset():
    w = torch.tensor([[0.1, 0.4, 0.2, 0.3]], dtype=torch.float64)
    # targets (0.5 + j) / 4 = 0.125, 0.375, 0.625, 0.875 against cdf 0.1, 0.5, 0.7, 1.0
    idx = systematic_resample(w.log(), torch.tensor([0.5]))
    assert idx.tolist() == [[1, 1, 2, 3]]
    idx0 = systematic_resample(w.log(), torch.tensor([0.0]))  # targets 0, .25, .5, .75
    assert idx0.tolist() == [[0, 1, 2, 3]]


def test_systematic_resample_never_runs_off_the_end():
    # Weights whose float sum falls short of 1 must still give indices in range.
    w = torch.full((1, 3), 1.0 / 3.0 - 1e-12, dtype=torch.float64)
    idx = systematic_resample(w.log(), torch.tensor([0.999999999]))
    assert int(idx.max()) == 2


def test_counts_are_floor_or_ceil_of_expected():
    # Low-variance resampling gives each particle floor(N w) or ceil(N w) copies: the weights'
    # expectation is kept exactly up to rounding.
    g = torch.Generator().manual_seed(3)
    N = 50
    w = torch.rand(4, N, generator=g, dtype=torch.float64) ** 3
    w = w / w.sum(1, keepdim=True)
    idx = systematic_resample(w.log(), torch.rand(4, generator=g, dtype=torch.float64))
    counts = torch.zeros(4, N, dtype=torch.float64).scatter_add_(
        1, idx, torch.ones_like(idx, dtype=torch.float64)
    )
    expected = N * w
    assert torch.all(counts >= torch.floor(expected) - 1e-9)
    assert torch.all(counts <= torch.ceil(expected) + 1e-9)


def test_keep_survivors_in_place_is_a_permutation_with_survivors_fixed():
    idx = torch.tensor([[0, 0, 0, 2, 2, 5], [1, 1, 1, 1, 1, 1]])
    out = keep_survivors_in_place(idx)
    for k in range(2):
        assert sorted(out[k].tolist()) == sorted(idx[k].tolist())
        for j in set(idx[k].tolist()):
            assert out[k, j] == j


def test_neff_and_tempering():
    lw = torch.tensor([[0.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    assert math.isclose(float(effective_sample_size(normalized_log_weights(lw, 1.0))), 4.0)
    one = torch.tensor([[0.0, -1e6, -1e6, -1e6]], dtype=torch.float64)
    assert math.isclose(float(effective_sample_size(normalized_log_weights(one, 1.0))), 1.0)
    # GMapping's gain 1/(ogain N) flattens the same log-likelihoods: Neff grows.
    lw = torch.tensor([[0.0, -10.0, -20.0, -30.0]], dtype=torch.float64)
    raw = effective_sample_size(normalized_log_weights(lw, 1.0))
    tempered = effective_sample_size(normalized_log_weights(lw, 1.0 / 12.0))
    assert tempered > raw
    w = torch.exp(normalized_log_weights(lw, 1.0 / 12.0))
    assert torch.allclose(w.sum(), torch.tensor(1.0, dtype=torch.float64))
    assert math.isclose(float(tempered), float(1.0 / (w**2).sum()), rel_tol=1e-12)
