"""Raw and corrected errors of a trained corrector, per split and per distance (m, m^2).

Every corrected MSE is reported beside the raw readings' MSE on the same rows. When the table's
sidecar records the sensor config (the simulator writes it), the irreducible noise variance
``mean(std(d)^2)`` over the same rows is reported too: no corrector can go below it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from slam_ann.sensor.corrector import RangeCorrector
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann_training.data import DISTANCE_DECIMALS, PreparedData, Split


@torch.no_grad()
def corrected(model: RangeCorrector, split: Split) -> np.ndarray:
    """``(M,)`` corrected distances (m) of a split's ``x (M, F)``."""
    p = next(model.parameters())
    x = torch.as_tensor(split.x, dtype=p.dtype, device=p.device)
    return model(x).to("cpu", torch.float64).numpy()


def split_metrics(model: RangeCorrector, split: Split) -> dict[str, Any]:
    """``{raw_mse, corrected_mse, n}`` (m^2) of one split."""
    c = corrected(model, split)
    return {
        "raw_mse": float(np.mean((split.reading - split.d) ** 2)),
        "corrected_mse": float(np.mean((c - split.d) ** 2)),
        "n": len(split),
    }


def per_distance(model: RangeCorrector, split: Split) -> list[dict[str, float]]:
    """Bias (mean error) and std of the error before/after correction at each true distance."""
    c = corrected(model, split)
    key = np.round(split.d, DISTANCE_DECIMALS)
    rows = []
    for v in np.unique(key):
        s = key == v
        raw, cor = split.reading[s] - split.d[s], c[s] - split.d[s]
        ddof = 1 if s.sum() > 1 else 0
        rows.append(
            {
                "distance": float(v),
                "raw_bias": float(raw.mean()),
                "raw_std": float(raw.std(ddof=ddof)),
                "corrected_bias": float(cor.mean()),
                "corrected_std": float(cor.std(ddof=ddof)),
                "n": int(s.sum()),
            }
        )
    return rows


def noise_variance(error_model: RangeErrorModel, split: Split) -> float:
    """Irreducible noise variance ``mean(std(d)^2)`` (m^2) over a split's true distances."""
    return float(np.mean(error_model.std(split.d) ** 2))


def evaluate(model: RangeCorrector, data: PreparedData) -> dict[str, Any]:
    """All split metrics, per-distance stats (test and held-out) and the noise floor if known."""
    out: dict[str, Any] = {
        name: split_metrics(model, getattr(data, name)) if len(getattr(data, name)) else None
        for name in ("train", "val", "test")
    }
    out["heldout"] = split_metrics(model, data.heldout) if data.heldout is not None else None
    out["per_distance"] = per_distance(model, data.test)
    out["heldout_per_distance"] = (
        per_distance(model, data.heldout) if data.heldout is not None else None
    )
    floor = None
    if data.sensor is not None:
        em = RangeErrorModel(data.sensor)
        floor = {"test": noise_variance(em, data.test)}
        floor["test_ratio"] = out["test"]["corrected_mse"] / floor["test"]
        if data.heldout is not None:
            floor["heldout"] = noise_variance(em, data.heldout)
            floor["heldout_ratio"] = out["heldout"]["corrected_mse"] / floor["heldout"]
        floor["source"] = "sidecar sensor config: mean of RangeErrorModel.std(d)^2"
    out["noise_floor"] = floor
    return out
