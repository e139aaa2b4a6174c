"""Robot-side runtime: the exported range corrector applied with onnxruntime and numpy only.

    from slam_ann.runtime import OnnxRangeCorrector
    rc = OnnxRangeCorrector.from_onnx("model.onnx")  # CPU, one thread
    corrected = rc.correct(scan_ranges)               # (B,) or (T, B), same dtype and shape

Importing this package imports neither torch nor onnxruntime (``from_onnx`` loads the latter).
``RangeCorrector``, the old name of ``OnnxRangeCorrector``, still imports with a
``DeprecationWarning``.
"""

import warnings
from typing import Any

from slam_ann.runtime.corrector import (
    DEPRECATED_NAME,
    OnnxRangeCorrector,
    resolve_providers,
    session_options,
)
from slam_ann.runtime.metadata import (
    FORMAT,
    FORMAT_VERSION,
    INPUT_NAME,
    METADATA_KEYS,
    OUTPUT_NAME,
    REQUIRED_KEYS,
)

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "INPUT_NAME",
    "METADATA_KEYS",
    "OUTPUT_NAME",
    "REQUIRED_KEYS",
    "OnnxRangeCorrector",
    "resolve_providers",
    "session_options",
]


def __getattr__(name: str) -> Any:
    # The old name of OnnxRangeCorrector (PEP 562), with a warning on use.
    if name == "RangeCorrector":
        warnings.warn(DEPRECATED_NAME, DeprecationWarning, stacklevel=2)
        return OnnxRangeCorrector
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
