"""The C heap's settings for a long SLAM run (glibc only; elsewhere these do nothing).

glibc serves a request above its mmap threshold with its own mapping, returned to the OS on
free, and anything below from the heap, whose free space goes back only from the top. By
default the threshold is dynamic: each freed mapping raises it to that size. A filter run frees
table-sized temporaries early on, after which every per-scan array up to that size comes from
the heap, between the small per-scan records that stay: the heap fragments. A fixed 4 MiB mmap
threshold keeps the per-scan arrays out of the heap; fixing it also fixes the top-trim threshold,
which is then raised to 32 MiB so the heap does not give back and fault in those pages every
scan (docs/benchmarks.md, "Memory").

The tensor path on the CPU (``backend=torch``/``compile``) is different: every eager operation
allocates its result, and a hill-climb round's arrays are 1-7 MiB (four corners x particles x
candidates x beams; the heading search's are the largest). Mapped, or trimmed off the top and
grown back, each one faults in its pages afresh: on MIT CSAIL 12.5 M page faults and a fifth of
the process's CPU in the kernel under the profile above. Its own profile (``TENSOR``) raises
the mmap threshold to glibc's largest (32 MiB on 64-bit) and keeps up to 256 MiB free at the
top, so the arrays come from, and go back to, pages already faulted in: 0.18 M faults, 0.86 x
the CPU, 60 MiB more peak RSS at one trial and a quarter more at ten (docs/benchmarks.md,
"Tensor path" and "Memory").

A ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` in the environment wins: the user chose.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass
from functools import cache

#: glibc's mallopt parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Requests above this are mapped, and unmapped on free (see the module docstring).
MMAP_THRESHOLD_BYTES = 4 << 20
#: Free space at the heap's top kept instead of given back (see the module docstring).
TRIM_THRESHOLD_BYTES = 32 << 20


@dataclass(frozen=True)
class HeapProfile:
    """glibc's two thresholds for one kind of run (bytes)."""

    mmap_threshold: int
    trim_threshold: int


#: The C kernels' runs: few, long-lived arrays (module docstring).
NATIVE = HeapProfile(MMAP_THRESHOLD_BYTES, TRIM_THRESHOLD_BYTES)
#: The tensor path on the CPU: many short-lived arrays of 1-7 MiB per operation (module docstring;
#: 32 MiB is glibc's ceiling for the mmap threshold on 64-bit, HEAP_MAX_SIZE / 2).
TENSOR = HeapProfile(32 << 20, 256 << 20)


@cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if not name:
        return None
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return None
    # glibc has both; musl and others lack mallopt or malloc_trim
    return lib if hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim") else None


def tune_heap(profile: HeapProfile = NATIVE) -> dict[str, int]:
    """Fix glibc's mmap and trim thresholds for a SLAM run to ``profile``'s (module docstring);
    a threshold the environment sets is left alone. Process-wide, and may be called again to
    switch profiles. Returns what was set (empty without glibc)."""
    lib = _libc()
    if lib is None:
        return {}
    done = {}
    for env, param, value in (
        ("MALLOC_MMAP_THRESHOLD_", M_MMAP_THRESHOLD, profile.mmap_threshold),
        ("MALLOC_TRIM_THRESHOLD_", M_TRIM_THRESHOLD, profile.trim_threshold),
    ):
        if env not in os.environ and lib.mallopt(param, value) == 1:
            done[env] = value
    return done


def trim_heap() -> bool:
    """Hand the heap's free pages back to the OS (glibc's ``malloc_trim``); False without
    glibc."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True
