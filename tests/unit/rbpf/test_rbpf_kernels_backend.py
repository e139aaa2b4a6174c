"""backend=compile: a failing torch.compile is one error line, never a silent eager run; the
compiled functions get their arguments whole."""

from __future__ import annotations

import pytest
import torch

from slam_ann.errors import ConfigError
from slam_ann.rbpf import kernels


class CppCompileError(RuntimeError):
    """Named as Inductor's C++ compile failure, which the error line recognises by name."""


@pytest.mark.parametrize(
    "error, said, advice",
    [
        (RuntimeError("no\ntoolchain"), "RuntimeError: no toolchain", "use backend=torch"),
        (
            CppCompileError("C++ compile error\nCommand: g++ kernel.cpp"),
            "CppCompileError: C++ compile error Command: g++ kernel.cpp",
            "retry with an empty cache (TORCHINDUCTOR_CACHE_DIR",
        ),
    ],
)
def test_a_failing_compile_says_so_in_one_line(monkeypatch, error, said, advice):
    def broken(*args, **kwargs):
        raise error

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: broken)
    call = kernels.Kernels._compile(lambda x: x + 1)
    with pytest.raises(ConfigError) as err:
        call(torch.zeros(3))
    msg = str(err.value)
    assert msg.startswith(f"backend=compile: torch.compile failed ({said})")
    assert advice in msg and "backend=torch" in msg and "\n" not in msg


def test_compile_without_a_compiler_is_refused(monkeypatch):
    monkeypatch.setattr(kernels, "compiler_available", lambda device: False)
    with pytest.raises(ConfigError, match="backend=compile needs a C\\+\\+ compiler"):
        kernels.make_kernels("compile", None, None, torch.device("cpu"))


def test_compiled_calls_get_views_detached_and_named_tuples_whole(monkeypatch):
    # The arguments the compiled function sees (torch.compile replaced by the identity): a view
    # arrives without its base (dynamo would guard on the base's layout), and the grid's
    # CellAxes arrive as CellAxes, not as a plain tuple its fields cannot be read from.
    from slam_ann.grid.cells import CellAxes, cell_axes

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: fn)
    seen = {}

    def fn(words, axes):
        seen["base"], seen["axes"] = words._base, axes
        return axes.upper.sum()

    pool = torch.zeros(4, 1024, dtype=torch.int32)
    axes = cell_axes(70, 3, 40)
    out = kernels.Kernels._compile(fn)(pool.view(-1), axes)
    assert seen["base"] is None and isinstance(seen["axes"], CellAxes)
    assert torch.equal(seen["axes"].cells, axes.cells) and float(out) == 68 + 38


def test_compiled_calls_mark_the_batch_dimensions_dynamic(monkeypatch):
    # Every dimension above FIXED_DIM (particles, beams, pool words), in the CellAxes too, is
    # marked before the call; the fixed ones (6 moves, 3 pose fields) are not.
    from slam_ann.grid.cells import cell_axes

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: fn)
    marked = []
    monkeypatch.setattr(
        torch._dynamo, "maybe_mark_dynamic", lambda t, d: marked.append((tuple(t.shape), d))
    )
    call = kernels.Kernels._compile(lambda *a: None)
    axes = cell_axes(40, 2, 30)
    call(torch.zeros(30, 3), torch.zeros(6, 3), torch.zeros(4, 361), axes, 0.05)
    assert sorted(marked) == sorted([((30, 3), 0), ((4, 361), 1), ((70,), 0)])
