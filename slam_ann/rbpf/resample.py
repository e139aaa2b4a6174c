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
    # Subtracting the logsumexp is the normalisation of GMapping's exp((l - max l) gain): the
    # max shift and the division are one step, and no raw exp ever underflows to all-zero.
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
    # In float64, so rounding moves no target across a particle's boundary; the last entry is
    # then set to exactly 1, so a sum that rounds below 1 never leaves the last target unassigned.
    cdf = torch.cumsum(torch.exp(log_wn.to(torch.float64)), dim=-1)
    cdf[:, -1] = 1.0
    targets = (offsets.to(torch.float64)[:, None] + torch.arange(N, device=log_wn.device)) / N
    # right=True: a target equal to a cumulative weight belongs to the next particle, so a
    # particle of zero weight (cdf flat across it) is never picked.
    idx = torch.searchsorted(cdf, targets.contiguous(), right=True)
    return idx.clamp_(max=N - 1)


def keep_survivors_in_place(idx: torch.Tensor) -> torch.Tensor:
    """Reorder resampling indices so every surviving particle keeps its own slot.

    ``idx: (K, N)`` source per new slot (any order) -> ``(K, N)`` a permutation of the same
    multiset with ``out[k, j] == j`` whenever particle ``j`` survives; the dead slots of a trial,
    in ascending order, take the extra copies in ascending source order. Maps are shared copy on
    write, so this is not about copying: it keeps a particle's slot (and so its random stream
    position) stable across resampling. All trials at once, without a Python loop.
    """
    K, N = idx.shape
    dev = idx.device
    # How many copies each particle gets: 0 = dead slot, 1 = survives alone, > 1 = has extras.
    counts = torch.zeros(K, N, dtype=torch.int64, device=dev)
    counts.scatter_add_(1, idx, torch.ones_like(idx))
    # Within a trial the extras (copies beyond the first) number exactly its dead slots, and both
    # lists below are ordered by (trial, slot): the i-th extra fills the i-th dead slot.
    extra = torch.repeat_interleave(
        torch.arange(K * N, device=dev), (counts - 1).clamp(min=0).reshape(-1)
    )
    dead = torch.nonzero(counts.reshape(-1) == 0).flatten()
    out = torch.arange(N, device=dev).repeat(K)
    out[dead] = extra % N
    return out.view(K, N)
