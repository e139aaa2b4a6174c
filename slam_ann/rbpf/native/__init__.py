"""Hand-fused CPU kernels (``kernels.c``), built on first use with the system C compiler.

The shared library is cached under ``$SLAM_ANN_CACHE`` (default ``$XDG_CACHE_HOME/slam-ann`` or
``~/.cache/slam-ann``), keyed by a hash of the source and the compiler command, and loaded with
ctypes: no build step at install time, no torch headers, about a second to compile. When no
compiler is found or the build fails, ``load()`` returns None and the filter runs its tensor
programs instead (``backend: auto``).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("kernels.c")
# No FMA contraction: endpoints must round exactly as the torch reference computes them.
FLAGS = [
    "-O3",
    "-march=native",
    "-fPIC",
    "-shared",
    "-std=c11",
    "-ffp-contract=off",
    "-fno-math-errno",
]
OPENMP = ["-fopenmp"]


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


def _build(cc: str, flags: list[str], target: Path) -> bool:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=target.parent)
    os.close(fd)
    cmd = [cc, *flags, "-o", tmp, str(SOURCE), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            log.info("native kernels: %s failed: %s", " ".join(cmd), proc.stderr.strip()[:500])
            return False
        os.replace(tmp, target)
        return True
    except (OSError, subprocess.SubprocessError) as err:
        log.info("native kernels: build failed: %s", err)
        return False
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@lru_cache(maxsize=1)
def load() -> ctypes.CDLL | None:
    """The kernel library, built if needed; None when it cannot be built or loaded here."""
    if os.environ.get("SLAM_ANN_NATIVE", "1") == "0":
        return None
    cc = _compiler()
    if cc is None or not SOURCE.is_file():
        return None
    source = SOURCE.read_bytes()
    for flags in (FLAGS + OPENMP, FLAGS):
        key = hashlib.sha256(source + " ".join([cc, *flags]).encode()).hexdigest()[:16]
        target = cache_dir() / f"slam_ann_kernels_{key}.so"
        if target.is_file() or _build(cc, flags, target):
            # libgomp reads this when it loads: idle threads sleep instead of spinning, which on a
            # busy 2-core machine otherwise burns CPU time for nothing.
            os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
            try:
                lib = ctypes.CDLL(str(target))
            except OSError as err:
                log.info("native kernels: cannot load %s: %s", target, err)
                continue
            _declare(lib)
            return lib
    return None


def _declare(lib: ctypes.CDLL) -> None:
    p, i64, i32, f32, f64 = (
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_int,
        ctypes.c_float,
        ctypes.c_double,
    )
    geo = [i64, i64, i64, i64]  # width, height, tiles_x, map_words
    lib.score_poses.argtypes = [p, *geo, p, p, p, i64, p, i64, f32, i32, f32, i32, p, i32]
    lib.score_poses.restype = None
    lib.climb.argtypes = [p, *geo, i64, p, p, f64, p, i64, f32, i32, f64, f64, i32, i32, p, p, i32]
    lib.climb.restype = None
    lib.integrate.argtypes = [p, *geo, i64, p, p, p, i64, p, i64, p, i32, f32, i32, p, i64, i32]
    lib.integrate.restype = None
    lib.copy_tiles.argtypes = [p, i64, i64, i64, p, i64, i64]
    lib.copy_tiles.restype = None
    lib.regrid_tiles.argtypes = [p, i64, i64, p, i64, i64, i64, p, i64, i64, i64]
    lib.regrid_tiles.restype = None
