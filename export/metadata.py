"""The metadata an exported corrector carries, and where its values come from.

The keys, their meaning and encoding are defined once, in the library
(``slam_ann.runtime.metadata.METADATA_KEYS``), because the torch-free runtime checks them;
this module gathers the values: the corrector's ``CorrectorInfo``, the package version, the
creation time and the hash of the training config that produced the checkpoint.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import slam_ann
from slam_ann.errors import ModelFileError
from slam_ann.runtime.metadata import (
    BATCH_AXIS,
    FORMAT,
    FORMAT_VERSION,
    INPUT_NAME,
    METADATA_KEYS,
    OUTPUT_NAME,
    REQUIRED_KEYS,
    encode_metadata,
)
from slam_ann.sensor.corrector import RangeCorrector

__all__ = [
    "METADATA_KEYS",
    "REQUIRED_KEYS",
    "config_hash",
    "corrector_metadata",
    "created_now",
    "encode_metadata",
]

#: Checkpoint entries that may hold the resolved training config as YAML text (newest first).
CONFIG_ENTRIES = ("resolved_config", "config_yaml", "config")
CONFIG_FILE = "config.yaml"
#: A sweep summary's pointer from ``best.ckpt`` to the run it copied.
BEST_JSON = "best.json"
NONE = "none"


def _sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _load_checkpoint_dict(path: Path) -> Mapping[str, Any]:
    # A checkpoint that does not load is an error, never "no config": a hash that silently goes
    # missing would make two different models' metadata look alike.
    import torch

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure, named in one line
        detail = " ".join(str(err).split())[:200]
        raise ModelFileError(
            f"{path}: cannot read the checkpoint for its config hash "
            f"({type(err).__name__}: {detail})"
        ) from None
    if not isinstance(ckpt, Mapping):
        raise ModelFileError(f"{path}: checkpoint must be a dict, found {type(ckpt).__name__}")
    return ckpt


def config_hash(checkpoint: str | os.PathLike) -> tuple[str, str]:
    """``(sha256 hex, source)`` of the resolved training config behind ``checkpoint``.

    Looks, in order, for: the YAML text in the checkpoint itself (entries ``CONFIG_ENTRIES``);
    ``config.yaml`` next to it (``slam-ann-train`` writes one per run); for a sweep's
    ``best.ckpt``, the ``config.yaml`` of the run ``best.json`` names; the checkpoint's Lightning
    ``hyper_parameters`` (canonical JSON). ``("none", "none")`` when none is there. ``source`` is
    ``"checkpoint"``, the config file's path relative to the checkpoint's folder,
    ``"hyper_parameters"`` or ``"none"``. Raises ``ModelFileError`` when the checkpoint or
    ``best.json`` exists but cannot be read.
    """
    path = Path(checkpoint)
    ckpt = _load_checkpoint_dict(path) if path.is_file() else {}
    for key in CONFIG_ENTRIES:
        if isinstance(ckpt.get(key), str) and ckpt[key].strip():
            return _sha256_text(ckpt[key]), "checkpoint"
    candidates = [path.parent / CONFIG_FILE]
    best = path.parent / BEST_JSON
    if best.is_file():
        try:
            run = json.loads(best.read_text()).get("run")
        except (OSError, json.JSONDecodeError, AttributeError) as err:
            raise ModelFileError(
                f"{best}: cannot read the sweep's pointer to its best run ({err})"
            ) from None
        if isinstance(run, str) and run:
            candidates.insert(0, path.parent / run / CONFIG_FILE)
    for cand in candidates:
        if cand.is_file():
            return _sha256_file(cand), cand.relative_to(path.parent).as_posix()
    hp = ckpt.get("hyper_parameters")
    if isinstance(hp, Mapping) and hp:
        blob = json.dumps(dict(hp), sort_keys=True, default=str)
        return _sha256_text(blob), "hyper_parameters"
    return NONE, NONE


def created_now() -> str:
    """The creation time, ISO 8601 UTC to the second (``SOURCE_DATE_EPOCH`` when set, so a
    rebuild can be byte-identical)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    t = (
        _dt.datetime.fromtimestamp(int(epoch), _dt.UTC)
        if epoch and epoch.strip().isdigit()
        else _dt.datetime.now(_dt.UTC)
    )
    return t.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def corrector_metadata(
    model: RangeCorrector,
    checkpoint: str | os.PathLike | None = None,
    created: str | None = None,
) -> dict[str, Any]:
    """Typed metadata values for ``model`` (encode with ``encode_metadata``).

    ``checkpoint`` (optional): the file it was loaded from, for the config hash and its name.
    """
    info = model.info
    chash, csource = config_hash(checkpoint) if checkpoint is not None else (NONE, NONE)
    F = model.num_inputs
    values: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "features": tuple(model.features),
        "hidden": model.hidden_size,
        "profile": info.profile,
        "unit": info.unit,
        "range_min": info.range_min,
        "range_max": info.range_max,
        "train_mse": info.train_mse,
        "val_mse": info.val_mse,
        "test_mse": info.test_mse,
        "test_raw_mse": info.test_raw_mse,
        "heldout_mse": info.heldout_mse,
        "heldout_raw_mse": info.heldout_raw_mse,
        "package_version": slam_ann.__version__,
        "created": created or created_now(),
        "config_hash": chash,
        "config_source": csource,
        "input": f"{INPUT_NAME}: float32 [{BATCH_AXIS}, {F}], columns "
        f"{','.join(model.features)} (m, rad, intensity units), raw (unnormalised)",
        "output": f"{OUTPUT_NAME}: float32 [{BATCH_AXIS}, 1], corrected distance in m (invalid "
        "readings are not masked in the graph: the runtime passes them through)",
        "info": {
            **info.to_dict(),
            "hidden": model.hidden_size,
            "features": list(model.features),
        },
    }
    if checkpoint is not None:
        values["checkpoint"] = Path(checkpoint).name
    return values
