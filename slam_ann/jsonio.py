"""JSON-ready plain values and atomic JSON files: the one rule every artefact follows.

JSON has no NaN or infinity. ``plain`` writes every non-finite float (NaN, +inf, -inf) as
``null``; the typed readers (``from_json``) turn ``null`` back into NaN where a number is
expected. One rule for every file (report.json, evaluate.json, metrics.json, stage markers), so
a reader never has to know which writer made it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from slam_ann.io.atomic import write_text_atomic


def plain(obj: Any) -> Any:
    """``obj`` as JSON-ready plain types: dataclasses become dicts of their fields, enums their
    value, dict keys strings, tuples and arrays lists, numpy scalars Python numbers, and every
    non-finite float ``None`` (JSON ``null``). Anything else passes through unchanged."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return plain(obj.value)
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return plain(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any) -> str:
    """``plain(obj)`` as indented JSON text with a final newline (strict: no NaN tokens)."""
    return json.dumps(plain(obj), indent=2, allow_nan=False) + "\n"


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``dumps(obj)`` to ``path`` atomically (temporary name, then rename)."""
    return write_text_atomic(Path(path), dumps(obj))
