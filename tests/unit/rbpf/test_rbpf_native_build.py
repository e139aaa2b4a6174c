"""Building the native kernels: a portable build, a cache keyed by the compiler, and a fallback
to the tensor programs (with a WARNING saying why) whenever the build cannot happen."""

from __future__ import annotations

import logging
import shutil

import pytest

from slam_ann.rbpf import native

HAVE_CC = native._compiler() is not None


def test_the_build_is_portable():
    assert not any(f.startswith(("-march", "-mtune", "-mcpu")) for f in native.FLAGS)


def test_the_cache_key_follows_the_compiler_and_target():
    src = b"int f(void) { return 0; }"
    gcc12 = "cc (Debian 12.2.0) 12.2.0 | x86_64-linux-gnu | x86_64"
    gcc13 = "cc (Debian 13.1.0) 13.1.0 | x86_64-linux-gnu | x86_64"
    arm = "cc (Debian 12.2.0) 12.2.0 | aarch64-linux-gnu | aarch64"
    keys = {native.cache_key(src, ident, native.FLAGS) for ident in (gcc12, gcc13, arm)}
    assert len(keys) == 3
    assert native.cache_key(src, gcc12, native.FLAGS) != native.cache_key(
        src, gcc12, native.FLAGS + native.OPENMP
    )


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_identity_names_version_and_target():
    ident = native.compiler_identity(native._compiler())
    assert ident is not None and ident.count(" | ") == 2


def test_an_unwritable_cache_falls_back_with_a_warning(tmp_path, monkeypatch, caplog):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    monkeypatch.setenv("SLAM_ANN_CACHE", str(a_file))  # the cache would be under a file
    monkeypatch.delenv("SLAM_ANN_NATIVE", raising=False)
    with caplog.at_level(logging.WARNING, logger=native.__name__):
        assert native.load.__wrapped__() is None
    text = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert "using the tensor programs" in text
    if HAVE_CC:
        assert "cannot build into" in text


def test_a_compiler_that_does_not_answer_falls_back_with_a_warning(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CC", shutil.which("false") or "false")
    monkeypatch.setenv("SLAM_ANN_CACHE", str(tmp_path))
    with caplog.at_level(logging.WARNING, logger=native.__name__):
        assert native.load.__wrapped__() is None
    assert any("does not answer" in r.getMessage() for r in caplog.records)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_a_failed_openmp_build_says_so(tmp_path, monkeypatch, caplog):
    # A compiler without OpenMP (Apple clang): the plain build is used, and the log says why.
    real = shutil.which(native._compiler())
    fake = tmp_path / "cc-no-openmp"
    fake.write_text(
        '#!/bin/sh\nfor a in "$@"; do [ "$a" = -fopenmp ] && { echo \'unsupported option '
        "-fopenmp' >&2; exit 1; }; done\nexec " + real + ' "$@"\n'
    )
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv("SLAM_ANN_CACHE", str(tmp_path / "cache"))
    with caplog.at_level(logging.WARNING, logger=native.__name__):
        lib = native.load.__wrapped__()
    assert lib is not None
    msgs = [r.getMessage() for r in caplog.records]
    assert any("without OpenMP" in m and "-fopenmp" in m for m in msgs)


def test_isa_level_only_when_the_cpu_has_every_feature(monkeypatch, tmp_path):
    import builtins
    import platform

    from slam_ann.rbpf import native as nat

    real_open = builtins.open

    def with_flags(flags: str):
        cpuinfo = tmp_path / "cpuinfo"
        cpuinfo.write_text(f"processor : 0\nflags : {flags}\n")

        def fake_open(path, *a, **k):
            return real_open(cpuinfo if path == nat.CPUINFO else path, *a, **k)

        monkeypatch.setattr(builtins, "open", fake_open)
        monkeypatch.setattr(platform, "machine", lambda: "x86_64")
        return nat.isa_flags()

    full = " ".join(sorted(nat.X86_64_V3_CPU_FLAGS)) + " sse sse2"
    assert with_flags(full) == nat.X86_64_V3
    assert with_flags(full.replace("avx2", "")) == []
    monkeypatch.setattr(platform, "machine", lambda: "aarch64")
    assert nat.isa_flags() == []
    # The level is part of the flags, hence of the cache key.
    assert nat.cache_key(b"src", "cc", nat.X86_64_V3 + nat.FLAGS) != nat.cache_key(
        b"src", "cc", nat.FLAGS
    )


@pytest.mark.skipif(native.load() is None, reason="no C compiler for the native kernels")
def test_the_kernels_are_built_with_the_python_layout():
    # The word and pool layout lives in slam_ann.grid.{cells,pool,occupancy}; kernels.c gets it
    # as -D flags and reports back what it was compiled with.
    lib = native.load()
    assert native.built_layout(lib) == native.layout_values()
    assert len(native.layout_values()) == len(native.LAYOUT_NAMES)
    flags = native.layout_defines()
    assert all(f.startswith("-D") for f in flags) and len(flags) == len(native.LAYOUT_NAMES)


def test_the_source_names_no_layout_number_of_its_own():
    # Every layout constant must come from the build flags: a #define in the source would shadow
    # nothing (the flag wins with a redefinition warning) but could silently drift.
    src = native.SOURCE.read_text()
    for name in native.LAYOUT_NAMES:
        assert f"#define {name} " not in src, name
