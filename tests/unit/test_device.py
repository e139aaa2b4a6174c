"""slam_ann.device: one meaning of device=auto|cpu|cuda[:i] on torch and on onnxruntime."""

import subprocess
import sys

import pytest
import torch

from slam_ann.device import check_device, resolve_device, resolve_providers
from slam_ann.errors import ConfigError, MissingDependencyError

CPU, CUDA = "CPUExecutionProvider", "CUDAExecutionProvider"


def test_spelling_is_checked_without_hardware():
    assert check_device(" CUDA:1 ") == "cuda:1"
    for bad in ("gpu", "cuda:", "cuda:x", "", "cpu0"):
        with pytest.raises(ConfigError, match=r"device: must be auto, cpu or cuda\[:i\]"):
            check_device(bad)
    with pytest.raises(ConfigError, match=r"^parity\.device: .*\(tpu\)"):
        check_device("tpu", "parity.device")


def test_torch_device():
    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda:0")


def test_onnxruntime_providers_follow_what_onnxruntime_offers():
    assert resolve_providers("cpu", available=[CUDA, CPU]) == [CPU]
    assert resolve_providers("auto", available=[CPU]) == [CPU]
    assert resolve_providers("auto", available=[CUDA, CPU]) == [CUDA, CPU]
    assert resolve_providers("cuda", available=[CUDA, CPU]) == [CUDA, CPU]
    assert resolve_providers("cuda:2", available=[CUDA, CPU]) == [(CUDA, {"device_id": 2}), CPU]
    with pytest.raises(MissingDependencyError, match="onnxruntime-gpu"):
        resolve_providers("cuda", available=[CPU])
    import onnxruntime as ort

    have = ort.get_available_providers()
    assert resolve_providers("auto") == ([CUDA, CPU] if CUDA in have else [CPU])


def test_import_pulls_in_neither_torch_nor_onnxruntime():
    code = (
        "import sys, slam_ann.device as d; d.check_device('auto'); "
        "print(sorted(m for m in ('torch', 'onnxruntime') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
