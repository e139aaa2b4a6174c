"""Hand-fused CPU kernels (``kernels.c``), built on first use with the system C compiler.

The shared library is cached under ``$SLAM_ANN_CACHE`` (default ``$XDG_CACHE_HOME/slam-ann`` or
``~/.cache/slam-ann``), keyed by a hash of the source, the compiler's identity (its
``--version``, ``-dumpmachine`` target and this machine's architecture) and the flags, and loaded
with ctypes: no build step at install time, no torch headers, about a second to compile. The
build never uses ``-march=native``: it targets x86-64-v3 only when this CPU has every feature of
that level (``isa_flags``, part of the key), else the architecture's portable baseline, so a cache
shared by machines never hands one of them code for an instruction set it lacks.
When no compiler is found, the cache cannot be written or the build fails, ``load()`` logs why
at WARNING and returns None, and the filter runs its tensor programs instead (``backend: auto``).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

from slam_ann.io.atomic import fsync_dir, fsync_tree

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("kernels.c")
# No FMA contraction: endpoints must round exactly as the torch reference computes them.
# No -march=native: the .so must run on every CPU of the target architecture (see the module doc).
FLAGS = [
    "-O3",
    "-fPIC",
    "-shared",
    "-std=c11",
    "-ffp-contract=off",
    "-fno-math-errno",
    # FP operations never trap here, so the compiler may turn the hill climb's selects and
    # float-int conversions into vector code; it changes no value computed.
    "-fno-trapping-math",
]
OPENMP = ["-fopenmp"]
# x86-64-v3 (AVX2 generation, 2013 on) when this CPU has every feature of the level: the whole
# MIT CSAIL run took ~10 % less CPU than the portable baseline build (slam-ann-slam, /usr/bin/time,
# median of 2 runs each). The level is part of the flags and so of the cache key: a cache shared
# with an older CPU builds its own portable copy instead of loading this one.
X86_64_V3 = ["-march=x86-64-v3"]
CPUINFO = "/proc/cpuinfo"  # where Linux lists the CPU's feature flags
X86_64_V3_CPU_FLAGS = frozenset(
    "avx avx2 bmi1 bmi2 f16c fma abm movbe xsave sse4_1 sse4_2 ssse3 popcnt cx16".split()
)
#: Seconds a compiler gets to say who it is / to build the kernels.
IDENTIFY_TIMEOUT_S, BUILD_TIMEOUT_S = 30, 120


def cache_dir() -> Path:
    """Where built kernels are kept."""
    root = os.environ.get("SLAM_ANN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "slam-ann"
    )
    return Path(root) / "native"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def compiler_identity(cc: str) -> str | None:
    """What the cache key needs to know about ``cc``: the first line of ``cc --version``, its
    ``-dumpmachine`` target triple and this machine's architecture; None when ``cc`` does not
    answer (then it cannot build either)."""
    parts = []
    for arg in ("--version", "-dumpmachine"):
        try:
            proc = subprocess.run(
                [cc, arg], capture_output=True, text=True, timeout=IDENTIFY_TIMEOUT_S
            )
        except (OSError, subprocess.SubprocessError):
            return None
        if proc.returncode != 0:
            return None
        lines = proc.stdout.strip().splitlines()
        parts.append(lines[0].strip() if lines else "")
    return " | ".join([*parts, platform.machine()])


def isa_flags() -> list[str]:
    """``X86_64_V3`` on an x86-64 Linux CPU that reports every feature of that level in
    ``/proc/cpuinfo``; else nothing (the portable baseline of the architecture)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return []
    try:
        with open(CPUINFO, encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return list(X86_64_V3) if X86_64_V3_CPU_FLAGS <= have else []
    except OSError:
        pass
    return []


#: kernels.c's match-target modes (its ``Scoring.mode``): what a beam endpoint's distance is
#: measured to. Passed to the C source as -D flags with the layout below, so neither side spells
#: a bare 0/1/2.
TARGET_CENTRES = 0  # the occupied cell's centre (``MatchTarget.centres``)
TARGET_MEAN_HITS = 1  # the 1/32-cell mean hit point kept in the cell word
TARGET_GMAPPING_MEAN = 2  # the exact mean in the accumulator plane (GMapping's PointAccumulator)

# The word and pool layout the C source is compiled with, in the order its layout() reports it.
LAYOUT_NAMES = (
    "TILE_SHIFT VISITS_SHIFT HITS_SHIFT TARGET_SHIFT TX_SHIFT MAX_VISITS MAX_HITS SUBCELL_SHIFT "
    "Q_MIN Q_MAX H_FREE H_FRESH H_CAP H_ERROR KEY_SHIFT ACC_SHIFT ACC_MAX "
    "TARGET_CENTRES TARGET_MEAN_HITS TARGET_GMAPPING_MEAN"
).split()


#: ``slam_ann.rbpf.config.MatchTarget`` values -> kernels.c's mode constants.
TARGET_MODES = {
    "centres": TARGET_CENTRES,
    "mean_hits": TARGET_MEAN_HITS,
    "gmapping_mean": TARGET_GMAPPING_MEAN,
}


def target_mode(match_target) -> int:
    """kernels.c's mode constant for a ``MatchTarget`` (by its value: no import of the config)."""
    return TARGET_MODES[match_target.value]


def layout_values() -> list[int]:
    """The layout constants (``slam_ann.grid.cells``, ``slam_ann.grid.pool``,
    ``slam_ann.grid.occupancy``) and the target modes in ``LAYOUT_NAMES`` order: what kernels.c
    must be built with."""
    from slam_ann.grid import cells, occupancy, pool

    return [
        cells.TILE_SHIFT, cells.VISITS_SHIFT, cells.HITS_SHIFT, cells.TARGET_SHIFT,
        cells.TX_SHIFT, cells.MAX_VISITS, cells.MAX_HITS, cells.SUBCELL_SHIFT, cells.Q_MIN,
        cells.Q_MAX, pool.FREE_COUNT, pool.NEXT_FRESH, pool.CAPACITY, pool.ERROR,
        occupancy.KEY_SHIFT, cells.ACC_SHIFT, cells.ACC_MAX,
        TARGET_CENTRES, TARGET_MEAN_HITS, TARGET_GMAPPING_MEAN,
    ]  # fmt: skip


def layout_defines() -> list[str]:
    """``-DNAME=(value)`` flags giving kernels.c the layout."""
    pairs = zip(LAYOUT_NAMES, layout_values(), strict=True)
    return [f"-D{name}=({value})" for name, value in pairs]


def built_layout(lib: ctypes.CDLL) -> list[int]:
    """The layout ``lib`` was compiled with (its ``layout()``), in ``LAYOUT_NAMES`` order."""
    out = (ctypes.c_int64 * len(LAYOUT_NAMES))()
    lib.layout(out)
    return list(out)


def cache_key(source: bytes, identity: str, flags: list[str]) -> str:
    """The build's cache key: a hash of the kernel source, the compiler identity and flags."""
    blob = source + b"\0" + identity.encode() + b"\0" + " ".join(flags).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _build(cc: str, flags: list[str], target: Path) -> str | None:
    # Returns None when built, else why not (one line). Every step is inside the try: an
    # unwritable cache must mean "no native kernels", never an exception in the filter.
    tmp = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=target.parent)
        os.close(fd)
        cmd = [cc, *flags, "-o", tmp, str(SOURCE), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
        if proc.returncode != 0:
            detail = " ".join(proc.stderr.split())[:300] or f"exit status {proc.returncode}"
            return f"{' '.join(cmd)} failed: {detail}"
        # Flushed before and after the rename: after a power cut a cached library that is
        # empty or torn would load as "built" on every later run.
        fsync_tree(tmp)
        os.replace(tmp, target)
        fsync_dir(target.parent)
        return None
    except (OSError, subprocess.SubprocessError) as err:
        return f"cannot build into {target.parent}: {type(err).__name__}: {err}"
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


@lru_cache(maxsize=1)
def load() -> ctypes.CDLL | None:
    """The kernel library, built if needed; None when it cannot be built or loaded here (the
    reason is logged at WARNING; ``SLAM_ANN_NATIVE=0`` turns the kernels off silently)."""
    if os.environ.get("SLAM_ANN_NATIVE", "1") == "0":
        return None
    cc = _compiler()
    if cc is None:
        log.warning(
            "native kernels: no C compiler (tried $CC, cc, gcc, clang); using the tensor programs"
        )
        return None
    if not SOURCE.is_file():
        log.warning("native kernels: %s is missing; using the tensor programs", SOURCE)
        return None
    identity = compiler_identity(cc)
    if identity is None:
        log.warning(
            "native kernels: %s does not answer --version / -dumpmachine; using the tensor "
            "programs",
            cc,
        )
        return None
    source = SOURCE.read_bytes()
    reasons = []
    isa = isa_flags()
    base = FLAGS + layout_defines()
    candidates = [base + OPENMP, base]
    if isa:  # a compiler too old for the level falls back to the portable build
        candidates.insert(0, isa + base + OPENMP)
    for flags in candidates:
        target = cache_dir() / f"slam_ann_kernels_{cache_key(source, identity, flags)}.so"
        if not target.is_file():
            why = _build(cc, flags, target)
            if why is not None:
                reasons.append(why)
                continue
        try:
            lib = ctypes.CDLL(str(target))
            _declare(lib)
        except (OSError, AttributeError) as err:  # AttributeError: a symbol is missing
            reasons.append(f"cannot load {target}: {err}")
            continue
        if flags is base and reasons:
            log.warning("native kernels: built without OpenMP (single-threaded): %s", reasons[0])
        return lib
    log.warning("native kernels: %s; using the tensor programs", "; ".join(reasons))
    return None


def release_scratch() -> None:
    """Free the kernels' per-thread scratch (one byte per map cell and thread) after a run; a
    no-op when the library was never loaded (it is not built for this)."""
    if load.cache_info().currsize == 0:
        return
    lib = load()
    if lib is not None:
        import torch

        lib.release_scratch(max(1, torch.get_num_threads()))


def check(failed: int, kernel: str) -> None:
    """Raise ``AllocationError`` when a kernel reports ``failed`` bytes it could not allocate
    (its return value; 0 when every allocation succeeded)."""
    if failed:
        from slam_ann.errors import AllocationError

        raise AllocationError(
            f"native kernels ({kernel}): could not allocate {failed} bytes "
            f"({failed / 2**20:.1f} MiB); fewer trials per batch (batch_size) or particles, or a "
            "smaller map, need less"
        )


def _declare(lib: ctypes.CDLL) -> None:
    p, i64, i32, f32, f64 = (
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_int,
        ctypes.c_float,
        ctypes.c_double,
    )
    # (slam_ann/grid/pool.py)
    # tiles, accumulators (or NULL), table, tiles_per_map, width, height, tiles_x
    geo = [p, p, p, i64, i64, i64, i64]
    lib.score_poses.argtypes = [*geo, p, p, p, i64, p, i64, f32, i32, f32, i32, i32, p, i32]
    lib.score_poses.restype = i64  # bytes of a failed allocation, 0 when none
    lib.climb.argtypes = [
        *geo,
        i64,
        p,
        p,
        f64,
        p,
        i64,
        f32,
        i32,
        f64,
        f64,
        i32,
        i32,
        i32,
        f64,
        f64,
        f64,
        i32,
        f64,
        p,
        p,
        i32,
    ]
    lib.climb.restype = i64  # bytes of a failed allocation, 0 when none
    # ... refcount, free stack, header, P, rot, shift, free pts, F, free beams (or NULL), hit
    # pts, E, offsets, O, fullness, border, by_centres, threads
    lib.integrate.argtypes = [
        *geo, p, p, p, i64, p, p, p, i64, p, p, i64, p, i32, f32, i32, i32, i32
    ]  # fmt: skip
    lib.integrate.restype = i64  # bytes of a failed allocation, 0 when none
    lib.layout.argtypes = [p]
    lib.layout.restype = None
    lib.release_scratch.argtypes = [i32]
    lib.release_scratch.restype = None
