"""Weights in log space, Neff, and selective systematic resampling (Grisetti et al. 2007 eq. 7).

GMapping normalises accumulated log-weights with a tempering gain ``1 / (ogain * N)``:
``w_i ∝ exp((l_i - max l) / (ogain N))``; ``Neff = 1 / Σ w_i²``; it resamples only when
``Neff < resample_threshold * N``. Everything here is logsumexp-normalised, never raw products.
"""

from __future__ import annotations

import torch


def normalized_log_weights(log_w: torch.Tensor, gain: float) -> torch.Tensor:
    """``log_w: (K, N)`` accumulated log-likelihoods -> ``(K, N)`` normalised log-weights of
    ``exp(gain * log_w)``."""
    z = gain * log_w
    return z - torch.logsumexp(z, dim=-1, keepdim=True)


def effective_sample_size(log_wn: torch.Tensor) -> torch.Tensor:
    """``Neff = exp(-logsumexp(2 log w))`` for normalised log-weights ``(K, N)`` -> ``(K,)``."""
    return torch.exp(-torch.logsumexp(2.0 * log_wn, dim=-1))


def systematic_resample(log_wn: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """Low-variance resampling indices.

    ``log_wn: (K, N)`` normalised log-weights, ``offsets: (K,)`` uniform draws in [0, 1) (one per
    trial, from that trial's generator). Target ``j`` is ``(offset + j) / N``; it picks the first
    particle whose cumulative weight exceeds it. The cumulative sum's last entry is clamped to 1
    and the index to N-1, so rounding never runs off the end. Returns ``(K, N)`` int64, sorted.
    """
    K, N = log_wn.shape
    cdf = torch.cumsum(torch.exp(log_wn.to(torch.float64)), dim=-1)
    cdf[:, -1] = 1.0
    targets = (offsets.to(torch.float64)[:, None] + torch.arange(N, device=log_wn.device)) / N
    idx = torch.searchsorted(cdf, targets.contiguous(), right=True)
    return idx.clamp_(max=N - 1)


def keep_survivors_in_place(idx: torch.Tensor) -> torch.Tensor:
    """Reorder resampling indices so every surviving particle keeps its own slot.

    ``idx: (K, N)`` source per new slot (any order) -> ``(K, N)`` a permutation of the same
    multiset with ``out[k, j] == j`` whenever particle ``j`` survives. Then only dead slots need a
    map copy, and they only read from survivors, so the copy needs no second set of maps.
    """
    K, N = idx.shape
    counts = torch.zeros(K, N, dtype=torch.int64, device=idx.device)
    counts.scatter_add_(1, idx, torch.ones_like(idx))
    out = torch.arange(N, device=idx.device).expand(K, N).clone()
    for k in range(K):
        c = counts[k]
        extra = torch.repeat_interleave(torch.arange(N, device=idx.device), (c - 1).clamp(min=0))
        dead = torch.nonzero(c == 0).flatten()
        out[k, dead] = extra
    return out
