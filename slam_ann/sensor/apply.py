"""Apply a trained range corrector to every beam of a log, before SLAM.

An exported ``.onnx`` model runs through the torch-free runtime (``slam_ann.runtime``); a training
checkpoint (``.ckpt`` / ``.pt``) through the torch module (``slam_ann.sensor.corrector``). Both
leave invalid readings (0.0, outside the corrector's trained band) unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam_ann.errors import ModelFileError
from slam_ann.io.log import ScanLog


def correct_ranges(
    ranges: np.ndarray,
    angles: np.ndarray,
    model_path: str | Path,
    intensities: np.ndarray | None = None,
) -> np.ndarray:
    """Corrected copy of ``ranges (T, B)`` (float32 m) given beam ``angles (B,)``."""
    path = Path(model_path)
    if not path.is_file():
        raise ModelFileError(f"{path}: corrector model not found")
    if path.suffix == ".onnx":
        from slam_ann.runtime import OnnxRangeCorrector

        return OnnxRangeCorrector.from_onnx(path).correct(
            ranges, angles=angles, intensities=intensities
        )
    import torch

    from slam_ann.sensor.corrector import load_corrector

    model = load_corrector(path)
    inten = None if intensities is None else torch.from_numpy(np.asarray(intensities))
    out = model.correct(
        torch.from_numpy(np.asarray(ranges, dtype=np.float32)),
        torch.from_numpy(np.asarray(angles, dtype=np.float32)),
        inten,
    )
    return out.numpy().astype(np.float32)


def correct_log(log: ScanLog, model_path: str | Path) -> ScanLog:
    """The log with every beam corrected by the model at ``model_path`` (``.onnx`` or ``.ckpt``)."""
    ranges = correct_ranges(log.ranges, log.angles, model_path, log.intensities)
    out = log.with_ranges(ranges)
    out.meta["corrector"] = str(model_path)
    return out
