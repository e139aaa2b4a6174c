"""Counter-based random numbers for a batch of independent trials, without a loop over trials.

Draw ``j`` of call ``c`` for trial ``k`` is a pure function of ``(seed_k, c, j)``: a 32-bit integer
hash (Wellons' "lowbias32", two multiply-xorshift rounds) of the trial's key, the call counter and
the draw's index. So

- one tensor program draws for all K trials at once, on any device;
- a batch of K trials gets exactly what K separate runs with seeds ``seed_k`` get (every trial
  makes the same sequence of calls: the filter draws for all trials even where only some use it);
- CPU and CUDA give the same numbers bit for bit (integer arithmetic, float64 from 53 bits).

Everything is int64 arithmetic on values below 2**32; products are split into 16-bit halves so
they never overflow a signed 64-bit integer.
"""

from __future__ import annotations

import math

import torch

MASK32 = 0xFFFFFFFF
# lowbias32 constants (Wellons, "Prospecting for hash functions", 2018).
MIX_MUL_1 = 0x7FEB352D
MIX_MUL_2 = 0x846CA68B
GOLDEN = 0x9E3779B9  # Weyl increment between consecutive draw indices


def _mul32(x: torch.Tensor, c: int) -> torch.Tensor:
    """``(x * c) mod 2**32`` for ``x`` in [0, 2**32) (int64), without 64-bit overflow."""
    lo, hi = x & 0xFFFF, x >> 16
    return (lo * c + (((hi * c) & 0xFFFF) << 16)) & MASK32


def mix32(x: torch.Tensor) -> torch.Tensor:
    """The lowbias32 hash of 32-bit values held in an int64 tensor."""
    x = x ^ (x >> 16)
    x = _mul32(x, MIX_MUL_1)
    x = x ^ (x >> 15)
    x = _mul32(x, MIX_MUL_2)
    return x ^ (x >> 16)


class CounterRNG:
    """Independent streams for ``seeds (K,)``; ``uniform(n)`` and ``normal(n)`` return ``(K, n)``
    float64 and advance the shared call counter by one."""

    def __init__(self, seeds: list[int], device: torch.device | str = "cpu"):
        self.device = torch.device(device)
        s = torch.tensor([int(v) for v in seeds], dtype=torch.int64, device=self.device)
        # 64-bit seeds fold into one 32-bit key per trial.
        lo, hi = s & MASK32, (s >> 32) & MASK32
        self.keys = mix32(lo ^ mix32(hi ^ 0x5BD1E995))
        self.counter = 0

    def _bits(self, n: int) -> torch.Tensor:
        """``(K, n)`` int64 32-bit words for this call."""
        c = self.counter
        self.counter += 1
        base = mix32(self.keys ^ (c & MASK32))
        base = mix32(base ^ ((c >> 32) & MASK32))
        j = torch.arange(n, dtype=torch.int64, device=self.device)
        return mix32((base[:, None] + j[None, :] * GOLDEN) & MASK32)

    def uniform(self, n: int) -> torch.Tensor:
        """``(K, n)`` float64 uniform in (0, 1): 53 random bits from two words per draw."""
        w = self._bits(2 * n).view(-1, n, 2)
        hi, lo = w[..., 0] >> 5, w[..., 1] >> 6  # 27 + 26 bits
        return ((hi * (1 << 26) + lo).to(torch.float64) + 0.5) / float(1 << 53)

    def normal(self, n: int) -> torch.Tensor:
        """``(K, n)`` float64 standard normal draws (Box-Muller on two uniforms each)."""
        u = self.uniform(2 * n).view(-1, n, 2)
        r = torch.sqrt(-2.0 * torch.log(u[..., 0]))
        return r * torch.cos((2.0 * math.pi) * u[..., 1])
