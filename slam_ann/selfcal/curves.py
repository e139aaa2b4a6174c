"""The correction a model applies, and the true one, as curves over readings and distances.

Conventions (m): a corrector maps a reading ``r`` to a corrected distance; its *correction* is
``corrected(r) - r``. A sensor with bias ``b(d)`` reads ``r = d + b(d)`` off a surface at true
distance ``d`` (noise aside), so the true correction at that reading is ``-b(d)``, and the
corrector's error there is ``corrected(d + b(d)) - d``: the learned bias ``r - corrected(r)``
minus the true one, both taken at the same true distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


def corrected_readings(model_path: str | Path, readings: np.ndarray) -> np.ndarray:
    """``(G,)`` the corrected distances (m) a model file (``.onnx`` or ``.ckpt``) gives for
    ``readings (G,)`` (m); readings outside its band pass through unchanged."""
    from slam_ann.sensor.apply import correct_ranges

    r = np.asarray(readings, dtype=np.float32)[None, :]
    return correct_ranges(r, np.zeros(r.shape[1]), model_path)[0].astype(np.float64)


@dataclass(frozen=True, eq=False)
class TrueCurve:
    """The sensor's own curve over true distances ``d (G,)``: ``bias (G,)`` (m) and the noise-free
    ``reading = d + bias`` ``(G,)``."""

    d: np.ndarray
    bias: np.ndarray

    @property
    def reading(self) -> np.ndarray:
        """``(G,)`` noise-free readings (m)."""
        return self.d + self.bias


def true_curve(error_model, d: np.ndarray) -> TrueCurve:
    """``TrueCurve`` of a ``slam_ann.sensor.lds01.RangeErrorModel`` at ``d (G,)`` (m; beam angle
    terms left out: the corrector takes the reading alone)."""
    d = np.asarray(d, dtype=np.float64)
    return TrueCurve(d, np.asarray(error_model.bias(d), dtype=np.float64))


def learned_bias(model_path: str | Path, readings: np.ndarray) -> np.ndarray:
    """``(G,)`` what a model removes at ``readings (G,)``: ``r - corrected(r)`` (m)."""
    r = np.asarray(readings, dtype=np.float64)
    return r - corrected_readings(model_path, r)
