"""Torch's thread count for the tensor path on the CPU (slam_ann.threads): set for each reading's
work and restored after it; the C kernels keep the caller's count."""

import numpy as np
import pytest
import torch

from slam_ann.io.log import LaserInfo
from slam_ann.rbpf import native
from slam_ann.rbpf.filter import RBPF
from slam_ann.rbpf.presets import slam_config
from slam_ann.threads import intra_op_threads


@pytest.fixture
def two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def test_the_count_is_set_inside_and_restored_after(two_threads):
    with intra_op_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 2
    with intra_op_threads(0):  # 0: torch's own setting
        assert torch.get_num_threads() == 2
    with pytest.raises(RuntimeError), intra_op_threads(1):
        raise RuntimeError("restored on the way out too")
    assert torch.get_num_threads() == 2


def _threads_seen_by_the_kernels(backend: str, **overrides) -> set[int]:
    """The torch thread counts the filter's kernels ran at over a short square drive."""
    laser, angles = LaserInfo(0.1, 10.0), np.linspace(-1.5, 1.5, 90)
    rbpf = RBPF(slam_config("gmapping", particles=4, **overrides), laser, angles, backend=backend)
    seen = set()
    kernels = rbpf.kernels
    for name in ("score", "scan_match", "integrate"):
        inner = getattr(kernels, name)

        def spy(*args, _inner=inner, **kwargs):
            seen.add(torch.get_num_threads())
            return _inner(*args, **kwargs)

        setattr(kernels, name, spy)
    ranges = np.full(90, 3.0)
    for i in range(6):  # 1.2 m steps: every reading is processed
        rbpf.step(ranges, np.array([1.2 * i, 0.0, 0.0]), float(i))
    assert torch.get_num_threads() == 2  # the caller's count, after every reading
    return seen


def test_the_tensor_path_runs_at_its_own_count_and_the_native_at_the_callers(two_threads):
    assert _threads_seen_by_the_kernels("torch") == {1}
    assert _threads_seen_by_the_kernels("torch", tensor_threads=0) == {2}
    if native.load() is None:
        pytest.skip("no C compiler for the native kernels")
    assert _threads_seen_by_the_kernels("native") == {2}
