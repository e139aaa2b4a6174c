"""What ``device=auto|cpu|cuda[:i]`` means, for every app, on torch and on onnxruntime.

One resolver, two back ends: ``resolve_device`` gives the torch device name (``auto`` is CUDA when
torch sees a GPU), ``resolve_providers`` the onnxruntime execution providers for the same value
(``auto`` is CUDA when this onnxruntime build has the CUDA provider). ``check_device`` checks the
spelling only and imports nothing, for a schema's ``__post_init__``. Each raises a
``ConfigError`` (or ``MissingDependencyError``: the CUDA build of onnxruntime is absent) naming
``key`` before any work starts. Importing this module imports neither torch nor onnxruntime.
"""

from __future__ import annotations

import re
from typing import Any

from slam_ann.errors import ConfigError, MissingDependencyError

#: The values an app's ``device`` takes (``cuda:<i>`` names one GPU).
DEVICE_CHOICES = ("auto", "cpu", "cuda")
CPU_PROVIDER = "CPUExecutionProvider"
CUDA_PROVIDER = "CUDAExecutionProvider"
_DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?")


def check_device(value: object, key: str = "device") -> str:
    """``value`` normalised (stripped, lower case) when it reads ``auto``, ``cpu`` or
    ``cuda[:i]``; raises ``ConfigError`` naming ``key`` otherwise. Checks no hardware."""
    name = str(value).strip().lower()
    if not _DEVICE.fullmatch(name):
        raise ConfigError(f"{key}: must be auto, cpu or cuda[:i] ({value})")
    return name


def resolve_device(value: object, key: str = "device") -> str:
    """A ``device`` value as a torch device name: ``auto`` is CUDA when torch sees one, else CPU.
    Raises ``ConfigError`` (naming ``key``) for anything else, or for CUDA without a GPU."""
    name = check_device(value, key)
    if name == "cpu":
        return name
    import torch

    if not torch.cuda.is_available():
        if name == "auto":
            return "cpu"
        raise ConfigError(f"{key}: torch sees no CUDA device on this machine ({value})")
    if name == "auto":
        return "cuda"
    index = int(name.partition(":")[2] or 0)
    if index >= torch.cuda.device_count():
        raise ConfigError(f"{key}: no such GPU; torch sees {torch.cuda.device_count()} ({value})")
    return name


def resolve_providers(
    value: object, key: str = "device", available: list[str] | None = None
) -> list[Any]:
    """A ``device`` value as onnxruntime execution providers, best first: ``cpu`` -> CPU;
    ``auto`` -> CUDA then CPU when onnxruntime has the CUDA provider, else CPU; ``cuda[:i]`` ->
    CUDA (device ``i``, as ``(name, {"device_id": i})``) then CPU, or ``MissingDependencyError``
    when this onnxruntime has no CUDA provider. ``available``: the providers onnxruntime offers
    (default: ask it)."""
    name = check_device(value, key)
    if name == "cpu":
        return [CPU_PROVIDER]
    if available is None:
        try:
            import onnxruntime
        except ImportError:
            raise MissingDependencyError(
                f'{key}={name} runs on onnxruntime: pip install "onnxruntime>=1.17" '
                '(or "onnxruntime-gpu" for CUDA)'
            ) from None
        available = list(onnxruntime.get_available_providers())
    if CUDA_PROVIDER not in available:
        if name == "auto":
            return [CPU_PROVIDER]
        raise MissingDependencyError(
            f"{key}: {name} asked for, but this onnxruntime offers {available}; install the GPU "
            'build (pip uninstall onnxruntime && pip install "onnxruntime-gpu>=1.17") or use '
            f"{key}=cpu"
        )
    if ":" in name:
        return [(CUDA_PROVIDER, {"device_id": int(name.partition(":")[2])}), CPU_PROVIDER]
    return [CUDA_PROVIDER, CPU_PROVIDER]
