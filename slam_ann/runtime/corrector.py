"""The robot-side range corrector: an exported ONNX model applied with onnxruntime and numpy.

Importing this module imports neither torch nor onnxruntime (onnxruntime is loaded by
``from_onnx``), so a robot needs ``numpy`` and ``onnxruntime`` only. The file contract (input
``ranges`` float32 ``[batch, F]``, output ``corrected`` float32 ``[batch, 1]``, metadata keys)
is in ``slam_ann.runtime.metadata``; ``from_onnx`` checks all of it, then runs a probe of two
readings (1 m and the band's middle) that must give a finite ``[2, 1]`` float32 result, and
refuses a file that does not keep it with a ``ModelFileError`` naming the file and what is wrong.

Speed: one session with one intra-op and one inter-op thread, sequential execution, every graph
optimisation; ``correct`` runs through an I/O binding onto buffers preallocated per reading
count (one scan size is the common case), so a call costs one copy in, one run and the masking.
An ``OnnxRangeCorrector`` reuses those buffers: use one per thread.

``OnnxRangeCorrector`` was called ``RangeCorrector`` (the torch network's name,
``slam_ann.sensor.corrector.RangeCorrector``); the old name still imports from here and from
``slam_ann.runtime``, with a ``DeprecationWarning``.
"""

from __future__ import annotations

import os
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.device import CPU_PROVIDER, check_device
from slam_ann.device import resolve_providers as device_providers
from slam_ann.errors import ConfigError, MissingDependencyError, ModelFileError, ShapeError
from slam_ann.runtime.metadata import BATCH_AXIS, INPUT_NAME, OUTPUT_NAME, decode_metadata

#: Execution-provider choices: names -> onnxruntime provider lists ("auto": CUDA when present).
PROVIDER_CHOICES = ("cpu", "cuda", "auto")
#: I/O buffers kept for this many distinct reading counts (a scan size, a log size); the least
#: recently used is dropped beyond it, so memory stays bounded when sizes vary.
BUFFER_CACHE_SIZE = 4
FLOAT_TENSOR = "tensor(float)"
#: The load-time probe's first reading (m); the second is the middle of the model's band.
PROBE_READING_M = 1.0
DEPRECATED_NAME = (
    "slam_ann.runtime.RangeCorrector is now OnnxRangeCorrector (RangeCorrector is the torch "
    "network, slam_ann.sensor.corrector.RangeCorrector)"
)


def _onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise MissingDependencyError(
            'the ONNX range corrector needs onnxruntime: pip install "onnxruntime>=1.17" '
            '(or "onnxruntime-gpu" for CUDA)'
        ) from None
    return onnxruntime


def resolve_providers(providers: str | Sequence[str] | None = None) -> list[Any]:
    """onnxruntime execution providers for ``providers``: ``None``/``"cpu"`` -> CPU;
    ``"cuda[:i]"`` -> CUDA then CPU (raises ``MissingDependencyError`` when onnxruntime has no CUDA
    provider); ``"auto"`` -> CUDA when available, else CPU (the apps' ``device`` values, through
    ``slam_ann.device.resolve_providers``); a list of provider names (or onnxruntime's
    ``(name, options)`` pairs) as given."""
    ort = _onnxruntime()
    available = ort.get_available_providers()
    if providers is None:
        return [CPU_PROVIDER]
    if isinstance(providers, str):
        try:
            check_device(providers, "providers")
        except ConfigError:
            raise ConfigError(
                f"providers must be one of {list(PROVIDER_CHOICES)} or a list of onnxruntime "
                f"provider names, got {providers!r}"
            ) from None
        return device_providers(providers, "providers", available)
    chosen = [p if isinstance(p, tuple) else str(p) for p in providers]
    names = [p[0] if isinstance(p, tuple) else p for p in chosen]
    unknown = [p for p in names if p not in available]
    if not names or unknown:
        raise ConfigError(f"execution providers {unknown or names} not available; have {available}")
    return chosen


