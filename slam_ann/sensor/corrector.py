"""The range corrector network of Jamaludin et al. (2023), with its normalisation inside.

``M`` readings with ``F`` input features (the paper: ``F = 1``, the reading in metres) go through
MATLAB's ``mapminmax`` onto [-1, 1], one hidden layer of ``hidden`` tan-sigmoid neurons
(``tansig(a) = 2 / (1 + exp(-2a)) - 1``, which is exactly ``tanh(a)``), one linear output, and the
inverse ``mapminmax`` of the target: the module maps raw metres to corrected metres and exports as
one graph. The normalisation constants are buffers, so they travel with the ``state_dict``.

Model files are data, not code: ``load_corrector`` reads a Lightning checkpoint (or a file written
by ``save_corrector``) with ``torch.load(weights_only=True)``, without importing Lightning, and
checks every shape and metadata field before building the module.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from torch import nn

from slam_ann.errors import ModelFileError, ShapeError
from slam_ann.io.atomic import atomic_path

#: Input features a corrector may take, in the column order of its input tensor.
FEATURES = ("reading", "beam_angle", "intensity")
#: Key of the corrector's payload inside a checkpoint (a Lightning one or a bare file).
CHECKPOINT_KEY = "range_corrector"
FORMAT = "slam_ann.range_corrector"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class CorrectorInfo:
    """What a trained corrector is and how well it did (MSEs in m^2, ranges in m).

    ``range_min``/``range_max`` is the valid reading band it was trained on (readings outside it,
    and 0.0 dropouts, are passed through unchanged by ``RangeCorrector.correct``). The MSE fields
    are None until known.
    """

    hidden: int
    features: tuple[str, ...] = ("reading",)
    profile: str = "unknown"
    unit: int = 0
    range_min: float = 0.0
    range_max: float = math.inf
    train_mse: float | None = None
    val_mse: float | None = None
    test_mse: float | None = None
    test_raw_mse: float | None = None
    heldout_mse: float | None = None
    heldout_raw_mse: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (lists, floats, str), so ``torch.load(weights_only=True)`` reads it."""
        d = asdict(self)
        d["features"] = list(self.features)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "<dict>") -> CorrectorInfo:
        """Inverse of ``to_dict``; unknown keys go to ``extra``; raises ``ModelFileError``."""
        if not isinstance(d, Mapping):
            raise ModelFileError(f"{source}: corrector info must be a dict, found {type(d)}")
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        extra = dict(kw.pop("extra", {}) or {})
        extra.update({k: v for k, v in d.items() if k not in known})
        if "hidden" not in kw:
            raise ModelFileError(f"{source}: corrector info lacks 'hidden'; found {sorted(d)}")
        try:
            kw["hidden"] = int(kw["hidden"])
            kw["features"] = tuple(str(f) for f in kw.get("features", ("reading",)))
            for k in ("range_min", "range_max"):
                if k in kw:
                    kw[k] = float(kw[k])
        except (TypeError, ValueError) as err:
            raise ModelFileError(f"{source}: malformed corrector info: {err}") from None
        return cls(**kw, extra=extra)


def _check_features(features: Sequence[str]) -> tuple[str, ...]:
    features = tuple(features)
    if not features or len(set(features)) != len(features):
        raise ShapeError(f"corrector features must be distinct and non-empty, got {features}")
    unknown = [f for f in features if f not in FEATURES]
    if unknown:
        raise ShapeError(f"unknown corrector feature(s) {unknown}; expected some of {FEATURES}")
    return features


