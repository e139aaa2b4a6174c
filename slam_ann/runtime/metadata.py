"""What an exported range-corrector ONNX file promises: its I/O contract and metadata keys.

The graph (``export.onnx_export`` writes it) has one input and one output:

* ``ranges``: float32 ``[batch, F]``, raw features in metres (and radians, intensity units) in
  the column order of the ``features`` key (e.g. ``reading`` or ``reading,beam_angle``);
  ``batch`` is a dynamic axis (one scan: ``B`` rows; a log: ``T * B`` rows);
* ``corrected``: float32 ``[batch, 1]``, the corrected distance in metres.

The graph is the bare network with its normalisation folded in; it does not mask invalid
readings: ``slam_ann.runtime.RangeCorrector.correct`` does (0.0 and out-of-band readings pass
through, NaN/inf become 0.0).

Metadata (``ModelProto.metadata_props``, every value a string): see ``METADATA_KEYS``.
Encoding: integers as decimal text; floats as their shortest round-trip decimal (``repr``:
``"0.12"``, ``"inf"``), ``"null"`` for a value not known (an MSE that was not measured); the
feature list comma-separated; ``info`` is JSON. A C++ robot stack can read every key with
``strtod``/``strtol``. This module is pure Python (no numpy, torch or onnxruntime).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from slam_ann.errors import ModelFileError

#: ``format`` of a range-corrector file (the same string as a checkpoint payload's format).
FORMAT = "slam_ann.range_corrector"
#: Raised when the graph or metadata contract changes incompatibly; readers refuse newer files.
FORMAT_VERSION = 1
INPUT_NAME = "ranges"
OUTPUT_NAME = "corrected"
BATCH_AXIS = "batch"
#: Input features a corrector may take (``slam_ann.sensor.corrector.FEATURES``, kept in sync by
#: a test: this module must not import torch).
FEATURES = ("reading", "beam_angle", "intensity")
NULL = "null"

#: Every metadata key an exported file carries, with what its value holds.
METADATA_KEYS: dict[str, str] = {
    "format": f"always {FORMAT!r}",
    "format_version": f"int, the graph/metadata contract version ({FORMAT_VERSION})",
    "features": "input columns in order, comma-separated, e.g. 'reading' or 'reading,beam_angle'",
    "hidden": "int, hidden width H (tan-sigmoid neurons)",
    "profile": "sensor profile the corrector was trained for (lds01, gazebo, ...)",
    "unit": "int, the sensor unit the calibration table came from",
    "range_min": "float m, lower bound of the valid reading band (trained on)",
    "range_max": "float m, upper bound of the valid reading band ('inf' when open)",
    "train_mse": "float m^2, corrected MSE on the training split ('null' if unknown)",
    "val_mse": "float m^2, corrected MSE on the validation split ('null' if unknown)",
    "test_mse": "float m^2, corrected MSE on the test split ('null' if unknown)",
    "test_raw_mse": "float m^2, raw (uncorrected) MSE on the test split ('null' if unknown)",
    "heldout_mse": "float m^2, corrected MSE on the held-out distances ('null' if unknown)",
    "heldout_raw_mse": "float m^2, raw MSE on the held-out distances ('null' if unknown)",
    "package_version": "slam-ann version that wrote the file",
    "created": "creation time, ISO 8601 UTC (SOURCE_DATE_EPOCH when set, for reproducible files)",
    "config_hash": "sha256 (hex) of the resolved training config, 'none' if not found",
    "config_source": "where config_hash came from: checkpoint, the config.yaml path relative "
    "to the checkpoint's folder, hyper_parameters or none",
    "checkpoint": "file name of the checkpoint the model was exported from",
    "parity_max_abs_diff": "float m, max |onnxruntime - torch| of the export's parity check",
    "parity_readings": "int, readings the parity check compared",
    "input": "human-readable I/O contract of the input",
    "output": "human-readable I/O contract of the output",
    "info": "JSON of the corrector's full CorrectorInfo (incl. its 'extra' dict)",
}
#: Keys a model file must carry for ``RangeCorrector.from_onnx`` to accept it.
REQUIRED_KEYS = (
    "format",
    "format_version",
    "features",
    "hidden",
    "profile",
    "range_min",
    "range_max",
    "train_mse",
    "test_mse",
    "package_version",
    "created",
    "config_hash",
)
INT_KEYS = ("format_version", "hidden", "unit", "parity_readings")
FLOAT_KEYS = (
    "range_min",
    "range_max",
    "train_mse",
    "val_mse",
    "test_mse",
    "test_raw_mse",
    "heldout_mse",
    "heldout_raw_mse",
    "parity_max_abs_diff",
)


def encode_float(value: float | None) -> str:
    """``None`` -> ``"null"``; a float -> its shortest round-trip decimal (``"inf"`` too)."""
    return NULL if value is None else repr(float(value))


def decode_float(text: str) -> float | None:
    """Inverse of ``encode_float``; raises ``ValueError`` on anything else."""
    return None if text == NULL else float(text)


def encode_metadata(values: Mapping[str, Any]) -> dict[str, str]:
    """Typed values (ints, floats or None, a feature tuple, dicts) -> the file's string values.

    Keys must be in ``METADATA_KEYS``; raises ``ModelFileError`` on an unknown key.
    """
    out: dict[str, str] = {}
    for key, value in values.items():
        if key not in METADATA_KEYS:
            raise ModelFileError(f"unknown metadata key {key!r}; known: {sorted(METADATA_KEYS)}")
        if key in FLOAT_KEYS:
            out[key] = encode_float(value)
        elif key in INT_KEYS:
            out[key] = str(int(value))
        elif key == "features":
            out[key] = ",".join(value) if not isinstance(value, str) else value
        elif key == "info":
            out[key] = value if isinstance(value, str) else json.dumps(value, default=str)
        else:
            out[key] = str(value)
    return out


def decode_metadata(props: Mapping[str, str], source: str = "<model>") -> dict[str, Any]:
    """A file's metadata strings -> typed values (ints, floats or None, a features tuple).

    Checks every ``REQUIRED_KEYS`` entry is present, the format and its version, the features
    and the band; raises ``ModelFileError`` naming ``source``, the key and the value. Unknown keys
    are kept as strings (a newer exporter may add some).
    """
    missing = [k for k in REQUIRED_KEYS if k not in props]
    if missing:
        raise ModelFileError(
            f"{source}: ONNX metadata lacks {missing} (found {sorted(props)}); export the model "
            "with slam-ann-export, which writes every key"
        )
    if props["format"] != FORMAT:
        raise ModelFileError(
            f"{source}: metadata format is {props['format']!r}, expected {FORMAT!r}: not a "
            "slam-ann range corrector"
        )
    out: dict[str, Any] = dict(props)
    for key in INT_KEYS + FLOAT_KEYS:
        if key not in props:
            continue
        try:
            out[key] = int(props[key]) if key in INT_KEYS else decode_float(props[key])
        except ValueError:
            kind = "an integer" if key in INT_KEYS else "a float or 'null'"
            raise ModelFileError(f"{source}: metadata {key}={props[key]!r} is not {kind}") from None
    if out["format_version"] > FORMAT_VERSION:
        raise ModelFileError(
            f"{source}: format_version {out['format_version']} is newer than this slam-ann reads "
            f"({FORMAT_VERSION}); upgrade slam-ann"
        )
    features = tuple(f.strip() for f in props["features"].split(",") if f.strip())
    unknown = [f for f in features if f not in FEATURES]
    if not features or unknown or len(set(features)) != len(features) or "reading" not in features:
        raise ModelFileError(
            f"{source}: metadata features={props['features']!r}: expected distinct names from "
            f"{list(FEATURES)}, 'reading' among them"
        )
    out["features"] = features
    if out["hidden"] < 1:
        raise ModelFileError(f"{source}: metadata hidden={out['hidden']} must be >= 1")
    lo, hi = out["range_min"], out["range_max"]
    if lo is None or hi is None or math.isnan(lo) or math.isnan(hi) or lo < 0 or hi <= lo:
        raise ModelFileError(
            f"{source}: metadata valid band [range_min, range_max] = [{props['range_min']}, "
            f"{props['range_max']}] m must satisfy 0 <= range_min < range_max"
        )
    if "info" in props:
        try:
            out["info"] = json.loads(props["info"])
        except json.JSONDecodeError as err:
            raise ModelFileError(f"{source}: metadata info is not JSON: {err}") from None
    return out