def session_options(threads: int = 1) -> Any:
    """``onnxruntime.SessionOptions`` for low latency on ``threads`` cores: ``threads`` intra-op
    threads, one inter-op thread, sequential execution, all graph optimisations, no spinning."""
    if int(threads) < 1:
        raise ConfigError(f"threads must be >= 1, got {threads}")
    ort = _onnxruntime()
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # A busy-waiting worker pool costs a core between calls; a scan every 0.2 s does not need it.
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.log_severity_level = 3  # errors only: the model-file checks below report problems
    return so


class OnnxRangeCorrector:
    """A trained range corrector loaded from an exported ONNX file (numpy in, numpy out).

    Build with ``from_onnx(path)`` (or ``from_bytes``). ``info`` holds the decoded metadata
    (``features``, ``hidden``, ``profile``, ``range_min``/``range_max`` in m, the MSEs in m^2, the
    package version, creation time and config hash). ``correct`` applies it to scans.
    """

    def __init__(self, session: Any, source: str) -> None:
        self._session = session
        self.source = source
        try:
            # onnxruntime decodes the names and metadata strings of the file as UTF-8 only here
            props = dict(session.get_modelmeta().custom_metadata_map)
            self._check_io(session, source)
        except UnicodeDecodeError as err:
            raise ModelFileError(
                f"{source}: ONNX metadata or I/O names are not UTF-8: byte "
                f"{err.object[err.start]:#04x} at offset {err.start} of {err.object[:60]!r}"
            ) from None
        self.info: dict[str, Any] = decode_metadata(props, source)
        self.features: tuple[str, ...] = self.info["features"]
        F = int(session.get_inputs()[0].shape[1])
        if F != len(self.features):
            raise ModelFileError(
                f"{source}: input {INPUT_NAME!r} has {F} feature column(s) but the metadata "
                f"lists {len(self.features)}: {list(self.features)}"
            )
        self.range_min = float(self.info["range_min"])
        self.range_max = float(self.info["range_max"])
        self._column = {name: j for j, name in enumerate(self.features)}
        self._reading_only = self.features == ("reading",)
        self._buffers: OrderedDict[int, tuple[np.ndarray, np.ndarray, Any]] = OrderedDict()
        self._probe()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_onnx(
        cls,
        path: str | os.PathLike,
        providers: str | Sequence[str] | None = None,
        threads: int = 1,
    ) -> OnnxRangeCorrector:
        """Load ``path`` (an ``.onnx`` file written by ``slam-ann-export``).

        ``providers``: ``None``/``"cpu"`` (default), ``"cuda"``, ``"auto"`` or a list of
        onnxruntime provider names (see ``resolve_providers``); ``threads``: intra-op threads.
        Raises ``ModelFileError`` when the file is missing, not ONNX, or breaks the contract
        (input/output names, float32, rank 2 ``[batch, F]``, required metadata, a probe of two
        readings that must run and give a finite ``[2, 1]`` result).
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"{path}: ONNX model file not found")
        return cls._load(str(path), str(path), providers, threads)

    @classmethod
    def from_bytes(
        cls,
        data: bytes,
        source: str = "<bytes>",
        providers: str | Sequence[str] | None = None,
        threads: int = 1,
    ) -> OnnxRangeCorrector:
        """As ``from_onnx``, from a serialised model (``source`` names it in errors)."""
        return cls._load(bytes(data), source, providers, threads)

    @classmethod
    def _load(cls, model: str | bytes, source: str, providers, threads: int) -> OnnxRangeCorrector:
        ort = _onnxruntime()
        chosen = resolve_providers(providers)
        so = session_options(threads)
        try:
            session = ort.InferenceSession(model, sess_options=so, providers=chosen)
        except Exception as err:  # noqa: BLE001 - any onnxruntime load failure: not a usable model
            detail = " ".join(str(err).split())[:300]
            raise ModelFileError(
                f"{source}: cannot load as an ONNX model ({type(err).__name__}: {detail})"
            ) from None
        return cls(session, source)

    @staticmethod
    def _check_io(session: Any, source: str) -> None:
        inputs, outputs = session.get_inputs(), session.get_outputs()
        names_in = [i.name for i in inputs]
        names_out = [o.name for o in outputs]
        if names_in != [INPUT_NAME] or names_out != [OUTPUT_NAME]:
            raise ModelFileError(
                f"{source}: expected one input {INPUT_NAME!r} and one output {OUTPUT_NAME!r}, "
                f"found inputs {names_in} and outputs {names_out}"
            )
        for what, node, width in (("input", inputs[0], None), ("output", outputs[0], 1)):
            expect = f"float32 [{BATCH_AXIS}, {'F' if width is None else width}]"
            if node.type != FLOAT_TENSOR:
                raise ModelFileError(
                    f"{source}: {what} {node.name!r} has type {node.type}, expected {expect}"
                )
            shape = list(node.shape)
            if len(shape) != 2:
                raise ModelFileError(
                    f"{source}: {what} {node.name!r} has shape {shape} (rank {len(shape)}), "
                    f"expected {expect}"
                )
            if isinstance(shape[0], int):
                raise ModelFileError(
                    f"{source}: {what} {node.name!r} has a fixed batch size {shape[0]}, "
                    f"expected a dynamic first axis: {expect}"
                )
            if not isinstance(shape[1], int) or shape[1] < 1 or (width and shape[1] != width):
                raise ModelFileError(
                    f"{source}: {what} {node.name!r} has shape {shape}, expected {expect} with a "
                    "fixed feature axis"
                )

    def _probe(self) -> None:
        # A graph can load and still fail or give NaN on its first scan (a bias of the wrong
        # shape, a NaN weight): run it once now, so that the error names this file, not a bag.
        hi = self.range_max if np.isfinite(self.range_max) else self.range_min + 2 * PROBE_READING_M
        readings = [PROBE_READING_M, 0.5 * (self.range_min + hi)]
        x = np.zeros((len(readings), self.num_inputs), dtype=np.float32)  # angle 0, intensity 0
        x[:, self._column["reading"]] = readings
        what = f"a probe of readings {[round(r, 6) for r in readings]} m"
        opts = _onnxruntime().RunOptions()
        opts.log_severity_level = 4  # fatal only: the ModelFileError below reports a failure
        try:
            out = self._session.run([OUTPUT_NAME], {INPUT_NAME: x}, opts)[0]
        except Exception as err:  # noqa: BLE001 - any onnxruntime run failure: not a usable model
            detail = " ".join(str(err).split())[:300]
            raise ModelFileError(
                f"{self.source}: the model fails on {what} ({type(err).__name__}: {detail})"
            ) from None
        out = np.asarray(out)
        if out.shape != (len(readings), 1) or out.dtype != np.float32:
            raise ModelFileError(
                f"{self.source}: {what} gave {OUTPUT_NAME!r} {out.dtype} of shape "
                f"{list(out.shape)}, expected float32 [{len(readings)}, 1]"
            )
        if not np.isfinite(out).all():
            raise ModelFileError(
                f"{self.source}: {what} gave non-finite corrections {out[:, 0].tolist()}; "
                "the model's weights hold NaN or inf"
            )

    # ------------------------------------------------------------------ properties
    @property
    def num_inputs(self) -> int:
        """``F``, the number of input feature columns."""
        return len(self.features)

    @property
    def hidden(self) -> int:
        """``H``, the hidden width."""
        return int(self.info["hidden"])

    @property
    def providers(self) -> list[str]:
        """The execution providers the session runs on (first = preferred)."""
        return list(self._session.get_providers())

    def __repr__(self) -> str:
        return (
            f"OnnxRangeCorrector({self.source!r}, H={self.hidden}, features={list(self.features)}, "
            f"band=[{self.range_min:g}, {self.range_max:g}] m, providers={self.providers})"
        )

    # ------------------------------------------------------------------ applying
    def predict(self, x: np.ndarray) -> np.ndarray:
        """The bare network on ``x (M, F)`` raw features -> ``(M,)`` float32 metres (no
        masking: every row is corrected, in band or not)."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.num_inputs:
            raise ShapeError(
                f"{self.source}: predict expects (M, {self.num_inputs}) inputs "
                f"{list(self.features)}, got {x.shape}"
            )
        return self._session.run([OUTPUT_NAME], {INPUT_NAME: x})[0][:, 0]

    def valid_mask(self, ranges: np.ndarray) -> np.ndarray:
        """``(...,)`` bool: readings the corrector changes (> 0, inside
        ``[range_min, range_max]``, finite)."""
        r = np.asarray(ranges)
        valid = (r >= self.range_min) & (r <= self.range_max) & np.isfinite(r)
        if self.range_min <= 0.0:
            valid &= r > 0
        return valid

    def _bound(self, n: int) -> tuple[np.ndarray, np.ndarray, Any]:
        entry = self._buffers.get(n)
        if entry is not None:
            self._buffers.move_to_end(n)
            return entry
        inp = np.empty((n, self.num_inputs), dtype=np.float32)
        out = np.empty((n, 1), dtype=np.float32)
        binding = self._session.io_binding()
        binding.bind_input(INPUT_NAME, "cpu", 0, np.float32, [n, self.num_inputs], inp.ctypes.data)
        binding.bind_output(OUTPUT_NAME, "cpu", 0, np.float32, [n, 1], out.ctypes.data)
        # the output's one column as a flat view: what correct() reads
        self._buffers[n] = entry = (inp, out.reshape(n), binding)
        while len(self._buffers) > BUFFER_CACHE_SIZE:
            self._buffers.popitem(last=False)
        return entry

    def _column_of(self, name: str, values: Any, shape: tuple[int, ...]) -> np.ndarray:
        if values is None:
            raise ShapeError(
                f"{self.source}: this corrector takes features {list(self.features)}; "
                f"pass {'angles' if name == 'beam_angle' else 'intensities'}="
            )
        v = np.asarray(values)
        try:
            return np.broadcast_to(v, shape).reshape(-1)
        except ValueError:
            arg = "angles" if name == "beam_angle" else "intensities"
            raise ShapeError(
                f"{self.source}: {arg} of shape {v.shape} do not match ranges of shape {shape} "
                f"(expected {shape[-1:]} or {shape})"
            ) from None

    def correct(
        self,
        ranges: np.ndarray,
        angles: np.ndarray | None = None,
        intensities: np.ndarray | None = None,
    ) -> np.ndarray:
        """Corrected copy of ``ranges``: one scan ``(B,)`` or many ``(T, B)`` (any ``(..., B)``), m.

        Readings in the valid band ``[range_min, range_max]`` (and > 0) are corrected; 0.0 and
        out-of-band readings pass through unchanged (still invalid); NaN and +-inf become 0.0
        (invalid). The output has the input's shape and floating dtype (computed in float32).
        ``angles (B,)`` or ``(..., B)`` rad and ``intensities (..., B)`` are needed only when the
        model takes them (features ``beam_angle``, ``intensity``) and ignored otherwise.
        """
        r = np.asarray(ranges)
        if r.dtype.kind != "f" or r.ndim == 0:
            raise ShapeError(
                f"{self.source}: ranges must be a float array (B,) or (T, B), got dtype "
                f"{r.dtype} and shape {r.shape}"
            )
        flat = r if r.ndim == 1 else r.reshape(-1)
        if flat.size == 0:
            return r.copy()
        inp, corrected, binding = self._bound(flat.size)
        if self._reading_only:
            inp[:, 0] = flat
        else:
            for name, j in self._column.items():
                if name == "reading":
                    inp[:, j] = flat
                elif name == "beam_angle":
                    inp[:, j] = self._column_of(name, angles, r.shape)
                else:
                    inp[:, j] = self._column_of(name, intensities, r.shape)
        self._session.run_with_iobinding(binding)
        # Python-float bounds compare in the array's own dtype, as the torch module does; NaN
        # compares false, so it is never valid.
        valid = flat >= self.range_min
        valid &= flat <= self.range_max
        if self.range_min <= 0.0:
            valid &= flat > 0
        res = np.where(valid, corrected, flat)
        finite = np.isfinite(flat)
        if not finite.all():
            res[~finite] = 0.0
        if res.dtype != r.dtype:
            res = res.astype(r.dtype)
        return res if r.ndim == 1 else res.reshape(r.shape)


def __getattr__(name: str) -> Any:
    # The old name of OnnxRangeCorrector, kept importable (PEP 562) with a warning on use.
    if name == "RangeCorrector":
        warnings.warn(DEPRECATED_NAME, DeprecationWarning, stacklevel=2)
        return OnnxRangeCorrector
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
