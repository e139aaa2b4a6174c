"""Robot-side runtime: the exported range corrector applied with onnxruntime and numpy only.

    from slam_ann.runtime import RangeCorrector
    rc = RangeCorrector.from_onnx("model.onnx")      # CPU, one thread
    corrected = rc.correct(scan_ranges)               # (B,) or (T, B), same dtype and shape

Importing this package imports neither torch nor onnxruntime (``from_onnx`` loads the latter).
"""

from slam_ann.runtime.corrector import RangeCorrector, resolve_providers, session_options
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
    "RangeCorrector",
    "resolve_providers",
    "session_options",
]
