"""Export a trained ``RangeCorrector`` to ONNX for the robot, checked before it is written.

The graph is built node by node with ``onnx.helper`` (no tracing). The default (``fold=
"output"``) computes the input ``mapminmax`` rounding step by step as the torch module does
and folds the target's inverse ``mapminmax`` into the output layer (5 nodes)::

    ranges [batch, F] -> Gemm(I, -min) -> Gemm(diag(g), -1) -> Gemm(W1, b1) -> Tanh
                      -> Gemm(W2', b2') -> corrected [batch, 1]

with ``W2' = W2 / g_t``, ``b2' = (b2 + 1) / g_t + t_min`` (``g = 2 / (max - min)``, folded in
float64, stored as float32). A Gemm with ``K = 1`` rounds its product and then its sum, so the
first two are exactly ``x - min`` and ``t * g - 1`` in float32; onnxruntime runs them faster
than broadcast Sub/Mul nodes on a ``[batch, 1]`` tensor. ``fold="all"`` also folds the input
side (``W1' = W1 diag(g)``, ``b1' = b1 + W1 c``, ``c = -g min - 1``: 3 nodes, ~2 us faster on a
scan) but a trained first layer has large weights (|W1| ~ 15..40 on [-1, 1] inputs), so
``W1' x + b1'`` rounds differently from the torch module by up to ~5e-6 m, too close to the
1e-5 m parity bound. ``fold="none"`` folds nothing (10 nodes).

Before anything is written: ``onnx.checker`` (full check, with shape inference), the runtime's
own contract check (``slam_ann.runtime.OnnxRangeCorrector.from_bytes``), then parity against the
torch model on ``parity_readings`` readings spanning and exceeding the valid band. A failure
raises ``ModelFileError`` saying why, and writes nothing (an older file at ``path`` stays).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

import slam_ann
from slam_ann.device import resolve_device, resolve_providers
from slam_ann.errors import ConfigError, ModelFileError
from slam_ann.io.atomic import atomic_path, write_text_atomic
from slam_ann.runtime.corrector import OnnxRangeCorrector
from slam_ann.runtime.metadata import BATCH_AXIS, INPUT_NAME, OUTPUT_NAME, encode_metadata
from slam_ann.sensor.corrector import RangeCorrector
from slam_ann_export.config import FOLDS, MIN_OPSET
from slam_ann_export.metadata import corrector_metadata
from slam_ann_export.parity import ParityResult, check_parity, parity_inputs

SUFFIX = ".onnx"
# MIN_OPSET: the oldest opset written (Gemm and Tanh are unchanged since 13). FOLDS: what the
# graph folds into the layers' weights: the output de-normalisation only (default), both
# normalisations or neither (see the module docstring). Both live in slam_ann_export.config.


@dataclass(frozen=True)
class ExportResult:
    """What ``export_corrector`` wrote: ``path`` (and its ``sidecar`` JSON, or None), the
    ``parity`` check, the string ``metadata`` in the file, the graph's ``nodes`` (op types),
    ``opset``, ``ir_version``, ``size_bytes`` and ``sha256`` of the file."""

    path: Path
    sidecar: Path | None
    parity: ParityResult
    metadata: dict[str, str]
    nodes: tuple[str, ...]
    opset: int
    ir_version: int
    size_bytes: int
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        """Plain types (JSON friendly)."""
        return {
            "path": str(self.path),
            "sidecar": None if self.sidecar is None else str(self.sidecar),
            "parity": self.parity.to_dict(),
            "metadata": dict(self.metadata),
            "nodes": list(self.nodes),
            "opset": self.opset,
            "ir_version": self.ir_version,
            "size_bytes": self.size_bytes,
            "sha256": self.sha256,
        }


def _f64(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy()


def _f32(name: str, a: np.ndarray):
    from onnx import numpy_helper

    return numpy_helper.from_array(np.ascontiguousarray(a, dtype=np.float32), name)


def _layers(model: RangeCorrector) -> dict[str, np.ndarray]:
    # The gains as the module computes them (float32 2 / span, 1 for a constant column).
    with torch.no_grad():
        g_in = model._gain(model.in_min, model.in_max)
        g_out = model._gain(model.out_min, model.out_max)
    return {
        "W1": _f64(model.hidden.weight),  # (H, F)
        "b1": _f64(model.hidden.bias),  # (H,)
        "W2": _f64(model.output.weight),  # (1, H)
        "b2": _f64(model.output.bias),  # (1,)
        "in_min": _f64(model.in_min),  # (F,)
        "g_in": _f64(g_in),  # (F,)
        "out_min": _f64(model.out_min),  # (1,)
        "g_out": _f64(g_out),  # (1,)
    }


def _i64(name: str, values: list[int]):
    from onnx import numpy_helper

    return numpy_helper.from_array(np.asarray(values, dtype=np.int64), name)


def _affine_chain(src: str, dst: str, steps: list[tuple[str, str]], width: int, tag: str):
    """Element-wise ``steps`` [(op, constant name)] from ``src (batch, width)`` to ``dst``.

    onnxruntime broadcasts a constant over a ``[batch, 1]`` tensor one row at a time (~4 us per
    op for 360 rows), so a one-column tensor is flattened to ``[batch]`` around the chain."""
    from onnx import helper

    nodes, inits = [], []
    cur = src
    if width == 1:
        inits += [_i64(f"{tag}_flat", [-1]), _i64(f"{tag}_column", [-1, 1])]
        nodes.append(helper.make_node("Reshape", [src, f"{tag}_flat"], [f"{tag}_f"], name=tag))
        cur = f"{tag}_f"
    for k, (op, const) in enumerate(steps):
        last = k == len(steps) - 1
        out = dst if last and width != 1 else f"{tag}_{k}"
        nodes.append(helper.make_node(op, [cur, const], [out], name=f"{tag}_{op.lower()}{k}"))
        cur = out
    if width == 1:
        nodes.append(
            helper.make_node("Reshape", [cur, f"{tag}_column"], [dst], name=f"{tag}_column")
        )
    return nodes, inits


def _graph_nodes(p: dict[str, np.ndarray], fold: str):
    from onnx import helper

    mk = helper.make_node
    F = p["in_min"].shape[0]
    inits, nodes = [], []
    if fold == "all":
        c = -p["g_in"] * p["in_min"] - 1.0  # xn = g x + c
        inits += [_f32("W1", (p["W1"] * p["g_in"][None, :]).T), _f32("b1", p["b1"] + p["W1"] @ c)]
        nodes.append(mk("Gemm", [INPUT_NAME, "W1", "b1"], ["pre"], name="hidden"))
    else:
        # (x - min) * g - 1 rounded step by step as the torch module does: a trained first layer
        # has large weights (|W1| ~ 15..40), so a folded W1' x + b1' rounds differently by up to
        # ~5e-6 m. Gemm with K = 1 rounds the product, then the added C: Gemm(x, I, -min) is
        # x - min, Gemm(t, diag(g), -1) is t * g - 1; onnxruntime runs a [batch, 1] Gemm much
        # faster than a broadcast Sub/Mul, which it walks row by row.
        eye = np.eye(F)
        inits += [
            _f32("eye", eye),
            _f32("neg_in_min", -p["in_min"]),
            _f32("diag_g_in", np.diag(p["g_in"])),
            _f32("minus_one", -np.ones(F)),
            _f32("W1", p["W1"].T),
            _f32("b1", p["b1"]),
        ]
        nodes += [
            mk("Gemm", [INPUT_NAME, "eye", "neg_in_min"], ["x0"], name="mapminmax_sub"),
            mk("Gemm", ["x0", "diag_g_in", "minus_one"], ["xn"], name="mapminmax_gain"),
            mk("Gemm", ["xn", "W1", "b1"], ["pre"], name="hidden"),
        ]
    nodes.append(mk("Tanh", ["pre"], ["act"], name="tansig"))
    if fold == "none":
        inits += [
            _f32("W2", p["W2"].T),
            _f32("b2", p["b2"]),
            _f32("one_out", np.ones(())),
            _f32("g_out", p["g_out"].reshape(())),
            _f32("out_min", p["out_min"].reshape(())),
        ]
        nodes.append(mk("Gemm", ["act", "W2", "b2"], ["yn"], name="output"))
        steps = [("Add", "one_out"), ("Div", "g_out"), ("Add", "out_min")]
        n, i = _affine_chain("yn", OUTPUT_NAME, steps, 1, "unmap")
        nodes += n
        inits += i
    else:
        # y = (W2 h + b2 + 1) / g_t + t_min: the output weights are small, folding costs ~1 ulp.
        W2 = p["W2"] / p["g_out"][0]
        b2 = (p["b2"] + 1.0) / p["g_out"][0] + p["out_min"]
        inits += [_f32("W2", W2.T), _f32("b2", b2)]
        nodes.append(mk("Gemm", ["act", "W2", "b2"], [OUTPUT_NAME], name="output"))
    return nodes, inits


def corrector_graph(
    model: RangeCorrector,
    metadata: Mapping[str, str] | None = None,
    opset: int = MIN_OPSET,
    fold: str = "output",
):
    """The ONNX ``ModelProto`` of ``model``: input ``ranges`` float32 ``[batch, F]`` (columns in
    ``model.features`` order, raw units), output ``corrected`` float32 ``[batch, 1]`` (m).

    ``metadata``: the string ``metadata_props`` (see ``slam_ann.runtime.metadata``); ``opset``
    >= 17; ``fold``: ``"output"`` (5 nodes), ``"all"`` (3 nodes) or ``"none"`` (10 nodes), see
    the module docstring.
    """
    import onnx
    from onnx import TensorProto, helper

    if int(opset) < MIN_OPSET:
        raise ConfigError(f"opset must be >= {MIN_OPSET}, got {opset}")
    params = _layers(model)
    if fold not in FOLDS:
        raise ConfigError(f"fold must be one of {list(FOLDS)}, got {fold!r}")
    nodes, inits = _graph_nodes(params, fold)
    F = model.num_inputs
    graph = helper.make_graph(
        nodes,
        "range_corrector",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [BATCH_AXIS, F])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [BATCH_AXIS, 1])],
        inits,
        doc_string=(
            f"Range corrector H={model.hidden_size}, features {list(model.features)}: "
            f"{INPUT_NAME} float32 [{BATCH_AXIS}, {F}] raw -> {OUTPUT_NAME} float32 "
            f"[{BATCH_AXIS}, 1] metres"
        ),
    )
    opsets = [helper.make_opsetid("", int(opset))]
    proto = helper.make_model(
        graph,
        opset_imports=opsets,
        producer_name="slam-ann",
        producer_version=slam_ann.__version__,
        doc_string="slam-ann range corrector (Jamaludin et al. 2023); see slam_ann.runtime",
    )
    # The oldest IR version that carries this opset, so older onnxruntime builds load the file.
    proto.ir_version = helper.find_min_ir_version_for(opsets)
    proto.model_version = 1
    if metadata:
        helper.set_model_props(proto, dict(metadata))
    onnx.checker.check_model(proto, full_check=False)  # structural only; the export runs full
    return proto


def _sidecar_path(path: Path) -> Path:
    return path.with_suffix(".json")


def export_corrector(
    model: RangeCorrector,
    path: str | os.PathLike,
    *,
    metadata: Mapping[str, Any] | None = None,
    checkpoint: str | os.PathLike | None = None,
    opset: int = MIN_OPSET,
    tolerance: float = 1e-5,
    parity_readings: int = 100_000,
    parity_margin: float = 0.25,
    seed: int = 0,
    fold: str = "output",
    sidecar: bool = True,
    device: str = "cpu",
) -> ExportResult:
    """Export ``model`` to ``path`` (``.onnx``) after the checker, contract and parity checks.

    ``metadata``: typed values (default: ``export.metadata.corrector_metadata(model,
    checkpoint)``); ``tolerance`` (m): the largest |onnxruntime - torch| accepted over
    ``parity_readings`` readings (``export.parity.parity_inputs`` with ``parity_margin`` and
    ``seed``), run on ``device`` (``auto`` | ``cpu`` | ``cuda[:i]``: torch on
    ``slam_ann.device.resolve_device``, onnxruntime on its ``resolve_providers``). With
    ``sidecar``, ``<path stem>.json`` records metadata, parity and the file's hash.
    Raises ``ModelFileError`` (nothing written) when a check fails, ``ConfigError`` on bad options.
    """
    import onnx

    path = Path(path)
    if path.suffix != SUFFIX:
        raise ConfigError(f"out must be an {SUFFIX} file, got {path}")
    if not tolerance >= 0:
        raise ConfigError(f"tolerance must be >= 0 m, got {tolerance}")
    torch_device = resolve_device(device)
    providers = resolve_providers(device)
    model = model.eval()
    values = dict(
        metadata if metadata is not None else corrector_metadata(model, checkpoint=checkpoint)
    )
    values["parity_readings"] = int(parity_readings)
    props = encode_metadata(values)
    proto = corrector_graph(model, props, opset=opset, fold=fold)
    try:
        onnx.checker.check_model(proto, full_check=True)
    except Exception as err:  # noqa: BLE001 - checker and shape-inference errors alike
        raise ModelFileError(
            f"{path}: the exported graph fails onnx.checker ({' '.join(str(err).split())}); "
            "nothing written"
        ) from None
    data = proto.SerializeToString()
    runtime = OnnxRangeCorrector.from_bytes(
        data, source=f"{path} (before writing)", providers=providers
    )
    inputs = parity_inputs(model, parity_readings, parity_margin, seed)
    parity = check_parity(model, runtime, inputs, tolerance, device=torch_device)
    if not parity.passed:
        hint = {"all": " (try fold=output)", "output": " (try fold=none)"}.get(fold, "")
        worst = ", ".join(f"{n}={v:.6g}" for n, v in zip(model.features, parity.worst, strict=True))
        raise ModelFileError(
            f"{path}: parity check failed: max |onnxruntime - torch| = {parity.max_abs_diff:.2e} "
            f"m (at {worst}) over {parity.n} readings exceeds the tolerance {tolerance:g} m; "
            f"nothing written{hint}"
        )
    values["parity_max_abs_diff"] = parity.max_abs_diff
    props = encode_metadata(values)
    onnx.helper.set_model_props(proto, props)
    data = proto.SerializeToString()
    with atomic_path(path, suffix=SUFFIX) as tmp:
        tmp.write_bytes(data)
    result = ExportResult(
        path=path,
        sidecar=_sidecar_path(path) if sidecar else None,
        parity=parity,
        metadata=props,
        nodes=tuple(n.op_type for n in proto.graph.node),
        opset=int(opset),
        ir_version=int(proto.ir_version),
        size_bytes=len(data),
        sha256=hashlib.sha256(data).hexdigest(),
    )
    if sidecar:
        write_text_atomic(result.sidecar, json.dumps(result.to_dict(), indent=2) + "\n")
    return result
