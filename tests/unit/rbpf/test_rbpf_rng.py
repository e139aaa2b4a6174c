"""Counter-based per-trial streams (slam_ann.rbpf.rng) and the loop-free survivor reordering."""

import math

import torch

from slam_ann.rbpf.resample import keep_survivors_in_place
from slam_ann.rbpf.rng import CounterRNG, mix32


def test_a_batch_of_streams_equals_separate_streams():
    batch = CounterRNG([5, 6, 7])
    draws = [batch.normal(40), batch.uniform(3), batch.normal(7)]
    for k, seed in enumerate([5, 6, 7]):
        alone = CounterRNG([seed])
        mine = [alone.normal(40), alone.uniform(3), alone.normal(7)]
        for a, b in zip(draws, mine, strict=True):
            assert torch.equal(a[k], b[0])
    assert not torch.equal(draws[0][0], draws[0][1])


def test_moments_and_range_match_the_distributions():
    rng = CounterRNG([123])
    n = 200_000
    u = rng.uniform(n)[0]
    assert float(u.min()) > 0.0 and float(u.max()) < 1.0
    # Mean 1/2, variance 1/12: within 4 standard errors.
    assert abs(float(u.mean()) - 0.5) < 4 * math.sqrt(1 / 12 / n)
    z = rng.normal(n)[0]
    assert abs(float(z.mean())) < 4 / math.sqrt(n)
    assert abs(float(z.var()) - 1.0) < 4 * math.sqrt(2 / n)
    # Lag-1 correlation of a stream and correlation between neighbouring seeds ~ 0.
    assert abs(float(torch.corrcoef(torch.stack([z[:-1], z[1:]]))[0, 1])) < 4 / math.sqrt(n)
    z2 = CounterRNG([124]).normal(n)[0]
    assert abs(float(torch.corrcoef(torch.stack([z, z2]))[0, 1])) < 4 / math.sqrt(n)


def test_mix32_stays_32_bit_and_is_a_bijection_on_a_sample():
    x = torch.arange(0, 1 << 20, dtype=torch.int64) * 4093
    h = mix32(x & 0xFFFFFFFF)
    assert int(h.min()) >= 0 and int(h.max()) < (1 << 32)
    assert h.unique().numel() == h.numel()


def _reference_keep_survivors(idx):
    K, N = idx.shape
    out = torch.arange(N).expand(K, N).clone()
    for k in range(K):
        c = torch.bincount(idx[k], minlength=N)
        extra = torch.repeat_interleave(torch.arange(N), (c - 1).clamp(min=0))
        out[k, torch.nonzero(c == 0).flatten()] = extra
    return out


def test_vectorised_survivor_reordering_equals_the_per_trial_loop():
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        K, N = (
            int(torch.randint(1, 6, (1,), generator=g)),
            int(torch.randint(1, 12, (1,), generator=g)),
        )
        idx = torch.sort(torch.randint(0, N, (K, N), generator=g), dim=1).values
        assert torch.equal(keep_survivors_in_place(idx), _reference_keep_survivors(idx))


def test_drawing_ahead_in_blocks_changes_no_value(monkeypatch):
    import slam_ann.rbpf.rng as rng_mod

    def sequence():
        r = CounterRNG([3, 9])
        out = []
        for i in range(150):  # crosses block boundaries; two streams interleaved
            out.append(r.normal(12, stream="motion"))
            if i % 7 == 0:
                out.append(r.uniform(1, stream="resample"))
        return out

    blocked = sequence()
    monkeypatch.setattr(rng_mod, "BLOCK_CALLS", 1)
    single = sequence()
    assert all(torch.equal(a, b) for a, b in zip(blocked, single, strict=True))
    # Streams are independent: using one never shifts the other.
    r = CounterRNG([3, 9])
    first = r.normal(12, stream="motion")
    assert torch.equal(first, blocked[0])


def test_motion_draws_cost_the_same_operations_per_reading_up_to_a_thousand_particles():
    # The tensor path's per-reading budget: a block holds BLOCK_CALLS motion draws for K x N up
    # to 1,000 (and beyond), so a large batch generates no more often than a small one.
    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        ops = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            Count.ops += 1
            return func(*args, **(kwargs or {}))

    per_reading = {}
    for K, N in [(1, 30), (10, 100)]:
        r = CounterRNG(list(range(K)))
        Count.ops = 0
        with Count():
            for _ in range(256):
                r.normal(N * 3, stream="motion")
        per_reading[K * N] = Count.ops / 256
    assert per_reading[1000] == per_reading[30] < 6
