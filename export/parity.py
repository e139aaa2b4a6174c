"""Parity of an exported graph with the torch corrector it came from.

The check runs both on the same readings, spanning the valid band and beyond it on both sides
(from 0.0 to ``(1 + margin)`` times the band's top, or the training data's top when the band is
open), and compares the bare network outputs: every reading, in band or not, so a graph that is
right only inside the band still fails. ``device`` (``slam_ann.device``) is where both sides run:
the torch model on ``resolve_device(device)``, onnxruntime on ``resolve_providers(device)``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from slam_ann.runtime.corrector import OnnxRangeCorrector
from slam_ann.sensor.corrector import RangeCorrector


@dataclass(frozen=True)
class ParityResult:
    """How an exported graph compares with its torch model (m).

    ``max_abs_diff`` over ``n`` readings, the input row ``worst`` (raw features) where it
    occurs, the ``tolerance`` and ``passed``; ``device``: the torch device of the reference,
    ``provider``: the onnxruntime execution provider the graph ran on.
    """

    n: int
    max_abs_diff: float
    mean_abs_diff: float
    worst: tuple[float, ...]
    tolerance: float
    passed: bool
    device: str = "cpu"
    provider: str = "CPUExecutionProvider"

    def to_dict(self) -> dict:
        """Plain types (JSON friendly)."""
        d = asdict(self)
        d["worst"] = list(self.worst)
        return d


def parity_inputs(
    model: RangeCorrector, n: int = 100_000, margin: float = 0.25, seed: int = 0
) -> np.ndarray:
    """``(n, F)`` float32 raw inputs: readings evenly spread over ``[0, (1 + margin) * top]``
    m (``top`` = ``info.range_max``, or the input normalisation maximum when the band is open),
    other features drawn uniformly over their training range widened by ``margin`` on each side
    (numpy generator seeded by ``seed``)."""
    if n < 2:
        raise ValueError(f"parity needs at least 2 readings, got {n}")
    in_min = model.in_min.detach().double().cpu().numpy()
    in_max = model.in_max.detach().double().cpu().numpy()
    rng = np.random.default_rng(seed)
    x = np.empty((n, model.num_inputs), dtype=np.float32)
    for j, name in enumerate(model.features):
        lo, hi = float(in_min[j]), float(in_max[j])
        if name == "reading":
            band_top = model.info.range_max
            top = band_top if math.isfinite(band_top) else max(hi, model.info.range_min)
            x[:, j] = np.linspace(0.0, (1.0 + margin) * max(top, hi), n)
        else:
            span = max(hi - lo, 1.0)
            x[:, j] = rng.uniform(lo - margin * span, hi + margin * span, n)
    return x


def check_parity(
    model: RangeCorrector,
    exported: OnnxRangeCorrector,
    inputs: np.ndarray,
    tolerance: float = 1e-5,
    device: str = "cpu",
) -> ParityResult:
    """Compare ``model(inputs)`` (torch, in the model's dtype, on the torch ``device``; ``model``
    itself is not moved) with ``exported.predict(inputs)`` (on the providers ``exported`` was
    loaded with).

    ``inputs (M, F)`` float32 raw features. A non-finite output on either side counts as an
    infinite difference.
    """
    ref_model = model if device == "cpu" else copy.deepcopy(model).to(device)
    with torch.no_grad():
        x = torch.from_numpy(np.ascontiguousarray(inputs)).to(device, model.in_min.dtype)
        ref = ref_model.eval()(x).double().cpu().numpy()
    got = exported.predict(inputs).astype(np.float64)
    diff = np.abs(got - ref)
    diff[~(np.isfinite(got) & np.isfinite(ref))] = np.inf
    i = int(np.argmax(diff))
    worst = float(diff[i])
    return ParityResult(
        n=int(len(inputs)),
        max_abs_diff=worst,
        mean_abs_diff=float(np.mean(diff)) if np.isfinite(worst) else math.inf,
        worst=tuple(float(v) for v in inputs[i]),
        tolerance=float(tolerance),
        passed=bool(worst <= tolerance),
        device=str(device),
        provider=exported.providers[0],
    )
