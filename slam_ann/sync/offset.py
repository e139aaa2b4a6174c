"""A reader's ``time_offset``: a configured number, or ``"auto"`` estimated from the log.

``resolve_time_offset`` is what the bag and CARMEN readers call; it returns the offset they apply
and the ``ScanLog.meta["time_offset"]`` record (``mode: fixed`` or ``mode: auto`` with the
estimator's diagnostics, ``slam_ann.sync.lag``).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from slam_ann.errors import ConfigError
from slam_ann.sync.lag import LagOptions, estimate_time_offset

log = logging.getLogger(__name__)

TIME_OFFSET_AUTO = "auto"


def fixed_time_offset_meta(value_s: float) -> dict[str, Any]:
    """``ScanLog.meta["time_offset"]`` for a configured number: ``{"mode": "fixed", ...}``."""
    return {"mode": "fixed", "value_s": float(value_s)}


def parse_time_offset(value: Any, where: str = "input_opts.time_offset") -> float | str:
    """``"auto"`` or a finite float from a config value (a number or its string); else a one-line
    ``ConfigError`` naming ``where`` and the value."""
    if isinstance(value, str):
        text = value.strip()
        if text.lower() == TIME_OFFSET_AUTO:
            return TIME_OFFSET_AUTO
        try:
            number = float(text)
        except ValueError:
            number = math.nan
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        number = float(value)
    else:
        number = math.nan
    if not math.isfinite(number):
        raise ConfigError(f"{where} must be 'auto' or a finite number of seconds, got {value!r}")
    return number


def resolve_time_offset(
    time_offset: float | str,
    stamps: np.ndarray,
    ranges: np.ndarray,
    valid: np.ndarray,
    angles: np.ndarray,
    odom_stamps: np.ndarray,
    odom_yaw: np.ndarray,
    beam_times: np.ndarray | None = None,
    options: LagOptions | None = None,
    source: str = "<memory>",
) -> tuple[float, dict[str, Any]]:
    """The offset (s) a reader applies and its ``ScanLog.meta["time_offset"]`` record.

    ``time_offset``: a number (used as is, ``mode: fixed``) or ``"auto"`` (estimated by
    ``estimate_time_offset`` from the other arguments, whose shapes it documents, and logged at
    INFO with ``source``). Raises ``ConfigError`` for any other value.
    """
    value = parse_time_offset(time_offset)
    if value != TIME_OFFSET_AUTO:
        return float(value), fixed_time_offset_meta(float(value))
    est = estimate_time_offset(
        stamps, ranges, valid, angles, odom_stamps, odom_yaw, beam_times, options
    )
    log.info(
        "%s: time_offset=auto: %+.4f s applied (scan t takes the odometry at its stamp %+.4f s; "
        "estimate %s, standard error %s, %d informative scan pairs in %d blocks, window median "
        "%s, MAD %s; %.2f s)%s",
        source,
        est.value_s,
        est.value_s,
        "n/a" if est.best_s is None else f"{est.best_s:+.4f} s",
        "n/a" if est.standard_error_s is None else f"{est.standard_error_s:.4f} s",
        est.informative_pairs,
        est.blocks,
        "n/a" if est.window_median_s is None else f"{est.window_median_s:+.4f} s",
        "n/a" if est.window_mad_s is None else f"{est.window_mad_s:.4f} s",
        est.seconds,
        f"; fallback: {est.fallback}" if est.fallback else "",
    )
    return est.value_s, est.to_meta()
