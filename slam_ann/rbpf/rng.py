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


# Calls of one stream and size generated at once: a draw is a pure function of its counter, so
# generating ahead changes no value, and it turns ~60 small tensor operations per reading into a
# few per block (the motion draws took 2.2 s of a 21 s MIT CSAIL run one call at a time).
BLOCK_CALLS = 64
# At most this many draws (all trials) generated ahead; larger calls come in fewer per block.
# 2^18 keeps whole blocks of BLOCK_CALLS motion draws (K x N x 3 each) up to K x N = 1365, so
# the per-reading operations do not grow with the batch there; a block's generation holds a few
# int64 temporaries of four words per draw, some 40 MiB at this bound.
BLOCK_DRAWS = 1 << 18


class CounterRNG:
    """Independent streams for ``seeds (K,)``: ``uniform(n, stream)`` and ``normal(n, stream)``
    return ``(K, n)`` float64 and advance that stream's call counter by one. Streams (named,
    e.g. ``"motion"``, ``"resample"``) are independent of each other, so how often one is used
    never shifts another."""

    def __init__(self, seeds: list[int], device: torch.device | str = "cpu"):
        self.device = torch.device(device)
        s = torch.tensor([int(v) for v in seeds], dtype=torch.int64, device=self.device)
        # 64-bit seeds fold into one 32-bit key per trial.
        lo, hi = s & MASK32, (s >> 32) & MASK32
        self.keys = mix32(lo ^ mix32(hi ^ 0x5BD1E995))
        self.counters: dict[str, int] = {}
        self._blocks: dict[tuple[str, str, int], tuple[int, torch.Tensor]] = {}

    @staticmethod
    def _stream_id(stream: str) -> int:
        h = 0
        for ch in stream.encode():  # FNV-1a, 32 bit: a stable id per stream name
            h = ((h ^ ch) * 0x01000193) & MASK32
        return h

    def _bits(self, stream: str, first: int, calls: int, n: int) -> torch.Tensor:
        """``(calls, K, n)`` int64 32-bit words of calls ``first .. first + calls - 1``."""
        c = torch.arange(first, first + calls, dtype=torch.int64, device=self.device)
        sid = self._stream_id(stream)
        base = mix32(self.keys[None, :] ^ sid)
        base = mix32(base ^ (c[:, None] & MASK32))
        base = mix32(base ^ ((c[:, None] >> 32) & MASK32))
        j = torch.arange(n, dtype=torch.int64, device=self.device)
        return mix32((base[..., None] + j * GOLDEN) & MASK32)

    def _draw(self, kind: str, n: int, stream: str) -> torch.Tensor:
        c = self.counters.get(stream, 0)
        self.counters[stream] = c + 1
        key = (stream, kind, n)
        start, block = self._blocks.get(key, (None, None))
        if start is None or not start <= c < start + block.shape[0]:
            start = c
            calls = max(1, min(BLOCK_CALLS, BLOCK_DRAWS // max(1, n * self.keys.numel())))
            block = self._uniform(stream, c, calls, n) if kind == "u" else None
            if kind == "n":
                u = self._uniform(stream, c, calls, 2 * n).view(calls, -1, n, 2)
                r = torch.sqrt(-2.0 * torch.log(u[..., 0]))
                block = r * torch.cos((2.0 * math.pi) * u[..., 1])
            self._blocks[key] = (start, block)
        return block[c - start]

    def _uniform(self, stream: str, first: int, calls: int, n: int) -> torch.Tensor:
        """``(calls, K, n)`` float64 uniform in (0, 1): 53 random bits from two words each."""
        w = self._bits(stream, first, calls, 2 * n).view(calls, -1, n, 2)
        hi, lo = w[..., 0] >> 5, w[..., 1] >> 6  # 27 + 26 bits
        return ((hi * (1 << 26) + lo).to(torch.float64) + 0.5) / float(1 << 53)

    def uniform(self, n: int, stream: str = "default") -> torch.Tensor:
        """``(K, n)`` float64 uniform draws in (0, 1) from ``stream``."""
        return self._draw("u", n, stream)

    def normal(self, n: int, stream: str = "default") -> torch.Tensor:
        """``(K, n)`` float64 standard normal draws (Box-Muller on two uniforms each)."""
        return self._draw("n", n, stream)
