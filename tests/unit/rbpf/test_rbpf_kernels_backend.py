"""backend=compile: a failing torch.compile is one error line, never a silent eager run."""

from __future__ import annotations

import pytest
import torch

from slam_ann.errors import ConfigError
from slam_ann.rbpf import kernels


def test_a_failing_compile_says_so_in_one_line(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no\ntoolchain")

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: broken)
    call = kernels.Kernels._compile(lambda x: x + 1)
    with pytest.raises(ConfigError) as err:
        call(torch.zeros(3))
    msg = str(err.value)
    assert msg.startswith("backend=compile: torch.compile failed (RuntimeError: no toolchain)")
    assert "backend=torch" in msg and "\n" not in msg


def test_compile_without_a_compiler_is_refused(monkeypatch):
    monkeypatch.setattr(kernels, "compiler_available", lambda device: False)
    with pytest.raises(ConfigError, match="backend=compile needs a C\\+\\+ compiler"):
        kernels.make_kernels("compile", None, None, torch.device("cpu"))