class RangeCorrector(nn.Module):
    """``(..., F)`` raw features (reading in m first) -> ``(...,)`` corrected distance (m).

    ``hidden`` tan-sigmoid neurons, one linear output, ``mapminmax`` normalisation of inputs and
    output to [-1, 1] held in buffers ``in_min, in_max: (F,)`` and ``out_min, out_max: (1,)``.
    ``info`` carries the metadata saved with the weights.
    """

    def __init__(
        self,
        hidden: int,
        features: Sequence[str] = ("reading",),
        *,
        info: CorrectorInfo | None = None,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__()
        features = _check_features(features)
        if int(hidden) < 1:
            raise ShapeError(f"corrector hidden width must be >= 1, got {hidden}")
        self.hidden_size = int(hidden)
        self.features = features
        F = len(features)
        self.hidden = nn.Linear(F, self.hidden_size, dtype=dtype)
        self.output = nn.Linear(self.hidden_size, 1, dtype=dtype)
        # Identity normalisation until set_normalisation: [-1, 1] maps onto itself.
        self.register_buffer("in_min", -torch.ones(F, dtype=dtype))
        self.register_buffer("in_max", torch.ones(F, dtype=dtype))
        self.register_buffer("out_min", -torch.ones(1, dtype=dtype))
        self.register_buffer("out_max", torch.ones(1, dtype=dtype))
        self.info = info or CorrectorInfo(hidden=self.hidden_size, features=features)

    @property
    def num_inputs(self) -> int:
        """``F``, the number of input features."""
        return len(self.features)

    @property
    def num_parameters(self) -> int:
        """Trainable parameters: ``(F + 2) * hidden + 1``."""
        return sum(p.numel() for p in self.parameters())

    @torch.no_grad()
    def set_normalisation(self, inputs: torch.Tensor, targets: torch.Tensor) -> None:
        """Set the ``mapminmax`` ranges from training data ``inputs (M, F)``, ``targets (M,)``."""
        if inputs.ndim != 2 or inputs.shape[1] != self.num_inputs:
            raise ShapeError(f"inputs must be (M, {self.num_inputs}), got {tuple(inputs.shape)}")
        self.in_min.copy_(inputs.amin(0))
        self.in_max.copy_(inputs.amax(0))
        self.out_min.copy_(targets.amin().reshape(1))
        self.out_max.copy_(targets.amax().reshape(1))

    @staticmethod
    def _gain(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        # mapminmax: y = 2 (x - min) / (max - min) - 1; a constant row gets gain 1, as MATLAB does.
        span = hi - lo
        return torch.where(span > 0, 2.0 / torch.where(span > 0, span, 1.0), 1.0)

    def normalise_input(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., F)`` raw features -> ``(..., F)`` in [-1, 1] over the training range."""
        return (x - self.in_min) * self._gain(self.in_min, self.in_max) - 1.0

    def normalise_target(self, y: torch.Tensor) -> torch.Tensor:
        """``(...,)`` metres -> ``(...,)`` normalised target units."""
        return (y - self.out_min[0]) * self._gain(self.out_min, self.out_max)[0] - 1.0

    def denormalise_target(self, yn: torch.Tensor) -> torch.Tensor:
        """Inverse of ``normalise_target``: ``(...,)`` normalised -> ``(...,)`` metres."""
        return (yn + 1.0) / self._gain(self.out_min, self.out_max)[0] + self.out_min[0]

    @property
    def target_scale(self) -> float:
        """Metres per normalised target unit (multiply a normalised MSE by its square)."""
        return float(1.0 / self._gain(self.out_min, self.out_max)[0])

    def forward_normalised(self, xn: torch.Tensor) -> torch.Tensor:
        """The bare network: ``(..., F)`` normalised inputs -> ``(...,)`` normalised output."""
        return self.output(torch.tanh(self.hidden(xn))).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: (..., F)`` raw features (m, rad, ...) -> ``(...,)`` corrected distance (m)."""
        if x.shape[-1] != self.num_inputs:
            raise ShapeError(
                f"corrector expects (..., {self.num_inputs}) inputs {self.features}, "
                f"got {tuple(x.shape)}"
            )
        return self.denormalise_target(self.forward_normalised(self.normalise_input(x)))

    def stack_features(
        self,
        ranges: torch.Tensor,
        angles: torch.Tensor | None = None,
        intensities: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Build ``(..., B, F)`` inputs from ``ranges (..., B)``, ``angles (B,)`` or
        ``(..., B)`` and ``intensities (..., B)`` in this corrector's feature order."""
        cols = []
        for name in self.features:
            if name == "reading":
                cols.append(ranges)
            elif name == "beam_angle":
                if angles is None:
                    raise ShapeError("this corrector needs beam angles (feature 'beam_angle')")
                cols.append(torch.broadcast_to(angles.to(ranges), ranges.shape))
            else:
                if intensities is None:
                    raise ShapeError("this corrector needs intensities (feature 'intensity')")
                cols.append(intensities.to(ranges))
        return torch.stack(cols, dim=-1)

    @torch.no_grad()
    def correct(
        self,
        ranges: torch.Tensor,
        angles: torch.Tensor | None = None,
        intensities: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Correct every valid reading of ``ranges (..., B)`` (m); 0.0 dropouts and readings
        outside the trained band ``[info.range_min, info.range_max]`` are returned unchanged."""
        x = self.stack_features(ranges, angles, intensities).to(self.in_min.dtype)
        out = self(x).to(ranges.dtype)
        valid = (ranges > 0) & (ranges >= self.info.range_min) & (ranges <= self.info.range_max)
        return torch.where(valid, out, ranges)

    def payload(self) -> dict[str, Any]:
        """The corrector as plain data (float32 weights + info) for a checkpoint entry."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "info": {
                **self.info.to_dict(),
                "hidden": self.hidden_size,
                "features": list(self.features),
            },
            "state_dict": {
                k: v.detach().to("cpu", torch.float32).clone() for k, v in self.state_dict().items()
            },
        }


def _expected_shapes(hidden: int, f: int) -> dict[str, tuple[int, ...]]:
    return {
        "hidden.weight": (hidden, f),
        "hidden.bias": (hidden,),
        "output.weight": (1, hidden),
        "output.bias": (1,),
        "in_min": (f,),
        "in_max": (f,),
        "out_min": (1,),
        "out_max": (1,),
    }


def corrector_from_payload(payload: Mapping[str, Any], source: str = "<payload>") -> RangeCorrector:
    """Build a ``RangeCorrector`` from ``RangeCorrector.payload()`` data, checking every shape."""
    if not isinstance(payload, Mapping):
        raise ModelFileError(f"{source}: corrector entry must be a dict, found {type(payload)}")
    if payload.get("format") != FORMAT:
        raise ModelFileError(
            f"{source}: not a range corrector (format {payload.get('format')!r}, "
            f"expected {FORMAT!r})"
        )
    if int(payload.get("version", -1)) > FORMAT_VERSION:
        raise ModelFileError(
            f"{source}: corrector format version {payload.get('version')} is newer than this "
            f"slam-ann reads ({FORMAT_VERSION}); upgrade slam-ann"
        )
    info = CorrectorInfo.from_dict(payload.get("info", {}), source)
    state = payload.get("state_dict")
    if not isinstance(state, Mapping):
        raise ModelFileError(f"{source}: corrector entry lacks its 'state_dict'")
    return _build(info, state, source)


def _build(info: CorrectorInfo, state: Mapping[str, Any], source: str) -> RangeCorrector:
    try:
        _check_features(info.features)
    except ShapeError as err:
        raise ModelFileError(f"{source}: {err}") from None
    if info.hidden < 1:
        raise ModelFileError(f"{source}: hidden width must be >= 1, found {info.hidden}")
    expected = _expected_shapes(info.hidden, len(info.features))
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ModelFileError(
            f"{source}: corrector weights do not match hidden={info.hidden}, "
            f"features={list(info.features)}: missing {missing}, unexpected {unexpected}"
        )
    for name, shape in expected.items():
        t = state[name]
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != shape:
            found = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ModelFileError(
                f"{source}: tensor {name!r} has shape {found}, expected {shape} "
                f"(hidden={info.hidden}, features={list(info.features)})"
            )
        if not torch.isfinite(t).all():
            raise ModelFileError(f"{source}: tensor {name!r} holds non-finite values")
    model = RangeCorrector(info.hidden, info.features, info=info)
    model.load_state_dict({k: state[k].to(torch.float32) for k in expected})
    return model.eval()


def save_corrector(model: RangeCorrector, path: str | os.PathLike) -> Path:
    """Write ``model`` as a bare corrector file (``{"range_corrector": payload}``), atomically."""
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save({CHECKPOINT_KEY: model.payload()}, tmp)
    return Path(path)


def load_corrector(path: str | os.PathLike) -> RangeCorrector:
    """Load a ``RangeCorrector`` (float32, eval mode) from a Lightning checkpoint or a bare file.

    Reads with ``torch.load(weights_only=True)`` (no Lightning import, no code execution). Takes
    the checkpoint's ``range_corrector`` entry, or else rebuilds the net from Lightning's
    ``hyper_parameters`` (``hidden``, ``features``) and the ``model.*`` tensors of its
    ``state_dict``. Raises ``ModelFileError`` on a missing, unreadable or mismatched file.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: model file not found")
    try:
        with warnings.catch_warnings():
            # A foreign pickle triggers torch's protocol warning before the refusal we report.
            warnings.simplefilter("ignore", UserWarning)
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means "not our file"
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ModelFileError(
            f"{path}: cannot read as a weights-only torch checkpoint: {first}"
        ) from None
    if not isinstance(ckpt, Mapping):
        raise ModelFileError(f"{path}: checkpoint must be a dict, found {type(ckpt).__name__}")
    if CHECKPOINT_KEY in ckpt:
        return corrector_from_payload(ckpt[CHECKPOINT_KEY], str(path))
    hp = ckpt.get("hyper_parameters")
    state = ckpt.get("state_dict")
    if not isinstance(hp, Mapping) or not isinstance(state, Mapping) or "hidden" not in hp:
        raise ModelFileError(
            f"{path}: no {CHECKPOINT_KEY!r} entry and no Lightning hyper_parameters/state_dict "
            f"describing a corrector; found keys {sorted(ckpt)}"
        )
    info = CorrectorInfo.from_dict(
        {k: hp[k] for k in ("hidden", "features", "profile", "unit") if k in hp}, str(path)
    )
    sub = {k[len("model.") :]: v for k, v in state.items() if k.startswith("model.")}
    return _build(info, sub, str(path))
