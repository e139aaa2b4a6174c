"""Torch's intra-op thread count for a stretch of work (the tensor path on the CPU).

slam-ann sets libgomp's passive wait policy (the C kernels' parallel loops run far better with
it: docs/benchmarks.md, "CPU settings"). Under it every parallel region of an eager tensor
operation wakes its threads from sleep, which costs more than a second core gives those
operations: MIT CSAIL with ``backend=torch``, whole process, median of 5 alternating runs, took
46.7 s CPU and 46.8 s wall at one thread against 70.6 s and 66.9 s at two (docs/benchmarks.md,
"Tensor path").
"""

from __future__ import annotations

from contextlib import contextmanager

import torch


@contextmanager
def intra_op_threads(n: int):
    """Run the block with ``n`` torch intra-op threads and restore the count after; ``n`` 0
    leaves it alone. Switching costs about a microsecond."""
    before = torch.get_num_threads()
    if n <= 0 or n == before:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
