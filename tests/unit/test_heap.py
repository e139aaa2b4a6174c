"""glibc heap settings (slam_ann.heap): a large request after a larger free is still mapped."""

import os
import subprocess
import sys

import pytest

from slam_ann import heap

pytestmark = pytest.mark.skipif(heap._libc() is None, reason="not glibc")

# In a fresh process: free a 20 MiB mapping (glibc's dynamic threshold then rises to 20 MiB),
# allocate 6 MiB, and print whether the mapped bytes (mallinfo2's hblkhd) grew by it.
PROBE = """
import ctypes, sys
from slam_ann.heap import tune_heap
FIELDS = "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost"
class MI(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in FIELDS.split()]
libc = ctypes.CDLL("libc.so.6")
if not hasattr(libc, "mallinfo2"):
    print("skip"); sys.exit()
libc.mallinfo2.restype = MI
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
from slam_ann.heap import TENSOR
set_ = {"tuned": tune_heap, "tensor": lambda: tune_heap(TENSOR)}.get(sys.argv[1], dict)()
libc.free(libc.malloc(20 << 20))
before = libc.mallinfo2().hblkhd
p = libc.malloc(6 << 20)
print(sorted(set_), libc.mallinfo2().hblkhd - before >= 6 << 20)
libc.free(p)
"""


def probe(mode: str, **env: str) -> str:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode],
        capture_output=True,
        text=True,
        check=True,
        env={**clean, **env},
    )
    return out.stdout.strip()


def test_tuned_heap_maps_large_requests_after_a_larger_free():
    default = probe("default")
    if default == "skip":
        pytest.skip("glibc without mallinfo2")
    # glibc's default: the freed 20 MiB mapping raised the threshold, 6 MiB came from the heap
    assert default == "[] False"
    assert probe("tuned") == "['MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_'] True"


def test_environment_threshold_wins():
    out = probe("tuned", MALLOC_MMAP_THRESHOLD_="33554432")
    if out == "skip":
        pytest.skip("glibc without mallinfo2")
    # the user's 32 MiB threshold stays: 6 MiB comes from the heap, only the trim is set
    assert out == "['MALLOC_TRIM_THRESHOLD_'] False"


def test_tensor_profile_keeps_per_operation_arrays_in_the_heap():
    out = probe("tensor")
    if out == "skip":
        pytest.skip("glibc without mallinfo2")
    # the tensor path's profile: a 6 MiB operation result is served from the heap, not mapped
    assert out == "['MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_'] False"


def test_tensor_path_on_cpu_switches_the_profile(monkeypatch):
    # A torch RBPF on the CPU sets the tensor profile; a native one leaves the heap alone.
    import numpy as np

    from slam_ann.io.log import LaserInfo
    from slam_ann.rbpf import filter as rbpf_filter
    from slam_ann.rbpf import native
    from slam_ann.rbpf.presets import slam_config

    seen = []
    monkeypatch.setattr(rbpf_filter, "tune_heap", seen.append)
    laser, angles = LaserInfo(0.1, 10.0), np.linspace(-1.5, 1.5, 90)
    rbpf_filter.RBPF(slam_config("gmapping"), laser, angles, backend="torch")
    assert seen == [heap.TENSOR]
    if native.load() is None:
        pytest.skip("no C compiler for the native kernels")
    rbpf_filter.RBPF(slam_config("gmapping"), laser, angles, backend="native")
    assert seen == [heap.TENSOR]
