"""Typed configuration of ``slam-ann-export`` (values in ``configs/export.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass

from slam_ann.device import check_device
from slam_ann.errors import ConfigError

#: Kept in sync with ``export.onnx_export`` (which imports torch and onnx; this module does not).
FOLDS = ("output", "all", "none")
MIN_OPSET = 17


@dataclass(frozen=True)
class ExportConfig:
    """``slam-ann-export checkpoint=<model.ckpt | best.ckpt | run or sweep dir> out=<model.onnx>``.

    - ``checkpoint``: a Lightning training checkpoint (not an ONNX file: the apps that take the
      exported file call it ``corrector``) (``<run>/model.ckpt``, a sweep's ``best.ckpt``, a file
      from ``save_corrector``) or a folder holding ``best.ckpt`` or ``model.ckpt``.
    - ``out``: the ``.onnx`` file to write (atomically; ``<out stem>.json`` beside it with
      ``sidecar``: metadata, parity figures, the file's sha256).
    - ``opset``: ONNX opset (>= 17). ``fold``: ``output`` | ``all`` | ``none`` (see
      ``export.onnx_export``).
    - ``tolerance``: largest |onnxruntime - torch| accepted, m. ``parity_readings``: readings
      compared, evenly spread over ``[0, (1 + parity_margin) * range_max]``; other features drawn
      with ``seed``. ``device``: ``auto`` | ``cpu`` | ``cuda[:i]``, where the parity check runs
      (torch and onnxruntime, ``slam_ann.device``).
    """

    checkpoint: str = "???"
    out: str = "model.onnx"
    opset: int = MIN_OPSET
    fold: str = "output"
    tolerance: float = 1e-5
    parity_readings: int = 100_000
    parity_margin: float = 0.25
    seed: int = 0
    sidecar: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        check_device(self.device)
        if self.opset < MIN_OPSET:
            raise ConfigError(f"opset must be >= {MIN_OPSET}, got {self.opset}")
        if self.fold not in FOLDS:
            raise ConfigError(f"fold must be one of {list(FOLDS)}, got {self.fold!r}")
        if not self.tolerance >= 0:
            raise ConfigError(f"tolerance must be >= 0 m, got {self.tolerance}")
        if self.parity_readings < 2:
            raise ConfigError(f"parity_readings must be >= 2, got {self.parity_readings}")
        if not self.parity_margin > 0:
            raise ConfigError(
                f"parity_margin must be > 0 (parity must exceed the valid band), got "
                f"{self.parity_margin}"
            )
        if not str(self.out).endswith(".onnx"):
            raise ConfigError(f"out must be an .onnx file, got {self.out!r}")


@dataclass(frozen=True)
class ExportOptions:
    """An app's ONNX export step (``export.onnx_export.export_corrector``; the pipeline's best
    corrector, each self-calibration iteration): ``opset``, ``fold``, parity ``tolerance`` (m)
    over ``parity_readings`` readings spanning ``(1 + parity_margin)`` times the valid band."""

    opset: int = 17
    fold: str = "output"
    tolerance: float = 1e-5
    parity_readings: int = 100_000
    parity_margin: float = 0.25

    def __post_init__(self) -> None:
        if not self.tolerance >= 0 or self.parity_readings < 2 or not self.parity_margin > 0:
            raise ConfigError(
                "export: need tolerance >= 0, parity_readings >= 2, parity_margin > 0; got "
                f"{self.tolerance}, {self.parity_readings}, {self.parity_margin}"
            )
